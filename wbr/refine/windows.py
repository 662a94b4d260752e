"""Split a clip into overlapping windows, refine them in order, stitch the results.

Window ``w`` covers frames ``[s, e)``; its first ``HISTORY`` frames are the last committed frames of
the previous window, held fixed, so that velocity, acceleration and jerk stay continuous across
the seam. A window commits its frames up to ``e − overlap`` (all of them for the last window);
the overlap is re-solved by the next window, starting from this window's solution. Memory is
bounded by one window whatever the clip length.
"""

from __future__ import annotations

import dataclasses
import logging
from collections.abc import Callable, Iterator
from dataclasses import dataclass

import numpy as np
from numpy.typing import NDArray

from wbr.refine.config import RefineConfig
from wbr.refine.kinematics import RefinePoints, evaluate, evaluate_chunked
from wbr.refine.objective import slacks
from wbr.refine.problem import WindowProblem, contact_references, support_halfplanes
from wbr.refine.sqp import WindowResult
from wbr.robot.model import RobotModel
from wbr.types import Relaxation

log = logging.getLogger(__name__)

#: Frames of fixed history at the start of each window after the first (jerk spans 4 frames).
HISTORY = 3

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


def point_feet(robot: RobotModel, pts: RefinePoints) -> NDArray[np.int64]:
    """(P,) foot each refinement point is rigidly attached to (same parent joint), or -1."""
    model = robot.model
    parent = [int(model.frames[int(f)].parentJoint) for f in pts.frame_ids]  # type: ignore[attr-defined]
    feet = [int(model.frames[int(f)].parentJoint) for f in pts.foot_frame_ids]  # type: ignore[attr-defined]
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
    """
    full_contact = contact.astype(bool)
    if released is not None:
        contact = contact & ~released[:, None]
    q = q_ref.copy()
    lo, hi = robot.lower + config.position_margin_rad, robot.upper - config.position_margin_rad
    moved = float(np.max(np.abs(np.clip(q[:, 7:], lo, hi) - q[:, 7:]), initial=0.0))
    if moved > 1e-6:
        log.info("refine: per-frame solution clamped into the joint limits by up to %.2e rad", moved)
    q[:, 7:] = np.clip(q[:, 7:], lo, hi)
    kin = evaluate_chunked(robot, pts, q)
    pos, rot = contact_references(pts, kin, contact, config.flat_contacts)
    # Released frames keep a support polygon, at the per-frame solution's foot poses.
    loose = full_contact & ~contact
    poly_a, poly_b = support_halfplanes(
        pts,
        np.where(loose[..., None], kin.foot_pos, pos),
        np.where(loose[..., None, None], kin.foot_rot, rot),
        full_contact,
        kin.com,
        config.balance_margin_m,
    )
    if not config.balance:
        poly_b[:] = np.inf
    if kin.coll_dist is None:
        coll_min = np.zeros((len(q), 0))
    else:
        # 1 mm of slack: contact and ground corrections may bring fixed-together bodies (the two
        # planted feet's capsules) a hair closer; capsules contain the hulls with room to spare.
        coll_min = np.minimum(robot.problem.margin_m, kin.coll_dist) - 1e-3
    w = np.asarray(kp_weights, dtype=np.float64)
    w = w / max(float(np.mean(w)), 1e-12)
    return ClipData(q, targets, w, contact.astype(bool), pos, rot, poly_a, poly_b, coll_min, fps)


def window_problem(
    robot: RobotModel,
    pts: RefinePoints,
    data: ClipData,
    q_work: NDArray[np.float64],
    start: int,
    end: int,
    history: int,
    config: RefineConfig,
) -> WindowProblem:
    """The problem of frames ``[start, end)`` with the first ``history`` frames fixed at ``q_work``."""
    sl = slice(start, end)
    fixed = np.zeros(end - start, dtype=bool)
    fixed[:history] = True
    margin = config.position_margin_rad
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
        vel_max=robot.velocity_limit * config.limit_margin,
        acc_max=np.full(
            len(robot.joint_names), robot.problem.acceleration_limit_rad_s2 * config.limit_margin
        ),
        w_track=config.w_track,
        w_prox=config.w_prox,
        w_acc=config.w_acc,
        w_jerk=config.w_jerk,
        ground_margin_m=config.ground_margin_m,
        ground_check_height_m=config.ground_check_height_m,
    )


def window_bounds(t_count: int, config: RefineConfig) -> Iterator[tuple[int, int, int, int]]:
    """Yield ``(start, end, history, commit_end)`` of each window over ``t_count`` frames."""
    start, history = 0, 0
    while True:
        end = min(start + config.window_frames, t_count)
        last = end == t_count
        commit = end if last else end - config.overlap_frames
        yield start, end, history, commit
        if last:
            return
        start, history = commit - HISTORY, HISTORY


def _relax_acceleration(problem: WindowProblem, qs: NDArray[np.float64]) -> tuple[WindowProblem, list[int]]:
    """Raise the acceleration limit to what ``qs`` already does where it exceeds it."""
    theta = qs[:, 7:]
    acc = np.zeros_like(theta)
    acc[1:-1] = np.abs(theta[2:] - 2.0 * theta[1:-1] + theta[:-2]) * problem.fps**2
    limits = np.array(problem.acc_limits(), dtype=np.float64)
    over = acc > limits
    limits[over] = acc[over] * 1.001 + 1e-6
    frames = sorted(set(int(problem.start + t) for t in np.flatnonzero(over.any(axis=1))))
    return problem.with_acc_max(limits), frames


def refine_clip(
    robot: RobotModel, pts: RefinePoints, data: ClipData, config: RefineConfig, solver: WindowSolver
) -> tuple[NDArray[np.float64], tuple[Relaxation, ...]]:
    """Refine every window of the clip with ``solver``; returns (T, nq) configurations and relaxations."""
    q_work = data.q_ref.copy()
    relaxations: list[Relaxation] = []
    for start, end, history, commit in window_bounds(len(q_work), config):
        problem = window_problem(robot, pts, data, q_work, start, end, history, config)
        result = solver(robot, pts, problem, config)
        # Relaxation order when the window has no feasible QP, the per-frame solver's: the
        # constraints taken over from the per-frame solution first (self-collision, then balance),
        # then the acceleration limits; as a last resort the window keeps its starting iterate.
        # Every relaxed frame is reported.
        if not result.feasible:
            no_collision = dataclasses.replace(problem, coll_min=np.full_like(problem.coll_min, -np.inf))
            no_balance = dataclasses.replace(no_collision, poly_b=np.full_like(problem.poly_b, np.inf))
            attempts = [("self_collision", no_collision, None), ("balance", no_balance, None)]
            relaxed_acc, acc_frames = _relax_acceleration(attempts[-1][1], problem.q_init)
            attempts.append(("acceleration_limit", relaxed_acc, acc_frames))
            done: list[str] = []
            for name, candidate, frames in attempts:
                done.append(name)
                result = solver(robot, pts, candidate, config)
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
        if log.isEnabledFor(logging.DEBUG):
            kin = evaluate(robot, pts, result.qs)
            log.debug("window %d-%d: %d iterations, %s", start, end, result.iterations,
                      slacks(problem, result.qs, kin).max_violation())
    return q_work, tuple(relaxations)
