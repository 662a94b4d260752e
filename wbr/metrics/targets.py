"""The main job's hard targets (docs/metrics.md, "The hard targets"), checked on a trajectory.

One home for the bounds: the pipeline's fallback (``wbr.pipeline``) reads them, as the sweep
scripts and tests state them. A metric that is NaN (slip where no foot ever touches) is not a miss.
"""

from __future__ import annotations

import math

from wbr.metrics import feasibility as fe
from wbr.metrics.geometry import foot_points, lowest_points, robot_geometry
from wbr.metrics.kinematics import compute_kinematics
from wbr.metrics.selfcollision import self_collision_depths
from wbr.robot.model import RobotModel
from wbr.types import RobotTrajectory

#: Metric name → largest value that meets the target (slip: strictly below).
HARD_TARGETS: dict[str, float] = {
    "joint_limit_max_rad": 1e-3,
    "velocity_max_ratio": 1.0,
    "penetration_max_m": 0.005,
    "slip_mean_m_s": 0.02,
    "slip_frac": 0.02,
    "self_collision_max_m": 0.002,
}

_STRICT = ("slip_mean_m_s", "slip_frac")


def hard_target_values(traj: RobotTrajectory, robot: RobotModel) -> dict[str, float]:
    """The metrics of ``HARD_TARGETS`` of ``traj`` (what ``wbr.metrics.evaluate`` gives for them,
    without the dynamics and fidelity metrics)."""
    geom = robot_geometry(robot)
    kin = compute_kinematics(robot, traj)
    low = lowest_points(geom, kin)
    dof = kin.qs[:, 7:]
    values: dict[str, float] = {}
    values.update(fe.joint_limit_metrics(dof, robot.lower, robot.upper))
    values.update(fe.velocity_metrics(dof, robot.velocity_limit, kin.fps))
    values.update(fe.ground_metrics(low))
    values.update(fe.slip_metrics(foot_points(geom, low), kin))
    values.update(fe.self_collision_metrics(self_collision_depths(robot, geom, kin)))
    return {k: values[k] for k in HARD_TARGETS}


def hard_target_misses(values: dict[str, float]) -> tuple[str, ...]:
    """The names of the hard targets ``values`` miss (NaN: not applicable, not a miss)."""
    out = []
    for name, bound in HARD_TARGETS.items():
        v = float(values.get(name, math.nan))
        if math.isnan(v):
            continue
        if v > bound or (name in _STRICT and v == bound):
            out.append(name)
    return tuple(out)
