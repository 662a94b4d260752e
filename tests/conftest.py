"""Shared fixtures: each robot is loaded once per test session; a standing-still trajectory; the mocap corpus."""

from __future__ import annotations

import os
from pathlib import Path

import numpy as np
import pytest

from wbr.robot.kinematics import trajectory_from_configurations
from wbr.robot.model import RobotModel, load_robot
from wbr.types import RobotTrajectory


@pytest.fixture(scope="session")
def mocap_dir() -> Path:
    """The mocap corpus (the directory holding cmu/ and bandai-namco-1/), from WBR_MOCAP_DIR.

    Tests that need it skip with the reason when the variable is unset or names no directory;
    the shipped clips cover the default suite.
    """
    value = os.environ.get("WBR_MOCAP_DIR")
    if not value:
        pytest.skip("WBR_MOCAP_DIR is not set (the mocap corpus directory, holding cmu/ and bandai-namco-1/)")
    path = Path(value).expanduser()
    if not path.is_dir():
        pytest.skip(f"WBR_MOCAP_DIR={value} is not a directory")
    return path


@pytest.fixture(scope="session")
def talos() -> RobotModel:
    return load_robot("talos")


@pytest.fixture(scope="session")
def g1() -> RobotModel:
    return load_robot("g1")


def standing(robot: RobotModel, frames: int = 30, fps: float = 30.0, **fields: object) -> RobotTrajectory:
    """The robot standing still in its nominal pose for ``frames`` frames."""
    return trajectory_from_configurations(robot, np.tile(robot.q_nominal, (frames, 1)), fps, **fields)
