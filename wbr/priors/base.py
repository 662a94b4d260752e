"""The prior contract.

A prior is called as ``prior(clip, robot, contacts) -> Targets`` with ``clip`` canonical
(18 joints, metres, z up, ground at z = 0); targets are (T, 18, 3) in the robot's proportions,
world frame. The priors are listed and built in ``wbr.priors.registry``.
"""

from __future__ import annotations

from typing import Protocol

from wbr.robot.model import RobotModel
from wbr.types import Contacts, HumanClip, Targets


class Prior(Protocol):
    """A prior: canonical human clip -> keypoint targets for one robot."""

    name: str

    def __call__(self, clip: HumanClip, robot: RobotModel, contacts: Contacts) -> Targets:
        """Targets of shape (T, 18, 3) (metres, world frame)."""
