"""Dataset building of the learned prior: corpus loading and caching, robot targets, windows, split.

Builds on ``wbr.learn.features`` (the representation); the robot's keypoint trajectories come from
the whole-body pipeline (``wbr.pipeline.solve_clip``), so this module, unlike the features, imports
the pipeline. Only training imports it.
"""

from __future__ import annotations

import hashlib
import json
import logging
import os
from collections.abc import Sequence
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import numpy as np
from numpy.typing import NDArray

from wbr.errors import ClipFormatError, WbrError
from wbr.io.atomic import atomic_open
from wbr.io.load import load_clip
from wbr.learn.features import REPRESENTATION_VERSION, MotionFeatures, resample
from wbr.pipeline import DEFAULT_BALANCE, DEFAULT_REFINE, solve_clip
from wbr.robot.model import RobotModel
from wbr.skeleton import CANONICAL_JOINTS, CANONICAL_PARENTS, canonical_positions
from wbr.types import HumanClip

log = logging.getLogger(__name__)
#: How the robot windows are made (stored in each checkpoint's metadata): the default pipeline
#: (balance and refinement defaults) with the rotation-copy prior.
ROBOT_SOURCE = f"solver:rotation-copy,balance={DEFAULT_BALANCE},refine={DEFAULT_REFINE}"
#: Bone index pairs (left, right) that share one scale in a synthetic body.
SYMMETRIC_BONES: tuple[tuple[int, int], ...] = ((0, 4), (1, 5), (2, 6), (3, 7), (11, 14), (12, 15), (13, 16))


def sample_bodies(
    rng: np.random.Generator, lengths_m: NDArray[np.floating], scale: tuple[float, float]
) -> NDArray[np.float64]:
    """Synthetic bodies: each bone scaled by U(low, high), left and right bones by the same factor.

    Args:
        rng: the random generator (seeded by the caller).
        lengths_m: (N, 17) source bone lengths (metres).
        scale: (low, high) scale range.

    Returns:
        (N, 17) new bone lengths (metres).
    """
    lengths_m = np.atleast_2d(np.asarray(lengths_m, dtype=np.float64))
    s = rng.uniform(scale[0], scale[1], size=lengths_m.shape)
    for left, right in SYMMETRIC_BONES:
        s[:, right] = s[:, left]
    return lengths_m * s


@dataclass(frozen=True)
class WindowSet:
    """Fixed-length windows of many clips, in the representation.

    Attributes:
        directions: (N, W, 17, 3) float32 unit bone directions.
        root: (N, W, 3) float32 root channel.
        lengths_m: (N, 17) bone lengths of each window's body (metres).
        yaw: (N, W) heading of each frame (rad).
        clip_index: (N,) index of the clip each window comes from.
        start: (N,) first frame of each window in its clip.
    """

    directions: NDArray[np.float32]
    root: NDArray[np.float32]
    lengths_m: NDArray[np.float64]
    yaw: NDArray[np.float32]
    clip_index: NDArray[np.int64]
    start: NDArray[np.int64]

    def __len__(self) -> int:
        return int(self.directions.shape[0])


def make_windows(features: Sequence[MotionFeatures], window: int, stride: int) -> WindowSet:
    """Cut clips into windows of ``window`` frames every ``stride`` frames (shorter clips are skipped)."""
    dirs, roots, lengths, yaws, clips, starts = [], [], [], [], [], []
    for ci, f in enumerate(features):
        t = f.directions.shape[0]
        for s in range(0, t - window + 1, stride):
            dirs.append(f.directions[s : s + window])
            roots.append(f.root[s : s + window])
            lengths.append(f.lengths_m)
            yaws.append(f.yaw[s : s + window])
            clips.append(ci)
            starts.append(s)
    if not dirs:
        raise ClipFormatError(f"no clip has {window} frames: cannot cut training windows")
    return WindowSet(
        np.asarray(dirs, dtype=np.float32),
        np.asarray(roots, dtype=np.float32),
        np.asarray(lengths, dtype=np.float64),
        np.asarray(yaws, dtype=np.float32),
        np.asarray(clips, dtype=np.int64),
        np.asarray(starts, dtype=np.int64),
    )


def split_clips(names: Sequence[str], heldout_fraction: float, seed: int) -> tuple[list[str], list[str]]:
    """Split clip names into (train, held-out), by clip, reproducibly from ``seed``."""
    ordered = sorted(names)
    rng = np.random.default_rng(seed)
    perm = rng.permutation(len(ordered))
    n_held = max(1, round(heldout_fraction * len(ordered))) if len(ordered) > 1 else 0
    held = sorted(ordered[i] for i in perm[:n_held])
    train = sorted(ordered[i] for i in perm[n_held:])
    return train, held


def load_any_clip(path: Path) -> HumanClip:
    """A canonical clip from a BVH or npz file (``wbr.io.load.load_clip``, skeleton preset detected)."""
    return load_clip(path)


CLIP_SUFFIXES = (".bvh", ".npz")


def corpus_files(data_dir: Path) -> list[Path]:
    """Clip files (BVH, npz) directly under ``data_dir``, sorted by name."""
    files = sorted(p for p in Path(data_dir).iterdir() if p.suffix.lower() in CLIP_SUFFIXES)
    if not files:
        raise ClipFormatError(f"{data_dir}: no clip files ({', '.join(CLIP_SUFFIXES)}) found")
    return files


def _cache_key(files: Sequence[Path], extra: str) -> str:
    h = hashlib.sha256(f"v{REPRESENTATION_VERSION}|{extra}".encode())
    for f in files:
        st = f.stat()
        h.update(f"{f.name}|{st.st_size}|{int(st.st_mtime)}".encode())
    return h.hexdigest()[:16]


def load_corpus(
    data_dir: Path, fps: float, cache_dir: Path | None = None, skip_errors: bool = True
) -> dict[str, NDArray[np.float64]]:
    """Canonical positions of every clip of a corpus directory, resampled to ``fps``, cached.

    Args:
        data_dir: directory of BVH or npz clips.
        fps: target frame rate.
        cache_dir: where the converted clips are cached (a ``.npz``); ``None`` disables the cache.
        skip_errors: log and skip clips that fail to load instead of raising.

    Returns:
        clip name (file stem) -> (T, 18, 3) positions (metres, world, z up).
    """
    files = corpus_files(Path(data_dir))
    cache = None
    if cache_dir is not None:
        cache = Path(cache_dir) / f"human_{_cache_key(files, f'{fps}')}.npz"
        if cache.exists():
            with np.load(cache, allow_pickle=False) as z:
                names = json.loads(str(z["names"]))
                return {n: z[f"clip_{i}"] for i, n in enumerate(names)}
    clips: dict[str, NDArray[np.float64]] = {}
    for f in files:
        try:
            clip = load_any_clip(f)
            clips[f.stem] = resample(canonical_positions(clip, str(f)), clip.fps, fps)
        except WbrError as exc:
            if not skip_errors:
                raise
            log.warning("skipping %s: %s", f, exc)
    if cache is not None:
        _save_npz(cache, {"names": np.asarray(json.dumps(list(clips)))} | {
            f"clip_{i}": p for i, p in enumerate(clips.values())
        })
    return clips


def _save_npz(path: Path, arrays: dict[str, Any]) -> None:
    """Write ``arrays`` (name -> array) to a compressed npz, atomically.

    ``Any`` values: numpy's stub checks ``**kwds`` against ``savez_compressed``'s ``allow_pickle: bool``.
    """
    os.makedirs(path.parent, exist_ok=True)
    with atomic_open(path, "wb") as fh:
        np.savez_compressed(fh, **arrays)


def robot_keypoints_cached(
    clips: dict[str, NDArray[np.float64]], robot: RobotModel, fps: float, cache_dir: Path | None
) -> tuple[dict[str, NDArray[np.float64]], str]:
    """Robot keypoint trajectories (T, 18, 3) for each clip, and how they were made.

    Runs the default pipeline (``wbr.pipeline.solve_clip`` with the rotation-copy prior, the default
    balance and the default whole-clip refinement, i.e. what ``wbr solve --prior rotation-copy``
    writes: every kinematic hard constraint held and the centroidal plan's dynamics) and reads back
    the keypoints the robot reached: motion the robot can really execute. Cached per robot, clip
    set, pipeline and representation version.
    """
    source = ROBOT_SOURCE
    name = robot.name
    digest = "|".join(f"{n}:{p.shape}:{float(np.sum(p)):.6f}" for n, p in clips.items())
    key = hashlib.sha256(f"v{REPRESENTATION_VERSION}|{name}|{source}|{fps}|{digest}".encode()).hexdigest()[:16]
    cache = Path(cache_dir) / f"robot_{name}_{key}.npz" if cache_dir is not None else None
    if cache is not None and cache.exists():
        with np.load(cache, allow_pickle=False) as z:
            names = json.loads(str(z["names"]))
            return {n: z[f"clip_{i}"] for i, n in enumerate(names)}, str(z["source"])
    out: dict[str, NDArray[np.float64]] = {}
    for n, p in clips.items():
        clip = HumanClip(
            positions=p, joint_names=CANONICAL_JOINTS, parents=np.array(CANONICAL_PARENTS), fps=fps,
            skeleton="canonical", source=n,
        )
        traj = solve_clip(clip, robot, "rotation-copy")
        out[n] = np.asarray(traj.keypoints, dtype=np.float64)
        log.info("robot windows: %s (%d frames, %s)", n, len(p), source)
    if cache is not None:
        _save_npz(cache, {"names": np.asarray(json.dumps(list(out))), "source": np.asarray(source)} | {
            f"clip_{i}": p for i, p in enumerate(out.values())
        })
    return out, source
