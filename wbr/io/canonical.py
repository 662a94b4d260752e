"""Map a clip on any known skeleton to the canonical 18 joints and put the ground at z = 0."""

from __future__ import annotations

import logging

import numpy as np
from numpy.typing import NDArray

from wbr.io.presets import SkeletonPreset, joint_indices, resolve_preset
from wbr.skeleton import CANONICAL_JOINTS, CANONICAL_PARENTS, JOINT_INDEX
from wbr.types import HumanClip

log = logging.getLogger(__name__)

#: Height of the lowest foot joint above the floor when the foot is planted (metres). Real ankle
#: and ball-of-foot joints sit a few cm above the floor; the lowest of them when planted (the ball
#: of the foot, or the ankle in heel strike) is taken to be this high.
SOLE_THICKNESS_M = 0.02
#: Percentile (over frames) of the lowest foot joint taken as "planted" (robust to glitches).
GROUND_PERCENTILE = 5.0

_FOOT_JOINTS = tuple(JOINT_INDEX[n] for n in ("left_ankle", "left_toe", "right_ankle", "right_toe"))


def ground_offset(positions: NDArray[np.float64]) -> float:
    """Height (metres) to subtract from z so that the planted feet sit on z = 0.

    Convention: per frame take the lowest of the four foot joints (ankles, toes); its
    ``GROUND_PERCENTILE``-th percentile over the clip is placed at ``SOLE_THICKNESS_M`` above the
    floor. So the lowest foot joint of a planted foot is about 2 cm above z = 0, as a human's
    ball-of-foot joint is.

    Args:
        positions: (T, 18, 3) canonical positions (metres, z up).
    """
    lowest = positions[:, _FOOT_JOINTS, 2].min(axis=1)
    return float(np.percentile(lowest, GROUND_PERCENTILE) - SOLE_THICKNESS_M)


def to_canonical(
    clip: HumanClip, preset: str | SkeletonPreset | None = None, *, ground: bool = True
) -> HumanClip:
    """The clip on the canonical skeleton: 18 joints in ``CANONICAL_JOINTS`` order, metres, z up.

    Args:
        clip: a clip on any skeleton with a preset (positions already metres, z up).
        preset: preset name or object; detected from the joint names when None.
        ground: shift z so the feet stand on z = 0 (see :func:`ground_offset`); x and y are
            left as recorded.

    Returns:
        A new clip with ``skeleton="canonical"``; ``source`` is kept (with the preset's licence
        appended when the source does not state one).

    Raises:
        UnknownJointError: the joint names match no preset, or the named preset's joints are missing.
    """
    chosen = resolve_preset(clip.joint_names, preset, clip.source)
    idx = joint_indices(chosen, clip.joint_names)
    positions = np.array(clip.positions[:, idx, :], dtype=np.float64)
    if ground:
        dz = ground_offset(positions)
        positions[..., 2] -= dz
        log.debug("%s: ground offset %.4f m", clip.source, dz)
    source = clip.source
    if chosen.licence and chosen.licence not in source:
        source = f"{source}; {chosen.licence}" if source else chosen.licence
    return HumanClip(
        positions=positions,
        joint_names=CANONICAL_JOINTS,
        parents=np.asarray(CANONICAL_PARENTS, dtype=np.int64),
        fps=clip.fps,
        skeleton="canonical",
        source=source,
    )
