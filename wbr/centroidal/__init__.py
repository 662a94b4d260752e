"""The centroidal plan: a whole-clip CoM path whose contact wrench the ground can produce.

``plan`` holds the QPs (CoM height, then its ground projection); ``support`` reads the support a
solved trajectory actually has (which bodies touch, their footprints, the angular momentum rate
its limbs make). ``wbr.pipeline`` plans on the per-frame solution's support and the refinement
keeps the robot's CoM on that plan (the ``centroidal`` balance mode).
"""

from __future__ import annotations

import logging

import numpy as np
from numpy.typing import NDArray

from wbr.centroidal.plan import DEFAULT_CENTROIDAL, CentroidalConfig, plan_centroidal
from wbr.centroidal.support import Support, trajectory_support
from wbr.robot.model import RobotModel
from wbr.types import RobotTrajectory

__all__ = ["DEFAULT_CENTROIDAL", "CentroidalConfig", "Support", "plan_centroidal", "plan_trajectory", "trajectory_support"]

log = logging.getLogger(__name__)


def plan_trajectory(
    robot: RobotModel, traj: RobotTrajectory, config: CentroidalConfig = DEFAULT_CENTROIDAL
) -> NDArray[np.float64] | None:
    """(T, 3) the centroidal plan (m) on the support ``traj`` has, its own CoM the reference; None
    if no plan was found."""
    support = trajectory_support(robot, traj, torque_load_g=config.torque_load_g)
    plan = plan_centroidal(support, traj.fps, config)
    if plan is None:
        log.warning("no centroidal plan found (no QP solution); the CoM is kept where the per-frame solution has it")
        return None
    shift = np.abs(plan - support.com).max(axis=0)
    if max(shift[0], shift[1]) > config.max_shift_m or shift[2] > config.max_height_shift_m:
        # The robot could not follow it (a ballistic arc over a flight the human did not have,
        # a CoM decimetres off): keep the solution's CoM.
        log.info("centroidal plan up to %.0f mm horizontally, %.0f mm in height from the per-frame CoM "
                 "(limits %.0f, %.0f mm): not used", 1e3 * max(shift[0], shift[1]), 1e3 * shift[2],
                 1e3 * config.max_shift_m, 1e3 * config.max_height_shift_m)
        return None
    log.debug("centroidal plan: up to %.1f mm from the per-frame CoM", 1e3 * float(shift.max()))
    return plan
