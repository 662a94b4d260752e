"""A whole-clip CoM plan that the contacts can carry: CoP in the support with the CoM's vertical
acceleration and the limbs' angular momentum included, friction, unilateral contact, ballistic flight.

The wrench the motion needs is F = m (c̈ + g e_z) with moment L̇ about the CoM; a single contact
force equivalent at the centre of pressure p on the ground (height z_g) produces it when

    p = c_xy − k_t c̈_xy + o_t,   k_t = (c_z − z_g) / (g + c̈_z),   o_t = (−L̇_y, L̇_x) / (m (g + c̈_z)),

and F lies in the friction cone, |c̈_x|, |c̈_y| ≤ μ (g + c̈_z), with g + c̈_z > 0 (the ground only
pushes). In flight (nothing touches) the CoM is ballistic: c̈ = (0, 0, −g). For a known height
path c_z (and L̇, measured on the motion) every condition is linear in c_xy, so the plan is two
sparse convex QPs, solved by an interior-point method (Clarabel; ``CentroidalConfig.qp_solver``):

1. heights: minimise Σ_t (c_z − r_z)² + w (τ² c̈_z)² subject to −(1 − load_min) g ≤ c̈_z ≤
   rise_max g on supported frames and c̈_z = −g in flight (a flight phase becomes a parabola whose
   take-off and landing velocities match by construction: c_z is one path);
2. ground projection: minimise Σ_t |c_xy − r_xy|² + w |τ² c̈_xy|² subject to p_t inside the
   support polygon of frame t shrunk by ``margin_m``, the friction rows, and c̈_xy = 0 in flight.

r is the reference CoM (the motion's own), τ the time scale ``smoothing_s``; the first frame is
fixed at the reference's. Frames with a support that has no area (one point, a line: a knee or a
hand alone) get the friction and unilateral rows but no CoP rows.
"""

from __future__ import annotations

import logging
from dataclasses import dataclass

import numpy as np
import scipy.sparse as sp
from numpy.typing import NDArray

from wbr.centroidal.support import Support
from wbr.config import require
from wbr.geometry.polygon import halfplanes
from wbr.qp import new_osqp, solve_clarabel

log = logging.getLogger(__name__)


#: The QP solvers the plan can use (``CentroidalConfig.qp_solver``).
QP_SOLVERS = ("clarabel", "osqp")


@dataclass(frozen=True)
class CentroidalConfig:
    """Options of the centroidal plan (one home for its thresholds).

    Attributes:
        margin_m: the centre of pressure keeps this far inside each support polygon (m).
        friction: Coulomb coefficient the plan's horizontal accelerations keep within; below the
            check's 0.7 so that the contact points' spread and the linearised cone leave room.
        smoothing_s: time scale τ of the acceleration penalties (s); larger is smoother.
        smoothing_weight: weight w of the horizontal acceleration penalty against tracking.
        height_smoothing_weight: the same for the height.
        load_min: on supported frames the ground carries at least this fraction of the body's
            weight (c̈_z ≥ −(1 − load_min) g): contact stays unilateral with room to spare.
        rise_max_g: largest upward CoM acceleration on supported frames (in g). A jump's push-off
            needs 2–3 g: with this bound its plan leaves the solution's CoM by more than
            ``max_height_shift_m`` and is not used; raised to 3 g on CMU 01_01 (forward jumps) the
            plan is 8 cm off instead of 39 cm, and the robot, which cannot hold a ballistic CoM
            to the millimetre in flight, was no more consistent (75 % against 76 %).
        moment_cap_m: the limbs' angular momentum rate shifts the centre of pressure by o_t; the
            plan accounts for at most this much of it (m): the momentum is measured on a motion
            the plan then changes, and a spike of it (a lurch the plan removes) must not push the
            plan the other way.
        slack_weight: weight (per m²) of the CoP rows' slack: a frame whose limbs make more moment
            than its support can carry gets the nearest plan, its CoP that far out.
        max_shift_m: a plan further than this from the CoM it was made from (m, per horizontal
            axis) is not used (``wbr.centroidal.plan_trajectory``).
        max_height_shift_m: nor one whose height is further than this from it (m): long flights
            of the solution that the human did not have (a landing foot a few frames late) make
            ballistic arcs far above any target.
        window_s: a clip longer than this (s) is planned in windows of this length, overlapping by
            ``window_overlap_s`` and blended across the overlap: the QPs' memory grows with their
            length (one 10-minute G1 walk planned whole: 3.8 GB, 34 s), a window's stays bounded.
        window_overlap_s: the windows' overlap (s).
        rate_hz: a faster clip is planned on every k-th frame, k = round(fps / rate_hz), and the
            plan interpolated (cubic spline); the dynamics check runs at the same rate.
        box_m: the refinement keeps the CoM within this distance (m, per axis) of the plan; tiny,
            because the centre of pressure moves with the CoM's second difference: at 30 fps a
            millimetre from one frame to the next is 0.9 m/s², about 9 cm of CoP.
        torque_load_g: each foot's support keeps only the points where a vertical load of this many
            body weights needs no more than the URDF effort limit at the foot's ankle joints
            (``wbr.centroidal.support``): the centre of pressure is planned where the ankles can
            hold it. 0: the whole footprint.
        qp_solver: "clarabel" (interior point, the default: the CoP rows, stiff at k fps², next to
            the weak smoothing terms make OSQP take thousands of iterations, 10 s on a 9 s G1 walk
            where Clarabel takes 18 and 0.6 s, for a plan 0.01 mm different) or "osqp" (at
            eps 1e-5); OSQP also takes over a QP Clarabel finds no solution to.
        max_iter: OSQP's iteration limit of each QP (Clarabel stops at 200).
    """

    margin_m: float = 0.01
    friction: float = 0.5
    smoothing_s: float = 0.1
    smoothing_weight: float = 0.1
    height_smoothing_weight: float = 0.1
    load_min: float = 0.1
    rise_max_g: float = 0.5
    moment_cap_m: float = 0.05
    slack_weight: float = 1e4
    max_shift_m: float = 0.15
    max_height_shift_m: float = 0.05
    rate_hz: float = 30.0
    window_s: float = 60.0
    window_overlap_s: float = 4.0
    box_m: float = 5e-5
    max_iter: int = 20000
    torque_load_g: float = 0.0
    qp_solver: str = "clarabel"

    def __post_init__(self) -> None:
        for name in ("margin_m", "smoothing_s", "smoothing_weight", "height_smoothing_weight", "moment_cap_m", "slack_weight", "box_m", "rate_hz", "rise_max_g", "torque_load_g"):
            value = getattr(self, name)
            require(value >= 0.0, f"CentroidalConfig.{name}", "a number >= 0", value)
        require(self.rate_hz > 0.0, "CentroidalConfig.rate_hz", "a number > 0", self.rate_hz)
        require(self.window_s > 0.0, "CentroidalConfig.window_s", "a number > 0", self.window_s)
        require(0.0 < self.window_overlap_s <= 0.5 * self.window_s, "CentroidalConfig.window_overlap_s",
                "a number in (0, window_s / 2]", self.window_overlap_s)
        require(0.0 < self.friction, "CentroidalConfig.friction", "a number > 0", self.friction)
        require(0.0 <= self.load_min < 1.0, "CentroidalConfig.load_min", "a number in [0, 1)", self.load_min)
        require(self.qp_solver in QP_SOLVERS, "CentroidalConfig.qp_solver", f"one of {QP_SOLVERS}", self.qp_solver)
        require(isinstance(self.max_iter, int) and self.max_iter > 0, "CentroidalConfig.max_iter", "a positive integer", self.max_iter)


DEFAULT_CENTROIDAL = CentroidalConfig()

GRAVITY = 9.81


def _second_difference(n: int, fps: float) -> sp.csr_matrix:
    """(n − 2, n) the central second difference (frames 1 .. n − 2), per s²."""
    ones = np.ones(n - 2)
    return sp.diags([ones, -2.0 * ones, ones], [0, 1, 2], shape=(n - 2, n), format="csr") * fps**2


def _solve(p_mat: sp.spmatrix, q: NDArray[np.float64], a_mat: sp.spmatrix, lower: NDArray[np.float64],
           upper: NDArray[np.float64], config: CentroidalConfig) -> NDArray[np.float64] | None:
    """min ½ xᵀ P x + qᵀ x, lower ≤ A x ≤ upper, with ``config.qp_solver`` (OSQP where Clarabel
    finds no solution); None if neither does."""
    if config.qp_solver == "clarabel":
        x = solve_clarabel(p_mat, q, a_mat, lower, upper)
        if x is not None:
            return x
        log.debug("centroidal plan: Clarabel found no solution; trying OSQP")
    return _solve_osqp(p_mat, q, a_mat, lower, upper, config.max_iter)


def _solve_osqp(p_mat: sp.spmatrix, q: NDArray[np.float64], a_mat: sp.spmatrix, lower: NDArray[np.float64],
                upper: NDArray[np.float64], max_iter: int) -> NDArray[np.float64] | None:
    solver = new_osqp()
    # 1e-5: on the G1 walk the ground-projection QP takes 1,275 iterations (0.4 s) instead of
    # 8,700 at 1e-6, for a plan 28 µm different (0.03 m/s² in its second difference).
    solver.setup(sp.triu(p_mat, format="csc"), q, sp.csc_matrix(a_mat), lower, upper, verbose=False,
                 max_iter=max_iter, eps_abs=1e-5, eps_rel=1e-5, polish=True)
    res = solver.solve()
    status = str(getattr(res.info, "status", "")).lower()
    if res.x is None or status not in ("solved", "solved inaccurate") or not np.all(np.isfinite(res.x)):
        log.debug("centroidal plan: OSQP returned %r", status)
        return None
    return np.asarray(res.x, dtype=float)


def plan_heights(
    reference: NDArray[np.float64], supported: NDArray[np.bool_], fps: float, config: CentroidalConfig = DEFAULT_CENTROIDAL
) -> NDArray[np.float64] | None:
    """(T,) CoM heights (m) of QP 1 of the module docstring, or None if OSQP finds none.

    Args:
        reference: (T,) the reference CoM height r_z (m).
        supported: (T,) bool, something touches the ground (else: flight).
        fps: frame rate (frames per second).
    """
    n = len(reference)
    if n < 3:
        return np.asarray(reference, dtype=float).copy()
    d2 = _second_difference(n, fps)
    p_mat = sp.eye(n, format="csr") + config.height_smoothing_weight * config.smoothing_s**4 * (d2.T @ d2)
    inner = np.asarray(supported[1:-1], dtype=bool)
    lower = np.where(inner, -(1.0 - config.load_min) * GRAVITY, -GRAVITY)
    upper = np.where(inner, config.rise_max_g * GRAVITY, -GRAVITY)
    first = sp.csr_matrix(([1.0], ([0], [0])), shape=(1, n))
    z0 = float(reference[0])
    return _solve(p_mat, -np.asarray(reference, dtype=float), sp.vstack([first, d2]),
                  np.concatenate([[z0], lower]), np.concatenate([[z0], upper]), config)


def plan_centroidal(support: Support, fps: float, config: CentroidalConfig = DEFAULT_CENTROIDAL) -> NDArray[np.float64] | None:
    """(T, 3) the CoM plan of the module docstring on ``support`` (its CoM the reference r), or
    None if either QP has no solution.

    Args:
        support: the frames' support (``wbr.centroidal.support.Support``): the reference CoM,
            which frames touch, their polygons (None where the touching bodies span no area),
            the touching points' height, L̇ and the mass.
        fps: frame rate (frames per second).
    """
    k = max(1, int(np.floor(fps / config.rate_hz + 0.5)))
    if k > 1 and len(support.com) > 3 * k:
        # Planned on every k-th frame (the check's rate) and interpolated: at the capture's own
        # 120 fps the CoP rows' coefficients (k fps²) are 16 times larger and OSQP converges
        # poorly, for no gain the check can see. The last (k − 1) frames past the last knot take
        # the spline's extrapolation.
        knots = np.arange(0, len(support.com), k)
        coarse = _plan_windows(support.frames(knots), fps / k, config)
        if coarse is None:
            return None
        from scipy.interpolate import CubicSpline

        return np.asarray(CubicSpline(knots, coarse, axis=0)(np.arange(len(support.com))), dtype=float)
    return _plan_windows(support, fps, config)


def _plan_windows(support: Support, fps: float, config: CentroidalConfig) -> NDArray[np.float64] | None:
    """``_plan`` on windows of ``config.window_s`` overlapping by ``config.window_overlap_s``: each
    window planned on its own (its first frame on the reference), the later one faded in across
    the overlap with a raised cosine (a clip no longer than a window: one plan, unchanged)."""
    n = len(support.com)
    size = max(3, round(config.window_s * fps))
    if n <= size:
        return _plan(support, fps, config)
    overlap = max(2, min(round(config.window_overlap_s * fps), size // 2))
    out = np.empty((n, 3))
    start, done = 0, 0
    while done < n:
        end = min(start + size, n)
        part = _plan(support.frames(np.arange(start, end)), fps, config)
        if part is None:
            return None
        shared = done - start  # frames the previous window planned too
        fade = 0.5 - 0.5 * np.cos(np.pi * (np.arange(shared) + 1.0) / (shared + 1.0))
        out[start:done] = (1.0 - fade)[:, None] * out[start:done] + fade[:, None] * part[:shared]
        out[done:end] = part[shared:]
        done = end
        start = end - overlap
    return out


def _plan(support: Support, fps: float, config: CentroidalConfig) -> NDArray[np.float64] | None:
    """``plan_centroidal`` on equally spaced frames at ``fps``."""
    ref = np.asarray(support.com, dtype=float)
    supports, touching, ground, ldot, mass = support.polygons, support.touching, support.ground, support.ldot, support.mass
    n = len(ref)
    if n < 3:
        return ref.copy()
    z = plan_heights(ref[:, 2], touching, fps, config)
    if z is None:
        return None
    d2 = _second_difference(n, fps)
    zdd = np.zeros(n)
    zdd[1:-1] = d2 @ z
    acc = sp.kron(d2, sp.eye(2), format="csr")  # (2(n − 2), 2n): c̈_xy at frames 1 .. n − 2
    r_idx: list[NDArray[np.int64]] = []
    c_idx: list[NDArray[np.int64]] = []
    vals: list[NDArray[np.float64]] = []
    cop_low: list[NDArray[np.float64]] = []
    slack_of: list[NDArray[np.int64]] = []
    rows = 0
    planned = 0
    cache: dict[bytes, tuple[NDArray[np.float64], NDArray[np.float64]]] = {}
    for t in range(1, n - 1):
        poly = supports[t]
        if not touching[t] or poly is None:
            continue
        key = np.asarray(poly).tobytes()
        if key not in cache:
            outward, offsets = halfplanes(np.asarray(poly, dtype=float))
            cache[key] = (-outward, -offsets)  # inward: n·p ≥ d inside
        normal, offset = cache[key]
        gz = GRAVITY + zdd[t]
        k = max(z[t] - ground[t], 0.0) / gz
        off = np.array([-ldot[t, 1], ldot[t, 0]]) / (mass * gz)
        size = float(np.linalg.norm(off))
        if size > config.moment_cap_m:  # a spike of the measured momentum: not planned against
            off *= config.moment_cap_m / size
        # n·(c_t − k (c_{t−1} − 2 c_t + c_{t+1}) fps² + o) + s_t ≥ d + margin
        a = -k * fps**2
        cols = np.array([2 * t - 2, 2 * t - 1, 2 * t, 2 * t + 1, 2 * t + 2, 2 * t + 3])
        e = len(normal)
        coef = np.stack([a * normal[:, 0], a * normal[:, 1], (1.0 - 2.0 * a) * normal[:, 0],
                         (1.0 - 2.0 * a) * normal[:, 1], a * normal[:, 0], a * normal[:, 1]], axis=1)
        r_idx.append(np.repeat(np.arange(rows, rows + e), 6))
        c_idx.append(np.tile(cols, e))
        vals.append(coef.reshape(-1))
        cop_low.append(offset + config.margin_m - normal @ off)
        slack_of.append(np.full(e, planned))
        rows += e
        planned += 1
    nx = 2 * n + planned
    # Tracking, smoothness, and the slack s_t ≥ 0 of frame t's CoP rows (a frame whose limbs
    # make more moment than its support can carry gets the plan nearest to feasible).
    p_mat = sp.block_diag([sp.eye(2 * n) + config.smoothing_weight * config.smoothing_s**4 * (acc.T @ acc),
                           config.slack_weight * sp.eye(planned)], format="csr")
    q = np.concatenate([-ref[:, :2].reshape(-1), np.full(planned, config.slack_weight * config.margin_m)])
    blocks: list[sp.spmatrix] = [sp.csr_matrix((np.ones(2), ([0, 1], [0, 1])), shape=(2, nx))]
    lower: list[NDArray[np.float64]] = [ref[0, :2]]
    upper: list[NDArray[np.float64]] = [ref[0, :2]]
    if rows:
        cop = sp.csr_matrix((np.concatenate(vals), (np.concatenate(r_idx), np.concatenate(c_idx))), shape=(rows, 2 * n))
        slack = sp.csr_matrix((np.ones(rows), (np.arange(rows), np.concatenate(slack_of))), shape=(rows, planned))
        blocks.append(sp.hstack([cop, slack]))
        lower.append(np.concatenate(cop_low))
        upper.append(np.full(rows, np.inf))
        blocks.append(sp.hstack([sp.csr_matrix((planned, 2 * n)), sp.eye(planned)]))
        lower.append(np.zeros(planned))
        upper.append(np.full(planned, np.inf))
    inner_touch = np.asarray(touching[1:-1], dtype=bool)
    bound = np.repeat(np.where(inner_touch, config.friction * (GRAVITY + zdd[1:-1]), 0.0), 2)
    blocks.append(sp.hstack([acc, sp.csr_matrix((acc.shape[0], planned))]))  # friction; c̈_xy = 0 in flight
    lower.append(-bound)
    upper.append(bound)
    x = _solve(p_mat, q, sp.vstack(blocks), np.concatenate(lower), np.concatenate(upper), config)
    if x is None:
        return None
    worst = float(x[2 * n :].max(initial=0.0))
    if worst > config.margin_m:
        log.debug("centroidal plan: centre of pressure up to %.3f m outside the support", worst - config.margin_m)
    x = x[: 2 * n]
    return np.column_stack([x.reshape(n, 2), z])
