"""The zmp balance mode: the whole-clip CoM plan and the per-frame solver following it."""

from __future__ import annotations

from pathlib import Path

import numpy as np
import pytest

from wbr.io.clip_npz import load_clip_npz
from wbr.metrics import evaluate
from wbr.pipeline import solve_clip
from wbr.robot.model import RobotModel, load_robot
from wbr.solve.com_plan import GRAVITY, PlanConfig, _inward_edges, plan_com, target_com
from wbr.robot.kinematics import rest_keypoints

CLIPS = Path(__file__).resolve().parents[1] / "examples" / "clips"


def _square(cx: float, cy: float, half: float = 0.1) -> np.ndarray:
    return np.array([[cx - half, cy - half], [cx + half, cy - half], [cx + half, cy + half], [cx - half, cy + half]])


def _zmp(plan: np.ndarray, height: float, fps: float) -> np.ndarray:
    acc = (plan[2:] - 2.0 * plan[1:-1] + plan[:-2]) * fps**2
    return plan[1:-1] - height / GRAVITY * acc


def test_a_reference_inside_the_support_is_kept() -> None:
    fps, n = 30.0, 60
    ref = np.zeros((n, 3))
    ref[:, 0] = 0.02 * np.sin(np.linspace(0.0, 2.0 * np.pi, n))  # a slow 2 cm sway, well inside
    ref[:, 2] = 0.9
    plan = plan_com(ref, [_square(0.0, 0.0, 0.15)] * n, fps, ref[0, :2], PlanConfig(smoothing_weight=0.0))
    assert plan is not None
    np.testing.assert_allclose(plan, ref[:, :2], atol=1e-4)


def test_the_plan_keeps_its_zmp_over_a_changing_support_and_flies_straight() -> None:
    """Stance on a square at x = 0, a flight, then stance on a square at x = 0.5; the reference jumps
    between them. The plan's ZMP stays inside each stance square (shrunk by the margin) and its
    CoM moves at a constant velocity in flight."""
    fps, n, h = 30.0, 60, 0.9
    supports: list[np.ndarray | None] = [_square(0.0, 0.0)] * 25 + [None] * 6 + [_square(0.5, 0.0)] * 29
    ref = np.zeros((n, 3))
    ref[28:, 0] = 0.5
    ref[:, 2] = h
    cfg = PlanConfig(margin_m=0.01)
    plan = plan_com(ref, supports, fps, np.zeros(2), cfg)
    assert plan is not None
    zmp = _zmp(plan, h, fps)
    for t in range(1, n - 1):
        poly = supports[t]
        if poly is None:
            continue
        normal, offset = _inward_edges(poly)
        assert np.all(normal @ zmp[t - 1] >= offset + cfg.margin_m - 1e-4), t
    flight_acc = (plan[26:31] - 2.0 * plan[25:30] + plan[24:29]) * fps**2
    np.testing.assert_allclose(flight_acc, 0.0, atol=1e-3)
    assert abs(plan[-1, 0] - 0.5) < 0.02  # it gets there


def test_target_com_is_the_robot_com_at_its_own_keypoints(talos: RobotModel) -> None:
    import pinocchio as pin

    kp = rest_keypoints(talos)[None]
    com = pin.centerOfMass(talos.model, talos.model.createData(), talos.q_nominal)
    np.testing.assert_allclose(target_com(talos, kp)[0], com, atol=1e-9)
    # Moved and turned by 90 degrees about z, the estimate moves and turns with it.
    rot = np.array([[0.0, -1.0, 0.0], [1.0, 0.0, 0.0], [0.0, 0.0, 1.0]])
    moved = kp @ rot.T + np.array([1.0, 2.0, 0.0])
    np.testing.assert_allclose(target_com(talos, moved)[0], rot @ com + np.array([1.0, 2.0, 0.0]), atol=1e-9)


@pytest.mark.parametrize("name", ["talos", "g1"])
def test_zmp_mode_walks_without_lurching(name: str) -> None:
    """On the shipped walk, static balance holds the CoM over the stance foot and the floating base
    lurches forward at each foot switch (5-9 m/s); following the plan it moves at the walk's own
    speed, the hard constraints still hold, and the ZMP is over the support more often."""
    robot = load_robot(name)
    walk = load_clip_npz(CLIPS / "walk.npz")
    out = {}
    for mode in ("static", "zmp"):
        traj = solve_clip(walk, name, "rotation-copy", balance=mode, refine="none")
        speed = np.linalg.norm(np.diff(traj.root_pos[:, :2], axis=0), axis=1) * traj.fps
        out[mode] = (float(speed.max()), evaluate(traj, robot, walk))
    pelvis = np.linalg.norm(np.diff(walk.positions[:, 0, :2], axis=0), axis=1).max() * walk.fps
    assert out["static"][0] > 4.0
    assert out["zmp"][0] < 2.0 * max(pelvis, 0.5)
    m = out["zmp"][1]
    assert m["joint_limit_max_rad"] <= 1e-3 and m["velocity_max_ratio"] <= 1.0
    assert m["penetration_max_m"] <= 0.005 and m["self_collision_max_m"] <= 0.002
    assert m["slip_mean_m_s"] < 0.02 and m["slip_frac"] < 0.02
    assert m["zmp_frac"] < out["static"][1]["zmp_frac"] - 0.2
    assert m["tracking_mm"] < out["static"][1]["tracking_mm"]


def test_a_re_plan_starts_where_the_robot_is_and_joins_the_old_plan() -> None:
    """A re-plan (``Balance._replan``) fixes the first frame at the robot's CoM and the last two
    at the plan it replaces (position and velocity), with the ZMP over the support in between."""
    fps, n, h = 30.0, 40, 0.9
    ref = np.zeros((n, 3))
    ref[:, 0] = np.linspace(0.0, 0.3, n)
    ref[:, 2] = h
    supports = [_square(0.15, 0.0, 0.3)] * n
    start = np.array([-0.05, 0.02])  # 5 cm behind, 2 cm aside
    end = ref[-2:, :2]
    plan = plan_com(ref, supports, fps, start, PlanConfig(), end=end)
    assert plan is not None
    np.testing.assert_allclose(plan[0], start, atol=1e-6)
    np.testing.assert_allclose(plan[-2:], end, atol=1e-6)
    normal, offset = _inward_edges(supports[0])
    assert np.all(_zmp(plan, h, fps) @ normal.T >= offset + 0.01 - 1e-4)


def test_a_frame_on_hands_or_knees_is_no_flight() -> None:
    """No foot in contact with a knee on the ground (CMU 49_08: a G1 knee pressed 6 mm into the
    ground by a ballistic plan): such frames get no row; a true flight moves straight."""
    from wbr.solve.com_plan import grounded

    fps, n, h = 30.0, 30, 0.9
    targets = np.zeros((n, 18, 3))
    targets[:, :, 2] = 0.5
    targets[10:20, 2, 2] = 0.05  # a knee down while no foot is in contact
    free = grounded(targets)
    assert free.tolist() == [False] * 10 + [True] * 10 + [False] * 10
    ref = np.zeros((n, 3))
    ref[:, 2] = h
    ref[10:20, 0] = 0.1 * np.sin(np.linspace(0.0, np.pi, 10))  # the body sways over the knee
    supports: list[np.ndarray | None] = [_square(0.0, 0.0)] * 10 + [None] * 10 + [_square(0.0, 0.0)] * 10
    cfg = PlanConfig(smoothing_weight=0.0)
    kneeling = plan_com(ref, supports, fps, np.zeros(2), cfg, free=free)
    flying = plan_com(ref, supports, fps, np.zeros(2), cfg)
    assert kneeling is not None and flying is not None
    assert np.abs(kneeling[12:18, 0] - ref[12:18, 0]).max() < 0.01  # free to follow the sway
    acc = (flying[12:19] - 2.0 * flying[11:18] + flying[10:17]) * fps**2
    np.testing.assert_allclose(acc, 0.0, atol=1e-3)
