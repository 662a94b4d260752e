"""Foot planting on the targets: swing feet leave and reach the ground vertically, clear of it.

A recorded foot skims the floor and still moves horizontally in the frames around lift-off and
touch-down; on the robot that reads as a foot sliding on the ground (slip within the 1 cm touching
band, measured by a central difference that spans the frame before touch-down). So, out of
contact, each foot's ankle and toe targets are (1) pulled horizontally toward where the foot
stands in the neighbouring contacts, fully at the contact edge and fading out over ``lock_s``,
(2) raised to at least ``clearance_m`` above standing height, ramped over ``ramp_s``, and
(3) in contact set to the robot's standing height (blended in and out with the same weights).
"""

from __future__ import annotations

import dataclasses

import numpy as np
from numpy.typing import NDArray

from wbr.contacts import runs as contact_runs
from wbr.robot.kinematics import rest_keypoints
from wbr.robot.model import RobotModel
from wbr.skeleton import LEFT_FOOT, RIGHT_FOOT
from wbr.types import Contacts, Targets


def _smooth(x: NDArray[np.float64]) -> NDArray[np.float64]:
    x = np.clip(x, 0.0, 1.0)
    return x * x * (3.0 - 2.0 * x)


def plant_feet(
    targets: Targets,
    contacts: Contacts,
    robot: RobotModel,
    clearance_m: float = 0.03,
    ramp_s: float = 0.1,
    lock_s: float = 0.1,
    toe_extra_m: float = 0.02,
) -> Targets:
    """Targets whose swing feet lift off and touch down vertically and clear the ground."""
    pos = targets.positions.copy()
    rest = rest_keypoints(robot)
    n = pos.shape[0]
    frames = np.arange(n)
    ramp = max(1.0, ramp_s * targets.fps)
    lock = max(1.0, lock_s * targets.fps)
    for foot, mask in ((LEFT_FOOT, contacts.left), (RIGHT_FOOT, contacts.right)):
        runs = [(s, e - 1) for s, e in contact_runs(np.asarray(mask, dtype=bool))]  # inclusive ends
        if not runs:
            continue
        # For each frame: the previous contact run's last frame and the next run's first frame.
        ends = np.array([e for _, e in runs])
        starts = np.array([s for s, _ in runs])
        prev_i = np.searchsorted(ends, frames, side="right") - 1
        next_i = np.searchsorted(starts, frames, side="left")
        has_prev, has_next = prev_i >= 0, next_i < len(runs)
        prev_end = np.where(has_prev, ends[np.clip(prev_i, 0, None)], -(10**9))
        next_start = np.where(has_next, starts[np.clip(next_i, None, len(runs) - 1)], 10**9)
        swing = ~np.asarray(mask, dtype=bool)
        d_prev = (frames - prev_end).astype(float)
        d_next = (next_start - frames).astype(float)
        w_prev = np.where(has_prev & swing, _smooth(1.0 - (d_prev - 1.0) / lock), 0.0)
        w_next = np.where(has_next & swing, _smooth(1.0 - (d_next - 1.0) / lock), 0.0)
        total = w_prev + w_next
        scale = np.where(total > 1.0, 1.0 / np.maximum(total, 1e-12), 1.0)
        w_prev, w_next = w_prev * scale, w_next * scale
        lift = np.clip(np.minimum(d_prev, d_next) / ramp, 0.0, 1.0)
        for j in foot:
            xy = pos[:, j, :2].copy()
            anchor_prev = xy[np.clip(prev_end, 0, n - 1)]
            anchor_next = xy[np.clip(next_start, 0, n - 1)]
            pos[:, j, :2] = xy + w_prev[:, None] * (anchor_prev - xy) + w_next[:, None] * (anchor_next - xy)
            # The toe keypoint sits a little above the sole's tip, which dips when the foot pitches.
            extra = toe_extra_m if j == foot[1] else 0.0
            floor = rest[j, 2] + (clearance_m + extra) * lift
            # In contact the foot stands at its standing height; around contacts the target height
            # blends toward it so the foot comes down gently instead of dropping at touch-down.
            edge = np.maximum(w_prev, w_next)
            z = pos[:, j, 2] * (1.0 - edge) + rest[j, 2] * edge
            pos[:, j, 2] = np.where(swing, np.maximum(z, floor), rest[j, 2])
    return dataclasses.replace(targets, positions=pos)
