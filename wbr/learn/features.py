"""Inference features of the learned prior: the motion representation, pure numpy.

Representation (one pose per frame, the canonical 18 joints, all lengths divided by the body scale h):
- bone directions: (T, 17, 3) unit vectors of the 17 bones of ``wbr.skeleton.BONES`` expressed in the
  per-frame heading frame (x forward, y left, z up; yaw from the hips and shoulders);
- root channel: (T, 3) = root horizontal velocity in the heading frame (h per second, forward
  difference) and root height above the ground (h);
- body: (17,) bone lengths in metres; h = ``body_scale_m(lengths)``.
The network input x (B, T, 18, 3) puts the root channel on node 0 (the pelvis, whose root-relative
position is identically zero) and the root-relative joint positions / h on nodes 1..17.

This module imports neither torch nor the pipeline: the learned prior (``wbr.priors.learned``) and
dataset building (``wbr.learn.dataset``) both use it.
"""

from __future__ import annotations

from collections.abc import Sequence
from dataclasses import dataclass

import numpy as np
from numpy.typing import NDArray

from wbr.skeleton import BONES, CANONICAL_JOINTS, JOINT_INDEX

#: Bumped whenever the cached representation changes.
REPRESENTATION_VERSION = 2
NUM_BONES = len(BONES)
_LEG = (1, 2, 5, 6)  # hip-knee, knee-ankle bones of both legs (bone index = child joint - 1)
_TRUNK = (8, 9, 10)  # pelvis-spine, spine-neck, neck-head


def body_scale_m(lengths: NDArray[np.floating]) -> NDArray[np.float64]:
    """Body scale h (metres), the standing-height proxy every length is divided by.

    h = mean leg length (hip-knee + knee-ankle) + pelvis-spine + spine-neck + neck-head.

    Args:
        lengths: (..., 17) bone lengths (metres).

    Returns:
        (...) body scale (metres).
    """
    lengths = np.asarray(lengths, dtype=np.float64)
    leg = lengths[..., list(_LEG)].sum(axis=-1) / 2.0
    return leg + lengths[..., list(_TRUNK)].sum(axis=-1)


def heading_yaw(positions: NDArray[np.floating], smooth: int = 5) -> NDArray[np.float64]:
    """Per-frame heading (rad about z) from the hip and shoulder lines, unwrapped and smoothed.

    A frame whose shoulder line points against its hip line (horizontal dot product < 0: a torso
    turned more than 90° on the pelvis, which no body does, so a pose estimator's left/right
    confusion of the arms) takes its heading from the hips alone: summed, the wider shoulders
    would turn the heading round by half a turn.

    Args:
        positions: (T, 18, 3) canonical positions (metres, z up).
        smooth: moving-average width (frames).

    Returns:
        (T,) yaw of the forward direction (x forward, y left).
    """
    p = np.asarray(positions, dtype=np.float64)
    j = JOINT_INDEX
    hips = p[:, j["left_hip"]] - p[:, j["right_hip"]]
    shoulders = p[:, j["left_shoulder"]] - p[:, j["right_shoulder"]]
    agree = np.sum(hips[:, :2] * shoulders[:, :2], axis=1) >= 0.0
    across = hips + shoulders * agree[:, None]
    yaw = np.unwrap(np.arctan2(-across[:, 0], across[:, 1]))
    if smooth > 1 and len(yaw) > 1:
        pad = smooth // 2
        padded = np.pad(yaw, pad, mode="edge")
        yaw = np.convolve(padded, np.ones(smooth) / smooth, mode="valid")[: len(p)]
    return yaw


def rotate_z(v: NDArray[np.float64], yaw: NDArray[np.float64]) -> NDArray[np.float64]:
    """Rotate (T, ..., 3) vectors by yaw (T,) about z."""
    c, s = np.cos(yaw), np.sin(yaw)
    shape = (-1,) + (1,) * (v.ndim - 2)
    c, s = c.reshape(shape), s.reshape(shape)
    out = v.copy()
    out[..., 0] = c * v[..., 0] - s * v[..., 1]
    out[..., 1] = s * v[..., 0] + c * v[..., 1]
    return out


def safe_normalize(v: NDArray[np.float64], eps: float = 1e-9) -> NDArray[np.float64]:
    """Unit vectors along the last axis; zero vectors stay zero."""
    n = np.linalg.norm(v, axis=-1, keepdims=True)
    return v / np.maximum(n, eps)


@dataclass(frozen=True)
class MotionFeatures:
    """One clip in the learned prior's representation (see the module docstring).

    Attributes:
        directions: (T, 17, 3) unit bone directions in the heading frame.
        root: (T, 3) root velocity (vx, vy in the heading frame, h/s) and root height (h).
        yaw: (T,) heading (rad).
        lengths_m: (17,) bone lengths (metres, median over frames).
        start_m: (3,) root position at frame 0 (metres, world).
        fps: frame rate.
    """

    directions: NDArray[np.float64]
    root: NDArray[np.float64]
    yaw: NDArray[np.float64]
    lengths_m: NDArray[np.float64]
    start_m: NDArray[np.float64]
    fps: float


def features_from_positions(
    positions: NDArray[np.floating], fps: float, yaw: NDArray[np.floating] | None = None
) -> MotionFeatures:
    """The representation of a canonical motion.

    Args:
        positions: (T, 18, 3) canonical joint positions (metres, world frame, z up, ground z = 0).
        fps: frame rate.
        yaw: (T,) heading to express it in (rad); ``None``: the motion's own (``heading_yaw``).
            Training passes the heading of a corrupted copy, so that the clean target is in the
            frame the network's input, and so its output, is turned back with.
    """
    p = np.asarray(positions, dtype=np.float64)
    yaw = heading_yaw(p) if yaw is None else np.asarray(yaw, dtype=np.float64)
    parents = [b[0] for b in BONES]
    children = [b[1] for b in BONES]
    bones = p[:, children] - p[:, parents]
    lengths = np.median(np.linalg.norm(bones, axis=-1), axis=0)
    h = float(body_scale_m(lengths))
    directions = safe_normalize(rotate_z(bones, -yaw))
    root = p[:, 0]
    vel = np.zeros((len(p), 2))
    if len(p) > 1:
        vel[:-1] = np.diff(root[:, :2], axis=0) * fps
        vel[-1] = vel[-2]
    vel3 = np.concatenate([vel, np.zeros((len(p), 1))], axis=1)
    vel_heading = rotate_z(vel3, -yaw)[:, :2]
    root_channel = np.concatenate([vel_heading / h, root[:, 2:3] / h], axis=1)
    return MotionFeatures(directions, root_channel, yaw, lengths, root[0].copy(), float(fps))


def path_matrix() -> NDArray[np.float64]:
    """(18, 17) matrix: entry (j, k) is 1 when bone k lies on the path from the root to joint j."""
    m = np.zeros((len(CANONICAL_JOINTS), NUM_BONES))
    for k, (p, c) in enumerate(BONES):
        m[c] = m[p]
        m[c, k] = 1.0
    return m


def pose_from_directions(directions: NDArray[np.floating], lengths: NDArray[np.floating]) -> NDArray[np.float64]:
    """Root-relative joint positions from bone directions and lengths (forward along the tree).

    Args:
        directions: (..., 17, 3) bone directions (unit).
        lengths: (..., 17) or (17,) bone lengths.

    Returns:
        (..., 18, 3) positions relative to the root (root at 0), in the units of ``lengths``.
    """
    d = np.asarray(directions, dtype=np.float64)
    l = np.asarray(lengths, dtype=np.float64)
    return np.einsum("jk,...kc->...jc", path_matrix(), d * l[..., None])


def world_from_features(
    directions: NDArray[np.floating],
    root: NDArray[np.floating],
    yaw: NDArray[np.floating],
    lengths_m: NDArray[np.floating],
    fps: float,
    start_xy_m: Sequence[float] = (0.0, 0.0),
) -> NDArray[np.float64]:
    """World positions (metres) from the representation, the root integrated from its velocity.

    Args:
        directions: (T, 17, 3) unit bone directions, heading frame.
        root: (T, 3) root channel (h/s, h/s, h).
        yaw: (T,) heading (rad).
        lengths_m: (17,) bone lengths (metres).
        fps: frame rate.
        start_xy_m: root horizontal position at frame 0 (metres).

    Returns:
        (T, 18, 3) joint positions (metres, world).
    """
    root = np.asarray(root, dtype=np.float64)
    yaw = np.asarray(yaw, dtype=np.float64)
    h = float(body_scale_m(lengths_m))
    rel = rotate_z(pose_from_directions(directions, lengths_m), yaw)
    vel = np.concatenate([root[:, :2] * h, np.zeros((len(root), 1))], axis=1)
    vel_world = rotate_z(vel, yaw)[:, :2]
    xy = np.zeros((len(root), 2))
    xy[0] = start_xy_m
    if len(root) > 1:
        xy[1:] = xy[0] + np.cumsum(vel_world[:-1] / fps, axis=0)
    root_pos = np.concatenate([xy, root[:, 2:3] * h], axis=1)
    return rel + root_pos[:, None, :]


def rotation_copy(positions: NDArray[np.floating], target_lengths_m: NDArray[np.floating]) -> NDArray[np.float64]:
    """Bone directions of a motion placed on other bone lengths, root scaled by the body-scale ratio.

    Args:
        positions: (T, 18, 3) canonical positions (metres).
        target_lengths_m: (17,) bone lengths of the target body (metres).

    Returns:
        (T, 18, 3) positions of the target body (metres): root position (horizontal and height)
        multiplied by h_target / h_source, bones along the source's directions.
    """
    p = np.asarray(positions, dtype=np.float64)
    parents = [b[0] for b in BONES]
    children = [b[1] for b in BONES]
    bones = p[:, children] - p[:, parents]
    src_l = np.median(np.linalg.norm(bones, axis=-1), axis=0)
    ratio = float(body_scale_m(target_lengths_m) / body_scale_m(src_l))
    rel = pose_from_directions(safe_normalize(bones), target_lengths_m)
    return rel + ratio * p[:, :1]


def world_from_x(x: NDArray[np.floating], yaw: NDArray[np.floating], h_m: float, fps: float) -> NDArray[np.float64]:
    """World positions (metres) of one network tensor, the root integrated from (0, 0) at frame 0.

    Args:
        x: (T, 18, 3) network tensor (root channel on node 0, root-relative positions / h on 1..17).
        yaw: (T,) heading (rad).
        h_m: body scale of the body x is drawn on (metres).
        fps: frame rate.

    Returns:
        (T, 18, 3) joint positions (metres), root included, the evaluation's common frame.
    """
    x = np.asarray(x, dtype=np.float64)
    yaw = np.asarray(yaw, dtype=np.float64)
    rel = x.copy()
    rel[:, 0] = 0.0
    rel = rotate_z(rel * h_m, yaw)
    vel = np.concatenate([x[:, 0, :2] * h_m, np.zeros((len(x), 1))], axis=1)
    vel_world = rotate_z(vel, yaw)[:, :2]
    xy = np.zeros((len(x), 2))
    if len(x) > 1:
        xy[1:] = np.cumsum(vel_world[:-1] / fps, axis=0)
    root_pos = np.concatenate([xy, x[:, 0, 2:3] * h_m], axis=1)
    return rel + root_pos[:, None, :]


def resample(positions: NDArray[np.floating], fps: float, target_fps: float) -> NDArray[np.float64]:
    """Linear resampling of (T, J, 3) positions from ``fps`` to ``target_fps``."""
    p = np.asarray(positions, dtype=np.float64)
    if abs(fps - target_fps) < 1e-3 * target_fps:
        return p
    t_src = np.arange(len(p)) / fps
    t_dst = np.arange(0.0, t_src[-1] + 1e-9, 1.0 / target_fps)
    flat = p.reshape(len(p), -1)
    out = np.stack([np.interp(t_dst, t_src, flat[:, k]) for k in range(flat.shape[1])], axis=1)
    return out.reshape(len(t_dst), *p.shape[1:])
