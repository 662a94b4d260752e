"""The ``learned`` prior: a trained encoder-decoder translates the human motion onto the robot's bones.

This module imports torch; the prior registry (``wbr.priors.registry``) imports it only when the
``learned`` prior is asked for, so ``import wbr`` and the other priors never load torch.
"""

from __future__ import annotations

import logging
from pathlib import Path

import numpy as np
import torch
from numpy.typing import NDArray

from wbr.errors import CheckpointError
from wbr.learn.checkpoint import LoadedModel, load_model
from wbr.learn.features import body_scale_m, features_from_positions, resample, rotate_z
from wbr.learn.model import TEMPORAL_STRIDE, Retargeter, compose_one
from wbr.priors.copy import keypoint_weights
from wbr.priors.registry import LEARNED
from wbr.robot.kinematics import rest_keypoints
from wbr.robot.model import RobotModel
from wbr.skeleton import CANONICAL_JOINTS, bone_lengths, leg_length
from wbr.types import Contacts, HumanClip, Targets

log = logging.getLogger(__name__)

#: Shipped models: ``models/<robot>_<method>`` at the repository root.
MODELS_DIR = Path(__file__).resolve().parents[2] / "models"
DEFAULT_METHOD = "unit"


def default_model_path(robot: str) -> Path:
    """The shipped model for a robot (UNIT variant)."""
    return MODELS_DIR / f"{robot}_{DEFAULT_METHOD}"


class LearnedPrior:
    """Targets from a learned retargeting model (see docs/learned-prior.md).

    The model maps the human's bone directions and root channel to the robot's bone lengths; the
    root is then placed as rotation copy places it (human root position times the robot/human leg
    length ratio) and the pose is turned back to the human's heading.

    Args:
        model_path: a model directory (or its config.json / model.pt); ``None`` picks the shipped
            model of the robot being solved.
        chunk_frames: frames per network call for long clips (windows overlap by 64 frames).
    """

    name = LEARNED

    def __init__(self, model_path: str | Path | None = None, chunk_frames: int = 4096) -> None:
        self.model_path = Path(model_path) if model_path is not None else None
        self.chunk_frames = chunk_frames

    def _load(self, robot: RobotModel) -> LoadedModel:
        path = self.model_path or default_model_path(robot.name)
        key = _checkpoint_key(path)
        loaded = _LOADED.get(key)
        if loaded is None:
            loaded = load_model(path)
            if len(_LOADED) >= 8:
                _LOADED.pop(next(iter(_LOADED)))
            _LOADED[key] = loaded
        if loaded.config.robot != robot.name:
            raise CheckpointError(
                f"{loaded.directory}: model trained for robot {loaded.config.robot!r}, "
                f"asked to retarget to {robot.name!r}"
            )
        return loaded

    def __call__(self, clip: HumanClip, robot: RobotModel, contacts: Contacts) -> Targets:
        """Targets (T, 18, 3), metres, world frame, in the robot's proportions."""
        loaded = self._load(robot)
        rest = rest_keypoints(robot)
        rest_l = bone_lengths(rest)
        drift = float(np.max(np.abs(rest_l / body_scale_m(rest_l) - np.asarray(loaded.target_lengths))))
        if drift > 1e-3:
            log.warning("%s: %s's bone lengths differ from those it was trained on (max %.4f body scales)",
                        loaded.directory, robot.name, drift)
        positions = np.asarray(clip.positions, dtype=np.float64)
        out = retarget_positions(loaded.model, positions, clip.fps, rest, loaded.config.fps, self.chunk_frames)
        return Targets(out, CANONICAL_JOINTS, keypoint_weights(robot), clip.fps, self.name)


#: Checkpoints loaded in this process (``_checkpoint_key`` -> model), so that a batch or an
#: evaluation over many clips loads each once; a checkpoint rewritten on disk has another key.
_LOADED: dict[tuple[object, ...], LoadedModel] = {}


def _checkpoint_key(path: Path) -> tuple[object, ...]:
    """The checkpoint at ``path`` (a model directory or one of its files) as its resolved directory
    and the size and modification time of each of its files."""
    directory = path.resolve() if path.is_dir() else path.resolve().parent
    files = sorted(directory.iterdir()) if directory.is_dir() else []
    return (str(directory), *((f.name, f.stat().st_size, f.stat().st_mtime_ns) for f in files if f.is_file()))


def retarget_positions(
    model: Retargeter,
    positions: NDArray[np.float64],
    fps: float,
    robot_rest: NDArray[np.float64],
    model_fps: float = 30.0,
    chunk_frames: int = 4096,
) -> NDArray[np.float64]:
    """Run a model on a whole clip of any length.

    Args:
        model: a ``wbr.learn.model.Retargeter``.
        positions: (T, 18, 3) canonical human positions (metres, z up, ground z = 0).
        fps: the clip's frame rate.
        robot_rest: (18, 3) robot keypoints in its nominal pose (metres).
        model_fps: the model's frame rate (the clip is resampled to it and back).
        chunk_frames: frames per network call (overlapping chunks for very long clips).

    Returns:
        (T, 18, 3) target positions (metres, world frame).
    """
    t_orig = len(positions)
    work = resample(positions, fps, model_fps) if len(positions) > 1 else positions
    feats = features_from_positions(work, model_fps)
    h_a = float(body_scale_m(feats.lengths_m))
    robot_l = bone_lengths(robot_rest)
    h_b = float(body_scale_m(robot_l))
    t = len(work)
    padded_t = max(TEMPORAL_STRIDE, -(-t // TEMPORAL_STRIDE) * TEMPORAL_STRIDE)
    pad = padded_t - t
    dirs = np.concatenate([feats.directions, np.repeat(feats.directions[-1:], pad, axis=0)])
    root = np.concatenate([feats.root, np.repeat(feats.root[-1:], pad, axis=0)])
    l_b = torch.as_tensor(robot_l / h_b, dtype=torch.float32)[None]
    x = compose_one(dirs, feats.lengths_m / h_a, root)
    with torch.no_grad():
        y = _translate_chunked(model, x, l_b, chunk_frames)[0].double().numpy()[:t]
    rel = y.copy()
    rel[:, 0] = 0.0
    rel = rotate_z(rel * h_b, feats.yaw)
    ratio = leg_length(robot_rest) / leg_length(work)
    out = rel + (work[:, 0] * ratio)[:, None, :]
    if len(out) != t_orig:
        out = resample(out, model_fps, fps)
        out = _fit_length(out, t_orig)
    return out


def _fit_length(p: NDArray[np.float64], t: int) -> NDArray[np.float64]:
    if len(p) >= t:
        return p[:t]
    return np.concatenate([p, np.repeat(p[-1:], t - len(p), axis=0)])


def _translate_chunked(model: Retargeter, x: torch.Tensor, l_b: torch.Tensor, chunk: int) -> torch.Tensor:
    """Fully convolutional: one call for clips up to ``chunk`` frames, else overlapping chunks."""
    t = x.shape[1]
    if t <= chunk:
        return model.translate(x, l_b)
    overlap = 64
    step = chunk - 2 * overlap
    out = torch.empty_like(x)
    for s in range(0, t, step):
        a = max(0, s - overlap)
        b = min(t, s + step + overlap)
        b = a + (b - a) // 8 * 8 if b < t else b
        y = model.translate(x[:, a:b], l_b)
        out[:, s : min(t, s + step)] = y[:, s - a : s - a + min(t, s + step) - s]
    return out
