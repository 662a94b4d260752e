"""The per-frame whole-body QP: placo's KinematicsSolver over a stack of components.

Hard: joint position limits, joint velocity limits at the clip's rate, feet in contact flat and
fixed, every listed body above the ground, no self-collision, CoM (or ZMP) over the support.
Soft: keypoint tracking, pelvis/torso orientation, posture. The solver names none of them: it
builds the stack (``wbr.solve.stack``), converges onto the first frame, then steps each frame
(``wbr.solve.substeps``), relaxing hard constraints where a QP is infeasible
(``wbr.solve.relaxation``), all through the component protocol (``wbr.solve.component``).
"""

from __future__ import annotations

import dataclasses
import logging
import os
import time
from collections.abc import Callable
from dataclasses import dataclass
from pathlib import Path

import numpy as np
from numpy.typing import NDArray

from wbr.config import to_toml
from wbr.errors import SolverError
from wbr.geometry.rotations import frame_from_points, quat_xyzw_to_matrix
from wbr.robot.kinematics import trajectory_from_configurations
from wbr.robot.model import RobotModel
from wbr.robot.typing import PinModel
from wbr.skeleton import JOINT_INDEX
from wbr.solve.collision_model import ExactDistances, build_solver_collision_model, collision_bodies
from wbr.solve.component import ClipInput, FrameInput
from wbr.solve.config import SolverConfig
from wbr.solve.placo_robot import keypoint_frame, make_placo_robot
from wbr.solve.placo_types import KinematicsSolver, PlacoRobot
from wbr.solve.relaxation import HOLD
from wbr.solve.replay import DUMP_DIR_ENV, FrameResult, FrameStart, save_frame
from wbr.solve.stack import Stack, build_stack
from wbr.solve.substeps import FrameStep
from wbr.types import Contacts, Relaxation, RobotTrajectory, Targets

log = logging.getLogger(__name__)


@dataclass(frozen=True)
class SolveStats:
    """Where the time of the last ``FrameSolver.solve`` went.

    Attributes:
        frames: frames solved.
        wall_s: seconds for the whole clip (first-frame convergence included).
        qp_solves: placo QP solves (feasible or not), sub-steps, corrections and retries included.
        qp_s: seconds inside placo's ``solve`` (building and solving the QP, collision distances).
    """

    frames: int
    wall_s: float
    qp_solves: int
    qp_s: float


class FrameSolver:
    """Solve a clip frame by frame on one robot (build once, solve many clips).

    Args:
        robot: the robot model.
        config: solver options.
    """

    def __init__(self, robot: RobotModel, config: SolverConfig | None = None, dump_dir: str | os.PathLike[str] | None = None) -> None:
        import placo

        import wbr.solve.constraints  # noqa: F401  (registers the optional components)

        self.robot = robot
        self._pin_model: PinModel = robot.model
        self.config = config or SolverConfig()
        self._placo = placo
        self.placo_robot: PlacoRobot = make_placo_robot(robot, self.config.velocity_safety)
        self.collision_info = build_solver_collision_model(robot, self.placo_robot, robot.problem.margin_m, self.config.feet.swing_floor_m)
        self.bodies = collision_bodies(self.placo_robot, robot)
        self._exact = ExactDistances(self.placo_robot, self.bodies)
        # The solver's joint speed limits (rad/s): the first frame's trust region, the correction passes' share.
        self._step_limit = np.maximum(self.config.velocity_safety * np.asarray(robot.velocity_limit, dtype=float), 1e-9)
        self._lower, self._upper = robot.lower.copy(), robot.upper.copy()  # (n,) rad, read once
        self._kp_frames = [keypoint_frame(k.name) for k in robot.problem.keypoints]  # placo frame per keypoint
        self._qp_count, self._qp_time = 0, 0.0
        self.stack: Stack | None = None
        self.step: FrameStep | None = None
        self.last_stats: SolveStats | None = None
        env = os.environ.get(DUMP_DIR_ENV, "")
        #: Where frames that relax or hold are saved (``wbr.solve.replay``); None: nowhere.
        self.dump_dir: Path | None = Path(dump_dir) if dump_dir is not None else (Path(env) if env else None)

    def build(self, weights: NDArray[np.float64], fps: float) -> tuple[KinematicsSolver, Stack]:
        """A fresh placo solver at ``fps`` with the configured stack attached (``weights``: (K,)
        the prior's per-keypoint weights); also kept as ``self.stack`` and ``self.step``."""
        solver: KinematicsSolver = self._placo.KinematicsSolver(self.placo_robot)
        # The hard equalities (planted feet) go to the QP solver as equalities rather than being
        # eliminated by a QR decomposition first: the same solution, ~5% less time per QP.
        solver.problem.rewrite_equalities = False
        solver.dt = 1.0 / fps
        solver.enable_joint_limits(True)
        if self.config.damping > 0:
            # Directions no task sees (a wrist roll under a position-only hand task) would
            # otherwise jump between solutions from one QP to the next.
            solver.add_regularization_task(self.config.damping)
        stack = build_stack(self.robot, self.placo_robot, self.config, self.collision_info, self.bodies, self._exact, weights)
        stack.attach(solver, self.placo_robot)
        self.stack = stack
        self.step = FrameStep(self.placo_robot, solver, stack, self.config, lambda: self._try(solver), self._step_limit)
        return solver, stack

    def _initial_state(self, targets: NDArray[np.float64]) -> None:
        """Nominal pose placed under the first frame's pelvis, facing the same way."""
        j = JOINT_INDEX
        rot = frame_from_points(targets[j["left_hip"]], targets[j["right_hip"]], targets[j["pelvis"]], targets[j["spine"]])
        yaw = float(np.arctan2(rot[1, 0], rot[0, 0]))
        q = self.robot.q_nominal.copy()
        q[0:2] = targets[j["pelvis"], :2]
        q[3:7] = [0.0, 0.0, np.sin(yaw / 2.0), np.cos(yaw / 2.0)]
        self.placo_robot.state.q = q
        self.placo_robot.state.qd = np.zeros(self._pin_model.nv)
        self.placo_robot.update_kinematics()

    def solve(
        self,
        targets: Targets,
        contacts: Contacts,
        progress: Callable[[int], None] | None = None,
        com_plan: NDArray[np.float64] | None = None,
    ) -> RobotTrajectory:
        """Solve every frame of ``targets``.

        Args:
            targets: (T, 18, 3) keypoint targets from a prior.
            contacts: (T,) left/right foot contacts.
            progress: called with the number of frames done since the last call.
            com_plan: (T, 3) a CoM plan to follow (m; ``wbr.centroidal``) in a planned balance
                mode, instead of the mode's own plan; None: the mode's own.

        Returns:
            The trajectory, with ``keypoints`` reached, ``contacts`` enforced and ``relaxations``.
        """
        pos = targets.positions
        n_frames = pos.shape[0]
        cts = contacts.as_array()
        solver, stack = self.build(targets.weights, targets.fps)
        step = self.step
        assert step is not None
        stack.prepare(ClipInput(pos, cts, targets.fps, com_plan))
        robot = self.placo_robot
        self._initial_state(pos[0])
        qs = np.empty((n_frames, self._pin_model.nq))
        kps = np.empty_like(pos)
        enforced = np.zeros((n_frames, 2), dtype=bool)
        relaxations: list[Relaxation] = []
        kp_frames = self._kp_frames
        self._qp_count, self._qp_time = 0, 0.0
        t0 = time.perf_counter()
        for t in range(n_frames):
            frame = FrameInput(t, pos[t], cts[t], targets.fps)
            if t == 0:
                self._converge_first(solver, stack, frame)
                stack.start(robot)
            start = self._frame_start(frame, targets.weights) if self.dump_dir is not None else None
            mark = len(relaxations)
            self._step_frame(frame, relaxations)
            if start is not None and len(relaxations) > mark:
                self._dump(start, relaxations[mark:])
            q = np.asarray(robot.state.q).copy()
            qs[t] = q
            for k, name in enumerate(kp_frames):
                kps[t, k] = np.asarray(robot.get_T_world_frame(name))[:3, 3]
            if t > 0:
                # Fast hands on long levers move far for small joint steps: the next frame's
                # sub-step count also bounds each keypoint's travel per sub-step, measured in
                # the root's frame (a translation of the whole body is linear: no error to split).
                local = (kps[t] - q[0:3]) @ quat_xyzw_to_matrix(q[3:7]) - (kps[t - 1] - qs[t - 1, 0:3]) @ quat_xyzw_to_matrix(qs[t - 1, 3:7])
                travel = float(np.max(np.linalg.norm(local, axis=1)))
                k_travel = int(np.ceil(travel / self.config.max_travel_m))
                step.k_next = min(max(step.k_next, k_travel), self.config.max_substeps)
            enforced[t] = stack.enforced_contacts()
            stack.after_frame(frame, robot)
            if progress is not None and (t + 1) % 50 == 0:
                progress(50)
        wall = time.perf_counter() - t0
        self.last_stats = SolveStats(n_frames, wall, self._qp_count, self._qp_time)
        if progress is not None and n_frames % 50:
            progress(n_frames % 50)
        return trajectory_from_configurations(
            self.robot,
            qs,
            targets.fps,
            targets=pos.copy(),
            keypoints=kps,
            keypoint_names=targets.names,
            contacts=enforced,
            prior=targets.prior,
            wall_time_s=wall,
            relaxations=tuple(relaxations),
            config_toml=to_toml(self.config),
        )

    def _step_frame(self, frame: FrameInput, relaxations: list[Relaxation]) -> None:
        """Solve one frame from the current state: the main pass, the correction, tightened."""
        stack, step, robot = self.stack, self.step, self.placo_robot
        assert stack is not None and step is not None  # built
        stack.update(frame, robot)
        q_start = np.array(robot.state.q)
        relaxed = step.main_pass(frame, relaxations)
        step.correct(frame.fps, q_start)
        for c in relaxed:
            c.tighten()
        if relaxed:
            stack.update(frame, robot)

    def _frame_start(self, frame: FrameInput, weights: NDArray[np.float64]) -> FrameStart:
        """The state the frame starts from (for ``wbr.solve.replay``)."""
        stack, step, robot = self.stack, self.step, self.placo_robot
        assert stack is not None and step is not None  # built
        return FrameStart(
            robot=self.robot.name,
            config=self.config,
            fps=frame.fps,
            weights=np.asarray(weights, dtype=float),
            frame=frame,
            q=np.array(robot.state.q),
            qd=np.array(robot.state.qd),
            k_next=step.k_next,
            names=tuple(c.name for c in stack.components),
            states=tuple(stack.export_state()),
        )

    def _dump(self, start: FrameStart, relaxations: list[Relaxation]) -> None:
        assert self.dump_dir is not None
        self.dump_dir.mkdir(parents=True, exist_ok=True)
        path = self.dump_dir / f"frame_{start.frame.index:06d}.npz"
        save_frame(path, start, FrameResult(np.array(self.placo_robot.state.q), tuple(relaxations)))
        log.info("frame %d: relaxed %s; its problem saved to %s", start.frame.index, [r.constraint for r in relaxations], path)

    def solve_frame(self, start: FrameStart) -> FrameResult:
        """Solve one frame from a saved start (``wbr.solve.replay``): a solver built as for its
        clip, every component in its saved state."""
        _, stack = self.build(start.weights, start.fps)
        names = tuple(c.name for c in stack.components)
        if names != start.names:
            raise SolverError(f"frame {start.frame.index}: saved with components {start.names}, this configuration stacks {names}")
        robot = self.placo_robot
        robot.state.q = np.array(start.q)
        robot.state.qd = np.array(start.qd)
        robot.update_kinematics()
        stack.import_state(list(start.states))
        assert self.step is not None
        self.step.k_next = start.k_next
        relaxations: list[Relaxation] = []
        self._step_frame(start.frame, relaxations)
        return FrameResult(np.array(robot.state.q), tuple(relaxations))

    def _converge_first(self, solver: KinematicsSolver, stack: Stack, frame: FrameInput) -> None:
        """Converge onto the first frame, the velocity limits a trust region (the clip starts at rest).

        An iteration that is infeasible is retried with the relaxation machinery (not reported:
        frame 0 is solved, and reported, afterwards), so the start never stalls half-way.
        """
        cfg = self.config
        robot = self.placo_robot
        step = self.step
        assert step is not None
        # The velocity limits become a trust region: each iteration moves the fastest joint at
        # most ``max_step_rad`` (the avoidance rows are linearised and only hold for short steps).
        stack.set_first_frame(True)
        frame_dt = solver.dt
        solver.dt = cfg.max_step_rad / float(np.max(self._step_limit))
        scratch: list[Relaxation] = []
        kp_frames = self._kp_frames
        plateau_n, plateau_m = cfg.first_frame.plateau_iterations, cfg.first_frame.plateau_m
        # First free (the feet go where the targets put them), then with frame 0's contacts, which
        # freeze the feet where they arrived and set them flat on the ground before the clip starts.
        free = dataclasses.replace(frame, contacts=np.zeros(2, dtype=bool))
        for phase, n in ((free, cfg.initial_iterations), (frame, cfg.initial_iterations // 2)):
            stack.update(phase, robot)
            errors: list[float] = []
            for _ in range(n):
                before = np.array(robot.state.q)
                for c in step.relax_solve(phase, scratch):
                    c.tighten()
                if scratch and scratch[-1].constraint == HOLD:
                    break
                moved = np.asarray(robot.state.q) - before
                if float(np.max(np.abs(moved))) < cfg.converged_step:
                    break  # converged (each iteration is a full Newton step on the soft tasks)
                # Or no longer getting closer: a joint chattering between two poses at its trust
                # region, the targets still far off.
                reached = np.array([np.asarray(robot.get_T_world_frame(f))[:3, 3] for f in kp_frames])
                errors.append(float(np.mean(np.linalg.norm(reached - phase.targets, axis=1))))
                if len(errors) > plateau_n and errors[-1 - plateau_n] - errors[-1] < plateau_m:
                    break
        stack.set_first_frame(False)
        stack.update(frame, robot)
        solver.dt = frame_dt

    def _try(self, solver: KinematicsSolver) -> bool:
        """One QP step; on success the state is updated (joints clamped into their limits)."""
        robot = self.placo_robot
        start = time.perf_counter()
        stack = self.stack
        assert stack is not None
        stack.before_qp()
        try:
            solver.solve(True)
        except RuntimeError:
            return False
        finally:
            self._qp_count += 1
            self._qp_time += time.perf_counter() - start
        # The QP meets the limits to solver tolerance; a joint left 1e-16 beyond its limit makes
        # the next hard QP infeasible, so clamp into the limits exactly.
        q = np.asarray(robot.state.q)
        q[7:] = np.clip(q[7:], self._lower, self._upper)
        robot.state.q = q
        robot.update_kinematics()
        return True
