"""Fit capsules that contain convex hulls (the solver's fast self-collision shapes)."""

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
    """(N,) distances of (N, 3) points to the segment [a, b]."""
    ab = b - a
    denom = float(ab @ ab)
    t = np.zeros(len(points)) if denom < 1e-18 else np.clip((points - a) @ ab / denom, 0.0, 1.0)
    return np.linalg.norm(points - (a + t[:, None] * ab), axis=1)


def fit_capsule(points: NDArray[np.float64]) -> Capsule:
    """Smallest capsule along the principal axis of ``points`` (N, 3) that contains them all.

    The axis is the principal direction; the radius is the largest radial distance; each end of the
    segment is pulled in as far as the points allow (a point at axial t and radial r needs the end
    within sqrt(R² - r²) of t), so the capsule is exact for the axis and radius chosen.
    """
    p = np.asarray(points, dtype=np.float64)
    c = p.mean(axis=0)
    _, _, vt = np.linalg.svd(p - c, full_matrices=False)
    axis = vt[0]
    t = (p - c) @ axis
    radial = np.linalg.norm((p - c) - t[:, None] * axis, axis=1)
    best: Capsule | None = None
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
