"""Typed views of the compiled libraries the refinement calls (pinocchio, osqp), which ship no stubs.

Each Protocol lists what the refinement reads or calls, with numpy types where the library returns
arrays; nested pinocchio objects (frames, joints, placements, geometry objects) stay ``Any``: they
are read for a few scalar fields each. ``pin_model`` / ``pin_geometry`` give the robot's models
these types (``RobotModel`` holds them untyped).
"""

from __future__ import annotations

from collections.abc import Sequence
from typing import Any, Protocol, cast

import numpy as np
from numpy.typing import NDArray

from wbr.robot.model import RobotModel


class PinData(Protocol):
    """A pinocchio ``Data``: what ``evaluate`` reads after the kinematics calls."""

    J: NDArray[np.float64]  # (6, nv) joint Jacobians (``computeJointJacobians``)
    com: Sequence[NDArray[np.float64]]  # com[0]: (3,) centre of mass (m)
    oMi: Any  # joint placements (``SE3`` list, ``tolist()`` gives them all at once)
    oMf: Any  # frame placements


class PinModel(Protocol):
    """A pinocchio ``Model`` with a free-flyer root."""

    nq: int
    nv: int
    njoints: int
    frames: Sequence[Any]
    joints: Sequence[Any]
    supports: Sequence[Sequence[int]]
    subtrees: Sequence[Sequence[int]]
    parents: Sequence[int]
    jointPlacements: Sequence[Any]
    inertias: Sequence[Any]

    def getFrameId(self, name: str) -> int:
        """Index of the frame called ``name``."""
        ...

    def createData(self) -> PinData:
        """A fresh ``Data`` for this model."""
        ...


class PinGeometry(Protocol):
    """A pinocchio ``GeometryModel`` (the robot's convex collision hulls and their pairs)."""

    geometryObjects: Sequence[Any]
    collisionPairs: Sequence[Any]

    def addGeometryObject(self, obj: Any) -> int:
        """Add a geometry object; its index."""
        ...

    def addCollisionPair(self, pair: Any) -> None:
        """Add a collision pair."""
        ...


def pin_model(robot: RobotModel) -> PinModel:
    """``robot.model`` as a ``PinModel``."""
    return cast(PinModel, robot.model)


def pin_geometry(robot: RobotModel) -> PinGeometry:
    """``robot.collision_model`` as a ``PinGeometry``."""
    return cast(PinGeometry, robot.collision_model)


class OsqpInfo(Protocol):
    """``result.info`` of an OSQP solve (``rho_estimate`` only in osqp >= 1.0: read with getattr)."""

    status: str
    iter: int


class OsqpResult(Protocol):
    """An OSQP solve's result: primal ``x`` (N,), dual ``y`` (m,), ``info``."""

    x: NDArray[np.float64] | None
    y: NDArray[np.float64]
    info: OsqpInfo


class OsqpSolver(Protocol):
    """An ``osqp.OSQP`` object (the public methods the refinement calls)."""

    def setup(self, P: Any, q: NDArray[np.float64], A: Any, l: NDArray[np.float64],
              u: NDArray[np.float64], **settings: Any) -> None:
        """Build the solver for ``min ½xᵀPx + qᵀx, l ≤ Ax ≤ u`` (one KKT factorisation)."""
        ...

    def update(self, **vectors: NDArray[np.float64]) -> None:
        """Replace ``q``, ``l``, ``u`` (the factorisation is kept)."""
        ...

    def update_settings(self, **settings: Any) -> None:
        """Change settings that need no new factorisation."""
        ...

    def warm_start(self, x: NDArray[np.float64] | None = None, y: NDArray[np.float64] | None = None) -> None:
        """Start the next solve from ``x``, ``y``."""
        ...

    def solve(self, *args: Any, **kwargs: Any) -> OsqpResult:
        """Solve; ``raise_error=False`` (osqp >= 1.0) returns the status instead of raising."""
        ...
