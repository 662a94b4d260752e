"""Resample a human clip to another frame rate (linear interpolation of joint positions)."""

from __future__ import annotations

import dataclasses

import numpy as np

from wbr.errors import ClipFormatError
from wbr.types import HumanClip


def resample_clip(clip: HumanClip, fps: float) -> HumanClip:
    """The clip at ``fps`` frames per second, same duration, positions linearly interpolated.

    Raises:
        ClipFormatError: ``fps`` is not a finite number > 0, or leaves fewer than 2 frames.
    """
    if not np.isfinite(fps) or fps <= 0:
        raise ClipFormatError(f"resample: fps must be a finite number > 0, found {fps}")
    if abs(fps - clip.fps) < 1e-9:
        return clip
    t_old = np.arange(clip.num_frames) / clip.fps
    n_new = int(np.floor(clip.duration_s * fps + 1e-9)) + 1
    if n_new < 2:
        raise ClipFormatError(f"resample: {clip.duration_s:.3f} s at {fps:g} fps leaves {n_new} frame(s); need 2")
    t_new = np.arange(n_new) / fps
    flat = clip.positions.reshape(clip.num_frames, -1)
    out = np.empty((n_new, flat.shape[1]))
    for k in range(flat.shape[1]):
        out[:, k] = np.interp(t_new, t_old, flat[:, k])
    return dataclasses.replace(clip, positions=out.reshape(n_new, *clip.positions.shape[1:]), fps=float(fps))
