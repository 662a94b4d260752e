"""The window problem as a casadi NLP with exact forward kinematics, solved by IPOPT.

Variables per frame, relative to the window's starting iterate ``q_init``: base translation
``δp`` (m), base rotation ``a`` (Cayley parameters, ``R = cay(a) R_init``, exact and smooth at 0),
joint increments ``δθ`` (rad); fixed history frames have equal bounds. The cost and the
constraints are those of ``WindowProblem`` / ``wbr.refine.objective`` written in casadi, with no
linearisation; the contact orientation equality is ``vee(skew(R_desᵀ R_foot)) = 0``.
"""

from __future__ import annotations

import logging
from typing import Any

import casadi as ca
import numpy as np
from numpy.typing import NDArray
from scipy.spatial.transform import Rotation

from wbr.errors import SolverError
from wbr.refine.casadi_fk import build_casadi_fk
from wbr.refine.config import RefineConfig
from wbr.refine.kinematics import RefinePoints, base_rotations, evaluate, moved_configurations
from wbr.refine.objective import cost_terms, slacks
from wbr.refine.problem import D2, D3, WindowProblem, difference_weights
from wbr.refine.sqp import WindowResult
from wbr.robot.model import RobotModel

log = logging.getLogger(__name__)


def _cayley(a: ca.SX) -> ca.SX:
    """(3, 3) Cayley rotation ``I + 2/(1 + aᵀa) ([a]× + [a]×²)`` of a symbolic 3-vector ``a``."""
    k = ca.skew(a)
    return ca.DM.eye(3) + 2.0 / (1.0 + ca.dot(a, a)) * (k + ca.mtimes(k, k))


def _difference(g: Any, coef: NDArray[np.float64]) -> Any:
    """``Σ_j c_j g[:, s + j]`` for every column s of a casadi matrix ``g`` (SX or MX: ``Any``, the
    stubs type the two apart)."""
    k = len(coef)
    cols = g.size2() - k + 1
    return sum(float(c) * g[:, j : j + cols] for j, c in enumerate(coef))


def solve_window_nlp(
    robot: RobotModel, pts: RefinePoints, problem: WindowProblem, config: RefineConfig
) -> WindowResult:
    """Refine one window with IPOPT (exact kinematics); same result type as the SQP.

    The NLP writes the default families itself, exactly (tracking, proximity, smoothness, joint
    position / velocity / acceleration limits, contacts, ground, balance); it has no
    self-collision or repair rows (segment and hull distances are not smooth) and no further
    terms: ``RefineConfig.terms.extra`` must be empty.
    """
    if config.terms.extra:
        raise SolverError(f"RefineConfig.terms.extra: the nlp method supports the default terms only, "
                          f"found {list(config.terms.extra)}")
    fk = build_casadi_fk(robot, pts)
    t_count, nv = problem.num_frames, problem.nv
    n = nv - 6
    k_count = problem.targets.shape[1]
    q0 = problem.q_init
    r0 = base_rotations(q0)

    # One frame: increments -> world points, contact residuals, generalised coordinates g.
    x = ca.SX.sym("x", nv)
    p_init, th_init = ca.SX.sym("p0", 3), ca.SX.sym("th0", n)
    r_init = ca.SX.sym("R0", 3, 3)
    p_des, r_des_l, r_des_r = ca.SX.sym("pd", 3, 2), ca.SX.sym("Rl", 3, 3), ca.SX.sym("Rr", 3, 3)
    rot = ca.mtimes(_cayley(x[3:6]), r_init)
    p = p_init + x[0:3]
    theta = th_init + x[6:]
    points, foot_pos, foot_rot, com = fk.function(p, rot, theta)
    residual = [foot_pos[:, 0] - p_des[:, 0], foot_pos[:, 1] - p_des[:, 1]]
    for i, r_des in enumerate((r_des_l, r_des_r)):
        m = ca.mtimes(r_des.T, foot_rot[:, 3 * i : 3 * i + 3])
        residual.append(0.5 * ca.vertcat(m[2, 1] - m[1, 2], m[0, 2] - m[2, 0], m[1, 0] - m[0, 1]))
    # g = (p, θ, vec(R)/√2), row-major vec as in the numpy cost.
    g = ca.vertcat(p, theta, ca.reshape(rot.T, 9, 1) / np.sqrt(2.0))
    frame_fn = ca.Function(
        "frame",
        [x, p_init, ca.reshape(r_init, 9, 1), th_init, ca.reshape(p_des, 6, 1), ca.reshape(r_des_l, 9, 1),
         ca.reshape(r_des_r, 9, 1)],
        [ca.reshape(points, 3 * fk.num_points, 1), ca.vertcat(*residual), g, com[0:2]],
    )
    mapped = frame_fn.map(t_count)

    def col_major(a: NDArray[np.float64]) -> NDArray[np.float64]:
        return np.stack([m.T.ravel() for m in a], axis=1)  # (9, T) column-major vec of each 3x3

    xs = ca.MX.sym("X", nv, t_count)
    pts_all, res_all, g_all, com_all = mapped(
        xs, q0[:, 0:3].T, col_major(r0), q0[:, 7:].T, problem.foot_pos_des.reshape(t_count, 6).T,
        col_major(problem.foot_rot_des[:, 0]), col_major(problem.foot_rot_des[:, 1]),
    )
    inv_t = 1.0 / t_count
    # Tracking.
    y = problem.targets.transpose(1, 2, 0).reshape(3 * k_count, t_count)  # point-major rows (k, axis)
    w = np.repeat(problem.kp_weights, 3)[:, None] * np.ones((1, t_count))
    err = pts_all[: 3 * k_count, :] - y
    cost = problem.w_track * inv_t * ca.sum1(ca.sum2(w * err**2))
    # Proximity and smoothness on g.
    r_ref = base_rotations(problem.q_ref).reshape(t_count, 9) / np.sqrt(2.0)
    g_ref = np.concatenate([problem.q_ref[:, 0:3], problem.q_ref[:, 7:], r_ref], axis=1).T
    cost = cost + problem.w_prox * inv_t * ca.sumsqr(g_all - g_ref)
    rate = problem.smoothing_rate
    # The base's coordinates (position, rotation entries) weighed by ``base_smoothing``.
    sb = np.sqrt(float(problem.base_smoothing))
    scale = np.concatenate([np.full(3, sb), np.ones(n), np.full(9, sb)])
    g_smooth = g_all * ca.DM(np.repeat(scale[:, None], t_count, axis=1))
    def weighted(coef: NDArray[np.float64]) -> Any:
        # Each difference scaled by the square root of its weight (``difference_weights``).
        dw = np.sqrt(difference_weights(problem.step_weight, t_count, len(coef)))
        return _difference(g_smooth, coef) * ca.DM(np.repeat(dw[None, :], g_smooth.size1(), axis=0))

    if problem.w_acc > 0.0 and t_count >= 3:
        cost = cost + problem.w_acc * rate**4 * inv_t * ca.sumsqr(weighted(D2))
    if problem.w_jerk > 0.0 and t_count >= 4:
        cost = cost + problem.w_jerk * rate**6 * inv_t * ca.sumsqr(weighted(D3))

    cons: list[Any] = []  # casadi expressions (MX)
    lbg: list[NDArray[np.float64]] = []
    ubg: list[NDArray[np.float64]] = []
    free = ~problem.fixed
    th = g_all[3 : 3 + n, :]
    vel = (th[:, 1:] - th[:, :-1]) * problem.fps
    pair = np.flatnonzero(free[1:] | free[:-1])
    if len(pair):
        cons.append(ca.vec(vel[:, pair.tolist()]))
        bound = np.tile(problem.vel_max, len(pair))
        lbg.append(-bound)
        ubg.append(bound)
    if t_count >= 3:
        acc = _difference(th, D2) * problem.fps**2
        triple = np.flatnonzero(free[2:] | free[1:-1] | free[:-2])
        if len(triple):
            cons.append(ca.vec(acc[:, triple.tolist()]))
            bound = problem.acc_limits()[1:-1][triple].ravel()
            lbg.append(-bound)
            ubg.append(bound)
    fc = problem.free_contact
    for i in range(2):
        frames = np.flatnonzero(fc[:, i]).tolist()
        if frames:
            rows = list(range(3 * i, 3 * i + 3)) + list(range(6 + 3 * i, 9 + 3 * i))
            cons.append(ca.vec(res_all[rows, frames]))
            lbg.append(np.zeros(6 * len(frames)))
            ubg.append(np.zeros(6 * len(frames)))
    z = pts_all[2 :: 3, :]  # (P, T)
    ground = np.ones((fk.num_points, t_count), dtype=bool) & free[None, :]
    for i in range(2):
        ground[problem.point_foot == i] &= ~problem.contact[:, i][None, :]
    pidx, tidx = np.nonzero(ground)
    if len(pidx):
        lin = (tidx * fk.num_points + pidx).tolist()
        cons.append(ca.vec(z)[lin])
        lbg.append(problem.ground_floor()[tidx, pidx])
        ubg.append(np.full(len(lin), np.inf))

    tb, eb = np.nonzero(np.isfinite(problem.poly_b) & free[:, None])
    if len(tb):
        a = problem.poly_a[tb, eb]
        cons.append(a[:, 0] * com_all[0, tb.tolist()].T + a[:, 1] * com_all[1, tb.tolist()].T)
        lbg.append(np.full(len(tb), -np.inf))
        ubg.append(problem.poly_b[tb, eb])

    lbx = np.full((nv, t_count), -np.inf)
    ubx = np.full((nv, t_count), np.inf)
    lbx[6:] = (problem.lower - q0[:, 7:]).T
    ubx[6:] = (problem.upper - q0[:, 7:]).T
    lbx[:, problem.fixed] = 0.0
    ubx[:, problem.fixed] = 0.0
    nlp = {"x": ca.vec(xs), "f": cost, "g": ca.vertcat(*cons)}
    opts: dict[str, Any] = {
        "ipopt.print_level": 0,
        "print_time": False,
        "ipopt.tol": config.nlp.tol,
        "ipopt.max_iter": config.nlp.max_iter,
        "ipopt.sb": "yes",
    }
    solver = ca.nlpsol("refine", "ipopt", nlp, opts)
    sol = solver(
        x0=np.zeros(nv * t_count),
        lbx=lbx.ravel(order="F"),
        ubx=ubx.ravel(order="F"),
        lbg=np.concatenate(lbg),
        ubg=np.concatenate(ubg),
    )
    stats = solver.stats()
    dx = np.array(sol["x"]).reshape(t_count, nv)
    qs = _retract_cayley(q0, dx)
    kin = evaluate(robot, pts, qs)
    success = bool(stats.get("success", False))
    status = str(stats.get("return_status", ""))
    log.debug("window %d: IPOPT %s after %s iterations", problem.start, status, stats.get("iter_count"))
    return WindowResult(
        qs=qs,
        cost=cost_terms(problem, qs, kin).total,
        violation=slacks(problem, qs, kin).violation(),
        iterations=int(stats.get("iter_count", 0)),
        converged=success,
        feasible=status not in ("Infeasible_Problem_Detected", "Restoration_Failed"),
    )


def _retract_cayley(q0: NDArray[np.float64], dx: NDArray[np.float64]) -> NDArray[np.float64]:
    """Configurations from the NLP's increments (δp, Cayley a, δθ) relative to ``q0``."""
    a = dx[:, 3:6]
    k = np.zeros((len(a), 3, 3))
    k[:, 0, 1], k[:, 0, 2], k[:, 1, 2] = -a[:, 2], a[:, 1], -a[:, 0]
    k = k - np.swapaxes(k, 1, 2)
    cay = np.eye(3) + 2.0 / (1.0 + np.sum(a * a, axis=1))[:, None, None] * (k + k @ k)
    return moved_configurations(q0, dx, Rotation.from_matrix(cay @ base_rotations(q0)))
