"""The named components a configuration can add to the default stack
(``SolverConfig.extra_components``), and what their factories are given."""

from __future__ import annotations

from collections.abc import Callable
from dataclasses import dataclass

import numpy as np
from numpy.typing import NDArray

from wbr.robot.model import RobotModel
from wbr.solve.collision_model import CollisionBodies, ExactDistances, SolverCollisionInfo
from wbr.solve.component import Component, SupportFeet, SwingFeet
from wbr.solve.config import SolverConfig
from wbr.solve.placo_types import PlacoRobot


@dataclass(frozen=True)
class StackContext:
    """What a component factory may use.

    Attributes:
        robot: the robot model.
        placo_robot: the solver's placo robot.
        config: the solver's options.
        collision_info: the solver collision model's summary (foot clearances and hulls).
        bodies: the solver's collision pairs and bounding capsules.
        exact: exact distances of chosen pairs.
        weights: (K,) the prior's per-keypoint weights.
        support_feet / swing_feet: the feet's typed views (the default stack's feet component).
    """

    robot: RobotModel
    placo_robot: PlacoRobot
    config: SolverConfig
    collision_info: SolverCollisionInfo
    bodies: CollisionBodies
    exact: ExactDistances
    weights: NDArray[np.float64]
    support_feet: SupportFeet
    swing_feet: SwingFeet


Factory = Callable[[StackContext], Component]

_FACTORIES: dict[str, Factory] = {}


def register(name: str) -> Callable[[Factory], Factory]:
    """Decorator: make ``factory`` the component named ``name`` in ``extra_components``."""

    def add(factory: Factory) -> Factory:
        if name in _FACTORIES and _FACTORIES[name] is not factory:
            raise ValueError(f"component {name!r} is registered twice")
        _FACTORIES[name] = factory
        return factory

    return add


def names() -> tuple[str, ...]:
    """The registered component names, sorted."""
    return tuple(sorted(_FACTORIES))


def create(name: str, context: StackContext) -> Component:
    """The component registered as ``name``, built for ``context``."""
    factory = _FACTORIES.get(name)
    if factory is None:
        raise ValueError(f"SolverConfig.extra_components: unknown component {name!r}; expected one of {names()}")
    return factory(context)
