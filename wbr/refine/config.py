"""Settings of the whole-clip refinement (weights, limits margins, solver tolerances, windows)."""

from __future__ import annotations

import math
from dataclasses import dataclass, field
from typing import Literal

from wbr.errors import SolverError

#: Methods accepted by ``refine(..., method=...)``.
METHODS = ("sqp", "nlp", "none")


@dataclass(frozen=True)
class ClearanceConfig:
    """The swing-foot clearance term (``wbr.refine.terms.clearance``; on when
    ``TermsConfig.extra`` names ``"swing_clearance"``).

    Attributes:
        clearance_m: lowest allowed height of a mid-swing foot's sole corners (m).
        edge_s: a frame is mid-swing when its foot is in no contact (nor held) for at least this
            long before and after it (s); frames outside the window count as its edge frames.
    """

    clearance_m: float = 0.03
    edge_s: float = 0.1

    def __post_init__(self) -> None:
        if not (math.isfinite(self.clearance_m) and self.clearance_m >= 0.0):
            raise SolverError(f"RefineConfig.terms.clearance.clearance_m: expected a finite value >= 0, "
                              f"found {self.clearance_m}")
        if not (math.isfinite(self.edge_s) and self.edge_s >= 0.0):
            raise SolverError(f"RefineConfig.terms.clearance.edge_s: expected a finite value >= 0, found {self.edge_s}")


@dataclass(frozen=True)
class TermsConfig:
    """Which terms the window QP stacks beyond the default ones, and their parameters.

    Attributes:
        extra: names of further terms (``wbr.refine.terms.TERMS``), stacked after the default
            ones in this order (sqp only: the nlp method writes the default families itself).
        clearance: parameters of the ``"swing_clearance"`` term.
    """

    extra: tuple[str, ...] = ()
    clearance: ClearanceConfig = field(default_factory=ClearanceConfig)

    def __post_init__(self) -> None:
        if not isinstance(self.extra, tuple) or not all(isinstance(n, str) and n for n in self.extra):
            raise SolverError(f"RefineConfig.terms.extra: expected a tuple of term names, found {self.extra!r}")


@dataclass(frozen=True)
class RefineConfig:
    """Weights and solver settings of the whole-clip refinement.

    The cost, per frame and averaged over the frames of a window, is

    ``w_track Σ_k w_k |x_k(q) − y_k|²``  (keypoints x against targets y, metres)
    ``+ w_prox (|θ − θ⁰|² + |p − p⁰|² + ½|R − R⁰|²_F)``  (stay near the per-frame solution)
    ``+ w_acc |D²g|² f⁴ + w_jerk |D³g|² f⁶``  (finite-difference smoothness, f = ``smoothing_fps``)

    where ``g`` stacks the joint angles θ (rad), the base position p (m) and the base rotation
    matrix entries R/√2 (so that ``|ΔR|²/2 ≈ |Δangle|²``), and ``D^k`` is the k-th forward
    difference over frames. The keypoint weights ``w_k`` are the targets' weights normalised to a
    mean of 1.

    The smoothness term weighs the per-frame differences ``D^k g`` as the acceleration and jerk of
    a clip at ``smoothing_fps`` (30 fps) would be weighed, whatever the clip's own rate: at 30 fps
    it is the physical ``w_jerk |jerk|²``; at 120 fps the same per-frame weight, i.e. a physical
    jerk weight 120⁶/30⁶ = 4096 times smaller. The smoothing then acts as a filter whose cutoff is a
    fixed fraction of the frame rate: the QP's cost matrix is the same at every rate, and its
    effect on the metrics (jerk and tracking against the per-frame solution, whose jitter is
    frame-to-frame) hardly depends on the rate (sweeps: jerk 0.12-0.44x, tracking 0.86-1.00x of
    per-frame at 30 fps; 0.06-0.31x and 0.88-1.00x on CMU clips at 120 fps). A physical weight
    (``smoothing_fps=None``) weighs jitter 4096 times more at 120 fps: the jerk term then
    dominates the Hessian by four orders of magnitude (OSQP took 1000-2600 iterations per QP
    instead of ~100) and smooths away real motion (tracking 14 % worse than per-frame on CMU
    02_01 at 120 fps, 83 % worse on G1).

    Attributes:
        w_track: keypoint tracking weight (per m²).
        w_prox: proximity to the per-frame solution (per rad² or m²).
        w_acc: acceleration penalty (per (rad/s²)² at ``smoothing_fps``).
        w_jerk: jerk penalty (per (rad/s³)² at ``smoothing_fps``).
        base_smoothing: factor on ``w_acc`` and ``w_jerk`` for the floating base's coordinates
            (position and rotation; the jerk metric reads the joints only). 0.1 was tried for the
            G1 dashes below (tracking 1.06-1.10x, joint jerk unchanged); ``liftoff_smoothing``
            does better with the base fully smoothed.
        liftoff_smoothing: factor on ``w_acc`` and ``w_jerk`` for the differences spanning a
            lift-off step (a foot on the ground at t − 1, none at t). On G1 dashes and runs the
            per-frame base stalls over the stance foot (static balance) while the targets run on,
            up to 25-37 cm behind, then jumps to them at the first flight frame; fully smoothed,
            the refined body lagged there by 14-16 cm (tracking 1.10-1.15x per-frame, joint jerk
            0.14-0.16x). At 0.1 (Bandai dashes/runs, 30 fps): tracking 1.00-1.04x, jerk
            0.23-0.28x; at 0.01 jerk reached 0.50x.
        smoothing_fps: the frame rate at which ``w_acc`` and ``w_jerk`` are physical weights (see
            above); None: the clip's own rate (a physical weight at every rate).
        limit_margin: fraction of the velocity and acceleration limits the refinement may use
            (a little below 1 so that solver tolerances never cross the true limits).
        position_margin_rad: inward margin on the joint position limits (rad).
        ground_margin_m: sole corners and keypoints are kept at least this high above z = 0 (m).
        ground_check_height_m: a point is given a ground constraint in a window when it comes
            closer than this to the ground (metres) at that frame; higher points cannot reach the
            ground within one trust-region step.
        contact_pose: "per_frame": a foot in contact is held where the per-frame solution had it
            on each frame (whose solver freezes it flat on the ground from the first frame of a
            contact, except where it reported relaxing the contact), so the start is feasible and
            the feet slip exactly as little as per-frame; "run_start": at its pose at the start
            of the contact run (``flat_contacts``), which also removes per-frame drift but can
            conflict with the limits the per-frame solution met.
        flat_contacts: with ``contact_pose="run_start"``, the run's pose has roll and pitch removed
            and the sole centre on z = 0 (otherwise: exactly that pose).
        hold_touching: on every frame where the per-frame solution's foot touches the ground by
            the metrics' rule (lowest collision point below ``touch_height_m``) without being
            in a labelled contact, and on the frames next to it, the foot keeps the per-frame
            solution's pose (6 equalities, like a contact): foot slip, measured on touching
            frames from the neighbouring poses, stays what the per-frame solver made it.
        touch_height_m: the touching height of ``hold_touching`` (m; the metrics' 1 cm).
        swing_clearance_m: elsewhere off contact, a foot's sole corners stay at least as high as
            the per-frame solution had them, up to this height (m), so that smoothing never
            brings a swing foot down to touching.
        acc_no_worse: where the per-frame solution already exceeds the acceleration limit, the
            limit of that frame and joint is raised to the per-frame value (the refinement
            never accelerates harder than it); frames where the result still exceeds the
            configured limit are reported as ``acceleration_limit`` relaxations.
        balance: while a foot is in contact, keep the centre of mass's ground projection inside
            the support polygon wherever the per-frame solution had it there, and no further out
            where it did not (linearised, hard); the per-frame solver's balance mode decides.
        balance_free_outside: frames where the per-frame solution's CoM is already outside the
            support polygon get no balance rows (the metric counts frames outside; see
            ``support_halfplanes``); False: no further out than per-frame there.
        balance_margin_m: the support polygon's edges are moved in by this much (but never past
            the per-frame solution's CoM) (m).
        com_box_m: instead of the support polygon, keep the CoM's ground projection within this
            distance (m, per axis) of the per-frame solution's, at every frame (the zmp balance
            mode, whose per-frame CoM follows a plan with its ZMP over the support: free, the
            refined CoM wandered off it by millimetres, which the ZMP's second derivative
            turns into decimetres). None: the support polygon.
        self_collision: keep the capsules of the problem file's collision group pairs (fitted
            around the collision hulls) at least ``margin_m`` apart, or no closer than in the
            per-frame solution where that was closer (linearised, hard; which pairs:
            ``capsule_rows``), and repair convex-hull penetrations (``repair_rounds``); sqp only:
            the nlp method leaves it out, its segment distances are not smooth.
        hull_reach_m: with ``self_collision`` (sqp), every (frame, pair of convex hulls the metrics
            check) closer than this in the per-frame solution gets a hull-distance row from the
            start (at least 0.5 mm apart, or no closer than per-frame), as the repair pass would
            add; 0: none. Capsules of some links are far fatter than their hulls (G1's hands), so
            the capsule rows leave those pairs unguarded.
        repair_rounds: after the refinement, the result is checked with the metrics' geometry
            (convex hulls, true CoM) and re-solved at most this many times where it is worse than
            the per-frame solution (``wbr.refine.repair``).
        fallback: frames the repair pass could not make as good as per-frame (self-collision,
            balance), and frames where a contact foot is more than 2 mm or 0.02 rad off its pose,
            fall back to the per-frame solution over a span around them whose seams stay within
            the velocity limits (reported as ``refinement`` relaxations); False: they are kept
            and reported (``self_collision`` / ``balance``).
        repair_ground: the repair pass also checks the ground as the metrics do (the lowest point
            of every collision shape) and re-solves frames where a shape is deeper than
            ``repair_depth_m`` under the ground and lower than in the per-frame solution, with
            rows on those shapes (sqp only). The refinement's own ground rows cover the keypoints,
            the sole corners and a box around each hand: on CMU floor work at 120 fps (05_06,
            49_06, 49_08) forearms, knees and the torso went 6-42 mm under the ground without.
        repair_depth_m: hull penetrations deeper than this (and than per-frame's) are repaired (m);
            also the ground depth of ``repair_ground``.
        repair_balance_m: support edges move in by this much more at each balance repair (m).
        capsule_rows: with ``self_collision``, which capsule rows the SQP carries: "all" pairs,
            the pairs the per-frame solution kept at least the margin apart ("separated"), or
            "none"; the repair pass's convex-hull rows cover the rest, where the metrics'
            geometry finds a penetration. Overlapping capsules (most of them neighbouring links)
            are thousands of rows sitting exactly at their bound, which slow OSQP several times.
        trust_radius: initial trust-region half-width on each increment (rad or m).
        max_trust_radius: upper bound of the trust-region half-width (rad or m).
        chord_step: after an accepted step no longer than this (rad or m) from a fresh
            linearisation, the next QP keeps that linearisation's matrices with the values at the
            new iterate (a simplified-Newton step, ``wbr.refine.problem.chord_qp``): OSQP solves it
            with the factorisation it already has (a setup is most of a QP's cost), and the new
            iterate needs no Jacobians. The step after a chord step is a fresh linearisation
            again. 0: never.
        chord_check_termination: OSQP checks its termination every this many iterations on a
            chord QP (the other QPs: every 5). A chord QP starts from the last solution's
            multipliers with a zero step, close to its solution: checked every 5 iterations it met
            the tolerances after 5 with its contact rows still ~1e-4 off (``osqp_eps``, the
            feasibility tolerance itself), and windows of the 10 s TALOS bench clip went on for
            up to 3 more chord steps; at 10, 14-15 SQP iterations instead of 20 (G1: 17 instead
            of 21), the 20-run sweep unchanged to 1e-4 (its OSQP iterations +0.5 %). 0: every 5.
        max_iterations: SQP iterations per window.
        tolerance: stop when the merit decreases by less than this fraction of itself.
        step_tolerance: stop when the largest increment is below this (rad or m) and the
            contact and ground constraints hold within ``feasibility_tolerance``; Gauss-Newton
            steps shrink about quadratically here, so the next one would move ~100× less.
        feasibility_tolerance: largest contact or ground error accepted at convergence (m or rad).
        merit_penalty: weight of the constraint violation (per m or rad, per frame) in the merit.
        filter_violation: a step whose merit rose is still accepted when it lowers the true cost
            by at least a tenth of the quadratic model's cost decrease and the total constraint
            violation stays below this much per frame (m or rad), or below the current one, and
            no single contact, ground, balance or collision error exceeds ten times this (a
            filter with an envelope: the next linearisation corrects the error); 0: merit
            decrease only.
        osqp_eps: absolute tolerance given to OSQP (m, rad, or for the velocity and acceleration
            rows, which are divided by their bound, a fraction of the limit).
        osqp_eps_rel: relative tolerance given to OSQP (None: ``osqp_eps``). 1e-3 lets the
            velocity and acceleration rows (of size ~1) close to 0.1-0.2 % of their limit, inside
            ``limit_margin``, and halves OSQP's iterations against 1e-4; the contact, ground and
            collision rows (of size ~1e-2 m) still close to ~1e-5 m.
        osqp_polish: let OSQP polish its solution (an extra KKT solve on the guessed active set;
            on these QPs it mostly fails and costs a factorisation).
        osqp_max_iter: OSQP's iteration limit per QP; a QP that reaches it counts as having no
            solution (the trust region grows, then the window stops). Solved QPs needed at
            most 265 iterations on the 20-run sweep and 2210 on 26 CMU runs at 120 fps; the QPs
            that reach the limit are the infeasible ones (ADMM's step size at its 1e6 cap), and
            at the former 20000 two of them (one TALOS window of CMU 05_02, the QP and its retry
            at the largest trust region) were 73 % of the sweep's OSQP iterations, 12 of that
            clip's 16 s.
        qp_activation: joint-limit and trust-region bounds closer than this to the current
            iterate (rad or m) enter the first QP of an iteration; the others are added only if
            violated.
        qp_activation_limits: the same for the velocity and acceleration rows, as a fraction of
            each row's bound: a row enters the first QP when the current iterate uses more than
            ``1 − qp_activation_limits`` of its limit. (A fixed band in rad per frame would take
            in every acceleration row at 120 fps, where the per-frame bound is 16× smaller
            than at 30 fps.)
        qp_activation_geometric: the same band for the ground, balance and self-collision rows
            (m): most capsule pairs sit exactly 1 mm inside their bound (``coll_min``), and OSQP
            converges several times slower with them all in the first QP. At 2 mm, the first QP
            of every window of the 10 s TALOS bench clip left 2-3 rows out that its solution then
            violated (a second OSQP setup each, a third of the setups); at 1 cm none, and the
            sweep's metrics moved by under 1e-4 (CPU -10 %).
        window_frames: frames per window; longer clips are solved in overlapping windows. Short
            windows are faster: OSQP's factorisation and iteration count grow faster than the
            window, and the rows a step violates (added one round at a time) are found per
            window. 60 frames (2 s at 30 fps, 0.5 s at 120 fps): 0.75x the time of 400-frame
            windows on a 10 s TALOS clip at 30 fps, 0.57x on CMU 02_01 at 120 fps, same
            result; below ~40 frames windows start to have no feasible QP (fixed history and
            contact equalities over too few free frames).
        overlap_frames: frames shared by consecutive windows (the later window re-solves them).
        ipopt_tol: IPOPT's convergence tolerance (nlp method).
        ipopt_max_iter: IPOPT's iteration limit (nlp method).
    """

    w_track: float = 1.0
    w_prox: float = 1.0
    w_acc: float = 0.0
    w_jerk: float = 2e-9
    base_smoothing: float = 1.0
    liftoff_smoothing: float = 0.1
    smoothing_fps: float | None = 30.0
    limit_margin: float = 0.995
    position_margin_rad: float = 1e-5
    ground_margin_m: float = 0.0
    ground_check_height_m: float = 0.15
    contact_pose: Literal["per_frame", "run_start"] = "per_frame"
    flat_contacts: bool = True
    hold_touching: bool = True
    touch_height_m: float = 0.01
    swing_clearance_m: float = 0.02
    acc_no_worse: bool = True
    balance: bool = True
    balance_margin_m: float = 1e-3
    balance_free_outside: bool = True
    com_box_m: float | None = None
    self_collision: bool = True
    capsule_rows: Literal["all", "separated", "none"] = "separated"
    hull_reach_m: float = 0.05
    repair_rounds: int = 2
    repair_ground: bool = True
    fallback: bool = True
    repair_depth_m: float = 1e-3
    repair_balance_m: float = 2e-3
    trust_radius: float = 0.3
    max_trust_radius: float = 1.0
    chord_step: float = 0.05
    chord_check_termination: int = 10
    max_iterations: int = 8
    tolerance: float = 1e-3
    step_tolerance: float = 5e-3
    feasibility_tolerance: float = 1e-4
    merit_penalty: float = 100.0
    filter_violation: float = 2e-3
    osqp_eps: float = 1e-4
    osqp_eps_rel: float | None = 1e-3
    osqp_polish: bool = False
    osqp_max_iter: int = 6000
    qp_activation: float = 0.03
    qp_activation_limits: float = 0.5
    qp_activation_geometric: float = 0.01
    window_frames: int = 60
    overlap_frames: int = 12
    ipopt_tol: float = 1e-8
    ipopt_max_iter: int = 500
    terms: TermsConfig = field(default_factory=TermsConfig)

    def __post_init__(self) -> None:
        for name in ("w_track", "w_prox", "w_acc", "w_jerk"):
            if getattr(self, name) < 0.0:
                raise SolverError(f"RefineConfig.{name}: expected >= 0, found {getattr(self, name)}")
        if self.smoothing_fps is not None and not self.smoothing_fps > 0.0:
            raise SolverError(f"RefineConfig.smoothing_fps: expected > 0 or None, found {self.smoothing_fps}")
        if not 0.0 < self.limit_margin <= 1.0:
            raise SolverError(f"RefineConfig.limit_margin: expected in (0, 1], found {self.limit_margin}")
        if self.contact_pose not in ("per_frame", "run_start"):
            raise SolverError(
                f"RefineConfig.contact_pose: expected per_frame or run_start, found {self.contact_pose!r}"
            )
        if self.capsule_rows not in ("all", "separated", "none"):
            raise SolverError(
                f"RefineConfig.capsule_rows: expected all, separated or none, found {self.capsule_rows!r}"
            )
        if self.window_frames < 8:
            raise SolverError(f"RefineConfig.window_frames: expected >= 8, found {self.window_frames}")
        if not 4 <= self.overlap_frames < self.window_frames // 2:
            raise SolverError(
                f"RefineConfig.overlap_frames: expected in [4, window_frames/2), found {self.overlap_frames}"
            )
        if self.trust_radius <= 0.0 or self.max_trust_radius < self.trust_radius:
            raise SolverError(
                "RefineConfig.trust_radius/max_trust_radius: expected 0 < trust_radius <= max_trust_radius, "
                f"found {self.trust_radius}, {self.max_trust_radius}"
            )
