"""Typed objects passed between pipeline stages (frozen dataclasses, shapes and units stated)."""

from __future__ import annotations

from dataclasses import dataclass, field

import numpy as np
from numpy.typing import NDArray


@dataclass(frozen=True)
class HumanClip:
    """A recorded human motion as joint positions.

    Attributes:
        positions: (T, J, 3) joint positions in metres, world frame, z up, T >= 2.
        joint_names: (J,) joint names.
        parents: (J,) parent index of each joint, -1 for the root.
        fps: frame rate in frames per second (> 0).
        skeleton: preset name the joints follow ("canonical" once mapped).
        source: where the motion came from, with its licence.
    """

    positions: NDArray[np.float64]
    joint_names: tuple[str, ...]
    parents: NDArray[np.int64]
    fps: float
    skeleton: str = "unknown"
    source: str = ""

    @property
    def num_frames(self) -> int:
        """Number of frames T."""
        return int(self.positions.shape[0])

    @property
    def duration_s(self) -> float:
        """Clip duration in seconds, (T - 1) / fps."""
        return (self.num_frames - 1) / self.fps


@dataclass(frozen=True)
class Contacts:
    """Foot contact timeline detected from the human clip.

    Attributes:
        left: (T,) bool, the left foot is planted.
        right: (T,) bool, the right foot is planted.
    """

    left: NDArray[np.bool_]
    right: NDArray[np.bool_]

    def as_array(self) -> NDArray[np.bool_]:
        """(T, 2) bool array, columns (left, right)."""
        return np.stack([self.left, self.right], axis=1)


@dataclass(frozen=True)
class Targets:
    """Keypoint targets produced by a prior, in the robot's proportions.

    Attributes:
        positions: (T, K, 3) target positions (metres, world frame, z up).
        names: (K,) keypoint names (canonical joint names).
        weights: (K,) relative tracking weight of each keypoint.
        fps: frame rate (frames per second).
        prior: name of the prior that produced them.
    """

    positions: NDArray[np.float64]
    names: tuple[str, ...]
    weights: NDArray[np.float64]
    fps: float
    prior: str


@dataclass(frozen=True)
class Relaxation:
    """A frame whose hard constraints could not all be met, and what was relaxed.

    Attributes:
        frame: frame index.
        constraint: name of the relaxed constraint (e.g. "self_collision", "com_polygon").
    """

    frame: int
    constraint: str


@dataclass(frozen=True)
class RobotTrajectory:
    """A robot trajectory, as written by ``wbr solve`` (see docs/design.md, file formats).

    Attributes:
        root_pos: (T, 3) floating-base position (metres, world frame).
        root_quat_xyzw: (T, 4) floating-base orientation, quaternion x y z w.
        joint_names: (n,) actuated joint names, order of ``dof_pos`` columns.
        dof_pos: (T, n) joint angles (radians) or positions (metres, prismatic).
        fps: frame rate (frames per second).
        robot: robot name (problem file name).
        targets: (T, K, 3) keypoint targets the prior asked for (metres).
        keypoints: (T, K, 3) keypoints the robot reached (metres).
        keypoint_names: (K,) keypoint names.
        contacts: (T, 2) bool foot contacts (left, right) the solver enforced.
        prior: name of the prior.
        wall_time_s: solve time, model loading excluded (seconds).
        relaxations: frames where a hard constraint had to be relaxed.
        config_toml: the per-frame solver's configuration as TOML (``wbr.config``), "" if unknown.
    """

    root_pos: NDArray[np.float64]
    root_quat_xyzw: NDArray[np.float64]
    joint_names: tuple[str, ...]
    dof_pos: NDArray[np.float64]
    fps: float
    robot: str
    targets: NDArray[np.float64] | None = None
    keypoints: NDArray[np.float64] | None = None
    keypoint_names: tuple[str, ...] = ()
    contacts: NDArray[np.bool_] | None = None
    prior: str = ""
    wall_time_s: float = 0.0
    relaxations: tuple[Relaxation, ...] = field(default_factory=tuple)
    config_toml: str = ""

    @property
    def num_frames(self) -> int:
        """Number of frames T."""
        return int(self.dof_pos.shape[0])
