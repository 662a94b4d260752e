"""The two non-learned priors: position copy (``ik-only``) and ``rotation-copy``."""

from __future__ import annotations

import numpy as np
from numpy.typing import NDArray

from wbr.robot.kinematics import rest_keypoints
from wbr.robot.model import RobotModel
from wbr.skeleton import BONES, CANONICAL_JOINTS, JOINT_INDEX, bone_lengths, leg_length
from wbr.types import Contacts, HumanClip, Targets


def keypoint_weights(robot: RobotModel) -> NDArray[np.float64]:
    """(18,) per-keypoint tracking weights from the problem file."""
    return np.array([k.weight for k in robot.problem.keypoints], dtype=np.float64)


def body_size(positions: NDArray[np.floating]) -> float:
    """Leg length + pelvis-spine-neck-head chain length (metres), from mean bone lengths."""
    lengths = bone_lengths(np.asarray(positions).reshape(-1, len(CANONICAL_JOINTS), 3)).mean(axis=0)
    by_child = {c: lengths[i] for i, (_, c) in enumerate(BONES)}
    j = JOINT_INDEX
    trunk = by_child[j["spine"]] + by_child[j["neck"]] + by_child[j["head"]]
    return leg_length(positions) + float(trunk)


class IkOnly:
    """Human positions scaled uniformly about the ground origin by the robot/human body-size ratio."""

    name = "ik-only"

    def __call__(self, clip: HumanClip, robot: RobotModel, contacts: Contacts) -> Targets:
        scale = body_size(rest_keypoints(robot)) / body_size(clip.positions)
        return Targets(clip.positions * scale, CANONICAL_JOINTS, keypoint_weights(robot), clip.fps, self.name)


def place_on_bones(
    directions: NDArray[np.float64], root: NDArray[np.float64], lengths: NDArray[np.float64]
) -> NDArray[np.float64]:
    """Joint positions from bone directions laid on given bone lengths.

    Args:
        directions: (T, 17, 3) unit bone directions in ``BONES`` order.
        root: (T, 3) root (pelvis) positions (metres).
        lengths: (17,) bone lengths (metres).

    Returns:
        (T, 18, 3) joint positions.
    """
    out = np.empty((root.shape[0], len(CANONICAL_JOINTS), 3))
    out[:, 0] = root
    for b, (parent, child) in enumerate(BONES):  # BONES is in child order: parents come first
        out[:, child] = out[:, parent] + directions[:, b] * lengths[b]
    return out


def bone_directions(positions: NDArray[np.float64]) -> NDArray[np.float64]:
    """(T, 17, 3) unit bone directions of (T, 18, 3) canonical positions."""
    parents = [p for p, _ in BONES]
    children = [c for _, c in BONES]
    d = positions[:, children] - positions[:, parents]
    return d / np.maximum(np.linalg.norm(d, axis=-1, keepdims=True), 1e-9)


class RotationCopy:
    """Bone directions copied onto the robot's bone lengths; root height and travel scaled by leg ratio."""

    name = "rotation-copy"

    def __call__(self, clip: HumanClip, robot: RobotModel, contacts: Contacts) -> Targets:
        rest = rest_keypoints(robot)
        ratio = leg_length(rest) / leg_length(clip.positions)
        root = clip.positions[:, 0] * ratio
        out = place_on_bones(bone_directions(clip.positions), root, bone_lengths(rest))
        return Targets(out, CANONICAL_JOINTS, keypoint_weights(robot), clip.fps, self.name)
