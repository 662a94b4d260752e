"""One frame's step: split into sub-steps, redone finer, corrected.

A hard task is met to first order only: after a 0.2 rad joint step a contact foot is already a
centimetre off, and fast robots (1.2 rad per frame) would leave it decimetres off. A frame is
solved in K sub-steps, each with 1/K of the frame's velocity budget and re-linearised in between,
K predicted from the previous frame's step (motion is smooth). A step that turns out too coarse
(a joint moved further than ``max_step_rad``, a held pose drifted further than the correction
passes take back, two bodies crossed) is undone (``Component.restore``) and redone finer. A
correction pass then removes the second-order residual the linearised step left on what the
components hold (``Component.residual_m``).
"""

from __future__ import annotations

from collections.abc import Callable

import numpy as np
from numpy.typing import NDArray

from wbr.solve.component import Component, ComponentState, FrameInput
from wbr.solve.config import SolverConfig
from wbr.solve.placo_types import KinematicsSolver, PlacoRobot
from wbr.solve.relaxation import solve_with_relaxation
from wbr.solve.stack import Stack
from wbr.types import Relaxation


def joint_step(q: NDArray[np.float64], q0: NDArray[np.float64]) -> float:
    """Largest joint move (rad) from configuration ``q0`` to ``q`` (nq,), the floating base's
    rotation included (its linearisation is no better than a joint's)."""
    joints = float(np.max(np.abs(q[7:] - q0[7:]), initial=0.0))
    # Angle between the two base orientations: 2 acos |<quat0, quat>|.
    dot = min(1.0, abs(float(np.dot(q[3:7], q0[3:7]))))
    return max(joints, 2.0 * float(np.arccos(dot)))


class FrameStep:
    """The step of one frame at a time on one solver and stack.

    Args:
        robot: the placo robot (its state is the solver's current configuration).
        solver: the placo solver.
        stack: the components.
        config: solver options.
        attempt: one QP step (True if feasible; the state is then updated).
        step_limit: (n,) the solver's joint speed limits (rad/s).
    """

    def __init__(
        self,
        robot: PlacoRobot,
        solver: KinematicsSolver,
        stack: Stack,
        config: SolverConfig,
        attempt: Callable[[], bool],
        step_limit: NDArray[np.float64],
    ) -> None:
        self.robot = robot
        self.solver = solver
        self.stack = stack
        self.config = config
        self.attempt = attempt
        self.step_limit = step_limit
        #: Sub-steps predicted for the next frame (from this frame's step and keypoint travel).
        self.k_next = 1
        self._states: list[ComponentState] = []  # the components at the frame's start (``undo``)

    def relax_solve(self, frame: FrameInput, relaxations: list[Relaxation]) -> list[Component]:
        """One QP, relaxed as needed (``wbr.solve.relaxation``)."""
        return solve_with_relaxation(self.stack, frame, self.robot, self.solver, relaxations, self.attempt)

    def main_pass(self, frame: FrameInput, relaxations: list[Relaxation]) -> list[Component]:
        """The frame's QP step with ``substeps.first_pass`` of its velocity budget, split into
        sub-steps when one step would move a joint too far; returns the components left relaxed."""
        cfg = self.config
        budget = cfg.substeps.first_pass / frame.fps
        q0 = np.array(self.robot.state.q)
        mark = len(relaxations)
        self._states = self.stack.snapshot()
        k = self.k_next
        need = self.stack.min_substeps()
        if need > 1 and cfg.max_substeps > 1:
            k = max(k, need)
        if k <= 1:
            self.solver.dt = budget
            relaxed = self.relax_solve(frame, relaxations)
            step = self.joint_step(q0)
            k = min(int(np.ceil(step / cfg.max_step_rad)), cfg.max_substeps)
            self.k_next = k
            if k <= 1 and not (cfg.max_substeps > 1 and (self.drifted() or self.penetrates())):
                return relaxed
            k = max(k, 2)
            self.undo(relaxed, relaxations, mark, q0, frame)
        kept = self.substeps(frame, relaxations, k, budget)
        cap = cfg.max_substeps
        # A held foot's drift is split as finely as a crossing: with the CoM pinned to its plan,
        # or with the self-collision relaxed to soft (its large weight drives the joints at full
        # speed), four sub-steps can still leave a planted foot a centimetre off.
        finest = cfg.max_substeps_crossing
        while True:
            step = self.joint_step(q0)
            need = min(int(np.ceil(step / cfg.max_step_rad)), cap)
            if need > k:
                # The predicted split was too coarse (each sub-step moved a joint further than
                # max_step_rad; the hard contacts drift with the square of the step): redo.
                k_new = need
            elif k < finest and self.drifted():
                k_new = min(2 * k, finest)
            elif k < finest and self.penetrates():
                # The linearised avoidance let two bodies cross within the step: redo finer.
                k_new = cap if k < cap else finest
            else:
                break
            self.undo(kept, relaxations, mark, q0, frame)
            k = k_new
            kept = self.substeps(frame, relaxations, k, budget)
        if k >= cfg.max_substeps_crossing:
            kind = self.stack.check_step(self.robot)
            if kind is not None and not self.penetrates_at(q0):
                # Redone as finely as allowed and still crossing (each sub-step's linearised
                # distance holds at one witness point, a turning body sinks another): shorter
                # steps from the frame's start, which did not cross. The frame then lags its
                # targets instead.
                for scale in cfg.substeps.crossing_scales:
                    self.undo(kept, relaxations, mark, q0, frame)
                    kept = self.substeps(frame, relaxations, k, budget * scale)
                    kind = self.stack.check_step(self.robot)
                    if kind is None:
                        break
            if kind is not None:
                # Still crossing: reported, not hidden.
                relaxations.append(Relaxation(frame.index, kind))
        step = self.joint_step(q0)
        self.k_next = min(int(np.ceil(step / cfg.max_step_rad)), cfg.max_substeps)
        seen: set[str] = set()
        unique = []
        for r in relaxations[mark:]:  # one report per constraint and frame
            if r.constraint not in seen:
                seen.add(r.constraint)
                unique.append(r)
        relaxations[mark:] = unique
        return kept

    def undo(self, relaxed: list[Component], relaxations: list[Relaxation], mark: int, q0: NDArray[np.float64], frame: FrameInput) -> None:
        """Return to the frame's start: configuration ``q0`` (nq,), every component's state as it
        was (a redone frame must not inherit a contact a discarded attempt planted), constraints
        tight, reports from ``mark`` on dropped."""
        robot = self.robot
        for c in relaxed:
            c.tighten()
        del relaxations[mark:]
        self.stack.restore(self._states)
        robot.state.q = q0
        robot.update_kinematics()
        self.stack.update(frame, robot)

    def substeps(self, frame: FrameInput, relaxations: list[Relaxation], k: int, budget: float) -> list[Component]:
        """K sub-steps of the frame, each with budget/K (s) of velocity, every component updated
        from the sub-step's pose in between; returns the components left relaxed."""
        robot = self.robot
        self.solver.dt = budget / k
        kept: list[Component] = []
        for i in range(k):
            if i:
                self.stack.update(frame, robot)
            for c in self.relax_solve(frame, relaxations):
                if c not in kept:
                    kept.append(c)
        return kept

    def joint_step(self, q0: NDArray[np.float64]) -> float:
        """``joint_step`` from ``q0`` to the current configuration."""
        return joint_step(np.asarray(self.robot.state.q), q0)

    def drifted(self) -> bool:
        """Whether a held pose drifted further than the correction passes can take back (their
        velocity budget is a few percent of the frame's)."""
        return self.stack.residual_m(self.robot) > self.config.substeps.redo_residual_m

    def penetrates(self) -> bool:
        """Whether a component's step check fails at the pose reached."""
        return self.stack.check_step(self.robot) is not None

    def penetrates_at(self, q: NDArray[np.float64]) -> bool:
        """``penetrates`` at configuration ``q`` (nq,); the current configuration is kept."""
        robot = self.robot
        q_now = np.array(robot.state.q)
        robot.state.q = q
        robot.update_kinematics()
        crossing = self.penetrates()
        robot.state.q = q_now
        robot.update_kinematics()
        return crossing

    def correct(self, fps: float, q_start: NDArray[np.float64]) -> None:
        """Remove the second-order residual a linearised step leaves on what is held hard.

        Where one frame holds the robot (``Stack.rigid_anchor``), translating the whole robot
        (the floating base only, by the residual, millimetres) removes it exactly, with no QP
        and the joints (so every self-collision distance) unchanged; kept unless it makes a body
        cross. Otherwise up to ``correct_passes`` QP passes, each within half of the share of the
        frame's velocity budget kept for them or, where that is infeasible, of the budget left
        since ``q_start`` (nq,), with the same constraints relaxed. A correction that makes two
        bodies cross is undone (the residual is then under ``redo_residual_m``, or the frame was
        redone finer), unless the step before it already crossed.
        """
        cfg = self.config.substeps
        robot, stack, solver = self.robot, self.stack, self.solver
        residual = stack.residual_m(robot)
        if residual <= cfg.correct_residual_m:
            return
        q_before = np.array(robot.state.q)
        hold = stack.rigid_anchor()
        if hold is not None and residual <= cfg.redo_residual_m and stack.allows_rigid_shift():
            name, pose = hold
            q = np.array(q_before)
            q[0:3] += pose[:3, 3] - np.asarray(robot.get_T_world_frame(name))[:3, 3]
            robot.state.q = q
            robot.update_kinematics()
            if stack.check_step(robot) is None:
                return
            q_rigid = np.array(robot.state.q)
            robot.state.q = q_before
            robot.update_kinematics()
            if stack.check_step(robot) is not None:  # crossing already: nothing lost
                robot.state.q = q_rigid
                robot.update_kinematics()
                return
        used = float(np.max(np.abs(q_before[7:] - q_start[7:]) / self.step_limit, initial=0.0)) * fps
        left = max(1.0 - cfg.first_pass, 1.0 - used)
        moved = False
        for _ in range(cfg.correct_passes):
            if stack.residual_m(robot) <= cfg.correct_residual_m:
                break
            solver.dt = 0.5 * (1.0 - cfg.first_pass) / fps
            if not self.attempt():
                # Too little budget to take the residual back (the pass is a whole QP step:
                # more budget would also move the soft tasks further, so only when needed).
                solver.dt = 0.5 * left / fps
                if left <= 1.0 - cfg.first_pass or not self.attempt():
                    break
            moved = True
        if not moved or stack.check_step(robot) is None:
            return
        # Crossing now: undo, unless the frame's main step already crossed (nothing lost then).
        q_after = np.array(robot.state.q)
        robot.state.q = q_before
        robot.update_kinematics()
        if stack.check_step(robot) is not None:
            robot.state.q = q_after
            robot.update_kinematics()
