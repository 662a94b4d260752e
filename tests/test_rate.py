"""The working-rate cap: a high-rate clip solved on every k-th frame and interpolated back."""

from __future__ import annotations

from pathlib import Path

import numpy as np
import pytest

from wbr.io.clip_npz import load_clip_npz
from wbr.io.resample import resample_clip
from wbr.metrics import analyse, evaluate
from wbr.metrics import feasibility as fe
from wbr.pipeline import solve_clip
from wbr.robot.kinematics import trajectory_configurations
from wbr.solve.rate import decimate_clip, decimation

CLIPS = Path(__file__).resolve().parents[1] / "examples" / "clips"


def test_decimation_step() -> None:
    assert decimation(120.0, 30.0) == 4
    assert decimation(100.0, 30.0) == 4  # 25 fps: never above the cap
    assert decimation(30.0, 30.0) == 1
    assert decimation(120.0, 0.0) == 1


def test_decimated_clip_covers_the_clip() -> None:
    clip = load_clip_npz(CLIPS / "walk.npz")
    short = decimate_clip(clip, 4)
    assert short.fps == pytest.approx(clip.fps / 4)
    # (n - 1) / k steps rounded up: the last solved frame is at or past the clip's last frame.
    assert (short.num_frames - 1) * 4 >= clip.num_frames - 1
    np.testing.assert_array_equal(short.positions[1], clip.positions[4])


@pytest.fixture(scope="module")
def walk_120():
    return resample_clip(load_clip_npz(CLIPS / "walk.npz"), 120.0)


@pytest.mark.parametrize("name", ["talos", "g1"])
def test_interpolated_trajectory_keeps_limits_and_planted_feet(name: str, walk_120, request) -> None:
    robot = request.getfixturevalue(name)
    traj = solve_clip(walk_120, name, refine="none", max_rate_hz=30.0)
    assert traj.num_frames == walk_120.num_frames and traj.fps == pytest.approx(120.0)
    m = evaluate(traj, robot, walk_120)
    assert m["joint_limit_max_rad"] <= 1e-3
    assert m["velocity_max_ratio"] <= 1.0
    # Feet planted at both neighbouring solved frames stay put in between (re-pinned by IK).
    an = analyse(traj, robot)
    speed = fe.slip_speeds(an.feet, an.kin)
    c = np.asarray(traj.contacts, dtype=bool)
    inner = c & np.roll(c, 1, axis=0) & np.roll(c, -1, axis=0)
    inner[0] = inner[-1] = False
    assert inner.sum() > 100
    assert float(np.median(speed[inner])) < 0.01
    # Every 4th frame is the solve of the 30 fps clip, unchanged.
    solved = solve_clip(decimate_clip(walk_120, 4), name, refine="none")
    q = trajectory_configurations(robot, traj)[::4]
    q30 = trajectory_configurations(robot, solved)[: len(q)]
    np.testing.assert_allclose(q, q30, atol=1e-9)


def test_negative_rate_is_refused(walk_120) -> None:
    with pytest.raises(ValueError, match="max_rate_hz"):
        solve_clip(walk_120, "talos", max_rate_hz=-1.0)
