"""Human clip ``.npz`` reader and writer (layout in docs/design.md, "File formats")."""

from __future__ import annotations

import os
from pathlib import Path

import numpy as np

from wbr.errors import ClipFormatError
from wbr.io.atomic import atomic_open
from wbr.io.npz import npz_errors, require_keys
from wbr.types import HumanClip

REQUIRED_KEYS = ("positions", "joint_names", "parents", "fps")


def validate_clip(clip: HumanClip, where: str) -> HumanClip:
    """Check shapes and values of a clip; raise ``ClipFormatError`` naming ``where`` and the field."""
    pos = clip.positions
    if pos.ndim != 3 or pos.shape[2] != 3:
        raise ClipFormatError(f"{where}: field 'positions' must have shape (T, J, 3), found {pos.shape}")
    t, j, _ = pos.shape
    if t < 2:
        raise ClipFormatError(f"{where}: field 'positions' has {t} frame(s); a clip needs at least 2 frames")
    if j < 1:
        raise ClipFormatError(f"{where}: field 'positions' has no joints")
    if len(clip.joint_names) != j:
        raise ClipFormatError(
            f"{where}: field 'joint_names' has {len(clip.joint_names)} names, expected {j} (positions' J)"
        )
    if not np.all(np.isfinite(pos)):
        t_bad, j_bad = (int(v) for v in np.argwhere(~np.isfinite(pos))[0][:2])
        raise ClipFormatError(
            f"{where}: field 'positions' at frame {t_bad}, joint '{clip.joint_names[j_bad]}' is "
            f"{pos[t_bad, j_bad].tolist()} (not finite); {int((~np.isfinite(pos)).any(axis=-1).sum())} "
            "sample(s) in all are NaN or infinite"
        )
    if clip.parents.shape != (j,):
        raise ClipFormatError(f"{where}: field 'parents' must have shape ({j},), found {clip.parents.shape}")
    if np.sum(clip.parents < 0) != 1 or np.any(clip.parents >= j):
        raise ClipFormatError(f"{where}: field 'parents' must hold one root (-1) and indices below {j}")
    if not np.isfinite(clip.fps) or clip.fps <= 0:
        raise ClipFormatError(f"{where}: field 'fps' must be a finite number > 0, found {clip.fps}")
    return clip


def load_clip_npz(path: str | os.PathLike[str]) -> HumanClip:
    """Read a human clip ``.npz``.

    Raises:
        ClipFormatError: the file is unreadable, misses a key, or has wrong shapes or values.
    """
    where = str(path)
    with npz_errors(where, ClipFormatError, "npz clip"), np.load(path, allow_pickle=False) as data:
        require_keys(data, REQUIRED_KEYS, where, ClipFormatError, "a clip npz")
        positions = np.asarray(data["positions"], dtype=np.float64)
        names = tuple(str(n) for n in np.atleast_1d(data["joint_names"]))
        parents = np.asarray(data["parents"]).astype(np.int64).reshape(-1)
        fps_arr = np.asarray(data["fps"], dtype=np.float64)
        if fps_arr.size != 1:
            raise ClipFormatError(f"{where}: field 'fps' must be a scalar, found shape {fps_arr.shape}")
        skeleton = str(data["skeleton"]) if "skeleton" in data.files else "unknown"
        source = str(data["source"]) if "source" in data.files else ""
    clip = HumanClip(positions, names, parents, float(fps_arr.reshape(())), skeleton, source)
    return validate_clip(clip, where)


def save_clip_npz(clip: HumanClip, path: str | os.PathLike[str]) -> Path:
    """Write a human clip ``.npz`` atomically. Returns the path written."""
    validate_clip(clip, str(path))
    with atomic_open(path, "wb") as fh:
        np.savez_compressed(
            fh,
            positions=clip.positions.astype(np.float32),
            joint_names=np.array(clip.joint_names),
            parents=clip.parents.astype(np.int64),
            fps=np.float64(clip.fps),
            skeleton=np.array(clip.skeleton),
            source=np.array(clip.source),
        )
    return Path(path)
