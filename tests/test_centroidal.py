"""The centroidal plan (``wbr.centroidal``): hand-built supports, checked against the dynamics metric.

The plan's promise is the metric's condition: on every planned frame, the wrench the CoM path
needs (with the limbs' momentum rate) is one the touching points can produce. Each case builds
the support by hand and judges the plan with ``centroidal_residual``, the check ``wbr eval``
runs, at the plan's own rate.
"""

from __future__ import annotations

from pathlib import Path
from typing import Any

import numpy as np
import pytest

from wbr.centroidal import CentroidalConfig, plan_centroidal
from wbr.centroidal.plan import GRAVITY, plan_heights
from wbr.centroidal.support import Support
from wbr.errors import WbrError
from wbr.geometry.polygon import convex_hull_ccw
from wbr.metrics.dynamics import centroidal_residual
from wbr.robot.model import RobotModel

FPS = 30.0
MASS = 50.0
#: A 20 cm x 10 cm sole centred at the origin.
CLIPS = Path(__file__).resolve().parents[1] / "examples" / "clips"

SOLE = np.array([[-0.1, -0.05], [0.1, -0.05], [0.1, 0.05], [-0.1, 0.05]])


def _residuals(plan: np.ndarray, points: list[np.ndarray | None], ldot: np.ndarray, fps: float = FPS) -> np.ndarray:
    """The metric's residual of every inner frame of ``plan`` (T, 3) on the given ground points."""
    out = []
    for t in range(1, len(plan) - 1):
        cdd = (plan[t + 1] - 2.0 * plan[t] + plan[t - 1]) * fps**2
        pts = np.zeros((0, 3)) if points[t] is None else points[t]
        out.append(centroidal_residual(pts, plan[t], MASS * (cdd + [0.0, 0.0, GRAVITY]), ldot[t], MASS))
    return np.array(out)


def _support(ref: np.ndarray, polys: list, touching: np.ndarray, ldot: np.ndarray) -> Support:
    """A hand-built ``Support``: reference CoM (T, 3), polygons, touching (T,), L̇ (T, 3); ground at 0."""
    return Support(ref, touching, tuple(polys), np.zeros(len(ref)), ldot, MASS)


def _ground(poly: np.ndarray) -> np.ndarray:
    return np.column_stack([poly, np.zeros(len(poly))])


def test_a_sideways_shake_over_one_foot_becomes_a_consistent_plan() -> None:
    """Reference: 2 Hz, 10 cm sideways shake at 0.9 m over one sole (the metric's 'not consistent'
    case). The plan keeps its CoP in the sole, so every frame is consistent, and stays smooth."""
    n = 60
    t = np.arange(n) / FPS
    ref = np.column_stack([np.zeros(n), 0.1 * np.sin(2 * np.pi * 2.0 * t), np.full(n, 0.9)])
    poly = convex_hull_ccw(SOLE)
    supports = [poly] * n
    ldot = np.zeros((n, 3))
    raw = _residuals(ref, [_ground(SOLE)] * n, ldot)
    assert np.mean(raw > 0.1) > 0.3  # the reference itself is not consistent
    plan = plan_centroidal(_support(ref, supports, np.ones(n, bool), ldot), FPS)
    assert plan is not None
    assert np.max(_residuals(plan, [_ground(SOLE)] * n, ldot)) <= 0.1
    np.testing.assert_allclose(plan[:, 2], 0.9, atol=1e-6)  # nothing to change in height


def test_flight_is_ballistic_and_take_off_and_landing_match() -> None:
    """A hop: support, 0.3 s of flight, support. In flight the planned CoM falls at g and moves at
    constant horizontal velocity (no residual with nothing touching); around it, the height path
    is one curve (take-off and landing velocities are those of the arc)."""
    n = 45
    touching = np.ones(n, bool)
    touching[15:24] = False
    ref = np.column_stack([np.linspace(0.0, 0.5, n), np.zeros(n), np.full(n, 0.9)])
    z = plan_heights(ref[:, 2], touching, FPS)
    assert z is not None
    zdd = (z[2:] - 2 * z[1:-1] + z[:-2]) * FPS**2
    np.testing.assert_allclose(zdd[14:23], -GRAVITY, atol=1e-4)
    assert np.all(zdd[touching[1:-1]] >= -0.9 * GRAVITY - 1e-4)
    polys = [None if not touching[t] else convex_hull_ccw(SOLE + ref[t, :2]) for t in range(n)]
    pts = [None if p is None else _ground(SOLE + ref[t, :2]) for t, p in enumerate(polys)]
    plan = plan_centroidal(_support(ref, polys, touching, np.zeros((n, 3))), FPS)
    assert plan is not None
    res = _residuals(plan, pts, np.zeros((n, 3)))
    assert np.max(res[14:23]) <= 1e-3  # flight frames: F = 0 exactly
    assert np.max(res) <= 0.1


def _cop_y(plan: np.ndarray, ldot: np.ndarray) -> np.ndarray:
    """(T − 2,) the y of the centre of pressure of the module docstring of ``wbr.centroidal.plan``."""
    cdd = (plan[2:] - 2.0 * plan[1:-1] + plan[:-2]) * FPS**2
    gz = GRAVITY + cdd[:, 2]
    return plan[1:-1, 1] - plan[1:-1, 2] * cdd[:, 1] / gz + ldot[1:-1, 0] / (MASS * gz)


def test_the_limbs_momentum_moves_the_centre_of_pressure() -> None:
    """A constant angular momentum rate about x (limbs swinging) shifts the CoP sideways by
    L̇_x / (m g), 4 cm here, twice the half-width of a narrow support: the plan leans the CoM so that
    the CoP including it stays inside (less the margin); planned without it, the CoP leaves."""
    n = 40
    ref = np.column_stack([np.zeros(n), np.zeros(n), np.full(n, 0.9)])
    ldot = np.zeros((n, 3))
    ldot[10:30, 0] = 0.04 * MASS * GRAVITY
    narrow = np.array([[-0.1, -0.02], [0.1, -0.02], [0.1, 0.02], [-0.1, 0.02]])
    poly = convex_hull_ccw(narrow)
    cfg = CentroidalConfig(margin_m=0.005)
    with_l = plan_centroidal(_support(ref, [poly] * n, np.ones(n, bool), ldot), FPS, cfg)
    without = plan_centroidal(_support(ref, [poly] * n, np.ones(n, bool), np.zeros((n, 3))), FPS, cfg)
    assert with_l is not None and without is not None
    assert np.max(np.abs(_cop_y(with_l, ldot))) <= 0.02 - 0.005 + 1e-4
    assert np.max(np.abs(_cop_y(without, ldot))) > 0.03
    assert np.max(_residuals(with_l, [_ground(narrow)] * n, ldot)) <= 0.1


def test_a_fast_clip_is_planned_at_the_checks_rate() -> None:
    """At 120 fps the plan is made on every 4th frame and interpolated; the metric, which strides
    to 30 fps, finds it consistent (the shake of the first test, at 120 fps)."""
    fps, n = 120.0, 240
    t = np.arange(n) / fps
    ref = np.column_stack([np.zeros(n), 0.1 * np.sin(2 * np.pi * 2.0 * t), np.full(n, 0.9)])
    plan = plan_centroidal(_support(ref, [convex_hull_ccw(SOLE)] * n, np.ones(n, bool), np.zeros((n, 3))), fps)
    assert plan is not None and plan.shape == (n, 3)
    strided = plan[::4]
    assert np.max(_residuals(strided, [_ground(SOLE)] * len(strided), np.zeros((len(strided), 3)), fps / 4)) <= 0.1


def test_the_interior_point_and_osqp_plans_agree() -> None:
    """The shake of the first test, planned with each QP solver: the same plan to a tenth of a
    millimetre (OSQP stops at 1e-5), each consistent."""
    n = 60
    t = np.arange(n) / FPS
    ref = np.column_stack([np.zeros(n), 0.1 * np.sin(2 * np.pi * 2.0 * t), np.full(n, 0.9)])
    support = _support(ref, [convex_hull_ccw(SOLE)] * n, np.ones(n, bool), np.zeros((n, 3)))
    plans = [plan_centroidal(support, FPS, CentroidalConfig(qp_solver=name)) for name in ("clarabel", "osqp")]
    assert plans[0] is not None and plans[1] is not None
    np.testing.assert_allclose(plans[0], plans[1], atol=1e-4)
    for plan in plans:
        assert np.max(_residuals(plan, [_ground(SOLE)] * n, np.zeros((n, 3)))) <= 0.1


@pytest.mark.parametrize(("field", "value"), [("friction", 0.0), ("load_min", 1.0), ("rate_hz", 0.0), ("box_m", -1.0),
                                              ("qp_solver", "ecos")])
def test_config_validation_names_the_field(field: str, value: object) -> None:
    with pytest.raises(WbrError, match=rf"CentroidalConfig\.{field}"):
        CentroidalConfig(**{field: value})


@pytest.mark.parametrize("robot", ["talos", "g1"])
def test_the_centroidal_mode_makes_the_shipped_walk_dynamically_consistent(robot: str, request: pytest.FixtureRequest) -> None:
    """The shipped walk through ``solve_clip`` (sqp refinement): the zmp mode leaves 8–12 % of
    the frames inconsistent at the foot switches (the landing foot not down yet, the pelvis
    pitching); the centroidal mode keeps at least 95 % consistent, the floating base within the
    human pelvis's top speed + 0.5 m/s, and every hard target of the main job."""
    from conftest import assert_main_job_targets

    from wbr.io.clip_npz import load_clip_npz
    from wbr.metrics import evaluate
    from wbr.pipeline import canonical, solve_clip

    model = request.getfixturevalue(robot)
    clip = load_clip_npz(CLIPS / "walk.npz")
    human = canonical(clip)
    zmp = evaluate(solve_clip(clip, model, balance="zmp"), model, human).values
    cen = evaluate(solve_clip(clip, model, balance="centroidal"), model, human).values
    assert cen["dyn_consistent_frac"] >= 0.95 > zmp["dyn_consistent_frac"]
    pelvis = human.positions[:, 0, :2]
    top = float(np.max(np.linalg.norm(pelvis[2:] - pelvis[:-2], axis=1)) * human.fps / 2.0)
    assert cen["root_speed_max_m_s"] <= top + 0.5
    assert_main_job_targets(cen)


def _ankle_torques(robot: RobotModel, q: np.ndarray, point: np.ndarray, load_n: float) -> dict[str, float]:
    """|τ| / effort at each ankle joint (the foot body's joint and its parent) for a vertical load
    ``load_n`` (N) at ``point`` (3,) under the left foot, from pinocchio's Jacobians directly:
    τ = J_pᵀ (0, 0, F) on the joint columns."""
    import pinocchio as pin

    model: Any = robot.model
    data = model.createData()
    foot = robot.problem.feet[0].frame
    j = int(model.frames[model.getFrameId(foot)].parentJoint)
    pin.computeJointJacobians(model, data, q)
    pin.updateFramePlacements(model, data)
    jac = pin.getJointJacobian(model, data, j, pin.ReferenceFrame.LOCAL_WORLD_ALIGNED)
    arm = point - data.oMi[j].translation
    wrench = np.concatenate([[0.0, 0.0, load_n], np.cross(arm, [0.0, 0.0, load_n])])
    tau = jac.T @ wrench
    out = {}
    for k in (j, int(model.parents[j])):
        idx = model.joints[k].idx_v
        out[model.names[k]] = abs(float(tau[idx])) / float(model.effortLimit[idx])
    return out


@pytest.mark.parametrize("load_g", [1.0, 1.3])
def test_g1_feet_keep_only_the_points_their_ankles_can_carry(g1: RobotModel, load_g: float) -> None:
    """G1's sole reaches 14 cm ahead of the ankle, where a body weight needs 1.3 times the ankle
    pitch's 35 N m: with ``torque_load_g`` the support keeps only the points where that load needs
    no more than the effort limit of the ankle pitch and roll (checked with pinocchio's Jacobians),
    drops the toe, and TALOS, whose ankles carry its weight anywhere on its sole, loses nothing."""
    import pinocchio as pin
    from conftest import standing

    from wbr.centroidal.support import trajectory_support
    from wbr.metrics.kinematics import compute_kinematics
    from wbr.robot.model import load_robot

    traj = standing(g1, frames=5)
    full = trajectory_support(g1, traj)
    cut = trajectory_support(g1, traj, torque_load_g=load_g)
    load = load_g * full.mass * GRAVITY
    q = compute_kinematics(g1, traj).qs[0]
    poly_full, poly_cut = full.polygons[0], cut.polygons[0]
    assert poly_full is not None and poly_cut is not None
    # Every kept vertex under the left foot is within both ankle limits; the full sole is not.
    model = g1.model
    data = model.createData()
    pin.framesForwardKinematics(model, data, q)
    left = data.oMf[model.getFrameId(g1.problem.feet[0].frame)].translation

    def mine(poly: np.ndarray) -> list[np.ndarray]:
        """The polygon's vertices under the left foot (the feet are 12 cm apart)."""
        return [p for p in poly if abs(p[1] - left[1]) < 0.06]

    ratios_cut = [max(_ankle_torques(g1, q, np.array([x, y, 0.0]), load).values()) for x, y in mine(poly_cut)]
    ratios_full = [max(_ankle_torques(g1, q, np.array([x, y, 0.0]), load).values()) for x, y in mine(poly_full)]
    assert ratios_cut and max(ratios_cut) <= 1.0 + 1e-9
    assert max(ratios_full) > 1.0
    assert poly_cut[:, 0].max() < poly_full[:, 0].max() - 0.02
    talos = load_robot("talos")
    t_traj = standing(talos, frames=5)
    t_full = trajectory_support(talos, t_traj).polygons[0]
    t_cut = trajectory_support(talos, t_traj, torque_load_g=load_g).polygons[0]
    assert t_full is not None and t_cut is not None and np.array_equal(t_full, t_cut)


def test_the_plan_keeps_the_centre_of_pressure_where_the_g1_ankles_hold_it(g1: RobotModel) -> None:
    """A G1 standing on its nominal feet whose reference CoM leans 13 cm ahead of the ankles (the
    centre of pressure at the toes): on the full footprint the plan's most forward CoP is where a
    body weight on one foot needs more than the ankle pitch's limit; with ``torque_load_g = 1`` it
    needs at most the limit."""
    import pinocchio as pin
    from conftest import standing

    from wbr.centroidal.support import trajectory_support
    from wbr.metrics.kinematics import compute_kinematics

    traj = standing(g1, frames=30)
    q = compute_kinematics(g1, traj).qs[0]
    worst = {}
    for load_g in (0.0, 1.0):
        support = trajectory_support(g1, traj, torque_load_g=load_g)
        ref = support.com.copy()
        ref[:, 0] += np.minimum(np.arange(len(ref)) / 10.0, 1.0) * 0.13  # leaning forward over 1/3 s
        plan = plan_centroidal(Support(ref, support.touching, support.polygons, support.ground, support.ldot,
                                       support.mass), FPS, CentroidalConfig(torque_load_g=load_g))
        assert plan is not None
        # No momentum: the CoP is c_xy − c_z c̈_xy / (g + c̈_z) (module docstring of the plan).
        cdd = (plan[2:] - 2.0 * plan[1:-1] + plan[:-2]) * FPS**2
        cops = plan[1:-1, :2] - (plan[1:-1, 2:] - support.ground[1:-1, None]) * cdd[:, :2] / (GRAVITY + cdd[:, 2:])
        t = int(np.argmax(cops[:, 0]))  # the most forward
        cop = np.array([cops[t, 0], cops[t, 1], 0.0])
        left_cop = cop.copy()
        model = g1.model
        data = model.createData()
        pin.framesForwardKinematics(model, data, q)
        left_cop[1] = data.oMf[model.getFrameId(g1.problem.feet[0].frame)].translation[1]
        worst[load_g] = max(_ankle_torques(g1, q, left_cop, support.mass * GRAVITY).values())
    assert worst[0.0] > 1.0 >= worst[1.0]


def test_a_long_clip_is_planned_in_blended_windows() -> None:
    """The shake of the first test, 8 s long, planned in 2 s windows overlapping by 0.5 s: every
    frame consistent (the fades included) and within 2 cm of the plan made whole (each window starts
    on the reference); a
    clip no longer than one window gets exactly the whole plan."""
    n = 240
    t = np.arange(n) / FPS
    ref = np.column_stack([np.zeros(n), 0.1 * np.sin(2 * np.pi * 2.0 * t), np.full(n, 0.9)])
    support = _support(ref, [convex_hull_ccw(SOLE)] * n, np.ones(n, bool), np.zeros((n, 3)))
    whole = plan_centroidal(support, FPS)
    windowed = plan_centroidal(support, FPS, CentroidalConfig(window_s=2.0, window_overlap_s=0.5))
    assert whole is not None and windowed is not None
    assert np.max(_residuals(windowed, [_ground(SOLE)] * n, np.zeros((n, 3)))) <= 0.1
    assert np.max(np.abs(windowed - whole)) < 0.02
    one = plan_centroidal(support, FPS, CentroidalConfig(window_s=n / FPS))
    assert one is not None
    np.testing.assert_array_equal(one, whole)
