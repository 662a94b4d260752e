"""CoM speed: the CoM moves horizontally no faster than the human's pelvis ever does, plus a
margin (hard). Off by default; on with ``SolverConfig(extra_components=("com_speed",))``.

Why: a robot that fell behind its targets while its feet were held (a sideways walk it could
not step) catches up in one frame as soon as something lets it: on a Bandai sideways walk
(walk-left_chimpira, G1) it stood 1.7 m behind after a second stuck in a crouch, and its base
then jumped 2.2 m in one frame (33 m/s) when both feet were let go (a planned mode's CoM box, made
from the targets, dragging it there), and 1 m in one frame when a landing foot was planted at the
human's footprint instead. The bound keeps any catch-up to a speed the human had (the dynamics
check's "floating-base speed within the human pelvis's maximum + 0.5 m/s").

The bound is a second placo CoM polygon constraint, set before each QP (after the convergence
onto the first frame): the regular octagon inscribed in the circle of radius ``v dt`` around the
CoM at the QP's start (every point of it within ``v dt``), ``dt`` the QP's time step, ``v`` the
clip's largest horizontal pelvis target speed (central differences) plus
``SolverConfig.com_speed_margin_m_s``. A frame's sub-steps share its time, so its CoM moves at
most ``v / fps``, to the linearisation's error; the correction passes after a relaxation can add
a little time (within twice the bound in ``tests/test_com_speed.py``). A bound around the previous
frame's CoM instead is not enough: from a robot far behind its targets the linearised step is
long (the base turning too), and the true CoM lands far outside the bound the step met in the QP.

The current CoM is inside, so the bound never makes a QP infeasible on its own; where it
conflicts with the balance (a planned mode's CoM box far from the robot) or a planted foot's
target (a landing point far from the robot), those are relaxed first; it is relaxed to soft
itself only before the ground.
"""

from __future__ import annotations

from typing import Any

import numpy as np
from numpy.typing import NDArray

from wbr.solve.component import ClipInput, ComponentBase, ComponentState, OneStageRelax
from wbr.solve.constraints import registry
from wbr.solve.constraints.balance import FREE_POLYGON
from wbr.solve.placo_types import KinematicsSolver, PlacoRobot

#: The smallest bound (m) a QP is given.
_MIN_RADIUS_M = 1e-6

#: The canonical skeleton's pelvis (the targets' first keypoint).
_PELVIS = 0


def pelvis_speed_max(targets: NDArray[np.float64], fps: float) -> float:
    """Largest horizontal speed (m/s) of the pelvis target, ``targets`` (T, K, 3) m at ``fps``
    (central differences; 0 for fewer than 3 frames)."""
    p = np.asarray(targets, dtype=float)[:, _PELVIS, :2]
    if len(p) < 3:
        return 0.0
    return float(np.max(np.linalg.norm(p[2:] - p[:-2], axis=1)) * fps / 2.0)


def octagon(centre: NDArray[np.float64], radius: float) -> list[NDArray[np.float64]]:
    """The regular octagon inscribed in the circle of ``radius`` (m) about ``centre`` (2,),
    clockwise (placo's polygon order)."""
    angles = -np.arange(8) * (np.pi / 4.0)
    return [np.asarray(centre, dtype=float) + radius * np.array([np.cos(a), np.sin(a)]) for a in angles]


class ComSpeed(OneStageRelax, ComponentBase):
    """Each QP moves the CoM (horizontally) at most ``v`` times the QP's time step.

    Args:
        margin_m_s: added to the clip's largest pelvis target speed (m/s).
        relaxed_weight: the constraint's weight once relaxed (soft; ``RelaxConfig.balance_weight``).
    """

    name = "com_speed"
    # Relaxed after the balance (rank 1) and the feet (2, earlier in the stack): what drags a robot
    # that fell behind to its targets in one frame is a planned mode's CoM box or a landing foot's
    # target; before the ground (3): never through the floor.
    relax_rank: int | None = 2
    relax_alone = True

    def __init__(self, margin_m_s: float, relaxed_weight: float) -> None:
        if not margin_m_s >= 0:
            raise ValueError(f"SolverConfig.com_speed_margin_m_s must be >= 0, found {margin_m_s!r}")
        self._margin = float(margin_m_s)
        self._weight = float(relaxed_weight)
        self._constraint: Any = None
        self._solver: KinematicsSolver | None = None
        self._robot: PlacoRobot | None = None
        self._speed = np.inf  # m/s, set by ``prepare``
        self._first = False  # converging onto the first frame: unbounded
        self._hard = True

    @property
    def speed_m_s(self) -> float:
        """The bound (m/s) of the clip being solved."""
        return self._speed

    def attach(self, solver: KinematicsSolver, robot: PlacoRobot) -> None:
        c = solver.add_com_polygon_constraint(FREE_POLYGON, 0.0)
        c.configure("com_speed", "hard", 1.0)
        self._constraint, self._solver, self._robot = c, solver, robot

    def prepare(self, clip: ClipInput) -> None:
        self._speed = pelvis_speed_max(clip.targets, clip.fps) + self._margin

    def set_first_frame(self, on: bool) -> None:
        self._first = on

    def before_qp(self) -> None:
        c, solver, robot = self._constraint, self._solver, self._robot
        assert c is not None and solver is not None and robot is not None  # attached
        if self._first or not solver.dt > 0:
            c.polygon = FREE_POLYGON
        else:
            # Around the CoM at this QP's start: a trust region of the CoM, like placo's joint
            # velocity limits (|dq| <= v dt), so the linearised step stays short and the true CoM
            # follows it; over a frame's sub-steps their dt add up to at most the frame's.
            # (At least 1 um: a polygon of one point has no edge normals.)
            radius = max(self._speed * float(solver.dt), _MIN_RADIUS_M)
            c.polygon = octagon(np.asarray(robot.com_world(), dtype=float)[:2], radius)
        c.margin = 0.0
        if self._hard:
            c.configure("com_speed", "hard", 1.0)
        else:
            c.configure("com_speed", "soft", self._weight)

    def _relaxable(self) -> bool:
        return not self._first

    def export_state(self) -> ComponentState:
        return {"hard": np.array(self._hard), "first": np.array(self._first)}

    def import_state(self, state: ComponentState) -> None:
        self._hard = bool(state["hard"])
        self._first = bool(state["first"])


@registry.register("com_speed")
def _create(context: registry.StackContext) -> ComSpeed:
    return ComSpeed(context.config.com_speed_margin_m_s, context.config.relax.balance_weight)
