"""Priors: turn a canonical human clip into keypoint targets in the robot's proportions."""

from wbr.priors.base import Prior
from wbr.priors.registry import DEFAULT_PRIOR, PRIOR_NAMES, get_prior

__all__ = ["DEFAULT_PRIOR", "PRIOR_NAMES", "Prior", "get_prior"]
