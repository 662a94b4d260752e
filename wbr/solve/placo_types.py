"""Typed views of the placo objects the per-frame solver uses (placo ships no type stubs).

Structural protocols only: they describe the members wbr calls, so mypy checks those calls; the
objects themselves are placo's (``placo.KinematicsSolver``, ``placo.RobotWrapper``, its tasks and
constraints), never wrapped at run time (a wrapper would cost a Python call per access in the
solver's inner loop). The pinocchio views (``PinModel``, ``GeometryModel``) are
``wbr.robot.typing``'s.
"""

from __future__ import annotations

from typing import Any, Protocol

import numpy as np
from numpy.typing import NDArray

from wbr.robot.typing import GeometryModel, PinModel

#: A coal shape (ConvexBase, Sphere, Box, Cylinder, Capsule, Halfspace): passed back to coal only.
CollisionGeometry = Any


class SolverGeometryModel(GeometryModel, Protocol):
    """The placo robot's collision model, which the solver rebuilds (``collision_model``)."""

    ngeoms: int

    def removeGeometryObject(self, name: str) -> None: ...

    def copy(self) -> SolverGeometryModel: ...

    def createData(self) -> Any: ...  # pinocchio.GeometryData


class RobotState(Protocol):
    """``placo.RobotWrapper.state``: the configuration (nq,) and velocity (nv,)."""

    q: NDArray[np.float64]
    qd: NDArray[np.float64]


class PlacoRobot(Protocol):
    """``placo.RobotWrapper``: a pinocchio model, its collision model, and forward kinematics."""

    state: RobotState
    model: PinModel
    collision_model: SolverGeometryModel

    def update_kinematics(self) -> None: ...

    def get_T_world_frame(self, frame: str) -> NDArray[np.float64]: ...

    def com_world(self) -> NDArray[np.float64]: ...

    def set_velocity_limit(self, joint: str, limit: float) -> None: ...

    def distances(self) -> list[Any]: ...  # placo.Distance: objA, objB, min_distance


class Mask(Protocol):
    """An axis mask of a position task."""

    def set_axises(self, axises: str, frame: str) -> None: ...


class Task(Protocol):
    """A placo task or constraint: a name, a priority ("hard" / "soft") and weights."""

    def configure(self, name: str, priority: str, weight: float = ..., weight_b: float = ...) -> None: ...


class FrameTask(Task, Protocol):
    """``placo.FrameTask``: a frame's pose."""

    T_world_frame: NDArray[np.float64]


class PositionTask(Task, Protocol):
    """``placo.PositionTask``: a frame's position, possibly masked."""

    target_world: NDArray[np.float64]
    mask: Mask


class OrientationTask(Task, Protocol):
    """``placo.OrientationTask``: a frame's orientation."""

    R_world_frame: NDArray[np.float64]


class JointsTask(Task, Protocol):
    """``placo.JointsTask``: joint targets."""

    def set_joints(self, joints: dict[str, float]) -> None: ...


class CollisionConstraintTask(Task, Protocol):
    """``placo.AvoidSelfCollisionsKinematicsConstraint``."""

    self_collisions_margin: float
    self_collisions_trigger: float


class ComPolygonConstraint(Task, Protocol):
    """``placo.CoMPolygonConstraint``: the CoM's ground projection inside a clockwise polygon."""

    polygon: list[NDArray[np.float64]]
    margin: float


class CoMTask(Task, Protocol):
    """``placo.CoMTask``: the centre of mass's position, possibly masked."""

    target_world: NDArray[np.float64]
    mask: Mask


class Problem(Protocol):
    """``placo.Problem`` of a solver."""

    rewrite_equalities: bool


class KinematicsSolver(Protocol):
    """``placo.KinematicsSolver``: stacks tasks and constraints, one QP per ``solve``."""

    dt: float
    problem: Problem

    def solve(self, apply: bool) -> NDArray[np.float64]: ...

    def enable_joint_limits(self, on: bool) -> None: ...

    def enable_velocity_limits(self, on: bool) -> None: ...

    def add_regularization_task(self, weight: float) -> Task: ...

    def add_frame_task(self, frame: str, T_world_frame: NDArray[np.float64]) -> FrameTask: ...

    def add_position_task(self, frame: str, target_world: NDArray[np.float64]) -> PositionTask: ...

    def add_orientation_task(self, frame: str, R_world_frame: NDArray[np.float64]) -> OrientationTask: ...

    def add_joints_task(self) -> JointsTask: ...

    def add_avoid_self_collisions_constraint(self) -> CollisionConstraintTask: ...

    def add_com_polygon_constraint(self, polygon: list[NDArray[np.float64]], margin: float) -> ComPolygonConstraint: ...

    def add_com_task(self, target_world: NDArray[np.float64]) -> CoMTask: ...

    def dump_status(self) -> None: ...
