"""The robot's collision geometry as numpy shapes: support points, lowest points, bounding spheres.

Every geometry of ``RobotModel.collision_model`` (coal convex hulls, boxes, spheres, cylinders,
capsules) is converted once per robot into a ``Shape``: its placement in its parent joint frame,
its hull vertices (convex) or analytic parameters (primitives) and a bounding sphere. The lowest
point of a convex shape in world direction -z is its support point, so the lowest point of every
geometry on every frame is one vectorised argmax over hull vertices.
"""

from __future__ import annotations

import logging
from dataclasses import dataclass

import numpy as np
from numpy.typing import NDArray

from wbr.errors import RobotModelError
from wbr.metrics.kinematics import TrajectoryKinematics
from wbr.robot.model import RobotModel
from wbr.robot.typing import GeometryObject, PinModel

log = logging.getLogger(__name__)


@dataclass(frozen=True)
class Shape:
    """One collision geometry in numpy form.

    Attributes:
        name: geometry object name.
        link: name of the frame (link) it is attached to.
        joint: pinocchio index of its parent joint.
        rot: (3, 3) rotation of the geometry frame in the joint frame.
        pos: (3,) position of the geometry frame in the joint frame (metres).
        kind: "convex", "box", "sphere", "cylinder" or "capsule".
        vertices: (n, 3) hull vertices in the geometry frame (convex only; else (0, 3)), metres.
        radius: sphere/cylinder/capsule radius (m).
        half_length: cylinder/capsule half length along the geometry z axis (m).
        half_sides: (3,) box half extents (m).
        sphere_center: (3,) bounding-sphere centre in the joint frame (m).
        sphere_radius: bounding-sphere radius (m).
    """

    name: str
    link: str
    joint: int
    rot: NDArray[np.float64]
    pos: NDArray[np.float64]
    kind: str
    vertices: NDArray[np.float64]
    radius: float
    half_length: float
    half_sides: NDArray[np.float64]
    sphere_center: NDArray[np.float64]
    sphere_radius: float

    def support(self, direction: NDArray[np.float64]) -> NDArray[np.float64]:
        """Support points: the points of the shape furthest along each direction.

        Args:
            direction: (T, 3) directions in the geometry frame (need not be unit).

        Returns:
            (T, 3) support points in the geometry frame (metres).
        """
        d = np.asarray(direction, dtype=np.float64)
        if self.kind == "convex":
            idx = np.argmax(d @ self.vertices.T, axis=1)
            return self.vertices[idx]
        if self.kind == "box":
            return np.where(d >= 0.0, 1.0, -1.0) * self.half_sides
        if self.kind == "sphere":
            return self.radius * _unit(d)
        axial = np.zeros_like(d)
        axial[:, 2] = np.where(d[:, 2] >= 0.0, self.half_length, -self.half_length)
        if self.kind == "capsule":
            return axial + self.radius * _unit(d)
        radial = d.copy()
        radial[:, 2] = 0.0
        return axial + self.radius * _unit(radial)  # cylinder

    def to_joint(self, points: NDArray[np.float64]) -> NDArray[np.float64]:
        """(..., 3) points of the geometry frame in the parent joint's frame (m)."""
        return points @ self.rot.T + self.pos

    def lowest_in_joint(self, up: NDArray[np.float64]) -> NDArray[np.float64]:
        """(T, 3) the shape's lowest points in the parent joint's frame (m).

        Args:
            up: (T, 3) the world z axis in the joint frame (row 2 of the joint's world rotation).
        """
        return self.to_joint(self.support(-(up @ self.rot)))


def _unit(d: NDArray[np.float64]) -> NDArray[np.float64]:
    n = np.linalg.norm(d, axis=1, keepdims=True)
    return np.divide(d, n, out=np.zeros_like(d), where=n > 1e-12)


def _shape_of(model: PinModel, go: GeometryObject) -> Shape:
    import coal

    g = go.geometry
    placement = go.placement
    rot = np.array(placement.rotation, dtype=np.float64)
    pos = np.array(placement.translation, dtype=np.float64)
    empty = np.zeros((0, 3))
    radius, half_length, half_sides = 0.0, 0.0, np.zeros(3)
    if isinstance(g, coal.ConvexBase):
        # pinocchio applied the URDF mesh scale when it loaded the mesh.
        kind, verts = "convex", np.array(g.points(), dtype=np.float64).reshape(-1, 3)
    elif isinstance(g, coal.BVHModelBase):
        kind, verts = "convex", np.array(g.vertices(), dtype=np.float64).reshape(-1, 3)
    elif isinstance(g, coal.Box):
        kind, verts, half_sides = "box", empty, np.array(g.halfSide, dtype=np.float64)
    elif isinstance(g, coal.Sphere):
        kind, verts, radius = "sphere", empty, float(g.radius)
    elif isinstance(g, coal.Capsule):
        kind, verts, radius, half_length = "capsule", empty, float(g.radius), float(g.halfLength)
    elif isinstance(g, coal.Cylinder):
        kind, verts, radius, half_length = "cylinder", empty, float(g.radius), float(g.halfLength)
    else:
        raise RobotModelError(
            f"collision geometry '{go.name}' has type {type(g).__name__}; the metrics support convex "
            "meshes, boxes, spheres, cylinders and capsules"
        )
    if kind == "convex":
        if verts.shape[0] == 0:
            raise RobotModelError(f"collision geometry '{go.name}' has no vertices")
        lo, hi = verts.min(axis=0), verts.max(axis=0)
        centre_g = (lo + hi) / 2.0
        sph_r = float(np.max(np.linalg.norm(verts - centre_g, axis=1)))
    else:
        centre_g = np.zeros(3)
        sph_r = {
            "box": float(np.linalg.norm(half_sides)),
            "sphere": radius,
            "capsule": radius + half_length,
            "cylinder": float(np.hypot(radius, half_length)),
        }[kind]
    link = str(model.frames[go.parentFrame].name)
    return Shape(
        name=str(go.name),
        link=link,
        joint=int(go.parentJoint),
        rot=rot,
        pos=pos,
        kind=kind,
        vertices=verts,
        radius=radius,
        half_length=half_length,
        half_sides=half_sides,
        sphere_center=rot @ centre_g + pos,
        sphere_radius=sph_r,
    )


@dataclass(frozen=True)
class RobotGeometry:
    """A robot's collision geometry prepared for the metrics.

    Attributes:
        shapes: one ``Shape`` per geometry object, in collision-model order.
        pairs: (P, 2) indices of the checked collision pairs: the collision model's pairs (non-adjacent
            links, SRDF-disabled removed), minus those within 1 mm in the nominal pose.
        pair_index: (P,) index of each pair in ``collision_model.collisionPairs``.
        feet: (left, right) tuples of shape indices attached to each foot's parent joint.
        foot_joints: (left, right) pinocchio joint index of each foot frame.
    """

    shapes: tuple[Shape, ...]
    pairs: NDArray[np.int64]
    pair_index: NDArray[np.int64]
    feet: tuple[tuple[int, ...], tuple[int, ...]]
    foot_joints: tuple[int, int]


_CACHE: dict[int, tuple[RobotModel, RobotGeometry]] = {}

#: Pairs closer than this in the nominal pose are structural overlaps, not collisions (m).
NOMINAL_TOUCH_M = 1e-3


def _pairs_apart_at_nominal(robot: RobotModel) -> tuple[NDArray[np.int64], NDArray[np.int64]]:
    """(P, 2) the collision model's pairs, minus any still touching in the nominal pose, and (P,) their
    indices in ``collision_model.collisionPairs``.

    The loader already drops those; filtering again keeps the metric's definition even if a
    collision model reaches here with such a pair (it would make every frame "self-colliding").
    """
    import pinocchio as pin

    model, coll = robot.model, robot.collision_model
    data = model.createData()
    gdata = pin.GeometryData(coll)
    pin.computeDistances(model, data, coll, gdata, robot.q_nominal)
    keep, index, dropped = [], [], []
    for i, (cp, res) in enumerate(zip(coll.collisionPairs, gdata.distanceResults)):
        if res.min_distance >= NOMINAL_TOUCH_M:
            keep.append((int(cp.first), int(cp.second)))
            index.append(i)
        else:
            dropped.append((int(cp.first), int(cp.second)))
    if dropped:
        names = [(coll.geometryObjects[a].name, coll.geometryObjects[b].name) for a, b in dropped]
        log.warning("%s: %d collision pair(s) touch in the nominal pose and are not checked: %s",
                    robot.name, len(dropped), names)
    return np.array(keep, dtype=np.int64).reshape(-1, 2), np.array(index, dtype=np.int64)


def robot_geometry(robot: RobotModel) -> RobotGeometry:
    """The ``RobotGeometry`` of ``robot``, built once per robot object and cached."""
    hit = _CACHE.get(id(robot))
    if hit is not None and hit[0] is robot:
        return hit[1]
    model, coll = robot.model, robot.collision_model
    shapes = tuple(_shape_of(model, go) for go in coll.geometryObjects)
    pairs, pair_index = _pairs_apart_at_nominal(robot)
    foot_joints = []
    feet = []
    for foot in robot.problem.feet:
        joint = int(model.frames[model.getFrameId(foot.frame)].parentJoint)
        members = tuple(i for i, s in enumerate(shapes) if s.joint == joint)
        if not members:
            raise RobotModelError(
                f"{robot.problem.path} [feet]: frame '{foot.frame}' has no collision geometry on its joint"
            )
        foot_joints.append(joint)
        feet.append(members)
    geom = RobotGeometry(shapes, pairs, pair_index, (feet[0], feet[1]), (foot_joints[0], foot_joints[1]))
    _CACHE[id(robot)] = (robot, geom)
    return geom


@dataclass(frozen=True)
class LowestPoints:
    """Lowest point of every collision geometry on every frame.

    Attributes:
        z: (T, G) world height of each geometry's lowest point (metres; negative = below ground).
        local: (T, G, 3) that point, body-fixed, in the geometry's parent joint frame (metres).
    """

    z: NDArray[np.float64]
    local: NDArray[np.float64]


def lowest_points(geom: RobotGeometry, kin: TrajectoryKinematics) -> LowestPoints:
    """Lowest points of all geometries on all frames (vectorised over frames)."""
    t, g = kin.num_frames, len(geom.shapes)
    z = np.empty((t, g))
    local = np.empty((t, g, 3))
    for i, s in enumerate(geom.shapes):
        r_joint = kin.joint_rot[:, s.joint]  # (T, 3, 3)
        p_joint = s.lowest_in_joint(r_joint[:, 2, :])
        local[:, i] = p_joint
        z[:, i] = np.einsum("tj,tj->t", r_joint[:, 2, :], p_joint) + kin.joint_pos[:, s.joint, 2]
    return LowestPoints(z=z, local=local)


@dataclass(frozen=True)
class FootPoints:
    """Per foot, its lowest collision point on every frame.

    Attributes:
        height: (T, 2) height of the lowest point of the left and right foot (metres).
        local: (T, 2, 3) that point in the foot's parent joint frame (body-fixed, metres).
        joints: (left, right) pinocchio joint index of each foot.
    """

    height: NDArray[np.float64]
    local: NDArray[np.float64]
    joints: tuple[int, int]


def foot_points(geom: RobotGeometry, low: LowestPoints) -> FootPoints:
    """The lowest point of each foot (over the geometries on the foot's joint) per frame."""
    t = low.z.shape[0]
    height = np.empty((t, 2))
    local = np.empty((t, 2, 3))
    for f, members in enumerate(geom.feet):
        idx = np.asarray(members)
        best = idx[np.argmin(low.z[:, idx], axis=1)]
        height[:, f] = low.z[np.arange(t), best]
        local[:, f] = low.local[np.arange(t), best]
    return FootPoints(height=height, local=local, joints=geom.foot_joints)
