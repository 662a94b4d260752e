"""The prior contract and the registry of priors.

A prior is called as ``prior(clip, robot, contacts) -> Targets`` with ``clip`` canonical
(18 joints, metres, z up, ground at z = 0); targets are (T, 18, 3) in the robot's proportions,
world frame. ``learned`` is imported lazily, so non-learned priors never import torch.
"""

from __future__ import annotations

from typing import Protocol

from wbr.robot.model import RobotModel
from wbr.types import Contacts, HumanClip, Targets

PRIOR_NAMES = ("ik-only", "rotation-copy", "learned")


class Prior(Protocol):
    """A prior: canonical human clip -> keypoint targets for one robot."""

    name: str

    def __call__(self, clip: HumanClip, robot: RobotModel, contacts: Contacts) -> Targets:
        """Targets of shape (T, 18, 3) (metres, world frame)."""


def get_prior(name: str, model_path: str | None = None) -> Prior:
    """The prior called ``name`` (one of ``PRIOR_NAMES``); ``model_path`` is for ``learned``."""
    if name == "ik-only":
        from wbr.priors.copy import IkOnly

        return IkOnly()
    if name == "rotation-copy":
        from wbr.priors.copy import RotationCopy

        return RotationCopy()
    if name == "learned":
        from wbr.priors.learned import LearnedPrior  # imports torch

        return LearnedPrior(model_path)
    raise ValueError(f"unknown prior '{name}'; expected one of {', '.join(PRIOR_NAMES)}")
