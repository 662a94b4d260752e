"""One entry point for writing a solved trajectory in any output format (``wbr solve --format``)."""

from __future__ import annotations

import logging
import os
from dataclasses import dataclass
from pathlib import Path

from wbr.errors import TrajectoryFormatError
from wbr.io.csv_unitree import save_trajectory_csv_unitree
from wbr.io.traj_resample import describe_violations, resample_trajectory, velocity_violations
from wbr.io.trajectory import save_trajectory_csv, save_trajectory_npz
from wbr.robot.model import RobotModel
from wbr.types import RobotTrajectory

log = logging.getLogger(__name__)

#: Output formats and the suffix of their default file name.
FORMAT_SUFFIXES: dict[str, str] = {"npz": ".npz", "csv": ".csv", "csv-unitree": ".csv", "npz-motion": "_motion.npz"}


@dataclass(frozen=True)
class WrittenTrajectory:
    """What was written.

    Attributes:
        path: the file (a csv-unitree also has ``<path>.joints.txt``).
        trajectory: the trajectory as written (resampled when an output rate was asked for).
        warnings: velocity-limit excesses of the written trajectory (one text, or none).
    """

    path: Path
    trajectory: RobotTrajectory
    warnings: tuple[str, ...]


def default_output_name(stem: str, robot: str, fmt: str) -> str:
    """``<stem>_<robot>`` plus the format's suffix."""
    return f"{stem}_{robot}{FORMAT_SUFFIXES[fmt]}"


def write_trajectory(
    traj: RobotTrajectory,
    robot: RobotModel,
    path: str | os.PathLike[str],
    fmt: str,
    *,
    output_fps: float | None = None,
) -> WrittenTrajectory:
    """Resample (optionally), re-check velocity limits, and write ``traj`` as ``fmt``.

    Args:
        traj: the trajectory.
        robot: its robot (for the velocity limits and npz-motion's forward kinematics).
        path: output file.
        fmt: one of :data:`FORMAT_SUFFIXES`.
        output_fps: resample to this rate first (wbr.io.traj_resample); None keeps the clip's rate.

    Raises:
        TrajectoryFormatError: unknown format, bad rate, or a trajectory the format cannot hold.
    """
    if fmt not in FORMAT_SUFFIXES:
        raise TrajectoryFormatError(f"unknown output format '{fmt}'; expected one of {list(FORMAT_SUFFIXES)}")
    out = traj if output_fps is None else resample_trajectory(traj, output_fps)
    warnings: tuple[str, ...] = ()
    if output_fps is not None:
        over = velocity_violations(out, robot.joint_names, robot.velocity_limit)
        if over:
            text = f"{path}: {describe_violations(over, out.fps)}"
            log.warning("%s", text)
            warnings = (text,)
    if fmt == "npz":
        save_trajectory_npz(out, path)
    elif fmt == "csv":
        save_trajectory_csv(out, path)
    elif fmt == "csv-unitree":
        save_trajectory_csv_unitree(out, path)
    else:
        from wbr.io.motion_npz import save_motion_npz

        save_motion_npz(out, robot, path)
    return WrittenTrajectory(Path(path), out, warnings)
