"""Capsules around point sets, and point/segment and segment/segment distances.

A capsule is the set of points within ``radius`` of the segment [a, b]. The solver and the
refinement bound each link's collision hulls by a fitted capsule: a capsule is convex, so one that
contains a hull's vertices contains the hull, and keeping capsules apart keeps the hulls apart.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np
from numpy.typing import NDArray


@dataclass(frozen=True)
class Capsule:
    """A capsule: segment from ``a`` to ``b`` (metres, in the link frame) swept by ``radius``."""

    a: NDArray[np.float64]
    b: NDArray[np.float64]
    radius: float

    def contains(self, points: NDArray[np.float64], tol: float = 1e-9) -> bool:
        """Whether every point of (N, 3) ``points`` lies inside the capsule."""
        return bool(np.all(segment_distance(points, self.a, self.b) <= self.radius + tol))


def segment_distance(points: NDArray[np.float64], a: NDArray[np.float64], b: NDArray[np.float64]) -> NDArray[np.float64]:
    """(N,) distances of (N, 3) points to the segment [a, b] (m)."""
    ab = b - a
    denom = float(ab @ ab)
    t = np.zeros(len(points)) if denom < 1e-18 else np.clip((points - a) @ ab / denom, 0.0, 1.0)
    return np.linalg.norm(points - (a + t[:, None] * ab), axis=1)


def fit_capsule(points: NDArray[np.float64]) -> Capsule:
    """Smallest capsule along the principal axis of ``points`` (N, 3) that contains them all.

    The axis is the principal direction; the radius is the largest radial distance (or 1.1 or
    1.25 times it, whichever gives the smallest volume); each end of the segment is pulled in as
    far as the points allow (a point at axial t and radial r needs the end within sqrt(R² - r²)
    of t), so the capsule is exact for the axis and radius chosen.
    """
    p = np.asarray(points, dtype=np.float64)
    c = p.mean(axis=0)
    _, _, vt = np.linalg.svd(p - c, full_matrices=False)
    axis = vt[0]
    t = (p - c) @ axis
    radial = np.linalg.norm((p - c) - t[:, None] * axis, axis=1)
    best: Capsule | None = None
    best_volume = np.inf
    for grow in (1.0, 1.1, 1.25):
        r = float(radial.max()) * grow + 1e-6
        slack = np.sqrt(np.maximum(r * r - radial**2, 0.0))
        lo, hi = float(np.min(t + slack)), float(np.max(t - slack))
        if lo > hi:
            mid = 0.5 * (lo + hi)
            lo = hi = mid
            r = float(np.max(np.hypot(t - mid, radial))) + 1e-6
        cap = Capsule(c + lo * axis, c + hi * axis, r)
        volume = np.pi * r * r * (hi - lo) + 4.0 / 3.0 * np.pi * r**3
        if best is None or volume < best_volume:
            best, best_volume = cap, volume
    assert best is not None
    return best


def segment_closest_points(
    p1: NDArray[np.float64], q1: NDArray[np.float64], p2: NDArray[np.float64], q2: NDArray[np.float64]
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


def segment_segment_distance(
    p1: NDArray[np.float64], q1: NDArray[np.float64], p2: NDArray[np.float64], q2: NDArray[np.float64]
) -> NDArray[np.float64]:
    """(...,) smallest distances between segments [p1, q1] and [p2, q2], each (..., 3) (m); see
    ``segment_closest_points``."""
    on_first, on_second = segment_closest_points(p1, q1, p2, q2)
    diff = on_first - on_second
    return np.sqrt(np.einsum("...i,...i->...", diff, diff))
