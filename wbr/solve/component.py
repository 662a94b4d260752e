"""The contract between the per-frame solver and its tasks and constraints.

The solver (``wbr.solve.frame_solver``) only stacks components and calls this protocol; it never
names a component. A component:

- ``attach``: creates its placo tasks/constraints on the solver, once per clip, in stack order
  (the QP's rows follow task creation order);
- ``prepare``: plans from the whole clip (targets, contacts) before the first frame;
- ``set_first_frame``: enters/leaves the convergence onto the first frame;
- ``start``: after that convergence, before frame 0 is solved (e.g. the CoM plan, from the CoM reached);
- ``update``: sets the frame's targets from its input and the robot's pose, before every QP;
- ``before_qp``: last-moment work right before each QP (e.g. choosing collision pairs);
- ``relax`` / ``tighten``: when the hard problem is infeasible, makes its next hard stage soft
  (least important first; False once nothing is left), and later restores every stage;
  ``relax_rank`` orders components in the relaxation (None: never relaxed) and ``relax_alone``
  says whether it is first tried relaxed on its own; ``pause`` is a stage that keeps every hard
  constraint, tried before any relaxation;
- ``snapshot`` / ``restore``: its per-frame state, so that a frame can be redone from its start;
  ``export_state`` / ``import_state`` add the state a redo keeps (plans, history) so that a
  frame's problem can be saved and replayed;
- ``residual_m``: drift (m) of what it holds after a step (a redo finer is decided on it);
  ``min_substeps``: fewest sub-steps it needs this frame; ``rigid_anchor`` / ``allows_rigid_shift``:
  a frame whose residual a translation of the whole robot removes;
- ``check_step``: a violation at the pose reached that the linearised QP let through (the
  relaxation name to report), else None;
- ``after_frame``: records the frame's result (CoM history, re-plans); ``enforced_contacts``: the
  contacts it enforced, for the output.

``ComponentBase`` gives every method a neutral default, so a component defines only what it does.
"""

from __future__ import annotations

from dataclasses import dataclass
from typing import Protocol, runtime_checkable

import numpy as np
from numpy.typing import NDArray

from wbr.solve.placo_types import KinematicsSolver, PlacoRobot

#: A component's state as named arrays (saved in an npz as is).
ComponentState = dict[str, NDArray[np.generic]]


@dataclass(frozen=True)
class FrameInput:
    """One frame's input.

    Attributes:
        index: frame index t.
        targets: (K, 3) keypoint targets (metres), canonical order.
        contacts: (2,) bool, left and right foot planted.
        fps: frame rate (frames per second).
    """

    index: int
    targets: NDArray[np.float64]
    contacts: NDArray[np.bool_]
    fps: float


@dataclass(frozen=True)
class ClipInput:
    """The whole clip, for the components' plans.

    Attributes:
        targets: (T, K, 3) keypoint targets (metres).
        contacts: (T, 2) bool, left and right foot contacts.
        fps: frame rate (frames per second).
        com_plan: (T, 3) a CoM plan given by the caller (m; ``wbr.centroidal``), which a planned
            balance mode follows instead of planning its own; None: none given.
    """

    targets: NDArray[np.float64]
    contacts: NDArray[np.bool_]
    fps: float
    com_plan: NDArray[np.float64] | None = None


class SupportFeet(Protocol):
    """What balance and collision components read of the feet."""

    @property
    def version(self) -> int:
        """Increases whenever a planted pose changes."""
        ...

    @property
    def contacts_hard(self) -> bool:
        """Whether the planted contacts are hard now."""
        ...

    @property
    def planted(self) -> tuple[bool, bool]:
        """Per foot, whether it is planted now."""
        ...

    def support_polygon(self) -> list[NDArray[np.float64]]:
        """Clockwise support polygon of the planted feet ([] if none)."""
        ...

    def planned_supports(self) -> list[NDArray[np.float64] | None]:
        """Per frame, the planned contacts' support polygon, None where none."""
        ...

    def plan_contacts(self) -> NDArray[np.bool_]:
        """(T, 2) the clip's contacts."""
        ...


class SwingFeet(Protocol):
    """What ground and clearance components read of the feet."""

    @property
    def swing_clear(self) -> tuple[bool, ...]:
        """Per foot, whether it keeps above the swing floor now (lifted out of the low band)."""
        ...

    @property
    def pending(self) -> tuple[bool, ...]:
        """Per foot, whether its contact has started and it is coming down to it."""
        ...


@runtime_checkable
class Component(Protocol):
    """Contract of a task or constraint of the per-frame QP (see the module docstring)."""

    @property
    def name(self) -> str:
        """Reported in ``Relaxation`` records when it relaxes or pauses."""
        ...

    @property
    def relax_rank(self) -> int | None:
        """Its place in the relaxation order (lower relaxes first); None: never relaxed."""
        ...

    @property
    def relax_alone(self) -> bool:
        """Whether it is first tried relaxed on its own (a culprit found alone is reported alone)."""
        ...

    def attach(self, solver: KinematicsSolver, robot: PlacoRobot) -> None: ...

    def prepare(self, clip: ClipInput) -> None: ...

    def set_first_frame(self, on: bool) -> None: ...

    def start(self, robot: PlacoRobot) -> None: ...

    def update(self, frame: FrameInput, robot: PlacoRobot) -> None: ...

    def before_qp(self) -> None: ...

    def relax(self) -> bool: ...

    def tighten(self) -> None: ...

    def pause(self) -> bool: ...

    def snapshot(self) -> ComponentState: ...

    def restore(self, state: ComponentState) -> None: ...

    def export_state(self) -> ComponentState: ...

    def import_state(self, state: ComponentState) -> None: ...

    def residual_m(self, robot: PlacoRobot) -> float: ...

    def min_substeps(self) -> int: ...

    def rigid_anchor(self) -> tuple[str, NDArray[np.float64]] | None: ...

    def allows_rigid_shift(self) -> bool: ...

    def check_step(self, robot: PlacoRobot) -> str | None: ...

    def after_frame(self, frame: FrameInput, robot: PlacoRobot) -> None: ...

    def enforced_contacts(self) -> tuple[bool, ...] | None: ...


class ComponentBase:
    """Neutral defaults for every ``Component`` method: nothing hard, no state, no checks."""

    name: str = "component"
    relax_rank: int | None = None
    relax_alone: bool = False

    def attach(self, solver: KinematicsSolver, robot: PlacoRobot) -> None:
        """Create the placo tasks/constraints (none)."""

    def prepare(self, clip: ClipInput) -> None:
        """Plan from the whole clip (nothing to plan)."""

    def set_first_frame(self, on: bool) -> None:
        """Enter (True) or leave the convergence onto the first frame (no change)."""

    def start(self, robot: PlacoRobot) -> None:
        """After the first frame's convergence (nothing to do)."""

    def update(self, frame: FrameInput, robot: PlacoRobot) -> None:
        """Set this frame's targets (none)."""

    def before_qp(self) -> None:
        """Right before each QP (nothing to do)."""

    def relax(self) -> bool:
        """Nothing hard: nothing to relax."""
        return False

    def tighten(self) -> None:
        """Nothing to tighten."""

    def pause(self) -> bool:
        """No stage that keeps every hard constraint."""
        return False

    def snapshot(self) -> ComponentState:
        """No per-frame state."""
        return {}

    def restore(self, state: ComponentState) -> None:
        """No per-frame state."""

    def export_state(self) -> ComponentState:
        """The state a replay needs: by default the per-frame state."""
        return self.snapshot()

    def import_state(self, state: ComponentState) -> None:
        """Restore an ``export_state``."""
        self.restore(state)

    def residual_m(self, robot: PlacoRobot) -> float:
        """Nothing held: no drift."""
        return 0.0

    def min_substeps(self) -> int:
        """No need to split the step."""
        return 1

    def rigid_anchor(self) -> tuple[str, NDArray[np.float64]] | None:
        """No frame to move the whole robot onto."""
        return None

    def allows_rigid_shift(self) -> bool:
        """A translation of the whole robot breaks nothing of this component."""
        return True

    def check_step(self, robot: PlacoRobot) -> str | None:
        """No violation to check."""
        return None

    def after_frame(self, frame: FrameInput, robot: PlacoRobot) -> None:
        """Nothing to record."""

    def enforced_contacts(self) -> tuple[bool, ...] | None:
        """No contacts enforced."""
        return None


class OneStageRelax:
    """``relax`` / ``tighten`` for a component relaxed in one stage, hard to soft: ``_hard`` says
    which it is now, ``_relaxable`` whether this frame has anything to relax. Listed before
    ``ComponentBase`` among the bases, so that these replace its defaults."""

    _hard: bool = True

    def _relaxable(self) -> bool:
        return True

    def relax(self) -> bool:
        if not self._hard or not self._relaxable():
            return False
        self._hard = False
        return True

    def tighten(self) -> None:
        self._hard = True
