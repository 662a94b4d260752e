"""Soft regulariser of every joint toward the robot's nominal stance."""

from __future__ import annotations

from wbr.robot.model import RobotModel
from wbr.solve.component import ComponentBase
from wbr.solve.placo_types import KinematicsSolver, PlacoRobot


class Posture(ComponentBase):
    """One soft joints task toward the nominal configuration."""

    name = "posture"

    def __init__(self, model: RobotModel) -> None:
        self._targets = dict(zip(model.joint_names, model.q_nominal[7:].tolist()))
        self._weight = model.problem.weights.posture

    def attach(self, solver: KinematicsSolver, robot: PlacoRobot) -> None:
        task = solver.add_joints_task()
        task.set_joints(self._targets)
        task.configure("posture", "soft", self._weight)
