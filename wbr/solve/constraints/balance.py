"""Balance: the CoM over the support polygon (static), or near a whole-clip plan (zmp, centroidal)."""

from __future__ import annotations

import logging

import numpy as np
from numpy.typing import NDArray

from wbr.geometry.polygon import convex_polygon_clockwise
from wbr.robot.model import RobotModel
from wbr.solve.com_plan import ComPlanner, PlanConfig
from wbr.solve.component import ClipInput, ComponentBase, ComponentState, FrameInput, SupportFeet
from wbr.solve.config import PLANNED_BALANCE, SolverConfig
from wbr.solve.placo_types import ComPolygonConstraint, CoMTask, KinematicsSolver, PlacoRobot

log = logging.getLogger(__name__)

#: A 200 m square: the polygon of a constraint that bounds nothing (no foot in contact).
FREE_POLYGON = [np.array([-100.0, 100.0]), np.array([100.0, 100.0]), np.array([100.0, -100.0]), np.array([-100.0, -100.0])]

#: CoMs kept in the history (the re-plan reads the last one).
_HISTORY = 64


class Balance(ComponentBase):
    """While a foot is in contact, the CoM stays over the support polygon (static); or, in the zmp
    mode, the CoM stays near a whole-clip plan whose ZMP is over the planned support.

    static: the CoM's ground projection inside the support polygon of the planted feet, shrunk by
    the margin (hard while the contacts are). zmp: the CoM within ``zmp_box_m`` of the plan of
    ``wbr.solve.com_plan`` at every frame, flight included (hard likewise), re-planned from the
    robot's CoM when a frame ends further than ``relax.replan_m`` off it; without a plan, static.
    centroidal: as zmp, and a plan given with heights (``ClipInput.com_plan``) is followed in
    height too (hard; soft with the relaxed weight when relaxed): the vertical acceleration is
    part of what makes the plan's contact wrench feasible.

    Args:
        config: the solver's options (mode, margins, relaxed weight).
        model: the robot.
        feet: the feet whose support polygon bounds the CoM.
    """

    name = "com_polygon"
    relax_rank: int | None = 1
    relax_alone = True

    def __init__(self, config: SolverConfig, model: RobotModel, feet: SupportFeet) -> None:
        self._mode = config.balance
        self._margin = config.balance_margin_m
        self._plan_config = PlanConfig(margin_m=config.balance_margin_m, box_m=config.zmp_box_m)
        self._soft_weight = config.relax.balance_weight
        self._replan_m = config.relax.replan_m
        self._model = model
        self._feet = feet
        self._constraint: ComPolygonConstraint | None = None
        self._hard = True
        self._cached_version = -1
        self._plan: NDArray[np.float64] | None = None
        self._box = 0.0
        self._history: list[NDArray[np.float64]] = []
        self._clip: ClipInput | None = None
        self._planner: ComPlanner | None = None
        self._planned_from_start = False  # the zmp mode found a plan at the clip's start
        self._configured_hard = True  # how the placo constraint was last configured
        self._height_task: CoMTask | None = None
        self._height: NDArray[np.float64] | None = None  # the given plan's heights (T,)

    def attach(self, solver: KinematicsSolver, robot: PlacoRobot) -> None:
        # Always attached and hard; with no foot in contact its polygon is a 200 m square, i.e.
        # inactive. (A zero-weight soft constraint leaves placo's QP a free slack variable, which
        # it reports as infeasible; removing and re-adding constraints is not safe in placo.)
        c = solver.add_com_polygon_constraint(FREE_POLYGON, 0.0)
        c.configure("com_polygon", "hard", 1.0)
        self._constraint = c
        if self._mode == "centroidal":
            # Attached in this mode only (another task would change every other mode's QPs);
            # weightless until a plan with heights is given.
            task = solver.add_com_task(np.zeros(3))
            task.mask.set_axises("z", "world")
            task.configure("com_height", "soft", 0.0)
            self._height_task = task

    def prepare(self, clip: ClipInput) -> None:
        self._clip = clip

    def start(self, robot: PlacoRobot) -> None:
        """The zmp mode's CoM plan (``wbr.solve.com_plan``), from the CoM reached at frame 0."""
        if self._mode not in PLANNED_BALANCE:
            return
        assert self._clip is not None  # prepared
        feet = self._feet
        self._planner = ComPlanner(self._model, self._clip.targets, feet.planned_supports(), feet.plan_contacts(), self._clip.fps, self._plan_config)
        given = self._clip.com_plan
        plan = self._planner.plan(np.asarray(robot.com_world())[:2]) if given is None else np.asarray(given, dtype=float)[:, :2]
        if given is not None and self._height_task is not None:
            self._height = np.asarray(given, dtype=float)[:, 2].copy()
        if plan is None:
            log.warning("no CoM plan found (OSQP); balance falls back to static")
        self.set_plan(plan, self._plan_config.box_m)
        self._planned_from_start = self.planned

    def set_plan(self, plan: NDArray[np.float64] | None, box_m: float) -> None:
        """The zmp mode's CoM plan (T, 2) (m) and the half-size of the square kept around it."""
        self._plan = None if plan is None else np.asarray(plan, dtype=float)
        self._box = float(box_m)
        self._cached_version = -1

    @property
    def plan(self) -> NDArray[np.float64] | None:
        """The zmp mode's CoM plan (T, 2) (m), or None."""
        return self._plan

    def deviation(self, t: int, com: NDArray[np.float64]) -> float:
        """Largest horizontal distance (m, per axis) of ``com`` from the plan at frame ``t``."""
        if self._plan is None:
            return 0.0
        return float(np.max(np.abs(np.asarray(com)[:2] - self._plan[min(t, len(self._plan) - 1)])))

    def history(self, count: int) -> list[NDArray[np.float64]]:
        """The CoMs (3,) recorded at the last ``count`` solved frames, oldest first."""
        return self._history[-count:]

    @property
    def planned(self) -> bool:
        """Whether the CoM follows a plan (the zmp mode with a plan)."""
        return self._mode in PLANNED_BALANCE and self._plan is not None

    def allows_rigid_shift(self) -> bool:
        # A translation of the whole robot would move the CoM off its plan, by the residual.
        return not self._planned_from_start

    def after_frame(self, frame: FrameInput, robot: PlacoRobot) -> None:
        """Record the CoM reached; re-plan from it if it ended off the plan."""
        com = np.asarray(robot.com_world())
        self._history.append(np.asarray(com, dtype=float))
        if len(self._history) > _HISTORY:
            del self._history[:-_HISTORY]
        t = frame.index
        if self._planned_from_start and t > 0 and self.deviation(t, com) > self._replan_m:
            self._replan(t)

    def _replan(self, t: int) -> None:
        """Re-plan the CoM from the robot's, frame ``t`` having ended off the plan
        (``ComPlanner.replan``); the plan is kept if none is found."""
        assert self._planner is not None and self._plan is not None
        feet = self._feet
        actual = np.asarray(feet.support_polygon()) if any(feet.planted) else None
        new = self._planner.replan(self._plan, t, np.asarray(self._history[-1])[:2], actual)
        if new is None:
            log.debug("frame %d: no CoM re-plan found; the plan is kept", t)
            return
        self.set_plan(new, self._planner.config.box_m)

    def _configure(self, hard: bool) -> None:
        assert self._constraint is not None  # attached
        self._configured_hard = hard
        if hard:
            self._constraint.configure("com_polygon", "hard", 1.0)
        else:
            self._constraint.configure("com_polygon", "soft", self._soft_weight)
        if self._height_task is not None and self._height is not None:
            if hard:
                self._height_task.configure("com_height", "hard", 1.0)
            else:
                self._height_task.configure("com_height", "soft", self._soft_weight)

    def update(self, frame: FrameInput, robot: PlacoRobot) -> None:
        c = self._constraint
        assert c is not None  # attached
        # A support polygon is only as firm as the contacts that make it: with the contacts
        # relaxed, a hard CoM bound would drag the whole robot (feet included) over it.
        hard = self._hard and self._feet.contacts_hard
        if self._height_task is not None and self._height is not None:
            z = float(self._height[min(frame.index, len(self._height) - 1)])
            self._height_task.target_world = np.array([0.0, 0.0, z])
        if self._plan is not None and self.planned:
            centre = self._plan[min(frame.index, len(self._plan) - 1)]
            b = self._box
            c.polygon = [centre + np.array(v) for v in ((-b, b), (b, b), (b, -b), (-b, -b))]
            c.margin = 0.0
            self._configure(hard)
            return
        if self._cached_version == self._feet.version:
            self._configure(hard)
            return
        self._cached_version = self._feet.version
        poly = self._feet.support_polygon()
        if len(poly) < 3:
            c.polygon = FREE_POLYGON
            return
        pts = np.asarray(poly)
        centre = pts.mean(axis=0)
        # Shrink by the margin towards the centroid (placo's own margin is applied as well).
        pts = centre + (pts - centre) * np.maximum(0.0, 1.0 - self._margin / np.maximum(np.linalg.norm(pts - centre, axis=1), 1e-9))[:, None]
        c.polygon = convex_polygon_clockwise(pts)
        c.margin = 0.0
        self._configure(hard)

    def relax(self) -> bool:
        if not self._hard:
            return False
        self._hard = False
        self._configure(False)
        return True

    def tighten(self) -> None:
        self._hard = True

    def export_state(self) -> ComponentState:
        """The plan, the CoM history and the relaxation state (a replay needs them)."""
        out: ComponentState = {
            "hard": np.array(self._hard),
            "configured_hard": np.array(self._configured_hard),
            "cached_version": np.array(self._cached_version, dtype=np.int64),
            "box": np.array(self._box),
            "planned_from_start": np.array(self._planned_from_start),
            "history": np.asarray(self._history, dtype=float).reshape(-1, 3),
        }
        if self._plan is not None:
            out["plan"] = self._plan.copy()
        if self._height is not None:
            out["height"] = self._height.copy()
        return out

    def import_state(self, state: ComponentState) -> None:
        self._hard = bool(state["hard"])
        # The polygon is rebuilt at the next update (the feet's version counter is this
        # solver's); the placo constraint is configured as it was.
        self._cached_version = -1
        self._height = np.array(state["height"], dtype=float) if "height" in state else None
        self._configure(bool(state["configured_hard"]))
        self._box = float(state["box"])
        self._planned_from_start = bool(state["planned_from_start"])
        self._history = [np.array(c, dtype=float) for c in np.asarray(state["history"])]
        self._plan = np.array(state["plan"], dtype=float) if "plan" in state else None
