"""Convex polygons in the ground plane: hulls, inside tests, separation, half-planes, sole rectangles.

Conventions: points are (N, 2) arrays in metres. ``convex_hull_ccw`` is the one hull (Andrew's
monotone chain); the clockwise form handed to placo is its reversal. Every function returns exactly
what the copies it replaced returned (the shipped trajectories are checked bit for bit), so the
rounding, start vertex and orientation of each result are part of its contract.
"""

from __future__ import annotations

from collections.abc import Sequence

import numpy as np
from numpy.typing import NDArray

#: Sole rectangle corners as (sign of x, sign of y), clockwise seen from above, starting front-left.
#: Callers whose corners index rows or points (the refinement) pass their own order.
CLOCKWISE_CORNERS: tuple[tuple[int, int], ...] = ((1, 1), (1, -1), (-1, -1), (-1, 1))
#: The same corners counter-clockwise, starting front-left.
COUNTERCLOCKWISE_CORNERS: tuple[tuple[int, int], ...] = ((1, 1), (-1, 1), (-1, -1), (1, -1))

Point = tuple[float, ...]


def _cross(o: Point, a: Point, b: Point) -> float:
    """z of (a − o) × (b − o): positive when o → a → b turns left."""
    return (a[0] - o[0]) * (b[1] - o[1]) - (a[1] - o[1]) * (b[0] - o[0])


def _chain(points: Sequence[Point]) -> list[Point]:
    """One half of the monotone chain: the points kept turning strictly left (collinear dropped)."""
    out: list[Point] = []
    for p in points:
        while len(out) >= 2 and _cross(out[-2], out[-1], p) <= 0:
            out.pop()
        out.append(p)
    return out


def _sorted_unique(points: NDArray[np.float64], decimals: int | None) -> list[Point]:
    """Distinct points as sorted tuples; rounded to ``decimals`` first unless None."""
    arr = np.asarray(points, dtype=float)
    if decimals is not None:
        arr = np.round(arr, decimals)
    # Tuples of Python floats: the hull runs on a few corners per call, where numpy's per-element
    # access costs more than the arithmetic (the values, and so the result, are the same).
    return sorted({(float(x), float(y)) for x, y in arr.reshape(-1, 2).tolist()})


def convex_hull_ccw(points: NDArray[np.float64], decimals: int | None = 12) -> NDArray[np.float64]:
    """Convex hull of (N, 2) points, counter-clockwise from the lowest-x (then lowest-y) vertex.

    Args:
        points: (N, 2) points (m).
        decimals: round the points to this many decimals first (so that corners equal up to
            rounding count once); None: use them as they are.

    Returns:
        (K, 2) hull vertices without collinear ones; with fewer than 3 distinct points, those
        points sorted (K ≤ 2, shape (0,) when there are none).
    """
    pts = _sorted_unique(points, decimals)
    if len(pts) <= 2:
        return np.array(pts)
    lower, upper = _chain(pts), _chain(pts[::-1])
    return np.array(lower[:-1] + upper[:-1])


def convex_polygon_clockwise(points: NDArray[np.float64]) -> list[NDArray[np.float64]]:
    """Convex hull of (N, 2) points as a clockwise list of (2,) vertices (placo's convention).

    ``convex_hull_ccw`` (rounded to 12 decimals) reversed; fewer than 3 distinct points: them, sorted.
    """
    hull = convex_hull_ccw(points)
    if len(hull) < 3:
        return [np.array(p) for p in hull]
    return [np.array(p) for p in hull[::-1]]


def point_in_convex_polygon(
    point: NDArray[np.float64], polygon_ccw: NDArray[np.float64], margin: float = 0.0, tol: float = 1e-9
) -> bool:
    """Whether a (2,) point lies inside a counter-clockwise convex polygon, ``margin`` (m) from its edges.

    The test is on the edge cross products ``e × (point − a)`` (m², positive inside): each must be
    at least ``margin · |e| − tol``. With ``margin = 0`` the boundary counts as inside up to ``tol``.
    A polygon with fewer than 3 vertices contains nothing.
    """
    hull = np.asarray(polygon_ccw, dtype=float)
    if len(hull) < 3:
        return False
    edge = np.roll(hull, -1, axis=0) - hull
    rel = point - hull
    cross = edge[:, 0] * rel[:, 1] - edge[:, 1] * rel[:, 0]
    if margin == 0.0:
        return bool(np.all(cross >= -tol))
    return bool(np.all(cross >= margin * np.hypot(edge[:, 0], edge[:, 1]) - tol))


def point_in_hull(point: NDArray[np.float64], points: NDArray[np.float64], tol: float = 1e-9) -> bool:
    """Whether a (2,) point lies in the convex hull of (N, 2) ``points`` (boundary inside, to ``tol`` m²).

    The metrics' support test (and the refinement's when it is close to an edge): the hull of the
    unrounded points, then ``point_in_convex_polygon``.
    """
    return point_in_convex_polygon(point, convex_hull_ccw(points, decimals=None), tol=tol)


def halfplanes(hull_ccw: NDArray[np.float64]) -> tuple[NDArray[np.float64], NDArray[np.float64]]:
    """Outward unit normals (K, 2) and offsets (K,) (m) of a counter-clockwise polygon's edges.

    A point ``p`` is inside when ``normals @ p <= offsets`` for every edge.
    """
    edges = np.roll(hull_ccw, -1, axis=0) - hull_ccw
    normals = np.stack([edges[:, 1], -edges[:, 0]], axis=1)
    normals /= np.linalg.norm(normals, axis=1, keepdims=True)
    return normals, np.einsum("ei,ei->e", normals, hull_ccw)


def separation(moving: NDArray[np.float64], fixed: NDArray[np.float64]) -> tuple[float, NDArray[np.float64]]:
    """Signed separation of two convex polygons along their best separating axis.

    Args:
        moving: (N, 2) vertices of one convex polygon, in order around it (either direction), m.
        fixed: (M, 2) vertices of the other, likewise.

    Returns:
        ``(gap, axis)``: over the edge normals of both polygons, the largest gap between their
        projections (m; negative: the depth of the overlap, which is then the smallest
        translation that separates them) and its unit axis, pointing from ``fixed`` toward
        ``moving``. A positive gap is a lower bound of the true distance, so moving ``moving``
        by ``d - gap`` along ``axis`` always leaves the two at least ``d`` apart.
    """
    a = np.asarray(moving, dtype=float)
    b = np.asarray(fixed, dtype=float)
    edges = np.concatenate([np.roll(a, -1, axis=0) - a, np.roll(b, -1, axis=0) - b])
    norm = np.hypot(edges[:, 0], edges[:, 1])
    keep = norm > 1e-12
    axes = np.stack([edges[keep, 1], -edges[keep, 0]], axis=1) / norm[keep, None]  # (K, 2)
    pa, pb = a @ axes.T, b @ axes.T  # (N, K), (M, K)
    forward = pa.min(axis=0) - pb.max(axis=0)  # gap with ``moving`` on the +axis side
    backward = pb.min(axis=0) - pa.max(axis=0)
    i, j = int(np.argmax(forward)), int(np.argmax(backward))
    if forward[i] >= backward[j]:
        return float(forward[i]), axes[i]
    return float(backward[j]), -axes[j]


def sole_rectangle(
    half_length: float, half_width: float, order: Sequence[tuple[int, int]] = CLOCKWISE_CORNERS
) -> NDArray[np.float64]:
    """(4, 3) corners ``(sx · half_length, sy · half_width, 0)`` of a sole rectangle in its own frame (m).

    ``order``: the (sx, sy) sign pairs, one per corner (default ``CLOCKWISE_CORNERS``).
    """
    return np.array([[sx * half_length, sy * half_width, 0.0] for sx, sy in order])


def sole_corners(pose: NDArray[np.float64], half_length: float, half_width: float) -> NDArray[np.float64]:
    """(4, 2) ground projection of a sole rectangle's corners (clockwise), given the sole's (4, 4) pose."""
    world = sole_rectangle(half_length, half_width) @ pose[:3, :3].T + pose[:3, 3]
    return world[:, :2]
