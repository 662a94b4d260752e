"""The per-frame whole-body QP: placo's KinematicsSolver stacking the components.

Hard: joint position limits, joint velocity limits at the clip's rate, feet in contact flat and
fixed, every listed body above the ground, no self-collision, CoM (or ZMP) over the support.
Soft: keypoint tracking, pelvis/torso orientation, posture.

A frame that cannot meet every hard constraint is re-solved with the hard set relaxed in this
order and reported: first self-collision alone, then balance alone (the first that makes the
frame feasible is the culprit), then cumulatively: self-collision, balance, foot contacts,
ground (a foot contact or the ground is never relaxed while the others are held hard). The foot
contacts relax in two stages, the low-band hold of a lifting or landing foot first, then the
planted feet (whose support polygon then bounds the CoM softly too: it is only as firm as they
are). Joint and velocity limits are never relaxed. If even the fully relaxed problem fails, the
previous configuration is kept for that frame and reported as ``"hold"``.
"""

from __future__ import annotations

import dataclasses
import logging
from dataclasses import dataclass
import time
from collections.abc import Callable

import numpy as np
from numpy.typing import NDArray

from wbr.geometry.rotations import frame_from_points, quat_xyzw_to_matrix
from wbr.robot.model import RobotModel
from wbr.robot.kinematics import trajectory_from_configurations
from wbr.solve.com_plan import ComPlanner, PlanConfig
from wbr.solve.collision_model import ExactDistances, build_solver_collision_model, collision_bodies
from wbr.solve.components import (
    Balance,
    BodyOrientation,
    Component,
    FootContacts,
    FrameInput,
    KeypointTracking,
    Posture,
    CollisionConstraint,
    Ground,
    SelfCollision,
    VelocityLimits,
)
from wbr.solve.config import SolverConfig
from wbr.solve.placo_robot import VELOCITY_SAFETY, keypoint_frame, make_placo_robot
from wbr.skeleton import JOINT_INDEX
from wbr.types import Contacts, Relaxation, RobotTrajectory, Targets

log = logging.getLogger(__name__)

#: Hard constraints in the order they are relaxed when a frame is infeasible. Joint and velocity
#: limits never are: with the configuration clamped into its limits, standing still (dq = 0)
#: always meets both, so a frame whose other constraints are all relaxed is never infeasible.
RELAXATION_ORDER = ("self_collision", "com_polygon", "foot_contact", "ground")

#: Constraints first tried relaxed alone (the first that makes a frame feasible is the culprit).
#: The others are relaxed only on top of these: a relaxed foot contact slides a planted foot, and
#: a frame whose knees touch over a narrow stance is better solved with both of these soft.
RELAX_ALONE = ("self_collision", "com_polygon")

#: Share of a frame's velocity budget given to the main QP step; the rest is for the correction pass.
_FIRST_PASS = 0.85

#: Convergence onto the first frame stops once the keypoints' mean distance to their targets
#: has come less than ``_PLATEAU_M`` closer over the last ``_PLATEAU_ITERATIONS`` iterations.
_PLATEAU_ITERATIONS = 4
_PLATEAU_M = 2e-4

#: Shares of a frame's velocity budget tried, in turn, when the finest sub-steps still cross.
_CROSSING_SCALES = (0.5, 0.25)

#: In the zmp mode, a frame whose CoM ended further than this from the plan (m) re-plans the next
#: seconds from where the robot is (``ComPlanner.replan``).
_REPLAN_M = 2e-3

#: A held foot further than this (m) from its pose after a frame's step redoes the frame finer.
_REDO_RESIDUAL_M = 3e-3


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

    def __init__(self, robot: RobotModel, config: SolverConfig | None = None) -> None:
        import placo

        self.robot = robot
        self.config = config or SolverConfig()
        self._placo = placo
        self.placo_robot = make_placo_robot(robot)
        self.collision_info = build_solver_collision_model(robot, self.placo_robot, robot.problem.margin_m)
        self.bodies = collision_bodies(self.placo_robot, robot)
        self._floors = {self.bodies.swing_floor} | {b for _, b in self.bodies.ground_pairs}
        n_geoms = len(self.placo_robot.collision_model.geometryObjects)  # type: ignore[attr-defined]
        self._floor_mask = np.zeros(n_geoms, dtype=bool)  # per geometry: a ground or swing-floor plane
        self._floor_mask[[g for g in self._floors if g >= 0]] = True
        self._no_planted = np.zeros(n_geoms, dtype=bool)
        self._exact = ExactDistances(self.placo_robot, self.bodies)
        # The solver's joint speed limits (rad/s): the correction passes' share of a frame.
        self._step_limit = np.maximum(VELOCITY_SAFETY * np.asarray(robot.velocity_limit, dtype=float), 1e-9)
        self._lower, self._upper = robot.lower.copy(), robot.upper.copy()  # (n,) rad, read once
        self._kp_frames = [keypoint_frame(k.name) for k in robot.problem.keypoints]  # placo frame per keypoint
        self._collision: CollisionConstraint | None = None
        self._feet: FootContacts | None = None
        self._feet_state: tuple[object, ...] | None = None  # the contacts at the frame's start (``_undo``)
        self._qp_count, self._qp_time = 0, 0.0
        self._planned_com = False  # the CoM follows a plan (balance "zmp")
        self._planner: ComPlanner | None = None  # its plan and re-plans
        self.last_stats: SolveStats | None = None

    def _build(self, weights: NDArray[np.float64], fps: float) -> tuple[object, list[Component], FootContacts, Balance | None]:
        solver = self._placo.KinematicsSolver(self.placo_robot)
        # The hard equalities (planted feet) go to the QP solver as equalities rather than being
        # eliminated by a QR decomposition first: the same solution, ~5% less time per QP.
        solver.problem.rewrite_equalities = False  # type: ignore[attr-defined]
        solver.dt = 1.0 / fps
        solver.enable_joint_limits(True)
        if self.config.damping > 0:
            # Directions no task sees (a wrist roll under a position-only hand task) would
            # otherwise jump between solutions from one QP to the next.
            solver.add_regularization_task(self.config.damping)  # type: ignore[attr-defined]
        feet = FootContacts(self.robot, self.collision_info.foot_clearance_m, foot_points=self.collision_info.foot_points)
        self._feet = feet
        comps: list[Component] = [KeypointTracking(self.robot, weights), BodyOrientation(self.robot), Posture(self.robot), feet]
        comps.append(VelocityLimits(self.config.velocity_limits))
        balance = None
        self._collision = None
        if self.config.self_collision or self.config.ground:
            shared = CollisionConstraint(self.robot, self.bodies)
            self._collision = shared
            shared.attach(solver, self.placo_robot)
            shared.set_active("self", self.config.self_collision)
            shared.set_active("ground", self.config.ground)
            if self.config.self_collision:
                comps.append(SelfCollision(shared))
            if self.config.ground:
                comps.append(Ground(shared, feet if self.config.swing_floor else None))
        if self.config.balance != "off":
            balance = Balance(self.config, self.robot, feet)
            comps.append(balance)
        for c in comps:
            c.attach(solver, self.placo_robot)
        return solver, comps, feet, balance

    def _initial_state(self, targets: NDArray[np.float64]) -> None:
        """Nominal pose placed under the first frame's pelvis, facing the same way."""
        j = JOINT_INDEX
        rot = frame_from_points(targets[j["left_hip"]], targets[j["right_hip"]], targets[j["pelvis"]], targets[j["spine"]])
        yaw = float(np.arctan2(rot[1, 0], rot[0, 0]))
        q = self.robot.q_nominal.copy()
        q[0:2] = targets[j["pelvis"], :2]
        q[3:7] = [0.0, 0.0, np.sin(yaw / 2.0), np.cos(yaw / 2.0)]
        self.placo_robot.state.q = q  # type: ignore[attr-defined]
        self.placo_robot.state.qd = np.zeros(self.robot.model.nv)  # type: ignore[attr-defined]
        self.placo_robot.update_kinematics()  # type: ignore[attr-defined]

    def solve(
        self,
        targets: Targets,
        contacts: Contacts,
        progress: Callable[[int], None] | None = None,
    ) -> RobotTrajectory:
        """Solve every frame of ``targets``.

        Args:
            targets: (T, 18, 3) keypoint targets from a prior.
            contacts: (T,) left/right foot contacts.
            progress: called with the number of frames done since the last call.

        Returns:
            The trajectory, with ``keypoints`` reached, ``contacts`` enforced and ``relaxations``.
        """
        pos = targets.positions
        n_frames = pos.shape[0]
        cts = contacts.as_array()
        solver, comps, feet, balance = self._build(targets.weights, targets.fps)
        self._k_next = 1
        self._planned_com = False
        feet.plan(pos, cts)
        robot = self.placo_robot
        self._initial_state(pos[0])
        if self._collision is not None:
            self._collision.reset()
        qs = np.empty((n_frames, self.robot.model.nq))  # type: ignore[attr-defined]
        kps = np.empty_like(pos)
        enforced = np.zeros((n_frames, 2), dtype=bool)
        relaxations: list[Relaxation] = []
        kp_frames = self._kp_frames
        self._qp_count, self._qp_time = 0, 0.0
        t0 = time.perf_counter()
        for t in range(n_frames):
            frame = FrameInput(t, pos[t], cts[t], targets.fps)
            if t == 0:
                self._converge_first(solver, comps, frame)
                if balance is not None and self.config.balance == "zmp":
                    self._plan_com(balance, feet, pos, targets.fps)
            for c in comps:
                c.update(frame, robot)
            q_start = np.array(robot.state.q)  # type: ignore[attr-defined]
            relaxed = self._main_pass(solver, comps, frame, relaxations)
            self._correct(solver, feet, targets.fps, q_start)
            for c in relaxed:
                c.tighten()
            if relaxed:
                for c in comps:
                    c.update(frame, robot)
            q = np.asarray(robot.state.q).copy()  # type: ignore[attr-defined]
            qs[t] = q
            for k, name in enumerate(kp_frames):
                kps[t, k] = np.asarray(robot.get_T_world_frame(name))[:3, 3]  # type: ignore[attr-defined]
            if t > 0:
                # Fast hands on long levers move far for small joint steps: the next frame's
                # sub-step count also bounds each keypoint's travel per sub-step, measured in
                # the root's frame (a translation of the whole body is linear: no error to split).
                local = (kps[t] - q[0:3]) @ quat_xyzw_to_matrix(q[3:7]) - (kps[t - 1] - qs[t - 1, 0:3]) @ quat_xyzw_to_matrix(qs[t - 1, 3:7])
                travel = float(np.max(np.linalg.norm(local, axis=1)))
                k_travel = int(np.ceil(travel / self.config.max_travel_m))
                self._k_next = min(max(self._k_next, k_travel), self.config.max_substeps)
            enforced[t] = [p is not None for p in feet.poses]
            if balance is not None:
                com = np.asarray(robot.com_world())  # type: ignore[attr-defined]
                balance.record(com)
                if self._planned_com and t > 0 and balance.deviation(t, com) > _REPLAN_M:
                    self._replan(balance, feet, t)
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
        )

    def _plan_com(self, balance: Balance, feet: FootContacts, pos: NDArray[np.float64], fps: float) -> None:
        """The zmp mode's CoM plan (``wbr.solve.com_plan``), from the CoM reached at frame 0."""
        cfg = PlanConfig(margin_m=self.config.balance_margin_m, box_m=self.config.zmp_box_m)
        self._planner = ComPlanner(self.robot, pos, feet.planned_supports(), feet.plan_contacts(), fps, cfg)
        plan = self._planner.plan(np.asarray(self.placo_robot.com_world())[:2])  # type: ignore[attr-defined]
        if plan is None:
            log.warning("no CoM plan found (OSQP); balance falls back to static")
        balance.set_plan(plan, cfg.box_m)
        self._planned_com = balance.planned

    def _replan(self, balance: Balance, feet: FootContacts, t: int) -> None:
        """Re-plan the CoM from the robot's, frame ``t`` having ended off the plan
        (``ComPlanner.replan``); the plan is kept if none is found."""
        assert self._planner is not None and balance.plan is not None
        actual = np.asarray(feet.support_polygon(self.robot)) if any(p is not None for p in feet.poses) else None
        new = self._planner.replan(balance.plan, t, np.asarray(balance.history(1)[-1])[:2], actual)
        if new is None:
            log.debug("frame %d: no CoM re-plan found; the plan is kept", t)
            return
        balance.set_plan(new, self._planner.config.box_m)

    def _correct(self, solver: object, feet: FootContacts, fps: float, q_start: NDArray[np.float64]) -> None:
        """Remove the second-order residual a linearised step leaves on the hard contacts.

        ~1 cm after 0.2 rad joint steps: up to two correction passes, each within half of the
        share of the frame's velocity budget kept for them, or, where that is infeasible, of the
        budget the frame has left since ``q_start`` (nq,) (at 120 fps 7.5% of a frame's budget
        could not take back 3 mm), with the same constraints relaxed. A correction
        that makes two bodies cross (a flat palm along the torso: the avoidance constraint holds
        one witness point per pair, and a small turn swung the hand's far edge 9 mm into it) is
        undone: the residual is under ``_REDO_RESIDUAL_M`` (or the frame was redone finer).
        """
        residual = feet.residual_m(self.placo_robot)
        if residual <= 5e-4:
            return
        robot = self.placo_robot
        q_before = np.array(robot.state.q)  # type: ignore[attr-defined]
        hold = feet.single_hold()
        if hold is not None and residual <= _REDO_RESIDUAL_M and not self._planned_com:
            # (Not with a CoM plan: the translation would move the CoM off it, by the residual.)
            # One foot holds the robot: translating the whole robot (the floating base only, by
            # the residual, millimetres) puts that foot exactly on its position, with no QP and
            # no joint velocity spent; the joints, and so every self-collision distance, are
            # unchanged. Kept unless it takes a body through the ground.
            name, pose = hold
            q = np.array(q_before)
            q[0:3] += pose[:3, 3] - np.asarray(robot.get_T_world_frame(name))[:3, 3]  # type: ignore[attr-defined]
            robot.state.q = q  # type: ignore[attr-defined]
            robot.update_kinematics()  # type: ignore[attr-defined]
            if self._penetration() is None:
                return
            q_rigid = np.array(robot.state.q)  # type: ignore[attr-defined]
            robot.state.q = q_before  # type: ignore[attr-defined]
            robot.update_kinematics()  # type: ignore[attr-defined]
            if self._penetration() is not None:  # crossing already: nothing lost
                robot.state.q = q_rigid  # type: ignore[attr-defined]
                robot.update_kinematics()  # type: ignore[attr-defined]
                return
        used = float(np.max(np.abs(q_before[7:] - q_start[7:]) / self._step_limit, initial=0.0)) * fps
        left = max(1.0 - _FIRST_PASS, 1.0 - used)
        moved = False
        for _ in range(2):
            if feet.residual_m(robot) <= 5e-4:
                break
            solver.dt = 0.5 * (1.0 - _FIRST_PASS) / fps  # type: ignore[attr-defined]
            if not self._try(solver):
                # Too little budget to take the residual back (the pass is a whole QP step:
                # more budget would also move the soft tasks further, so only when needed).
                solver.dt = 0.5 * left / fps  # type: ignore[attr-defined]
                if left <= 1.0 - _FIRST_PASS or not self._try(solver):
                    break
            moved = True
        if not moved or self._penetration() is None:
            return
        # Crossing now: undo, unless the frame's main step already crossed (nothing lost then).
        q_after = np.array(robot.state.q)  # type: ignore[attr-defined]
        robot.state.q = q_before  # type: ignore[attr-defined]
        robot.update_kinematics()  # type: ignore[attr-defined]
        if self._penetration() is not None:
            robot.state.q = q_after  # type: ignore[attr-defined]
            robot.update_kinematics()  # type: ignore[attr-defined]

    def _main_pass(
        self, solver: object, comps: list[Component], frame: FrameInput, relaxations: list[Relaxation]
    ) -> list[Component]:
        """The frame's QP step, split into sub-steps when one step would move a joint too far.

        A hard task is met to first order only: after a 0.2 rad step the contact foot is already
        a centimetre off, and fast robots (G1's limits reach 37 rad/s, 1.2 rad per frame at 30 fps)
        would leave it decimetres off. The frame is solved in K sub-steps, each with 1/K of the
        frame's velocity budget and re-linearised in between, K predicted from the previous
        frame's joint step (motion is smooth); if a single step turns out larger than
        ``max_step_rad`` it is undone and redone in sub-steps.
        """
        robot = self.placo_robot
        budget = _FIRST_PASS / frame.fps
        q0 = np.array(robot.state.q)  # type: ignore[attr-defined]
        mark = len(relaxations)
        self._feet_state = self._feet.save_state() if self._feet is not None else None
        k = self._k_next
        if self._feet is not None and self._feet.holding_low() and self.config.max_substeps > 1:
            # A foot leaving or reaching the ground is held horizontally, hard and linearised:
            # its lift is split so the hold does not drift (the drift reads as slip).
            k = max(k, 2)
        if k <= 1:
            solver.dt = budget  # type: ignore[attr-defined]
            relaxed = self._solve_with_relaxation(solver, comps, frame, relaxations)
            step = self._joint_step(q0)
            k = min(int(np.ceil(step / self.config.max_step_rad)), self.config.max_substeps)
            self._k_next = k
            if k <= 1 and not (self.config.max_substeps > 1 and (self._drifted() or self._penetrates())):
                return relaxed
            k = max(k, 2)
            self._undo(comps, relaxed, relaxations, mark, q0, frame)
        kept = self._substeps(solver, comps, frame, relaxations, k, budget)
        cap = self.config.max_substeps
        # A held foot's drift is split as finely as a crossing: with the CoM pinned to its plan
        # (zmp; G1 lifting a foot, CMU 49_08 at 30 fps: the planted one 1 cm off after 4
        # sub-steps, none after 8), or with the self-collision relaxed to soft, whose large
        # weight drives the knees at full speed (G1 on noisy CMU 02_04: both planted feet 2 cm
        # off after 4 sub-steps, slip on 6.6% of touching frames; none after 8).
        finest = self.config.max_substeps_crossing
        while True:
            step = self._joint_step(q0)
            need = min(int(np.ceil(step / self.config.max_step_rad)), cap)
            if need > k:
                # The predicted split was too coarse (each sub-step moved a joint further than
                # max_step_rad; the hard contacts drift with the square of the step): redo.
                k_new = need
            elif k < finest and self._drifted():
                k_new = min(2 * k, finest)
            elif k < finest and self._penetrates():
                # The linearised avoidance let two bodies cross within the step: redo finer.
                k_new = cap if k < cap else finest
            else:
                break
            self._undo(comps, kept, relaxations, mark, q0, frame)
            k = k_new
            kept = self._substeps(solver, comps, frame, relaxations, k, budget)
        if k >= self.config.max_substeps_crossing:
            kind = self._penetration()
            if kind is not None and not self._penetrates_at(q0):
                # Redone as finely as allowed and still crossing (a hand pulled along the torso
                # by its target: each sub-step's linearised distance holds at one witness point
                # and the hand's turn sinks another): shorter steps from the frame's start, which
                # did not cross. The frame then lags its targets instead.
                for scale in _CROSSING_SCALES:
                    self._undo(comps, kept, relaxations, mark, q0, frame)
                    kept = self._substeps(solver, comps, frame, relaxations, k, budget * scale)
                    kind = self._penetration()
                    if kind is None:
                        break
            if kind is not None:
                # Still crossing: reported, not hidden.
                relaxations.append(Relaxation(frame.index, kind))
        step = self._joint_step(q0)
        self._k_next = min(int(np.ceil(step / self.config.max_step_rad)), self.config.max_substeps)
        seen: set[str] = set()
        unique = []
        for r in relaxations[mark:]:  # one report per constraint and frame
            if r.constraint not in seen:
                seen.add(r.constraint)
                unique.append(r)
        relaxations[mark:] = unique
        return kept

    def _undo(
        self,
        comps: list[Component],
        relaxed: list[Component],
        relaxations: list[Relaxation],
        mark: int,
        q0: NDArray[np.float64],
        frame: FrameInput,
    ) -> None:
        """Return to the frame's start: configuration ``q0``, contact state, constraints tight,
        reports dropped."""
        robot = self.placo_robot
        for c in relaxed:
            c.tighten()
        del relaxations[mark:]
        if self._feet is not None and self._feet_state is not None:
            self._feet.restore_state(self._feet_state)
        robot.state.q = q0  # type: ignore[attr-defined]
        robot.update_kinematics()  # type: ignore[attr-defined]
        for c in comps:
            c.update(frame, robot)

    def _substeps(
        self,
        solver: object,
        comps: list[Component],
        frame: FrameInput,
        relaxations: list[Relaxation],
        k: int,
        budget: float,
    ) -> list[Component]:
        """K sub-steps of the frame, each with budget/K of velocity, pairs re-selected in between."""
        robot = self.placo_robot
        solver.dt = budget / k  # type: ignore[attr-defined]
        kept: list[Component] = []
        for i in range(k):
            if i:  # every component from the sub-step's pose
                for c in comps:
                    c.update(frame, robot)
            for c in self._solve_with_relaxation(solver, comps, frame, relaxations):
                if c not in kept:
                    kept.append(c)
        return kept

    def _joint_step(self, q0: NDArray[np.float64]) -> float:
        """Largest joint move (rad) from configuration ``q0`` to the current one, the floating
        base's rotation included (its linearisation is as good as a joint's: a flight QP that
        turned the base by 1 rad with the joints nearly still threw TALOS 50 cm up for a frame)."""
        q = np.asarray(self.placo_robot.state.q)  # type: ignore[attr-defined]
        joints = float(np.max(np.abs(q[7:] - q0[7:]), initial=0.0))
        # Angle between the two base orientations: 2 acos |<quat0, quat>|.
        dot = min(1.0, abs(float(np.dot(q[3:7], q0[3:7]))))
        return max(joints, 2.0 * float(np.arccos(dot)))

    def _drifted(self) -> bool:
        """Whether a held foot drifted further from its pose than the correction passes can take
        back (their velocity budget is a few percent of the frame's): a fast swing leg moves the
        planted one's linearised contact off by a centimetre in one step."""
        return self._feet is not None and self._feet.residual_m(self.placo_robot) > _REDO_RESIDUAL_M

    def _penetrates_at(self, q: NDArray[np.float64]) -> bool:
        """``_penetrates`` at configuration ``q`` (nq,); the current configuration is kept."""
        robot = self.placo_robot
        q_now = np.array(robot.state.q)  # type: ignore[attr-defined]
        robot.state.q = q  # type: ignore[attr-defined]
        robot.update_kinematics()  # type: ignore[attr-defined]
        crossing = self._penetrates()
        robot.state.q = q_now  # type: ignore[attr-defined]
        robot.update_kinematics()  # type: ignore[attr-defined]
        return crossing

    def _penetrates(self) -> bool:
        """Whether two solver bodies interpenetrate, or a body is more than 2 mm below the ground."""
        return self._penetration() is not None

    def _penetration(self) -> str | None:
        """"self_collision" if two solver bodies interpenetrate, "ground" if a body is more than
        2 mm below the ground (or a lifted foot below the swing floor), else None.

        Every active pair at the pose reached, an exact distance where its bounding capsules
        overlap (or reach below the plane's limit). A planted foot is held at ground level by its
        hard contact: its ground pairs need no check.
        """
        if self._collision is None:
            return None
        pr = self.placo_robot
        feet = self._feet
        planted = self._no_planted
        if feet is not None and any(pose is not None for pose in feet.poses):
            planted = np.zeros_like(self._floor_mask)
            for pose, geoms in zip(feet.poses, self.bodies.foot_geometries):
                if pose is not None:
                    planted[list(geoms)] = True
        # Each capsule contains its body: only pairs whose capsules overlap (or reach below their
        # limit) can, and only those get an exact distance.
        _, bounds = self._collision.lower_bounds()
        if not len(bounds):
            return None
        pairs = self._collision.selected_array()
        a, b = pairs[:, 0], pairs[:, 1]
        plane = self._floor_mask[a] | self._floor_mask[b]
        # The ground half-space sits margin + 1 mm below z = 0 (the swing floor likewise below its
        # height): a body more than 2 mm below it is past the metric's tolerance and is redone.
        limits = np.where(plane, self.robot.problem.margin_m - 1e-3, 0.0)
        check = (bounds < limits) & ~(plane & (planted[a] | planted[b]))
        if not check.any():
            return None
        idx = np.flatnonzero(check)
        exact = self._exact(np.asarray(pr.state.q), [(int(pairs[i, 0]), int(pairs[i, 1])) for i in idx])  # type: ignore[attr-defined]
        hit = exact < limits[idx]
        if not hit.any():
            return None
        return "self_collision" if bool(np.any(~plane[idx][hit])) else "ground"

    def _converge_first(self, solver: object, comps: list[Component], frame: FrameInput) -> None:
        """Converge onto the first frame, the velocity limits a trust region (the clip starts at rest).

        An iteration that is infeasible is retried with the relaxation machinery (not reported:
        frame 0 is solved, and reported, afterwards), so the start never stalls half-way.
        """
        # The velocity limits become a trust region: each iteration moves the fastest joint at most
        # ``max_step_rad`` (a full Newton step from the nominal pose swung a hand 5 cm into the
        # torso: the avoidance rows are linearised and only hold for short steps).
        solver.enable_velocity_limits(True)  # type: ignore[attr-defined]
        frame_dt = solver.dt  # type: ignore[attr-defined]
        solver.dt = self.config.max_step_rad / float(np.max(self._step_limit))  # type: ignore[attr-defined]
        velocity = [c for c in comps if c.name == "velocity_limits"]
        feet = [c for c in comps if isinstance(c, FootContacts)]
        for f in feet:
            f.settling = True
        scratch: list[Relaxation] = []
        kp_frames = self._kp_frames
        # First free (the feet go where the targets put them), then with frame 0's contacts, which
        # freeze the feet where they arrived and set them flat on the ground before the clip starts.
        free = dataclasses.replace(frame, contacts=np.zeros(2, dtype=bool))
        for phase, n in ((free, self.config.initial_iterations), (frame, self.config.initial_iterations // 2)):
            for c in comps:
                c.update(phase, self.placo_robot)
            errors: list[float] = []
            for _ in range(n):
                before = np.array(self.placo_robot.state.q)  # type: ignore[attr-defined]
                for c in self._solve_with_relaxation(solver, comps, phase, scratch):
                    c.tighten()
                if scratch and scratch[-1].constraint == "hold":
                    break
                moved = np.asarray(self.placo_robot.state.q) - before  # type: ignore[attr-defined]
                if float(np.max(np.abs(moved))) < self.config.converged_step:
                    break  # converged (each iteration is a full Newton step on the soft tasks)
                # Or no longer getting closer: a joint chattering between two poses at its trust
                # region, the targets still 6 cm off (TALOS on the shipped dance: 57 iterations
                # of ±0.07 rad, then 60 more alternating infeasible and relaxed steps).
                reached = np.array([np.asarray(self.placo_robot.get_T_world_frame(f))[:3, 3] for f in kp_frames])  # type: ignore[attr-defined]
                errors.append(float(np.mean(np.linalg.norm(reached - phase.targets, axis=1))))
                if len(errors) > _PLATEAU_ITERATIONS and errors[-1 - _PLATEAU_ITERATIONS] - errors[-1] < _PLATEAU_M:
                    break
        for f in feet:
            f.settling = False
        for c in comps:
            c.update(frame, self.placo_robot)
        for c in velocity:  # the component owns the solver's velocity-limit switch
            c.tighten()
        solver.dt = frame_dt  # type: ignore[attr-defined]
        solver.enable_velocity_limits(self.config.velocity_limits)  # type: ignore[attr-defined]

    def _solve_with_relaxation(
        self,
        solver: object,
        comps: list[Component],
        frame: FrameInput,
        relaxations: list[Relaxation],
    ) -> list[Component]:
        """Solve; if infeasible, find which hard constraint to relax (alone first, then cumulatively).

        Returns the components left relaxed (the caller tightens them after the frame).
        """
        robot = self.placo_robot
        if self._try(solver):
            return []
        paused: list[Component] = []
        feet = self._feet
        if feet is not None and feet.pause_settling(early=True):
            # A foot settling in the air first waits where it is (every hard constraint kept):
            # with the self-collision made soft instead, G1's foot settling flat next to the other
            # one sank 6 mm into it (CMU 61_10 at 60 fps).
            relaxations.append(Relaxation(frame.index, feet.name))
            paused = [feet]
            for comp in comps:
                comp.update(frame, robot)
            if self._try(solver):
                return paused
        order = [c for name in RELAXATION_ORDER for c in comps if c.name == name]
        for c in order:  # one culprit? (a component may relax in stages, least first)
            if c.name not in RELAX_ALONE:
                continue
            changed = False
            while c.relax():
                changed = True
                for comp in comps:
                    comp.update(frame, robot)
                if self._try(solver):
                    relaxations.append(Relaxation(frame.index, c.name))
                    return paused + [c]
            if not changed:
                continue
            c.tighten()
            for comp in comps:
                comp.update(frame, robot)
        relaxed: list[Component] = list(paused)
        for c in order:  # several: relax in the stated order until feasible
            while c.relax():
                if c not in relaxed:
                    relaxed.append(c)
                    relaxations.append(Relaxation(frame.index, c.name))
                for comp in comps:
                    comp.update(frame, robot)
                if len(relaxed) == 1 + len(paused) and c.name in RELAX_ALONE:
                    continue  # tried alone above
                if self._try(solver):
                    return relaxed
        log.warning("frame %d: infeasible even relaxed; holding the previous pose", frame.index)
        if log.isEnabledFor(logging.DEBUG):
            solver.dump_status()  # type: ignore[attr-defined]
        relaxations.append(Relaxation(frame.index, "hold"))
        return relaxed

    def _try(self, solver: object) -> bool:
        """One QP step; on success the state is updated (joints clamped into their limits)."""
        robot = self.placo_robot
        start = time.perf_counter()
        if self._collision is not None:
            self._collision.sync()
        try:
            solver.solve(True)  # type: ignore[attr-defined]
        except RuntimeError:
            return False
        finally:
            self._qp_count += 1
            self._qp_time += time.perf_counter() - start
        # The QP meets the limits to solver tolerance; a joint left 1e-16 beyond its limit makes
        # the next hard QP infeasible, so clamp into the limits exactly.
        q = np.asarray(robot.state.q)  # type: ignore[attr-defined]
        q[7:] = np.clip(q[7:], self._lower, self._upper)
        robot.state.q = q  # type: ignore[attr-defined]
        robot.update_kinematics()  # type: ignore[attr-defined]
        return True
