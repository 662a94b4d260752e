"""Foot contacts detected from the human clip: height and speed thresholds with hysteresis."""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np
from numpy.typing import NDArray
from scipy.ndimage import gaussian_filter1d, minimum_filter1d, percentile_filter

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
        noise_m_s: foot-joint jitter (estimated from the clip, see ``jitter_m``) times the frame
            rate, the speed it reads as (m/s), above which the foot trajectories are low-pass
            filtered before the thresholds. Jitter of pose-estimation size (centimetres) reads as
            a speed above ``speed_off_m_s`` and drags the minimum-based standing level below the
            floor, so unfiltered it hides every contact; recorded mocap reads an order of
            magnitude below this threshold, and fast runs, whose swing accelerations read as
            jitter too, are filtered but keep their unfiltered detection (``detect_contacts``).
            A filtered clip's standing level is a low percentile over the window, not its minimum.
        smoothing_s: standard deviation (s) of that filter's Gaussian kernel.
    """

    height_on_m: float = 0.03
    height_off_m: float = 0.05
    speed_on_m_s: float = 0.35
    speed_off_m_s: float = 0.6
    min_duration_s: float = 0.08
    max_rest_height_m: float = 0.15
    floor_window_s: float = 1.5
    noise_m_s: float = 0.15
    smoothing_s: float = 0.05


def jitter_m(z: NDArray[np.float64]) -> float:
    """Robust estimate (m) of white noise on a (T,) trajectory: the median absolute deviation of
    its second differences r_t = z_t - (z_{t-1} + z_{t+1}) / 2 (variance 1.5 σ² for white noise),
    which smooth motion barely contributes to."""
    if len(z) < 3:
        return 0.0
    r = z[1:-1] - 0.5 * (z[:-2] + z[2:])
    return float(np.median(np.abs(r - np.median(r))) / 0.6745 / np.sqrt(1.5))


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


def _foot_contacts(pts: NDArray[np.float64], fps: float, cfg: ContactConfig, filtered: bool) -> NDArray[np.bool_]:
    """(T,) contacts of one foot from its (T, 2, 3) ankle and toe positions."""
    if filtered:
        pts = gaussian_filter1d(pts, sigma=max(1.0, cfg.smoothing_s * fps), axis=0, mode="nearest")
    # Standing level of each joint: its lowest height within ±floor_window_s/2 (recorded
    # floors drift and tilt by several cm over a clip), never above the clip-wide level
    # plus max_rest_height_m (a foot held up longer than the window is not standing).
    window = max(1, round(cfg.floor_window_s * fps) | 1)
    if filtered:  # the minimum of noisy heights sits several of the noise's sigmas under the floor
        local = percentile_filter(pts[:, :, 2], 5, size=(window, 1), mode="nearest")
    else:
        local = minimum_filter1d(pts[:, :, 2], size=window, axis=0, mode="nearest")
    global_rest = np.minimum(np.percentile(pts[:, :, 2], 5, axis=0), cfg.max_rest_height_m)
    rest = np.minimum(local, global_rest + cfg.max_rest_height_m)
    rel = pts[:, :, 2] - rest  # height of each joint above its standing level
    low = np.argmin(rel, axis=1)
    rows = np.arange(len(rel))
    height = rel[rows, low]
    vel = np.gradient(pts[:, :, :2], 1.0 / fps, axis=0)
    speed = np.linalg.norm(vel[rows, low], axis=1)
    on = (height < cfg.height_on_m) & (speed < cfg.speed_on_m_s)
    off = (height > cfg.height_off_m) | (speed > cfg.speed_off_m_s)
    return _remove_short(_hysteresis(on, off), max(1, round(cfg.min_duration_s * fps)))


def detect_contacts(clip: HumanClip, config: ContactConfig | None = None) -> Contacts:
    """Detect foot contacts of a canonical clip (metres, z up, ground at z = 0).

    A foot whose trajectory is jittery (``ContactConfig.noise_m_s``) is detected again on its
    low-pass filtered trajectory, and that detection is kept if it finds half as many contact
    frames again (jitter hid them); a fast run reads as jittery too, and its filtered detection,
    which blurs the short stances away, is not kept.

    Returns:
        Contacts with (T,) bool arrays for the left and right foot.
    """
    cfg = config or ContactConfig()
    out = []
    for foot in (LEFT_FOOT, RIGHT_FOOT):
        pts = clip.positions[:, list(foot), :]  # (T, 2, 3): ankle, toe
        mask = _foot_contacts(pts, clip.fps, cfg, filtered=False)
        if max(jitter_m(pts[:, 0, 2]), jitter_m(pts[:, 1, 2])) * clip.fps > cfg.noise_m_s:
            smooth = _foot_contacts(pts, clip.fps, cfg, filtered=True)
            if smooth.sum() > 1.5 * mask.sum():
                mask = smooth
        out.append(mask)
    return Contacts(out[0], out[1])
