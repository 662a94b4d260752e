"""Shared fixtures: each robot is loaded once per test session; a standing-still trajectory."""

from __future__ import annotations

import numpy as np
import pytest

from wbr.robot.kinematics import trajectory_from_configurations
from wbr.robot.model import RobotModel, load_robot
from wbr.types import RobotTrajectory


@pytest.fixture(scope="session")
def talos() -> RobotModel:
    return load_robot("talos")


@pytest.fixture(scope="session")
def g1() -> RobotModel:
    return load_robot("g1")


def standing(robot: RobotModel, frames: int = 30, fps: float = 30.0, **fields: object) -> RobotTrajectory:
    """The robot standing still in its nominal pose for ``frames`` frames."""
    return trajectory_from_configurations(robot, np.tile(robot.q_nominal, (frames, 1)), fps, **fields)
