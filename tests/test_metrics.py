"""Metrics on hand-built trajectories whose answers are known (docs/metrics.md)."""

from __future__ import annotations

import numpy as np
import pytest
from conftest import standing

from wbr.errors import TrajectoryFormatError, UnknownJointError
from wbr.metrics import METRIC_NAMES, analyse, evaluate
from wbr.metrics.fidelity import contact_f1
from wbr.robot.kinematics import keypoint_positions
from wbr.robot.model import RobotModel
from wbr.skeleton import CANONICAL_JOINTS, CANONICAL_PARENTS
from wbr.types import HumanClip, RobotTrajectory

FEASIBILITY_ZERO = (
    "joint_limit_max_rad", "joint_limit_frac", "velocity_max_ratio", "velocity_frac", "penetration_frac",
    "floating_frac", "slip_mean_m_s", "slip_frac", "self_collision_frac", "self_collision_max_m",
    "balance_frac", "jerk_mean_rad_s3",
)  # fmt: skip






def with_(traj: RobotTrajectory, **changes: object) -> RobotTrajectory:
    from dataclasses import replace

    return replace(traj, **changes)  # type: ignore[arg-type]


def nominal_lowest_z(robot: RobotModel) -> float:
    """Lowest hull vertex in the nominal pose, straight from pinocchio's geometry placements."""
    import pinocchio as pin

    data = robot.model.createData()
    gdata = pin.GeometryData(robot.collision_model)
    pin.forwardKinematics(robot.model, data, robot.q_nominal)
    pin.updateGeometryPlacements(robot.model, data, robot.collision_model, gdata)
    zs = []
    for go, m in zip(robot.collision_model.geometryObjects, gdata.oMg):
        if hasattr(go.geometry, "points"):
            zs.append(float((np.asarray(go.geometry.points()) @ m.rotation.T + m.translation)[:, 2].min()))
    return min(zs)


@pytest.mark.parametrize("name", ["talos", "g1"])
def test_standing_still_is_feasible(name: str, talos: RobotModel, g1: RobotModel) -> None:
    robot = {"talos": talos, "g1": g1}[name]
    m = evaluate(standing(robot), robot)
    assert tuple(m.values) == METRIC_NAMES
    for key in FEASIBILITY_ZERO:
        assert m[key] == pytest.approx(0.0, abs=1e-9), key
    # The nominal pose puts the sole frames on z = 0; the hulls reach a fraction of a mm lower.
    assert m["penetration_max_m"] == pytest.approx(max(0.0, -nominal_lowest_z(robot)), abs=1e-9)
    assert m["penetration_max_m"] < 1e-3
    assert np.isnan(m["bone_cosine"]) and np.isnan(m["tracking_mm"])


def test_joint_past_upper_limit(talos: RobotModel) -> None:
    traj = standing(talos, frames=20)
    dof = traj.dof_pos.copy()
    k = talos.joint_names.index("arm_left_4_joint")
    dof[10:, k] = talos.upper[k] + 0.1
    m = evaluate(with_(traj, dof_pos=dof), talos)
    assert m["joint_limit_max_rad"] == pytest.approx(0.1, abs=1e-12)
    assert m["joint_limit_frac"] == pytest.approx(0.5)
    # The jump from nominal to past the limit in one frame step is also a velocity violation.
    jump = abs(talos.upper[k] + 0.1 - talos.q_nominal[7 + k]) * 30.0 / talos.velocity_limit[k]
    assert m["velocity_max_ratio"] == pytest.approx(jump)
    assert m["velocity_frac"] == pytest.approx((1.0 if jump > 1 else 0.0) / 19)


@pytest.mark.parametrize("name", ["talos", "g1"])
def test_sunk_ten_centimetres(name: str, talos: RobotModel, g1: RobotModel) -> None:
    robot = {"talos": talos, "g1": g1}[name]
    traj = standing(robot)
    root = traj.root_pos.copy()
    root[:, 2] -= 0.10
    m = evaluate(with_(traj, root_pos=root), robot)
    assert m["penetration_max_m"] == pytest.approx(0.10 - nominal_lowest_z(robot), abs=1e-3)
    assert m["penetration_frac"] == 1.0
    assert m["floating_frac"] == 0.0


def test_lifted_robot_floats(talos: RobotModel) -> None:
    traj = standing(talos)
    root = traj.root_pos.copy()
    root[15:, 2] += 0.05
    m = evaluate(with_(traj, root_pos=root), talos)
    assert m["floating_frac"] == pytest.approx(0.5)
    assert m["penetration_max_m"] < 1e-3
    # Feet above 1 cm do not touch: only the first half of the frames counts for slip and contacts.
    assert m["slip_mean_m_s"] < 0.1


@pytest.mark.parametrize("name", ["talos", "g1"])
def test_feet_dragged_at_one_metre_per_second(name: str, talos: RobotModel, g1: RobotModel) -> None:
    robot = {"talos": talos, "g1": g1}[name]
    traj = standing(robot, frames=30, fps=30.0)
    root = traj.root_pos.copy()
    root[:, 0] += np.arange(30) / 30.0 * 1.0  # 1 m/s forward, feet stay on the ground
    m = evaluate(with_(traj, root_pos=root), robot)
    assert m["slip_mean_m_s"] == pytest.approx(1.0, rel=1e-6)
    assert m["slip_frac"] == 1.0


def test_rolling_onto_the_toes_is_not_slip(talos: RobotModel) -> None:
    """Pitching the whole robot about the feet's front edge lifts the heels; the lowest point stays put."""
    import pinocchio as pin
    from scipy.spatial.transform import Rotation

    data = talos.model.createData()
    gdata = pin.GeometryData(talos.collision_model)
    pin.forwardKinematics(talos.model, data, talos.q_nominal)
    pin.updateGeometryPlacements(talos.model, data, talos.collision_model, gdata)
    gi = [go.name for go in talos.collision_model.geometryObjects].index("leg_left_6_link_0")
    m = gdata.oMg[gi]
    verts = np.asarray(talos.collision_model.geometryObjects[gi].geometry.points()) @ m.rotation.T + m.translation
    bottom = verts[verts[:, 2] < verts[:, 2].min() + 1e-3]
    pivot = np.array([bottom[:, 0].max(), 0.0, verts[:, 2].min()])  # the front edge of the soles

    n = 21
    traj = standing(talos, frames=n)
    rot = Rotation.from_euler("y", np.deg2rad(np.linspace(0.0, 30.0, n))[:, None])
    root = rot.apply(traj.root_pos[0] - pivot) + pivot
    rolled = with_(traj, root_pos=root, root_quat_xyzw=rot.as_quat())
    met = evaluate(rolled, talos)
    assert met["slip_mean_m_s"] < 0.02  # heels up, toes planted
    an = analyse(rolled, talos)
    assert an.touching.all()
    # The lowest point jumps from under the sole to the toe edge: differencing where the lowest point
    # is, instead of moving one body-fixed point, would report that jump as slip.
    left = an.kin.transform(an.feet.joints[0], an.feet.local[:, 0])
    assert np.max(np.linalg.norm(np.diff(left[:, :2], axis=0), axis=1)) * traj.fps > 0.5


def test_gripper_pushed_into_thigh_self_collides(talos: RobotModel) -> None:
    import pinocchio as pin

    traj = standing(talos, frames=10)
    dof = traj.dof_pos.copy()
    for j in ("arm_left_1_joint", "arm_left_2_joint", "arm_left_4_joint"):
        dof[5:, talos.joint_names.index(j)] = 0.0  # arm straight down: the gripper enters the thigh
    m = evaluate(with_(traj, dof_pos=dof), talos)
    assert m["self_collision_frac"] == pytest.approx(0.5)
    # Same depth as coal over every pair, without the broad phase.
    q = talos.q_nominal.copy()
    q[7:] = dof[-1]
    gdata = pin.GeometryData(talos.collision_model)
    pin.computeDistances(talos.model, talos.model.createData(), talos.collision_model, gdata, q)
    deepest = -min(r.min_distance for r in gdata.distanceResults)
    assert deepest > 0.002
    assert m["self_collision_max_m"] == pytest.approx(deepest, abs=1e-6)


def test_com_outside_single_support(talos: RobotModel) -> None:
    traj = standing(talos, frames=10)
    both = evaluate(with_(traj, contacts=np.ones((10, 2), bool)), talos)
    assert both["balance_frac"] == 0.0
    # Only the left foot in contact: the CoM (between the feet) is outside the left sole.
    left = np.zeros((10, 2), bool)
    left[:, 0] = True
    m = evaluate(with_(traj, contacts=left), talos)
    assert m["balance_frac"] == 1.0
    # Shifting the whole robot does not change which side the CoM is on.
    root = traj.root_pos + np.array([0.3, -0.2, 0.0])
    assert evaluate(with_(traj, root_pos=root, contacts=left), talos)["balance_frac"] == 1.0


def test_sinusoid_jerk_and_velocity(talos: RobotModel) -> None:
    fps, amp, freq = 100.0, 0.2, 1.0
    n = 301
    traj = standing(talos, frames=n, fps=fps)
    t = np.arange(n) / fps
    w = 2 * np.pi * freq
    k = talos.joint_names.index("head_2_joint")
    dof = traj.dof_pos.copy()
    dof[:, k] = amp * np.sin(w * t)
    m = evaluate(with_(traj, dof_pos=dof), talos)
    # Third difference at frame i is centred at t_i + 1.5 dt; analytic |jerk| there, averaged over joints.
    tc = t[: n - 3] + 1.5 / fps
    expected = amp * w**3 * np.mean(np.abs(np.cos(w * tc))) / len(talos.joint_names)
    assert m["jerk_mean_rad_s3"] == pytest.approx(expected, rel=0.02)
    assert m["velocity_max_ratio"] == pytest.approx(amp * w / talos.velocity_limit[k], rel=0.01)
    # |q_dot| = A w |cos| exceeds the limit on a fraction (2 / pi) acos(limit / (A w)) of the time.
    c = talos.velocity_limit[k] / (amp * w)
    assert c < 1.0
    assert m["velocity_frac"] == pytest.approx(2 / np.pi * np.arccos(c), abs=0.02)


def canonical_clip(positions: np.ndarray, fps: float) -> HumanClip:
    return HumanClip(positions, CANONICAL_JOINTS, np.array(CANONICAL_PARENTS), fps, "canonical")


def test_fidelity_against_its_own_scaled_keypoints(talos: RobotModel) -> None:
    traj = standing(talos, frames=12)
    dof = traj.dof_pos.copy()
    dof[:, talos.joint_names.index("arm_left_4_joint")] = np.linspace(-0.5, -1.5, 12)
    traj = with_(traj, dof_pos=dof)
    from wbr.robot.kinematics import trajectory_configurations

    kp = keypoint_positions(talos, trajectory_configurations(talos, traj))
    human = canonical_clip(1.2 * kp, traj.fps)  # a taller human doing exactly the same
    targets = kp.copy()
    targets[:, CANONICAL_JOINTS.index("head")] += [0.0, 0.0, 0.018]  # off by 18 mm at one keypoint
    traj = with_(traj, targets=targets, keypoint_names=CANONICAL_JOINTS, contacts=np.ones((12, 2), bool))
    m = evaluate(traj, talos, human)
    assert m["bone_cosine"] == pytest.approx(1.0, abs=1e-9)
    assert m["end_effector_err"] == pytest.approx(0.0, abs=1e-9)
    assert m["tracking_mm"] == pytest.approx(18.0 / 18, rel=1e-6)
    assert 0.0 <= m["contact_f1"] <= 1.0

    # Human reaching the other way: the bones of the left forearm flip.
    flipped = kp.copy()
    elbow, wrist = CANONICAL_JOINTS.index("left_elbow"), CANONICAL_JOINTS.index("left_wrist")
    flipped[:, wrist] = 2 * flipped[:, elbow] - flipped[:, wrist]
    m2 = evaluate(traj, talos, canonical_clip(flipped, traj.fps))
    assert m2["bone_cosine"] == pytest.approx((16 - 1) / 17, abs=1e-9)
    assert m2["end_effector_err"] > 0.0


def test_contact_f1_hand_computed() -> None:
    robot = np.array([[1, 0], [1, 0], [0, 1], [0, 0]], bool)
    human = np.array([[1, 0], [0, 0], [1, 1], [0, 0]], bool)
    # tp = 2 (frame 0 left, frame 2 right), fp = 1 (frame 1 left), fn = 1 (frame 2 left)
    assert contact_f1(robot, human)["contact_f1"] == pytest.approx(2 * 2 / (2 * 2 + 1 + 1))
    assert contact_f1(np.zeros((3, 2), bool), np.zeros((3, 2), bool))["contact_f1"] == 1.0


def test_length_mismatch_raises(talos: RobotModel) -> None:
    traj = standing(talos, frames=10)
    clip = canonical_clip(np.zeros((11, 18, 3)), 30.0)
    with pytest.raises(TrajectoryFormatError, match="11 frames.*10"):
        evaluate(traj, talos, clip)


def test_non_canonical_clip_raises(talos: RobotModel) -> None:
    traj = standing(talos, frames=10)
    clip = HumanClip(np.zeros((10, 2, 3)), ("Hips", "Spine"), np.array([-1, 0]), 30.0, "cmu")
    with pytest.raises(UnknownJointError, match="missing"):
        evaluate(traj, talos, clip)


def test_trajectory_of_another_robot_raises(talos: RobotModel, g1: RobotModel) -> None:
    with pytest.raises(TrajectoryFormatError, match="not joints of robot 'talos'"):
        evaluate(standing(g1), talos)


def test_trajectory_may_omit_joints(talos: RobotModel) -> None:
    """A tool that leaves out the grippers and head: those joints keep their nominal value."""
    traj = standing(talos)
    keep = [i for i, n in enumerate(talos.joint_names) if "gripper" not in n and "head" not in n]
    part = with_(traj, joint_names=tuple(talos.joint_names[i] for i in keep), dof_pos=traj.dof_pos[:, keep])
    assert evaluate(part, talos).values == pytest.approx(evaluate(traj, talos).values, nan_ok=True)


@pytest.mark.parametrize("kind", ["box", "cylinder", "capsule", "sphere"])
def test_primitive_support_points_match_brute_force(kind: str) -> None:
    """Analytic support points of primitives against a dense sampling of their surfaces."""
    from wbr.metrics.geometry import Shape

    r, h, half = 0.05, 0.1, np.array([0.03, 0.07, 0.11])
    rng = np.random.default_rng(3)
    u = rng.normal(size=(20000, 3))
    u /= np.linalg.norm(u, axis=1, keepdims=True)
    if kind == "box":
        pts = np.clip(u * 2.0, -1, 1) * half
    elif kind == "sphere":
        pts = r * u
    else:
        ang = rng.uniform(0, 2 * np.pi, 20000)
        z = rng.uniform(-h, h, 20000)
        pts = np.stack([r * np.cos(ang), r * np.sin(ang), z], axis=1)
        if kind == "capsule":
            pts = np.concatenate([pts, r * u + [0, 0, h], r * u - [0, 0, h]])
    shape = Shape("s", "link", 1, np.eye(3), np.zeros(3), kind, np.zeros((0, 3)), r, h, half, np.zeros(3), 1.0)
    dirs = rng.normal(size=(50, 3))
    sup = shape.support(dirs)
    analytic = np.einsum("ij,ij->i", sup, dirs)
    brute = (dirs @ pts.T).max(axis=1)
    assert np.all(analytic >= brute - 1e-9)  # never below the true support
    assert analytic == pytest.approx(brute, abs=3e-3 * np.linalg.norm(dirs, axis=1).max())


def test_zmp_outside_support_by_hand(talos: RobotModel) -> None:
    """Standing still the ZMP is the CoM: inside both soles, outside the left sole alone. Swaying
    the whole robot along x keeps the CoM over the feet but throws the ZMP c - (c_z/g) c'' past
    the toes and heels: c'' = -A w^2 sin(w t), so |ZMP - CoM| peaks at (c_z/g) A w^2."""
    from wbr.metrics import analyse
    from wbr.metrics.feasibility import zero_moment_points

    traj = standing(talos, frames=40)
    both = np.ones((40, 2), bool)
    m = evaluate(with_(traj, contacts=both), talos)
    assert m["zmp_frac"] == 0.0 and m["balance_frac"] == 0.0
    left = np.zeros((40, 2), bool)
    left[:, 0] = True
    assert evaluate(with_(traj, contacts=left), talos)["zmp_frac"] == 1.0
    t = np.arange(40) / traj.fps
    amp, w = 0.01, 2.0 * np.pi * 3.0  # 1 cm at 3 Hz: (0.9 / 9.81) * 0.01 * 355 = 0.33 m
    root = traj.root_pos + np.stack([amp * np.sin(w * t), 0 * t, 0 * t], axis=1)
    swayed = with_(traj, root_pos=root, contacts=both)
    m = evaluate(swayed, talos)
    assert m["balance_frac"] == 0.0 and m["zmp_frac"] > 0.3
    kin = analyse(swayed, talos).kin
    zmp = zero_moment_points(kin)
    acc = (kin.com[2:, 0] - 2 * kin.com[1:-1, 0] + kin.com[:-2, 0]) * traj.fps**2
    np.testing.assert_allclose(zmp[1:-1, 0], kin.com[1:-1, 0] - kin.com[1:-1, 2] / 9.81 * acc)
    assert np.isnan(zmp[0]).all() and np.isnan(zmp[-1]).all()
