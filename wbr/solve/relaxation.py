"""Which hard constraints a frame relaxes when its QP is infeasible, in which order.

First every stage that keeps all hard constraints (``Component.pause``); then each component
that may be tried alone (``relax_alone``), by rank, one stage at a time (the first that makes the
frame feasible is the culprit, reported alone); then cumulatively, by rank, until feasible. If
even the fully relaxed problem fails, the previous configuration is kept for the frame and
reported as ``HOLD``. Joint and velocity limits are never relaxed: with the configuration clamped
into its limits, standing still meets both, so a frame whose other constraints are all relaxed
is feasible.
"""

from __future__ import annotations

import logging
from collections.abc import Callable

from wbr.solve.component import Component, FrameInput
from wbr.solve.placo_types import KinematicsSolver, PlacoRobot
from wbr.solve.stack import Stack
from wbr.types import Relaxation

log = logging.getLogger(__name__)

#: Reported for a frame that kept the previous configuration (nothing made it feasible).
HOLD = "hold"


def solve_with_relaxation(
    stack: Stack,
    frame: FrameInput,
    robot: PlacoRobot,
    solver: KinematicsSolver,
    relaxations: list[Relaxation],
    attempt: Callable[[], bool],
) -> list[Component]:
    """Solve (``attempt``: one QP step, True if feasible); if infeasible, relax as above.

    Appends what was relaxed to ``relaxations`` and returns the components left relaxed (the
    caller tightens them after the frame).
    """
    if attempt():
        return []
    paused = stack.pause()
    if paused:
        # Every hard constraint kept: e.g. a foot settling in the air waits where it is.
        relaxations.extend(Relaxation(frame.index, c.name) for c in paused)
        stack.update(frame, robot)
        if attempt():
            return paused
    order = stack.relaxation_order
    for c in order:  # one culprit? (a component may relax in stages, least first)
        if not c.relax_alone:
            continue
        changed = False
        while c.relax():
            changed = True
            stack.update(frame, robot)
            if attempt():
                relaxations.append(Relaxation(frame.index, c.name))
                return paused + [c]
        if not changed:
            continue
        c.tighten()
        stack.update(frame, robot)
    relaxed: list[Component] = list(paused)
    for c in order:  # several: relax in rank order until feasible
        while c.relax():
            if c not in relaxed:
                relaxed.append(c)
                relaxations.append(Relaxation(frame.index, c.name))
            stack.update(frame, robot)
            if len(relaxed) == 1 + len(paused) and c.relax_alone:
                continue  # tried alone above
            if attempt():
                return relaxed
    log.warning("frame %d: infeasible even relaxed; holding the previous pose", frame.index)
    if log.isEnabledFor(logging.DEBUG):
        solver.dump_status()
    relaxations.append(Relaxation(frame.index, HOLD))
    return relaxed
