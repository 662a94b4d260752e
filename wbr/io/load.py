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
from wbr.io.keypoints import (
    DEFAULT_MIN_CONFIDENCE,
    LAYOUT_NAMES,
    is_keypoint_npz,
    keypoints_to_canonical,
    layout_for,
    read_keypoint_file,
)
from wbr.io.npz import npz_errors
from wbr.io.presets import resolve_preset
from wbr.io.sanity import check_positions
from wbr.io.smpl import is_smpl_npz, read_smpl_clip
from wbr.skeleton import CANONICAL_PARENTS, JOINT_INDEX
from wbr.types import HumanClip

log = logging.getLogger(__name__)

__all__ = ["ImportReport", "InputOptions", "import_clip", "load_clip", "to_canonical"]

#: File suffixes load_clip reads.
SUFFIXES = (".bvh", ".npz", ".npy")


@dataclass(frozen=True)
class InputOptions:
    """Importer options for SMPL-family parameter files and keypoint files.

    Attributes:
        body_model: body-model directory for AMASS / SMPL parameters (else ``$WBR_BODY_MODELS``).
        gender: override the gender an AMASS file names ("neutral", "male", "female").
        up: the file's axis convention, "z", "y" or "y-down" (wbr.io.keypoints.UP_AXES); None:
            the format's default (AMASS/SMPL z; COCO-17 and Human3.6M-17 keypoints y-down).
        min_confidence: keypoint samples below this confidence are filled over time.
    """

    body_model: str | None = None
    gender: str | None = None
    up: str | None = None
    min_confidence: float = DEFAULT_MIN_CONFIDENCE


def _npz_kind(where: str) -> str:
    """"clip", "smpl" or "keypoints": what an npz holds, from its keys (nothing is unpickled)."""
    with npz_errors(where, ClipFormatError, "npz"), np.load(where, allow_pickle=False) as d:
        files = list(d.files)
    if is_smpl_npz(files):
        return "smpl"
    if is_keypoint_npz(files):
        return "keypoints"
    return "clip"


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


def _unit_override(units: str | float | None, where: str) -> tuple[float, str] | None:
    """(metres per unit, unit name) of an explicit ``units`` for a file already in metres (npz
    clips, SMPL parameters, keypoints); None for None or "auto" (the file's metres are kept)."""
    if units is None or (isinstance(units, str) and units.lower() == "auto"):
        return None
    return resolve_scale(units, 1.0, where)


def _head_height(clip: HumanClip) -> float:
    return float(np.percentile(clip.positions[:, JOINT_INDEX["head"], 2], 90))


def import_clip(
    path: str | os.PathLike[str],
    *,
    skeleton: str | None = None,
    units: str | float | None = None,
    fps: float | None = None,
    keep_tpose: bool = False,
    inputs: InputOptions | None = None,
) -> ImportReport:
    """Read a clip (BVH, clip npz, AMASS/SMPL npz, keypoint npz/npy) as the canonical skeleton; see :func:`load_clip`."""
    where = str(path)
    suffix = Path(where).suffix.lower()
    opts = inputs or InputOptions()
    if suffix not in SUFFIXES:
        raise ClipFormatError(
            f"{where}: unsupported clip format '{suffix}'; expected one of {list(SUFFIXES)}"
        )
    if fps is not None and not (fps > 0 and math.isfinite(fps)):
        raise ClipFormatError(f"{where}: fps override must be a number > 0, found {fps}")
    kind = "bvh" if suffix == ".bvh" else ("keypoints" if suffix == ".npy" else _npz_kind(where))
    if kind == "clip" and skeleton is not None and skeleton.lower() in LAYOUT_NAMES:
        kind = "keypoints"
    if kind in ("smpl", "keypoints"):
        return _import_computed(where, kind, skeleton, units, fps, opts)
    dropped = 0
    if suffix == ".bvh":
        raw = read_bvh_full(where, units=units, fps=fps, keep_tpose=keep_tpose)
        clip, unit_name, dropped = raw.clip, raw.units, raw.dropped_frames
        body_height = raw.height_m
    else:
        clip = load_clip_npz(where)
        unit_name = "m"
        override = _unit_override(units, where)
        if override is not None:
            scale, unit_name = override
            clip = replace(clip, positions=clip.positions * scale)
        if fps is not None:
            clip = replace(clip, fps=float(fps))
        if not clip.source:
            clip = replace(clip, source=Path(where).name)
        body_height = estimate_height(clip.positions, up_axis=2)
    preset = resolve_preset(clip.joint_names, skeleton, where)
    canonical = to_canonical(clip, preset)
    _check_canonical(canonical, where, dropped)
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


def _check_canonical(clip: HumanClip, where: str, dropped: int = 0) -> None:
    """Far-away joints and impossible bones of a canonical clip are an error naming frame and joint.

    ``dropped`` leading frames were removed (BVH calibration frames): messages count the file's frames.
    """
    check_positions(
        clip.positions, clip.joint_names, where, CANONICAL_PARENTS,
        field="joint positions", hint="check the file's unit (--units)", frame_offset=dropped,
    )


def _import_computed(
    where: str, kind: str, skeleton: str | None, units: str | float | None, fps: float | None, opts: InputOptions
) -> ImportReport:
    """AMASS/SMPL parameters or keypoints -> canonical clip (grounded and checked)."""
    if kind == "smpl":
        if skeleton is not None and skeleton.lower() not in ("smpl", "smpl24"):
            raise ClipFormatError(f"{where}: SMPL-family parameters have the 'smpl' skeleton, not '{skeleton}'")
        raw = read_smpl_clip(where, body_model_dir=opts.body_model, gender=opts.gender, up=opts.up, fps=fps)
        scale, unit_name = 1.0, "m"
        override = _unit_override(units, where)
        if override is not None:
            scale, unit_name = override
            raw = replace(raw, positions=raw.positions * scale)
        check_positions(raw.positions, raw.joint_names, where, raw.parents, field="model joints")
        preset_name = "smpl"
        canonical = to_canonical(raw, "smpl")
        body_height = estimate_height(raw.positions, up_axis=2)
    else:
        data = read_keypoint_file(where)
        layout = layout_for(data.positions.shape[1], skeleton if skeleton else data.layout, where)
        rate = fps if fps is not None else data.fps
        if rate is None:
            raise ClipFormatError(f"{where}: no frame rate in the file ('fps' key): give --fps")
        scale, unit_name = _unit_override(units, where) or (1.0, "m")
        clip = keypoints_to_canonical(
            data.positions, layout, rate, where, confidence=data.confidence,
            min_confidence=opts.min_confidence, up=opts.up, scale=scale,
        )
        preset_name = layout.name
        canonical = to_canonical(clip, "canonical")
        body_height = estimate_height(canonical.positions, up_axis=2)
    _check_canonical(canonical, where)
    report = ImportReport(canonical, preset_name, unit_name, 0, _head_height(canonical), body_height)
    log.info(
        "%s: %d frames at %g fps, %s, body height %.2f m",
        where, canonical.num_frames, canonical.fps, preset_name, body_height,
    )
    return report


def load_clip(
    path: str | os.PathLike[str],
    *,
    skeleton: str | None = None,
    units: str | float | None = None,
    fps: float | None = None,
    keep_tpose: bool = False,
    inputs: InputOptions | None = None,
) -> HumanClip:
    """Load a human clip as the canonical skeleton (18 joints, metres, z up, feet on z = 0).

    Args:
        path: a ``.bvh`` file; a clip ``.npz`` (canonical, or any skeleton with a preset); an AMASS /
            SMPL parameter ``.npz`` (wbr.io.smpl; needs a body model); a keypoint ``.npz`` / ``.npy``
            (SMPL-24, COCO-17, Human3.6M-17: wbr.io.keypoints).
        skeleton: skeleton preset name (wbr.io.presets.PRESET_NAMES) or keypoint layout
            (wbr.io.keypoints.LAYOUT_NAMES); detected from joint names / joint count if None.
        units: BVH length unit: None/"auto" (from body height), "cm", "m", "mm", "inch", "cmu",
            "daz-scaled", or metres per unit. An npz is already in metres: only an explicit unit
            or factor (not "auto") rescales it.
        fps: frame-rate override (BVH headers can be wrong; never guessed).
        keep_tpose: keep a BVH's leading calibration frames (CMU T-pose, 07_12's zero frame, the
            DAZ root-reset frame; see wbr.io.bvh.detect_rest_frames).
        inputs: body model, gender, axis convention and confidence threshold (:class:`InputOptions`).

    Returns:
        Canonical clip; the ground is at z = 0 with the planted feet's lowest joint 2 cm above it
        (wbr.io.canonical.ground_offset); x, y as recorded; ``source`` holds the file name and the
        licence when the skeleton identifies the dataset (CMU acknowledgement, Bandai CC BY-NC).

    Raises:
        ClipFormatError: unreadable or malformed file; a non-finite value, a joint more than
            500 m away or a bone longer than 2 m (the message names the frame and the joint).
        UnknownJointError: joint names match no preset or the named preset's joints are missing.
    """
    return import_clip(path, skeleton=skeleton, units=units, fps=fps, keep_tpose=keep_tpose, inputs=inputs).clip
