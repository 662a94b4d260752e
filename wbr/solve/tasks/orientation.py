"""Soft orientation tasks: pelvis from the hips and spine, torso from the shoulders and neck."""

from __future__ import annotations

import numpy as np
from numpy.typing import NDArray

from wbr.geometry.rotations import frame_from_points
from wbr.robot.model import RobotModel
from wbr.skeleton import JOINT_INDEX
from wbr.solve.component import ComponentBase, FrameInput
from wbr.solve.placo_types import KinematicsSolver, OrientationTask, PlacoRobot


class BodyOrientation(ComponentBase):
    """The pelvis and torso frames' orientations toward frames built from the targets."""

    name = "orientation"

    def __init__(self, model: RobotModel) -> None:
        p = model.problem
        self._frames = (p.pelvis_frame, p.torso_frame)
        self._weights = (p.weights.pelvis_orientation, p.weights.torso_orientation)
        self._tasks: list[OrientationTask] = []
        self._key: tuple[int, NDArray[np.float64]] | None = None

    def attach(self, solver: KinematicsSolver, robot: PlacoRobot) -> None:
        for frame, w in zip(self._frames, self._weights):
            task = solver.add_orientation_task(frame, np.eye(3))
            task.configure(f"orient_{frame}", "soft", float(w))
            self._tasks.append(task)

    def update(self, frame: FrameInput, robot: PlacoRobot) -> None:
        if self._key is not None and self._key[0] == frame.index and self._key[1] is frame.targets:
            return  # the same frame again (sub-steps, relaxation retries): targets already set
        self._key = (frame.index, frame.targets)
        t = frame.targets
        j = JOINT_INDEX
        pelvis = frame_from_points(t[j["left_hip"]], t[j["right_hip"]], t[j["pelvis"]], t[j["spine"]])
        torso = frame_from_points(t[j["left_shoulder"]], t[j["right_shoulder"]], t[j["spine"]], t[j["neck"]])
        self._tasks[0].R_world_frame = pelvis
        self._tasks[1].R_world_frame = torso
