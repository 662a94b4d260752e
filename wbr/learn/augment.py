"""Training-time augmentation of the human windows: mirroring, synthetic bodies, pose-estimator corruption.

The learned prior reads whatever clip the user gives it, and the clips a learned prior is for are
those copying fails on: pose-estimation output (jitter, lost samples, arms swapped, an occluded
arm). So the encoder is trained as a denoiser: a human window is drawn, mirrored (probability 1/2),
put on a synthetic body, and a corrupted copy of it (``wbr.corrupt.corrupt_positions``, the very
corruption ``wbr eval --corrupt`` applies, with parameters drawn per window) is the network's
input, while the reconstruction target and the discriminator's real sample stay the clean window.
Both are built with ``features_from_positions``, the function inference uses, so training sees
what inference sees. Heading needs no augmentation: the representation is in the heading frame.
"""

from __future__ import annotations

import dataclasses
from collections.abc import Sequence
from dataclasses import dataclass

import numpy as np
import torch
from numpy.typing import NDArray

from wbr.corrupt import ARMS, CorruptionConfig, corrupt_positions
from wbr.learn.config import AugmentConfig
from wbr.learn.features import body_scale_m, features_from_positions, pose_from_directions, safe_normalize
from wbr.learn.model import compose_one
from wbr.skeleton import BONES, CANONICAL_JOINTS

_PARENTS = [b[0] for b in BONES]
_CHILDREN = [b[1] for b in BONES]


def mirror_permutation() -> NDArray[np.int64]:
    """(18,) canonical joint index of each joint's mirror image (left <-> right, others fixed)."""
    index = {n: i for i, n in enumerate(CANONICAL_JOINTS)}

    def other(name: str) -> str:
        if name.startswith("left_"):
            return "right_" + name[5:]
        if name.startswith("right_"):
            return "left_" + name[6:]
        return name

    return np.asarray([index[other(n)] for n in CANONICAL_JOINTS], dtype=np.int64)


_MIRROR = mirror_permutation()


def mirror_positions(positions: NDArray[np.float64]) -> NDArray[np.float64]:
    """(T, 18, 3) motion reflected in the world x-z plane (y -> -y), left and right joints exchanged."""
    out = positions[:, _MIRROR].copy()
    out[..., 1] *= -1.0
    return out


def draw_corruption(rng: np.random.Generator, config: AugmentConfig, frames: int) -> CorruptionConfig:
    """One window's corruption, drawn from ``config`` (its seed drawn from ``rng`` too)."""
    swap = bool(rng.random() < config.swap_prob)
    longest = max(1, min(config.occlusion_frames_max, frames // 2))  # a short window keeps half its frames
    occlude = bool(rng.random() < config.occlusion_prob)
    return CorruptionConfig(
        seed=int(rng.integers(0, 2**31 - 1)),
        jitter_m=float(rng.uniform(0.0, config.jitter_max_m)),
        missing_fraction=float(rng.uniform(0.0, config.missing_max)),
        swap_count=1 if swap else 0,
        swap_frames=int(rng.integers(2, min(config.swap_frames_max, frames) + 1)) if swap else 0,
        occlusion_arm=ARMS[int(rng.integers(0, 2))],
        occlusion_frames=int(rng.integers(min(5, longest), longest + 1)) if occlude else 0,
    )


@dataclass(frozen=True)
class HumanBatch:
    """One batch of human windows.

    Attributes:
        x_input: (B, T, 18, 3) what the encoder reads (corrupted on ``corrupt_fraction`` of the windows).
        x_target: (B, T, 18, 3) the clean windows, in the input's heading frame (reconstruction
            target, and the discriminator's real samples).
        lengths: (B, 17) the synthetic bodies' bone lengths divided by their body scale.
    """

    x_input: torch.Tensor
    x_target: torch.Tensor
    lengths: torch.Tensor


def human_batch(
    rng: np.random.Generator,
    positions: Sequence[NDArray[np.float64]],
    clip_index: NDArray[np.int64],
    start: NDArray[np.int64],
    lengths_m: NDArray[np.float64],
    window: int,
    fps: float,
    scale: tuple[float, float],
    config: AugmentConfig,
) -> HumanBatch:
    """A batch of human windows, each mirrored, resized and corrupted as ``config`` draws.

    Args:
        rng: the step's generator.
        positions: (T_c, 18, 3) world positions (metres) of each training clip.
        clip_index: (B,) clip of each window; ``start``: (B,) its first frame.
        lengths_m: (B, 17) bone lengths of each window's clip (metres).
        window: frames per window.
        fps: frame rate.
        scale: per-bone scale range of the synthetic bodies (``sample_bodies``).
        config: the augmentation.
    """
    # Imported here: wbr.learn.dataset imports the pipeline, which the features need not.
    from wbr.learn.dataset import sample_bodies

    new_l = sample_bodies(rng, lengths_m, scale)
    x_in, x_tg, l_norm = [], [], []
    for i, (ci, s) in enumerate(zip(clip_index, start)):
        p = np.asarray(positions[int(ci)][int(s) : int(s) + window], dtype=np.float64)
        if config.mirror and rng.random() < 0.5:
            p = mirror_positions(p)
        h_src = float(body_scale_m(lengths_m[i]))
        h_new = float(body_scale_m(new_l[i]))
        dirs = safe_normalize(p[:, _CHILDREN] - p[:, _PARENTS])
        body = pose_from_directions(dirs, new_l[i]) + (h_new / h_src) * p[:, :1]
        seen = body
        if config.corrupts and rng.random() < config.corrupt_fraction:
            drawn = draw_corruption(rng, config, window)
            try:
                seen = corrupt_positions(body, drawn)[0]
            except ValueError:  # lost samples and the occlusion hid one joint on every frame of a short window
                seen = corrupt_positions(body, dataclasses.replace(drawn, missing_fraction=0.0))[0]
        f_in = features_from_positions(seen, fps)
        f_tg = features_from_positions(body, fps, yaw=f_in.yaw)
        x_in.append(compose_one(f_in.directions, f_in.lengths_m / body_scale_m(f_in.lengths_m), f_in.root))
        l_norm.append(new_l[i] / h_new)
        x_tg.append(compose_one(f_tg.directions, l_norm[-1], f_tg.root))
    return HumanBatch(torch.cat(x_in), torch.cat(x_tg), torch.as_tensor(np.asarray(l_norm), dtype=torch.float32))

