"""Small geometric helpers of the solver: frames from keypoints, support polygons."""

from __future__ import annotations

import numpy as np
from numpy.typing import NDArray


def frame_from_points(left: NDArray, right: NDArray, low: NDArray, high: NDArray) -> NDArray[np.float64]:
    """(3, 3) rotation with z along low->high, y along right->left (made orthogonal), x = y × z.

    Used for the pelvis (hips + spine) and torso (shoulders + neck) orientation targets; the robot's
    base and torso frames follow the same convention (x forward, y left, z up).
    """
    # Called for every frame: plain dot products and the cross product written out (np.cross and
    # np.linalg.norm cost more in argument handling than in arithmetic on 3-vectors).
    z = np.asarray(high, dtype=float) - np.asarray(low, dtype=float)
    z /= max(float(np.sqrt(z @ z)), 1e-9)
    y = np.asarray(left, dtype=float) - np.asarray(right, dtype=float)
    y -= (y @ z) * z
    ny = float(np.sqrt(y @ y))
    if ny < 1e-9:
        y = np.array([0.0, 1.0, 0.0]) - z[1] * z
        ny = float(np.sqrt(y @ y))
    y /= ny
    out = np.empty((3, 3))
    out[0, 0] = y[1] * z[2] - y[2] * z[1]
    out[1, 0] = y[2] * z[0] - y[0] * z[2]
    out[2, 0] = y[0] * z[1] - y[1] * z[0]
    out[:, 1] = y
    out[:, 2] = z
    return out


def yaw_rotation(rot: NDArray) -> NDArray[np.float64]:
    """(3, 3) rotation about z with the yaw of ``rot``'s x axis (a flat foot keeps its heading)."""
    yaw = np.arctan2(rot[1, 0], rot[0, 0])
    c, s = np.cos(yaw), np.sin(yaw)
    return np.array([[c, -s, 0.0], [s, c, 0.0], [0.0, 0.0, 1.0]])


def sole_corners(pose: NDArray, half_length: float, half_width: float) -> NDArray[np.float64]:
    """(4, 2) ground projection of a sole rectangle's corners, given the sole's (4, 4) pose."""
    local = np.array(
        [[half_length, half_width, 0.0], [half_length, -half_width, 0.0], [-half_length, -half_width, 0.0], [-half_length, half_width, 0.0]]
    )
    world = local @ pose[:3, :3].T + pose[:3, 3]
    return world[:, :2]


def convex_polygon_clockwise(points: NDArray) -> list[NDArray[np.float64]]:
    """Convex hull of (N, 2) points as a clockwise list of (2,) vertices (placo's convention)."""
    # Monotone chain on Python tuples: a few corners per call, where numpy's per-element access
    # costs more than the arithmetic (same points, same order, same result as on arrays).
    pts = sorted(set(map(tuple, np.round(np.asarray(points, dtype=float), 12).tolist())))
    if len(pts) < 3:
        return [np.array(p) for p in pts]

    def cross(o: tuple[float, ...], a: tuple[float, ...], b: tuple[float, ...]) -> float:
        return (a[0] - o[0]) * (b[1] - o[1]) - (a[1] - o[1]) * (b[0] - o[0])

    lower: list[tuple[float, ...]] = []
    for p in pts:
        while len(lower) >= 2 and cross(lower[-2], lower[-1], p) <= 0:
            lower.pop()
        lower.append(p)
    upper: list[tuple[float, ...]] = []
    for p in reversed(pts):
        while len(upper) >= 2 and cross(upper[-2], upper[-1], p) <= 0:
            upper.pop()
        upper.append(p)
    ccw = lower[:-1] + upper[:-1]
    return [np.array(p) for p in ccw[::-1]]


def point_in_convex_polygon(point: NDArray, polygon_cw: list[NDArray], margin: float = 0.0) -> bool:
    """Whether a (2,) point lies inside a clockwise convex polygon, at least ``margin`` from its edges."""
    n = len(polygon_cw)
    if n < 3:
        return False
    for i in range(n):
        a, b = polygon_cw[i], polygon_cw[(i + 1) % n]
        edge = b - a
        # For a clockwise polygon the interior is on the right of each edge.
        cross = edge[0] * (point[1] - a[1]) - edge[1] * (point[0] - a[0])
        if cross / max(np.linalg.norm(edge), 1e-12) > -margin:
            return False
    return True


def separation(moving: NDArray, fixed: NDArray) -> tuple[float, NDArray[np.float64]]:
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


def segment_closest_points(
    p1: NDArray, q1: NDArray, p2: NDArray, q2: NDArray
) -> tuple[NDArray[np.float64], NDArray[np.float64]]:
    """Closest points of segments [p1, q1] and [p2, q2], element by element.

    Args:
        p1, q1: (..., 3) end points of the first segments (m).
        p2, q2: (..., 3) end points of the second segments (m), same shape.

    Returns:
        ``(on_first, on_second)``, each (..., 3): a closest pair of points (m); a segment may be
        a point. As in Ericson, *Real-Time Collision Detection* §5.1.9: the unconstrained lines'
        closest points, clamped to the first segment, the second's parameter recomputed from it
        and clamped, and the first's recomputed once more.
    """
    d1, d2, r = q1 - p1, q2 - p2, p1 - p2
    a = np.einsum("...i,...i->...", d1, d1)
    e = np.einsum("...i,...i->...", d2, d2)
    b = np.einsum("...i,...i->...", d1, d2)
    c = np.einsum("...i,...i->...", d1, r)
    f = np.einsum("...i,...i->...", d2, r)
    eps = 1e-18
    a_ok, e_ok = a > eps, e > eps
    safe_a, safe_e = np.where(a_ok, a, 1.0), np.where(e_ok, e, 1.0)
    denom = a * e - b * b
    # s on the first segment: from the lines' closest points (parallel lines: s = 0).
    s = np.where(denom > eps * np.maximum(a * e, eps), (b * f - c * e) / np.where(denom > 0, denom, 1.0), 0.0)
    s = np.where(e_ok, s, -c / safe_a)  # the second segment a point: closest s to it
    s = np.where(a_ok, np.clip(s, 0.0, 1.0), 0.0)
    t = np.where(e_ok, (b * s + f) / safe_e, 0.0)
    # t outside [0, 1]: clamp it and recompute s for the clamped t.
    t_c = np.clip(t, 0.0, 1.0)
    s = np.where((t != t_c) & a_ok, np.clip((b * t_c - c) / safe_a, 0.0, 1.0), s)
    return p1 + s[..., None] * d1, p2 + t_c[..., None] * d2


def segment_segment_distance(p1: NDArray, q1: NDArray, p2: NDArray, q2: NDArray) -> NDArray[np.float64]:
    """(...,) smallest distances between segments [p1, q1] and [p2, q2], each (..., 3) (m); see
    ``segment_closest_points``."""
    on_first, on_second = segment_closest_points(p1, q1, p2, q2)
    diff = on_first - on_second
    return np.sqrt(np.einsum("...i,...i->...", diff, diff))
