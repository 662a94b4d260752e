"""Shared fixtures: each robot is loaded once per test session; a standing-still trajectory; the mocap corpus.

The robot cache (``wbr.robot.cache``) is a temporary directory of the session: the tests never
read or write the user's cache.
"""

from __future__ import annotations

import os
from collections.abc import Iterator, Mapping
from pathlib import Path

import numpy as np
import pytest

from wbr.robot.cache import CACHE_ENV
from wbr.robot.kinematics import trajectory_from_configurations
from wbr.robot.model import RobotModel, load_robot
from wbr.types import RobotTrajectory


@pytest.fixture(scope="session", autouse=True)
def robot_cache_dir(tmp_path_factory: pytest.TempPathFactory) -> Iterator[Path]:
    """The session's robot cache directory (``WBR_CACHE_DIR``), fresh and temporary."""
    with pytest.MonkeyPatch.context() as mp:
        path = tmp_path_factory.mktemp("wbr-cache")
        mp.setenv(CACHE_ENV, str(path))
        yield path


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


def assert_main_job_targets(m: Mapping[str, float]) -> None:
    """The main job's hard targets (docs/metrics.md, "The hard targets") on metrics ``m``."""
    assert m["joint_limit_max_rad"] <= 1e-3
    assert m["velocity_max_ratio"] <= 1.0
    assert m["penetration_max_m"] <= 0.005
    assert m["slip_mean_m_s"] < 0.02
    assert m["slip_frac"] < 0.02
    assert m["self_collision_max_m"] <= 0.002
