"""Swing-foot clearance: a foot that is not in contact is lifted clear of the ground.

Recorded feet skim the floor for a few frames between contacts; on the robot that reads as a
foot sliding on the ground (slip within the 1 cm touching band). Out of contact, each foot's
ankle and toe targets are raised so the foot stays ``clearance_m`` above its standing height,
ramped in over ``ramp_s`` after lift-off and out before touch-down.
"""

from __future__ import annotations

import dataclasses

import numpy as np

from wbr.robot.kinematics import rest_keypoints
from wbr.robot.model import RobotModel
from wbr.skeleton import LEFT_FOOT, RIGHT_FOOT
from wbr.types import Contacts, Targets


def lift_swing_feet(
    targets: Targets, contacts: Contacts, robot: RobotModel, clearance_m: float = 0.03, ramp_s: float = 0.1
) -> Targets:
    """Targets with swing-foot ankle/toe heights at least ``clearance_m`` above standing height."""
    pos = targets.positions.copy()
    rest = rest_keypoints(robot)
    t_len = pos.shape[0]
    ramp = max(1, int(round(ramp_s * targets.fps)))
    for foot, mask in ((LEFT_FOOT, contacts.left), (RIGHT_FOOT, contacts.right)):
        # Distance (frames) to the nearest contact frame, which sets how far the foot may rise.
        idx = np.flatnonzero(mask)
        if idx.size == 0:
            continue
        frames = np.arange(t_len)
        nearest = np.min(np.abs(frames[:, None] - idx[None, :]), axis=1)
        weight = np.clip(nearest / ramp, 0.0, 1.0)
        for j in foot:
            floor = rest[j, 2] + clearance_m * weight
            pos[:, j, 2] = np.maximum(pos[:, j, 2], np.where(mask, -np.inf, floor))
    return dataclasses.replace(targets, positions=pos)
