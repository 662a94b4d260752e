"""Configuration of the per-frame whole-body solver: one frozen, validated dataclass per concern.

Every threshold that changes the solver's behaviour has one named field here (robot-dependent
ones live in the robot's problem TOML instead, ``wbr.robot.problem``). ``wbr.config`` writes
these dataclasses to TOML and reads them back.
"""

from __future__ import annotations

from dataclasses import dataclass, field
from typing import TYPE_CHECKING

from wbr.config import numeric_fields, require, require_bounds

if TYPE_CHECKING:
    from _typeshed import DataclassInstance

BALANCE_MODES = ("static", "zmp", "centroidal", "off")
#: The modes whose per-frame CoM follows a whole-clip plan (``wbr.solve.com_plan``); ``centroidal``
#: then plans again on the support the per-frame solution has, for the refinement (``wbr.centroidal``).
PLANNED_BALANCE = ("zmp", "centroidal")
#: The balance mode ``wbr solve``, ``solve_clip`` and ``SolverConfig`` use unless told otherwise.
DEFAULT_BALANCE = "centroidal"


def _check_positive(obj: DataclassInstance, *, allow_zero: tuple[str, ...] = ()) -> None:
    """Every numeric field of the dataclass ``obj`` is > 0 (>= 0 for the names in ``allow_zero``)."""
    for name in numeric_fields(obj):
        require_bounds(obj, type(obj).__name__, (name,), allow_zero=name in allow_zero, finite=False)


@dataclass(frozen=True)
class FeetConfig:
    """The foot-contact state machine (``wbr.solve.constraints.feet``).

    Attributes:
        lock_s: how long (s) the soft horizontal pull holds a swing foot over its last contact
            after lift-off, and pulls it over its landing point before touch-down.
        lock_weight: weight of those pulls, and of the soft vertical pulls (descent, band exit).
        freeze_height_m: a starting contact is frozen once the foot's lowest point is this low
            (m); until then it is pending.
        descent_m_s: speed (m/s) at which a pending foot is pulled down over its landing point.
        snap_height_m: with no other foot planted, a pending foot this close (m) to the ground
            is planted at once (the floating base must not jump).
        settle_m_s / settle_rad_s / settle_xy_m_s: speeds at which a frozen foot settles onto its
            flat pose: vertically, in rotation, and horizontally (slid clear of the other foot).
            Vertically 2 m/s: a foot frozen up to 5 cm above the ground (``snap_height_m``) is down
            within a frame at 30 fps; at 0.3 m/s it took four or five, most of a run's stance,
            on which it carried nothing (docs/benchmarks.md, the settling speed).
        swing_floor_m: height (m) the lowest point of a lifted swing foot keeps above the ground
            (the raised floor plane of the collision model).
        low_band_m: the low band reaches this far (m) above the swing floor: below it a foot's
            horizontal position and orientation are held hard while it lifts or lands.
        band_exit_m: a foot held in the band is pulled (soft) to this far (m) above the band.
        band_hysteresis_m: a foot already held stays held until this far (m) above the band.
        band_aloft_frames: frames a foot held in the band may begin off the ground before the
            hold lets it go.
        replant_height_m: a planted foot is re-planted where it is (a relaxation stage) only if
            its lowest point is this close (m) to the ground.
        early_pause_s: longest (s) a settling foot may be paused, per contact, before any other
            relaxation is tried.
        early_pause_gap_m: ... and only when its footprint is within this (m) of the other
            planted foot's.
        feet_gap_slack_m: two planted feet are kept the collision margin plus this (m) apart.
        relaxed_weight: weight of a relaxed planted contact (position; orientation is this times
            the problem's foot orientation weight).
        band_relaxed_scale: a relaxed low-band hold is soft with ``band_relaxed_scale * lock_weight``.
    """

    lock_s: float = 0.1
    lock_weight: float = 1000.0
    freeze_height_m: float = 0.015
    descent_m_s: float = 1.0
    snap_height_m: float = 0.05
    settle_m_s: float = 2.0
    settle_rad_s: float = 3.0
    settle_xy_m_s: float = 0.08
    swing_floor_m: float = 0.015
    low_band_m: float = 0.01
    band_exit_m: float = 0.01
    band_hysteresis_m: float = 0.005
    band_aloft_frames: int = 2
    replant_height_m: float = 0.003
    early_pause_s: float = 0.1
    early_pause_gap_m: float = 0.03
    feet_gap_slack_m: float = 2e-3
    relaxed_weight: float = 1e5
    band_relaxed_scale: float = 10.0

    def __post_init__(self) -> None:
        _check_positive(self, allow_zero=("band_hysteresis_m", "feet_gap_slack_m", "replant_height_m", "band_aloft_frames"))
        require(isinstance(self.band_aloft_frames, int), "FeetConfig.band_aloft_frames", "an integer", self.band_aloft_frames)


@dataclass(frozen=True)
class SubstepConfig:
    """How a frame's step is split, corrected and redone (``wbr.solve.substeps``).

    Attributes:
        first_pass: share of a frame's velocity budget given to the main QP step; the rest is
            for the correction passes.
        crossing_scales: shares of the budget tried, in turn, when the finest sub-steps still
            let two bodies cross.
        redo_residual_m: a held foot further than this (m) from its pose after a frame's step
            redoes the frame finer (the correction passes take back less).
        correct_residual_m: a held foot this close (m) to its pose needs no correction pass.
        correct_passes: most correction passes per frame.
    """

    first_pass: float = 0.85
    crossing_scales: tuple[float, ...] = (0.5, 0.25)
    redo_residual_m: float = 3e-3
    correct_residual_m: float = 5e-4
    correct_passes: int = 2

    def __post_init__(self) -> None:
        _check_positive(self)
        require(self.first_pass < 1.0, "SubstepConfig.first_pass", "< 1", self.first_pass)
        require(
            all(0.0 < s <= 1.0 for s in self.crossing_scales), "SubstepConfig.crossing_scales", "shares in (0, 1]", self.crossing_scales
        )


@dataclass(frozen=True)
class FirstFrameConfig:
    """Convergence onto the first frame from the nominal pose.

    Attributes:
        plateau_iterations / plateau_m: the convergence stops once the keypoints' mean distance
            to their targets has come less than ``plateau_m`` (m) closer over the last
            ``plateau_iterations`` iterations.
    """

    plateau_iterations: int = 4
    plateau_m: float = 2e-4

    def __post_init__(self) -> None:
        _check_positive(self)


@dataclass(frozen=True)
class RelaxConfig:
    """Weights a hard constraint takes when relaxed, and the balance re-plan threshold.

    Attributes:
        self_collision_weight: weight of the relaxed (soft) self-collision constraint.
        balance_weight: weight of the relaxed (soft) CoM polygon.
        replan_m: in the zmp mode, a frame whose CoM ended further than this (m) from the plan
            re-plans the next seconds from where the robot is.
        penetration_slack_m: a body more than the collision margin less this (m) below a plane
            counts as crossing (the step check).
    """

    self_collision_weight: float = 1e6
    balance_weight: float = 1e3
    replan_m: float = 2e-3
    penetration_slack_m: float = 1e-3

    def __post_init__(self) -> None:
        _check_positive(self, allow_zero=("penetration_slack_m",))


@dataclass(frozen=True)
class SolverConfig:
    """Per-frame solver options.

    Attributes:
        balance: "static" (CoM over the support polygon), "zmp" (the CoM near a whole-clip plan
            whose zero-moment point stays over the planned support, ``wbr.solve.com_plan``),
            "centroidal" (per frame as zmp; the refinement then keeps the CoM on a centroidal plan
            made on the support the per-frame solution has: ``wbr.centroidal``) or "off".
        self_collision: enforce self-collision avoidance (capsules fitted around the hulls).
        ground: keep every collision body above the ground (z = 0).
        velocity_limits: enforce URDF joint velocity limits at the clip's frame rate.
        balance_margin_m: margin of the CoM (or ZMP) inside the support polygon (metres).
        ground_margin_m: clearance the ground constraint keeps (metres).
        initial_iterations: most QP iterations to converge onto the first frame from the nominal pose.
        converged_step: the first frame has converged when an iteration moves no coordinate more
            than this (rad or m).
        zmp_box_m: in the zmp mode, the CoM keeps within this distance (m, per axis) of the plan
            (the ZMP amplifies the CoM's frame-to-frame wander by h/g·fps², 80 at 30 fps).
        max_step_rad: largest joint step of one QP before the frame is split into sub-steps (rad).
        max_substeps: most sub-steps per frame.
        max_substeps_crossing: most sub-steps of a frame redone because two bodies still crossed
            in ``max_substeps`` (hands swinging past each other: the distances' linearisation
            is only good for short steps), or a held foot still drifted further than the
            correction passes take back.
        max_travel_m: largest keypoint travel of one sub-step before the frame is split (m).
        swing_floor: a swing foot, once lifted, keeps its lowest point ``feet.swing_floor_m``
            above the ground until its next contact (hard, part of the ground constraint): a
            foot skimming the floor would slide on it.
        damping: weight of a regulariser on each QP step (||dq||^2, placo's regularization task),
            which keeps directions no task constrains from chattering between solutions.
        velocity_safety: share of the URDF velocity limits the solver uses, so that finite
            differences of the result stay under them.
        extra_components: names of further components stacked after the default ones
            (``wbr.solve.constraints.registry``), e.g. ``("foot_clearance",)``.
        foot_clearance_m: with the "foot_clearance" component, the height (m) a swing foot's
            lowest point keeps above the ground in mid-swing.
        com_speed_margin_m_s: with the "com_speed" component, how much faster (m/s) than the
            clip's fastest pelvis target the CoM may move horizontally.
        feet, substeps, first_frame, relax: the nested options above.
    """

    balance: str = DEFAULT_BALANCE
    self_collision: bool = True
    ground: bool = True
    velocity_limits: bool = True
    balance_margin_m: float = 0.01
    ground_margin_m: float = 0.002
    initial_iterations: int = 60
    converged_step: float = 5e-3
    zmp_box_m: float = 1e-5
    max_step_rad: float = 0.25
    max_substeps: int = 4
    max_substeps_crossing: int = 8
    max_travel_m: float = 0.12
    damping: float = 1e-3
    swing_floor: bool = True
    velocity_safety: float = 0.97
    extra_components: tuple[str, ...] = ()
    foot_clearance_m: float = 0.03
    com_speed_margin_m_s: float = 0.5
    feet: FeetConfig = field(default_factory=FeetConfig)
    substeps: SubstepConfig = field(default_factory=SubstepConfig)
    first_frame: FirstFrameConfig = field(default_factory=FirstFrameConfig)
    relax: RelaxConfig = field(default_factory=RelaxConfig)

    def __post_init__(self) -> None:
        require(self.balance in BALANCE_MODES, "SolverConfig.balance", f"one of {BALANCE_MODES}", self.balance)
        _check_positive(self, allow_zero=("balance_margin_m", "ground_margin_m", "damping", "zmp_box_m",
                                          "com_speed_margin_m_s"))
        require(0.0 < self.velocity_safety <= 1.0, "SolverConfig.velocity_safety", "in (0, 1]", self.velocity_safety)
        require(
            self.max_substeps_crossing >= self.max_substeps, "SolverConfig.max_substeps_crossing", ">= max_substeps", self.max_substeps_crossing
        )
        for name, cls in (("feet", FeetConfig), ("substeps", SubstepConfig), ("first_frame", FirstFrameConfig), ("relax", RelaxConfig)):
            require(isinstance(getattr(self, name), cls), f"SolverConfig.{name}", f"a {cls.__name__}", getattr(self, name))
        require(
            isinstance(self.extra_components, tuple) and all(isinstance(n, str) for n in self.extra_components),
            "SolverConfig.extra_components", "a tuple of component names", self.extra_components,
        )
