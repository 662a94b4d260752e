"""The canonical 18-joint skeleton shared by humans and robots (see docs/design.md).

Human and robot share this one structure and differ only in bone lengths, which is what the
priors (and the learned prior in particular) assume.
"""

from __future__ import annotations

import numpy as np
from numpy.typing import NDArray

from wbr.errors import UnknownJointError
from wbr.types import HumanClip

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


def canonical_positions(clip: HumanClip, where: str | None = None) -> NDArray[np.float64]:
    """(T, 18, 3) positions of a clip on the canonical joints, in canonical order (metres).

    The clip's joints are matched by name (extra joints are ignored); a clip already in canonical
    order is returned as it is.

    Args:
        clip: a human clip.
        where: what to name in the error (a file); default: the clip and its skeleton.

    Raises:
        UnknownJointError: the clip lacks canonical joints (map it with the importer first).
    """
    names = tuple(clip.joint_names)
    if names == CANONICAL_JOINTS:
        return np.asarray(clip.positions, dtype=np.float64)
    index = {n: i for i, n in enumerate(names)}
    missing = [j for j in CANONICAL_JOINTS if j not in index]
    if missing:
        raise UnknownJointError(
            f"{where or f'clip (skeleton {clip.skeleton!r})'}: expected the canonical joints; missing {missing} "
            f"among {list(names)[:6]}... (map it with wbr.io.load.load_clip or `wbr import` first)"
        )
    return np.asarray(clip.positions, dtype=np.float64)[:, [index[j] for j in CANONICAL_JOINTS]]
