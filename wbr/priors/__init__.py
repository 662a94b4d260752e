"""Priors: turn a canonical human clip into keypoint targets in the robot's proportions."""

from wbr.priors.base import PRIOR_NAMES, Prior, get_prior

__all__ = ["PRIOR_NAMES", "Prior", "get_prior"]
