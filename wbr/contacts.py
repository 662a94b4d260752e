"""Foot contacts detected from the human clip: height and speed thresholds with hysteresis."""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np
from numpy.typing import NDArray
from scipy.ndimage import gaussian_filter1d, minimum_filter1d, percentile_filter

from wbr.skeleton import JOINT_INDEX, LEFT_FOOT, RIGHT_FOOT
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
        double_support_s: a contact that starts at most ``landing_gap_s`` after the other
            foot's ends, or less than this before it ends, is started this long (s) before it
            ends: a human's heel strikes while the toe is still moving (the speed thresholds
            miss it), and a robot whose landing foot is not down before the other lifts has
            nothing under it for a frame. 0: off (the default; the centroidal balance mode
            turns it on).
        landing_gap_s: the longest gap (s) between two feet's contacts closed that way; longer
            gaps are flights and stay.
        stance_speed_ratio: in fast motion the stance foot rolls from heel to toe and its low
            joint moves at a fraction of the body's speed, over the absolute thresholds: a
            contact also starts below this fraction of the pelvis's horizontal speed (smoothed
            over ``body_speed_s``), and ends only above ``stance_speed_ratio_off`` of it (and
            above ``speed_off_m_s``). 0: off (the default: on the CMU sweep it keeps runs'
            stances longer but costs fidelity, docs/benchmarks.md).
        stance_speed_ratio_off: see ``stance_speed_ratio``.
        body_speed_s: standard deviation (s) of the Gaussian that smooths the pelvis's speed.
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
    double_support_s: float = 0.0
    landing_gap_s: float = 0.035
    stance_speed_ratio: float = 0.0
    stance_speed_ratio_off: float = 0.5
    body_speed_s: float = 0.2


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


def _foot_contacts(pts: NDArray[np.float64], fps: float, cfg: ContactConfig, filtered: bool,
                   body_speed: NDArray[np.float64] | None = None) -> tuple[NDArray[np.bool_], NDArray[np.bool_]]:
    """(T,) contacts of one foot from its (T, 2, 3) ankle and toe positions, and (T,) the frames
    where it may be landing: under ``height_on_m`` above its standing level and slower than
    ``speed_off_m_s`` (a heel strike the contact's speed threshold does not take yet).
    ``body_speed``: (T,) the body's smoothed horizontal speed (m/s), for ``stance_speed_ratio``."""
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
    speed_on: NDArray[np.float64] | float = cfg.speed_on_m_s
    speed_off: NDArray[np.float64] | float = cfg.speed_off_m_s
    if body_speed is not None and cfg.stance_speed_ratio > 0.0:
        speed_on = np.maximum(speed_on, cfg.stance_speed_ratio * body_speed)
        speed_off = np.maximum(speed_off, cfg.stance_speed_ratio_off * body_speed)
    on = (height < cfg.height_on_m) & (speed < speed_on)
    off = (height > cfg.height_off_m) | (speed > speed_off)
    # Where the foot could be landing: low, and slower than a swing (its heel strike).
    landing = (height < cfg.height_on_m) & (speed < cfg.speed_off_m_s)
    return _remove_short(_hysteresis(on, off), max(1, round(cfg.min_duration_s * fps))), landing


def runs(mask: NDArray[np.bool_]) -> list[tuple[int, int]]:
    """[start, end) of every run of True in a (T,) mask."""
    edges = np.flatnonzero(np.diff(np.concatenate([[0], mask.astype(np.int8), [0]])))
    return [(int(a), int(b)) for a, b in zip(edges[::2], edges[1::2])]


def with_double_support(
    left: NDArray[np.bool_],
    right: NDArray[np.bool_],
    left_landing: NDArray[np.bool_],
    right_landing: NDArray[np.bool_],
    fps: float,
    config: ContactConfig,
) -> tuple[NDArray[np.bool_], NDArray[np.bool_]]:
    """The (T,) contacts with each landing started up to ``double_support_s`` before the other
    foot's contact ends (``ContactConfig.double_support_s``; unchanged when it is 0).

    A landing is moved earlier only over frames where that foot may be landing (``*_landing``
    (T,) bool: low and slow, ``_foot_contacts``): the heel strike the speed threshold misses,
    never a foot still in the air or swinging through (a run's flight stays a flight).
    """
    if config.double_support_s <= 0.0:
        return left, right
    overlap = max(1, round(config.double_support_s * fps))
    gap = round(config.landing_gap_s * fps)
    out = [left.copy(), right.copy()]
    landing = (left_landing, right_landing)
    for a in (0, 1):
        b = 1 - a
        for _, end_a in runs(out[a]):
            for start_b, end_b in runs(out[b]):
                # b lands shortly after a lifts, or shortly before, and outlasts it.
                if not (end_a - overlap < start_b <= end_a + gap and end_b > end_a):
                    continue
                t = start_b
                while t > max(0, end_a - overlap) and landing[b][t - 1]:
                    t -= 1
                out[b][t:start_b] = True
    return out[0], out[1]


def _body_speed(clip: HumanClip, cfg: ContactConfig) -> NDArray[np.float64]:
    """(T,) the pelvis's horizontal speed (m/s), Gaussian-smoothed over ``cfg.body_speed_s``: the
    body's travel, not the bob of each stride."""
    pelvis = clip.positions[:, JOINT_INDEX["pelvis"], :2]
    if len(pelvis) < 2:
        return np.zeros(len(pelvis))
    speed = np.linalg.norm(np.gradient(pelvis, 1.0 / clip.fps, axis=0), axis=1)
    return np.asarray(gaussian_filter1d(speed, sigma=max(1.0, cfg.body_speed_s * clip.fps), mode="nearest"), dtype=np.float64)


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
    body = _body_speed(clip, cfg) if cfg.stance_speed_ratio > 0.0 else None
    out, landings = [], []
    for foot in (LEFT_FOOT, RIGHT_FOOT):
        pts = clip.positions[:, list(foot), :]  # (T, 2, 3): ankle, toe
        mask, landing = _foot_contacts(pts, clip.fps, cfg, filtered=False, body_speed=body)
        if max(jitter_m(pts[:, 0, 2]), jitter_m(pts[:, 1, 2])) * clip.fps > cfg.noise_m_s:
            smooth, smooth_landing = _foot_contacts(pts, clip.fps, cfg, filtered=True, body_speed=body)
            if smooth.sum() > 1.5 * mask.sum():
                mask, landing = smooth, smooth_landing
        out.append(mask)
        landings.append(landing)
    left, right = with_double_support(out[0], out[1], landings[0], landings[1], clip.fps, cfg)
    return Contacts(left, right)
