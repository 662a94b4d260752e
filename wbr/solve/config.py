"""Configuration of the per-frame whole-body solver."""

from __future__ import annotations

from dataclasses import dataclass

BALANCE_MODES = ("static", "zmp", "off")


@dataclass(frozen=True)
class SolverConfig:
    """Per-frame solver options.

    Attributes:
        balance: "static" (CoM over the support polygon), "zmp" (the CoM near a whole-clip plan
            whose zero-moment point stays over the planned support, ``wbr.solve.com_plan``) or "off".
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
        swing_floor: a swing foot, once lifted, keeps its lowest point 1.5 cm above the ground
            until its next contact (hard, part of the ground constraint): a foot skimming the
            floor would slide on it.
        damping: weight of a regulariser on each QP step (||dq||^2, placo's regularization task),
            which keeps directions no task constrains from chattering between solutions.
    """

    balance: str = "static"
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

    def __post_init__(self) -> None:
        if self.balance not in BALANCE_MODES:
            raise ValueError(f"balance must be one of {BALANCE_MODES}, found {self.balance!r}")
