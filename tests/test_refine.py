"""Whole-clip refinement: Jacobians, casadi FK, hard constraints, smoothing, SQP = NLP, windows."""

from __future__ import annotations

import dataclasses
import itertools

import numpy as np
import pytest
from conftest import standing
from scipy.spatial.transform import Rotation

from wbr.errors import SolverError
from wbr.refine import RefineConfig, refine
from wbr.refine.assemble import build_qp
from wbr.refine.casadi_fk import build_casadi_fk
from wbr.refine.config import CostConfig, RepairsConfig, WindowsConfig
from wbr.refine.kinematics import Kinematics, base_rotations, evaluate, refine_points, retract, sole_corners
from wbr.refine.nlp import solve_window_nlp
from wbr.refine.objective import slacks
from wbr.refine.problem import RefineQP, contact_references
from wbr.refine.sqp import solve_window_sqp
from wbr.refine.synthetic import synthetic_clip
from wbr.refine.windows import clip_data, window_bounds, window_problem
from wbr.robot.kinematics import trajectory_configurations
from wbr.robot.model import RobotModel, load_robot
from wbr.types import Contacts, RobotTrajectory, Targets


def _random_configurations(robot: RobotModel, count: int, seed: int) -> np.ndarray:
    rng = np.random.default_rng(seed)
    qs = np.tile(robot.q_nominal, (count, 1))
    qs[:, 0:3] = rng.normal(size=(count, 3))
    qs[:, 3:7] = Rotation.random(count, random_state=seed).as_quat()
    qs[:, 7:] = rng.uniform(robot.lower, robot.upper, size=(count, len(robot.joint_names)))
    return qs


def _jerk(traj: RobotTrajectory) -> float:
    return float(np.mean(np.abs(np.diff(traj.dof_pos, n=3, axis=0))) * traj.fps**3)


def _tracking_mm(traj: RobotTrajectory, targets: Targets) -> float:
    assert traj.keypoints is not None
    return float(np.mean(np.linalg.norm(traj.keypoints - targets.positions, axis=-1)) * 1000.0)


def _world_corners(kin: Kinematics, frames: np.ndarray, foot: int, corners: np.ndarray) -> np.ndarray:
    """(F, 4, 3) world sole corners of ``foot`` at ``frames``."""
    return kin.foot_pos[frames, foot, None, :] + np.einsum("tij,kj->tki", kin.foot_rot[frames, foot], corners[foot])


def assert_hard_constraints(robot: RobotModel, traj: RobotTrajectory, contacts: Contacts) -> None:
    """Joint, velocity and acceleration limits, contact feet fixed and flat on z = 0, ground.

    Within OSQP's tolerance (``RefineConfig.qp.eps`` = 1e-4, m or rad): 0.1 mm.
    """
    q = trajectory_configurations(robot, traj)
    theta = q[:, 7:]
    assert np.all(theta >= robot.lower - 1e-9) and np.all(theta <= robot.upper + 1e-9)
    vel = np.abs(np.diff(theta, axis=0)) * traj.fps
    assert np.all(vel <= robot.velocity_limit * (1.0 + 1e-6))
    acc = np.abs(np.diff(theta, n=2, axis=0)) * traj.fps**2
    assert np.max(acc) <= robot.problem.acceleration_limit_rad_s2 * (1.0 + 1e-6)
    pts = refine_points(robot)
    kin = evaluate(robot, pts, q)
    corners = sole_corners(robot)
    for i, c in enumerate(contacts.as_array().T):
        on = np.flatnonzero(c)
        # Flat: the foot's z axis is the world's; on the ground: the sole (the lowest plane of the
        # foot's hulls, 0.4 mm below the problem file's sole on both robots) within 1 mm of z = 0.
        assert np.all(kin.foot_rot[on, i, 2, 2] > 1.0 - 1e-8)
        world_corners = _world_corners(kin, on, i, corners)
        assert np.max(np.abs(world_corners[..., 2])) < 1e-3
        # Fixed: the foot does not move between consecutive contact frames.
        same_run = np.flatnonzero(c[1:] & c[:-1])
        moved = np.linalg.norm(kin.foot_pos[same_run + 1, i] - kin.foot_pos[same_run, i], axis=-1)
        assert np.max(moved, initial=0.0) < 1e-4
        swing = np.flatnonzero(~c)
        world_corners = _world_corners(kin, swing, i, corners)
        assert np.min(world_corners[..., 2], initial=1.0) > -2e-4
    assert np.min(kin.points[:, : pts.num_keypoints, 2]) > -1e-4


def test_point_jacobians_match_finite_differences(talos: RobotModel) -> None:
    pts = refine_points(talos)
    qs = _random_configurations(talos, 3, seed=0)
    kin = evaluate(talos, pts, qs, jacobians=True)
    assert kin.point_jac is not None and kin.foot_jac is not None
    eps = 1e-6
    for col in (0, 4, 5, 8, 20, pts.nv - 1):
        dx = np.zeros((3, pts.nv))
        dx[:, col] = eps
        hi, lo = evaluate(talos, pts, retract(qs, dx)), evaluate(talos, pts, retract(qs, -dx))
        np.testing.assert_allclose((hi.points - lo.points) / (2 * eps), kin.point_jac[..., col], atol=1e-6)
        fd_foot = (hi.foot_pos - lo.foot_pos) / (2 * eps)
        np.testing.assert_allclose(fd_foot, kin.foot_jac[:, :, :3, col], atol=1e-6)
        rel = hi.foot_rot @ np.swapaxes(lo.foot_rot, -1, -2)
        rotvec = Rotation.from_matrix(rel.reshape(-1, 3, 3)).as_rotvec().reshape(3, 2, 3) / (2 * eps)
        np.testing.assert_allclose(rotvec, kin.foot_jac[:, :, 3:, col], atol=1e-6)


@pytest.mark.parametrize("name", ["talos", "g1"])
def test_casadi_fk_matches_pinocchio(name: str) -> None:
    robot = load_robot(name)
    pts = refine_points(robot)
    fk = build_casadi_fk(robot, pts)
    qs = _random_configurations(robot, 6, seed=1)
    kin = evaluate(robot, pts, qs)
    rot = base_rotations(qs)
    for t in range(len(qs)):
        points, foot_pos, foot_rot = (np.array(a) for a in fk.function(qs[t, 0:3], rot[t], qs[t, 7:])[:3])
        np.testing.assert_allclose(points.T, kin.points[t], atol=1e-10)
        np.testing.assert_allclose(foot_pos.T, kin.foot_pos[t], atol=1e-10)
        np.testing.assert_allclose(foot_rot[:, :3], kin.foot_rot[t, 0], atol=1e-10)
        np.testing.assert_allclose(foot_rot[:, 3:], kin.foot_rot[t, 1], atol=1e-10)


@pytest.mark.parametrize("name", ["talos", "g1"])
def test_sqp_keeps_hard_constraints_and_halves_jerk(name: str) -> None:
    robot = load_robot(name)
    traj, targets, contacts = synthetic_clip(robot, seconds=3.0, fps=30.0, noise_rad=0.01, seed=2)
    out = refine(traj, robot, targets, contacts, "sqp")
    assert out.num_frames == traj.num_frames and out.joint_names == traj.joint_names
    assert_hard_constraints(robot, out, contacts)
    assert _jerk(out) < 0.5 * _jerk(traj)
    assert _tracking_mm(out, targets) <= 1.1 * _tracking_mm(traj, targets)
    assert out.wall_time_s >= traj.wall_time_s
    # The same problem's own slacks: balance (CoM over the support, as in the per-frame solution) too.
    cfg = RefineConfig()
    pts = refine_points(robot)
    data = clip_data(robot, pts, trajectory_configurations(robot, traj), targets.positions, targets.weights,
                     contacts.as_array(), traj.fps, cfg)
    q_out = trajectory_configurations(robot, out)
    problem = window_problem(robot, pts, data, q_out, 0, out.num_frames, 0, cfg)
    worst = slacks(problem, q_out, evaluate(robot, pts, q_out)).max_violation()
    assert np.isfinite(problem.poly_b).any()
    # Capsule rows are off by default (capsule_rows="none"): self-collision is judged on the hulls.
    del worst["self_collision_m"]
    assert all(v < 2e-4 for v in worst.values()), worst
    assert_metrics_no_worse(robot, traj, out)


def test_sqp_and_nlp_agree_on_a_small_clip(g1: RobotModel) -> None:
    """Same optimum: costs within 1 %, the same inequality constraints active."""
    traj, targets, contacts = synthetic_clip(g1, seconds=0.6, fps=30.0, noise_rad=0.03, seed=3)
    cfg = RefineConfig().with_overrides({
        "sqp": {"tolerance": 1e-8, "step_tolerance": 1e-7, "feasibility_tolerance": 1e-9, "max_iterations": 40},
        "qp": {"eps": 1e-6, "eps_rel": 1e-6},
    })
    pts = refine_points(g1, self_collision=False)  # the nlp has no self-collision rows
    data = clip_data(g1, pts, trajectory_configurations(g1, traj), targets.positions, targets.weights,
                     contacts.as_array(), traj.fps, cfg)
    problem = window_problem(g1, pts, data, data.q_ref, 0, traj.num_frames, 0, cfg)
    # A tight acceleration limit (rad/s²) so that several acceleration constraints are active.
    problem = problem.with_acc_max(np.full(len(g1.joint_names), 20.0))
    sqp = solve_window_sqp(g1, pts, problem, cfg)
    nlp = solve_window_nlp(g1, pts, problem, cfg)
    assert sqp.converged and nlp.converged
    assert abs(sqp.cost - nlp.cost) <= 0.01 * abs(nlp.cost)
    sl_sqp = slacks(problem, sqp.qs, evaluate(g1, pts, sqp.qs))
    sl_nlp = slacks(problem, nlp.qs, evaluate(g1, pts, nlp.qs))
    scales = {
        "lower": 1.0, "upper": 1.0, "velocity": 1.0, "acceleration": 20.0, "ground": 0.1, "balance": 0.1
    }
    active_count = 0
    for field_name, scale in scales.items():
        a = np.asarray(getattr(sl_sqp, field_name))
        b = np.asarray(getattr(sl_nlp, field_name))
        # Interior-point slacks of active constraints stay a little above 0: 0.5 % of the scale.
        act_a, act_b = a < 5e-3 * scale, b < 5e-3 * scale
        np.testing.assert_array_equal(act_a, act_b, err_msg=field_name)
        active_count += int(act_a.sum())
    assert active_count >= 3
    for sl in (sl_sqp, sl_nlp):
        worst = sl.max_violation()
        assert worst["contact_pos_m"] < 1e-6 and worst["contact_rot_rad"] < 1e-6
        assert worst["acceleration_rad_s2"] < 1e-4 and worst["ground_m"] < 1e-7


def test_windows_cover_the_clip_and_stitch(talos: RobotModel) -> None:
    cfg = RefineConfig(windows=WindowsConfig(frames=40, overlap_frames=8))
    bounds = list(window_bounds(100, cfg))
    assert bounds[0] == (0, 40, 0, 32)
    assert bounds[-1][1] == bounds[-1][3] == 100
    for (s0, e0, h0, c0), (s1, e1, h1, c1) in itertools.pairwise(bounds):
        history = cfg.windows.history_frames
        assert s1 == c0 - history and h1 == history and c1 > c0
    traj, targets, contacts = synthetic_clip(talos, seconds=100 / 30.0, fps=30.0, noise_rad=0.01, seed=4)
    windowed = refine(traj, talos, targets, contacts, "sqp", cfg)
    whole = refine(traj, talos, targets, contacts, "sqp", RefineConfig(windows=WindowsConfig(frames=400, overlap_frames=30)))
    assert_hard_constraints(talos, windowed, contacts)
    assert _jerk(windowed) < 0.5 * _jerk(traj)
    # Windows end early in joints the keypoints barely see (wrist rolls); the keypoints agree.
    assert windowed.keypoints is not None and whole.keypoints is not None
    assert np.max(np.linalg.norm(windowed.keypoints - whole.keypoints, axis=-1)) < 2e-3
    assert np.max(np.abs(windowed.dof_pos - whole.dof_pos)) < 0.05


def test_qp_save_load_replays_the_same_solution(talos: RobotModel, tmp_path) -> None:
    traj, targets, contacts = synthetic_clip(
        talos, seconds=0.5, fps=30.0, noise_rad=0.01, seed=5, lift_rad=0.0
    )
    cfg = RefineConfig()
    pts = refine_points(talos)
    data = clip_data(talos, pts, trajectory_configurations(talos, traj), targets.positions, targets.weights,
                     contacts.as_array(), traj.fps, cfg)
    problem = window_problem(talos, pts, data, data.q_ref, 0, traj.num_frames, 0, cfg)
    qp = build_qp(problem, pts, problem.q_init, evaluate(talos, pts, problem.q_init, jacobians=True), 0.1)
    qp.save(tmp_path / "qp.npz")
    again = RefineQP.load(tmp_path / "qp.npz")
    assert (again.P != qp.P).nnz == 0 and np.array_equal(again.h, qp.h) and again.nv == qp.nv
    x, y = qp.solve(), again.solve()
    assert x is not None and y is not None
    np.testing.assert_allclose(x, y, atol=1e-9)
    # The contact equalities of the linearisation hold at the solution.
    np.testing.assert_allclose(qp.A @ x, qp.b, atol=1e-6)


def test_bad_inputs_raise_and_none_passes_through(talos: RobotModel) -> None:
    traj, targets, contacts = synthetic_clip(talos, seconds=0.3, fps=30.0, seed=6)
    assert refine(traj, talos, targets, contacts, "none") is traj
    with pytest.raises(SolverError, match="unknown method"):
        refine(traj, talos, targets, contacts, "lbfgs")
    short = Contacts(contacts.left[:-1], contacts.right[:-1])
    with pytest.raises(SolverError, match="contacts must have"):
        refine(traj, talos, targets, short, "sqp")
    bad = dataclasses.replace(targets, positions=targets.positions[:-1])
    with pytest.raises(SolverError, match="targets.positions"):
        refine(traj, talos, bad, contacts, "sqp")
    with pytest.raises(SolverError, match="overlap_frames"):
        RefineConfig(windows=WindowsConfig(frames=20, overlap_frames=15))


def test_contact_references_split_at_released_frames_and_flatten(talos: RobotModel) -> None:
    """Hand-built foot poses: a run restarts after a released frame; a tilted foot is flattened."""
    pts = refine_points(talos)
    t_count = 6
    foot_pos = np.zeros((t_count, 2, 3))
    foot_pos[:, 0] = [[0.0, 0.1, 0.001]] * 3 + [[0.05, 0.1, 0.02]] + [[0.1, 0.1, 0.002]] * 2
    tilt = Rotation.from_euler("ZYX", [0.3, 0.05, 0.0]).as_matrix()
    foot_rot = np.tile(np.eye(3), (t_count, 2, 1, 1))
    foot_rot[0, 0] = tilt
    kin = Kinematics(np.zeros((t_count, pts.num_points, 3)), foot_pos, foot_rot)
    contact = np.ones((t_count, 2), dtype=bool)
    released = np.zeros(t_count, dtype=bool)
    released[3] = True
    pos, rot = contact_references(pts, kin, contact & ~released[:, None], flat=True)
    centre = foot_pos[0, 0] + tilt @ pts.sole_centres[0]
    centres = pos[:3, 0] + rot[:3, 0] @ pts.sole_centres[0]
    np.testing.assert_allclose(centres, np.tile(centre, (3, 1)), atol=1e-12)
    yaw_only = Rotation.from_euler("z", 0.3).as_matrix()
    np.testing.assert_allclose(rot[:3, 0], np.tile(yaw_only, (3, 1, 1)), atol=1e-12)
    np.testing.assert_allclose(pos[4:, 0], np.tile(foot_pos[4, 0], (2, 1)), atol=1e-12)
    assert np.all(pos[3] == 0.0)


def test_casadi_centre_of_mass_matches_pinocchio(talos: RobotModel) -> None:
    pts = refine_points(talos)
    fk = build_casadi_fk(talos, pts)
    qs = _random_configurations(talos, 4, seed=7)
    kin = evaluate(talos, pts, qs)
    assert kin.com is not None
    rot = base_rotations(qs)
    for t in range(len(qs)):
        com = np.array(fk.function(qs[t, 0:3], rot[t], qs[t, 7:])[3]).ravel()
        np.testing.assert_allclose(com, kin.com[t], atol=1e-10)


def _metrics(traj: RobotTrajectory, robot: RobotModel) -> dict[str, float]:
    from wbr.metrics import evaluate as evaluate_metrics

    return dict(evaluate_metrics(traj, robot).values)


def assert_metrics_no_worse(robot: RobotModel, before: RobotTrajectory, after: RobotTrajectory) -> None:
    """The issue's targets as ``wbr eval`` measures them: hard limits kept (or no worse than per-frame),
    jerk at least halved, tracking at most 10 % worse."""
    b, a = _metrics(before, robot), _metrics(after, robot)
    assert a["joint_limit_max_rad"] <= 1e-3
    assert a["velocity_max_ratio"] <= 1.0
    assert a["penetration_max_m"] <= max(0.005, b["penetration_max_m"] + 1e-4)
    assert a["slip_mean_m_s"] <= max(0.02, b["slip_mean_m_s"] + 1e-3), (b["slip_mean_m_s"], a["slip_mean_m_s"])
    assert a["slip_frac"] <= max(0.02, b["slip_frac"] + 1e-9), (b["slip_frac"], a["slip_frac"])
    assert a["self_collision_max_m"] <= max(0.002, b["self_collision_max_m"] + 1e-4)
    assert np.isnan(b["balance_frac"]) or a["balance_frac"] <= b["balance_frac"] + 1e-9
    assert a["jerk_mean_rad_s3"] <= 0.5 * b["jerk_mean_rad_s3"]
    assert a["tracking_mm"] <= 1.1 * b["tracking_mm"]


def _per_frame_and_sqp(robot: RobotModel, clip) -> tuple[RobotTrajectory, RobotTrajectory]:
    """The per-frame solution of ``clip`` and its sqp refinement (targets and contacts as solved)."""
    from wbr.pipeline import solve_clip

    traj = solve_clip(clip, robot, refine="none")
    weights = np.array([robot.problem.keypoint(k).weight for k in traj.keypoint_names])
    targets = Targets(traj.targets, traj.keypoint_names, weights, traj.fps, traj.prior)
    contacts = Contacts(traj.contacts[:, 0].copy(), traj.contacts[:, 1].copy())
    return traj, refine(traj, robot, targets, contacts, "sqp")


def test_sqp_keeps_the_metrics_on_a_shipped_walk(talos: RobotModel) -> None:
    """The first 2 s of the shipped CMU walk, solved per frame then refined: feet lift off and touch
    down, frames where a foot touches the ground outside a labelled contact are held."""
    from pathlib import Path

    from wbr.io.load import load_clip

    clip = load_clip(Path(__file__).resolve().parent.parent / "examples" / "clips" / "walk.npz")
    clip = dataclasses.replace(clip, positions=clip.positions[:60])
    traj, out = _per_frame_and_sqp(talos, clip)
    assert_metrics_no_worse(talos, traj, out)


def test_sqp_holds_touching_feet_and_keeps_slip(talos: RobotModel) -> None:
    """Synthetic lift: the frames next to the lift touch the ground without a labelled contact."""
    traj, targets, contacts = synthetic_clip(talos, seconds=3.0, fps=30.0, noise_rad=0.01, seed=8)
    from wbr.refine.kinematics import foot_heights

    q = trajectory_configurations(talos, traj)
    touching = foot_heights(talos, q) < RefineConfig().contacts.touch_height_m
    assert np.any(touching & ~contacts.as_array())  # the case the holds are for
    out = refine(traj, talos, targets, contacts, "sqp")
    assert_metrics_no_worse(talos, traj, out)
    # Held frames keep the per-frame pose of the foot (horizontally: a sole below the ground is
    # lifted straight up onto it).
    pts = refine_points(talos, self_collision=False)
    k0, k1 = evaluate(talos, pts, q), evaluate(talos, pts, trajectory_configurations(talos, out))
    held = touching & ~contacts.as_array()
    assert np.max(np.linalg.norm(k1.foot_pos[held][:, :2] - k0.foot_pos[held][:, :2], axis=-1)) < 2e-4
    assert np.all(k1.foot_pos[held][:, 2] >= k0.foot_pos[held][:, 2] - 2e-4)


def test_acceleration_no_worse_than_per_frame_and_reported(g1: RobotModel) -> None:
    """Per-frame accelerations above the limit bound the refinement there, and are reported."""
    traj, targets, contacts = synthetic_clip(g1, seconds=1.0, fps=30.0, noise_rad=0.03, seed=9)
    cfg = RefineConfig()
    pts = refine_points(g1, self_collision=False)
    q = trajectory_configurations(g1, traj)
    data = clip_data(g1, pts, q, targets.positions, targets.weights, contacts.as_array(), traj.fps, cfg)
    acc_ref = np.abs(np.diff(data.q_ref[:, 7:], n=2, axis=0)) * traj.fps**2
    limit = g1.problem.acceleration_limit_rad_s2 * cfg.limits.limit_margin
    assert np.any(acc_ref > limit)
    np.testing.assert_allclose(data.acc_max[1:-1], np.maximum(limit, acc_ref * 1.001 + 1e-6))
    out = refine(traj, g1, targets, contacts, "sqp")
    acc = np.abs(np.diff(out.dof_pos, n=2, axis=0)) * traj.fps**2
    assert np.all(acc <= np.maximum(limit, acc_ref * 1.001 + 1e-6) * (1.0 + 1e-3) + 1e-3)
    over = {int(t) + 1 for t in np.flatnonzero(np.any(acc > g1.problem.acceleration_limit_rad_s2 * (1 + 1e-6), axis=1))}
    reported = {r.frame for r in out.relaxations if r.constraint == "acceleration_limit"}
    assert over <= reported


def test_hull_distance_jacobians_match_finite_differences(talos: RobotModel) -> None:
    from wbr.metrics.geometry import robot_geometry

    pts = refine_points(talos, self_collision=False)
    traj, _, _ = synthetic_clip(talos, seconds=0.2, fps=30.0, seed=10)
    qs = trajectory_configurations(talos, traj)[:3]
    pairs = robot_geometry(talos).pair_index[[0, 50, 200, 400]]
    hull = (np.repeat(np.arange(3), len(pairs)), np.tile(pairs, 3))
    kin = evaluate(talos, pts, qs, jacobians=True, hull=hull)
    assert kin.hull_jac is not None and kin.hull_dist is not None
    eps = 1e-6
    for col in (0, 2, 4, 5, 8, 20, pts.nv - 1):
        dx = np.zeros((3, pts.nv))
        dx[:, col] = eps
        hi, lo = evaluate(talos, pts, retract(qs, dx), hull=hull), evaluate(talos, pts, retract(qs, -dx), hull=hull)
        np.testing.assert_allclose((hi.hull_dist - lo.hull_dist) / (2 * eps), kin.hull_jac[:, col], atol=1e-5)


def test_hull_repairs_find_nothing_on_the_per_frame_solution(talos: RobotModel) -> None:
    from wbr.refine.repair import hull_repairs

    traj, _, _ = synthetic_clip(talos, seconds=0.5, fps=30.0, seed=11)
    q = trajectory_configurations(talos, traj)
    rows, frames = hull_repairs(talos, q, q, 1e-3)
    assert len(rows.frames) == 0 and len(frames) == 0


def test_sqp_keeps_the_metrics_at_120_fps(talos: RobotModel) -> None:
    """The shipped walk resampled to 120 fps (the rate of raw CMU mocap), 1.5 s: the per-frame
    solution's jitter is frame-to-frame, so a smoothing weight stated in physical units (the
    30 fps one applied as is) over-smooths at 120 fps and loses tracking; stated per frame
    (``RefineConfig.cost.smoothing_fps``) it halves the jerk and keeps tracking and the hard targets."""
    from pathlib import Path

    from wbr.io.load import load_clip
    from wbr.io.resample import resample_clip

    clip = load_clip(Path(__file__).resolve().parent.parent / "examples" / "clips" / "walk.npz")
    clip = resample_clip(dataclasses.replace(clip, positions=clip.positions[:46]), 120.0)
    assert clip.fps == 120.0 and clip.num_frames == 181
    traj, out = _per_frame_and_sqp(talos, clip)
    assert_metrics_no_worse(talos, traj, out)
    # The velocity and acceleration rows are closed to a fraction of their limit, not to a
    # tolerance in rad per frame (1e-4 rad/frame is 0.012 rad/s at 120 fps).
    q = trajectory_configurations(talos, out)
    vel = np.abs(np.diff(q[:, 7:], axis=0)) * out.fps
    assert np.all(vel <= talos.velocity_limit * 0.998)


def test_qp_conditioning_does_not_depend_on_the_frame_rate(talos: RobotModel) -> None:
    """The same window read at 30 and at 120 fps: the cost matrix is the same (the smoothing weight
    is stated per frame at ``smoothing_fps``), and the velocity/acceleration rows are in fractions
    of their limit (slack 1 at rest), so OSQP sees the same scales at both rates. With a physical
    weight (``smoothing_fps=None``) the smoothing entries grow by 4⁶ = 4096."""
    traj, targets, contacts = synthetic_clip(
        talos, seconds=0.5, fps=30.0, noise_rad=0.01, seed=12, lift_rad=0.0
    )
    pts = refine_points(talos, self_collision=False)
    q = trajectory_configurations(talos, traj)

    def qp_at(fps: float, smoothing_fps: float | None) -> RefineQP:
        cfg = RefineConfig(cost=CostConfig(smoothing_fps=smoothing_fps))
        data = clip_data(talos, pts, q, targets.positions, targets.weights, contacts.as_array(), fps, cfg)
        problem = window_problem(talos, pts, data, data.q_ref, 0, len(q), 0, cfg)
        kin = evaluate(talos, pts, problem.q_init, jacobians=True)
        return build_qp(problem, pts, problem.q_init, kin, 0.1)

    slow, fast = qp_at(30.0, 30.0), qp_at(120.0, 30.0)
    assert abs(slow.P - fast.P).max() < 1e-12 * abs(slow.P).max()
    for qp in (slow, fast):
        # Slack 1 − (used fraction of the limit): near 1 for the slow joints of the clip at both
        # rates (in rad per frame the 120 fps acceleration slacks would be 16 times smaller).
        linear = qp.h[: qp.linear_rows]
        assert qp.linear_rows > 0 and 0.5 < np.median(linear) < 1.5
    # The smoothing part of P (P less P with a negligible smoothing weight).
    physical = qp_at(120.0, None)
    smooth_slow = abs(slow.P - qp_at(30.0, 1e-3).P).max()
    smooth_fast = abs(physical.P - qp_at(120.0, 1e-3).P).max()
    np.testing.assert_allclose(smooth_fast / smooth_slow, 4.0**6, rtol=1e-6)


@pytest.mark.parametrize("name", ["talos", "g1"])
def test_hand_box_contains_the_hand_hulls_in_any_arm_pose(name: str) -> None:
    """The hand's ground points bound its collision geometry wherever the arm puts it."""
    import pinocchio as pin

    from wbr.geometry.shapes import geometry_points
    from wbr.refine.kinematics import HAND_KEYPOINTS, hand_ground_points

    robot = load_robot(name)
    model, cm = robot.model, robot.collision_model
    data, gdata = model.createData(), pin.GeometryData(cm)
    for q in _random_configurations(robot, 3, seed=5):
        q = q.copy()
        pin.framesForwardKinematics(model, data, q)
        pin.updateGeometryPlacements(model, data, cm, gdata)
        for kp in HAND_KEYPOINTS:
            box = hand_ground_points(robot, kp)
            assert box.shape == (8, 3)
            fid = model.getFrameId(robot.problem.keypoint(kp).frame)
            to_wrist = data.oMf[fid].inverse()
            for g, go in enumerate(cm.geometryObjects):
                if go.parentJoint != model.frames[fid].parentJoint:
                    continue  # fingers move with their own joints; the wrist link's hulls are rigid
                world = geometry_points(go.geometry) @ np.asarray(gdata.oMg[g].rotation).T + np.asarray(gdata.oMg[g].translation)
                local = world @ np.asarray(to_wrist.rotation).T + np.asarray(to_wrist.translation)
                assert np.all(local >= box.min(axis=0) - 1e-9) and np.all(local <= box.max(axis=0) + 1e-9)


def test_no_balance_rows_where_the_per_frame_com_is_outside(talos: RobotModel) -> None:
    """The balance metric counts frames outside the support: where the per-frame CoM is already
    outside, the refinement gets no half-planes (it was held to that CoM, and reproduced the
    per-frame solver's arm throws at contact switches); inside, the polygon holds it."""
    from wbr.refine.problem import support_halfplanes

    pts = refine_points(talos, self_collision=False)
    qs = np.tile(talos.q_nominal, (2, 1))
    kin = evaluate(talos, pts, qs)
    contact = np.array([[True, False], [True, False]])
    centre = kin.foot_pos[:, 0] + np.einsum("tij,j->ti", kin.foot_rot[:, 0], pts.sole_centres[0])
    com = centre.copy()
    com[1, 1] += 0.3  # 30 cm beside the left foot
    poly_a, poly_b = support_halfplanes(pts, kin.foot_pos, kin.foot_rot, contact, com)
    assert np.isfinite(poly_b[0]).sum() >= 4
    assert np.all(poly_a[0, np.isfinite(poly_b[0])] @ com[0, :2] < poly_b[0, np.isfinite(poly_b[0])])
    assert not np.isfinite(poly_b[1]).any()


def _g1_hand_by_the_pelvis(g1: RobotModel) -> tuple[RobotTrajectory, Targets, Contacts]:
    """1 s standing, right hand 2 mm from the pelvis's hull and 6 mm from the torso's (capsules
    25-40 mm into each other), the arm jittering; the targets pull the hand in toward the torso."""
    from wbr.robot.kinematics import keypoint_positions
    from wbr.skeleton import CANONICAL_JOINTS

    names = list(g1.joint_names)
    arm = {"right_shoulder_pitch_joint": -0.37, "right_shoulder_roll_joint": -0.45, "waist_pitch_joint": 0.08,
           "right_shoulder_yaw_joint": 1.78, "right_elbow_joint": 0.7, "right_wrist_roll_joint": 0.72,
           "right_wrist_pitch_joint": -1.15, "right_wrist_yaw_joint": 1.57}
    t_count = 30
    q = np.tile(g1.q_nominal, (t_count, 1))
    cols = [7 + names.index(n) for n in arm]
    q[:, cols] = list(arm.values())
    noisy = q.copy()
    noisy[:, cols] += 0.01 * np.random.default_rng(0).standard_normal((t_count, len(cols)))
    inward = q.copy()
    inward[:, 7 + names.index("right_shoulder_roll_joint")] = -0.3
    clean = keypoint_positions(g1, inward)
    weights = np.array([g1.problem.keypoint(k).weight for k in CANONICAL_JOINTS])
    contacts = Contacts(np.ones(t_count, dtype=bool), np.ones(t_count, dtype=bool))
    traj = RobotTrajectory(
        root_pos=noisy[:, :3], root_quat_xyzw=noisy[:, 3:7], joint_names=g1.joint_names, dof_pos=noisy[:, 7:],
        fps=30.0, robot="g1", targets=clean, keypoints=keypoint_positions(g1, noisy),
        keypoint_names=CANONICAL_JOINTS, contacts=contacts.as_array(), prior="synthetic",
    )
    return traj, Targets(clean, CANONICAL_JOINTS, weights, 30.0, "synthetic"), contacts


def test_hull_rows_guard_pairs_the_capsules_leave_free(g1: RobotModel) -> None:
    """G1's hand capsule is far fatter than its hull: the capsule rows leave hand-pelvis/torso free
    (capsules overlapping in the per-frame solution), and smoothing used to push the hand into
    the body (6 mm here, 40 mm on a Bandai walk). The hull rows taken from the per-frame solution
    keep it no deeper than per-frame, without the repair pass."""
    from wbr.refine.repair import hull_depths

    traj, targets, contacts = _g1_hand_by_the_pelvis(g1)
    depth0 = float(hull_depths(g1, trajectory_configurations(g1, traj)).max())
    bare = RefineConfig(repairs=RepairsConfig(rounds=0, fallback=False))
    out = refine(traj, g1, targets, contacts, "sqp", bare)
    assert float(hull_depths(g1, trajectory_configurations(g1, out)).max()) <= depth0 + 2e-4
    assert _jerk(out) < 0.5 * _jerk(traj)
    # Without them (capsule rows only), the case this is for.
    free = refine(traj, g1, targets, contacts, "sqp", bare.with_overrides({"self_collision.hull_reach_m": 0.0}))
    assert float(hull_depths(g1, trajectory_configurations(g1, free)).max()) > depth0 + 2e-3


def test_fall_back_replaces_unresolved_frames_within_the_velocity_limits(g1: RobotModel) -> None:
    """Frames the refinement could not make as good as per-frame are replaced by a span of per-frame
    frames whose seams keep every joint step within the velocity limit; the span is reported."""
    from wbr.refine import _broken_contacts, _fall_back

    traj, targets, contacts = synthetic_clip(g1, seconds=2.0, fps=30.0, noise_rad=0.0, seed=3)
    cfg = RefineConfig()
    pts = refine_points(g1)
    q_ref = trajectory_configurations(g1, traj)
    data = clip_data(g1, pts, q_ref, targets.positions, targets.weights, contacts.as_array(), traj.fps, cfg)
    # A "refined" clip far from per-frame in the middle (a 1.5 rad hump on a wrist): a seam in the
    # middle of the hump would step further than the velocity limit allows in one frame.
    qs = data.q_ref.copy()
    j = 7 + g1.joint_names.index("right_wrist_yaw_joint")
    t = np.arange(len(qs))
    qs[:, j] += 1.5 * np.exp(-(((t - 30) / 8.0) ** 2))
    assert len(_broken_contacts(data, *_feet(g1, pts, qs), cfg.repairs)) == 0
    out, rel = _fall_back(g1, data, qs, np.array([29, 31]), cfg)
    frames = sorted(r.frame for r in rel)
    assert {r.constraint for r in rel} == {"refinement"}
    assert frames == list(range(frames[0], frames[-1] + 1)) and frames[0] <= 26 and frames[-1] >= 34
    np.testing.assert_array_equal(out[frames], data.q_ref[frames])
    outside = np.setdiff1d(t, frames)
    np.testing.assert_array_equal(out[outside], qs[outside])
    step = np.abs(np.diff(out[:, 7:], axis=0)) * traj.fps
    assert np.all(step <= g1.velocity_limit * cfg.limits.limit_margin * (1 + 1e-9))
    # A contact foot moved off its pose is found.
    moved = data.q_ref.copy()
    moved[10, 0] += 0.005
    assert list(_broken_contacts(data, *_feet(g1, pts, moved), cfg.repairs)) == [10]


def test_fall_back_blends_back_when_no_seam_is_within_the_velocity_limits(g1: RobotModel) -> None:
    """Where the refined and per-frame motions stay further apart than one frame's velocity budget
    after the frames that fell back, the span no longer runs to the clip's end: the motions are
    joined by a blend within the velocity limits, if ``accept`` passes its frames; else it does."""
    from wbr.refine import _fall_back

    traj, targets, contacts = synthetic_clip(g1, seconds=2.0, fps=30.0, noise_rad=0.0, seed=3)
    cfg = RefineConfig()
    pts = refine_points(g1)
    q_ref = trajectory_configurations(g1, traj)
    data = clip_data(g1, pts, q_ref, targets.positions, targets.weights, contacts.as_array(), traj.fps, cfg)
    j = 7 + g1.joint_names.index("right_wrist_yaw_joint")
    vmax = g1.velocity_limit[j - 7] * cfg.limits.limit_margin / traj.fps
    qs = data.q_ref.copy()
    qs[20:, j] += 1.5 * vmax  # from frame 20 on, further from per-frame than a frame's step
    seen: list[np.ndarray] = []

    def accept(q: np.ndarray, frames: np.ndarray) -> bool:
        seen.append(frames)
        return True

    out, rel = _fall_back(g1, data, qs, np.array([29, 31]), cfg, accept)
    frames = sorted(r.frame for r in rel)
    assert frames[-1] < len(qs) - 1  # not to the clip's end
    assert frames[-1] <= 31 + 3 + max(cfg.repairs.blend_frames) and seen
    np.testing.assert_array_equal(out[frames[-1] + 1 :], qs[frames[-1] + 1 :])  # refined after the blend
    step = np.abs(np.diff(out[:, 7:], axis=0)) * traj.fps
    assert np.all(step <= g1.velocity_limit * cfg.limits.limit_margin * (1 + 1e-9))
    # A blend its check refuses is not used: per-frame to the clip's end, as without a check.
    out, rel = _fall_back(g1, data, qs, np.array([29, 31]), cfg, lambda q, f: False)
    assert max(r.frame for r in rel) == len(qs) - 1
    same, _ = _fall_back(g1, data, qs, np.array([29, 31]), cfg)
    np.testing.assert_array_equal(out, same)


def _feet(robot: RobotModel, pts, qs: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    kin = evaluate(robot, pts, qs)
    return kin.foot_pos, kin.foot_rot


def test_lift_off_steps_are_smoothed_less(talos: RobotModel) -> None:
    """The differences spanning a lift-off step (a foot down at t - 1, none at t) weigh
    ``liftoff_smoothing``: there the per-frame solution, whose base stalled over the stance foot,
    jumps to the targets, and the fully smoothed refinement lagged 14-16 cm behind (G1 dashes)."""
    from wbr.refine.problem import D3, difference_weights, smoothing_matrix

    traj, targets, contacts = synthetic_clip(talos, seconds=1.0, fps=30.0, noise_rad=0.0, seed=4)
    labels = contacts.as_array().copy()
    labels[12:18] = False  # a flight phase: lift-off on the step 11 -> 12
    cfg = RefineConfig()
    pts = refine_points(talos, self_collision=False)
    data = clip_data(talos, pts, trajectory_configurations(talos, traj), targets.positions, targets.weights,
                     labels, traj.fps, cfg)
    expected = np.ones(traj.num_frames)
    expected[12] = cfg.cost.liftoff_smoothing
    np.testing.assert_array_equal(data.step_weight, expected)
    w = difference_weights(data.step_weight, traj.num_frames, 4)
    assert np.flatnonzero(w < 1.0).tolist() == [9, 10, 11]  # the jerk rows spanning frames 11 and 12
    # The matrix is Σ_s w_s d_s d_sᵀ over the jerk rows.
    t_count = traj.num_frames
    lmat = smoothing_matrix(t_count, 30.0, 0.0, 1.0, data.step_weight).toarray()
    manual = np.zeros((t_count, t_count))
    for s, ws in enumerate(w):
        d = np.zeros(t_count)
        d[s : s + 4] = D3
        manual += ws * 30.0**6 * np.outer(d, d)
    np.testing.assert_allclose(lmat, manual, rtol=1e-12, atol=1e-6)


def test_capsule_closest_points_with_a_point_segment() -> None:
    """A capsule of zero length (a sphere) as either segment: the distance is the point's to the
    other segment (the refinement's own clamping had returned the distance to an end point)."""
    from wbr.refine.collision import closest_points

    a, b = np.array([[-1.0, 0.0, 0.0]]), np.array([[1.0, 0.0, 0.0]])
    point = np.array([[0.2, 0.5, 0.0]])
    for first, second in (((a, b), (point, point)), ((point, point), (a, b))):
        p, q = closest_points(first[0], first[1], second[0], second[1])
        assert np.linalg.norm(p - q, axis=-1) == pytest.approx([0.5])


def test_osqp_setup_factorises_once_and_solves_the_same() -> None:
    """``osqp_setup`` (rho given: no second factorisation) gives OSQP's own setup's solution."""
    import osqp
    import scipy.sparse as sp

    from wbr.refine.problem import osqp_setup

    rng = np.random.default_rng(0)
    n, m = 40, 25
    half = sp.random(n, n, 0.1, random_state=1)
    p_mat = sp.triu(half @ half.T + sp.eye(n), format="csc")
    a_mat = sp.random(m, n, 0.2, random_state=2, format="csc")
    q, lower, upper = rng.normal(size=n), -np.ones(m), np.ones(m)
    settings = {"eps_abs": 1e-8, "eps_rel": 1e-8, "verbose": False, "rho": 0.37, "polishing": False}
    plain, once = osqp.OSQP(), osqp.OSQP()
    plain.setup(p_mat, q, a_mat, lower, upper, **settings)
    osqp_setup(once, p_mat, q, a_mat, lower, upper, **settings)
    assert once.settings.rho == pytest.approx(0.37)
    np.testing.assert_array_equal(plain.solve(raise_error=False).x, once.solve(raise_error=False).x)


def test_chord_qp_at_its_linearisation_is_the_same_qp(talos: RobotModel) -> None:
    """At the iterate it was built at, a chord QP has the QP's vectors, and solving it with the
    QP's factorisation gives the QP's solution (to OSQP's tolerance); farther away its residuals
    are those of the new iterate."""
    from wbr.refine.assemble import chord_qp

    traj, targets, contacts = synthetic_clip(talos, seconds=1.0, fps=30.0, noise_rad=0.01, seed=5)
    cfg = RefineConfig()
    pts = refine_points(talos)
    data = clip_data(talos, pts, trajectory_configurations(talos, traj), targets.positions, targets.weights,
                     contacts.as_array(), traj.fps, cfg)
    problem = window_problem(talos, pts, data, data.q_ref, 0, traj.num_frames, 0, cfg)
    active = np.isfinite(problem.coll_min)
    q0 = problem.q_init
    kin = evaluate(talos, pts, q0, jacobians=True, coll_active=active)
    qp = build_qp(problem, pts, q0, kin, 0.3, None, (0.5, 0.01))
    chord = chord_qp(problem, q0, evaluate(talos, pts, q0, coll_active=active), qp, kin)
    for name in ("q", "h", "b", "lb", "ub"):
        np.testing.assert_allclose(getattr(chord, name), getattr(qp, name), atol=1e-12)
    x, hint = qp.solve_hinted(1e-6, activation=0.03, polish=False, eps_rel=1e-6)
    assert x is not None and hint is not None
    again, _ = chord.solve_chord(hint, 1e-6, 1e-6)
    assert again is not None
    np.testing.assert_allclose(again, x, atol=1e-5)
    # At the step's end: the same matrices, the residuals there (the contact equalities' right-hand
    # side is the new contact error: the linearisation's, second order in the step).
    q1 = retract(q0, x.reshape(problem.num_frames, problem.nv))
    later = chord_qp(problem, q1, evaluate(talos, pts, q1, coll_active=active), qp, kin)
    assert later.P is qp.P and later.G is qp.G and later.A is qp.A
    assert 0.0 < np.max(np.abs(later.b)) < np.max(np.abs(x)) ** 2
    step, _ = later.solve_chord(hint, 1e-6, 1e-6)
    assert step is not None and np.max(np.abs(step)) < 0.1 * np.max(np.abs(x))


def test_capsule_distances_beyond_the_reach_are_lower_bounds(talos: RobotModel) -> None:
    """``capsule_distances_at(..., reach=r)``: exact below r, a lower bound (at least r) beyond."""
    import pinocchio as pin

    from wbr.refine.collision import capsule_distances_at

    caps = refine_points(talos).capsules
    assert caps is not None

    qs = _random_configurations(talos, 6, seed=3)
    data = talos.model.createData()
    rot = np.empty((len(qs), len(caps.joint_ids), 3, 3))
    pos = np.empty((len(qs), len(caps.joint_ids), 3))
    for t, q in enumerate(qs):
        pin.forwardKinematics(talos.model, data, q)
        for c, j in enumerate(caps.joint_ids):
            rot[t, c], pos[t, c] = data.oMi[int(j)].rotation, data.oMi[int(j)].translation
    frames, pairs = np.nonzero(np.ones((len(qs), len(caps.pairs)), dtype=bool))
    exact, _, _ = capsule_distances_at(caps, rot, pos, frames, pairs)
    bounded, _, _ = capsule_distances_at(caps, rot, pos, frames, pairs, reach=0.1)
    near = exact < 0.05
    assert near.any() and (~near).any()
    np.testing.assert_allclose(bounded[bounded < 0.1], exact[bounded < 0.1], atol=1e-12)
    assert np.all(bounded <= exact + 1e-12) and np.all(bounded[exact >= 0.1] >= 0.0)


@pytest.mark.parametrize("name", ["talos", "g1"])
def test_ground_repair_heights_and_jacobians(name: str) -> None:
    """The ground repair rows' heights are the metrics' lowest points (exact where they may be low,
    lower bounds elsewhere), and their Jacobians match finite differences."""
    from wbr.metrics.geometry import lowest_points, robot_geometry
    from wbr.metrics.kinematics import compute_kinematics
    from wbr.refine.repair import shape_heights

    robot = load_robot(name)
    traj, _, _ = synthetic_clip(robot, seconds=0.2, fps=30.0, noise_rad=0.3, seed=2)
    qs = trajectory_configurations(robot, traj)
    metric = lowest_points(robot_geometry(robot), compute_kinematics(robot, traj)).z
    np.testing.assert_allclose(shape_heights(robot, qs), metric, atol=1e-12)
    bounded = shape_heights(robot, qs, below=0.05)
    low = metric < 0.05
    np.testing.assert_allclose(bounded[low], metric[low], atol=1e-12)
    assert np.all(bounded <= metric + 1e-12) and np.all(bounded[~low] >= 0.05)
    # Random base orientations: no shape face parallel to the ground (a tie between support points
    # makes the height's derivative one-sided).
    qs = _random_configurations(robot, 3, seed=4)
    frames = np.repeat(np.arange(len(qs)), metric.shape[1])
    shapes = np.tile(np.arange(metric.shape[1]), len(qs))
    pts = refine_points(robot)
    kin = evaluate(robot, pts, qs, jacobians=True, low=(frames, shapes))
    assert kin.low_z is not None and kin.low_jac is not None
    np.testing.assert_allclose(kin.low_z, shape_heights(robot, qs).ravel(), atol=1e-12)
    for k in range(pts.nv):
        dx = np.zeros((len(qs), pts.nv))
        dx[:, k] = 1e-6
        hi = evaluate(robot, pts, retract(qs, dx), low=(frames, shapes)).low_z
        lo = evaluate(robot, pts, retract(qs, -dx), low=(frames, shapes)).low_z
        assert hi is not None and lo is not None
        np.testing.assert_allclose((hi - lo) / 2e-6, kin.low_jac[:, k], atol=1e-6)


def test_window_returning_its_start_across_a_seam_jump_is_re_seamed(talos: RobotModel) -> None:
    """A window whose starting iterate jumps at the previous window's last frame (the previous
    window moved a swing hip far from per-frame there, the per-frame solution follows) and whose
    solver accepts no step (returns that iterate as feasible: CMU 07_05 on TALOS at 120 fps, 4.5x
    the velocity limit at frames 149-150) must not keep the jump: the jump is spread over the free
    overlap frames and the window solved again."""
    from wbr.refine.sqp import WindowResult
    from wbr.refine.windows import refine_clip

    def ratio(qs: np.ndarray) -> float:
        return float(np.max(np.abs(np.diff(qs[:, 7:], axis=0)) * fps / talos.velocity_limit))

    fps = 120.0
    traj, targets, contacts = synthetic_clip(talos, seconds=100 / fps, fps=fps, noise_rad=0.0, seed=2)
    cfg = RefineConfig()
    pts = refine_points(talos, False)
    q_ref = trajectory_configurations(talos, traj)
    data = clip_data(talos, pts, q_ref, targets.positions, targets.weights, contacts.as_array(), fps, cfg)
    j = 7 + talos.joint_names.index("leg_right_3_joint")
    calls: list[int] = []

    def solver(robot, pts, problem, config) -> WindowResult:
        calls.append(problem.start)
        qs = problem.q_init.copy()
        if problem.start == 0:
            # The first window drifts 0.2 rad from per-frame, within the limits, towards its end.
            qs[:, j] += 0.2 * np.clip(np.arange(len(qs)) / 30.0, 0.0, 1.0)
        # The next one accepts no step: it returns its start as it is.
        return WindowResult(qs, 0.0, 0.0, 1, False, True)

    assert ratio(data.q_ref) < 1.0
    qs, relaxations = refine_clip(talos, pts, data, cfg, solver)
    assert calls[:2] == [0, 45]
    assert ratio(qs) <= 1.0 + 1e-6
    # The committed frames of the first window are kept; the re-seamed frames reach per-frame.
    np.testing.assert_array_equal(qs[:48, j], data.q_ref[:48, j] + 0.2 * np.clip(np.arange(48) / 30.0, 0.0, 1.0))
    np.testing.assert_allclose(qs[60:, j], data.q_ref[60:, j])
    assert not relaxations


def test_steps_over_the_velocity_limits_fall_back_whatever_the_fallback_setting(
    talos: RobotModel, monkeypatch: pytest.MonkeyPatch
) -> None:
    """The last resort: a refined clip that still steps faster than the velocity limits (here a
    window stub leaving a 0.3 rad jump) gets per-frame frames around the jump, reported."""
    import wbr.refine.windows as windows_module  # where ``refine`` takes its window solver from

    fps = 60.0
    traj, targets, contacts = synthetic_clip(talos, seconds=1.0, fps=fps, noise_rad=0.0, seed=5)
    j = 7 + talos.joint_names.index("arm_left_4_joint")

    def jumping(robot, pts, data, config, solver, q_start=None, hull=None, only=None, ground=None):
        qs = (data.q_ref if q_start is None else q_start).copy()
        if only is None:
            qs[30:, j] += 0.3
        return qs, ()

    monkeypatch.setattr(windows_module, "refine_clip", jumping)
    cfg = RefineConfig(repairs=RepairsConfig(rounds=0, fallback=False))
    out = refine(traj, talos, targets, contacts, "sqp", cfg)
    assert np.max(np.abs(np.diff(out.dof_pos, axis=0)) * fps / talos.velocity_limit) <= 1.0 + 1e-6
    fell = sorted(r.frame for r in out.relaxations if r.constraint == "refinement")
    assert fell and fell[0] <= 30 < fell[-1] + 1


def test_com_outside_matches_the_metrics_test(talos: RobotModel) -> None:
    """``com_outside`` (edge-line margins, the metrics' test only near an edge) decides as
    ``wbr.geometry.polygon.point_in_hull`` does, CoMs on corners, edges and coinciding feet included."""
    from wbr.geometry.polygon import point_in_hull
    from wbr.refine.repair import com_outside, support_corners

    rng = np.random.default_rng(3)
    count = 3000
    foot_pos = np.zeros((count, 2, 3))
    foot_pos[:, 0, 1], foot_pos[:, 1, 1] = 0.1, -0.1
    foot_pos[:, :, :2] += rng.normal(size=(count, 2, 2)) * 0.1
    foot_rot = Rotation.from_euler("z", rng.normal(size=(2 * count, 1)) * 0.5).as_matrix().reshape(count, 2, 3, 3)
    foot_pos[::37, 1], foot_rot[::37, 1] = foot_pos[::37, 0], foot_rot[::37, 0]
    contact = rng.random((count, 2)) < 0.7
    com = rng.normal(size=(count, 3)) * 0.15
    corners = support_corners(talos, foot_pos, foot_rot)
    for t in range(0, count, 20):
        f = 0 if contact[t, 0] else 1
        com[t, :2] = corners[t, f, 0] if t % 40 else 0.5 * (corners[t, f, 0] + corners[t, f, 1])
    expected = np.zeros(count, dtype=bool)
    for t in np.flatnonzero(contact.any(axis=1)):
        expected[t] = not point_in_hull(com[t, :2], corners[t, contact[t]].reshape(-1, 2))
    np.testing.assert_array_equal(com_outside(talos, com, foot_pos, foot_rot, contact), expected)


def test_hull_model_distances_are_the_full_models(talos: RobotModel) -> None:
    """The reduced collision model of ``evaluate``'s hull rows gives the full model's distances and
    witness points bit for bit."""
    import pinocchio as pin

    from wbr.refine.kinematics import _hull_model

    coll = talos.collision_model
    pairs = [3, 40, 17, 3, 500, len(coll.collisionPairs) - 1]
    reduced, index = _hull_model(talos, pairs)
    data = talos.model.createData()
    for q in _random_configurations(talos, 5, seed=4):
        pin.forwardKinematics(talos.model, data, q)
        full, small = pin.GeometryData(coll), pin.GeometryData(reduced)
        pin.updateGeometryPlacements(talos.model, data, coll, full)
        pin.updateGeometryPlacements(talos.model, data, reduced, small)
        for p, k in zip(pairs, index):
            a, b = pin.computeDistance(coll, full, p), pin.computeDistance(reduced, small, k)
            assert a.min_distance == b.min_distance
            np.testing.assert_array_equal(np.array(a.getNearestPoint1()), np.array(b.getNearestPoint1()))
            np.testing.assert_array_equal(np.array(a.normal), np.array(b.normal))


def test_touch_repairs_find_swing_feet_brought_down_to_touching(talos: RobotModel) -> None:
    """A swing foot the refinement brings down to touching slips by the metrics' rule: the per-frame
    solution 5 cm up, the refined one standing, every frame needs rows on both feet's shapes."""
    from wbr.metrics.geometry import robot_geometry
    from wbr.refine.repair import shape_heights, touch_repairs

    q = trajectory_configurations(talos, standing(talos, frames=6))
    lifted = q.copy()
    lifted[:, 2] += 0.05
    rows, frames = touch_repairs(talos, lifted, q, 0.01, spread=1)
    np.testing.assert_array_equal(frames, np.arange(6))
    feet = sorted(s for members in robot_geometry(talos).feet for s in members)
    assert sorted(set(rows.index.tolist())) == feet
    z_ref = shape_heights(talos, lifted)[rows.frames, rows.index]
    np.testing.assert_allclose(rows.bound, np.minimum(0.011, z_ref))
    # Nothing to repair where the per-frame solution touched too, or where the refined one is clear.
    assert len(touch_repairs(talos, q, q, 0.01)[1]) == 0
    assert len(touch_repairs(talos, lifted, lifted, 0.01)[1]) == 0


@pytest.mark.parametrize("gap", [True, False])
def test_window_qp_meets_its_tolerances_with_or_without_the_duality_gap_check(talos: RobotModel, gap: bool) -> None:
    """A real window QP solved at the refinement's tolerances (``QpConfig``), with osqp >= 1.0's
    duality-gap check or without it (osqp 0.x's test: the primal and dual residuals alone): every
    row holds to the absolute tolerance plus the relative one, and the solution is the optimum's
    (the QP solved to 1e-9) to a small part of the step."""
    import osqp

    cfg = RefineConfig()
    traj, targets, contacts = synthetic_clip(talos, seconds=1.0, fps=30.0, noise_rad=0.01, seed=5)
    pts = refine_points(talos)
    data = clip_data(talos, pts, trajectory_configurations(talos, traj), targets.positions, targets.weights,
                     contacts.as_array(), traj.fps, cfg)
    problem = window_problem(talos, pts, data, data.q_ref, 0, traj.num_frames, 0, cfg)
    q0 = problem.q_init
    kin = evaluate(talos, pts, q0, jacobians=True, coll_active=np.isfinite(problem.coll_min))
    qp = build_qp(problem, pts, q0, kin, 0.3, None, (0.5, 0.01))
    exact, _ = qp.solve_hinted(1e-9, activation=0.03, polish=False, eps_rel=1e-9)
    x, hint = qp.solve_hinted(cfg.qp.eps, activation=cfg.qp.activation, polish=False, eps_rel=cfg.qp.eps_rel,
                              max_iter=cfg.qp.max_iter, check_dualgap=gap)
    assert exact is not None and x is not None and hint is not None
    if not osqp.__version__.startswith("0."):
        assert bool(hint.factor.solver.settings.check_dualgap) is gap
    tol = cfg.qp.eps + cfg.qp.eps_rel
    assert np.max(qp.G @ x - qp.h, initial=0.0) <= tol
    assert np.max(np.abs(qp.A @ x - qp.b), initial=0.0) <= tol
    assert np.all(x >= qp.lb - tol) and np.all(x <= qp.ub + tol)
    step = float(np.max(np.abs(exact)))
    assert step > 1e-3
    assert float(np.max(np.abs(x - exact))) <= 0.05 * step
