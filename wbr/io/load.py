"""One entry point for human clips: ``load_clip(path)`` -> canonical clip (18 joints, metres, z up)."""

from __future__ import annotations

import logging
import math
import os
from dataclasses import dataclass, replace
from pathlib import Path

import numpy as np

from wbr.errors import ClipFormatError
from wbr.io.bvh import estimate_height, read_bvh_full, resolve_scale
from wbr.io.canonical import to_canonical
from wbr.io.clip_npz import load_clip_npz
from wbr.io.presets import resolve_preset
from wbr.skeleton import JOINT_INDEX
from wbr.types import HumanClip

log = logging.getLogger(__name__)

__all__ = ["ImportReport", "import_clip", "load_clip", "to_canonical"]

#: File suffixes load_clip reads.
SUFFIXES = (".bvh", ".npz")


@dataclass(frozen=True)
class ImportReport:
    """A canonical clip and what the import found.

    Attributes:
        clip: the canonical clip.
        preset: skeleton preset used for the mapping.
        units: unit name or scale used ("auto:cmu", "cm", "x0.5", "m" for npz).
        dropped_frames: leading calibration frames dropped (BVH only).
        height_m: height of the head joint above the floor (metres): the 90th percentile over
            frames of head z, the ground at z = 0.
        body_height_m: body height estimate (metres): median over frames of the vertical extent
            of all joints of the file's skeleton (End Sites included for BVH, so up to the head
            End Site where the skeleton has one); what unit detection uses.
    """

    clip: HumanClip
    preset: str
    units: str
    dropped_frames: int
    height_m: float
    body_height_m: float


def _head_height(clip: HumanClip) -> float:
    return float(np.percentile(clip.positions[:, JOINT_INDEX["head"], 2], 90))


def import_clip(
    path: str | os.PathLike[str],
    *,
    skeleton: str | None = None,
    units: str | float | None = None,
    fps: float | None = None,
    keep_tpose: bool = False,
) -> ImportReport:
    """Read a .bvh or .npz clip and map it to the canonical skeleton; see :func:`load_clip`."""
    where = str(path)
    suffix = Path(where).suffix.lower()
    if suffix not in SUFFIXES:
        raise ClipFormatError(
            f"{where}: unsupported clip format '{suffix}'; expected one of {list(SUFFIXES)}"
        )
    if fps is not None and not (fps > 0 and math.isfinite(fps)):
        raise ClipFormatError(f"{where}: fps override must be a number > 0, found {fps}")
    dropped = 0
    if suffix == ".bvh":
        raw = read_bvh_full(where, units=units, fps=fps, keep_tpose=keep_tpose)
        clip, unit_name, dropped = raw.clip, raw.units, raw.dropped_frames
        body_height = raw.height_m
    else:
        clip = load_clip_npz(where)
        unit_name = "m"
        if units is not None and not (isinstance(units, str) and units.lower() == "auto"):
            scale, unit_name = resolve_scale(units, 1.0, where)
            clip = replace(clip, positions=clip.positions * scale)
        if fps is not None:
            clip = replace(clip, fps=float(fps))
        if not clip.source:
            clip = replace(clip, source=Path(where).name)
        body_height = estimate_height(clip.positions, up_axis=2)
    preset = resolve_preset(clip.joint_names, skeleton, where)
    canonical = to_canonical(clip, preset)
    report = ImportReport(canonical, preset.name, unit_name, dropped, _head_height(canonical), body_height)
    log.info(
        "%s: %d frames at %g fps, preset %s, units %s, body height %.2f m, head height %.2f m",
        where,
        canonical.num_frames,
        canonical.fps,
        preset.name,
        unit_name,
        body_height,
        report.height_m,
    )
    return report


def load_clip(
    path: str | os.PathLike[str],
    *,
    skeleton: str | None = None,
    units: str | float | None = None,
    fps: float | None = None,
    keep_tpose: bool = False,
) -> HumanClip:
    """Load a human clip as the canonical skeleton (18 joints, metres, z up, feet on z = 0).

    Args:
        path: a ``.bvh`` file, or a clip ``.npz`` (canonical, or any skeleton with a preset).
        skeleton: skeleton preset name (wbr.io.presets.PRESET_NAMES); detected from joint names if None.
        units: BVH length unit: None/"auto" (from body height), "cm", "m", "mm", "inch", "cmu",
            "daz-scaled", or metres per unit. An npz is already in metres: only an explicit unit
            or factor (not "auto") rescales it.
        fps: frame-rate override (BVH headers can be wrong; never guessed).
        keep_tpose: keep a BVH's leading calibration frames (CMU T-pose, 07_12's zero frame, the
            DAZ root-reset frame; see wbr.io.bvh.detect_rest_frames).

    Returns:
        Canonical clip; the ground is at z = 0 with the planted feet's lowest joint 2 cm above it
        (wbr.io.canonical.ground_offset); x, y as recorded; ``source`` holds the file name and the
        licence when the skeleton identifies the dataset (CMU acknowledgement, Bandai CC BY-NC).

    Raises:
        ClipFormatError: unreadable or malformed file.
        UnknownJointError: joint names match no preset or the named preset's joints are missing.
    """
    return import_clip(path, skeleton=skeleton, units=units, fps=fps, keep_tpose=keep_tpose).clip
