"""The solver's component stack: the default components for a configuration, in order, plus
the registered extras, and the protocol calls the solver makes on all of them at once."""

from __future__ import annotations

import numpy as np
from numpy.typing import NDArray

from wbr.robot.model import RobotModel
from wbr.solve.collision_model import CollisionBodies, ExactDistances, SolverCollisionInfo
from wbr.solve.component import ClipInput, Component, ComponentState, FrameInput
from wbr.solve.config import SolverConfig
from wbr.solve.constraints import registry
from wbr.solve.constraints.balance import Balance
from wbr.solve.constraints.collision import CollisionAvoidance, Ground, SelfCollision
from wbr.solve.constraints.feet import FootContacts, foot_geometry
from wbr.solve.constraints.velocity import VelocityLimits
from wbr.solve.placo_types import KinematicsSolver, PlacoRobot
from wbr.solve.tasks.keypoints import KeypointTracking
from wbr.solve.tasks.orientation import BodyOrientation
from wbr.solve.tasks.posture import Posture


def build_stack(
    robot: RobotModel,
    placo_robot: PlacoRobot,
    config: SolverConfig,
    collision_info: SolverCollisionInfo,
    bodies: CollisionBodies,
    exact: ExactDistances,
    weights: NDArray[np.float64],
) -> Stack:
    """The stack ``config`` asks for (``default_components``), its feet shared with the others
    through ``StackContext``'s typed views; see ``registry.StackContext`` for the arguments."""
    geometry = foot_geometry(robot, collision_info.foot_clearance_m, collision_info.foot_points, config.feet)
    feet = FootContacts(robot, geometry, config.feet)
    context = registry.StackContext(robot, placo_robot, config, collision_info, bodies, exact, weights, feet, feet)
    return Stack(default_components(context, feet))


def default_components(context: registry.StackContext, feet: FootContacts) -> list[Component]:
    """The components ``context.config`` asks for, in stack order.

    The order is the QP's: placo rows follow task creation (``attach``) order, and a component's
    ``update`` may read one stacked before it (the ground reads the feet's swing state, the
    balance their support polygon). The collision constraint comes first; the extras
    (``SolverConfig.extra_components``) last.
    """
    cfg = context.config
    robot = context.robot
    comps: list[Component] = []
    shared = None
    if cfg.self_collision or cfg.ground:
        shared = CollisionAvoidance(robot, context.bodies, context.exact, feet, cfg.self_collision, cfg.ground, cfg.relax)
        comps.append(shared)
    comps += [KeypointTracking(robot, context.weights), BodyOrientation(robot), Posture(robot), feet, VelocityLimits(cfg.velocity_limits)]
    if shared is not None and cfg.self_collision:
        comps.append(SelfCollision(shared))
    if shared is not None and cfg.ground:
        comps.append(Ground(shared, feet if cfg.swing_floor else None))
    if cfg.balance != "off":
        comps.append(Balance(cfg, robot, feet))
    for name in cfg.extra_components:
        comps.append(registry.create(name, context))
    return comps


class Stack:
    """The stacked components, and each protocol call made on all of them in stack order."""

    def __init__(self, components: list[Component]) -> None:
        self.components = list(components)
        ranked = [(c.relax_rank, i, c) for i, c in enumerate(self.components) if c.relax_rank is not None]
        #: The relaxable components in relaxation order (rank, then stack order).
        self.relaxation_order: list[Component] = [c for _, _, c in sorted(ranked, key=lambda x: (x[0], x[1]))]

    def attach(self, solver: KinematicsSolver, robot: PlacoRobot) -> None:
        for c in self.components:
            c.attach(solver, robot)

    def prepare(self, clip: ClipInput) -> None:
        for c in self.components:
            c.prepare(clip)

    def set_first_frame(self, on: bool) -> None:
        for c in self.components:
            c.set_first_frame(on)

    def start(self, robot: PlacoRobot) -> None:
        for c in self.components:
            c.start(robot)

    def update(self, frame: FrameInput, robot: PlacoRobot) -> None:
        for c in self.components:
            c.update(frame, robot)

    def before_qp(self) -> None:
        for c in self.components:
            c.before_qp()

    def pause(self) -> list[Component]:
        """The components that paused (a stage keeping every hard constraint)."""
        return [c for c in self.components if c.pause()]

    def snapshot(self) -> list[ComponentState]:
        return [c.snapshot() for c in self.components]

    def restore(self, states: list[ComponentState]) -> None:
        for c, s in zip(self.components, states):
            c.restore(s)

    def export_state(self) -> list[ComponentState]:
        return [c.export_state() for c in self.components]

    def import_state(self, states: list[ComponentState]) -> None:
        for c, s in zip(self.components, states):
            c.import_state(s)

    def residual_m(self, robot: PlacoRobot) -> float:
        """Largest drift (m) of what any component holds."""
        return max((c.residual_m(robot) for c in self.components), default=0.0)

    def min_substeps(self) -> int:
        return max((c.min_substeps() for c in self.components), default=1)

    def rigid_anchor(self) -> tuple[str, NDArray[np.float64]] | None:
        """The one frame and (4, 4) pose the whole robot may be translated onto, or None (none,
        several, or a component that a translation would break)."""
        anchors = [a for a in (c.rigid_anchor() for c in self.components) if a is not None]
        if len(anchors) != 1:
            return None
        return anchors[0]

    def allows_rigid_shift(self) -> bool:
        return all(c.allows_rigid_shift() for c in self.components)

    def check_step(self, robot: PlacoRobot) -> str | None:
        """The first violation a component finds at the pose reached, else None."""
        for c in self.components:
            kind = c.check_step(robot)
            if kind is not None:
                return kind
        return None

    def after_frame(self, frame: FrameInput, robot: PlacoRobot) -> None:
        for c in self.components:
            c.after_frame(frame, robot)

    def enforced_contacts(self) -> NDArray[np.bool_]:
        """(2,) the contacts enforced now (the first component that reports them)."""
        for c in self.components:
            cts = c.enforced_contacts()
            if cts is not None:
                return np.asarray(cts, dtype=bool)
        return np.zeros(2, dtype=bool)


__all__ = ["Stack", "build_stack", "default_components"]
