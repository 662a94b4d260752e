"""Soft position tasks pulling each keypoint frame toward its target."""

from __future__ import annotations

import numpy as np
from numpy.typing import NDArray

from wbr.robot.model import RobotModel
from wbr.solve.component import ComponentBase, FrameInput
from wbr.solve.placo_robot import keypoint_frame
from wbr.solve.placo_types import KinematicsSolver, PlacoRobot, PositionTask


class KeypointTracking(ComponentBase):
    """One soft position task per keypoint, weighted by the prior's per-keypoint weights (K,)
    times the problem's keypoint weight."""

    name = "keypoints"

    def __init__(self, model: RobotModel, weights: NDArray[np.float64]) -> None:
        self._names = [k.name for k in model.problem.keypoints]
        self._weights = weights * model.problem.weights.keypoint
        self._tasks: list[PositionTask] = []

    def attach(self, solver: KinematicsSolver, robot: PlacoRobot) -> None:
        for name, w in zip(self._names, self._weights):
            task = solver.add_position_task(keypoint_frame(name), np.zeros(3))
            task.configure(f"kp_{name}", "soft", float(w))
            self._tasks.append(task)

    def update(self, frame: FrameInput, robot: PlacoRobot) -> None:
        for task, target in zip(self._tasks, frame.targets):
            task.target_world = target
