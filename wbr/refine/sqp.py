"""Sequential QP refinement of one window: Gauss-Newton linearisation, OSQP, trust region.

Each iteration linearises the keypoints and the contact feet (pinocchio Jacobians), solves the
sparse QP of ``build_qp`` with OSQP (called directly, see ``RefineQP.solve``) inside a box trust
region, and accepts the step when the merit (true cost + penalty × constraint violation,
recomputed with forward kinematics) decreases, or when the true cost decreases and the violation
stays inside a small envelope (``RefineConfig.sqp.filter_violation``); otherwise the box shrinks.
After a short accepted step the next iteration is a chord step (``RefineConfig.sqp.chord_step``):
the same matrices with the residuals at the new iterate, solved on OSQP's existing
factorisation. A window that stops before converging returns its lowest-merit iterate. Joint,
velocity and acceleration limits are linear in the joint angles, so an accepted step keeps them
exactly (to OSQP's tolerance, inside the margins of ``RefineConfig``); the contact and ground
constraints converge with the iterations.
"""

from __future__ import annotations

import logging
from dataclasses import dataclass

import numpy as np
from numpy.typing import NDArray

from wbr.refine.assemble import build_qp, chord_qp, hessian_pattern
from wbr.refine.config import RefineConfig
from wbr.refine.kinematics import Kinematics, RefinePoints, evaluate, retract
from wbr.refine.objective import cost_terms, slacks
from wbr.refine.problem import QPHint, RefineQP, WindowProblem
from wbr.refine.stats import note_chord, note_linearisation
from wbr.refine.term import Term
from wbr.refine.terms import configured_terms
from wbr.robot.model import RobotModel

log = logging.getLogger(__name__)


@dataclass(frozen=True)
class WindowResult:
    """Outcome of refining one window.

    Attributes:
        qs: (T, nq) refined configurations (``q_init`` when nothing better was found).
        cost: final true cost (per frame).
        violation: final total constraint violation (m or rad).
        iterations: iterations run.
        converged: the stopping test was met (rather than the iteration limit or infeasibility).
        feasible: a QP was solved at least once (False: the window kept its start).
    """

    qs: NDArray[np.float64]
    cost: float
    violation: float
    iterations: int
    converged: bool
    feasible: bool


def _evaluate(
    robot: RobotModel, pts: RefinePoints, problem: WindowProblem, qs: NDArray[np.float64], jacobians: bool
) -> Kinematics:
    """``evaluate`` of ``qs`` (T, nq) with the window's capsule pairs, hull and ground repair rows."""
    return evaluate(robot, pts, qs, jacobians=jacobians, hull=problem.hull,
                    coll_active=np.isfinite(problem.coll_min), low=problem.low)


def _merit(
    problem: WindowProblem,
    qs: NDArray[np.float64],
    robot: RobotModel,
    pts: RefinePoints,
    mu: float,
    jacobians: bool = False,
    terms: tuple[Term, ...] = (),
) -> tuple[float, float, float, float, Kinematics]:
    """(merit, cost, total violation, largest contact or ground error, kinematics) at ``qs``.

    ``jacobians``: the kinematics carry the Jacobians too (for the next linearisation, if the
    step is accepted: one forward-kinematics pass instead of two).
    """
    kin = _evaluate(robot, pts, problem, qs, jacobians)
    cost = cost_terms(problem, qs, kin).total
    sl = slacks(problem, qs, kin, terms, pts)
    worst = sl.max_violation()
    nonlinear = max(worst["contact_pos_m"], worst["contact_rot_rad"], worst["ground_m"], worst["balance_m"],
                    worst["self_collision_m"], worst["terms"])
    viol = sl.violation()
    return cost + mu * viol / problem.num_frames, cost, viol, nonlinear, kin


def solve_window_sqp(
    robot: RobotModel, pts: RefinePoints, problem: WindowProblem, config: RefineConfig
) -> WindowResult:
    """Refine one window by sequential quadratic programming (see the module docstring)."""
    mu = config.sqp.merit_penalty
    pattern = hessian_pattern(pts)
    terms = configured_terms(config)
    qs = problem.q_init.copy()
    merit, cost, viol, worst_now, kin = _merit(problem, qs, robot, pts, mu, jacobians=True, terms=terms)
    radius = config.sqp.trust_radius
    feasible = converged = False
    x_warm: NDArray[np.float64] | None = None
    hint: QPHint | None = None
    best = (merit, qs, cost, viol)
    rejected: list[float] = []  # lengths of the steps rejected at the current linearisation
    # The last fresh linearisation (its QP, the kinematics with Jacobians it was built with):
    # chord steps (``chord_qp``) re-use it after short accepted steps, up to ``SqpConfig.max_chords`` in a row.
    lin: tuple[RefineQP, Kinematics] | None = None
    chords = 0  # chord steps since ``lin``
    use_chord = False
    bands = (config.qp.activation_limits, config.qp.activation_geometric)
    it = 0
    for it in range(1, config.sqp.max_iterations + 1):
        x = new_hint = None
        chorded = False
        if use_chord and lin is not None and hint is not None:
            qp = chord_qp(problem, qs, kin, lin[0], lin[1])
            x, new_hint = qp.solve_chord(hint, config.qp.eps, config.qp.eps_rel,
                                         config.sqp.chord_check_termination)
            chorded = x is not None
            if chorded:
                note_chord()
        use_chord = False
        if not chorded:
            if kin.point_jac is None:
                kin = _evaluate(robot, pts, problem, qs, True)
            qp = build_qp(problem, pts, qs, kin, radius, pattern, bands, terms)
            lin, chords = (qp, kin), 0
            note_linearisation()
            x, new_hint = qp.solve_hinted(
                config.qp.eps, initvals=x_warm, activation=config.qp.activation, polish=config.qp.polish,
                hint=hint, eps_rel=config.qp.eps_rel, max_iter=config.qp.max_iter, max_rounds=config.qp.max_rounds,
                check_dualgap=config.qp.check_dualgap,
            )
        if x is None:
            if radius >= config.sqp.max_trust_radius:
                log.debug("window at %d: QP infeasible at the largest trust region", problem.start)
                break
            radius = min(4.0 * radius, config.sqp.max_trust_radius)
            continue
        feasible = True
        dx = x.reshape(problem.num_frames, problem.nv)
        step = float(np.max(np.abs(dx))) if dx.size else 0.0
        trial = retract(qs, dx)
        # A step below the step tolerance most likely ends the window: its trial needs no Jacobians
        # (computed afterwards if it does not; 0.56x the cost of an evaluation with them). Nor does
        # the trial of a short step from a fresh linearisation: the next QP re-uses it (chord).
        final = step < config.sqp.step_tolerance
        chords += int(chorded)
        chord_next = step <= config.sqp.chord_step and chords < config.sqp.max_chords
        merit_new, cost_new, viol_new, worst, kin_new = _merit(
            problem, trial, robot, pts, mu, jacobians=not (final or chord_next), terms=terms
        )
        predicted = qp.model_decrease(x) + mu * viol / problem.num_frames
        actual = merit - merit_new
        log.debug(
            "window %d it %d: radius %.3g step %.3g merit %.6g -> %.6g (predicted %.3g) viol %.3g",
            problem.start, it, radius, step, merit, merit_new, predicted, viol_new,
        )
        decreased = actual >= -1e-12 * max(abs(merit), 1.0)
        # Filter acceptance: a step that lowers the cost by a tenth of the model's prediction while
        # its linearisation error stays inside the envelope (per frame) is taken even if the
        # merit rose; the next Gauss-Newton step removes that error about quadratically. Without
        # it a long step (the first one, mostly) is rejected for contact errors under a
        # millimetre per frame and the trust region shrinks for the rest of the window.
        cost_model = qp.model_decrease(x)
        envelope = config.sqp.filter_violation * problem.num_frames
        filtered = (
            not decreased and cost_model > 0.0 and cost - cost_new >= 0.1 * cost_model
            and viol_new <= max(envelope, viol) and worst <= 10.0 * config.sqp.filter_violation
        )
        if decreased or filtered:
            rejected = []
            qs, merit, cost, viol, worst_now = trial, merit_new, cost_new, viol_new, worst
            if merit < best[0]:
                best = (merit, qs, cost, viol)
            if decreased and predicted > 0 and actual > 0.75 * predicted and step > 0.9 * radius:
                radius = min(2.0 * radius, config.sqp.max_trust_radius)
            small = actual <= config.sqp.tolerance * max(abs(merit), 1e-12) or step < config.sqp.step_tolerance
            if decreased and small and worst <= config.sqp.feasibility_tolerance:
                converged = True
                break
            # The next QP: the last linearisation's matrices with the values at the new iterate.
            use_chord = chord_next
            kin = kin_new  # without Jacobians after a short step: evaluated with them if a QP is built
            x_warm = None
            # A new linearisation: its QP starts from the rows this one found active; a chord
            # step from every row this one had.
            hint = (new_hint if use_chord else new_hint.active()) if new_hint is not None else None
        else:
            # A rejected small step from a feasible iterate: nothing left to gain (the merit's
            # rise is the linearisation's error, e.g. a hull witness point switching faces).
            if step < config.sqp.step_tolerance and worst_now <= config.sqp.feasibility_tolerance:
                converged = True
                break
            if any(abs(step - r) <= 0.05 * step for r in rejected):
                # The same linearisation's QP gave the same step again (the box shrank, its QP
                # failed, the box grew back): it would go on alternating until the iterations
                # run out, each failed QP at OSQP's iteration limit.
                log.debug("window at %d: the rejected step came back; stopping", problem.start)
                break
            rejected.append(step)
            radius = 0.25 * step
            x_warm = None
            # The same linearisation in a smaller box: every row this QP needed.
            hint = new_hint
            if radius < 1e-3 * config.sqp.step_tolerance:
                break
    if not converged and best[0] < merit:
        # Stopped right after a filtered step: the best merit seen is the better answer.
        _, qs, cost, viol = best
    return WindowResult(qs, cost, viol, it, converged, feasible)
