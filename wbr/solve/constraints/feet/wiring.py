"""The foot contacts' placo wiring: four tasks per foot, set from the state machine's commands.

Per foot (``SOLE_FRAMES`` order): the sole frame task (a planted foot's pose, hard; a swing foot's
orientation, soft and yaw free), a horizontal position task (the low-band hold, hard, or the soft
lift-off and landing pulls), a vertical position task (the soft descent and band-exit pulls) and
an orientation task (the low-band hold). The logic is ``FeetState``'s; this module measures the
soles, hands the state machine their poses and applies its ``FootCommand``s.
"""

from __future__ import annotations

import numpy as np
from numpy.typing import NDArray

from wbr.geometry.polygon import convex_polygon_clockwise, sole_corners
from wbr.robot.model import RobotModel
from wbr.robot.typing import GeometryModel
from wbr.skeleton import JOINT_INDEX
from wbr.solve.component import ClipInput, ComponentBase, ComponentState, FrameInput
from wbr.solve.config import FeetConfig
from wbr.solve.constraints.feet.state import HARD, SWING, FeetState, FootCommand, FootGeometry
from wbr.solve.placo_robot import SOLE_FRAMES
from wbr.solve.placo_types import (
    FrameTask,
    KinematicsSolver,
    OrientationTask,
    PinModel,
    PlacoRobot,
    PositionTask,
)


def _rest_sole_offsets(model: RobotModel) -> tuple[NDArray[np.float64], ...]:
    """Per foot, the sole centre relative to the ankle keypoint in the foot's heading frame (xy)."""
    import pinocchio as pin

    from wbr.robot.kinematics import rest_keypoints

    pm: PinModel = model.model
    data = pm.createData()
    pin.framesForwardKinematics(pm, data, model.q_nominal)
    kp = rest_keypoints(model)
    out = []
    for (ankle, toe), foot in zip(((JOINT_INDEX["left_ankle"], JOINT_INDEX["left_toe"]), (JOINT_INDEX["right_ankle"], JOINT_INDEX["right_toe"])), model.problem.feet):
        sole = data.oMf[pm.getFrameId(foot.frame)].act(np.asarray(foot.sole_offset))
        heading = kp[toe, :2] - kp[ankle, :2]
        yaw = float(np.arctan2(heading[1], heading[0]))
        c, s_ = np.cos(-yaw), np.sin(-yaw)
        d = sole[:2] - kp[ankle, :2]
        out.append(np.array([c * d[0] - s_ * d[1], s_ * d[0] + c * d[1]]))
    return tuple(out)


def _footprints(model: RobotModel) -> tuple[NDArray[np.float64], ...]:
    """Per foot, the ground projection (N, 2) of its collision geometry in its sole frame (m)."""
    from wbr.geometry.shapes import geometry_points

    pm: PinModel = model.model
    cm: GeometryModel = model.collision_model
    out = []
    for foot in model.problem.feet:
        fid = pm.getFrameId(foot.frame)
        frame = pm.frames[fid]
        fr, ft = np.asarray(frame.placement.rotation), np.asarray(frame.placement.translation)
        pts = []
        for go in cm.geometryObjects:
            if go.parentJoint != frame.parentJoint:
                continue
            p = geometry_points(go.geometry) @ np.asarray(go.placement.rotation).T + np.asarray(go.placement.translation)
            pts.append((p - ft) @ fr - np.asarray(foot.sole_offset))  # joint frame -> sole frame
        if pts:  # the outline only (foot meshes may have over a thousand vertices)
            out.append(np.asarray(convex_polygon_clockwise(np.concatenate(pts)[:, :2])))
        else:
            out.append(sole_corners(np.eye(4), foot.half_length, foot.half_width))
    return tuple(out)


def foot_geometry(
    model: RobotModel, clearance_m: tuple[float, float], foot_points: tuple[NDArray[np.float64], ...] = (), config: FeetConfig | None = None
) -> FootGeometry:
    """The ``FootGeometry`` of ``model``'s feet (pinocchio reads, once per solver).

    Args:
        model: the robot.
        clearance_m: per foot, how far its hull reaches below the sole plane (m).
        foot_points: per foot, (N, 3) its hulls' vertices in the sole frame (m).
        config: gives the slack two planted feet keep beyond the collision margin.
    """
    cfg = config or FeetConfig()
    return FootGeometry(
        half_sizes=tuple((f.half_length, f.half_width) for f in model.problem.feet),
        clearance_m=clearance_m,
        footprints=_footprints(model),
        hull_points=tuple(np.asarray(p, dtype=float) for p in foot_points),
        sole_from_ankle=_rest_sole_offsets(model),
        feet_gap_m=model.problem.margin_m + cfg.feet_gap_slack_m,
    )


class FootContacts(ComponentBase):
    """A foot in contact is flat on the ground and does not move until the contact ends (hard);
    a swing foot is kept level, held near the ground, pulled over its contacts (see
    ``wbr.solve.constraints.feet.state``).

    Implements ``SupportFeet`` (read by the balance and collision components) and ``SwingFeet``
    (read by the ground and clearance components).

    Args:
        model: the robot.
        geometry: the feet's shapes (``foot_geometry``).
        config: the state machine's thresholds.
    """

    name = "foot_contact"
    relax_rank: int | None = 2

    def __init__(self, model: RobotModel, geometry: FootGeometry, config: FeetConfig | None = None) -> None:
        self.state = FeetState(geometry, config)
        self._weight = model.problem.weights.foot_orientation
        self._relaxed_weight = self.state.config.relaxed_weight
        self._robot: PlacoRobot | None = None
        self._tasks: list[FrameTask] = []
        self._locks: list[PositionTask] = []
        self._drops: list[PositionTask] = []
        self._turns: list[OrientationTask] = []

    # -- SupportFeet / SwingFeet ---------------------------------------------------------------

    @property
    def version(self) -> int:
        """Increases whenever a planted pose changes (``FeetState.version``)."""
        return self.state.version

    @property
    def contacts_hard(self) -> bool:
        """Whether the planted contacts are hard (not relaxed) now."""
        return self.state.hard

    @property
    def planted(self) -> tuple[bool, bool]:
        """Per foot, whether it is planted (its contact enforced) now."""
        return (self.state.poses[0] is not None, self.state.poses[1] is not None)

    @property
    def swing_clear(self) -> tuple[bool, ...]:
        """Per foot, whether it keeps above the swing floor now."""
        return tuple(self.state.swing_clear)

    @property
    def pending(self) -> tuple[bool, ...]:
        """Per foot, whether its contact has started and it is coming down to it."""
        return tuple(self.state.pending)

    def support_polygon(self) -> list[NDArray[np.float64]]:
        """Clockwise support polygon (ground plane) of the planted feet; [] if none."""
        return self.state.support_polygon()

    def planned_supports(self) -> list[NDArray[np.float64] | None]:
        """Per frame, the planned contacts' support polygon (``FeetState.planned_supports``)."""
        return self.state.planned_supports()

    def plan_contacts(self) -> NDArray[np.bool_]:
        """(T, 2) the clip's contacts."""
        return self.state.plan_contacts()

    # -- the component protocol ----------------------------------------------------------------

    def attach(self, solver: KinematicsSolver, robot: PlacoRobot) -> None:
        self._robot = robot
        for frame in SOLE_FRAMES:
            task = solver.add_frame_task(frame, np.eye(4))
            task.configure(frame, "soft", 0.0, 0.0)
            self._tasks.append(task)
            lock = solver.add_position_task(frame, np.zeros(3))
            lock.mask.set_axises("xy", "task")
            lock.configure(f"lock_{frame}", "soft", 0.0)
            self._locks.append(lock)
            drop = solver.add_position_task(frame, np.zeros(3))
            drop.mask.set_axises("z", "task")
            drop.configure(f"drop_{frame}", "soft", 0.0)
            self._drops.append(drop)
            turn = solver.add_orientation_task(frame, np.eye(3))
            turn.configure(f"turn_{frame}", "soft", 0.0)
            self._turns.append(turn)

    def prepare(self, clip: ClipInput) -> None:
        self.state.plan(clip.targets, clip.contacts)

    def set_first_frame(self, on: bool) -> None:
        self.state.settling = on

    def _poses(self, robot: PlacoRobot) -> tuple[NDArray[np.float64], ...]:
        return tuple(np.asarray(robot.get_T_world_frame(name)) for name in SOLE_FRAMES)

    def update(self, frame: FrameInput, robot: PlacoRobot) -> None:
        for i, cmd in enumerate(self.state.step(frame, self._poses(robot))):
            self._apply(i, cmd)

    def _apply(self, i: int, cmd: FootCommand) -> None:
        name = SOLE_FRAMES[i]
        task, lock, drop, turn = self._tasks[i], self._locks[i], self._drops[i], self._turns[i]
        task.T_world_frame = cmd.sole_pose
        if cmd.sole == SWING:
            task.configure(name, "soft", 0.0, self._weight)
        else:
            self._configure(task, name, hard=cmd.sole == HARD)
        if cmd.drop_z is not None:
            drop.target_world = np.array([0.0, 0.0, cmd.drop_z])
        drop.configure(f"drop_{name}", "soft", cmd.drop_weight)
        if cmd.turn_rot is not None:
            turn.R_world_frame = cmd.turn_rot
        if cmd.turn_hard:
            turn.configure(f"turn_{name}", "hard", 1.0)
        else:
            turn.configure(f"turn_{name}", "soft", cmd.turn_weight)
        if cmd.lock_xy is not None:
            lock.target_world = np.array([cmd.lock_xy[0], cmd.lock_xy[1], 0.0])
        if cmd.lock_hard:
            lock.configure(f"lock_{name}", "hard", 1.0)
        else:
            lock.configure(f"lock_{name}", "soft", cmd.lock_weight)

    def _configure(self, task: FrameTask, name: str, hard: bool) -> None:
        if hard:
            task.configure(name, "hard", 1.0, 1.0)
        else:
            task.configure(name, "soft", self._relaxed_weight, self._relaxed_weight * self._weight)

    def relax(self) -> bool:
        was_hard = self.state.hard
        changed = self.state.relax(None if self._robot is None else self._poses(self._robot))
        if was_hard and not self.state.hard:
            for i, (task, name) in enumerate(zip(self._tasks, SOLE_FRAMES)):
                if self.state.active[i]:
                    self._configure(task, name, hard=False)
        return changed

    def tighten(self) -> None:
        self.state.tighten()

    def pause(self) -> bool:
        return self.state.pause_settling(None if self._robot is None else self._poses(self._robot), early=True)

    def snapshot(self) -> ComponentState:
        return self.state.snapshot()

    def restore(self, state: ComponentState) -> None:
        self.state.restore(state)

    def export_state(self) -> ComponentState:
        return {**self.state.snapshot(), **{f"plan.{k}": v for k, v in self.state.plan_state().items()}}

    def import_state(self, state: ComponentState) -> None:
        self.state.load_plan_state({k[5:]: v for k, v in state.items() if k.startswith("plan.")})
        self.state.restore({k: v for k, v in state.items() if not k.startswith("plan.")})

    def residual_m(self, robot: PlacoRobot) -> float:
        return self.state.residual_m(self._poses(robot))

    def min_substeps(self) -> int:
        # A foot leaving or reaching the ground is held horizontally, hard and linearised: its
        # lift is split so that the hold does not drift (the drift reads as slip).
        return 2 if self.state.holding_low() else 1

    def rigid_anchor(self) -> tuple[str, NDArray[np.float64]] | None:
        hold = self.state.single_hold()
        return None if hold is None else (SOLE_FRAMES[hold[0]], hold[1])

    def enforced_contacts(self) -> tuple[bool, ...] | None:
        return self.planted
