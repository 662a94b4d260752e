"""Joint positions already computed: SMPL joints (24, or the 22 body joints) and pose-estimator
keypoints (COCO-17, Human3.6M-17).

A keypoint file is an ``.npz`` with ``keypoints`` (T, J, 3) or (T, J, 4) (the 4th channel a
per-joint confidence), optionally ``confidence`` (T, J), ``fps`` and ``layout`` (one of
:data:`LAYOUT_NAMES`), or a bare ``.npy`` array (then ``--skeleton`` and ``--fps`` say what it is).
Each layout lists its joint names and how the canonical joints it lacks are made
(:data:`SYNTHESIS_RULES`, the table in docs/formats.md):

- ``pelvis`` (COCO): midpoint of the hips;
- ``neck`` (COCO): midpoint of the shoulders (the neck base is at shoulder height, as in every
  preset); Human3.6M: its thorax joint;
- ``spine`` (chest; COCO and Human3.6M): pelvis + 2/3 (neck - pelvis), where SMPL's spine3 sits;
- ``head``: COCO the midpoint of the ears; Human3.6M the midpoint of nose and head top;
- ``left_toe`` / ``right_toe`` (neither layout has toes): ankle + 0.30 l f - 0.10 l e_z, with l
  that leg's knee-ankle length and f the pelvis' horizontal forward direction
  ((left_hip - right_hip) x e_z, normalised): a foot of 0.3 shin lengths pointing where the hips face.

Low-confidence samples (below ``min_confidence``) and non-finite samples that come with a
confidence channel are treated as missing and filled over time: linearly between the nearest
confident frames of that joint, held constant before the first and after the last. A joint that is
never confident is an error naming it.

Axes: ``up`` names the file's convention and is turned into wbr's z up (a proper rotation, so
left stays left): ``z`` (world frames: Human3.6M ground truth, AMASS), ``y`` (y up, x right,
z towards the viewer: OpenGL, SMPL fits), ``y-down`` (camera frames: x right, y down, z forward,
what monocular estimators output; up = -y, forward = z).
"""

from __future__ import annotations

import logging
import os
from collections.abc import Callable
from dataclasses import dataclass
from pathlib import Path

import numpy as np
from numpy.typing import NDArray

from wbr.errors import ClipFormatError, UnknownJointError
from wbr.io.npz import npz_errors
from wbr.io.sanity import check_positions
from wbr.skeleton import CANONICAL_JOINTS, CANONICAL_PARENTS
from wbr.types import HumanClip

log = logging.getLogger(__name__)

#: SMPL's 24 body joints in model order (also the first 22 of SMPL-H and SMPL-X).
SMPL24_JOINTS: tuple[str, ...] = (
    "pelvis", "left_hip", "right_hip", "spine1", "left_knee", "right_knee", "spine2", "left_ankle",
    "right_ankle", "spine3", "left_foot", "right_foot", "neck", "left_collar", "right_collar", "head",
    "left_shoulder", "right_shoulder", "left_elbow", "right_elbow", "left_wrist", "right_wrist",
    "left_hand", "right_hand",
)  # fmt: skip
SMPL24_PARENTS: tuple[int, ...] = (-1, 0, 0, 0, 1, 2, 3, 4, 5, 6, 7, 8, 9, 9, 9, 12, 13, 14, 16, 17, 18, 19, 20, 21)

#: COCO-17 keypoints (MS COCO, ViTPose, RTMPose, MMPose "coco" 3-D lifts).
COCO17_JOINTS: tuple[str, ...] = (
    "nose", "left_eye", "right_eye", "left_ear", "right_ear", "left_shoulder", "right_shoulder",
    "left_elbow", "right_elbow", "left_wrist", "right_wrist", "left_hip", "right_hip", "left_knee",
    "right_knee", "left_ankle", "right_ankle",
)  # fmt: skip

#: Human3.6M 17 joints in the order of VideoPose3D, MotionBERT and most 3-D lifting models.
H36M17_JOINTS: tuple[str, ...] = (
    "hip", "right_hip", "right_knee", "right_ankle", "left_hip", "left_knee", "left_ankle", "spine",
    "thorax", "nose", "head_top", "left_shoulder", "left_elbow", "left_wrist", "right_shoulder",
    "right_elbow", "right_wrist",
)  # fmt: skip

#: A foot is this many knee-ankle lengths long (ankle to ball of the foot), the ball this many lower.
TOE_FORWARD_PER_SHIN = 0.30
TOE_DOWN_PER_SHIN = 0.10
#: The chest joint sits this far from the pelvis towards the neck base.
SPINE_FRACTION = 2.0 / 3.0
#: Default confidence below which a keypoint sample is treated as missing.
DEFAULT_MIN_CONFIDENCE = 0.3
#: Axis conventions ``up`` accepts, each as the rotation taking file axes to wbr's (z up).
AXIS_ROTATIONS: dict[str, NDArray[np.float64]] = {
    "z": np.eye(3),
    "y": np.array([[1.0, 0.0, 0.0], [0.0, 0.0, -1.0], [0.0, 1.0, 0.0]]),
    "y-down": np.array([[1.0, 0.0, 0.0], [0.0, 0.0, 1.0], [0.0, -1.0, 0.0]]),
}
UP_AXES: tuple[str, ...] = tuple(AXIS_ROTATIONS)

Rule = Callable[[NDArray[np.float64]], NDArray[np.float64]]


@dataclass(frozen=True)
class KeypointLayout:
    """A joint-position layout and how each canonical joint is read or made from it.

    Attributes:
        name: layout name (``--skeleton`` value).
        description: where the layout comes from.
        joints: (J,) joint names in file order.
        default_up: the axis convention files of this layout usually have (see :data:`UP_AXES`).
        rules: canonical joint name -> (text of the rule, function of the (T, J, 3) positions
            returning (T, 3)); the text is what docs/formats.md shows.
        sources: canonical joint name -> layout joints the rule reads (for confidence and errors).
    """

    name: str
    description: str
    joints: tuple[str, ...]
    default_up: str
    rules: dict[str, tuple[str, Rule]]
    sources: dict[str, tuple[str, ...]]


def _forward(p: NDArray[np.float64], left_hip: int, right_hip: int) -> NDArray[np.float64]:
    """(T, 3) horizontal unit forward direction of the hips, (left - right) x e_z."""
    across = p[:, left_hip] - p[:, right_hip]
    f = np.stack([across[:, 1], -across[:, 0], np.zeros(len(p))], axis=1)
    n = np.linalg.norm(f, axis=1, keepdims=True)
    return np.where(n > 1e-9, f / np.maximum(n, 1e-9), np.array([1.0, 0.0, 0.0]))


def _toe(p: NDArray[np.float64], knee: int, ankle: int, lh: int, rh: int) -> NDArray[np.float64]:
    shin = np.linalg.norm(p[:, knee] - p[:, ankle], axis=1, keepdims=True)
    down = np.array([0.0, 0.0, 1.0])
    return p[:, ankle] + TOE_FORWARD_PER_SHIN * shin * _forward(p, lh, rh) - TOE_DOWN_PER_SHIN * shin * down


def _mid(a: int, b: int) -> Rule:
    return lambda p: 0.5 * (p[:, a] + p[:, b])


def _copy(a: int) -> Rule:
    return lambda p: p[:, a]


def _build(
    name: str, description: str, joints: tuple[str, ...], default_up: str, spec: dict[str, tuple[str, ...]]
) -> KeypointLayout:
    """A layout from ``spec``: canonical joint -> ("copy", j) | ("mid", a, b) | ("spine", pelvis
    joints..., neck joints...) (as many of each) | ("toe", knee, ankle, left_hip, right_hip)."""
    idx = {n: i for i, n in enumerate(joints)}
    rules: dict[str, tuple[str, Rule]] = {}
    sources: dict[str, tuple[str, ...]] = {}
    for canon in CANONICAL_JOINTS:
        kind, *args = spec[canon]
        ids = [idx[a] for a in args]
        if kind == "copy":
            rules[canon] = (f"{args[0]}", _copy(ids[0]))
        elif kind == "mid":
            rules[canon] = (f"midpoint of {args[0]} and {args[1]}", _mid(ids[0], ids[1]))
        elif kind == "spine":
            half = len(ids) // 2  # (pelvis joints, neck joints): 2 + 2 for COCO, 1 + 1 for Human3.6M
            pel, nk = ids[:half], ids[half:]
            pel_txt = "midpoint of the hips" if len(pel) == 2 else args[0]
            neck_txt = "midpoint of the shoulders" if len(nk) == 2 else args[-1]

            def spine(p: NDArray[np.float64], pel: list[int] = pel, nk: list[int] = nk) -> NDArray[np.float64]:
                pv = p[:, pel].mean(axis=1)
                return pv + SPINE_FRACTION * (p[:, nk].mean(axis=1) - pv)

            rules[canon] = (f"pelvis + 2/3 (neck - pelvis) (pelvis: {pel_txt}; neck: {neck_txt})", spine)
        elif kind == "toe":
            k, a, lh, rh = ids

            def toe(p: NDArray[np.float64], k: int = k, a: int = a, lh: int = lh, rh: int = rh) -> NDArray[np.float64]:
                return _toe(p, k, a, lh, rh)

            rules[canon] = (
                f"{args[1]} + 0.30 l f - 0.10 l e_z (l = |{args[0]} - {args[1]}|, f = hips' forward)",
                toe,
            )
        else:  # pragma: no cover - the specs below use only these kinds
            raise ValueError(kind)
        sources[canon] = tuple(args)
    return KeypointLayout(name, description, joints, default_up, rules, sources)


_SMPL_SPEC: dict[str, tuple[str, ...]] = {c: ("copy", s) for c, s in zip(CANONICAL_JOINTS, (
    "pelvis", "left_hip", "left_knee", "left_ankle", "left_foot", "right_hip", "right_knee", "right_ankle",
    "right_foot", "spine3", "neck", "head", "left_shoulder", "left_elbow", "left_wrist", "right_shoulder",
    "right_elbow", "right_wrist"))}  # fmt: skip

_COCO_SPEC: dict[str, tuple[str, ...]] = {
    "pelvis": ("mid", "left_hip", "right_hip"),
    "spine": ("spine", "left_hip", "right_hip", "left_shoulder", "right_shoulder"),
    "neck": ("mid", "left_shoulder", "right_shoulder"),
    "head": ("mid", "left_ear", "right_ear"),
    "left_toe": ("toe", "left_knee", "left_ankle", "left_hip", "right_hip"),
    "right_toe": ("toe", "right_knee", "right_ankle", "left_hip", "right_hip"),
    **{c: ("copy", c) for c in CANONICAL_JOINTS if c.split("_", 1)[-1] in ("hip", "knee", "ankle", "shoulder",
                                                                            "elbow", "wrist")},
}

_H36M_SPEC: dict[str, tuple[str, ...]] = {
    "pelvis": ("copy", "hip"),
    "spine": ("spine", "hip", "thorax"),
    "neck": ("copy", "thorax"),
    "head": ("mid", "nose", "head_top"),
    "left_toe": ("toe", "left_knee", "left_ankle", "left_hip", "right_hip"),
    "right_toe": ("toe", "right_knee", "right_ankle", "left_hip", "right_hip"),
    **{c: ("copy", c) for c in CANONICAL_JOINTS if c.split("_", 1)[-1] in ("hip", "knee", "ankle", "shoulder",
                                                                            "elbow", "wrist")},
}


LAYOUTS: dict[str, KeypointLayout] = {
    "smpl24": _build("smpl24", "SMPL 24 body joints in model order (joints a SMPL/SMPL-H/SMPL-X fit outputs)",
                     SMPL24_JOINTS, "z", _SMPL_SPEC),
    "smpl22": _build("smpl22", "the 22 SMPL body joints (SMPL-H/SMPL-X body; HumanML3D new_joints, y up, 20 fps)",
                     SMPL24_JOINTS[:22], "y", _SMPL_SPEC),
    "coco17": _build("coco17", "COCO-17 keypoints (nose, eyes, ears, shoulders ... ankles), 3-D lifted",
                     COCO17_JOINTS, "y-down", _COCO_SPEC),
    "h36m17": _build("h36m17", "Human3.6M 17 joints (hip, right_hip ... thorax, nose, head_top ...)",
                     H36M17_JOINTS, "y-down", _H36M_SPEC),
}
LAYOUT_NAMES: tuple[str, ...] = tuple(LAYOUTS)
#: Other names accepted for a layout (the preset name of the SMPL joints, names without the count).
LAYOUT_ALIASES = {"smpl": "smpl24", "coco": "coco17", "h36m": "h36m17", "human36m": "h36m17"}


def get_layout(name: str) -> KeypointLayout:
    """The layout called ``name``.

    Raises:
        UnknownJointError: no such layout.
    """
    layout = LAYOUTS.get(LAYOUT_ALIASES.get(name.lower(), name.lower()))
    if layout is None:
        raise UnknownJointError(f"unknown keypoint layout '{name}'; expected one of {list(LAYOUT_NAMES)}")
    return layout


def fill_low_confidence(
    positions: NDArray[np.float64],
    confidence: NDArray[np.float64],
    min_confidence: float,
    joint_names: tuple[str, ...],
    where: str,
    needed: set[int] | None = None,
) -> tuple[NDArray[np.float64], int]:
    """Replace samples with confidence below ``min_confidence`` by interpolation over time.

    Args:
        positions: (T, J, 3) positions; missing samples may be NaN.
        confidence: (T, J) per-sample confidence (non-finite counts as 0).
        min_confidence: threshold.
        joint_names: (J,) names for the error message.
        where: file name for messages.
        needed: indices of the joints a rule reads; only those must be confident on some frame
            (the others, e.g. COCO's eyes, are left as they are and never read). None: all.

    Returns:
        (filled positions, number of samples filled).

    Raises:
        ClipFormatError: a needed joint is below the threshold on every frame.
    """
    out = np.array(positions, dtype=np.float64)
    conf = np.nan_to_num(np.asarray(confidence, dtype=np.float64), nan=0.0, posinf=0.0, neginf=0.0)
    good = (conf >= min_confidence) & np.isfinite(out).all(axis=-1)
    t = np.arange(out.shape[0], dtype=np.float64)
    filled = 0
    for j in range(out.shape[1]):
        ok = good[:, j]
        if ok.all():
            continue
        if not ok.any():
            if needed is None or j in needed:
                raise ClipFormatError(
                    f"{where}: joint '{joint_names[j]}' has confidence below {min_confidence:g} on every "
                    f"frame (max {conf[:, j].max():.3g}); lower --min-confidence or use a file that tracks it"
                )
            continue
        for axis in range(3):
            out[~ok, j, axis] = np.interp(t[~ok], t[ok], out[ok, j, axis])
        filled += int((~ok).sum())
    return out, filled


def keypoints_to_canonical(
    positions: NDArray[np.floating],
    layout: str | KeypointLayout,
    fps: float,
    where: str,
    *,
    confidence: NDArray[np.floating] | None = None,
    min_confidence: float = DEFAULT_MIN_CONFIDENCE,
    up: str | None = None,
    scale: float = 1.0,
    source: str = "",
) -> HumanClip:
    """Canonical 18-joint positions (metres, z up, not yet grounded) from a keypoint layout.

    Args:
        positions: (T, J, 3) keypoints in file units and axes.
        layout: layout name or object; J must match its joint count.
        fps: frame rate.
        where: file name for messages.
        confidence: (T, J) per-sample confidence, or None (all samples trusted, none may be missing).
        min_confidence: samples below are filled over time (see :func:`fill_low_confidence`).
        up: the file's axis convention (:data:`UP_AXES`); None takes the layout's default.
        scale: metres per file unit.
        source: provenance text for the clip.

    Returns:
        A clip with skeleton "canonical" (ground not yet placed: ``to_canonical`` / the importer does).

    Raises:
        ClipFormatError: wrong shape, non-finite trusted values, a never-confident joint, absurd values.
        UnknownJointError: unknown layout.
    """
    lay = get_layout(layout) if isinstance(layout, str) else layout
    p = np.asarray(positions, dtype=np.float64)
    if p.ndim != 3 or p.shape[2] != 3 or p.shape[1] != len(lay.joints):
        raise ClipFormatError(
            f"{where}: keypoints must have shape (T, {len(lay.joints)}, 3) for layout '{lay.name}', found {p.shape}"
        )
    if p.shape[0] < 2:
        raise ClipFormatError(f"{where}: keypoints have {p.shape[0]} frame(s); a clip needs at least 2 frames")
    if not (np.isfinite(fps) and fps > 0):
        raise ClipFormatError(f"{where}: fps must be a finite number > 0, found {fps} (give --fps)")
    axes = up or lay.default_up
    if axes not in AXIS_ROTATIONS:
        raise ClipFormatError(f"{where}: unknown axis convention '{axes}'; expected one of {list(UP_AXES)}")
    needed = {lay.joints.index(s) for srcs in lay.sources.values() for s in srcs}
    if confidence is not None:
        conf = np.asarray(confidence, dtype=np.float64)
        if conf.shape != p.shape[:2]:
            raise ClipFormatError(f"{where}: confidence must have shape {p.shape[:2]}, found {conf.shape}")
        p, filled = fill_low_confidence(p, conf, min_confidence, lay.joints, where, needed)
        if filled:
            log.info("%s: filled %d low-confidence keypoint sample(s) over time", where, filled)
    used = sorted(needed)
    check_positions(
        p[:, used] * scale, [lay.joints[j] for j in used], where, field="keypoints",
        hint="check the file's unit (--units; Human3.6M and many estimators write millimetres: --units mm)",
    )
    p = np.einsum("ij,tkj->tki", AXIS_ROTATIONS[axes], p * scale)
    canon = np.stack([lay.rules[c][1](p) for c in CANONICAL_JOINTS], axis=1)
    return HumanClip(
        positions=canon,
        joint_names=CANONICAL_JOINTS,
        parents=np.asarray(CANONICAL_PARENTS, dtype=np.int64),
        fps=float(fps),
        skeleton="canonical",
        source=source or f"{Path(where).name} ({lay.name} keypoints)",
    )


@dataclass(frozen=True)
class KeypointFile:
    """What a keypoint file holds, before the layout's rules are applied.

    Attributes:
        positions: (T, J, 3) keypoints in file units and axes.
        confidence: (T, J) confidence, or None.
        fps: frame rate from the file, or None.
        layout: layout name from the file, or None.
    """

    positions: NDArray[np.float64]
    confidence: NDArray[np.float64] | None
    fps: float | None
    layout: str | None


#: Keys a keypoint npz may use for its (T, J, 3|4) array, in the order they are looked for.
KEYPOINT_KEYS = ("keypoints", "keypoints_3d", "joints3d", "joints", "kpts3d")


def is_keypoint_npz(files: list[str]) -> bool:
    """True when an npz's keys look like a keypoint file (and not a wbr clip or an AMASS file)."""
    return any(k in files for k in KEYPOINT_KEYS) and "joint_names" not in files and "poses" not in files


def read_keypoint_file(path: str | os.PathLike[str]) -> KeypointFile:
    """Read a keypoint ``.npz`` or ``.npy`` (never unpickling).

    Raises:
        ClipFormatError: unreadable file, no keypoint array, wrong shapes.
    """
    where = str(path)
    with npz_errors(where, ClipFormatError, "keypoint file"):
        if where.lower().endswith(".npy"):
            arr = np.load(path, allow_pickle=False)
            conf = fps = layout = None
        else:
            with np.load(path, allow_pickle=False) as d:
                key = next((k for k in KEYPOINT_KEYS if k in d.files), None)
                if key is None:
                    raise ClipFormatError(
                        f"{where}: no keypoint array; expected one of {list(KEYPOINT_KEYS)}, found {d.files}"
                    )
                arr = np.asarray(d[key])
                conf = np.asarray(d["confidence"], dtype=np.float64) if "confidence" in d.files else None
                fps = float(np.asarray(d["fps"]).reshape(-1)[0]) if "fps" in d.files else None
                layout = str(np.asarray(d["layout"]).reshape(())) if "layout" in d.files else None
    arr = np.asarray(arr, dtype=np.float64)
    if arr.ndim != 3 or arr.shape[2] not in (3, 4):
        raise ClipFormatError(f"{where}: keypoints must have shape (T, J, 3) or (T, J, 4), found {arr.shape}")
    if arr.shape[2] == 4:
        if conf is not None:
            raise ClipFormatError(f"{where}: confidence given twice (a 4th keypoint channel and 'confidence')")
        conf = arr[..., 3]
        arr = arr[..., :3]
    return KeypointFile(arr, conf, fps, layout)


def layout_for(joint_count: int, named: str | None, where: str) -> KeypointLayout:
    """The layout of a keypoint file: the one named (``--skeleton`` or the file's ``layout``), else by J.

    Raises:
        UnknownJointError: no layout named, and J is ambiguous (17: COCO or Human3.6M) or unknown.
    """
    if named is not None:
        lay = get_layout(named)
        if len(lay.joints) != joint_count:
            raise UnknownJointError(
                f"{where}: layout '{lay.name}' has {len(lay.joints)} joints, the file has {joint_count}"
            )
        return lay
    matches = [lay for lay in LAYOUTS.values() if len(lay.joints) == joint_count]
    if len(matches) == 1:
        return matches[0]
    options = ", ".join(f"{lay.name} ({len(lay.joints)} joints)" for lay in LAYOUTS.values())
    raise UnknownJointError(
        f"{where}: {joint_count} keypoints per frame "
        + ("fit several layouts" if matches else "fit no layout")
        + f"; name it with --skeleton (or a 'layout' key): {options}"
    )
