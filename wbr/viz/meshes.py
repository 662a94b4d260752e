"""The robot's visual meshes as small vertex/triangle arrays, for the browser viewer.

Meshes are read through pinocchio's VISUAL GeometryModel (any format assimp reads: STL, DAE, OBJ),
expressed in their parent joint's frame, and decimated by vertex clustering so a whole robot fits
in a few tens of thousands of triangles.
"""

from __future__ import annotations

import logging
from dataclasses import dataclass

import numpy as np
from numpy.typing import NDArray

from wbr.robot.model import RobotModel, erd_share_dir

log = logging.getLogger(__name__)


@dataclass(frozen=True)
class VisualMesh:
    """One visual mesh, body-fixed.

    Attributes:
        name: geometry object name.
        joint: pinocchio index of the joint that carries it.
        vertices: (n, 3) float32 vertex positions in the joint frame (metres).
        triangles: (m, 3) uint32 vertex indices.
        color: (3,) RGB in [0, 1].
    """

    name: str
    joint: int
    vertices: NDArray[np.float32]
    triangles: NDArray[np.uint32]
    color: tuple[float, float, float]


def decimate(
    vertices: NDArray[np.floating], triangles: NDArray[np.integer], cell_m: float
) -> tuple[NDArray[np.float64], NDArray[np.int64]]:
    """Vertex-clustering decimation: merge vertices within a grid cell, drop collapsed triangles.

    Args:
        vertices: (n, 3) positions (metres).
        triangles: (m, 3) vertex indices.
        cell_m: grid cell size (metres); 0 keeps the mesh (only duplicate vertices are merged).

    Returns:
        (vertices (n', 3), triangles (m', 3)), each cluster at the mean of its vertices.
    """
    v = np.asarray(vertices, dtype=np.float64)
    tri = np.asarray(triangles, dtype=np.int64).reshape(-1, 3)
    if v.shape[0] == 0 or tri.shape[0] == 0:
        return v.reshape(-1, 3), tri
    keys = np.floor(v / cell_m).astype(np.int64) if cell_m > 0 else np.round(v * 1e6).astype(np.int64)
    _, cluster, counts = np.unique(keys, axis=0, return_inverse=True, return_counts=True)
    cluster = cluster.reshape(-1)
    merged = np.zeros((counts.shape[0], 3))
    np.add.at(merged, cluster, v)
    merged /= counts[:, None]
    t = cluster[tri]
    keep = (t[:, 0] != t[:, 1]) & (t[:, 1] != t[:, 2]) & (t[:, 0] != t[:, 2])
    t = t[keep]
    if t.shape[0] == 0:
        return np.zeros((0, 3)), np.zeros((0, 3), dtype=np.int64)
    # Drop triangles that became copies of another, keeping the first copy and its winding.
    first = np.unique(np.sort(t, axis=1), axis=0, return_index=True)[1]
    t = t[np.sort(first)]
    used, t = np.unique(t, return_inverse=True)
    return merged[used], t.reshape(-1, 3)


def _box(half: NDArray[np.float64]) -> tuple[NDArray[np.float64], NDArray[np.int64]]:
    s = np.array([[x, y, z] for x in (-1, 1) for y in (-1, 1) for z in (-1, 1)], dtype=np.float64) * half
    faces = [(0, 1, 3, 2), (4, 6, 7, 5), (0, 4, 5, 1), (2, 3, 7, 6), (0, 2, 6, 4), (1, 5, 7, 3)]
    tri = [(a, b, c) for a, b, c, d in faces] + [(a, c, d) for a, b, c, d in faces]
    return s, np.array(tri, dtype=np.int64)


def _cylinder(radius: float, half_length: float, caps: float = 0.0, n: int = 16) -> tuple[NDArray, NDArray]:
    ang = np.linspace(0, 2 * np.pi, n, endpoint=False)
    ring = np.stack([radius * np.cos(ang), radius * np.sin(ang), np.zeros(n)], axis=1)
    v = np.concatenate([ring + [0, 0, -half_length], ring + [0, 0, half_length],
                        [[0, 0, -half_length - caps], [0, 0, half_length + caps]]])
    tri = []
    for i in range(n):
        j = (i + 1) % n
        tri += [(i, j, n + j), (i, n + j, n + i), (2 * n, j, i), (2 * n + 1, n + i, n + j)]
    return v, np.array(tri, dtype=np.int64)


def _arrays_of(geometry: object) -> tuple[NDArray[np.float64], NDArray[np.int64]] | None:
    import coal

    g = geometry
    if isinstance(g, coal.BVHModelBase):
        v = np.array(g.vertices(), dtype=np.float64).reshape(-1, 3)
        tri = np.empty((g.num_tris, 3), dtype=np.int64)
        for i in range(g.num_tris):
            t = g.tri_indices(i)
            tri[i] = (t[0], t[1], t[2])
        return v, tri
    if isinstance(g, coal.Box):
        return _box(np.asarray(g.halfSide, dtype=np.float64))
    if isinstance(g, coal.Capsule):
        return _cylinder(float(g.radius), float(g.halfLength), caps=float(g.radius))
    if isinstance(g, coal.Cylinder):
        return _cylinder(float(g.radius), float(g.halfLength))
    if isinstance(g, coal.Sphere):
        return _cylinder(float(g.radius), 0.0, caps=float(g.radius))
    if isinstance(g, coal.ConvexBase):
        return None  # no triangle list exposed; visual models are meshes in practice
    return None


_RawMesh = tuple[str, int, NDArray[np.float64], NDArray[np.int64], tuple[float, float, float]]


def _raw_meshes(robot: RobotModel) -> list[_RawMesh]:
    """(name, joint, vertices in the joint frame, triangles, rgb) of every visual geometry."""
    import pinocchio as pin

    vis = pin.buildGeomFromUrdf(
        robot.model, str(robot.urdf_path), pin.GeometryType.VISUAL, package_dirs=[str(erd_share_dir())]
    )
    out = []
    for go in vis.geometryObjects:
        arrays = _arrays_of(go.geometry)
        if arrays is None:
            log.debug("visual geometry %s: unsupported type %s, skipped", go.name, type(go.geometry).__name__)
            continue
        v, tri = arrays
        m = go.placement
        v_joint = v @ np.asarray(m.rotation).T + np.asarray(m.translation)
        rgba = np.asarray(go.meshColor, dtype=np.float64)
        color = (float(rgba[0]), float(rgba[1]), float(rgba[2]))
        out.append((str(go.name), int(go.parentJoint), v_joint, tri, color))
    return out


def robot_visual_meshes(
    robot: RobotModel, max_triangles: int = 40000, cell_m: float = 0.006
) -> tuple[VisualMesh, ...]:
    """The robot's visual meshes in their joint frames, decimated to at most ``max_triangles`` in all.

    The clustering cell starts at ``cell_m`` and grows by 25 % until the budget is met.

    Raises:
        RobotModelError: the URDF's visual meshes cannot be loaded (from ``load_robot``'s paths).
    """
    raw = _raw_meshes(robot)
    before = sum(r[3].shape[0] for r in raw)
    cell = cell_m
    while True:
        out = []
        for name, joint, v, tri, color in raw:
            dv, dt = decimate(v, tri, cell)
            if dt.shape[0]:
                out.append(VisualMesh(name, joint, dv.astype(np.float32), dt.astype(np.uint32), color))
        after = sum(m.triangles.shape[0] for m in out)
        if after <= max_triangles or cell > 0.1:
            break
        cell *= 1.25
    log.info("%s visual meshes: %d -> %d triangles (cell %.1f mm)", robot.name, before, after, cell * 1e3)
    return tuple(out)
