"""Typed views of the pinocchio and coal objects wbr reads (neither library ships type stubs).

Structural ``Protocol``s: a real ``pinocchio.Model`` or ``GeometryModel`` satisfies them without
a cast. They name only what wbr uses, so mypy checks every attribute access against this list;
an attribute missing here is one wbr has not used yet (add it, with its type). Values the code
only passes back to pinocchio (``Data``, ``GeometryData``, coal shapes) stay ``Any``.
"""

from __future__ import annotations

from collections.abc import Sequence
from typing import Any, Protocol

import numpy as np
from numpy.typing import NDArray


class SE3(Protocol):
    """A rigid transform ``pinocchio.SE3``: ``x_parent = rotation @ x_child + translation`` (m)."""

    rotation: NDArray[np.float64]
    translation: NDArray[np.float64]

    def inverse(self) -> SE3:
        """The inverse transform."""
        ...

    def act(self, point: NDArray[np.float64]) -> NDArray[np.float64]:
        """The (3,) point mapped by the transform."""
        ...

    def __mul__(self, other: SE3) -> SE3:
        """Composition ``self ∘ other``."""
        ...


class Frame(Protocol):
    """A pinocchio frame: ``placement`` in its parent joint's frame."""

    name: str
    parentJoint: int
    placement: SE3


class JointModel(Protocol):
    """A pinocchio joint: its slices of the configuration (``idx_q``, ``nq``) and velocity."""

    idx_q: int
    idx_v: int
    nq: int
    nv: int

    def shortname(self) -> str:
        """The joint type (e.g. ``"JointModelRX"``)."""
        ...


class Inertia(Protocol):
    """A body's mass (kg), centre of mass in the joint frame (m) and rotational inertia (kg m²)."""

    mass: float
    lever: NDArray[np.float64]
    inertia: NDArray[np.float64]


class PinData(Protocol):
    """A ``pinocchio.Data``: the buffers the kinematics calls fill (read after those calls)."""

    J: NDArray[np.float64]  # (6, nv) joint Jacobians (``computeJointJacobians``)
    com: Sequence[NDArray[np.float64]]  # com[0]: (3,) centre of mass (m)
    oMi: Any  # joint placements (``SE3`` list, ``tolist()`` gives them all at once)
    oMf: Any  # frame placements


class PinModel(Protocol):
    """A ``pinocchio.Model`` with a free-flyer root (joint 1; nq = 7 + n, nv = 6 + n)."""

    nq: int
    nv: int
    njoints: int
    names: Sequence[str]
    parents: Sequence[int]
    joints: Sequence[JointModel]
    jointPlacements: Sequence[SE3]
    inertias: Sequence[Inertia]
    frames: Sequence[Frame]
    supports: Sequence[Sequence[int]]
    subtrees: Sequence[Sequence[int]]
    lowerPositionLimit: NDArray[np.float64]
    upperPositionLimit: NDArray[np.float64]
    velocityLimit: NDArray[np.float64]

    def createData(self) -> Any:
        """A fresh ``pinocchio.Data`` (kinematics buffers, ``oMi``, ``oMf``)."""
        ...

    def getFrameId(self, name: str) -> int:
        """Index of the frame called ``name`` (``len(frames)`` when there is none)."""
        ...

    def existFrame(self, name: str) -> bool:
        """Whether a frame is called ``name``."""
        ...

    def getJointId(self, name: str) -> int:
        """Index of the joint called ``name``."""
        ...

    def existJointName(self, name: str) -> bool:
        """Whether a joint is called ``name``."""
        ...


class GeometryObject(Protocol):
    """A collision or visual geometry attached to a joint and a frame of the model."""

    name: str
    parentJoint: int
    parentFrame: int
    placement: SE3
    geometry: Any  # a coal shape (ConvexBase, Box, Sphere, Capsule, Cylinder, Halfspace, BVH...)
    meshPath: str  # the mesh file it was loaded from (a shape's name for a primitive)


class CollisionPair(Protocol):
    """Indices of two geometries of a ``GeometryModel``."""

    first: int
    second: int


class GeometryModel(Protocol):
    """A ``pinocchio.GeometryModel``: geometries and the pairs checked for collision."""

    geometryObjects: Sequence[GeometryObject]
    collisionPairs: Sequence[CollisionPair]

    def addGeometryObject(self, obj: Any) -> int:
        """Add a geometry; its index."""
        ...

    def addCollisionPair(self, pair: Any) -> None:
        """Check this pair too."""
        ...

    def removeCollisionPair(self, pair: Any) -> None:
        """Stop checking this pair."""
        ...

    def removeAllCollisionPairs(self) -> None:
        """Check no pair."""
        ...

    def getGeometryId(self, name: str) -> int:
        """Index of the geometry called ``name``."""
        ...

    def existGeometryName(self, name: str) -> bool:
        """Whether a geometry is called ``name``."""
        ...

    def saveToBinary(self, filename: str) -> None:
        """Write this model to ``filename`` (pinocchio's exact binary serialisation)."""
        ...
