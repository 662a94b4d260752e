"""The canonical 18-joint skeleton shared by humans and robots (see docs/design.md).

Human and robot share this one structure and differ only in bone lengths, which is what the
priors (and the learned prior in particular) assume.
"""

from __future__ import annotations

import numpy as np
from numpy.typing import NDArray

CANONICAL_JOINTS: tuple[str, ...] = (
    "pelvis",
    "left_hip",
    "left_knee",
    "left_ankle",
    "left_toe",
    "right_hip",
    "right_knee",
    "right_ankle",
    "right_toe",
    "spine",
    "neck",
    "head",
    "left_shoulder",
    "left_elbow",
    "left_wrist",
    "right_shoulder",
    "right_elbow",
    "right_wrist",
)
"""Canonical joint names, in index order."""

CANONICAL_PARENTS: tuple[int, ...] = (-1, 0, 1, 2, 3, 0, 5, 6, 7, 0, 9, 10, 9, 12, 13, 9, 15, 16)
"""Parent index of each canonical joint (-1 for the root, the pelvis)."""

JOINT_INDEX: dict[str, int] = {name: i for i, name in enumerate(CANONICAL_JOINTS)}

#: Bones as (parent, child) index pairs, one per non-root joint, in child order.
BONES: tuple[tuple[int, int], ...] = tuple(
    (p, c) for c, p in enumerate(CANONICAL_PARENTS) if p >= 0
)

LEFT_FOOT = (JOINT_INDEX["left_ankle"], JOINT_INDEX["left_toe"])
RIGHT_FOOT = (JOINT_INDEX["right_ankle"], JOINT_INDEX["right_toe"])
HANDS_AND_FEET = (
    JOINT_INDEX["left_wrist"],
    JOINT_INDEX["right_wrist"],
    JOINT_INDEX["left_ankle"],
    JOINT_INDEX["right_ankle"],
)


def bone_lengths(positions: NDArray[np.floating]) -> NDArray[np.float64]:
    """Bone lengths of canonical poses.

    Args:
        positions: (..., 18, 3) canonical joint positions (metres).

    Returns:
        (..., 17) length of each bone in ``BONES`` order (metres).
    """
    p = np.asarray(positions, dtype=np.float64)
    parents = [b[0] for b in BONES]
    children = [b[1] for b in BONES]
    return np.linalg.norm(p[..., children, :] - p[..., parents, :], axis=-1)


def leg_length(positions: NDArray[np.floating]) -> float:
    """Mean hip-knee-ankle length of both legs over all frames (metres).

    Args:
        positions: (T, 18, 3) or (18, 3) canonical joint positions (metres).
    """
    p = np.asarray(positions, dtype=np.float64).reshape(-1, len(CANONICAL_JOINTS), 3)
    total = 0.0
    for hip, knee, ankle in (("left_hip", "left_knee", "left_ankle"), ("right_hip", "right_knee", "right_ankle")):
        h, k, a = JOINT_INDEX[hip], JOINT_INDEX[knee], JOINT_INDEX[ankle]
        total += float(np.mean(np.linalg.norm(p[:, k] - p[:, h], axis=-1) + np.linalg.norm(p[:, a] - p[:, k], axis=-1)))
    return total / 2.0
