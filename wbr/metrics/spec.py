"""The metric table: every metric's name, unit, family and which direction is better.

The definitions are those of docs/metrics.md; each module of ``wbr.metrics``
computes one family and names its results after this table, so the report, the CSV/JSON
writers and the tests all read units and directions from one place.
"""

from __future__ import annotations

from dataclasses import dataclass
from typing import Literal


@dataclass(frozen=True)
class MetricSpec:
    """One metric.

    Attributes:
        name: key in ``Metrics.values`` (snake case, unit suffix where the value has one).
        label: short human-readable row label for tables and plots.
        unit: unit of the value ("rad", "m", "m/s", "mm", "-" for fractions and ratios, ...).
        family: "feasibility" (robot alone) or "fidelity" (robot against the human).
        better: "lower" or "higher".
        description: the definition, one sentence.
    """

    name: str
    label: str
    unit: str
    family: Literal["feasibility", "fidelity"]
    better: Literal["lower", "higher"]
    description: str


#: A foot touches the ground when its lowest collision point is below this height (m).
TOUCH_HEIGHT_M = 0.01
#: A frame counts as violating the joint limits when any joint exceeds them by more than this (rad).
LIMIT_TOLERANCE_RAD = 1e-3
#: A frame counts as penetrating the ground when the deepest point is lower than this below z = 0 (m).
PENETRATION_TOLERANCE_M = 0.005
#: A frame counts as floating when the lowest robot point is higher than this above z = 0 (m).
FLOATING_HEIGHT_M = 0.03
#: A touching foot counts as slipping when its lowest material point moves faster than this (m/s).
SLIP_SPEED_M_S = 0.1
#: A frame counts as self-colliding when two geometries penetrate by more than this (m).
SELF_COLLISION_TOLERANCE_M = 0.002

METRIC_SPECS: tuple[MetricSpec, ...] = (
    MetricSpec("joint_limit_max_rad", "joint-limit violation, max", "rad", "feasibility", "lower",
               "largest amount any joint goes beyond its URDF position limits"),
    MetricSpec("joint_limit_frac", "joint-limit violation, frames", "-", "feasibility", "lower",
               "fraction of frames with any joint beyond its limits by more than 1e-3 rad"),
    MetricSpec("velocity_max_ratio", "velocity / limit, max", "-", "feasibility", "lower",
               "largest |finite-difference joint velocity| / URDF velocity limit"),
    MetricSpec("velocity_frac", "velocity over limit, steps", "-", "feasibility", "lower",
               "fraction of frame steps where any joint's velocity exceeds its limit"),
    MetricSpec("penetration_max_m", "ground penetration, max", "m", "feasibility", "lower",
               "deepest point of any collision geometry below z = 0"),
    MetricSpec("penetration_frac", "ground penetration, frames", "-", "feasibility", "lower",
               "fraction of frames deeper than 5 mm below the ground"),
    MetricSpec("floating_frac", "floating, frames", "-", "feasibility", "lower",
               "fraction of frames whose lowest robot point is more than 3 cm above the ground"),
    MetricSpec("slip_mean_m_s", "foot slip, mean speed", "m/s", "feasibility", "lower",
               "mean horizontal speed of the lowest material point of each touching foot"),
    MetricSpec("slip_frac", "foot slip, frames", "-", "feasibility", "lower",
               "fraction of touching foot-frames slipping faster than 0.1 m/s"),
    MetricSpec("self_collision_frac", "self-collision, frames", "-", "feasibility", "lower",
               "fraction of frames where two non-adjacent collision hulls penetrate by more than 2 mm"),
    MetricSpec("self_collision_max_m", "self-collision, worst depth", "m", "feasibility", "lower",
               "deepest penetration between two collision hulls of a checked pair"),
    MetricSpec("balance_frac", "CoM outside support, frames", "-", "feasibility", "lower",
               "fraction of frames with a foot in contact whose CoM projection is outside the support "
               "polygon"),
    MetricSpec("zmp_frac", "ZMP outside support, frames", "-", "feasibility", "lower",
               "fraction of frames with a foot in contact whose zero-moment point (cart-table: "
               "c - c_z/g * c'' with central differences) is outside the support polygon"),
    MetricSpec("dyn_consistent_frac", "dynamically consistent, frames", "-", "feasibility", "higher",
               "fraction of frames (strided to about 30 fps) where contact forces in the friction cone at "
               "the touching bodies produce the motion's centroidal wrench to within 0.1 body weights"),
    MetricSpec("dyn_airborne_frac", "inconsistent: airborne, frames", "-", "feasibility", "lower",
               "fraction of frames inconsistent with nothing touching the ground while the CoM is not in free fall"),
    MetricSpec("dyn_force_frac", "inconsistent: outside friction cone, frames", "-", "feasibility", "lower",
               "fraction of frames inconsistent because the force m (c'' + g) is outside the friction cone "
               "(the ground would pull, or grip harder than mu)"),
    MetricSpec("dyn_support_frac", "inconsistent: CoP outside support, frames", "-", "feasibility", "lower",
               "fraction of frames inconsistent because the CoM's acceleration alone needs a centre of pressure "
               "outside the touching points"),
    MetricSpec("dyn_momentum_frac", "inconsistent: angular momentum, frames", "-", "feasibility", "lower",
               "fraction of frames inconsistent only through the angular momentum rate about the CoM "
               "(the limbs' swing makes a moment the support cannot carry)"),
    MetricSpec("dyn_residual_median", "dynamic residual, median", "bw", "feasibility", "lower",
               "median over frames of the dynamic residual: distance of the needed wrench from the "
               "contact wrench cone, in body weights (bw = m g)"),
    MetricSpec("dyn_residual_p95", "dynamic residual, 95th pct", "bw", "feasibility", "lower",
               "95th percentile over frames of the dynamic residual (body weights)"),
    MetricSpec("root_speed_max_m_s", "floating-base speed, max", "m/s", "feasibility", "lower",
               "largest horizontal speed of the floating base, central differences at about 30 fps"),
    MetricSpec("com_acc_max_g", "CoM acceleration, max", "g", "feasibility", "lower",
               "largest CoM acceleration magnitude, central differences at about 30 fps, in g"),
    MetricSpec("torque_max_ratio", "joint torque / effort limit, max", "-", "feasibility", "lower",
               "largest |inverse-dynamics torque with the least-norm contact forces| / URDF effort limit"),
    MetricSpec("torque_over_frac", "torque over limit, frames", "-", "feasibility", "lower",
               "fraction of frames where any joint's torque exceeds its URDF effort limit"),
    MetricSpec("jerk_mean_rad_s3", "joint jerk, mean |.|", "rad/s^3", "feasibility", "lower",
               "mean absolute third finite difference of the joint angles times fps^3"),
    MetricSpec("tracking_mm", "keypoint tracking error", "mm", "fidelity", "lower",
               "mean distance between the robot's keypoints and the prior's targets"),
    MetricSpec("bone_cosine", "bone direction cosine", "-", "fidelity", "higher",
               "mean cosine between each canonical bone's direction in the human and in the robot"),
    MetricSpec("end_effector_err", "hands/feet error (leg lengths)", "leg", "fidelity", "lower",
               "mean distance of hands and feet relative to the pelvis, each body scaled by its leg length"),
    MetricSpec("contact_f1", "contact preservation F1", "-", "fidelity", "higher",
               "F1 of the robot's foot contacts (touching rule) against the human's"),
)

SPEC_BY_NAME: dict[str, MetricSpec] = {s.name: s for s in METRIC_SPECS}
METRIC_NAMES: tuple[str, ...] = tuple(s.name for s in METRIC_SPECS)
