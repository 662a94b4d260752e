"""The main job's feasibility targets, measured with wbr.metrics on the shipped clips, every robot.

Targets (issue "the main job"): no joint beyond its limits (1e-3 rad), no joint faster than its
URDF limit, nothing more than 5 mm below the ground, foot slip under 0.02 m/s on average with under
2% of touching frames above 0.1 m/s, no self-collision deeper than 2 mm.

TALOS and G1 run everything in the default suite; iCub and Romeo run the walk and the gesture
there, the rest under ``slow``.
"""

from __future__ import annotations

from pathlib import Path

import pytest
from conftest import assert_main_job_targets

from wbr.io.clip_npz import load_clip_npz
from wbr.metrics import evaluate
from wbr.pipeline import solve_clip
from wbr.robot.model import load_robot

CLIPS = Path(__file__).resolve().parents[1] / "examples" / "clips"


#: Robots every feasibility test runs on in the default suite.
ROBOTS = ["talos", "g1"]
#: Robots whose default-suite share is the walk and the gesture (the rest is ``slow``).
MORE_ROBOTS = ["icub", "romeo"]
CLIPS_DEFAULT = ("walk", "gesture")


def _robot_params() -> list:
    return ROBOTS + [pytest.param(name, marks=pytest.mark.slow) for name in MORE_ROBOTS]


@pytest.fixture(scope="module", params=_robot_params())
def robot(request: pytest.FixtureRequest):
    return load_robot(request.param)


def _cases() -> list:
    cases = []
    for name in ROBOTS + MORE_ROBOTS:
        for clip in ("walk", "gesture", "dance", "leap"):
            slow = name in MORE_ROBOTS and clip not in CLIPS_DEFAULT
            cases.append(pytest.param(name, clip, marks=pytest.mark.slow) if slow else pytest.param(name, clip))
    return cases


def assert_targets_hold(robot, clip) -> None:
    """Solve ``clip`` (rotation-copy) and check every target of the main job on the result."""
    traj = solve_clip(clip, robot.name, "rotation-copy", refine="none")
    m = evaluate(traj, robot, clip)
    assert_main_job_targets(m)
    assert_crossings_reported(robot, traj)


def assert_crossings_reported(robot, traj) -> None:
    """On every frame not reported as relaxed, the solver's own bodies do not cross (exact distances)."""
    from wbr.pipeline import get_solver
    from wbr.robot.kinematics import trajectory_configurations
    from wbr.solve.config import SolverConfig

    solver = get_solver(robot.name, SolverConfig())
    pairs = list(solver.bodies.self_pairs)
    reported = {r.frame for r in traj.relaxations if r.constraint in ("self_collision", "hold")}
    for t, q in enumerate(trajectory_configurations(robot, traj)):
        if t not in reported:
            assert solver._exact(q, pairs).min() >= -1e-4, t


@pytest.mark.parametrize(("robot_name", "clip_name"), _cases())
def test_feasibility_targets_hold(robot_name: str, clip_name: str) -> None:
    """The leap (120 fps) has a flight phase: nothing holds the floating base then."""
    assert_targets_hold(load_robot(robot_name), load_clip_npz(CLIPS / f"{clip_name}.npz"))


def test_feasibility_holds_at_mocap_rate(robot) -> None:
    """The walk at 120 fps (how CMU records): the foot rules depend on state, not frame counts."""
    from wbr.io.resample import resample_clip

    assert_targets_hold(robot, resample_clip(load_clip_npz(CLIPS / "walk.npz"), 120.0))


def test_limits_hold_even_where_constraints_are_relaxed(robot) -> None:
    """The dance with the ik-only prior forces relaxations; joint and velocity limits still hold."""
    clip = load_clip_npz(CLIPS / "dance.npz")
    traj = solve_clip(clip, robot.name, "ik-only", refine="none")
    m = evaluate(traj, robot, clip)
    assert m["joint_limit_max_rad"] <= 1e-3
    assert m["velocity_max_ratio"] <= 1.0


def _widened(clip, degrees: float):
    """The clip with each leg turned outward by ``degrees`` about its hip (a "giant" stance),
    lowered back onto the ground."""
    import dataclasses

    import numpy as np

    from wbr.skeleton import JOINT_INDEX as J

    p = clip.positions.copy()
    feet = [J[f"{s}_{j}"] for s in ("left", "right") for j in ("ankle", "toe")]
    before = p[:, feet, 2].min(axis=1)
    lateral = p[:, J["left_hip"]] - p[:, J["right_hip"]]
    lateral[:, 2] = 0.0
    lateral /= np.linalg.norm(lateral, axis=1, keepdims=True)
    forward = np.cross(lateral, [0.0, 0.0, 1.0])
    for side, sign in (("left", 1.0), ("right", -1.0)):
        hip = p[:, J[f"{side}_hip"]].copy()
        c, s = np.cos(np.radians(degrees) * sign), np.sin(np.radians(degrees) * sign)
        for joint in ("knee", "ankle", "toe"):
            v = p[:, J[f"{side}_{joint}"]] - hip
            along = np.sum(forward * v, axis=1, keepdims=True) * forward
            p[:, J[f"{side}_{joint}"]] = hip + v * c + np.cross(forward, v) * s + along * (1.0 - c)
    p[:, :, 2] -= (p[:, feet, 2].min(axis=1) - before)[:, None]
    return dataclasses.replace(clip, positions=p)


def test_a_stance_wider_than_the_legs_keeps_the_feet_planted() -> None:
    """G1's ankle roll stops at 15°: with the legs spread 25° its feet cannot be flat where they
    stand. They are re-planted as they are instead of being let slide (the start-of-round
    solver: 7% of touching frames slipping, 0.022 m/s)."""
    clip = _widened(load_clip_npz(CLIPS / "gesture.npz"), 25.0)
    robot = load_robot("g1")
    traj = solve_clip(clip, "g1", "rotation-copy", refine="none")
    m = evaluate(traj, robot, clip)
    assert m["slip_mean_m_s"] < 0.01
    assert m["slip_frac"] < 0.01
    assert m["penetration_max_m"] <= 0.005
