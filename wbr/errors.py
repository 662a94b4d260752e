"""Error hierarchy: one base class, subclasses named after the condition.

Messages name the file (when there is one), the field and what was expected versus found.
"""

from __future__ import annotations


class WbrError(Exception):
    """Base class of every error wbr raises on purpose (the CLI turns it into exit code 2)."""


class ClipFormatError(WbrError):
    """A human clip file (BVH, npz, ...) is malformed, truncated or has invalid values."""


class UnknownJointError(WbrError):
    """Joint names match no skeleton preset, or a required joint is missing."""


class TrajectoryFormatError(WbrError):
    """A robot trajectory file is malformed or does not match the robot."""


class ProblemFileError(WbrError):
    """A ``problems/<robot>.toml`` file is missing a key or has an invalid value."""


class UnknownRobotError(WbrError):
    """No problem file exists for the requested robot name."""


class RobotModelError(WbrError):
    """The robot's URDF/SRDF or meshes could not be found or loaded."""


class CheckpointError(WbrError):
    """A learned-prior checkpoint is missing, corrupt, or not a wbr checkpoint."""


class SolverError(WbrError):
    """The whole-body solver could not produce a trajectory."""
