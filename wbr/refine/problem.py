"""The whole-clip refinement problem, built separately from solving it.

``WindowProblem`` is the nonlinear problem over one window of frames (what both the SQP and the
NLP solve); ``RefineQP`` is its linearisation at one iterate, the sparse QP handed to OSQP, a frozen
dataclass that can be saved and replayed (``RefineQP.save`` / ``RefineQP.load`` / ``RefineQP.solve``).

Variables of the QP: per frame the increment ``dx_t = (δp, δφ, δθ)`` (see ``wbr.refine.kinematics``),
stacked frame after frame: ``x[t * nv + i]``.
"""

from __future__ import annotations

import logging
import os
import time
from dataclasses import dataclass, field, fields
from pathlib import Path
from typing import TYPE_CHECKING, Any

import numpy as np
import scipy.sparse as sp
from numpy.typing import NDArray

from wbr.geometry.polygon import convex_hull_ccw, halfplanes
from wbr.geometry.rotations import log3
from wbr.io.atomic import atomic_open
from wbr.qp import new_osqp
from wbr.refine.kinematics import Kinematics, RefinePoints
from wbr.refine.protocols import OsqpResult, OsqpSolver
from wbr.refine.stats import note_osqp

if TYPE_CHECKING:
    from wbr.refine.term import TermRows

log = logging.getLogger(__name__)

#: Forward-difference coefficients of the acceleration and the jerk.
D2 = np.array([1.0, -2.0, 1.0])
D3 = np.array([-1.0, 3.0, -3.0, 1.0])


@dataclass(frozen=True)
class WindowProblem:
    """The refinement of one window of frames (nonlinear; see ``RefineConfig`` for the cost).

    Attributes:
        start: index of the window's first frame in the clip.
        fps: frame rate (frames per second).
        q_ref: (T, nq) per-frame solution (the proximity reference), clamped to the joint limits.
        q_init: (T, nq) starting iterate; the ``fixed`` frames hold their final values.
        fixed: (T,) bool, frames held at ``q_init`` (history from the previous window).
        targets: (T, K, 3) keypoint targets (m).
        kp_weights: (K,) keypoint weights (mean 1).
        contact: (T, 2) bool, (left, right) foot held at its contact pose.
        foot_pos_des: (T, 2, 3) contact pose position of each foot frame (m), where ``contact``.
        foot_rot_des: (T, 2, 3, 3) contact pose orientation of each foot frame, where ``contact``.
        point_foot: (P,) foot (0 left, 1 right) a point is rigidly attached to, or -1.
        poly_a: (T, E, 2) outward normals of the support polygon's edges (zero rows: unused).
        poly_b: (T, E) edge offsets: the CoM's ground projection c must keep ``a·c ≤ b`` (m);
            +inf where unused (no foot in contact, or balance off).
        coll_min: (T, M) least surface distance allowed to each capsule pair (m): the margin, or
            the per-frame solution's distance where that is smaller (never closer than it was),
            less 1 mm.
        lower: (n,) joint lower limits, margin included (rad).
        upper: (n,) joint upper limits, margin included (rad).
        vel_max: (n,) velocity limits, margin included (rad/s).
        acc_max: (n,) acceleration limits, margin included (rad/s²); per frame when (T, n).
        w_track, w_prox, w_acc, w_jerk: cost weights (see ``RefineConfig``).
        smoothing_fps: the rate whose physical acceleration and jerk the smoothness weights are
            stated at (``RefineConfig.cost.smoothing_fps``); 0: ``fps``.
        base_smoothing: factor on the smoothness weights of the floating base's coordinates
            (``RefineConfig.cost.base_smoothing``).
        step_weight: (T,) factor on the smoothness of the step from frame t − 1 to t (each
            difference takes the least over its steps; ``RefineConfig.cost.liftoff_smoothing``); empty:
            ones.
        ground_margin_m: lowest allowed height of the sole corners and keypoints (m).
        ground_check_height_m: points higher than this get no ground constraint in a QP (m).
        ground_min: (T, P) lowest allowed height of each point at each frame (m): at least
            ``ground_margin_m`` for the keypoints and sole corners (a swing foot's sole corners
            are kept as high as the per-frame solution had them, up to a clearance, so that no
            new frame counts as touching the ground); the hand box corners may sit lower where
            the per-frame solution had them lower; empty: ``ground_margin_m`` everywhere.
        hull_frames, hull_pairs, hull_min: repair rows on convex-hull distances (frame in the
            window, collision pair, least distance, m; ``wbr.refine.repair.HullRows``).
        com_height: (T,) planned CoM height of each frame (m; NaN: none; empty: no plan), kept
            within ``com_box_m`` by the ``com_height`` term.
        low_frames, low_shapes, low_min: ground repair rows: the lowest point of collision shape
            ``low_shapes`` (index into the metrics' ``robot_geometry(robot).shapes``) at frame
            ``low_frames`` no lower than ``low_min`` (m; ``wbr.refine.repair.GroundRows``).
    """

    start: int
    fps: float
    q_ref: NDArray[np.float64]
    q_init: NDArray[np.float64]
    fixed: NDArray[np.bool_]
    targets: NDArray[np.float64]
    kp_weights: NDArray[np.float64]
    contact: NDArray[np.bool_]
    foot_pos_des: NDArray[np.float64]
    foot_rot_des: NDArray[np.float64]
    point_foot: NDArray[np.int64]
    poly_a: NDArray[np.float64]
    poly_b: NDArray[np.float64]
    coll_min: NDArray[np.float64]
    lower: NDArray[np.float64]
    upper: NDArray[np.float64]
    vel_max: NDArray[np.float64]
    acc_max: NDArray[np.float64]
    w_track: float
    w_prox: float
    w_acc: float
    w_jerk: float
    ground_margin_m: float
    ground_check_height_m: float
    ground_min: NDArray[np.float64] = field(default_factory=lambda: np.zeros((0, 0)))
    hull_frames: NDArray[np.int64] = field(default_factory=lambda: np.zeros(0, dtype=np.int64))
    hull_pairs: NDArray[np.int64] = field(default_factory=lambda: np.zeros(0, dtype=np.int64))
    hull_min: NDArray[np.float64] = field(default_factory=lambda: np.zeros(0))
    smoothing_fps: float = 0.0
    base_smoothing: float = 1.0
    step_weight: NDArray[np.float64] = field(default_factory=lambda: np.zeros(0))
    low_frames: NDArray[np.int64] = field(default_factory=lambda: np.zeros(0, dtype=np.int64))
    low_shapes: NDArray[np.int64] = field(default_factory=lambda: np.zeros(0, dtype=np.int64))
    low_min: NDArray[np.float64] = field(default_factory=lambda: np.zeros(0))
    com_height: NDArray[np.float64] = field(default_factory=lambda: np.zeros(0))

    @property
    def smoothing_rate(self) -> float:
        """The rate of the smoothness term's differences (``smoothing_fps``, else ``fps``)."""
        return float(self.smoothing_fps) if self.smoothing_fps > 0.0 else float(self.fps)

    @property
    def num_frames(self) -> int:
        """T, frames of the window (fixed history included)."""
        return int(self.q_ref.shape[0])

    @property
    def nv(self) -> int:
        """Increment dimension per frame (6 + n)."""
        return int(self.q_ref.shape[1] - 1)

    @property
    def free_contact(self) -> NDArray[np.bool_]:
        """(T, 2) contacts on frames that are not fixed (where the contact equalities apply)."""
        return self.contact & ~self.fixed[:, None]

    @property
    def hull(self) -> tuple[NDArray[np.int64], NDArray[np.int64]] | None:
        """``evaluate``'s ``hull`` argument for the repair rows, None when there are none."""
        return (self.hull_frames, self.hull_pairs) if len(self.hull_frames) else None

    @property
    def low(self) -> tuple[NDArray[np.int64], NDArray[np.int64]] | None:
        """``evaluate``'s ``low`` argument for the ground repair rows, None when there are none."""
        return (self.low_frames, self.low_shapes) if len(self.low_frames) else None

    def ground_floor(self) -> NDArray[np.float64]:
        """(T, P) lowest allowed height of each refinement point (m), see ``ground_min``."""
        if self.ground_min.shape[0] == self.num_frames and self.ground_min.size:
            return self.ground_min
        return np.full((self.num_frames, len(self.point_foot)), self.ground_margin_m)

    def acc_limits(self) -> NDArray[np.float64]:
        """(T, n) acceleration limit per frame (rad/s²)."""
        return np.broadcast_to(self.acc_max, (self.num_frames, len(self.lower)))

    def with_acc_max(self, acc_max: NDArray[np.float64]) -> WindowProblem:
        """A copy with other acceleration limits ((n,) or (T, n), rad/s²)."""
        values = {f.name: getattr(self, f.name) for f in fields(self)}
        values["acc_max"] = acc_max
        return WindowProblem(**values)

    def save(self, path: str | os.PathLike[str]) -> Path:
        """Write the problem as ``.npz`` (atomically)."""
        with atomic_open(path, "wb") as fh:
            arrays: dict[str, Any] = {f.name: np.asarray(getattr(self, f.name)) for f in fields(self)}
            np.savez_compressed(fh, **arrays)
        return Path(path)

    @staticmethod
    def load(path: str | os.PathLike[str]) -> WindowProblem:
        """Read a problem written by ``save``."""
        with np.load(path) as z:
            values = {f.name: z[f.name] for f in fields(WindowProblem) if f.name in z}
        for name in ("start",):
            values[name] = int(values[name])
        floats = ("fps", "w_track", "w_prox", "w_acc", "w_jerk", "ground_margin_m", "ground_check_height_m",
                  "smoothing_fps", "base_smoothing")
        for name in floats:
            if name in values:
                values[name] = float(values[name])
        return WindowProblem(**values)


def osqp_setup(
    solver: OsqpSolver,
    p_mat: sp.csc_matrix,
    q: NDArray[np.float64],
    a_mat: sp.csc_matrix,
    lower: NDArray[np.float64],
    upper: NDArray[np.float64],
    **settings: object,
) -> None:
    """``solver.setup(p_mat, q, a_mat, lower, upper, **settings)`` with one KKT factorisation.

    osqp 1.x's ``OSQP.setup`` builds the solver with ``settings["rho"]`` already in its settings
    and then calls ``update_rho`` with that same value, which factorises the KKT matrix a second
    time for nothing (a fifth of the refinement's OSQP time, each SQP iteration's QP being
    warm-started with the previous one's step size). Here the solver is built the way that
    ``setup`` builds it, without the second call; the solver is the same. Interfaces without
    those hooks (osqp 0.x, whose ``setup`` factorises once) go through ``setup``.

    Args:
        solver: a fresh ``osqp.OSQP()``.
        p_mat: (N, N) upper-triangular CSC cost matrix; q: (N,) cost vector.
        a_mat: (m, N) CSC constraint matrix; lower, upper: (m,) its bounds.
        settings: OSQP settings (``rho`` included or not).
    """
    hooks = ("_infer_mnpqalu", "_derivative_cache", "ext", "_dtype", "update_settings", "raises_error")
    if "rho" not in settings or not all(hasattr(solver, h) for h in hooks):
        solver.setup(p_mat, q, a_mat, lower, upper, **settings)
        return
    # osqp 1.x's private setup hooks (probed above): untyped.
    s: Any = solver
    m, n, p_mat, q, a_mat, lower, upper = s._infer_mnpqalu(
        P=p_mat, q=q, A=a_mat, l=lower, u=upper
    )
    s._derivative_cache.update(
        {"P": p_mat, "q": q, "A": a_mat, "l": lower, "u": upper}
    )
    s.m, s.n = m, n
    ext, dtype = s.ext, s._dtype
    s.settings = ext.OSQPSettings()
    ext.osqp_set_default_settings(s.settings)
    s.update_settings(**settings)  # no solver yet: rho goes into the settings
    s._solver = s.raises_error(
        ext.OSQPSolver, ext.CSC(p_mat.astype(dtype)), q.astype(dtype), ext.CSC(a_mat.astype(dtype)),
        lower.astype(dtype), upper.astype(dtype), m, n, s.settings,
    )


@dataclass(frozen=True)
class Factorised:
    """An OSQP solver set up (its KKT matrix factorised) for one QP, and which rows it holds.

    Attributes:
        solver: the ``osqp.OSQP`` object after its last solve.
        fixed: (N,) bool, the variables eliminated (equal bounds).
        rows: (r,) indices of the ``G`` rows in its constraints (after the equalities).
        box: (k,) indices (among the free variables) of its bound rows (after ``rows``).
        low, high: (k,) bool, which of them bound from below, from above.
        y: (e + r + k,) its last multipliers.
        P, G, A: the matrices it was set up with (``solve_chord`` checks they are the same).
    """

    solver: OsqpSolver
    fixed: NDArray[np.bool_]
    rows: NDArray[np.int64]
    box: NDArray[np.int64]
    low: NDArray[np.bool_]
    high: NDArray[np.bool_]
    y: NDArray[np.float64]
    P: sp.csc_matrix
    G: sp.csc_matrix
    A: sp.csc_matrix


@dataclass(frozen=True)
class QPHint:
    """What one QP of a window tells the next (``RefineQP.solve_hinted``): which velocity and
    acceleration rows and which bounds it needed, their multipliers, and OSQP's step size.

    Attributes:
        rows: (L,) bool, velocity/acceleration rows (the first ``RefineQP.linear_rows`` of ``G``)
            in the QP at its solution.
        y_rows: (L,) their multipliers.
        low, high: (N,) bool, lower and upper bounds in the QP.
        y_box: (N,) the bounds' multipliers.
        y_eq: (e,) the contact equalities' multipliers.
        rho: OSQP's last step size (``rho_estimate``).
        factor: the OSQP solver of the last solve with its row selection, for
            ``RefineQP.solve_chord`` (None: none kept).
    """

    rows: NDArray[np.bool_]
    y_rows: NDArray[np.float64]
    low: NDArray[np.bool_]
    high: NDArray[np.bool_]
    y_box: NDArray[np.float64]
    y_eq: NDArray[np.float64]
    rho: float
    factor: Factorised | None = None

    def active(self) -> QPHint:
        """The hint with only the rows and bounds that were active (nonzero multiplier)."""
        return QPHint(self.rows & (self.y_rows != 0.0), self.y_rows, self.low & (self.y_box != 0.0),
                      self.high & (self.y_box != 0.0), self.y_box, self.y_eq, self.rho, self.factor)

    def fits(self, linear_rows: int, size: int, equalities: int) -> bool:
        """Whether the hint's shapes match a QP with these counts."""
        return len(self.rows) == linear_rows and len(self.low) == size and len(self.y_eq) == equalities


@dataclass(frozen=True)
class RefineQP:
    """``min ½ xᵀPx + qᵀx  s.t.  Gx ≤ h, Ax = b, lb ≤ x ≤ ub`` (sparse CSC), one SQP linearisation.

    Attributes:
        P: (N, N) symmetric cost matrix, N = T * nv.
        q: (N,) cost vector.
        G: (m, N) inequality matrix: velocity and acceleration rows (each divided by its bound,
            so in fractions of the limit), ground, balance, self-collision and repair rows (m).
        h: (m,) inequality bounds.
        A: (e, N) equality matrix (contact feet).
        b: (e,) equality right-hand side.
        lb: (N,) lower bounds (joint limits and trust region).
        ub: (N,) upper bounds.
        nv: increment dimension per frame.
        start: first frame of the window in the clip.
        radius: trust-region half-width used.
        row_activation: (m,) slack below which each inequality row enters the first QP of a
            solve (units of the row); empty: ``solve``'s scalar ``activation`` for every row.
        linear_rows: the first rows of ``G`` that are velocity and acceleration rows (their
            number and order depend only on the window, not on the iterate: see ``QPHint``).
        rows: which terms' rows ``G`` and ``A`` hold, in order (``wbr.refine.assemble.chord_qp``);
            None when not known (a loaded QP).
    """

    P: sp.csc_matrix
    q: NDArray[np.float64]
    G: sp.csc_matrix
    h: NDArray[np.float64]
    A: sp.csc_matrix
    b: NDArray[np.float64]
    lb: NDArray[np.float64]
    ub: NDArray[np.float64]
    nv: int
    start: int
    radius: float
    row_activation: NDArray[np.float64] = field(default_factory=lambda: np.zeros(0))
    linear_rows: int = 0
    rows: TermRows | None = None

    def model_decrease(self, x: NDArray[np.float64]) -> float:
        """Decrease of the quadratic model from 0 to ``x``: −(½ xᵀPx + qᵀx)."""
        return float(-(0.5 * x @ (self.P @ x) + self.q @ x))

    def solve(
        self,
        eps: float = 1e-5,
        initvals: NDArray[np.float64] | None = None,
        activation: float = 0.1,
        max_rounds: int = 8,
        polish: bool = True,
    ) -> NDArray[np.float64] | None:
        """Solve with OSQP; None when OSQP finds no solution (``solve_hinted`` without a hint)."""
        return self.solve_hinted(eps, initvals, activation, max_rounds, polish)[0]

    def solve_hinted(
        self,
        eps: float = 1e-5,
        initvals: NDArray[np.float64] | None = None,
        activation: float = 0.1,
        max_rounds: int = 8,
        polish: bool = True,
        hint: QPHint | None = None,
        eps_rel: float | None = None,
        max_iter: int = 20000,
        check_dualgap: bool = False,
    ) -> tuple[NDArray[np.float64] | None, QPHint | None]:
        """Solve with OSQP; (None, None) when OSQP finds no solution.

        Variables with equal bounds are eliminated. Most inequality rows and bounds are far from
        active, so they are added lazily: a first QP holds the rows whose slack at ``x = 0`` is
        below its activation (``row_activation``, else ``activation``; units of the row) and the
        bounds within ``activation``; every left-out row or bound the solution violates by more
        than ``eps``, or comes within a quarter of its band of, is added and the QP solved again,
        until none is violated (at most ``max_rounds`` solves).
        The result is the solution of the full QP: relaxing constraints that end up satisfied
        does not change the optimum of a convex QP.

        ``eps`` is OSQP's absolute tolerance, ``eps_rel`` its relative one (default ``eps``);
        ``max_iter`` its iteration limit per solve (reaching it: no solution);
        ``check_dualgap`` whether OSQP (>= 1.0) also waits for the duality gap (``QpConfig``).
        ``hint``, the ``QPHint`` of the previous QP of the same window (an earlier SQP
        iteration): its velocity/acceleration rows and bounds enter the first QP too, with its
        multipliers and OSQP step size as a warm start, so that the rows an earlier iteration
        had to add lazily are not found again one round at a time. Which rows enter the QP
        changes only the work, not the solution.

        OSQP is called directly (not through qpsolvers) to read its status and iteration count
        and to warm-start each round from the previous one's solution.

        Returns:
            (N,) solution, or None (infeasible, or not solved within the rounds); and the hint
            for the next QP of the window.
        """
        import osqp

        # The setting was renamed in osqp 1.0 (the old name still works there, with a warning).
        old = str(getattr(osqp, "__version__", "1")).startswith("0.")
        polish_key = "polish" if old else "polishing"
        # osqp 0.x has no duality-gap check (nor the setting).
        gap = {} if old else {"check_dualgap": check_dualgap}
        fixed = self.lb >= self.ub
        var = np.flatnonzero(~fixed)
        x_fix = np.where(fixed, 0.5 * (self.lb + self.ub), 0.0)
        p_vv = sp.triu(self.P[var][:, var], format="csc")
        q_v = self.q[var] + (self.P @ x_fix)[var]
        g_v = sp.csr_matrix(self.G[:, var])
        h_v = self.h - self.G @ x_fix
        a_v = sp.csr_matrix(self.A[:, var])
        b_v = self.b - self.A @ x_fix
        lb_v, ub_v = self.lb[var], self.ub[var]
        nvar = len(var)
        act = self.row_activation if len(self.row_activation) == len(h_v) else np.full(len(h_v), activation)
        rows = h_v < act
        low = lb_v > -activation
        high = ub_v < activation
        y_rows = np.zeros(len(h_v))
        y_box = np.zeros(nvar)
        y_eq = np.zeros(len(b_v))
        rho: float | None = None
        nl = self.linear_rows
        usable = hint is not None and hint.fits(nl, len(fixed), len(b_v))
        if usable:
            assert hint is not None
            rows[:nl] |= hint.rows
            y_rows[:nl] = np.where(hint.rows, hint.y_rows, 0.0)
            low |= hint.low[var]
            high |= hint.high[var]
            y_box = np.where(low | high, hint.y_box[var], 0.0)
            y_eq = hint.y_eq.copy()
            rho = hint.rho
        x0 = None if initvals is None else initvals[var]
        for rnd in range(max_rounds):
            r, lo, hi = np.flatnonzero(rows), np.flatnonzero(low), np.flatnonzero(high)
            box = np.union1d(lo, hi)
            eye = sp.csr_matrix((np.ones(len(box)), (np.arange(len(box)), box)), shape=(len(box), nvar))
            cons = sp.vstack([a_v, g_v[r], eye], format="csc")
            lower = np.concatenate([b_v, np.full(len(r), -np.inf), np.where(low[box], lb_v[box], -np.inf)])
            upper = np.concatenate([b_v, h_v[r], np.where(high[box], ub_v[box], np.inf)])
            t_osqp = time.perf_counter()
            solver: OsqpSolver = new_osqp()
            extra = {} if rho is None else {"rho": rho}
            osqp_setup(
                solver, p_vv, q_v, cons, lower, upper, eps_abs=eps,
                eps_rel=eps if eps_rel is None else eps_rel, check_termination=5,
                max_iter=max_iter, verbose=False, **{polish_key: polish}, **gap, **extra,
            )
            if x0 is not None or rnd or usable:
                # The duals of the previous pass (or QP) on the rows it had, zero on the new ones.
                solver.warm_start(
                    x=x0 if x0 is not None else np.zeros(nvar),
                    y=np.concatenate([y_eq, y_rows[r], y_box[box]]),
                )
            res = _osqp_solve(solver)
            note_osqp(time.perf_counter() - t_osqp, setups=1)
            log.debug("QP round %d: %d rows, %d bounds: %s after %d iterations",
                      rnd, len(r), len(box), res.info.status, res.info.iter)
            if not _solved(res):
                return None, None
            rho = float(getattr(res.info, "rho_estimate", 0.0)) or None
            xv = np.asarray(res.x)
            y = np.asarray(res.y)
            y_eq = y[: len(b_v)]
            y_rows[r] = y[len(b_v) : len(b_v) + len(r)]
            y_box[box] = y[len(b_v) + len(r) :]
            g_x = g_v @ xv - h_v
            new_rows = ~rows & (g_x > eps)
            new_low = ~low & (lb_v - xv > eps)
            new_high = ~high & (xv - ub_v > eps)
            if not (new_rows.any() or new_low.any() or new_high.any()):
                x = x_fix.copy()
                x[var] = np.clip(xv, lb_v, ub_v)
                full_low, full_high, full_y = _on_all_variables(len(fixed), var, low, high, y_box)
                factor = Factorised(solver, fixed, r, box, low[box], high[box], y.copy(),
                                    self.P, self.G, self.A)
                nxt = QPHint(rows[:nl].copy(), y_rows[:nl].copy(), full_low, full_high, full_y, y_eq.copy(),
                             rho or 0.1, factor)
                return x, nxt
            # Add the violated rows and those within a quarter of the activation band of it:
            # a new OSQP setup costs far more than a few more rows.
            near = 0.25 * activation
            rows |= g_x > -0.25 * act
            low |= lb_v - xv > -near
            high |= xv - ub_v > -near
            x0 = xv
        return None, None

    def solve_chord(
        self, hint: QPHint, eps: float = 1e-5, eps_rel: float | None = None, check_termination: int = 0
    ) -> tuple[NDArray[np.float64] | None, QPHint | None]:
        """Solve with the OSQP solver of an earlier QP with the same matrices (``chord_qp``).

        Only the vectors change (cost vector, bounds), so OSQP re-uses its factorisation: no
        setup. The rows and bounds are those the earlier QP ended with; if the solution violates
        any other row or bound (by more than ``eps``), or OSQP fails, (None, None) is returned and
        the caller linearises afresh. ``check_termination``: OSQP checks its termination every
        this many iterations (``RefineConfig.sqp.chord_check_termination``); 0: as the earlier QP.

        Returns:
            (N,) solution or None, and the hint for the next QP of the window.
        """
        f = hint.factor
        same = f is not None and f.P is self.P and f.G is self.G and f.A is self.A
        if f is None or not same or not np.array_equal(f.fixed, self.lb >= self.ub):
            return None, None
        fixed = f.fixed
        var = np.flatnonzero(~fixed)
        x_fix = np.where(fixed, 0.5 * (self.lb + self.ub), 0.0)
        q_v = self.q[var] + (self.P @ x_fix)[var]
        h_v = self.h - self.G @ x_fix
        b_v = self.b - self.A @ x_fix
        lb_v, ub_v = self.lb[var], self.ub[var]
        box = f.box
        lower = np.concatenate([b_v, np.full(len(f.rows), -np.inf), np.where(f.low, lb_v[box], -np.inf)])
        upper = np.concatenate([b_v, h_v[f.rows], np.where(f.high, ub_v[box], np.inf)])
        solver = f.solver
        t_osqp = time.perf_counter()
        solver.update(q=q_v, l=lower, u=upper)
        if check_termination > 0:
            solver.update_settings(check_termination=check_termination)
        solver.warm_start(x=np.zeros(len(var)), y=f.y)
        res = _osqp_solve(solver)
        note_osqp(time.perf_counter() - t_osqp, setups=0)
        log.debug("chord QP: %d rows, %d bounds: %s after %d iterations", len(f.rows), len(box), res.info.status,
                  res.info.iter)
        if not _solved(res):
            return None, None
        xv, y = np.asarray(res.x), np.asarray(res.y)
        rows = np.zeros(len(h_v), dtype=bool)
        rows[f.rows] = True
        low = np.zeros(len(var), dtype=bool)
        high = np.zeros(len(var), dtype=bool)
        low[box[f.low]] = True
        high[box[f.high]] = True
        if (np.any(~rows & (self.G[:, var] @ xv - h_v > eps)) or np.any(~low & (lb_v - xv > eps))
                or np.any(~high & (xv - ub_v > eps))):
            log.debug("chord QP: its solution violates rows it does not hold")
            return None, None
        x = x_fix.copy()
        x[var] = np.clip(xv, lb_v, ub_v)
        ne, nl = len(b_v), self.linear_rows
        y_rows = np.zeros(len(h_v))
        y_rows[f.rows] = y[ne : ne + len(f.rows)]
        y_box = np.zeros(len(var))
        y_box[box] = y[ne + len(f.rows) :]
        full_low, full_high, full_y = _on_all_variables(len(fixed), var, low, high, y_box)
        rho = float(getattr(res.info, "rho_estimate", 0.0)) or hint.rho
        factor = Factorised(solver, fixed, f.rows, box, f.low, f.high, y.copy(), self.P, self.G, self.A)
        return x, QPHint(rows[:nl], y_rows[:nl], full_low, full_high, full_y, y[:ne].copy(), rho, factor)

    def save(self, path: str | os.PathLike[str]) -> Path:
        """Write the QP as ``.npz`` (atomically), sparse matrices as COO triplets."""
        arrays: dict[str, Any] = {
            "nv": np.int64(self.nv), "start": np.int64(self.start), "radius": np.float64(self.radius),
            "linear_rows": np.int64(self.linear_rows),
        }
        for name in ("P", "G", "A"):
            m = getattr(self, name).tocoo()
            arrays[f"{name}_row"], arrays[f"{name}_col"], arrays[f"{name}_val"] = m.row, m.col, m.data
            arrays[f"{name}_shape"] = np.array(m.shape)
        for name in ("q", "h", "b", "lb", "ub", "row_activation"):
            arrays[name] = getattr(self, name)
        with atomic_open(path, "wb") as fh:
            np.savez_compressed(fh, **arrays)
        return Path(path)

    @staticmethod
    def load(path: str | os.PathLike[str]) -> RefineQP:
        """Read a QP written by ``save``."""
        with np.load(path) as z:
            mats = {
                name: sp.csc_matrix(
                    (z[f"{name}_val"], (z[f"{name}_row"], z[f"{name}_col"])), shape=tuple(z[f"{name}_shape"])
                )
                for name in ("P", "G", "A")
            }
            vecs = {name: z[name] for name in ("q", "h", "b", "lb", "ub", "row_activation") if name in z}
            return RefineQP(
                **mats, **vecs, nv=int(z["nv"]), start=int(z["start"]), radius=float(z["radius"]),
                linear_rows=int(z["linear_rows"]) if "linear_rows" in z else 0,
            )


def _osqp_solve(solver: OsqpSolver) -> OsqpResult:
    """``solver.solve()``, returning (not raising) a failed status."""
    try:
        return solver.solve(raise_error=False)
    except TypeError:  # osqp < 1.0: no raise_error, never raises
        return solver.solve()


def _solved(res: OsqpResult) -> bool:
    """Whether OSQP solved the QP (inaccurately counts) with a finite solution."""
    return str(res.info.status) in ("solved", "solved inaccurate") and res.x is not None and bool(
        np.all(np.isfinite(res.x))
    )


def _on_all_variables(
    n: int, var: NDArray[np.int64], low: NDArray[np.bool_], high: NDArray[np.bool_], y_box: NDArray[np.float64]
) -> tuple[NDArray[np.bool_], NDArray[np.bool_], NDArray[np.float64]]:
    """The bound flags and bound duals of the free variables ``var`` spread over all ``n``
    variables (False and 0 on the fixed ones): (low, high, y)."""
    full_low, full_high = np.zeros(n, dtype=bool), np.zeros(n, dtype=bool)
    full_low[var], full_high[var] = low, high
    full_y = np.zeros(n)
    full_y[var] = y_box
    return full_low, full_high, full_y


def difference_weights(step_weight: NDArray[np.float64], t_count: int, k: int) -> NDArray[np.float64]:
    """(T − k + 1,) weight of each k-point difference: the least ``step_weight`` of the steps it spans.

    ``step_weight[t]`` weighs the step from frame t − 1 to t (``step_weight[0]`` unused); empty: ones.
    """
    rows = max(t_count - k + 1, 0)
    if len(step_weight) != t_count or rows == 0:
        return np.ones(rows)
    steps = np.stack([step_weight[j + 1 : j + 1 + rows] for j in range(k - 1)])
    return steps.min(axis=0)


def smoothing_matrix(
    t_count: int, fps: float, w_acc: float, w_jerk: float, step_weight: NDArray[np.float64] | None = None
) -> sp.csr_matrix:
    """(T, T) banded ``L = w_acc fps⁴ D2ᵀ W D2 + w_jerk fps⁶ D3ᵀ W D3``.

    ``fps`` is the smoothing rate (``WindowProblem.smoothing_rate``), not necessarily the clip's.
    ``W``: each difference weighted by ``difference_weights(step_weight)`` (None: ones).

    The smoothness cost of coordinates g (T, c) is ``Σ L[t, t'] g_t·g_t'``.
    """
    sw = np.zeros(0) if step_weight is None else np.asarray(step_weight, dtype=np.float64)
    key = (t_count, float(fps), float(w_acc), float(w_jerk), sw.tobytes())
    cached = _SMOOTHING_CACHE.get(key)
    if cached is not None:
        # Every SQP iteration (QP and merit) of a window uses the same matrix: a copy of the first.
        return cached.copy()
    out = sp.csr_matrix((t_count, t_count))
    for coef, w in ((D2, w_acc * fps**4), (D3, w_jerk * fps**6)):
        k = len(coef)
        if w == 0.0 or t_count < k:
            continue
        rows = t_count - k + 1
        d = sp.diags([np.full(rows, c) for c in coef], list(range(k)), shape=(rows, t_count))
        out = out + w * (d.T @ sp.diags(difference_weights(sw, t_count, k)) @ d)
    out = sp.csr_matrix(out)
    if len(_SMOOTHING_CACHE) >= _SMOOTHING_CACHE_SIZE:
        _SMOOTHING_CACHE.pop(next(iter(_SMOOTHING_CACHE)))
    _SMOOTHING_CACHE[key] = out
    return out.copy()


#: ``smoothing_matrix`` results by arguments (the windows of a clip share a few), oldest first.
_SMOOTHING_CACHE: dict[tuple[int, float, float, float, bytes], sp.csr_matrix] = {}
_SMOOTHING_CACHE_SIZE = 16


def contact_references(
    pts: RefinePoints, kin: Kinematics, contact: NDArray[np.bool_], flat: bool
) -> tuple[NDArray[np.float64], NDArray[np.float64]]:
    """Contact pose of each foot at each frame: its pose at the start of the contact run.

    The height comes from the per-frame solution, whose solver puts the lowest point of the
    foot's collision hull on the ground.

    Args:
        pts: the refinement points (for the sole centres).
        kin: kinematics of the per-frame solution (T frames).
        contact: (T, 2) bool contacts (a run of True frames is one contact).
        flat: remove roll and pitch, turning the foot about its sole centre.

    Returns:
        foot_pos_des (T, 2, 3) and foot_rot_des (T, 2, 3, 3); identity/zero outside contacts.
    """
    from scipy.spatial.transform import Rotation  # here: scipy.spatial costs a second to import

    t_count = contact.shape[0]
    pos = np.zeros((t_count, 2, 3))
    rot = np.tile(np.eye(3), (t_count, 2, 1, 1))
    for i in range(2):
        c = contact[:, i]
        starts = np.flatnonzero(c & ~np.concatenate([[False], c[:-1]]))
        for s in starts:
            e = s
            while e < t_count and c[e]:
                e += 1
            p, r = kin.foot_pos[s, i].copy(), kin.foot_rot[s, i].copy()
            if flat:
                centre = p + r @ pts.sole_centres[i]
                r = Rotation.from_euler("z", np.arctan2(r[1, 0], r[0, 0])).as_matrix()
                p = centre - r @ pts.sole_centres[i]
            pos[s:e, i] = p
            rot[s:e, i] = r
    return pos, rot


#: Largest number of support-polygon edges (two rectangles).
MAX_EDGES = 8


def support_halfplanes(
    pts: RefinePoints,
    foot_pos_des: NDArray[np.float64],
    foot_rot_des: NDArray[np.float64],
    contact: NDArray[np.bool_],
    com_ref: NDArray[np.float64],
    margin_m: float = 1e-3,
    free_outside: bool = True,
) -> tuple[NDArray[np.float64], NDArray[np.float64]]:
    """Half-planes of the support polygon of each frame, loosened to the per-frame solution's CoM.

    The polygon is the convex hull of the sole rectangles of the feet in contact, at their contact
    poses. Each edge's offset is raised to where the per-frame solution's CoM ``com_ref`` is, if
    that is outside: the refinement keeps the CoM over the support wherever the per-frame
    solution had it there, and never moves it further out than the per-frame solution did.
    Edges are moved in by ``margin_m``, but not past the per-frame CoM, then all by 10 µm more so
    that solver tolerances never put the CoM exactly on an edge the per-frame solution touched.

    ``free_outside``: a frame whose per-frame CoM is outside the polygon gets no half-planes at
    all (the balance metric counts frames outside, not how far). Such frames are the per-frame
    solver's relaxed ones at contact switches, where it may throw the arms to the velocity limit to
    pull the CoM toward the new stance foot in one frame; holding the refined CoM to that frame's
    CoM would make the refinement reproduce the throw against its own smoothing.

    Returns:
        poly_a (T, MAX_EDGES, 2) outward unit normals, poly_b (T, MAX_EDGES) offsets (m; +inf unused).
    """
    t_count = contact.shape[0]
    k = pts.num_keypoints
    corners = [pts.offsets[k : k + 4], pts.offsets[k + 4 : k + 8]]
    poly_a = np.zeros((t_count, MAX_EDGES, 2))
    poly_b = np.full((t_count, MAX_EDGES), np.inf)
    # Polygons by their corners: the contact poses repeat over each contact run.
    polygons: dict[bytes, tuple[NDArray[np.float64], NDArray[np.float64]] | None] = {}
    for t in range(t_count):
        feet = [i for i in range(2) if contact[t, i]]
        if not feet:
            continue
        world = np.concatenate([foot_pos_des[t, i] + corners[i] @ foot_rot_des[t, i].T for i in feet])[:, :2]
        key = world.tobytes()
        if key not in polygons:
            hull = convex_hull_ccw(world)
            polygons[key] = None if len(hull) < 3 else halfplanes(hull)
        polygon = polygons[key]
        if polygon is None:
            continue
        normals, offsets = polygon
        e = len(normals)
        poly_a[t, :e] = normals
        if free_outside and np.any(normals @ com_ref[t, :2] > offsets + 1e-9):
            continue
        poly_b[t, :e] = np.maximum(offsets - margin_m, normals @ com_ref[t, :2]) - 1e-5
    return poly_a, poly_b


def foot_residuals(
    problem: WindowProblem, kin: Kinematics
) -> tuple[NDArray[np.float64], NDArray[np.float64]]:
    """Contact residuals: position (T, 2, 3) des − current (m), world rotation vector (T, 2, 3) (rad).

    Zero where the foot is not in contact (or the frame is fixed).
    """
    dp = (problem.foot_pos_des - kin.foot_pos) * problem.free_contact[..., None]
    dr = log3(problem.foot_rot_des @ np.swapaxes(kin.foot_rot, -1, -2)) * problem.free_contact[..., None]
    return dp, dr
