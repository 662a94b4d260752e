"""The per-frame solver on real robots: hard constraints hold on the shipped clips."""

from __future__ import annotations

from pathlib import Path

import numpy as np
import pytest

from wbr.contacts import detect_contacts
from wbr.geometry.polygon import point_in_hull, separation, sole_corners
from wbr.io.clip_npz import load_clip_npz
from wbr.pipeline import solve_clip
from wbr.priors import get_prior
from wbr.robot.kinematics import rest_keypoints, trajectory_configurations
from wbr.robot.model import load_robot
from wbr.skeleton import bone_lengths, leg_length
from wbr.solve.constraints.collision import CollisionAvoidance
from wbr.solve.constraints.feet import FootContacts, foot_geometry, settle

CLIPS = Path(__file__).resolve().parents[1] / "examples" / "clips"


@pytest.fixture(scope="module", params=["talos", "g1"])
def robot(request: pytest.FixtureRequest):
    return load_robot(request.param)


@pytest.fixture(scope="module")
def walk():
    return load_clip_npz(CLIPS / "walk.npz")


def _collision(solver) -> CollisionAvoidance:
    """The collision component of a solver's last stack."""
    return next(c for c in solver.stack.components if isinstance(c, CollisionAvoidance))


def _feet(robot, info=None) -> FootContacts:
    """A feet component of ``robot`` (clearances and hulls from ``info``, else none)."""
    if info is None:
        return FootContacts(robot, foot_geometry(robot, (0.0, 0.0)))
    return FootContacts(robot, foot_geometry(robot, info.foot_clearance_m, info.foot_points))


@pytest.fixture(scope="module")
def solved(robot, walk):
    return solve_clip(walk, robot.name, "rotation-copy", refine="none")


def test_broad_phase_bounds_never_exceed_exact_distances(robot, walk) -> None:
    """The capsules contain the bodies, so their gaps never exceed placo's exact distances, and the
    interpenetration check's own exact distances are placo's."""
    from wbr.pipeline import get_solver, prepare
    from wbr.solve.config import SolverConfig

    solver = get_solver(robot.name, SolverConfig())
    _, contacts, targets = prepare(walk, robot, "rotation-copy")
    solver.solve(targets, contacts)  # leaves the robot at the walk's last pose, pairs selected
    placo_robot = solver.placo_robot
    results = placo_robot.distances()
    pairs = [(int(r.objA), int(r.objB)) for r in results]
    exact = np.array([r.min_distance for r in results])
    assert len(pairs) > 10
    selected, bounds = _collision(solver).lower_bounds()
    bound = dict(zip(selected, bounds))
    assert all(bound[p] <= d + 1e-9 for p, d in zip(pairs, exact))
    assert np.allclose(solver._exact(np.asarray(placo_robot.state.q), pairs), exact, atol=1e-5)


def test_placo_gets_every_pair_within_the_trigger_and_few_others(robot, walk) -> None:
    """Before a QP placo is handed the active pairs whose capsules are within the trigger: every
    pair whose exact distance is (and so would get a row) among them, and far fewer than all."""
    from wbr.pipeline import get_solver, prepare
    from wbr.solve.config import SolverConfig

    solver = get_solver(robot.name, SolverConfig())
    _, contacts, targets = prepare(walk, robot, "rotation-copy")
    solver.solve(targets, contacts)
    shared = _collision(solver)
    shared.sync()
    active, _ = shared.lower_bounds()
    exact = solver._exact(np.asarray(solver.placo_robot.state.q), list(active))
    near = {p for p, d in zip(active, exact) if d < shared.trigger}
    handed = {(int(p.first), int(p.second)) for p in solver.placo_robot.collision_model.collisionPairs}
    assert near and near <= handed
    assert len(handed) < 0.5 * len(active)


def test_a_tilted_foot_rolls_flat_about_its_lowest_corner() -> None:
    """A foot that comes down on a corner turns flat about it: that corner does not slide."""
    roll, pitch = np.radians(20.0), np.radians(-25.0)
    rx = np.array([[1, 0, 0], [0, np.cos(roll), -np.sin(roll)], [0, np.sin(roll), np.cos(roll)]])
    ry = np.array([[np.cos(pitch), 0, np.sin(pitch)], [0, 1, 0], [-np.sin(pitch), 0, np.cos(pitch)]])
    pose = np.eye(4)
    pose[:3, :3] = rx @ ry
    pose[:3, 3] = [0.3, -0.1, 0.05]
    hl, hw = 0.1, 0.05
    r = pose[2, :3]
    corner = np.array([-np.sign(r[0]) * hl, -np.sign(r[1]) * hw, 0.0])  # the lowest one
    start = pose[:3, :3] @ corner + pose[:3, 3]
    final = np.eye(4)
    final[:2, 3] = start[:2] - corner[:2]
    steps, current = 0, pose
    while current is not None:
        point = current[:3, :3] @ corner + current[:3, 3]
        assert np.allclose(point[:2], start[:2], atol=1e-12)  # no horizontal motion of the corner
        corners = [current[:3, :3] @ [sx * hl, sy * hw, 0.0] + current[:3, 3] for sx in (-1, 1) for sy in (-1, 1)]
        assert min(c[2] for c in corners) >= point[2] - 1e-12  # and it stays the lowest
        current = settle(current, final, corner, 0.01, 0.1, 0.003)
        steps += 1
    assert 5 < steps < 20


def _foot_distance(robot, poses) -> float:
    """Smallest coal distance between the two feet's collision geometries, soles at ``poses``."""
    import coal
    import pinocchio as pin

    model, cm = robot.model, robot.collision_model
    placed = []
    for foot, pose in zip(robot.problem.feet, poses):
        frame = model.frames[model.getFrameId(foot.frame)]
        sole_in_joint = frame.placement * pin.SE3(np.eye(3), np.asarray(foot.sole_offset))
        world_joint = pin.SE3(pose[:3, :3], pose[:3, 3]) * sole_in_joint.inverse()
        placed.append([(go.geometry, world_joint * go.placement) for go in cm.geometryObjects if go.parentJoint == frame.parentJoint])
    best = np.inf
    for ga, ma in placed[0]:
        for gb, mb in placed[1]:
            res = coal.DistanceResult()
            coal.distance(ga, coal.Transform3s(ma.rotation, ma.translation), gb, coal.Transform3s(mb.rotation, mb.translation), coal.DistanceRequest(), res)
            best = min(best, res.min_distance)
    return float(best)


def test_new_contact_is_moved_clear_of_the_planted_foot(robot) -> None:
    """Two flat feet closer than the collision margin cannot both be held: the new one moves away."""
    feet = _feet(robot).state
    right = np.eye(4)
    feet.poses[1] = right
    yaw = np.radians(30.0)  # toes turned in, over the other foot
    left = np.eye(4)
    left[:3, :3] = [[np.cos(yaw), -np.sin(yaw), 0], [np.sin(yaw), np.cos(yaw), 0], [0, 0, 1]]
    left[:2, 3] = [0.05, 0.08]
    assert _foot_distance(robot, (left, right)) < 0.0  # the feet overlap as placed
    moved = feet.clear_of_other(left, 0)
    assert np.allclose(moved[:3, :3], left[:3, :3]) and moved[2, 3] == left[2, 3]  # only slid
    assert _foot_distance(robot, (moved, right)) >= robot.problem.margin_m
    assert np.linalg.norm(moved[:2, 3] - left[:2, 3]) < 0.25
    apart = left.copy()
    apart[:2, 3] = [0.0, 0.4]
    assert np.array_equal(feet.clear_of_other(apart, 0), apart)  # already clear: unchanged
    feet.poses[1] = None  # the other foot down but not planted (held in the low band): given
    assert np.array_equal(feet.clear_of_other(left, 0), left)
    assert _foot_distance(robot, (feet.clear_of_other(left, 0, right), right)) >= robot.problem.margin_m


def test_rotation_copy_has_robot_bone_lengths(robot, walk) -> None:
    targets = get_prior("rotation-copy")(walk, robot, detect_contacts(walk))
    np.testing.assert_allclose(bone_lengths(targets.positions), np.tile(bone_lengths(rest_keypoints(robot)), (walk.num_frames, 1)), atol=1e-9)


def test_ik_only_is_a_uniform_scaling(robot, walk) -> None:
    targets = get_prior("ik-only")(walk, robot, detect_contacts(walk))
    ratio = targets.positions[1:] / np.where(np.abs(walk.positions[1:]) > 1e-3, walk.positions[1:], np.nan)
    assert np.nanstd(ratio) < 1e-9


def test_joint_and_velocity_limits_hold(robot, solved) -> None:
    q = solved.dof_pos
    assert np.all(q >= robot.lower - 1e-9) and np.all(q <= robot.upper + 1e-9)
    speed = np.abs(np.diff(q, axis=0)) * solved.fps
    assert np.all(speed <= robot.velocity_limit * (1 + 1e-6))


def test_contact_feet_are_planted_and_flat(robot, solved) -> None:
    """While the solver enforces a contact (and did not relax it) the sole does not move."""
    import pinocchio as pin

    relaxed = {r.frame for r in solved.relaxations}
    qs = trajectory_configurations(robot, solved)
    data = robot.model.createData()
    poses = {0: [], 1: []}
    for t, q in enumerate(qs):
        pin.framesForwardKinematics(robot.model, data, q)
        for i, foot in enumerate(robot.problem.feet):
            m = data.oMf[robot.model.getFrameId(foot.frame)]
            poses[i].append((m.act(np.asarray(foot.sole_offset)), np.array(m.rotation, copy=True)))
    moves, heights, flat = [], [], []
    for i in (0, 1):
        c = solved.contacts[:, i]
        for t in range(1, len(c)):
            if c[t] and c[t - 1] and t not in relaxed and t - 1 not in relaxed:
                (p0, _), (p1, r1) = poses[i][t - 1], poses[i][t]
                moves.append(np.linalg.norm(p1[:2] - p0[:2]))
                heights.append(abs(p1[2]))
                flat.append(r1[2, 2])
    moves_a = np.asarray(moves)
    assert len(moves_a) > 20
    # A hard contact held since the previous frame does not move; right after a relaxed frame the
    # foot converges back over a few frames (linearised task), hence the 90% and the mean speed.
    assert np.mean(moves_a < 2e-3) > 0.9
    assert moves_a.mean() * solved.fps < 0.02
    assert np.median(heights) < 2e-3
    assert np.min(flat) > np.cos(np.radians(5.0))


def test_relaxations_are_rare_and_reported(solved) -> None:
    frames = {r.frame for r in solved.relaxations}
    assert len(frames) <= 0.15 * solved.num_frames
    assert all(r.constraint in {"self_collision", "com_polygon", "foot_contact", "ground", "velocity_limits", "hold"} for r in solved.relaxations)


def test_tracking_is_close_on_a_walk(solved, walk, robot) -> None:
    err = np.linalg.norm(solved.keypoints - solved.targets, axis=-1).mean()
    assert err < 0.25 * leg_length(rest_keypoints(robot))


def test_static_balance_keeps_com_over_support(robot, walk) -> None:
    import pinocchio as pin

    solved = solve_clip(walk, robot.name, "rotation-copy", balance="static", refine="none")

    relaxed = {r.frame for r in solved.relaxations}
    qs = trajectory_configurations(robot, solved)
    data = robot.model.createData()
    inside = total = 0
    for t, q in enumerate(qs):
        if t in relaxed or not solved.contacts[t].any():
            continue
        com = pin.centerOfMass(robot.model, data, q)
        pin.framesForwardKinematics(robot.model, data, q)
        corners = []
        for i, foot in enumerate(robot.problem.feet):
            if solved.contacts[t, i]:
                m = data.oMf[robot.model.getFrameId(foot.frame)]
                pose = np.eye(4)
                pose[:3, :3] = np.array(m.rotation, copy=True)
                pose[:3, 3] = m.act(np.asarray(foot.sole_offset))
                corners.append(sole_corners(pose, foot.half_length + 2e-3, foot.half_width + 2e-3))
        total += 1
        inside += point_in_hull(com[:2], np.concatenate(corners))
    assert total > 0 and inside / total > 0.97


def test_solver_shapes_contain_the_hulls(robot) -> None:
    """Every solver body (capsule or hull) contains the convex hulls it stands for."""
    import coal

    from wbr.geometry.shapes import geometry_points
    from wbr.pipeline import get_solver
    from wbr.solve.collision_model import GROUND_NAME, SWING_FLOOR_NAME
    from wbr.solve.config import SolverConfig

    solver_cm = get_solver(robot.name, SolverConfig()).placo_robot.collision_model
    group_of = {link: g for g, links in robot.problem.collision_groups.items() for link in links}
    source = {str(sg.name): sg for sg in robot.collision_model.geometryObjects}
    checked = 0
    for g in solver_cm.geometryObjects:
        if g.name in (GROUND_NAME, SWING_FLOOR_NAME) or g.name.startswith("wbr_corner"):
            continue
        # A solver body stands for the hulls of one group on one joint; it is named after the first.
        first = source[str(g.name).removesuffix("_body")]
        group = group_of.get(robot.model.frames[first.parentFrame].name)  # None: a ground-only body
        for sg in robot.collision_model.geometryObjects:
            if sg.parentJoint != g.parentJoint or not (g.name.startswith(sg.name) or isinstance(g.geometry, coal.Capsule)):
                continue
            if group_of.get(robot.model.frames[sg.parentFrame].name) != group:
                continue
            pts = geometry_points(sg.geometry) @ np.asarray(sg.placement.rotation).T + np.asarray(sg.placement.translation)
            local = (pts - np.asarray(g.placement.translation)) @ np.asarray(g.placement.rotation)
            if isinstance(g.geometry, coal.Capsule):
                z = np.clip(local[:, 2], -g.geometry.halfLength, g.geometry.halfLength)
                dist = np.linalg.norm(local - np.c_[np.zeros((len(z), 2)), z], axis=1)
                assert dist.max() <= g.geometry.radius + 1e-6, (g.name, sg.name)
                checked += 1
    assert checked > 10


def test_constraints_can_be_switched_off(robot, walk) -> None:
    """The benchmark's baseline: no self-collision, ground or balance; limits still hold."""
    from wbr.solve.config import SolverConfig

    traj = solve_clip(walk, robot.name, "rotation-copy", refine="none", config=SolverConfig(balance="off", self_collision=False, ground=False))
    assert np.all(traj.dof_pos >= robot.lower - 1e-9) and np.all(traj.dof_pos <= robot.upper + 1e-9)
    assert not any(r.constraint in ("self_collision", "ground", "com_polygon") for r in traj.relaxations)


def test_solve_stats_account_for_the_qps(robot, walk) -> None:
    """The benchmark's breakdown: every frame costs at least one QP, and QP time is part of the wall time."""
    from wbr.pipeline import get_solver, prepare
    from wbr.solve.config import SolverConfig

    _, contacts, targets = prepare(walk, robot, "rotation-copy")
    solver = get_solver(robot.name, SolverConfig())
    solver.solve(targets, contacts)
    st = solver.last_stats
    assert st is not None and st.frames == walk.num_frames
    assert st.qp_solves >= st.frames
    assert 0.0 < st.qp_s < st.wall_s


def test_an_undone_frame_returns_to_its_contacts(robot, walk) -> None:
    """A frame redone from its start (finer sub-steps) starts from the contacts it had: a foot
    that the discarded attempt planted is not held there (TALOS: a foot snapped down 4 cm up by
    a first sub-step was then held, hard, from the frame's start, the frame was infeasible and
    the other foot slid)."""
    from wbr.pipeline import prepare
    from wbr.solve.component import ClipInput, FrameInput
    from wbr.solve.frame_solver import FrameSolver

    _, contacts, targets = prepare(walk, robot)
    fs = FrameSolver(robot)
    _, stack = fs.build(targets.weights, targets.fps)
    comp = next(c for c in stack.components if isinstance(c, FootContacts))
    feet = comp.state
    stack.prepare(ClipInput(targets.positions, contacts.as_array(), targets.fps))
    fs._initial_state(targets.positions[0])
    pr = fs.placo_robot
    q_down = np.array(pr.state.q)
    q_up = q_down.copy()
    q_up[2] += 0.08  # both feet 8 cm up: their contacts are pending, not planted
    frame = FrameInput(0, targets.positions[0], np.ones(2, dtype=bool), targets.fps)
    pr.state.q = q_up
    pr.update_kinematics()
    stack.update(frame, pr)
    assert feet.poses == [None, None] and all(feet.pending)
    fs.step._states = stack.snapshot()
    pr.state.q = q_down  # the attempt brings the feet down and plants them ...
    pr.update_kinematics()
    comp.update(frame, pr)
    assert all(p is not None for p in feet.poses)
    version = feet.version
    fs.step.undo([], [], 0, q_up, frame)  # ... and is undone
    assert feet.poses == [None, None] and all(feet.pending)
    assert feet.version > version  # the support polygon is rebuilt


def test_a_settling_foot_is_kept_above_the_ground(robot) -> None:
    """A foot standing on a corner of its sole rectangle, 40° pitched, reaches 5-7 mm further
    down with its mesh: its settling pose is raised until no hull vertex is below the ground."""
    from wbr.solve.frame_solver import FrameSolver

    info = FrameSolver(robot).collision_info
    feet = _feet(robot, info).state
    pts = info.foot_points[0]
    a = np.radians(-40.0)  # toes down
    pose = np.eye(4)
    pose[:3, :3] = [[np.cos(a), 0.0, np.sin(a)], [0.0, 1.0, 0.0], [-np.sin(a), 0.0, np.cos(a)]]
    pose[2, 3] = -feet.lowest_m(pose, 0)  # the rectangle's lowest corner on the ground
    assert float(np.min(pts @ pose[2, :3]) + pose[2, 3]) < -0.004  # the mesh is below it
    up = feet.above_ground(pose, 0)
    assert float(np.min(pts @ up[2, :3]) + up[2, 3]) == pytest.approx(0.0, abs=1e-9)
    assert np.array_equal(up[:3, :3], pose[:3, :3]) and np.array_equal(up[:2, 3], pose[:2, 3])  # only raised
    flat = np.eye(4)
    flat[2, 3] = info.foot_clearance_m[0] + 1e-4  # a planted flat foot: unchanged
    assert np.array_equal(feet.above_ground(flat, 0), flat)


def test_every_body_is_kept_above_the_ground(robot) -> None:
    """Each joint carrying collision geometry (the trunk, the head, links in no self-collision
    group such as TALOS's shoulders) has a solver body paired with the ground: floor work put an
    unpaired shoulder 3 cm into the floor, unseen by the solver."""
    from wbr.solve.frame_solver import FrameSolver

    fs = FrameSolver(robot)
    cm = fs.placo_robot.collision_model
    grounded = {int(cm.geometryObjects[body].parentJoint) for body, _ in fs.bodies.ground_pairs}
    carrying = {int(go.parentJoint) for go in robot.collision_model.geometryObjects}
    assert carrying <= grounded


def test_a_single_held_foot_is_corrected_by_moving_the_robot(robot, walk) -> None:
    """With one foot held and nothing else, the correction pass translates the whole robot onto
    that foot's position: no QP, the joints untouched, the foot exactly where it is held."""
    from wbr.pipeline import prepare
    from wbr.solve.frame_solver import FrameSolver

    _, contacts, targets = prepare(walk, robot)
    from wbr.solve.substeps import FrameStep

    from wbr.solve.config import SolverConfig

    # Static balance: a planned CoM (zmp, centroidal) forbids moving the whole robot.
    fs = FrameSolver(robot, SolverConfig(balance="static"))
    original = FrameStep.correct
    seen = []

    def correct(step, fps, q_start):
        hold = step.stack.rigid_anchor()
        residual = step.stack.residual_m(fs.placo_robot)
        joints = np.array(fs.placo_robot.state.q)[7:]
        qps = fs._qp_count
        original(step, fps, q_start)
        if hold is not None and 5e-4 < residual <= 3e-3:
            seen.append((step.stack.residual_m(fs.placo_robot), fs._qp_count - qps, np.abs(np.array(fs.placo_robot.state.q)[7:] - joints).max()))

    FrameStep.correct = correct
    try:
        fs.solve(targets, contacts)
    finally:
        FrameStep.correct = original
    assert len(seen) > 10  # single support with a linearisation residual: common in a walk
    done = [s for s in seen if s[0] < 1e-9]
    assert len(done) >= 0.9 * len(seen)  # kept unless it would take a body through the ground
    assert all(qps == 0 and moved == 0.0 for _, qps, moved in done)


def test_the_first_frame_converges_in_short_steps(robot, walk) -> None:
    """Converging from the nominal pose onto the first frame, no iteration moves a joint further
    than ``max_step_rad`` (a full step swung a hand through the torso: the avoidance rows are
    linearised)."""
    from wbr.pipeline import prepare
    from wbr.solve.frame_solver import FrameSolver

    _, contacts, targets = prepare(walk, robot)
    fs = FrameSolver(robot)
    original_try, original_converge = fs._try, fs._converge_first
    steps: list[float] = []
    converging = [False]

    def attempt(solver):
        q0 = np.array(fs.placo_robot.state.q)
        ok = original_try(solver)
        if converging[0] and ok:
            steps.append(float(np.abs(np.array(fs.placo_robot.state.q)[7:] - q0[7:]).max()))
        return ok

    def converge(*args):
        converging[0] = True
        original_converge(*args)
        converging[0] = False

    fs._try, fs._converge_first = attempt, converge
    fs.solve(targets, contacts)
    assert len(steps) > 3
    assert max(steps) <= fs.config.max_step_rad + 1e-6


def test_the_first_frame_stops_once_the_keypoints_come_no_closer() -> None:
    """TALOS on the shipped dance: a joint chattering at its trust region had kept the convergence
    onto the first frame going for 120 iterations (the targets 6 cm off throughout); it stops once
    the keypoints come no closer, as close as they were."""
    import dataclasses

    from wbr.pipeline import prepare
    from wbr.solve.frame_solver import FrameSolver

    talos = load_robot("talos")
    dance = load_clip_npz(CLIPS / "dance.npz")
    _, contacts, targets = prepare(dance, talos)
    first = dataclasses.replace(targets, positions=targets.positions[:2], weights=targets.weights)
    two = type(contacts)(contacts.left[:2], contacts.right[:2])
    fs = FrameSolver(talos)
    counts: list[int] = []
    original = fs._converge_first

    def converge(*args):
        before = fs._qp_count
        original(*args)
        counts.append(fs._qp_count - before)

    fs._converge_first = converge
    traj = fs.solve(first, two)
    assert counts and counts[0] <= 40
    assert np.mean(np.linalg.norm(traj.keypoints[0] - traj.targets[0], axis=1)) < 0.075


def _feet_in_the_air(robot):
    """A ``FootContacts`` on a solver's placo robot standing in its nominal pose 5 cm up."""
    from wbr.solve.frame_solver import FrameSolver

    fs = FrameSolver(robot)
    feet = _feet(robot, fs.collision_info)
    pr = fs.placo_robot
    q = robot.q_nominal.copy()
    q[2] += 0.05  # the feet 5 cm up
    pr.state.q = q
    pr.update_kinematics()
    return feet, pr


def _sole_poses(pr):
    from wbr.solve.placo_robot import SOLE_FRAMES

    return [np.array(pr.get_T_world_frame(name)) for name in SOLE_FRAMES]


def test_a_settling_foot_pauses_before_the_other_foot_slides(robot, walk) -> None:
    """Relaxing the feet first pauses a foot still settling in the air where it is (nothing
    slides); the low-band hold of the other foot is relaxed only after that."""
    comp, pr = _feet_in_the_air(robot)
    feet = comp.state
    poses = _sole_poses(pr)
    current = poses[0]
    below = current.copy()
    below[2, 3] -= 0.01
    feet.active[0], feet.poses[0], feet.approach[0] = True, below, below  # settling, its target 1 cm lower
    feet.low_xy[1], feet.low_rot[1] = current[:2, 3], current[:3, :3]  # the other foot held in the band
    assert feet.relax(poses)
    assert np.allclose(feet.approach[0], current) and feet.band_hard  # paused where it is
    assert feet.relax(poses) and not feet.band_hard  # then the band
    feet.tighten()
    assert feet.band_hard and not feet.paused


def test_early_settling_pauses_only_beside_the_other_foot_and_briefly(robot) -> None:
    """Before any relaxation, a settling foot is paused only when it comes down beside the other
    planted foot (the two feet then conflict), and for at most 0.1 s of a contact: paused on
    every frame, TALOS's feet hovered through a double support; paused in an ordinary stance, the
    refinement could no longer smooth a walk."""
    comp, pr = _feet_in_the_air(robot)
    feet = comp.state
    poses = _sole_poses(pr)
    left, right = poses
    below = left.copy()
    below[2, 3] -= 0.01
    feet.active[0], feet.poses[0], feet.approach[0] = True, below, below  # settling, its target 1 cm lower
    planted = right.copy()
    planted[2, 3] = 0.0
    feet.active[1], feet.poses[1] = True, planted  # the other foot planted where it stands
    assert not feet.pause_settling(poses, early=True)  # the nominal stance: the feet are well apart
    assert feet.pause_settling(poses)  # (as a relaxation stage it still pauses)
    feet.tighten()
    gap, axis = separation(feet.footprint(left, 0), feet.footprint(planted, 1))
    planted[:2, 3] += (gap - 0.01) * axis  # the planted foot 1 cm from the settling one
    feet.poses[1] = planted
    budget = max(2, int(np.ceil(feet.config.early_pause_s * feet.fps)))
    for _ in range(budget):
        feet.approach[0] = below
        assert feet.pause_settling(poses, early=True)
        feet.tighten()
    feet.approach[0] = below
    assert not feet.pause_settling(poses, early=True)  # the contact's early pauses are spent


@pytest.mark.parametrize("name", ["talos", "g1"])
def test_a_heel_is_kept_off_its_own_thigh(name: str) -> None:
    """A kick's chamber brings a heel against its own thigh: the solver pairs each foot with the
    other bodies of its own leg (a TALOS kick put them 2.9 mm into each other, unseen)."""
    from wbr.solve.frame_solver import FrameSolver

    robot = load_robot(name)
    fs = FrameSolver(robot)
    cm, frames = fs.placo_robot.collision_model, fs.placo_robot.model.frames
    group_of = {link: g for g, links in robot.problem.collision_groups.items() for link in links}
    link = lambda geom: frames[cm.geometryObjects[geom].parentFrame].name
    feet = {robot.model.frames[robot.model.getFrameId(f.frame)].parentJoint for f in robot.problem.feet}
    own_leg = [
        (link(a), link(b))
        for a, b in fs.bodies.self_pairs
        if group_of.get(link(a)) == group_of.get(link(b)) and {int(cm.geometryObjects[a].parentJoint), int(cm.geometryObjects[b].parentJoint)} & feet
    ]
    assert len({group_of[a] for a, _ in own_leg}) == 2, own_leg  # both legs


def test_the_step_size_counts_the_floating_base_rotation(robot) -> None:
    """A step that turns the floating base is split like one that turns a joint (its linearisation
    is no better): a flight QP that turned TALOS's base by 1 rad, joints nearly still, threw the
    robot 50 cm up for one frame."""
    from wbr.solve.substeps import joint_step

    q0 = robot.q_nominal.copy()
    q = q0.copy()
    q[7:] += 0.01
    angle = 0.4
    q[3:7] = [0.0, np.sin(angle / 2.0), 0.0, np.cos(angle / 2.0)]  # pitched by 0.4 rad
    assert joint_step(q, q0) == pytest.approx(angle, abs=1e-9)
    q[3:7] = q0[3:7]
    assert joint_step(q, q0) == pytest.approx(0.01, abs=1e-12)
