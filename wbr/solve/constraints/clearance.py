"""Minimum foot clearance: a swing foot in mid-swing keeps its lowest point ``clearance_m`` above
the ground (hard). Off by default; on with ``SolverConfig(extra_components=("foot_clearance",))``.

A foot is in mid-swing while it is lifted out of the low band (``SwingFeet.swing_clear``) and its
next contact has not started (``SwingFeet.pending``: it must then come down). The bound is a
half-space at ``clearance_m`` added to the solver's collision model, paired with the foot's
geometries (hulls and sole-corner spheres) while it is in mid-swing: placo's avoidance
constraint then keeps each of them the collision margin above it, linearised like the ground.
Relaxed (first, and alone first) by handing placo none of its pairs.
"""

from __future__ import annotations

import numpy as np

from wbr.solve.component import ClipInput, ComponentBase, ComponentState, FrameInput, OneStageRelax, SwingFeet
from wbr.solve.constraints import registry
from wbr.solve.placo_types import KinematicsSolver, PlacoRobot

#: Name of the half-space geometry added to the collision model.
PLANE_NAME = "wbr_clearance_floor"


class FootClearance(OneStageRelax, ComponentBase):
    """A swing foot in mid-swing keeps its lowest point at least ``clearance_m`` above the ground.

    Args:
        feet: the feet's swing state.
        foot_geometries: per foot, its geometry indices in the solver's collision model.
        clearance_m: the height its lowest point keeps (m).
        margin_m: the avoidance constraint's margin (m): the plane sits that much lower.
    """

    name = "foot_clearance"
    relax_rank: int | None = -1  # relaxed before every other constraint: the least important
    relax_alone = True

    def __init__(self, feet: SwingFeet, foot_geometries: tuple[tuple[int, ...], ...], clearance_m: float, margin_m: float) -> None:
        if not clearance_m > 0:
            raise ValueError(f"SolverConfig.foot_clearance_m must be > 0, found {clearance_m!r}")
        self._feet = feet
        self._geoms = foot_geometries
        self.clearance_m = float(clearance_m)
        self._plane_z = self.clearance_m - margin_m
        self._plane = -1
        self._robot: PlacoRobot | None = None
        self._held: set[tuple[int, int]] = set()
        self._mid: tuple[bool, ...] = (False, False)
        self._hard = True
        #: Per solved frame and foot in mid-swing: (frame, foot, lowest point height in m).
        self.heights: list[tuple[int, int, float]] = []

    def attach(self, solver: KinematicsSolver, robot: PlacoRobot) -> None:
        import coal
        import pinocchio as pin

        self._robot = robot
        cm = robot.collision_model
        if cm.existGeometryName(PLANE_NAME):  # the placo robot outlives one solve
            self._plane = int(cm.getGeometryId(PLANE_NAME))
            return
        plane = pin.GeometryObject(PLANE_NAME, 0, 0, pin.SE3(np.eye(3), np.array([0.0, 0.0, self._plane_z])), coal.Halfspace(np.array([0.0, 0.0, 1.0]), 0.0))
        self._plane = int(cm.addGeometryObject(plane))

    def prepare(self, clip: ClipInput) -> None:
        # The collision constraint empties placo's pair list at a clip's first QP.
        self._held = set()
        self.heights = []

    def update(self, frame: FrameInput, robot: PlacoRobot) -> None:
        self._mid = tuple(s and not p for s, p in zip(self._feet.swing_clear, self._feet.pending))

    def before_qp(self) -> None:
        import pinocchio as pin

        assert self._robot is not None  # attached
        want = {(g, self._plane) for i, mid in enumerate(self._mid) if mid and self._hard for g in self._geoms[i]}
        cm = self._robot.collision_model
        for a, b in sorted(self._held - want):
            cm.removeCollisionPair(pin.CollisionPair(a, b))
        for a, b in sorted(want - self._held):
            cm.addCollisionPair(pin.CollisionPair(a, b))
        self._held = want

    def _relaxable(self) -> bool:
        return any(self._mid)

    def export_state(self) -> ComponentState:
        return {
            "held": np.asarray(sorted(self._held), dtype=np.int64).reshape(-1, 2),
            "mid": np.array(self._mid, dtype=bool),
            "hard": np.array(self._hard),
        }

    def import_state(self, state: ComponentState) -> None:
        # The pairs themselves are in placo's list, restored by the collision component.
        self._held = {(int(a), int(b)) for a, b in np.asarray(state["held"]).tolist()}
        self._mid = tuple(bool(x) for x in state["mid"])
        self._hard = bool(state["hard"])

    def after_frame(self, frame: FrameInput, robot: PlacoRobot) -> None:
        """Record the lowest point of each foot in mid-swing (exact distances to the plane)."""
        if not self._held:
            return
        for d in robot.distances():
            pair = (int(d.objA), int(d.objB))
            if pair in self._held:
                foot = next(i for i, geoms in enumerate(self._geoms) if pair[0] in geoms)
                self.heights.append((frame.index, foot, float(d.min_distance) + self._plane_z))


@registry.register("foot_clearance")
def _create(context: registry.StackContext) -> FootClearance:
    return FootClearance(
        context.swing_feet, context.bodies.foot_geometries, context.config.foot_clearance_m, context.robot.problem.margin_m
    )
