"""Dynamic consistency and joint torques on hand-built motions of real robots (docs/design.md, "Metrics")."""

from __future__ import annotations

import math
from dataclasses import replace
from pathlib import Path

import numpy as np
import pytest
from conftest import standing

from wbr.metrics import analyse, evaluate
from wbr.metrics import dynamics as dy
from wbr.metrics.geometry import robot_geometry
from wbr.robot.kinematics import trajectory_from_configurations
from wbr.robot.model import RobotModel
from wbr.types import RobotTrajectory

G = dy.DEFAULT_DYNAMICS.gravity_m_s2


def moved(robot: RobotModel, frames: int, fps: float, root: np.ndarray) -> RobotTrajectory:
    """The nominal pose with its root displaced by ``root`` (T, 3) metres on each frame."""
    qs = np.tile(robot.q_nominal, (frames, 1))
    qs[:, :3] += root
    return trajectory_from_configurations(robot, qs, fps)


def dynamics_of(robot: RobotModel, traj: RobotTrajectory) -> dy.DynamicsAnalysis:
    an = analyse(traj, robot)
    assert an.dynamics is not None
    return an.dynamics


@pytest.mark.parametrize("name", ["talos", "g1"])
def test_standing_still_is_consistent_and_within_torque_limits(name: str, talos: RobotModel, g1: RobotModel) -> None:
    robot = {"talos": talos, "g1": g1}[name]
    m = evaluate(standing(robot, frames=20), robot)
    assert m["dyn_consistent_frac"] == 1.0
    assert m["dyn_residual_p95"] < 1e-9
    assert m["root_speed_max_m_s"] == 0.0 and m["com_acc_max_g"] == 0.0
    assert 0.0 < m["torque_max_ratio"] < 1.0  # gravity loads the joints, within the URDF efforts
    assert m["torque_over_frac"] == 0.0
    dyn = dynamics_of(robot, standing(robot, frames=20))
    # Both feet (and only feet) touch; the least-norm contact forces hold the floating base exactly.
    touching = {dyn.body_names[b] for b in np.flatnonzero(dyn.touching.all(axis=0))}
    assert len(touching) >= 2 and not dyn.touching[:, ~dyn.touching.all(axis=0)].any()
    assert np.nanmax(np.abs(dyn.base_residual)) < 1e-6


def test_held_still_in_the_air_is_never_consistent(talos: RobotModel) -> None:
    dyn = dynamics_of(talos, moved(talos, 20, 30.0, np.array([0.0, 0.0, 0.5])))
    assert not dyn.touching.any()
    # No contact: r = ‖(m g e_z, 0)‖ / (m g) = 1 exactly.
    np.testing.assert_allclose(dyn.residual[dyn.evaluated], 1.0, atol=1e-12)
    m = dy.dynamics_metrics(dyn)
    assert m["dyn_consistent_frac"] == 0.0
    assert m["dyn_airborne_frac"] == 1.0  # every frame, for want of a contact
    assert m["dyn_force_frac"] == m["dyn_support_frac"] == m["dyn_momentum_frac"] == 0.0


def test_constant_velocity_glide_is_consistent(talos: RobotModel) -> None:
    t = np.arange(30) / 30.0
    m = evaluate(moved(talos, 30, 30.0, np.stack([1.0 * t, 0.0 * t, 0.0 * t], axis=1)), talos)
    assert m["dyn_consistent_frac"] == 1.0  # sliding feet are the slip metric's business
    assert m["root_speed_max_m_s"] == pytest.approx(1.0, abs=1e-9)
    assert m["com_acc_max_g"] < 1e-9


def test_two_hertz_sideways_shake_is_mostly_not_consistent(talos: RobotModel) -> None:
    t = np.arange(60) / 30.0
    y = 0.10 * np.sin(2.0 * np.pi * 2.0 * t)
    dyn = dynamics_of(talos, moved(talos, 60, 30.0, np.stack([0.0 * t, y, 0.0 * t], axis=1)))
    m = dy.dynamics_metrics(dyn)
    # 15 frames a period; only the frames at and next to the acceleration's zero crossings (|ÿ| ≤ 0.33 g,
    # the CoP needed within about 10 cm of the feet's outer edges) are within 0.1 body weights.
    assert 0.0 < m["dyn_consistent_frac"] <= 0.25
    assert m["com_acc_max_g"] == pytest.approx(0.10 * (4.0 * np.pi) ** 2 / G, rel=0.02)
    consistent_acc = dyn.com_acc_g[dyn.consistent]
    assert consistent_acc.max() < 0.35
    # A rigid translation has no angular momentum: the contact forces still balance the base exactly.
    assert np.nanmax(np.abs(dyn.base_residual)) < 1e-6
    # Causes: F / (m g) = (0, a, 1) with a = |ÿ| / g lies (a − μ) / √(1 + μ²) outside the cone, over
    # 0.1 once a > 0.822: those frames' force alone is impossible; below, the feet could push
    # that hard but the CoP it needs is off the soles. No angular momentum, no contact lost.
    bad = dyn.evaluated & ~dyn.consistent
    acc = dyn.com_acc_g
    force, support = dy.CAUSES.index("force"), dy.CAUSES.index("support")
    assert np.all(dyn.cause[bad & (acc > 0.83)] == force) and (bad & (acc > 0.83)).any()
    assert np.all(dyn.cause[bad & (acc < 0.81)] == support) and (bad & (acc < 0.81)).any()
    assert np.all(dyn.cause[~bad] == -1)
    assert m["dyn_force_frac"] + m["dyn_support_frac"] == pytest.approx(1.0 - m["dyn_consistent_frac"])


def test_ballistic_arc_without_contact_is_consistent(talos: RobotModel) -> None:
    t = np.arange(13) / 30.0
    z = 0.3 + 2.0 * t - 0.5 * G * t**2  # stays above 0.3 m: no body within 1 cm of the ground
    traj = moved(talos, 13, 30.0, np.stack([0.5 * t, 0.0 * t, z], axis=1))
    dyn = dynamics_of(talos, traj)
    assert not dyn.touching.any()
    assert np.nanmax(dyn.residual) < 1e-9  # central differences of a parabola are exact: F = 0, τ = 0
    m = dy.dynamics_metrics(dyn)
    assert m["dyn_consistent_frac"] == 1.0
    assert m["com_acc_max_g"] == pytest.approx(1.0, abs=1e-9)


@pytest.mark.parametrize("com_z, h", [(1.0, 1.0), (0.1, 0.3)])
def test_point_mass_offset_from_a_frictionless_point_by_hand(com_z: float, h: float) -> None:
    # μ = 0: one column (0, 0, 1, (p - c) × e_z / h) = (0, 0, 1, 0, -d/h, 0) for a point d ahead of the CoM.
    # Holding m g with no moment: λ* = m g / (1 + (d/h)²), r = (d/h) / sqrt(1 + (d/h)²).
    # With the CoM 0.1 m high the moment rows are divided by the 0.3 m floor, not 0.1.
    cfg = replace(dy.DEFAULT_DYNAMICS, friction=0.0)
    d, mass = 0.3, 50.0
    r = dy.centroidal_residual(np.array([[d, 0.0, 0.0]]), np.array([0.0, 0.0, com_z]),
                               np.array([0.0, 0.0, mass * G]), np.zeros(3), mass, cfg)
    ratio = d / h
    assert r == pytest.approx(ratio / math.sqrt(1.0 + ratio**2), abs=1e-12)


def test_causes_of_hand_built_wrenches() -> None:
    # A 0.2 m x 0.1 m sole under a CoM 0.9 m high, μ = 0.7, m = 50 kg.
    mass, com = 50.0, np.array([0.0, 0.0, 0.9])
    sole = np.array([[x, y, 0.0] for x in (-0.1, 0.1) for y in (-0.05, 0.05)])
    weight = np.array([0.0, 0.0, mass * G])
    assert dy.CAUSES[dy.frame_cause(np.zeros((0, 3)), com, weight, mass)] == "airborne"
    # Pushed forward at 1 g: (1, 0, 1) is (1 − 0.7) / √1.49 = 0.25 body weights outside the cone.
    assert dy.CAUSES[dy.frame_cause(sole, com, weight + [mass * G, 0.0, 0.0], mass)] == "force"
    # At 0.3 g the cone holds it, but the CoP must be 0.9 · 0.3 = 0.27 m behind the CoM: off the sole.
    pushed = weight + [0.3 * mass * G, 0.0, 0.0]
    assert dy.centroidal_residual(sole, com, pushed, np.zeros(3), mass) > 0.1
    assert dy.CAUSES[dy.frame_cause(sole, com, pushed, mass)] == "support"
    # Standing still, but a moment of 0.5 m g h about y (a CoP 0.45 m off): only the momentum fails.
    moment = np.array([0.0, 0.5 * mass * G * 0.9, 0.0])
    assert dy.centroidal_residual(sole, com, weight, moment, mass) > 0.1
    assert dy.CAUSES[dy.frame_cause(sole, com, weight, mass)] == "momentum"


def test_no_contact_point_residual_is_the_wrench_over_the_weight() -> None:
    mass = 40.0
    r = dy.centroidal_residual(np.zeros((0, 3)), np.array([0.0, 0.0, 0.2]), np.array([3.0, 4.0, 0.0]) * mass,
                               np.array([0.0, 0.0, 0.3 * 12.0 * mass]), mass)
    assert r == pytest.approx(math.hypot(5.0, 12.0) / G, rel=1e-12)  # τ / max(0.2, 0.3)


def _explicit_nnls(points: np.ndarray, com: np.ndarray, force: np.ndarray, torque: np.ndarray,
                   mass: float) -> float:
    from scipy.optimize import nnls

    h = max(float(com[2]), dy.DEFAULT_DYNAMICS.min_com_height_m)
    a = dy.wrench_columns(points, com, h, dy.DEFAULT_DYNAMICS.friction)
    b = np.concatenate([force, torque / h]) / (mass * G)
    return float(nnls(a, b, maxiter=100 * a.shape[1])[1])


def test_residual_matches_scipy_nnls_on_random_wrenches() -> None:
    rng = np.random.default_rng(7)
    for _ in range(200):
        n = int(rng.integers(1, 40))
        pts = rng.normal(scale=0.2, size=(n, 3))
        pts[:, 2] = rng.uniform(0.0, 0.01)
        com = np.array([0.0, 0.0, 0.9]) + rng.normal(scale=0.3, size=3)
        mass = 60.0
        force = mass * G * np.array([rng.normal(scale=0.5), rng.normal(scale=0.5), 1.0 + rng.normal(scale=0.8)])
        torque = rng.normal(scale=60.0, size=3)
        r = dy.centroidal_residual(pts, com, force, torque, mass)
        assert r == pytest.approx(_explicit_nnls(pts, com, force, torque, mass), abs=1e-9)


def test_every_support_point_and_the_footprint_hull_give_the_same_residual(g1: RobotModel) -> None:
    """On the G1's feet (1,235 and 1,248 hull vertices): the implicit NNLS on every point equals scipy's on
    the explicit matrix, and equals the residual on the vertices of each foot's ground-plane hull alone."""
    from scipy.spatial import ConvexHull

    t = np.arange(40) / 30.0
    traj = moved(g1, 40, 30.0, np.stack([0.0 * t, 0.06 * np.sin(2.0 * np.pi * 1.5 * t), 0.0 * t], axis=1))
    an = analyse(traj, g1)
    dyn = an.dynamics
    assert dyn is not None
    bodies = dy.body_points(robot_geometry(g1))
    touching, heights = dy.touching_bodies(bodies, an.lowest, dyn.frames, dy.DEFAULT_DYNAMICS.touch_height_m)
    import pinocchio as pin

    mass = float(pin.computeTotalMass(g1.model))
    f = dyn.fps
    com = an.kin.com[dyn.frames]
    checked = 0
    for t_ in np.flatnonzero(dyn.evaluated)[::3]:
        pts, owner = dy.contact_points(bodies, an.kin, an.lowest, int(dyn.frames[t_]), touching[t_], heights[t_])
        force = mass * ((com[t_ + 1] - 2 * com[t_] + com[t_ - 1]) * f**2 + np.array([0.0, 0.0, G]))
        torque = np.zeros(3)  # a rigid translation: L = 0
        r = dy.centroidal_residual(pts, com[t_], force, torque, mass)
        assert r == pytest.approx(dyn.residual[t_], abs=1e-12)
        assert r == pytest.approx(_explicit_nnls(pts, com[t_], force, torque, mass), abs=1e-9)
        hull = np.concatenate([pts[owner == b][ConvexHull(pts[owner == b, :2]).vertices] for b in np.unique(owner)])
        assert len(hull) < len(pts) / 5
        assert dy.centroidal_residual(hull, com[t_], force, torque, mass) == pytest.approx(r, abs=1e-9)
        checked += 1
    assert checked >= 4 and 0.0 < float(np.nanmax(dyn.residual)) < 10.0


@pytest.mark.parametrize("fps, k", [(30.0, 1), (15.0, 1), (45.0, 2), (60.0, 2), (100.0, 3), (120.0, 4)])
def test_stride_to_about_thirty_fps(fps: float, k: int) -> None:
    assert dy.stride(fps) == k


def test_a_120_fps_clip_is_checked_on_every_fourth_frame(talos: RobotModel) -> None:
    t = np.arange(48) / 120.0
    dyn = dynamics_of(talos, moved(talos, 48, 120.0, np.stack([0.8 * t, 0.0 * t, 0.0 * t], axis=1)))
    np.testing.assert_array_equal(dyn.frames, np.arange(0, 48, 4))
    assert dyn.fps == 30.0
    assert dy.dynamics_metrics(dyn)["root_speed_max_m_s"] == pytest.approx(0.8, abs=1e-9)


def test_too_short_a_clip_has_no_dynamics(talos: RobotModel) -> None:
    m = evaluate(standing(talos, frames=4), talos)
    for key in ("dyn_consistent_frac", "dyn_residual_median", "torque_max_ratio"):
        assert math.isnan(m[key])


def test_joints_over_their_effort_limit_are_named(talos: RobotModel) -> None:
    # Arms swung fast: the shoulders and elbows need more than their URDF effort.
    t = np.arange(40) / 30.0
    qs = np.tile(talos.q_nominal, (40, 1))
    for k, name in enumerate(talos.joint_names):
        if name.startswith("arm_") and name.split("_")[2] in ("1", "2", "3", "4"):
            qs[:, 7 + k] += 0.5 * np.sin(2.0 * np.pi * 3.0 * t)
    dyn = dynamics_of(talos, trajectory_from_configurations(talos, qs, 30.0))
    over = dyn.joints_over_limit()
    assert over and over[0].joint.startswith("arm_")
    assert {"arm_left_2_joint", "arm_right_2_joint"} <= {o.joint for o in over}
    assert all(np.all(np.diff(o.frames) > 0) for o in over)
    assert over[0].max_ratio == pytest.approx(float(np.nanmax(dyn.torque_ratio)))
    per_joint = dyn.max_ratio_per_joint()
    assert all(per_joint[o.joint] == pytest.approx(o.max_ratio) for o in over)
    assert {o.joint for o in over} == {j for j, v in per_joint.items() if v > 1.0}
    m = dy.dynamics_metrics(dyn)
    assert m["torque_max_ratio"] == pytest.approx(over[0].max_ratio) and 0.0 < m["torque_over_frac"] <= 1.0


def test_solve_summary_has_a_dynamics_line(talos: RobotModel) -> None:
    from wbr.metrics_summary import summarize

    text = summarize(standing(talos, frames=12), talos, 1.0, Path("x.npz"))
    assert "dynamics: 100% of frames consistent" in text
