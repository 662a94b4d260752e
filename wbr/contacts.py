"""Foot contacts detected from the human clip: height and speed thresholds with hysteresis."""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np
from numpy.typing import NDArray
from scipy.ndimage import minimum_filter1d

from wbr.skeleton import LEFT_FOOT, RIGHT_FOOT
from wbr.types import Contacts, HumanClip


@dataclass(frozen=True)
class ContactConfig:
    """Thresholds of the contact detector.

    A foot is the lower of its ankle and toe joints; heights are taken relative to that joint's
    own standing level (its minimum over a sliding window, so a drifting or tilted recorded floor
    does not hide later contacts) so the ankle's height above the sole does not matter.

    Attributes:
        height_on_m / height_off_m: a contact starts below ``height_on_m`` and ends above ``height_off_m``.
        speed_on_m_s / speed_off_m_s: same for the horizontal speed of the low point (m/s).
        min_duration_s: contacts (and gaps between them) shorter than this are removed.
        max_rest_height_m: cap on the standing level (a clip with the feet always in the air).
        floor_window_s: window of the local floor estimate (s).
    """

    height_on_m: float = 0.03
    height_off_m: float = 0.05
    speed_on_m_s: float = 0.35
    speed_off_m_s: float = 0.6
    min_duration_s: float = 0.08
    max_rest_height_m: float = 0.15
    floor_window_s: float = 1.5


def _hysteresis(on: NDArray[np.bool_], off: NDArray[np.bool_]) -> NDArray[np.bool_]:
    out = np.zeros(len(on), dtype=bool)
    state = False
    for t in range(len(on)):
        state = (not off[t]) if state else bool(on[t])
        out[t] = state
    return out


def _remove_short(mask: NDArray[np.bool_], min_len: int) -> NDArray[np.bool_]:
    m = mask.copy()
    for value in (False, True):  # first fill short gaps, then drop short contacts
        t = 0
        while t < len(m):
            if m[t] == value:
                s = t
                while t < len(m) and m[t] == value:
                    t += 1
                interior = s > 0 and t < len(m)
                if t - s < min_len and (interior or value):
                    m[s:t] = not value
            else:
                t += 1
    return m


def detect_contacts(clip: HumanClip, config: ContactConfig | None = None) -> Contacts:
    """Detect foot contacts of a canonical clip (metres, z up, ground at z = 0).

    Returns:
        Contacts with (T,) bool arrays for the left and right foot.
    """
    cfg = config or ContactConfig()
    p = clip.positions
    dt = 1.0 / clip.fps
    out = []
    for foot in (LEFT_FOOT, RIGHT_FOOT):
        pts = p[:, list(foot), :]  # (T, 2, 3): ankle, toe
        # Standing level of each joint: its lowest height within ±floor_window_s/2 (recorded
        # floors drift and tilt by several cm over a clip), never above the clip-wide level
        # plus max_rest_height_m (a foot held up longer than the window is not standing).
        window = max(1, int(round(cfg.floor_window_s * clip.fps)) | 1)
        local = minimum_filter1d(pts[:, :, 2], size=window, axis=0, mode="nearest")
        global_rest = np.minimum(np.percentile(pts[:, :, 2], 5, axis=0), cfg.max_rest_height_m)
        rest = np.minimum(local, global_rest + cfg.max_rest_height_m)
        rel = pts[:, :, 2] - rest  # height of each joint above its standing level
        low = np.argmin(rel, axis=1)
        height = rel[np.arange(len(rel)), low]
        xy = pts[np.arange(len(rel)), low, :2]
        speed = np.zeros(len(rel))
        vel = np.gradient(pts[:, :, :2], dt, axis=0)
        speed = np.linalg.norm(vel[np.arange(len(rel)), low], axis=1)
        del xy
        on = (height < cfg.height_on_m) & (speed < cfg.speed_on_m_s)
        off = (height > cfg.height_off_m) | (speed > cfg.speed_off_m_s)
        mask = _hysteresis(on, off)
        out.append(_remove_short(mask, max(1, int(round(cfg.min_duration_s * clip.fps)))))
    return Contacts(out[0], out[1])
