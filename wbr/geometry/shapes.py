"""Vertex sets of coal collision geometries (what capsules and hulls are fitted to)."""

from __future__ import annotations

from collections.abc import Iterable
from typing import Any

import numpy as np
from numpy.typing import NDArray


def geometry_points(geometry: Any) -> NDArray[np.float64]:
    """(N, 3) points whose convex hull is ``geometry`` (m, in the geometry's frame).

    ``geometry``: a ``coal`` shape (convex mesh, sphere, box, cylinder, capsule; coal has no type
    stubs). Round shapes are sampled (24 points per ring, spheres on 9 rings), so their hull is
    inscribed in the shape; convex meshes give their vertices.

    Raises:
        TypeError: for any other coal geometry.
    """
    import coal

    if isinstance(geometry, coal.ConvexBase):
        return np.asarray(geometry.points(), dtype=np.float64).reshape(-1, 3)
    ang = np.linspace(0.0, 2.0 * np.pi, 24, endpoint=False)
    if isinstance(geometry, coal.Sphere):
        r = geometry.radius
        u, v = np.meshgrid(ang, np.linspace(-np.pi / 2, np.pi / 2, 9))
        return (r * np.stack([np.cos(v) * np.cos(u), np.cos(v) * np.sin(u), np.sin(v)], -1)).reshape(-1, 3)
    if isinstance(geometry, coal.Box):
        h = np.asarray(geometry.halfSide)
        signs = np.array([[x, y, z] for x in (-1, 1) for y in (-1, 1) for z in (-1, 1)], dtype=float)
        return signs * h
    if isinstance(geometry, (coal.Cylinder, coal.Capsule)):
        r, hl = geometry.radius, geometry.halfLength
        ring = np.stack([r * np.cos(ang), r * np.sin(ang)], -1)
        pts = [np.c_[ring, np.full(len(ang), z)] for z in (-hl, hl)]
        if isinstance(geometry, coal.Capsule):
            pts += [np.array([[0.0, 0.0, -hl - r], [0.0, 0.0, hl + r]])]
        return np.concatenate(pts)
    raise TypeError(f"unsupported collision geometry {type(geometry).__name__}")


def placed_points(geometry: Any, placement: Any) -> NDArray[np.float64]:
    """(N, 3) ``geometry_points(geometry)`` in the parent joint's frame (m): ``placement`` is the
    geometry frame's pose in the joint frame (a pinocchio ``SE3``: ``rotation``, ``translation``;
    typed ``Any`` since this module imports no other wbr module)."""
    rot, trans = np.asarray(placement.rotation), np.asarray(placement.translation)
    return geometry_points(geometry) @ rot.T + trans


def body_points(objects: Iterable[Any]) -> NDArray[np.float64]:
    """(N, 3) the points of every geometry in ``objects`` (pinocchio ``GeometryObject``s: ``geometry``,
    ``placement``) in their common parent joint's frame (m), in order: what a body's capsule or
    hull is fitted to."""
    return np.concatenate([placed_points(go.geometry, go.placement) for go in objects])
