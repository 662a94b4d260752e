"""Whole-clip trajectory refinement after the per-frame solver.

``refine(traj, robot, targets, contacts, method)`` optimises all frames at once: keypoint tracking,
proximity to the per-frame solution and a jerk (and/or acceleration) penalty, under hard joint
position, velocity and acceleration limits (never tighter than what the per-frame solution
already does), feet held where the per-frame solution had them on contact frames and on every
frame a foot touches the ground by the metrics' rule, swing soles no lower than per-frame (up to
2 cm), the ground, the CoM over the support where the per-frame solution had it there, and
self-collision (capsule rows for pairs the per-frame solution kept apart). The result is then
checked with the metrics' own geometry (convex hulls, true CoM, every shape's lowest point;
``wbr.refine.repair``) and
re-solved locally where it is worse than the per-frame solution; frames still worse after that
(or with a contact foot off its pose) fall back to the per-frame solution over a span around
them (``RefineConfig.repairs.fallback``, reported as ``refinement`` relaxations); so do, whatever
``fallback``, steps still faster than the velocity limits (and than the per-frame solution's).
``method="sqp"`` linearises and solves sparse QPs with OSQP (fast path); ``"nlp"`` solves the same
problem exactly with casadi + IPOPT (no self-collision rows); ``"none"`` returns the input.
"""

from __future__ import annotations

import dataclasses
import logging
import time
from collections.abc import Callable
from typing import TYPE_CHECKING

import numpy as np
from numpy.typing import NDArray

from wbr.errors import SolverError
from wbr.refine.config import METHODS, RefineConfig, RepairsConfig
from wbr.refine.stats import RefineStats, counting, enter_phase, note_fallback, note_repair_pass, note_windows
from wbr.robot.kinematics import trajectory_configurations
from wbr.robot.model import RobotModel
from wbr.skeleton import CANONICAL_JOINTS
from wbr.types import Contacts, Relaxation, RobotTrajectory, Targets

# The refinement's modules are imported where used: ``wbr solve`` imports this package (its
# configuration) at start-up and refines only after the per-frame solve.
if TYPE_CHECKING:
    from wbr.refine.kinematics import Kinematics, RefinePoints
    from wbr.refine.repair import HullRows
    from wbr.refine.windows import ClipData, WindowSolver

__all__ = ["METHODS", "RefineConfig", "RefineStats", "refine"]

log = logging.getLogger(__name__)

#: Per-frame relaxations after which the per-frame solver re-froze its contacts (see ``clip_data``).
RELEASING = ("foot_contact", "hold")


def _targets_canonical(targets: Targets, t_count: int) -> tuple[np.ndarray, np.ndarray]:
    pos = np.asarray(targets.positions, dtype=np.float64)
    if pos.ndim != 3 or pos.shape[0] != t_count or pos.shape[2] != 3:
        raise SolverError(f"refine: targets.positions must be ({t_count}, K, 3), found {pos.shape}")
    names = tuple(targets.names) if targets.names else CANONICAL_JOINTS
    missing = [j for j in CANONICAL_JOINTS if j not in names]
    if missing:
        raise SolverError(f"refine: targets lack canonical keypoint(s) {missing}")
    idx = [names.index(j) for j in CANONICAL_JOINTS]
    weights = np.asarray(targets.weights, dtype=np.float64)
    if weights.shape != (len(names),):
        raise SolverError(f"refine: targets.weights must be ({len(names)},), found {weights.shape}")
    return pos[:, idx], weights[idx]


def _acceleration_exceeded(
    robot: RobotModel, qs: np.ndarray, fps: float, already: tuple[Relaxation, ...]
) -> tuple[Relaxation, ...]:
    """``acceleration_limit`` relaxations of the frames whose acceleration exceeds the limit.

    The refinement never accelerates harder than the per-frame solution (``RefineConfig.limits.acc_no_worse``), which
    may already exceed the problem file's limit; those frames (middle frame of the second
    difference) are reported, unless a window already reported them.
    """
    if len(qs) < 3:
        return ()
    acc = np.abs(qs[2:, 7:] - 2.0 * qs[1:-1, 7:] + qs[:-2, 7:]) * fps**2
    over = np.flatnonzero(np.any(acc > robot.problem.acceleration_limit_rad_s2 * (1.0 + 1e-6), axis=1)) + 1
    known = {r.frame for r in already if r.constraint == "acceleration_limit"}
    return tuple(Relaxation(int(f), "acceleration_limit") for f in over if int(f) not in known)


def _repair(
    robot: RobotModel,
    pts: RefinePoints,
    data: ClipData,
    cfg: RefineConfig,
    solver: WindowSolver,
    qs: np.ndarray,
    relaxations: tuple[Relaxation, ...],
    hulls: bool = True,
    hull: HullRows | None = None,
) -> tuple[np.ndarray, ClipData, tuple[Relaxation, ...], np.ndarray, Kinematics | None]:
    """Check ``qs`` with the metrics' geometry and re-solve what it finds (``wbr.refine.repair``).

    Up to ``cfg.repairs.rounds`` times: frames whose convex hulls penetrate deeper than
    ``cfg.repairs.depth_m`` and than the per-frame solution get hull-distance rows on the offending
    pairs; frames whose CoM left a support polygon the per-frame solution's CoM was inside get
    their support edges moved in by ``cfg.repairs.balance_step_m`` more (never past the per-frame CoM);
    with ``cfg.repairs.ground``, frames where a collision shape's lowest point (the metrics'
    ground penetration) is deeper than ``cfg.repairs.depth_m`` under the ground and lower than in
    the per-frame solution get ground rows on those shapes (``ground_repairs``; the refinement's
    own ground rows cover only the keypoints, sole corners and hand boxes).
    What is still found after the final repair pass (for the ground: only frames past the metrics' 5 mm
    penetration tolerance and per-frame's depth) is returned (the fourth value: those frames), for
    ``_fall_back``; with ``cfg.repairs.fallback`` False it is reported instead (``self_collision`` /
    ``balance`` / ``ground`` relaxations). ``hulls`` False (the nlp method, which has neither
    self-collision nor ground repair rows): balance repairs only. ``hull``: rows to start from
    (``hull_rows_near``). The last value: the kinematics (``evaluate_chunked`` of ``pts`` without
    capsules) of the returned configurations at every frame when the balance check computed them
    for those, else None.
    """
    from wbr.refine.kinematics import evaluate_chunked
    from wbr.refine.repair import (
        GroundRows,
        HullRows,
        com_outside,
        ground_repairs,
        hull_repairs,
        touch_repairs,
    )
    from wbr.refine.windows import refine_clip

    hull = hull or HullRows.empty()
    plain = dataclasses.replace(pts, capsules=None, capsule_masks=None)
    if len(data.com_ref) == len(data.q_ref):
        com_ref, foot_pos_ref, foot_rot_ref = data.com_ref, data.foot_pos_ref, data.foot_rot_ref
    else:
        kin_ref = evaluate_chunked(robot, plain, data.q_ref)
        assert kin_ref.com is not None
        com_ref, foot_pos_ref, foot_rot_ref = kin_ref.com, kin_ref.foot_pos, kin_ref.foot_rot
    out_ref = com_outside(robot, com_ref, foot_pos_ref, foot_rot_ref, data.balance_contact)
    check_ground = cfg.repairs.ground and hulls
    ground = GroundRows.empty()
    rounds = cfg.repairs.rounds if cfg.self_collision.enabled or cfg.balance.enabled or check_ground else 0
    # Repair passes start from a converged solution: a few SQP iterations are enough.
    cfg_repair = dataclasses.replace(
        cfg, sqp=dataclasses.replace(cfg.sqp, max_iterations=min(cfg.sqp.max_iterations, cfg.repairs.max_iterations))
    )
    previous: tuple[np.ndarray, ClipData, tuple[Relaxation, ...], int] | None = None
    none = np.zeros(0, dtype=np.int64)
    previous_bad = (none, none, none)  # the offending frames when ``previous`` was taken
    # Frames to check: all at first; after a re-solve, the frames it changed and those it was
    # for (the others were found clean and have not moved).
    check: np.ndarray | None = None
    unresolved = np.zeros(0, dtype=np.int64)
    kin_all: tuple[np.ndarray, Kinematics] | None = None  # (configurations, their kinematics)
    for k in range(rounds + 1):
        bad_hull = np.zeros(0, dtype=np.int64)
        if cfg.self_collision.enabled and hulls:
            rows, bad_hull = hull_repairs(robot, data.q_ref, qs, cfg.repairs.depth_m, frames=check)
            hull = hull.merged(rows)
        bad_bal = np.zeros(0, dtype=np.int64)
        if cfg.balance.enabled:
            sel = np.arange(len(qs)) if check is None else check
            kin = evaluate_chunked(robot, plain, qs[sel])
            if check is None:
                kin_all = (qs, kin)
            assert kin.com is not None
            out = com_outside(robot, kin.com, kin.foot_pos, kin.foot_rot, data.balance_contact[sel])
            bad_bal = sel[out & ~out_ref[sel]]
        bad_ground = np.zeros(0, dtype=np.int64)
        if check_ground:
            # Rows on the offending frames and the frames around them (``ground_spread_hz``): a
            # body pushed up at one frame would sink at its neighbours in the next round instead.
            spread = max(cfg.repairs.ground_spread_min_frames, round(data.fps / cfg.repairs.ground_spread_hz))
            rows_g, bad_ground = ground_repairs(robot, data.q_ref, qs, cfg.repairs.depth_m,
                                                cfg.ground.margin_m, spread=spread, frames=check)
            ground = ground.merged(rows_g)
            if cfg.contacts.hold_touching:
                rows_t, bad_touch = touch_repairs(robot, data.q_ref, qs, cfg.contacts.touch_height_m,
                                                  spread=spread, frames=check)
                ground = ground.merged(rows_t)
                bad_ground = np.union1d(bad_ground, bad_touch).astype(np.int64)
        count = len(bad_hull) + len(bad_bal) + len(bad_ground)
        if previous is not None and count >= previous[3]:
            # The last re-solve did not help: keep what it started from.
            qs, data, relaxations, count = previous
            bad_hull, bad_bal, bad_ground = previous_bad
            k = rounds
        if count == 0:
            break
        if k == rounds:
            if len(bad_ground):
                from wbr.metrics.spec import PENETRATION_TOLERANCE_M

                # Frames a little deeper than per-frame are kept: only those past the metrics'
                # penetration tolerance (and per-frame's depth) fall back or are reported.
                _, deep = ground_repairs(robot, data.q_ref, qs, PENETRATION_TOLERANCE_M,
                                         frames=bad_ground, worse_m=1e-4)
                touched = np.zeros(0, dtype=np.int64)
                if cfg.contacts.hold_touching:  # a swing foot still brought down to touching
                    _, touched = touch_repairs(robot, data.q_ref, qs, cfg.contacts.touch_height_m, frames=bad_ground)
                bad_ground = np.union1d(deep, touched).astype(np.int64)
            if len(bad_hull) or len(bad_bal) or len(bad_ground):
                log.warning("refine: after %d repair rounds, %d frames still penetrate, %d leave the support "
                            "and %d are under the ground", rounds, len(bad_hull), len(bad_bal),
                            len(bad_ground))
            if not cfg.repairs.fallback:
                relaxations += tuple(Relaxation(int(f), "self_collision") for f in bad_hull)
                relaxations += tuple(Relaxation(int(f), "balance") for f in bad_bal)
                relaxations += tuple(Relaxation(int(f), "ground") for f in bad_ground)
            unresolved = np.union1d(np.union1d(bad_hull, bad_bal), bad_ground).astype(np.int64)
            break
        previous, previous_bad = (qs, data, relaxations, count), (bad_hull, bad_bal, bad_ground)
        if len(bad_bal):
            log.info("refine: %d frames left the support polygon; re-solving with tighter edges",
                     len(bad_bal))
            poly_b = data.poly_b.copy()
            inner = np.einsum("tei,ti->te", data.poly_a[bad_bal], com_ref[bad_bal, :2]) - 1e-5
            poly_b[bad_bal] = np.where(
                np.isfinite(poly_b[bad_bal]),
                np.maximum(poly_b[bad_bal] - cfg.repairs.balance_step_m, inner),
                np.inf,
            )
            data = dataclasses.replace(data, poly_b=poly_b)
        frames = np.union1d(np.union1d(bad_hull, bad_bal), bad_ground)
        note_repair_pass(len(frames))
        q_before = qs
        qs, more = refine_clip(robot, pts, data, cfg_repair, solver, q_start=qs, hull=hull, only=frames,
                               ground=ground)
        check = np.union1d(np.flatnonzero(np.any(qs != q_before, axis=1)), frames).astype(np.int64)
        known = {(r.frame, r.constraint) for r in relaxations}
        relaxations += tuple(r for r in more if (r.frame, r.constraint) not in known)
    kin_out = kin_all[1] if kin_all is not None and kin_all[0] is qs else None
    return qs, data, relaxations, unresolved, kin_out


def _broken_contacts(
    data: ClipData, kin_foot_pos: np.ndarray, kin_foot_rot: np.ndarray, repairs: RepairsConfig
) -> np.ndarray:
    """Frames where a held or contact foot is further than ``repairs.contact_slip_m`` /
    ``contact_turn_rad`` from its pose."""
    pos_m, rot_rad = repairs.contact_slip_m, repairs.contact_turn_rad
    dp = np.linalg.norm(kin_foot_pos - data.foot_pos_des, axis=-1)
    rel = np.einsum("tfij,tfkj->tfik", data.foot_rot_des, kin_foot_rot)
    angle = np.arccos(np.clip((np.trace(rel, axis1=-2, axis2=-1) - 1.0) / 2.0, -1.0, 1.0))
    bad = data.contact & ((dp > pos_m) | (angle > rot_rad))
    return np.flatnonzero(bad.any(axis=1)).astype(np.int64)


#: ``accept(trajectory, frames)``: whether those frames of a candidate (T, nq) trajectory are no
#: worse than per-frame on what the repair pass checks.
SeamCheck = Callable[[np.ndarray, np.ndarray], bool]

def _blend(q_from: np.ndarray, q_to: np.ndarray, w: np.ndarray) -> np.ndarray:
    """(K, nq) configurations ``w`` (K,) of the way from ``q_from`` to ``q_to`` (K, nq): base
    position and joints linearly, the base quaternion (x y z w) normalised-linearly."""
    out = q_from + w[:, None] * (q_to - q_from)
    qa, qb = q_from[:, 3:7], q_to[:, 3:7]
    qb = np.where(np.sum(qa * qb, axis=1, keepdims=True) < 0.0, -qb, qb)
    quat = qa + w[:, None] * (qb - qa)
    out[:, 3:7] = quat / np.linalg.norm(quat, axis=1, keepdims=True)
    return out


def _fall_back(
    robot: RobotModel, data: ClipData, qs: np.ndarray, frames: np.ndarray, cfg: RefineConfig,
    accept: SeamCheck | None = None,
) -> tuple[np.ndarray, tuple[Relaxation, ...]]:
    """Per-frame frames (``data.q_ref``) around each group of ``frames``; reported as ``refinement``.

    The refinement never returns something worse than per-frame on what the repair pass checks:
    where it could not make frames as good (self-collision, balance, a contact foot off its pose),
    a span around them is replaced by the per-frame solution. Each seam is the frame within
    ``fallback_search_frames`` frames beyond ``fallback_pad_frames`` (``RepairsConfig``) where the
    jump between the refined and the per-frame configurations is smallest among those within the
    velocity limits (feet in contact
    are at the per-frame poses in both, so a seam does not make them slip). With none, and an
    ``accept`` check (the repair's tests on given frames of a candidate trajectory), the two
    motions are joined by a half-cosine blend over a few frames (``blend_frames``) instead,
    kept if its steps stay within the velocity limits and ``accept`` passes its frames; failing
    that, the span runs to the clip's end (which keeps long stretches unrefined: the blend is
    tried first).
    """
    t_count = len(qs)
    out = qs.copy()
    vmax = robot.velocity_limit * cfg.limits.limit_margin / data.fps
    pad, search = cfg.repairs.fallback_pad_frames, cfg.repairs.fallback_search_frames

    def jump(a: int, b: int) -> float:
        # Largest joint step between out[a] and q_ref[b] in fractions of the per-frame velocity bound.
        return float(np.max(np.abs(out[a, 7:] - data.q_ref[b, 7:]) / vmax))

    def blended(anchor: int, to_ref: bool, a: int, b: int) -> tuple[int, np.ndarray] | None:
        # A blend between the refined and the per-frame motion: from refined to per-frame ending at
        # ``anchor`` (``to_ref``), or back from per-frame starting at it; the shortest of
        # ``blend_frames`` whose steps stay within the velocity limits and whose frames
        # ``accept`` finds no worse than per-frame, frames [a, b) being per-frame.
        for n in cfg.repairs.blend_frames:
            first = anchor - n if to_ref else anchor
            if first < 1 or first + n >= t_count:
                break
            t = np.arange(first, first + n)
            w = 0.5 - 0.5 * np.cos(np.pi * (t - first + 1) / (n + 1))
            rows = _blend(out[t], data.q_ref[t], w) if to_ref else _blend(data.q_ref[t], out[t], w)
            trial = out.copy()
            trial[a:b] = data.q_ref[a:b]
            trial[t] = rows
            steps = np.abs(np.diff(trial[first - 1 : first + n + 1, 7:], axis=0))
            if np.all(steps <= vmax) and accept is not None and accept(trial, t):
                return first, rows
        return None

    spans: list[tuple[int, int]] = []
    blends: list[tuple[int, np.ndarray]] = []
    for lo, hi in _fallback_groups(np.unique(frames), 2 * (pad + search)):
        # Start a: frames [a, ...) per-frame, the step a-1 -> a crosses the seam.
        best_a, cost_a = 0, np.inf
        for a in range(max(1, lo - pad - search), lo - pad + 1):
            c = jump(a - 1, a)
            if c <= 1.0 and c < cost_a:
                best_a, cost_a = a, c
        best_b, cost_b = t_count, np.inf
        for b in range(hi + pad + 1, min(t_count - 1, hi + pad + search) + 1):
            # End b: frames [..., b) per-frame, the step b-1 -> b crosses the seam.
            c = float(np.max(np.abs(data.q_ref[b - 1, 7:] - out[b, 7:]) / vmax))
            if c <= 1.0 and c < cost_b:
                best_b, cost_b = b, c
        if accept is not None and best_b == t_count:
            # No seam within the velocity limits after the group: back to the refined motion
            # through a blend rather than per-frame to the clip's end.
            end = hi + pad + 1
            found = blended(end, False, best_a, end)
            if found is not None:
                blends.append(found)
                best_b = end
        if accept is not None and best_a == 0 and lo - pad > 1:
            start = lo - pad  # likewise before it: refined, a blend, per-frame from here
            found = blended(start, True, start, best_b)
            if found is not None:
                blends.append(found)
                best_a = start
        spans.append((best_a, best_b))
    relaxations: list[Relaxation] = []
    for a, b in spans:
        out[a:b] = data.q_ref[a:b]
        relaxations += [Relaxation(f, "refinement") for f in range(a, b)]
        log.warning("refine: frames %d-%d fall back to the per-frame solution", a, b - 1)
    for first, rows in blends:
        out[first : first + len(rows)] = rows
        relaxations += [Relaxation(f, "refinement") for f in range(first, first + len(rows))]
        log.info("refine: frames %d-%d blend the refined and per-frame motions", first, first + len(rows) - 1)
    note_fallback(len({r.frame for r in relaxations}))
    return out, tuple(relaxations)


def _seam_check(robot: RobotModel, plain: RefinePoints, data: ClipData, cfg: RefineConfig, hulls: bool) -> SeamCheck:
    """The repair pass's tests as an ``accept`` for ``_fall_back``: on the given frames, no hull
    pair deeper than per-frame, no CoM outside the support where per-frame's is inside, no body
    under the ground past the metrics' tolerance and per-frame, every held foot on its pose."""
    from wbr.metrics.spec import PENETRATION_TOLERANCE_M
    from wbr.refine.kinematics import evaluate_chunked
    from wbr.refine.repair import com_outside, ground_repairs, hull_repairs

    def accept(qs: np.ndarray, frames: np.ndarray) -> bool:
        frames = np.asarray(frames, dtype=np.int64)
        if cfg.self_collision.enabled and hulls and len(hull_repairs(robot, data.q_ref, qs, cfg.repairs.depth_m, frames=frames)[1]):
            return False
        if cfg.repairs.ground and hulls and len(
            ground_repairs(robot, data.q_ref, qs, PENETRATION_TOLERANCE_M, frames=frames, worse_m=1e-4)[1]
        ):
            return False
        kin = evaluate_chunked(robot, plain, qs[frames])
        sub = dataclasses.replace(data, contact=data.contact[frames], foot_pos_des=data.foot_pos_des[frames],
                                  foot_rot_des=data.foot_rot_des[frames])
        if len(_broken_contacts(sub, kin.foot_pos, kin.foot_rot, cfg.repairs)):
            return False
        if cfg.balance.enabled:
            ref = evaluate_chunked(robot, plain, data.q_ref[frames])
            contact = data.balance_contact[frames]
            assert kin.com is not None and ref.com is not None
            out = com_outside(robot, kin.com, kin.foot_pos, kin.foot_rot, contact)
            out_ref = com_outside(robot, ref.com, ref.foot_pos, ref.foot_rot, contact)
            if np.any(out & ~out_ref):
                return False
        return True

    return accept


def _fallback_groups(frames: np.ndarray, gap: int) -> list[tuple[int, int]]:
    """(first, last) of runs of sorted ``frames`` whose neighbours are at most ``gap`` apart."""
    out: list[tuple[int, int]] = []
    for f in frames:
        if out and f - out[-1][1] <= gap:
            out[-1] = (out[-1][0], int(f))
        else:
            out.append((int(f), int(f)))
    return out


def _capsule_subset(pts: RefinePoints, used: np.ndarray) -> RefinePoints:
    """``pts`` with only the capsule pairs ``used`` (M,) bool, and only the capsules they involve."""
    caps = pts.capsules
    assert caps is not None and pts.capsule_masks is not None
    pairs = caps.pairs[used]
    keep = np.unique(pairs)
    index = np.full(len(caps.joint_ids), -1, dtype=np.int64)
    index[keep] = np.arange(len(keep))
    sub = dataclasses.replace(
        caps,
        links=tuple(caps.links[int(c)] for c in keep),
        joint_ids=caps.joint_ids[keep],
        a=caps.a[keep],
        b=caps.b[keep],
        radius=caps.radius[keep],
        pairs=index[pairs],
    )
    return dataclasses.replace(pts, capsules=sub, capsule_masks=pts.capsule_masks[keep])


def _enforced_contacts(traj: RobotTrajectory, contacts: Contacts) -> np.ndarray:
    """(T, 2) the contacts the per-frame solver enforced (``traj.contacts``), else ``contacts``.

    The per-frame solver may plant a foot later or earlier than the detected contacts (pending
    touch-downs, lift-off locks); the refinement keeps its decisions, and the refined trajectory
    carries the same contacts, so that the balance metric compares like with like.
    """
    given = contacts.as_array()
    if traj.contacts is None or np.asarray(traj.contacts).shape != given.shape:
        return given
    enforced = np.asarray(traj.contacts, dtype=bool)
    if not np.array_equal(enforced, given):
        log.info("refine: using the per-frame solver's contacts (%d foot-frames differ from detected)",
                 int(np.sum(enforced != given)))
    return enforced


def _solver(method: str) -> WindowSolver:
    if method == "sqp":
        from wbr.refine.sqp import solve_window_sqp

        return solve_window_sqp
    from wbr.refine.nlp import solve_window_nlp

    return solve_window_nlp


def refine(
    traj: RobotTrajectory,
    robot: RobotModel,
    targets: Targets,
    contacts: Contacts,
    method: str = "sqp",
    config: RefineConfig | None = None,
    com_plan: NDArray[np.float64] | None = None,
    on_stats: Callable[[RefineStats], None] | None = None,
) -> RobotTrajectory:
    """Refine a per-frame solution over the whole clip.

    Args:
        traj: the per-frame solver's trajectory (T frames).
        robot: the robot it was solved for.
        targets: the prior's keypoint targets, positions (T, 18, 3) metres and weights (18,).
        contacts: foot contacts (T,) each, held where the per-frame solution had the foot, except
            at frames where the per-frame solver reported releasing them (``RELEASING``); when
            ``traj.contacts`` (the contacts the per-frame solver enforced) has the same shape, it
            is used instead.
        method: "sqp" (OSQP, fast), "nlp" (casadi + IPOPT, exact FK) or "none".
        config: weights and solver settings (defaults: ``RefineConfig()``).
        com_plan: (T, 3) a CoM plan (m, ``wbr.centroidal``) to keep the CoM within
            ``config.balance.com_box_m`` of, instead of the per-frame solution's CoM (which needs
            ``com_box_m`` set); its height is kept by the ``com_height`` term where the
            configuration names it in ``terms.extra``. None: no plan.
        on_stats: called with where the time went (``wbr.refine.stats.RefineStats``: phases,
            window solves, SQP iterations, OSQP set-ups and solves, repairs, fallbacks) when the
            clip was refined (not for "none" or clips under 4 frames). Counting changes no result.

    Returns:
        A new trajectory: same joint names, fps and contacts (``traj.contacts``); keypoints
        recomputed; relaxations of the input plus any frame whose acceleration limit had to be
        relaxed and the frames that fell back to the per-frame solution (``refinement``);
        ``wall_time_s`` increased by the refinement time.

    Raises:
        SolverError: unknown method, or inputs whose shapes do not match the trajectory.
    """
    if method not in METHODS:
        raise SolverError(f"refine: unknown method '{method}', expected one of {', '.join(METHODS)}")
    if method == "none":
        return traj
    cfg = config or RefineConfig()
    t0 = time.perf_counter()
    t_count = traj.num_frames
    if contacts.left.shape != (t_count,) or contacts.right.shape != (t_count,):
        raise SolverError(
            f"refine: contacts must have {t_count} frames, "
            f"found {contacts.left.shape} and {contacts.right.shape}"
        )
    if t_count < 4:
        return traj
    if on_stats is None:
        return _refine_clip(traj, robot, targets, contacts, method, cfg, com_plan, t0)
    with counting(method, t_count) as counters:
        out = _refine_clip(traj, robot, targets, contacts, method, cfg, com_plan, t0)
    on_stats(counters.frozen())
    return out


def _refine_clip(
    traj: RobotTrajectory,
    robot: RobotModel,
    targets: Targets,
    contacts: Contacts,
    method: str,
    cfg: RefineConfig,
    com_plan: NDArray[np.float64] | None,
    t0: float,
) -> RobotTrajectory:
    """``refine`` of a clip of at least 4 frames whose inputs were checked (``t0``: its start)."""
    from wbr.refine.kinematics import evaluate_chunked, foot_heights, refine_points
    from wbr.refine.repair import HullRows, hull_rows_near
    from wbr.refine.windows import clip_data, over_velocity, refine_clip, window_bounds

    t_count = traj.num_frames
    y, w = _targets_canonical(targets, t_count)
    pts = refine_points(robot, cfg.self_collision.enabled and cfg.self_collision.capsule_rows != "none" and method == "sqp")
    q_ref = trajectory_configurations(robot, traj)
    released = np.zeros(t_count, dtype=bool)
    for r in traj.relaxations:
        if r.constraint in RELEASING and 0 <= r.frame < t_count:
            released[r.frame] = True
    heights = foot_heights(robot, q_ref) if cfg.contacts.hold_touching else None
    labels = _enforced_contacts(traj, contacts)
    if com_plan is not None:
        if cfg.balance.com_box_m is None:
            raise SolverError("refine: a CoM plan needs RefineConfig.balance.com_box_m (the box kept around it)")
        if np.shape(com_plan) != (t_count, 3):
            raise SolverError(f"refine: the CoM plan must be ({t_count}, 3), found {np.shape(com_plan)}")
    data = clip_data(robot, pts, q_ref, y, w, labels, traj.fps, cfg, released, heights, com_plan)
    if pts.capsules is not None and data.coll_min.shape[1]:
        # Only the capsule pairs that get a row somewhere are evaluated from here on.
        used = np.asarray(np.isfinite(data.coll_min).any(axis=0))
        pts = _capsule_subset(pts, used)
        data = dataclasses.replace(data, coll_min=data.coll_min[:, used])
        log.debug("refine: %d of %d capsule pairs carry rows", int(used.sum()), len(used))
    solver = _solver(method)
    hull = HullRows.empty()
    if cfg.self_collision.enabled and method == "sqp" and cfg.self_collision.hull_reach_m > 0.0:
        covered: dict[tuple[str, str], np.ndarray] = {}
        if pts.capsules is not None:
            for m, (i, k) in enumerate(pts.capsules.pairs):
                a, b = pts.capsules.links[int(i)], pts.capsules.links[int(k)]
                covered[(a, b)] = covered[(b, a)] = np.isfinite(data.coll_min[:, m])
        hull = hull_rows_near(robot, data.q_ref, cfg.self_collision.hull_reach_m, covered)
        log.debug("refine: %d hull rows from the per-frame solution", len(hull.frames))
    enter_phase("windows")
    note_windows(sum(1 for _ in window_bounds(t_count, cfg)))
    qs, relaxations = refine_clip(robot, pts, data, cfg, solver, hull=hull)
    enter_phase("repair")
    qs, data, relaxations, unresolved, kin_checked = _repair(robot, pts, data, cfg, solver, qs, relaxations,
                                                             hulls=method == "sqp", hull=hull)
    enter_phase("fallback")
    plain = dataclasses.replace(pts, capsules=None, capsule_masks=None)
    kin = kin_checked if kin_checked is not None else evaluate_chunked(robot, plain, qs)
    if cfg.repairs.fallback:
        unresolved = np.union1d(unresolved, _broken_contacts(data, kin.foot_pos, kin.foot_rot, cfg.repairs))
        if len(unresolved):
            accept = _seam_check(robot, plain, data, cfg, hulls=method == "sqp")
            qs, more = _fall_back(robot, data, qs, unresolved, cfg, accept)
            relaxations += more
            kin = evaluate_chunked(robot, plain, qs)
    over = over_velocity(robot, qs, traj.fps, data.q_ref)
    if len(over):
        # Last resort (whatever ``cfg.repairs.fallback``): the velocity limits are hard, steps still
        # faster than them (and than per-frame's) fall back to per-frame around them.
        log.warning("refine: %d steps over the velocity limits, first at frame %d", len(over), int(over[0]))
        qs, more = _fall_back(robot, data, qs, np.union1d(over, over + 1), cfg)
        relaxations += more
        kin = evaluate_chunked(robot, plain, qs)
    enter_phase("finish")
    relaxations += _acceleration_exceeded(robot, qs, traj.fps, relaxations)
    index = {name: k for k, name in enumerate(robot.joint_names)}
    dof = np.array(traj.dof_pos, dtype=np.float64, copy=True)
    for col, name in enumerate(traj.joint_names):
        if name in index:
            dof[:, col] = qs[:, 7 + index[name]]
    elapsed = time.perf_counter() - t0
    log.info("refine (%s): %d frames in %.2f s", method, t_count, elapsed)
    return RobotTrajectory(
        root_pos=qs[:, 0:3],
        root_quat_xyzw=qs[:, 3:7],
        joint_names=traj.joint_names,
        dof_pos=dof,
        fps=traj.fps,
        robot=traj.robot,
        targets=y,
        keypoints=kin.points[:, : len(CANONICAL_JOINTS)],
        keypoint_names=CANONICAL_JOINTS,
        contacts=labels,
        prior=traj.prior,
        wall_time_s=traj.wall_time_s + elapsed,
        relaxations=traj.relaxations + relaxations,
    )
