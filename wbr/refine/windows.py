"""Split a clip into overlapping windows, refine them in order, stitch the results.

Window ``w`` covers frames ``[s, e)``; its first ``WindowsConfig.history_frames`` frames are the last committed frames of
the previous window, held fixed, so that velocity, acceleration and jerk stay continuous across
the seam. A window commits its frames up to ``e − overlap`` (all of them for the last window);
the overlap is re-solved by the next window, starting from this window's solution. Memory is
bounded by one window whatever the clip length.
"""

from __future__ import annotations

import dataclasses
import logging
from collections.abc import Callable, Iterator
from dataclasses import dataclass, field

import numpy as np
from numpy.typing import NDArray

from wbr.refine.config import LimitsConfig, RefineConfig
from wbr.refine.kinematics import RefinePoints, evaluate, evaluate_chunked
from wbr.refine.objective import slacks
from wbr.refine.problem import WindowProblem, contact_references, support_halfplanes
from wbr.refine.repair import GroundRows, HullRows
from wbr.refine.sqp import WindowResult
from wbr.refine.stats import note_relaxed_window, note_window
from wbr.robot.model import RobotModel
from wbr.types import Relaxation

log = logging.getLogger(__name__)

WindowSolver = Callable[[RobotModel, RefinePoints, WindowProblem, RefineConfig], WindowResult]


@dataclass(frozen=True)
class ClipData:
    """The whole clip's inputs to the refinement (arrays over all T frames).

    Attributes:
        q_ref: (T, nq) per-frame solution, clamped to the joint limits (margin included).
        targets: (T, K, 3) keypoint targets (m), canonical order.
        kp_weights: (K,) keypoint weights, mean 1.
        contact: (T, 2) bool foot contacts (left, right).
        foot_pos_des: (T, 2, 3) contact poses (position, m).
        foot_rot_des: (T, 2, 3, 3) contact poses (orientation).
        poly_a: (T, E, 2) support-polygon edge normals; poly_b: (T, E) offsets (+inf unused).
        coll_min: (T, M) least distance allowed to each capsule pair (m).
        fps: frame rate.
        ground_min: (T, P) lowest allowed height of each refinement point (m).
        acc_max: (T, n) acceleration limit of each frame (middle frame) and joint (rad/s²).
        held: (T, 2) bool, feet held at ``foot_pos_des``/``foot_rot_des`` that are not labelled
            contacts (touching frames of the per-frame solution and their neighbours).
        balance_contact: (T, 2) bool, the labelled contacts (released frames included): the
            feet whose soles make the support polygon, as in the balance metric.
        step_weight: (T,) factor on the smoothness of the step from frame t − 1 to t
            (``RefineConfig.cost.liftoff_smoothing``).
        com_ref: (T, 3) centre of mass of ``q_ref`` (m); empty when not computed.
        foot_pos_ref: (T, 2, 3) foot frame positions of ``q_ref`` (m); empty when not computed.
        foot_rot_ref: (T, 2, 3, 3) foot frame orientations of ``q_ref``; empty when not computed.
        com_height: (T,) planned CoM height (m; ``WindowProblem.com_height``); empty: no plan.
    """

    q_ref: NDArray[np.float64]
    targets: NDArray[np.float64]
    kp_weights: NDArray[np.float64]
    contact: NDArray[np.bool_]
    foot_pos_des: NDArray[np.float64]
    foot_rot_des: NDArray[np.float64]
    poly_a: NDArray[np.float64]
    poly_b: NDArray[np.float64]
    coll_min: NDArray[np.float64]
    fps: float
    ground_min: NDArray[np.float64]
    acc_max: NDArray[np.float64]
    held: NDArray[np.bool_]
    balance_contact: NDArray[np.bool_]
    step_weight: NDArray[np.float64]
    com_ref: NDArray[np.float64] = field(default_factory=lambda: np.zeros((0, 3)))
    foot_pos_ref: NDArray[np.float64] = field(default_factory=lambda: np.zeros((0, 2, 3)))
    foot_rot_ref: NDArray[np.float64] = field(default_factory=lambda: np.zeros((0, 2, 3, 3)))
    com_height: NDArray[np.float64] = field(default_factory=lambda: np.zeros(0))


def point_feet(robot: RobotModel, pts: RefinePoints) -> NDArray[np.int64]:
    """(P,) foot each refinement point is rigidly attached to (same parent joint), or -1."""
    model = robot.model
    parent = [int(model.frames[int(f)].parentJoint) for f in pts.frame_ids]
    feet = [int(model.frames[int(f)].parentJoint) for f in pts.foot_frame_ids]
    return np.array([feet.index(p) if p in feet else -1 for p in parent], dtype=np.int64)


def clip_data(
    robot: RobotModel,
    pts: RefinePoints,
    q_ref: NDArray[np.float64],
    targets: NDArray[np.float64],
    kp_weights: NDArray[np.float64],
    contact: NDArray[np.bool_],
    fps: float,
    config: RefineConfig,
    released: NDArray[np.bool_] | None = None,
    foot_height: NDArray[np.float64] | None = None,
    com_plan: NDArray[np.float64] | None = None,
) -> ClipData:
    """Clamp the per-frame solution into the limits and compute the contact poses.

    Args:
        robot, pts: the robot and its refinement points.
        q_ref: (T, nq) per-frame solution.
        targets: (T, K, 3) keypoint targets (m); kp_weights: (K,).
        contact: (T, 2) bool foot contacts.
        fps: frame rate.
        config: refinement settings.
        released: (T,) bool frames where the per-frame solver released its contacts (it reported
            a ``foot_contact`` or ``hold`` relaxation there). No contact equality is imposed on
            them and a contact continuing after them starts a new run, from the pose the
            per-frame solver re-froze: the refinement keeps that solver's decisions, taken for
            self-collision and balance, which the refinement does not model.
        foot_height: (T, 2) height of each foot's lowest collision point in the per-frame
            solution (m; ``foot_heights``); with ``config.contacts.hold_touching``, feet touching by the
            metrics' rule outside labelled contacts (and the frames next to them) are held at
            the per-frame pose. None: no such holds.
        com_plan: (T, 3) a CoM plan (m; ``wbr.centroidal``): with ``config.balance.com_box_m``, the
            CoM is kept within that box of the plan instead of the per-frame solution's CoM, its
            height too (``com_height``). None: no plan.
    """
    full_contact = contact.astype(bool)
    if released is not None:
        contact = contact & ~released[:, None]
    q = q_ref.copy()
    lo, hi = robot.lower + config.limits.position_margin_rad, robot.upper - config.limits.position_margin_rad
    moved = float(np.max(np.abs(np.clip(q[:, 7:], lo, hi) - q[:, 7:]), initial=0.0))
    if moved > 1e-6:
        log.info("refine: per-frame solution clamped into the joint limits by up to %.2e rad", moved)
    q[:, 7:] = np.clip(q[:, 7:], lo, hi)
    # Capsule pairs further apart than ``capsule_reach_m`` get no rows: their distances need not be exact.
    reach = config.self_collision.capsule_reach_m
    kin = evaluate_chunked(robot, pts, q, coll_reach=reach)
    assert kin.com is not None
    pos, rot = contact_references(pts, kin, contact, config.contacts.flat)
    if config.contacts.pose == "per_frame":
        pos[contact] = kin.foot_pos[contact]
        rot[contact] = kin.foot_rot[contact]
    held = np.zeros_like(contact, dtype=bool)
    if foot_height is not None and config.contacts.hold_touching:
        touch = np.asarray(foot_height) < config.contacts.touch_height_m
        near = touch.copy()
        near[1:] |= touch[:-1]
        near[:-1] |= touch[1:]
        held = near & ~contact
        pos[held] = kin.foot_pos[held]
        rot[held] = kin.foot_rot[held]
        # A held sole below the ground is lifted straight up onto it (no horizontal motion: no slip).
        k = pts.num_keypoints
        for i in range(2):
            low = kin.points[:, k + 4 * i : k + 4 * i + 4, 2].min(axis=1)
            lift = np.where(held[:, i], np.maximum(config.ground.margin_m - low, 0.0), 0.0)
            pos[:, i, 2] += lift
    # Released frames keep a support polygon, at the per-frame solution's foot poses.
    loose = full_contact & ~contact
    poly_a, poly_b = support_halfplanes(
        pts,
        np.where(loose[..., None], kin.foot_pos, pos),
        np.where(loose[..., None, None], kin.foot_rot, rot),
        full_contact,
        kin.com,
        config.balance.margin_m,
        config.balance.free_outside,
    )
    if config.balance.com_box_m is not None:
        # The CoM held near the per-frame solution's (a square: four half-planes) at every frame.
        poly_a = np.zeros_like(poly_a)
        poly_b = np.full_like(poly_b, np.inf)
        poly_a[:, :4] = np.array([[1.0, 0.0], [-1.0, 0.0], [0.0, 1.0], [0.0, -1.0]])
        centre = kin.com[:, :2] if com_plan is None else np.asarray(com_plan, dtype=float)[:, :2]
        poly_b[:, :4] = np.einsum("ei,ti->te", poly_a[0, :4], centre) + config.balance.com_box_m
        if config.balance.box_free_start:
            poly_b[0, :4] = np.inf
    if not config.balance.enabled:
        poly_b[:] = np.inf
    if kin.coll_dist is None:
        coll_min = np.zeros((len(q), 0))
    else:
        # 1 mm of slack: contact and ground corrections may bring fixed-together bodies (the two
        # planted feet's capsules) a hair closer; capsules contain the hulls with room to spare.
        coll_min = np.minimum(robot.problem.margin_m, kin.coll_dist) - config.self_collision.slack_m
        if config.self_collision.capsule_rows == "separated":
            # Capsules already closer than the margin in the per-frame solution (fat capsules of
            # neighbouring links, mostly) say little about the hulls: the repair pass checks those.
            coll_min = np.where(kin.coll_dist >= robot.problem.margin_m, coll_min, -np.inf)
        # Pairs far apart in the per-frame solution cannot come near within the trust region's
        # steps: no row (and no distance evaluation) for them.
        coll_min = np.where(kin.coll_dist < reach, coll_min, -np.inf)
    w = np.asarray(kp_weights, dtype=np.float64)
    w = w / max(float(np.mean(w)), 1e-12)
    # Swing feet: sole corners no lower than the per-frame solution's, up to the clearance.
    k = pts.num_keypoints
    ground_min = np.full((len(q), pts.num_points), config.ground.margin_m)
    for i in range(2):
        cols = slice(k + 4 * i, k + 4 * i + 4)
        swing = ~(contact[:, i] | held[:, i])
        floor = np.clip(kin.points[:, cols, 2], config.ground.margin_m, max(config.contacts.swing_clearance_m, 0.0))
        ground_min[swing, cols] = np.maximum(ground_min[swing, cols], floor[swing])
    # Hand box corners: above the ground, or no lower than the per-frame solution had them (the box
    # is larger than the hulls in it, so a hand resting on the ground has corners below it).
    hands = slice(k + 8, pts.num_points)
    ground_min[:, hands] = np.minimum(config.ground.margin_m, kin.points[:, hands, 2] - config.ground.hand_slack_m)
    acc_limit = robot.problem.acceleration_limit_rad_s2 * config.limits.limit_margin
    acc_max = np.full((len(q), len(robot.joint_names)), acc_limit)
    if config.limits.acc_no_worse and len(q) >= 3:
        acc_ref = np.abs(q[2:, 7:] - 2.0 * q[1:-1, 7:] + q[:-2, 7:]) * fps**2
        acc_max[1:-1] = np.maximum(acc_max[1:-1], acc_ref * config.limits.acc_raise_factor
                                    + config.limits.acc_raise_rad_s2)
    # Lift-off steps (a foot down at t - 1, none at t): the per-frame solution, whose base stalled
    # over the stance foot, catches up with the targets there in one frame.
    step_weight = np.ones(len(q))
    down = np.asarray(full_contact.any(axis=1))
    liftoff = np.zeros(len(q), dtype=bool)
    liftoff[1:] = down[:-1] & ~down[1:]
    step_weight[liftoff] = config.cost.liftoff_smoothing
    assert kin.com is not None
    return ClipData(q, targets, w, (contact | held).astype(bool), pos, rot, poly_a, poly_b, coll_min, fps,
                    ground_min, acc_max, held, full_contact, step_weight, kin.com, kin.foot_pos, kin.foot_rot,
                    np.zeros(0) if com_plan is None else np.asarray(com_plan, dtype=float)[:, 2].copy())


def window_problem(
    robot: RobotModel,
    pts: RefinePoints,
    data: ClipData,
    q_work: NDArray[np.float64],
    start: int,
    end: int,
    history: int,
    config: RefineConfig,
    hull: HullRows | None = None,
    tail: int = 0,
    ground: GroundRows | None = None,
) -> WindowProblem:
    """The problem of frames ``[start, end)`` with the first ``history`` frames fixed at ``q_work``.

    ``hull``, ``ground``: repair rows of the clip (``wbr.refine.repair``); those of the window's
    frames are added.
    ``tail``: the last frames are fixed too (a local re-solve inside an already refined clip).
    """
    sl = slice(start, end)
    h_frames, h_pairs, h_min = (hull or HullRows.empty()).window(start, end)
    g_frames, g_shapes, g_min = (ground or GroundRows.empty()).window(start, end)
    fixed = np.zeros(end - start, dtype=bool)
    fixed[:history] = True
    if tail:
        fixed[-tail:] = True
    margin = config.limits.position_margin_rad
    return WindowProblem(
        start=start,
        fps=data.fps,
        q_ref=data.q_ref[sl],
        q_init=q_work[sl].copy(),
        fixed=fixed,
        targets=data.targets[sl],
        kp_weights=data.kp_weights,
        contact=data.contact[sl],
        foot_pos_des=data.foot_pos_des[sl],
        foot_rot_des=data.foot_rot_des[sl],
        point_foot=point_feet(robot, pts),
        poly_a=data.poly_a[sl],
        poly_b=data.poly_b[sl],
        coll_min=data.coll_min[sl],
        lower=robot.lower + margin,
        upper=robot.upper - margin,
        vel_max=robot.velocity_limit * config.limits.limit_margin,
        acc_max=data.acc_max[sl],
        w_track=config.cost.w_track,
        w_prox=config.cost.w_prox,
        w_acc=config.cost.w_acc,
        w_jerk=config.cost.w_jerk,
        ground_margin_m=config.ground.margin_m,
        ground_check_height_m=config.ground.check_height_m,
        ground_min=data.ground_min[sl],
        hull_frames=h_frames,
        hull_pairs=h_pairs,
        hull_min=h_min,
        smoothing_fps=config.cost.smoothing_fps or 0.0,
        base_smoothing=config.cost.base_smoothing,
        step_weight=data.step_weight[sl],
        low_frames=g_frames,
        low_shapes=g_shapes,
        low_min=g_min,
        com_height=data.com_height[sl] if len(data.com_height) else data.com_height,
    )


def window_bounds(t_count: int, config: RefineConfig) -> Iterator[tuple[int, int, int, int]]:
    """Yield ``(start, end, history, commit_end)`` of each window over ``t_count`` frames."""
    start, history = 0, 0
    while True:
        end = min(start + config.windows.frames, t_count)
        last = end == t_count
        commit = end if last else end - config.windows.overlap_frames
        yield start, end, history, commit
        if last:
            return
        start, history = commit - config.windows.history_frames, config.windows.history_frames


def _relax_acceleration(
    problem: WindowProblem, qs: NDArray[np.float64], limits_cfg: LimitsConfig
) -> tuple[WindowProblem, list[int]]:
    """Raise the acceleration limit to what ``qs`` already does where it exceeds it."""
    theta = qs[:, 7:]
    acc = np.zeros_like(theta)
    acc[1:-1] = np.abs(theta[2:] - 2.0 * theta[1:-1] + theta[:-2]) * problem.fps**2
    limits = np.array(problem.acc_limits(), dtype=np.float64)
    over = acc > limits
    limits[over] = acc[over] * limits_cfg.acc_raise_factor + limits_cfg.acc_raise_rad_s2
    frames = sorted({int(problem.start + t) for t in np.flatnonzero(over.any(axis=1))})
    return problem.with_acc_max(limits), frames


def _groups(frames: NDArray[np.int64], gap: int, longest: int) -> list[tuple[int, int]]:
    """(first, last) of runs of sorted ``frames`` whose neighbours are at most ``gap`` apart,
    each spanning at most ``longest`` frames."""
    out: list[tuple[int, int]] = []
    for f in np.unique(frames):
        if out and f - out[-1][1] <= gap and f - out[-1][0] < longest:
            out[-1] = (out[-1][0], int(f))
        else:
            out.append((int(f), int(f)))
    return out


def over_velocity(
    robot: RobotModel, qs: NDArray[np.float64], fps: float, q_ref: NDArray[np.float64] | None = None
) -> NDArray[np.int64]:
    """Steps ``t`` (frame t → t + 1) of ``qs`` (T, nq) faster than the URDF velocity limits.

    With ``q_ref`` (T, nq), a step only counts where ``q_ref``'s own step is within the limits.
    1e-6 relative tolerance: the refinement's rows use ``RefineConfig.limits.limit_margin`` (0.995) of
    the limits, which covers OSQP's tolerance.
    """
    if len(qs) < 2:
        return np.zeros(0, dtype=np.int64)
    limit = robot.velocity_limit * (1.0 + 1e-6) / fps
    over = np.abs(np.diff(qs[:, 7:], axis=0)) > limit
    if q_ref is not None:
        over &= np.abs(np.diff(q_ref[:, 7:], axis=0)) <= limit
    return np.flatnonzero(over.any(axis=1)).astype(np.int64)


def reseamed(q: NDArray[np.float64], target: NDArray[np.float64], lo: int, hi: int) -> NDArray[np.float64]:
    """``q`` with frames ``[lo, hi)`` blended from ``q`` (at ``lo − 1``) into ``target`` (at ``hi``).

    Frame ``lo + k`` becomes ``q + s (target − q)`` with ``s`` rising smoothly (half a cosine) from
    0 before ``lo`` to 1 at ``hi``; base quaternions are blended the same way and normalised.
    Used when a window's starting iterate jumps at ``hi`` (the previous window's last frame
    against the per-frame solution after it): the blend spreads that jump over the free overlap
    frames instead of leaving the first QP to remove it in one step.
    """
    out = q.copy()
    n = hi - lo
    if n <= 0:
        return out
    s = 0.5 * (1.0 - np.cos(np.pi * np.arange(1, n + 1) / (n + 1)))[:, None]
    tq = target[lo:hi].copy()
    flip = np.sum(tq[:, 3:7] * q[lo:hi, 3:7], axis=1) < 0.0
    tq[flip, 3:7] *= -1.0
    out[lo:hi] = q[lo:hi] + s * (tq - q[lo:hi])
    out[lo:hi, 3:7] /= np.linalg.norm(out[lo:hi, 3:7], axis=1, keepdims=True)
    return out


def refine_clip(
    robot: RobotModel,
    pts: RefinePoints,
    data: ClipData,
    config: RefineConfig,
    solver: WindowSolver,
    q_start: NDArray[np.float64] | None = None,
    hull: HullRows | None = None,
    only: NDArray[np.int64] | None = None,
    ground: GroundRows | None = None,
) -> tuple[NDArray[np.float64], tuple[Relaxation, ...]]:
    """Refine every window of the clip with ``solver``; returns (T, nq) configurations and relaxations.

    Args:
        robot, pts, data, config, solver: the clip's problem and the window solver.
        q_start: (T, nq) starting iterate (default: the per-frame solution ``data.q_ref``).
        hull, ground: repair rows (``wbr.refine.repair``).
        only: frames to re-solve: only windows around them are solved again, each from
            ``local_pad_frames`` before to ``local_pad_frames`` after a group of them (groups span
            at most ``max(windows.frames, local_window_frames) − 2 local_pad_frames`` frames;
            ``RepairsConfig``), with ``WindowsConfig.history_frames`` frames
            held fixed at both ends so that the seams stay continuous. Default: all.
    """
    q_work = (data.q_ref if q_start is None else q_start).copy()
    relaxations: list[Relaxation] = []
    t_count = len(q_work)
    if only is not None:
        bounds = []
        pad, history = config.repairs.local_pad_frames, config.windows.history_frames
        longest = max(1, max(config.windows.frames, config.repairs.local_window_frames) - 2 * pad)
        for lo, hi in _groups(np.asarray(only, dtype=np.int64), 2 * pad, longest):
            start, end = max(0, lo - pad), min(t_count, hi + pad + 1)
            tail = history if end < t_count else 0
            bounds.append((start, end, history if start > 0 else 0, end - tail, tail))
    else:
        bounds = [(s, e, h, c, 0) for s, e, h, c in window_bounds(t_count, config)]
    def violates(res: WindowResult, prob: WindowProblem) -> bool:
        # The velocity limits are hard: a window returning an iterate that breaks them (its
        # starting iterate, when no step was accepted) has not solved its problem.
        return bool(len(over_velocity(robot, res.qs, data.fps, prob.q_ref)))

    def solve(prob: WindowProblem) -> WindowResult:
        res = solver(robot, pts, prob, config)
        note_window(res.iterations)
        return res

    q_from = q_work.copy()
    solved_to = 0  # end of the last window solved (frames from it on still hold ``q_from``)
    for start, end, history, commit, tail in bounds:
        problem = window_problem(robot, pts, data, q_work, start, end, history, config, hull, tail, ground)
        result = solve(problem)
        if not result.feasible or violates(result, problem):
            seam = solved_to - 1
            if start + history < solved_to < end and len(over_velocity(robot, q_work[seam:seam + 2], data.fps)):
                # The starting iterate jumps from the previous window's last frame to the frames
                # after it, faster than the velocity limits (a joint the previous window moved far
                # from per-frame, next to a frame where a contact pins it): no QP step from such an
                # iterate may be accepted, so the jump is spread over the free overlap frames and
                # the window solved again.
                q_blend = reseamed(q_work, q_from, start + history, solved_to)
                retry = dataclasses.replace(problem, q_init=q_blend[start:end].copy())
                log.info("refine: frames %d-%d: starting iterate re-seamed at frame %d", start, end - 1, solved_to)
                result_b = solve(retry)
                problem = retry
                if result_b.feasible or not result.feasible:
                    result = result_b
        if result.feasible and violates(result, problem):
            result = dataclasses.replace(result, feasible=False)
        # Relaxation order when the window has no feasible QP, the per-frame solver's: the
        # constraints taken over from the per-frame solution first (self-collision, then balance),
        # then the acceleration limits; as a last resort the window keeps its starting iterate.
        # Every relaxed frame is reported.
        if not result.feasible:
            note_relaxed_window()
            no_collision = dataclasses.replace(problem, coll_min=np.full_like(problem.coll_min, -np.inf))
            no_balance = dataclasses.replace(no_collision, poly_b=np.full_like(problem.poly_b, np.inf))
            attempts: list[tuple[str, WindowProblem, list[int] | None]] = [
                ("self_collision", no_collision, None), ("balance", no_balance, None)
            ]
            relaxed_acc, acc_frames = _relax_acceleration(attempts[-1][1], problem.q_init, config.limits)
            attempts.append(("acceleration_limit", relaxed_acc, acc_frames))
            done: list[str] = []
            for name, candidate, frames in attempts:
                done.append(name)
                result = solve(candidate)
                if result.feasible and violates(result, candidate):
                    result = dataclasses.replace(result, feasible=False, qs=problem.q_init)
                if result.feasible:
                    break
            free_frames = list(range(start + history, commit))
            if result.feasible:
                for name in done:
                    frames_relaxed = acc_frames if name == "acceleration_limit" else free_frames
                    relaxations += [Relaxation(f, name) for f in frames_relaxed]
                log.warning("refine: frames %d-%d: relaxed %s", start, end - 1, ", ".join(done))
            else:
                relaxations += [Relaxation(f, "refinement") for f in free_frames]
                log.warning("refine: frames %d-%d kept as they were (no feasible QP)", start, end - 1)
        q_work[start:end] = result.qs
        solved_to = max(solved_to, end)
        if log.isEnabledFor(logging.DEBUG):
            kin = evaluate(robot, pts, result.qs, hull=problem.hull, low=problem.low)
            log.debug("window %d-%d: %d iterations, %s", start, end, result.iterations,
                      slacks(problem, result.qs, kin).max_violation())
    return q_work, tuple(relaxations)
