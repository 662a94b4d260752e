"""Settings of the whole-clip refinement: one frozen, validated group per concern, nested in
``RefineConfig``.

Every threshold that changes the refinement's result lives here, with its default; each group is
a frozen dataclass of scalars, strings and tuples (a TOML table each). Validation errors name the
field by its full path (``RefineConfig.cost.w_jerk``) and what was expected.
"""

from __future__ import annotations

import math
from collections.abc import Mapping
from dataclasses import dataclass, field, fields, is_dataclass, replace
from typing import Any, Literal

from wbr.config import require, require_bounds
from wbr.errors import SolverError

#: Methods accepted by ``refine(..., method=...)``.
METHODS = ("sqp", "nlp", "none")
#: The refinement ``wbr solve`` and ``solve_clip`` apply unless told otherwise.
DEFAULT_METHOD = "sqp"


def _check(ok: bool, path: str, expected: str, found: object) -> None:
    require(ok, f"RefineConfig.{path}", expected, found, SolverError)


def _non_negative(group: object, path: str, *names: str) -> None:
    require_bounds(group, f"RefineConfig.{path}", names, allow_zero=True, error=SolverError)


def _positive(group: object, path: str, *names: str) -> None:
    require_bounds(group, f"RefineConfig.{path}", names, allow_zero=False, error=SolverError)


@dataclass(frozen=True)
class CostConfig:
    """The refinement cost, per frame and averaged over the frames of a window:

    ``w_track Σ_k w_k |x_k(q) − y_k|²``  (keypoints x against targets y, metres)
    ``+ w_prox (|θ − θ⁰|² + |p − p⁰|² + ½|R − R⁰|²_F)``  (stay near the per-frame solution)
    ``+ w_acc |D²g|² f⁴ + w_jerk |D³g|² f⁶``  (finite-difference smoothness, f = ``smoothing_fps``)

    where ``g`` stacks the joint angles θ (rad), the base position p (m) and the base rotation
    matrix entries R/√2 (so that ``|ΔR|²/2 ≈ |Δangle|²``), and ``D^k`` is the k-th forward
    difference over frames. The keypoint weights ``w_k`` are the targets' weights normalised to a
    mean of 1.

    The smoothness term weighs the per-frame differences ``D^k g`` as the acceleration and jerk of
    a clip at ``smoothing_fps`` would be weighed, whatever the clip's own rate: the smoothing is a
    filter whose cutoff is a fixed fraction of the frame rate, the QP's cost matrix is the same at
    every rate, and its effect on jerk and tracking hardly depends on the rate. A physical weight
    (``smoothing_fps=None``) weighs frame-to-frame jitter (fps/30)⁶ times more at high rates: the
    jerk term then dominates the Hessian (OSQP needs ten times the iterations) and smooths away
    real motion.

    Attributes:
        w_track: keypoint tracking weight (per m²).
        w_prox: proximity to the per-frame solution (per rad² or m²).
        w_acc: acceleration penalty (per (rad/s²)² at ``smoothing_fps``).
        w_jerk: jerk penalty (per (rad/s³)² at ``smoothing_fps``).
        base_smoothing: factor on ``w_acc`` and ``w_jerk`` for the floating base's coordinates
            (position and rotation; the jerk metric reads the joints only).
        liftoff_smoothing: factor on ``w_acc`` and ``w_jerk`` for the differences spanning a
            lift-off step (a foot on the ground at t − 1, none at t): where the per-frame base
            stalled over the stance foot (static balance) while the targets ran on, the refined
            body would otherwise lag the targets through the whole flight phase.
        smoothing_fps: the frame rate at which ``w_acc`` and ``w_jerk`` are physical weights (see
            above); None: the clip's own rate (a physical weight at every rate).
    """

    w_track: float = 1.0
    w_prox: float = 1.0
    w_acc: float = 0.0
    w_jerk: float = 2e-9
    base_smoothing: float = 1.0
    liftoff_smoothing: float = 0.1
    smoothing_fps: float | None = 30.0

    def __post_init__(self) -> None:
        _non_negative(self, "cost", "w_track", "w_prox", "w_acc", "w_jerk", "base_smoothing", "liftoff_smoothing")
        if self.smoothing_fps is not None:
            _positive(self, "cost", "smoothing_fps")


@dataclass(frozen=True)
class LimitsConfig:
    """Joint position, velocity and acceleration limits of the refinement.

    Attributes:
        limit_margin: fraction of the velocity and acceleration limits the refinement may use
            (a little below 1 so that solver tolerances never cross the true limits).
        position_margin_rad: inward margin on the joint position limits (rad).
        acc_no_worse: where the per-frame solution already exceeds the acceleration limit, the
            limit of that frame and joint is raised to the per-frame value (the refinement
            never accelerates harder than it); frames where the result still exceeds the
            configured limit are reported as ``acceleration_limit`` relaxations.
        acc_raise_factor, acc_raise_rad_s2: a raised acceleration limit is the value it is raised
            to times ``acc_raise_factor`` plus ``acc_raise_rad_s2`` (rad/s²), so that the solver's
            tolerance never leaves the raised row violated.
    """

    limit_margin: float = 0.995
    position_margin_rad: float = 1e-5
    acc_no_worse: bool = True
    acc_raise_factor: float = 1.001
    acc_raise_rad_s2: float = 1e-6

    def __post_init__(self) -> None:
        _check(0.0 < self.limit_margin <= 1.0, "limits.limit_margin", "a value in (0, 1]", self.limit_margin)
        _non_negative(self, "limits", "position_margin_rad", "acc_raise_rad_s2")
        _check(self.acc_raise_factor >= 1.0, "limits.acc_raise_factor", "a value >= 1", self.acc_raise_factor)


@dataclass(frozen=True)
class GroundConfig:
    """The ground rows (``wbr.refine.terms.ground``).

    Attributes:
        margin_m: sole corners and keypoints are kept at least this high above z = 0 (m).
        check_height_m: a point is given a ground row in a window when it comes closer than this
            to its floor at that frame (m); higher points cannot reach it within one trust-region
            step.
        hand_slack_m: the hand box corners may sit this much lower than the per-frame solution had
            them where that is below ``margin_m`` (m; the box is larger than the hulls in it).
    """

    margin_m: float = 0.0
    check_height_m: float = 0.15
    hand_slack_m: float = 1e-4

    def __post_init__(self) -> None:
        _positive(self, "ground", "check_height_m")
        _non_negative(self, "ground", "hand_slack_m")
        _check(math.isfinite(self.margin_m), "ground.margin_m", "a finite value", self.margin_m)


@dataclass(frozen=True)
class ContactsConfig:
    """Feet held at their poses (``wbr.refine.terms.contacts``) and swing feet kept up.

    Attributes:
        pose: "per_frame": a foot in contact is held where the per-frame solution had it on each
            frame (whose solver freezes it flat on the ground from the first frame of a contact,
            except where it reported relaxing the contact), so the start is feasible and the feet
            slip exactly as little as per-frame; "run_start": at its pose at the start of the
            contact run (``flat``), which also removes per-frame drift but can conflict with the
            limits the per-frame solution met.
        flat: with ``pose="run_start"``, the run's pose has roll and pitch removed and the sole
            centre on z = 0 (otherwise: exactly that pose).
        hold_touching: on every frame where the per-frame solution's foot touches the ground by
            the metrics' rule (lowest collision point below ``touch_height_m``) without being in
            a labelled contact, and on the frames next to it, the foot keeps the per-frame
            solution's pose (6 equalities, like a contact): foot slip, measured on touching
            frames from the neighbouring poses, stays what the per-frame solver made it.
        touch_height_m: the touching height of ``hold_touching`` (m; the metrics' 1 cm).
        swing_clearance_m: elsewhere off contact, a foot's sole corners stay at least as high as
            the per-frame solution had them, up to this height (m), so that smoothing never
            brings a swing foot down to touching.
    """

    pose: Literal["per_frame", "run_start"] = "per_frame"
    flat: bool = True
    hold_touching: bool = True
    touch_height_m: float = 0.01
    swing_clearance_m: float = 0.02

    def __post_init__(self) -> None:
        _check(self.pose in ("per_frame", "run_start"), "contacts.pose", "per_frame or run_start", self.pose)
        _non_negative(self, "contacts", "touch_height_m", "swing_clearance_m")


@dataclass(frozen=True)
class BalanceConfig:
    """The balance rows (``wbr.refine.terms.balance``).

    Attributes:
        enabled: while a foot is in contact, keep the centre of mass's ground projection inside
            the support polygon wherever the per-frame solution had it there, and no further out
            where it did not (linearised, hard).
        free_outside: frames where the per-frame solution's CoM is already outside the support
            polygon get no balance rows (the metric counts frames outside; see
            ``support_halfplanes``); False: no further out than per-frame there.
        margin_m: the support polygon's edges are moved in by this much (but never past the
            per-frame solution's CoM) (m).
        com_box_m: instead of the support polygon, keep the CoM's ground projection within this
            distance (m, per axis) of the per-frame solution's at every frame (the zmp balance
            mode, whose per-frame CoM follows a plan with its ZMP over the support: a CoM free to
            wander by millimetres moves the ZMP, its second derivative, by decimetres). None: the
            support polygon.
        box_free_start: with ``com_box_m``, the first frame's CoM is not boxed (it has no
            acceleration, and the dynamics check starts at the third frame): a first frame the
            per-frame solver left penetrating (a hand against the torso at the clip's start) can
            be repaired without moving the rest of the body to hold the CoM.
    """

    enabled: bool = True
    free_outside: bool = True
    margin_m: float = 1e-3
    com_box_m: float | None = None
    box_free_start: bool = False

    def __post_init__(self) -> None:
        _non_negative(self, "balance", "margin_m")
        if self.com_box_m is not None:
            _non_negative(self, "balance", "com_box_m")


@dataclass(frozen=True)
class SelfCollisionConfig:
    """The self-collision rows (``wbr.refine.terms.self_collision``, ``repairs``).

    Attributes:
        enabled: keep the capsules of the problem file's collision group pairs (fitted around the
            collision hulls) at least ``margin_m`` apart, or no closer than in the per-frame
            solution where that was closer (linearised, hard; which pairs: ``capsule_rows``), and
            repair convex-hull penetrations (``RepairsConfig``); sqp only: the nlp method leaves
            it out, its segment distances are not smooth.
        capsule_rows: which capsule rows the SQP carries: "all" pairs, the pairs the per-frame
            solution kept at least the margin apart ("separated"), or "none"; the repair pass's
            convex-hull rows cover the rest, where the metrics' geometry finds a penetration.
            Overlapping capsules (mostly neighbouring links) are thousands of rows sitting
            exactly at their bound, which slow OSQP several times.
        hull_reach_m: every (frame, pair of convex hulls the metrics check) closer than this in
            the per-frame solution gets a hull-distance row from the start (at least 0.5 mm
            apart, or no closer than per-frame), as the repair pass would add; 0: none. Some
            links' capsules are far fatter than their hulls, so the capsule rows leave those
            pairs unguarded.
        capsule_reach_m: capsule pairs further apart than this in the per-frame solution get no
            rows (m): they cannot come near within the trust region's steps.
        slack_m: capsule rows allow this much less than the least distance (m): contact and ground
            corrections may bring fixed-together bodies (the two planted feet's capsules) a hair
            closer, and the capsules contain the hulls with room to spare.
    """

    enabled: bool = True
    capsule_rows: Literal["all", "separated", "none"] = "separated"
    hull_reach_m: float = 0.05
    capsule_reach_m: float = 0.3
    slack_m: float = 1e-3

    def __post_init__(self) -> None:
        _check(self.capsule_rows in ("all", "separated", "none"), "self_collision.capsule_rows",
               "all, separated or none", self.capsule_rows)
        _non_negative(self, "self_collision", "hull_reach_m", "slack_m")
        _positive(self, "self_collision", "capsule_reach_m")


@dataclass(frozen=True)
class RepairsConfig:
    """The check of the result with the metrics' geometry, the local re-solves and the fallback
    (``wbr.refine.repair``, ``wbr.refine.refine``).

    Attributes:
        rounds: after the refinement, the result is checked with the metrics' geometry (convex
            hulls, true CoM) and re-solved at most this many times where it is worse than the
            per-frame solution.
        ground: the repair pass also checks the ground as the metrics do (the lowest point of
            every collision shape) and re-solves frames where a shape is deeper than ``depth_m``
            under the ground and lower than in the per-frame solution, with rows on those shapes
            (sqp only); the refinement's own ground rows cover only the keypoints, the sole
            corners and a box around each hand.
        fallback: frames the repair pass could not make as good as per-frame (self-collision,
            balance), and frames where a contact foot is more than ``contact_slip_m`` or
            ``contact_turn_rad`` off its pose, fall back to the per-frame solution over a span
            around them whose seams stay within the velocity limits (reported as ``refinement``
            relaxations); False: they are kept and reported (``self_collision`` / ``balance``).
        depth_m: hull penetrations deeper than this (and than per-frame's) are repaired (m); also
            the ground depth of ``ground``.
        balance_step_m: support edges move in by this much more at each balance repair (m).
        max_iterations: SQP iterations per window of a re-solve (it starts from a converged
            solution).
        ground_spread_hz: ground repair rows go on the offending frames and on the frames within
            1 / ``ground_spread_hz`` s around them (at least ``ground_spread_min_frames``): a body
            pushed up at one frame sinks at the next ones otherwise.
        ground_spread_min_frames: see ``ground_spread_hz``.
        contact_slip_m, contact_turn_rad: a held foot further than this from its pose (m, rad)
            counts as broken (``fallback``).
        local_pad_frames: frames solved again either side of a group of frames a repair re-solves.
        local_window_frames: longest window of a re-solve (frames, pads included) when
            ``WindowsConfig.frames`` is shorter: a group cut into short pieces, each held fixed at
            both ends, can leave a piece with no feasible QP.
        fallback_pad_frames: frames either side of a group of unresolved frames that also fall
            back to per-frame (at least).
        fallback_search_frames: furthest (frames) a fallback seam is looked for beyond the pad.
        blend_frames: lengths (frames) tried for a blended seam, shortest first.
    """

    rounds: int = 2
    ground: bool = True
    fallback: bool = True
    depth_m: float = 1e-3
    balance_step_m: float = 2e-3
    max_iterations: int = 4
    ground_spread_hz: float = 15.0
    ground_spread_min_frames: int = 2
    contact_slip_m: float = 2e-3
    contact_turn_rad: float = 2e-2
    local_pad_frames: int = 20
    local_window_frames: int = 160
    fallback_pad_frames: int = 3
    fallback_search_frames: int = 15
    blend_frames: tuple[int, ...] = (4, 8, 15, 30)

    def __post_init__(self) -> None:
        _non_negative(self, "repairs", "rounds", "depth_m", "balance_step_m", "ground_spread_min_frames",
                      "contact_slip_m", "contact_turn_rad", "fallback_pad_frames", "fallback_search_frames")
        _positive(self, "repairs", "max_iterations", "ground_spread_hz", "local_pad_frames", "local_window_frames")
        _check(isinstance(self.blend_frames, tuple) and all(isinstance(n, int) and n > 0 for n in self.blend_frames)
               and list(self.blend_frames) == sorted(self.blend_frames), "repairs.blend_frames",
               "a tuple of increasing frame counts > 0", self.blend_frames)


@dataclass(frozen=True)
class SqpConfig:
    """The SQP of one window (``wbr.refine.sqp``).

    Attributes:
        trust_radius: initial trust-region half-width on each increment (rad or m).
        max_trust_radius: upper bound of the trust-region half-width (rad or m).
        chord_step: after an accepted step no longer than this (rad or m) from a fresh
            linearisation, the next QP keeps that linearisation's matrices with the values at the
            new iterate (a simplified-Newton step, ``wbr.refine.assemble.chord_qp``): OSQP solves
            it with the factorisation it already has (a setup is most of a QP's cost), and the new
            iterate needs no Jacobians. 0: never.
        chord_check_termination: OSQP checks its termination every this many iterations on a
            chord QP (the other QPs: every 5): a chord QP starts close to its solution, and
            checked every 5 iterations it stops with its equality rows still about ``QpConfig.eps``
            off, which costs further chord steps. 0: every 5.
        max_chords: chord steps at most on one linearisation; then a fresh one.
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
    """

    trust_radius: float = 0.3
    max_trust_radius: float = 1.0
    chord_step: float = 0.05
    chord_check_termination: int = 10
    max_chords: int = 3
    max_iterations: int = 8
    tolerance: float = 1e-3
    step_tolerance: float = 5e-3
    feasibility_tolerance: float = 1e-4
    merit_penalty: float = 100.0
    filter_violation: float = 2e-3

    def __post_init__(self) -> None:
        _positive(self, "sqp", "trust_radius", "max_iterations")
        _check(self.max_trust_radius >= self.trust_radius, "sqp.max_trust_radius",
               f"a value >= trust_radius ({self.trust_radius})", self.max_trust_radius)
        _non_negative(self, "sqp", "chord_step", "chord_check_termination", "max_chords", "tolerance",
                      "step_tolerance", "feasibility_tolerance", "merit_penalty", "filter_violation")


@dataclass(frozen=True)
class QpConfig:
    """OSQP on the window QPs (``RefineQP.solve_hinted``).

    Attributes:
        eps: absolute tolerance given to OSQP (m, rad, or for the velocity and acceleration rows,
            which are divided by their bound, a fraction of the limit).
        eps_rel: relative tolerance given to OSQP (None: ``eps``); it lets the velocity and
            acceleration rows (of size ~1) close to a fraction of their limit inside
            ``LimitsConfig.limit_margin``, while the contact, ground and collision rows (of size
            ~1e-2 m) still close to ~1e-5 m.
        polish: let OSQP polish its solution (an extra KKT solve on the guessed active set;
            on these QPs it mostly fails and costs a factorisation).
        check_dualgap: also wait for the duality gap to close below the tolerances before
            stopping (osqp >= 1.0 does by default; osqp 0.x stopped on the primal and dual
            residuals alone, as here). On these QPs the gap closes last: with the check OSQP
            runs a third more iterations, and at 120 fps QPs whose residuals are within the
            tolerances run on to ``max_iter`` and count as having no solution (CMU 16_21's
            refinement: 168 s with it, 39 s without). Ignored with osqp 0.x.
        max_iter: OSQP's iteration limit per QP; a QP that reaches it counts as having no
            solution (the trust region grows, then the window stops). The QPs that reach it are
            the infeasible ones (ADMM's step size at its cap).
        max_rounds: solves at most per QP while rows left out of it are found violated.
        activation: joint-limit and trust-region bounds closer than this to the current iterate
            (rad or m) enter the first QP of an iteration; the others are added only if violated.
        activation_limits: the same for the velocity and acceleration rows, as a fraction of
            each row's bound: a row enters the first QP when the current iterate uses more than
            ``1 − activation_limits`` of its limit (a fixed band in rad per frame would take in
            every acceleration row at high frame rates).
        activation_geometric: the same band for the ground, balance and self-collision rows (m):
            most capsule pairs sit exactly 1 mm inside their bound, and OSQP converges several
            times slower with them all in the first QP; with a narrow band the first QP leaves
            rows out that its solution then violates (an OSQP setup each).
    """

    eps: float = 1e-4
    eps_rel: float | None = 1e-3
    polish: bool = False
    check_dualgap: bool = False
    max_iter: int = 6000
    max_rounds: int = 8
    activation: float = 0.03
    activation_limits: float = 0.5
    activation_geometric: float = 0.01

    def __post_init__(self) -> None:
        _positive(self, "qp", "eps", "max_iter", "max_rounds")
        if self.eps_rel is not None:
            _positive(self, "qp", "eps_rel")
        _non_negative(self, "qp", "activation", "activation_limits", "activation_geometric")


@dataclass(frozen=True)
class WindowsConfig:
    """How a clip is cut into windows (``wbr.refine.windows``).

    Attributes:
        frames: frames per window; longer clips are solved in overlapping windows. Short windows
            are faster (OSQP's factorisation and iteration count grow faster than the window);
            below ~40 frames windows start to have no feasible QP (fixed history and contact
            equalities over too few free frames).
        overlap_frames: frames shared by consecutive windows (the later window re-solves them).
        history_frames: frames of fixed history at the start of each window after the first (the
            jerk spans 4 frames: 3 fixed frames keep it continuous across the seam).
    """

    frames: int = 60
    overlap_frames: int = 12
    history_frames: int = 3

    def __post_init__(self) -> None:
        _check(isinstance(self.frames, int) and self.frames >= 8, "windows.frames", "an integer >= 8", self.frames)
        _check(isinstance(self.overlap_frames, int) and 4 <= self.overlap_frames < self.frames // 2,
               "windows.overlap_frames", "an integer in [4, frames/2)", self.overlap_frames)
        _check(isinstance(self.history_frames, int) and 1 <= self.history_frames < self.overlap_frames,
               "windows.history_frames", "an integer in [1, overlap_frames)", self.history_frames)


@dataclass(frozen=True)
class NlpConfig:
    """IPOPT on the window NLPs (``wbr.refine.nlp``).

    Attributes:
        tol: IPOPT's convergence tolerance.
        max_iter: IPOPT's iteration limit.
    """

    tol: float = 1e-8
    max_iter: int = 500

    def __post_init__(self) -> None:
        _positive(self, "nlp", "tol", "max_iter")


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
        _non_negative(self, "terms.clearance", "clearance_m", "edge_s")


@dataclass(frozen=True)
class TorqueConfig:
    """The joint-torque term (``wbr.refine.terms.torque``; on when ``TermsConfig.extra`` names
    ``"joint_torque"``): the torques inverse dynamics needs at the joints that carry no foot (arms,
    torso, head) within their URDF effort limits.

    Attributes:
        margin: the rows keep ``|τ_j| ≤ (1 − margin) effort_j``.
        active_ratio: a (frame, joint) gets rows only where ``|τ_j| / effort_j`` is at least this at
            the linearisation's iterate: each row is dense over three frames' increments, and a
            joint far from its limit cannot reach it in one trust-region step.
        slack_scale: the SQP's merit counts a torque one effort limit over as this much constraint
            violation (m or rad): commensurate with the contact and ground errors the merit weighs,
            not a thousand times them.
    """

    margin: float = 0.05
    active_ratio: float = 0.7
    slack_scale: float = 0.01

    def __post_init__(self) -> None:
        _check(0.0 <= self.margin < 1.0, "terms.torque.margin", "a number in [0, 1)", self.margin)
        _non_negative(self, "terms.torque", "active_ratio")
        _positive(self, "terms.torque", "slack_scale")


@dataclass(frozen=True)
class TermsConfig:
    """Which terms the window QP stacks beyond the default ones, and their parameters.

    Attributes:
        extra: names of further terms (``wbr.refine.terms.TERMS``), stacked after the default
            ones in this order (sqp only: the nlp method writes the default families itself).
        clearance: parameters of the ``"swing_clearance"`` term.
        torque: parameters of the ``"joint_torque"`` term.
    """

    extra: tuple[str, ...] = ()
    clearance: ClearanceConfig = field(default_factory=ClearanceConfig)
    torque: TorqueConfig = field(default_factory=TorqueConfig)

    def __post_init__(self) -> None:
        _check(isinstance(self.extra, tuple) and all(isinstance(n, str) and n for n in self.extra),
               "terms.extra", "a tuple of term names", self.extra)


@dataclass(frozen=True)
class RefineConfig:
    """Every setting of the whole-clip refinement, one group per concern.

    Attributes:
        cost: the cost's weights (``CostConfig``).
        limits: joint position, velocity and acceleration limits.
        ground: the ground rows.
        contacts: feet held at their poses, swing feet kept up.
        balance: the balance rows.
        self_collision: the capsule and hull rows.
        repairs: the check with the metrics' geometry, local re-solves, fallback.
        sqp: the SQP of one window.
        qp: OSQP on each window QP.
        windows: the windows a clip is cut into.
        nlp: IPOPT (nlp method).
        terms: further terms of the window QP (``TermsConfig``).
    """

    cost: CostConfig = field(default_factory=CostConfig)
    limits: LimitsConfig = field(default_factory=LimitsConfig)
    ground: GroundConfig = field(default_factory=GroundConfig)
    contacts: ContactsConfig = field(default_factory=ContactsConfig)
    balance: BalanceConfig = field(default_factory=BalanceConfig)
    self_collision: SelfCollisionConfig = field(default_factory=SelfCollisionConfig)
    repairs: RepairsConfig = field(default_factory=RepairsConfig)
    sqp: SqpConfig = field(default_factory=SqpConfig)
    qp: QpConfig = field(default_factory=QpConfig)
    windows: WindowsConfig = field(default_factory=WindowsConfig)
    nlp: NlpConfig = field(default_factory=NlpConfig)
    terms: TermsConfig = field(default_factory=TermsConfig)

    def __post_init__(self) -> None:
        for name, expected in _GROUPS.items():
            value = getattr(self, name)
            _check(isinstance(value, expected), name, f"a {expected.__name__}", value)

    def with_overrides(self, overrides: Mapping[str, Any]) -> RefineConfig:
        """A copy with ``overrides`` applied: nested mappings (``{"balance": {"com_box_m": 0.01}}``)
        or dotted keys (``{"balance.com_box_m": 0.01}``); lists become tuples. Unknown keys raise
        ``SolverError`` naming them."""
        nested: dict[str, Any] = {}
        for key, value in overrides.items():
            parts = str(key).split(".")
            node = nested
            for part in parts[:-1]:
                node = node.setdefault(part, {})
                if not isinstance(node, dict):
                    raise SolverError(f"RefineConfig.{key}: {part} is both a value and a group")
            node[parts[-1]] = value
        out: RefineConfig = _replaced(self, nested, "")
        return out


def _replaced(group: Any, values: Mapping[str, Any], path: str) -> Any:
    """``group`` (a config dataclass) with ``values`` replaced, nested tables recursively."""
    names = {f.name for f in fields(group)}
    changes: dict[str, Any] = {}
    for key, value in values.items():
        where = f"{path}{key}"
        if key not in names:
            raise SolverError(f"RefineConfig.{where}: unknown setting; expected one of {sorted(names)}")
        current = getattr(group, key)
        if is_dataclass(current):
            if not isinstance(value, Mapping):
                raise SolverError(f"RefineConfig.{where}: expected a table of settings, found {value!r}")
            changes[key] = _replaced(current, value, f"{where}.")
        else:
            changes[key] = tuple(value) if isinstance(value, list) else value
    return replace(group, **changes)


#: The groups of ``RefineConfig`` and their types.
_GROUPS: dict[str, type] = {
    "cost": CostConfig, "limits": LimitsConfig, "ground": GroundConfig, "contacts": ContactsConfig,
    "balance": BalanceConfig, "self_collision": SelfCollisionConfig, "repairs": RepairsConfig,
    "sqp": SqpConfig, "qp": QpConfig, "windows": WindowsConfig, "nlp": NlpConfig, "terms": TermsConfig,
}
