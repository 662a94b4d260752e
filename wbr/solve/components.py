"""Tasks and constraints of the per-frame QP, one small class each, with one contract.

A component is attached once to a placo ``KinematicsSolver`` (``attach``), given each frame's
input (``update``), and, when the hard problem is infeasible, asked to relax (``relax``: make its
hard part soft, return whether it did) and later to tighten again (``tighten``). The solver only
stacks components; adding a constraint never edits the solver.
"""

from __future__ import annotations

from dataclasses import dataclass
from typing import Protocol

import numpy as np
from numpy.typing import NDArray

from wbr.geometry.capsules import segment_segment_distance
from wbr.geometry.polygon import convex_polygon_clockwise, separation, sole_corners
from wbr.geometry.rotations import frame_from_points, yaw_rotation
from wbr.geometry.shapes import geometry_points
from wbr.robot.model import RobotModel
from wbr.skeleton import JOINT_INDEX
from wbr.solve.config import SolverConfig
from wbr.solve.collision_model import SWING_FLOOR_M
from wbr.solve.placo_robot import SOLE_FRAMES, keypoint_frame

#: A planted foot is re-planted where it is (``FootContacts.relax``) only if its lowest point is
#: this close to the ground (m): a foot still settling from higher up keeps its flat pose.
_REPLANT_HEIGHT_M = 0.003

#: Frames a foot held in the low band may stay off the ground (lowest point at or above the swing
#: floor) before the hold lets go (``FootContacts.update``).
_BAND_ALOFT_FRAMES = 2

#: Longest a settling foot may be paused, per contact, before any other relaxation is tried (s).
_EARLY_PAUSE_S = 0.1
#: ... and only for a foot whose footprint is within this of the other planted foot's (m).
_EARLY_PAUSE_GAP_M = 0.03
_FREE_POLYGON = [np.array([-100.0, 100.0]), np.array([100.0, 100.0]), np.array([100.0, -100.0]), np.array([-100.0, -100.0])]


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


class Component(Protocol):
    """Contract of a task or constraint of the per-frame QP."""

    name: str

    def attach(self, solver: object, robot: object) -> None:
        """Create the placo tasks/constraints on ``solver`` (robot: the placo RobotWrapper)."""

    def update(self, frame: FrameInput, robot: object) -> None:
        """Set this frame's targets (called before each solve)."""

    def relax(self) -> bool:
        """Make the hard part soft, or its next part when it relaxes in stages (least important
        first); return True if anything changed (False once everything is soft)."""

    def tighten(self) -> None:
        """Restore the hard part."""


class SoftComponent:
    """A component with nothing hard in it: relaxing it changes nothing."""

    name = "soft"

    def relax(self) -> bool:
        """Nothing to relax."""
        return False

    def tighten(self) -> None:
        """Nothing to tighten."""


class KeypointTracking(SoftComponent):
    """Soft position tasks pulling each keypoint frame toward its target."""

    name = "keypoints"

    def __init__(self, model: RobotModel, weights: NDArray[np.float64]) -> None:
        self._names = [k.name for k in model.problem.keypoints]
        self._weights = weights * model.problem.weights.keypoint
        self._tasks: list[object] = []

    def attach(self, solver: object, robot: object) -> None:
        for name, w in zip(self._names, self._weights):
            task = solver.add_position_task(keypoint_frame(name), np.zeros(3))  # type: ignore[attr-defined]
            task.configure(f"kp_{name}", "soft", float(w))
            self._tasks.append(task)

    def update(self, frame: FrameInput, robot: object) -> None:
        for task, target in zip(self._tasks, frame.targets):
            task.target_world = target  # type: ignore[attr-defined]


class BodyOrientation(SoftComponent):
    """Soft orientation tasks: pelvis from the hips and spine, torso from the shoulders and neck."""

    name = "orientation"

    def __init__(self, model: RobotModel) -> None:
        p = model.problem
        self._frames = (p.pelvis_frame, p.torso_frame)
        self._weights = (p.weights.pelvis_orientation, p.weights.torso_orientation)
        self._tasks: list[object] = []
        self._key: tuple[int, object] | None = None

    def attach(self, solver: object, robot: object) -> None:
        for frame, w in zip(self._frames, self._weights):
            task = solver.add_orientation_task(frame, np.eye(3))  # type: ignore[attr-defined]
            task.configure(f"orient_{frame}", "soft", float(w))
            self._tasks.append(task)

    def update(self, frame: FrameInput, robot: object) -> None:
        if self._key is not None and self._key[0] == frame.index and self._key[1] is frame.targets:
            return  # the same frame again (sub-steps, relaxation retries): targets already set
        self._key = (frame.index, frame.targets)
        t = frame.targets
        j = JOINT_INDEX
        pelvis = frame_from_points(t[j["left_hip"]], t[j["right_hip"]], t[j["pelvis"]], t[j["spine"]])
        torso = frame_from_points(t[j["left_shoulder"]], t[j["right_shoulder"]], t[j["spine"]], t[j["neck"]])
        self._tasks[0].R_world_frame = pelvis  # type: ignore[attr-defined]
        self._tasks[1].R_world_frame = torso  # type: ignore[attr-defined]


class Posture(SoftComponent):
    """Soft regulariser of every joint toward the robot's nominal stance."""

    name = "posture"

    def __init__(self, model: RobotModel) -> None:
        self._targets = dict(zip(model.joint_names, model.q_nominal[7:].tolist()))
        self._weight = model.problem.weights.posture

    def attach(self, solver: object, robot: object) -> None:
        task = solver.add_joints_task()  # type: ignore[attr-defined]
        task.set_joints(self._targets)
        task.configure("posture", "soft", self._weight)

    def update(self, frame: FrameInput, robot: object) -> None:
        pass


def _settle(
    pose: NDArray[np.float64],
    final: NDArray[np.float64],
    pivot: NDArray[np.float64],
    step_m: float,
    step_rad: float,
    step_xy_m: float,
) -> NDArray[np.float64] | None:
    """``pose`` (4, 4) moved toward ``final`` by at most ``step_m`` vertically, ``step_xy_m``
    horizontally and ``step_rad`` in rotation; None once there.

    The foot turns about ``pivot`` (3,), a point fixed in the sole frame (its lowest corner when
    it came down): a foot landing on a corner rolls onto its sole about that corner instead of
    dragging it along the ground (a foot landing 25° tilted and turned flat about its sole centre
    slid its corner 4–5 mm per frame). ``final`` must put the pivot where ``pose`` has it,
    horizontally. A settling foot keeps its horizontal position unless its frozen pose was moved
    clear of the other foot (``FootContacts.clear_of_other``); it then first slides there, as it
    is, along the separating axis, and only then comes down and turns flat (flattening next to
    the other foot would swing its heel or toe into it).
    """
    out = pose.copy()
    here = pose[:3, :3] @ pivot + pose[:3, 3]
    there = final[:3, :3] @ pivot + final[:3, 3]
    dxy = there[:2] - here[:2]
    dist = float(np.hypot(dxy[0], dxy[1]))
    if dist > step_xy_m:
        out[:2, 3] = pose[:2, 3] + dxy * (step_xy_m / dist)
        return out
    dz = there[2] - here[2]
    point = np.array([there[0], there[1], here[2] + float(np.clip(dz, -step_m, step_m))])
    rel = pose[:3, :3].T @ final[:3, :3]
    angle = float(np.arccos(np.clip((np.trace(rel) - 1.0) / 2.0, -1.0, 1.0)))
    if angle <= step_rad:
        out[:3, :3] = final[:3, :3]
    else:
        axis = np.array([rel[2, 1] - rel[1, 2], rel[0, 2] - rel[2, 0], rel[1, 0] - rel[0, 1]]) / (2.0 * np.sin(angle))
        k = np.array([[0.0, -axis[2], axis[1]], [axis[2], 0.0, -axis[0]], [-axis[1], axis[0], 0.0]])
        a = step_rad
        out[:3, :3] = pose[:3, :3] @ (np.eye(3) + np.sin(a) * k + (1.0 - np.cos(a)) * (k @ k))
    out[:3, 3] = point - out[:3, :3] @ pivot
    if abs(dz) <= step_m and angle <= step_rad:
        return None
    return out


def _smoothstep(x: float) -> float:
    x = min(max(x, 0.0), 1.0)
    return x * x * (3.0 - 2.0 * x)


class FootContacts:
    """A foot in contact is flat on the ground and does not move until the contact ends (hard).

    When a contact starts and the foot is down (lowest point within ``freeze_height_m``; until
    then the contact is *pending*: the foot comes down over its landing point at ``descent_m_s``,
    soft), its pose is frozen: horizontal position and yaw as reached, sole on the ground and flat,
    settled onto at ``settle_m_s`` / ``settle_rad_s`` (hard throughout); a frozen pose closer to the
    other planted foot than the collision margin is first slid clear of it, at ``settle_xy_m_s``
    (``clear_of_other``). With no other foot planted
    a pending foot within ``snap_height_m`` is planted at once (the floating base must not jump).

    Around contacts a soft horizontal (xy-masked) task holds the swing foot over its last contact
    pose for ``lock_s`` after lift-off and pulls it over its landing point for ``lock_s`` before
    touch-down (landing point and heading from the targets' ankle and toe at the contact's first
    frame). Two rules depend on the robot's state, not on time, so they hold at any frame rate:
    within the low band (lowest point under ``SWING_FLOOR_M`` + 1 cm, decided once per frame) a
    foot's horizontal position and orientation are held (hard) while it lifts; above it, a swing
    foot keeps over the swing floor (``swing_clear``, read by ``Ground``). Every frame in which a
    foot touches, and the central difference that measures its slip, so sees it still.
    """

    name = "foot_contact"

    def __init__(
        self,
        model: RobotModel,
        clearance_m: tuple[float, float],
        lock_s: float = 0.1,
        lock_weight: float = 1000,
        freeze_height_m: float = 0.015,
        descent_m_s: float = 1.0,
        snap_height_m: float = 0.05,
        settle_m_s: float = 0.3,
        settle_rad_s: float = 3.0,
        settle_xy_m_s: float = 0.08,
        foot_points: tuple[NDArray[np.float64], ...] = (),
    ) -> None:
        self._model = model
        # Per foot, (N, 3) its shapes' hull vertices in the sole frame: a settling foot's pose is
        # kept with all of them above the ground (``_above_ground``).
        self._foot_points = tuple(np.asarray(p, dtype=float) for p in foot_points)
        # Touch-down: pending until the foot is down, then settling onto the frozen pose.
        self._freeze_height = freeze_height_m
        self._descent = descent_m_s
        self._snap_height = snap_height_m
        self._settle_m_s = settle_m_s
        self._settle_rad_s = settle_rad_s
        self._settle_xy_m_s = settle_xy_m_s
        self._footprints = self._foot_footprints()
        self._feet_gap = model.problem.margin_m + 2e-3
        self.pending = [False, False]
        self._approach: list[NDArray[np.float64] | None] = [None, None]
        self._approach_frame = [-1, -1]
        self._pivots = [np.zeros(3), np.zeros(3)]  # per foot, the sole-frame point a settling foot turns about
        # The low band: the held horizontal position and orientation, decided once per frame.
        self._low_xy: list[NDArray[np.float64] | None] = [None, None]
        self._low_rot: list[NDArray[np.float64] | None] = [None, None]
        self._band_frame = [-1, -1]
        self._band_low = [False, False]
        # Per foot, frames begun off the ground (lowest point at or above the swing floor) since it
        # was held in the band; from ``_BAND_ALOFT_FRAMES`` on, the hold is off until the foot comes
        # down or its contact is pending.
        self._band_aloft = [0, 0]
        self._early_pauses = [0, 0]  # per foot, early pauses of its settling in this contact
        self._fps = 30.0  # the clip's rate, from the last update
        # placo tasks per foot: sole pose, xy lock, z pull, orientation hold.
        self._tasks: list[object] = []
        self._locks: list[object] = []
        self._drops: list[object] = []
        self._turns: list[object] = []
        self._clearance = clearance_m
        self._weight = model.problem.weights.foot_orientation
        self._lock_s = lock_s
        self._lock_weight = lock_weight
        self._active = [False, False]
        self._hard = True
        self._band_hard = True  # the low-band holds (a lifting or landing foot), relaxed first
        self._replanted = False  # this frame's planted feet were re-planted where they are (relax stage 3)
        self._paused = False  # this frame's settling feet were paused where they are (relax stage 1)
        self._robot: object | None = None
        self.poses: list[NDArray[np.float64] | None] = [None, None]
        self._last: list[tuple[int, NDArray[np.float64]] | None] = [None, None]
        self._next_start: NDArray[np.int64] = np.zeros((0, 2), dtype=np.int64)
        self._landing: NDArray[np.float64] = np.zeros((0, 2, 2))
        self._sole_from_ankle = self._rest_sole_offsets()
        self._polygon: list[NDArray[np.float64]] = []
        self._polygon_key = -1
        self.version = 0  # bumped whenever a contact pose is frozen or released
        #: Per foot: keep above the swing floor (read by ``Ground``; see ``update``).
        self.swing_clear = [False, False]
        #: While True (the solver converging onto the first frame), the state-based swing rules are off.
        self.settling = False
        self._half = [(f.half_length, f.half_width) for f in model.problem.feet]

    def _rest_sole_offsets(self) -> list[NDArray[np.float64]]:
        """Per foot, the sole centre relative to the ankle keypoint in the foot's heading frame (xy)."""
        import pinocchio as pin

        from wbr.robot.kinematics import rest_keypoints

        m = self._model
        data = m.model.createData()  # type: ignore[attr-defined]
        pin.framesForwardKinematics(m.model, data, m.q_nominal)
        kp = rest_keypoints(m)
        out = []
        for (ankle, toe), foot in zip(((JOINT_INDEX["left_ankle"], JOINT_INDEX["left_toe"]), (JOINT_INDEX["right_ankle"], JOINT_INDEX["right_toe"])), m.problem.feet):
            sole = data.oMf[m.model.getFrameId(foot.frame)].act(np.asarray(foot.sole_offset))  # type: ignore[attr-defined]
            heading = kp[toe, :2] - kp[ankle, :2]
            yaw = float(np.arctan2(heading[1], heading[0]))
            c, s_ = np.cos(-yaw), np.sin(-yaw)
            d = sole[:2] - kp[ankle, :2]
            out.append(np.array([c * d[0] - s_ * d[1], s_ * d[0] + c * d[1]]))
        return out

    def _foot_footprints(self) -> list[NDArray[np.float64]]:
        """Per foot, the ground projection (N, 2) of its collision geometry in its sole frame (m)."""
        m = self._model
        model, cm = m.model, m.collision_model
        out = []
        for foot in m.problem.feet:
            fid = model.getFrameId(foot.frame)  # type: ignore[attr-defined]
            frame = model.frames[fid]  # type: ignore[attr-defined]
            fr, ft = np.asarray(frame.placement.rotation), np.asarray(frame.placement.translation)
            pts = []
            for go in cm.geometryObjects:  # type: ignore[attr-defined]
                if go.parentJoint != frame.parentJoint:
                    continue
                p = geometry_points(go.geometry) @ np.asarray(go.placement.rotation).T + np.asarray(go.placement.translation)
                pts.append((p - ft) @ fr - np.asarray(foot.sole_offset))  # joint frame -> sole frame
            if pts:  # the outline only (G1's foot meshes have over a thousand vertices)
                out.append(np.asarray(convex_polygon_clockwise(np.concatenate(pts)[:, :2])))
            else:
                out.append(sole_corners(np.eye(4), foot.half_length, foot.half_width))
        return out

    def _footprint(self, pose: NDArray[np.float64], foot: int) -> NDArray[np.float64]:
        """(N, 2) ground projection of foot ``foot`` flat at ``pose`` (4, 4)."""
        return self._footprints[foot] @ pose[:2, :2].T + pose[:2, 3]

    def clear_of_other(
        self, pose: NDArray[np.float64], foot: int, other_pose: NDArray[np.float64] | None = None
    ) -> NDArray[np.float64]:
        """A flat contact pose for ``foot``, moved horizontally clear of the other foot.

        Two flat feet on the ground closer than the collision margin (plus 2 mm) cannot both be
        held: the hard contacts and the hard self-collision constraint conflict for the whole
        stance. The new contact is moved along the separating axis of the two footprints (the
        ground projections of the feet's collision geometry), by as little as is needed. The
        other foot is taken at its frozen pose when planted, else at ``other_pose`` (a foot on
        or near the ground, held there by the low band), if given.
        """
        other = 1 - foot
        held = self.poses[other] if self.poses[other] is not None else other_pose
        if held is None:
            return pose
        fixed = self._footprint(held, other)
        out = pose.copy()
        for _ in range(3):
            gap, axis = separation(self._footprint(out, foot), fixed)
            if gap >= self._feet_gap - 1e-6:
                break
            out[:2, 3] += (self._feet_gap - gap) * axis
        return out

    def plan(self, targets: NDArray[np.float64], contacts: NDArray[np.bool_]) -> None:
        """Precompute, per frame and foot, the next contact's first frame and landing point (xy)."""
        n = contacts.shape[0]
        self._next_start = np.full((n, 2), -1, dtype=np.int64)
        self._landing = np.zeros((n, 2, 2))
        self._landing_yaw = np.zeros((n, 2))
        self._plan_contacts = np.asarray(contacts, dtype=bool).copy()
        feet = ((JOINT_INDEX["left_ankle"], JOINT_INDEX["left_toe"]), (JOINT_INDEX["right_ankle"], JOINT_INDEX["right_toe"]))
        for i, (ankle, toe) in enumerate(feet):
            nxt = -1
            for t in range(n - 1, -1, -1):
                if contacts[t, i] and (t == 0 or not contacts[t - 1, i]):
                    nxt = t
                self._next_start[t, i] = nxt if (nxt > t and not contacts[t, i]) else -1
            run_start = -1
            for t in range(n):
                if contacts[t, i] and (t == 0 or not contacts[t - 1, i]):
                    run_start = t
                start = self._next_start[t, i]
                if contacts[t, i]:
                    start = run_start  # a pending contact comes down over its own landing point
                if start >= 0:
                    a, h = targets[start, ankle, :2], targets[start, toe, :2] - targets[start, ankle, :2]
                    yaw = float(np.arctan2(h[1], h[0]))
                    c, s_ = np.cos(yaw), np.sin(yaw)
                    o = self._sole_from_ankle[i]
                    self._landing[t, i] = a + np.array([c * o[0] - s_ * o[1], s_ * o[0] + c * o[1]])
                    self._landing_yaw[t, i] = yaw

    def plan_contacts(self) -> NDArray[np.bool_]:
        """(T, 2) the contacts of the last ``plan``."""
        return self._plan_contacts

    def planned_supports(self) -> list[NDArray[np.float64] | None]:
        """Per frame of the last ``plan``, the support polygon (N, 2) of the planned contacts (each
        foot's sole rectangle at its landing point and heading), None where no foot is in contact."""
        out: list[NDArray[np.float64] | None] = []
        for t, cts in enumerate(self._plan_contacts):
            corners = []
            for i, foot in enumerate(self._model.problem.feet):
                if cts[i]:
                    pose = np.eye(4)
                    c, s_ = np.cos(self._landing_yaw[t, i]), np.sin(self._landing_yaw[t, i])
                    pose[:2, :2] = [[c, -s_], [s_, c]]
                    pose[:2, 3] = self._landing[t, i]
                    corners.append(sole_corners(pose, foot.half_length, foot.half_width))
            out.append(np.asarray(convex_polygon_clockwise(np.concatenate(corners))) if corners else None)
        return out

    def attach(self, solver: object, robot: object) -> None:
        self._robot = robot
        for frame in SOLE_FRAMES:
            task = solver.add_frame_task(frame, np.eye(4))  # type: ignore[attr-defined]
            task.configure(frame, "soft", 0.0, 0.0)
            self._tasks.append(task)
            lock = solver.add_position_task(frame, np.zeros(3))  # type: ignore[attr-defined]
            lock.mask.set_axises("xy", "task")
            lock.configure(f"lock_{frame}", "soft", 0.0)
            self._locks.append(lock)
            drop = solver.add_position_task(frame, np.zeros(3))  # type: ignore[attr-defined]
            drop.mask.set_axises("z", "task")
            drop.configure(f"drop_{frame}", "soft", 0.0)
            self._drops.append(drop)
            turn = solver.add_orientation_task(frame, np.eye(3))  # type: ignore[attr-defined]
            turn.configure(f"turn_{frame}", "soft", 0.0)
            self._turns.append(turn)

    def _lowest_corner(self, pose: NDArray[np.float64], foot: int) -> NDArray[np.float64]:
        """(3,) the lowest corner of foot ``foot``'s sole rectangle at ``pose`` (4, 4), in the sole
        frame, at the hull's reach below the sole plane (the point ``lowest_m`` measures)."""
        hl, hw = self._half[foot]
        r = pose[2, :3]
        return np.array([-np.sign(r[0]) * hl, -np.sign(r[1]) * hw, -self._clearance[foot]])

    def _above_ground(self, pose: NDArray[np.float64], foot: int) -> NDArray[np.float64]:
        """``pose`` (4, 4) of foot ``foot``'s sole, raised (if needed) so that no vertex of the
        foot's hulls is below the ground. The pivot of a tilted foot rolling flat is a corner of
        the sole rectangle; a foot landing on its toe at 40° reaches further down with its mesh
        (CMU 61_10 at 30 fps, TALOS: 7 mm into the ground while settling)."""
        if foot >= len(self._foot_points) or not len(self._foot_points[foot]):
            return pose
        low = float(np.min(self._foot_points[foot] @ pose[2, :3])) + float(pose[2, 3])
        if low >= 0.0:
            return pose
        out = pose.copy()
        out[2, 3] -= low
        return out

    def lowest_m(self, pose: NDArray[np.float64], foot: int) -> float:
        """Height (m) of the lowest point of foot ``foot``, its sole frame at ``pose`` (4, 4).

        The sole rectangle's lowest corner, less the hull's reach below the sole plane.
        """
        hl, hw = self._half[foot]
        r = pose[2, :3]
        return float(pose[2, 3] - self._clearance[foot] - abs(r[0]) * hl - abs(r[1]) * hw)

    def _wanted(self, frame: FrameInput, robot: object) -> tuple[list[bool], list[bool]]:
        """Per foot: (planted this frame, pending).

        A contact is frozen once the foot is down; until then it is *pending* (the foot comes
        down over its landing point) rather than snapped down in one frame, except when no other
        foot is planted and it is within ``snap_height_m`` of the ground.
        """
        wants = [bool(c) for c in frame.contacts]
        pending = [False, False]
        heights = [np.inf, np.inf]
        for i, name in enumerate(SOLE_FRAMES):
            if wants[i] and not self._active[i] and self._hard and not self.settling:
                pose = np.asarray(robot.get_T_world_frame(name))  # type: ignore[attr-defined]
                heights[i] = self.lowest_m(pose, i)
                pending[i] = heights[i] > self._freeze_height
        planted = [w and not p for w, p in zip(wants, pending)]
        if not any(planted) and any(pending):
            # The robot would stand on nothing (its free-floating base would jump): the lower
            # pending foot is planted now if it is nearly down.
            i = int(np.argmin([h if p else np.inf for h, p in zip(heights, pending)]))
            if heights[i] <= self._snap_height:
                planted[i], pending[i] = True, False
        return planted, pending

    def update(self, frame: FrameInput, robot: object) -> None:
        self._fps = frame.fps
        fps_lock = max(1.0, self._lock_s * frame.fps)
        planted, pendings = self._wanted(frame, robot)
        self.pending = pendings
        for i, (task, lock, frame_name) in enumerate(zip(self._tasks, self._locks, SOLE_FRAMES)):
            drop = self._drops[i]
            pending = pendings[i]
            if planted[i]:
                drop.configure(f"drop_{frame_name}", "soft", 0.0)  # type: ignore[attr-defined]
                if not self._active[i]:
                    current = np.asarray(robot.get_T_world_frame(frame_name))  # type: ignore[attr-defined]
                    # Flat, at the yaw reached, with the sole's lowest corner where it came down.
                    self._pivots[i] = self._lowest_corner(current, i)
                    pose = np.eye(4)
                    pose[:3, :3] = yaw_rotation(current[:3, :3])
                    pose[:2, 3] = (current[:3, :3] @ self._pivots[i])[:2] + current[:2, 3] - (pose[:3, :3] @ self._pivots[i])[:2]
                    pose[2, 3] = max(self._clearance[i], 0.0) + 1e-4
                    other = np.asarray(robot.get_T_world_frame(SOLE_FRAMES[1 - i]))  # type: ignore[attr-defined]
                    near = self.lowest_m(other, 1 - i) < SWING_FLOOR_M + 0.01  # the other foot is down or in the low band
                    self.poses[i] = self.clear_of_other(pose, i, other if near else None)
                    self._active[i] = True
                    self._early_pauses[i] = 0
                    self.version += 1
                    # The foot is held where it is and settles onto that pose at a bounded speed:
                    # snapped down and flattened in one step, the linearised hard contacts of
                    # both feet drift (a centimetre on the other, planted foot).
                    self._approach[i] = current.copy()
                    self._approach_frame[i] = frame.index
                if self._approach[i] is not None and self._approach_frame[i] != frame.index:
                    self._approach_frame[i] = frame.index
                    self._approach[i] = _settle(
                        self._approach[i], self.poses[i], self._pivots[i], self._settle_m_s / frame.fps, self._settle_rad_s / frame.fps, self._settle_xy_m_s / frame.fps
                    )
                    if self._approach[i] is None:
                        self.version += 1
                    else:
                        self._approach[i] = self._above_ground(self._approach[i], i)
                target = self.poses[i] if self._approach[i] is None else self._approach[i]
                task.T_world_frame = target  # type: ignore[attr-defined]
                self._configure(task, frame_name, hard=self._hard)
                lock.configure(f"lock_{frame_name}", "soft", 0.0)  # type: ignore[attr-defined]
                self._last[i] = (frame.index, self.poses[i])  # type: ignore[assignment]
                self.swing_clear[i] = False
                self._low_xy[i] = None
                self._band_aloft[i] = 0
                self._turns[i].configure(f"turn_{frame_name}", "soft", 0.0)  # type: ignore[attr-defined]
                continue
            if self._active[i]:
                self._active[i] = False
                self.poses[i] = None
                self._approach[i] = None
                self.version += 1
            # A swing foot is kept level (soft, yaw free): a pitched foot dips its heel or toe
            # into the ground while the keypoints above it clear it.
            current = np.array(robot.get_T_world_frame(frame_name))  # type: ignore[attr-defined]
            height = self.lowest_m(current, i)
            current[:3, :3] = yaw_rotation(current[:3, :3])
            task.T_world_frame = current  # type: ignore[attr-defined]
            task.configure(frame_name, "soft", 0.0, self._weight)
            # State rules, the same at any frame rate. Near the ground (lowest point below the
            # band) a foot moves only vertically: its horizontal position is held, hard, where it
            # entered the band, so every frame in which it touches (and the central difference
            # that measures its slip) sees it still. Above the band it keeps above the swing
            # floor (hard, with the ground constraint) until its contact is pending, and the soft
            # lift-off and landing pulls apply.
            band = SWING_FLOOR_M + 0.01
            # Decided at a frame's first update and kept through its sub-steps: a foot that rises
            # out of the band half-way through a frame must not slide in the rest of it.
            if self._band_frame[i] != frame.index or self.settling:
                self._band_frame[i] = frame.index
                held = self._low_xy[i] is not None
                # A held foot that has stayed off the ground for _BAND_ALOFT_FRAMES frames is let go
                # until it next comes down (it keeps above the swing floor): the frames on which it
                # touched, and their central differences, have it still. Held on, a foot the leg
                # could lift no higher than 2.9 cm stayed pinned while the targets walked away (G1,
                # a Bandai sideways walk: the other foot stepped on into a 1.1 m split, tracking 0.7 m).
                if height < SWING_FLOOR_M or pending:
                    self._band_aloft[i] = 0
                elif held or self._band_aloft[i] >= _BAND_ALOFT_FRAMES:
                    self._band_aloft[i] += 1
                released = self._band_aloft[i] >= _BAND_ALOFT_FRAMES
                self._band_low[i] = not self.settling and not released and (height < band or (held and height < band + 0.005))
            low = self._band_low[i]
            if pending:
                # Down over the landing point at a bounded speed (a hard pull would swing the
                # leg through an arc and drag the foot back and forth).
                floor_z = max(self._clearance[i], 0.0)
                z = max(floor_z, float(current[2, 3]) - self._descent / frame.fps)
                drop.target_world = np.array([0.0, 0.0, z])  # type: ignore[attr-defined]
                drop.configure(f"drop_{frame_name}", "soft", self._lock_weight)  # type: ignore[attr-defined]
            else:
                drop.configure(f"drop_{frame_name}", "soft", 0.0)  # type: ignore[attr-defined]
            turn = self._turns[i]
            if low:
                if self._low_xy[i] is None:
                    self._low_xy[i] = current[:2, 3].copy()
                    self._low_rot[i] = np.array(robot.get_T_world_frame(frame_name))[:3, :3]  # type: ignore[attr-defined]
                xy = self._low_xy[i]
                # The orientation is held too: turning about the sole centre would move the
                # foot's corners (its lowest points) along the ground.
                turn.R_world_frame = self._low_rot[i]  # type: ignore[attr-defined]
                if self._band_hard:
                    turn.configure(f"turn_{frame_name}", "hard", 1.0)  # type: ignore[attr-defined]
                else:
                    turn.configure(f"turn_{frame_name}", "soft", 10.0 * self._lock_weight)  # type: ignore[attr-defined]
                lock.target_world = np.array([xy[0], xy[1], 0.0])  # type: ignore[attr-defined]
                if not pending:  # lift out of the band before moving on (soft)
                    up = float(current[2, 3]) + (band + 0.01 - height)
                    drop.target_world = np.array([0.0, 0.0, up])  # type: ignore[attr-defined]
                    drop.configure(f"drop_{frame_name}", "soft", self._lock_weight)  # type: ignore[attr-defined]
                if self._band_hard:
                    lock.configure(f"lock_{frame_name}", "hard", 1.0)  # type: ignore[attr-defined]
                else:
                    lock.configure(f"lock_{frame_name}", "soft", 10.0 * self._lock_weight)  # type: ignore[attr-defined]
                self.swing_clear[i] = False
                continue
            self._low_xy[i] = None
            turn.configure(f"turn_{frame_name}", "soft", 0.0)  # type: ignore[attr-defined]
            self.swing_clear[i] = not self.settling  # pending too: it reaches the band, then comes down vertically
            w_lift = w_land = 0.0
            last = self._last[i]
            if last is not None:
                w_lift = _smoothstep(1.0 - (frame.index - last[0] - 1) / fps_lock)
            start = int(self._next_start[frame.index, i]) if frame.index < len(self._next_start) else -1
            if start >= 0:
                w_land = _smoothstep(1.0 - (start - frame.index - 1) / fps_lock)
            if not any(planted):
                # In flight nothing holds the floating base: a pull back toward the contact a foot
                # left would drag the whole robot there (traded off against the other foot's pull
                # toward its landing point, one QP to the next, it jumped back and forth by
                # decimetres). The landing pulls stay: they agree with each other.
                w_lift = 0.0
            if pending:
                w_land = 1.0
            if max(w_lift, w_land) <= 0.0:
                lock.configure(f"lock_{frame_name}", "soft", 0.0)  # type: ignore[attr-defined]
                continue
            if w_lift >= w_land and last is not None:
                xy, w = last[1][:2, 3], w_lift
            else:
                xy, w = self._landing[frame.index, i], w_land
            lock.target_world = np.array([xy[0], xy[1], 0.0])  # type: ignore[attr-defined]
            lock.configure(f"lock_{frame_name}", "soft", self._lock_weight * w)  # type: ignore[attr-defined]

    def save_state(self) -> tuple[object, ...]:
        """The per-frame contact state (planted, pending, held, released), for ``restore_state``."""
        return (
            list(self.pending),
            list(self._approach),
            list(self._approach_frame),
            list(self._pivots),
            list(self._low_xy),
            list(self._low_rot),
            list(self._band_frame),
            list(self._band_low),
            list(self._band_aloft),
            list(self._early_pauses),
            list(self._active),
            list(self.poses),
            list(self._last),
            list(self.swing_clear),
        )

    def restore_state(self, state: tuple[object, ...]) -> None:
        """Return to a state from ``save_state``: a frame redone from its start must not inherit a
        contact that a discarded attempt planted (a foot snapped down 4 cm up by a first sub-step,
        then held there, hard, from the frame's start: infeasible) or released."""
        (
            self.pending,
            self._approach,
            self._approach_frame,
            self._pivots,
            self._low_xy,
            self._low_rot,
            self._band_frame,
            self._band_low,
            self._band_aloft,
            self._early_pauses,
            self._active,
            self.poses,
            self._last,
            self.swing_clear,
        ) = (list(x) for x in state)  # type: ignore[call-overload]
        self.version += 1

    def _configure(self, task: object, name: str, hard: bool) -> None:
        if hard:
            task.configure(name, "hard", 1.0, 1.0)  # type: ignore[attr-defined]
        else:
            task.configure(name, "soft", 1e5, 1e5 * self._weight)  # type: ignore[attr-defined]

    @property
    def contacts_hard(self) -> bool:
        """Whether the planted contacts are hard (not relaxed) now."""
        return self._hard

    def holding_low(self) -> bool:
        """Whether a foot is held in the low band (horizontally fixed near the ground) now."""
        return any(xy is not None for xy in self._low_xy)

    def single_hold(self) -> tuple[str, NDArray[np.float64]] | None:
        """The sole frame and (4, 4) target pose of the one foot held hard (planted, or settling
        onto its contact) when nothing else holds a foot (no other contact, no low-band hold);
        else None. Such a foot's residual is removed exactly by moving the whole robot."""
        if not self._hard or self.holding_low():
            return None
        held = [
            (name, final if approach is None else approach)
            for final, approach, name in zip(self.poses, self._approach, SOLE_FRAMES)
            if final is not None
        ]
        return held[0] if len(held) == 1 else None

    def residual_m(self, robot: object) -> float:
        """Largest distance (metres) of a planted sole from its frozen pose, or of a sole held in the
        low band from its held horizontal position."""
        worst = 0.0
        if not self._hard:
            return worst
        for final, approach, xy, frame_name in zip(self.poses, self._approach, self._low_xy, SOLE_FRAMES):
            pose = final if approach is None else approach
            if pose is not None:
                current = np.asarray(robot.get_T_world_frame(frame_name))  # type: ignore[attr-defined]
                worst = max(worst, float(np.linalg.norm(current[:3, 3] - pose[:3, 3])))
            elif xy is not None and self._band_hard:  # a foot held in the low band (horizontal position only)
                current = np.asarray(robot.get_T_world_frame(frame_name))  # type: ignore[attr-defined]
                worst = max(worst, float(np.linalg.norm(current[:2, 3] - xy)))
        return worst

    def support_polygon(self, model: RobotModel) -> list[NDArray[np.float64]]:
        """Clockwise support polygon (ground plane) of the feet in contact; [] if none."""
        key = self.version
        if key == self._polygon_key:
            return self._polygon
        corners = [
            sole_corners(pose, f.half_length, f.half_width)
            for pose, f in zip(self.poses, model.problem.feet)
            if pose is not None
        ]
        self._polygon = convex_polygon_clockwise(np.concatenate(corners)) if corners else []
        self._polygon_key = key
        return self._polygon

    def relax(self) -> bool:
        """Relax in four stages: first a planted foot still settling in the air pauses where it
        is for the frame, then the low-band holds of a lifting or landing foot, then the planted
        feet's poses (each re-planted where it is now, as it is, hard), then the planted contacts
        (soft). Each call relaxes one more stage; False when nothing is left.

        In the third stage too a foot still settling from higher up is held where it is. That
        stage is for a pose the leg cannot reach: G1's ankle roll stops at 15°, so in
        a stance wider than its legs' the frozen flat pose stays out of reach, the hard contacts
        were infeasible on every frame, and soft contacts let the feet slide (Bandai "giant"
        clips: 54% of touching frames slipping). Re-planted as they are, they stay put.
        """
        if self.pause_settling():
            return True
        if self._band_hard and self.holding_low():
            self._band_hard = False
            return True
        if not self._hard or not any(self._active):
            return False
        if not self._replanted and self._robot is not None and not self.settling:
            self._replanted = True
            moved = False
            for i, name in enumerate(SOLE_FRAMES):
                if not self._active[i]:
                    continue
                current = np.array(self._robot.get_T_world_frame(name))  # type: ignore[attr-defined]
                if self.lowest_m(current, i) <= _REPLANT_HEIGHT_M:  # down: planted as it is (none of it under the ground)
                    self.poses[i] = self._above_ground(current, i)
                    self._approach[i] = None
                    moved = True
                elif self._approach[i] is not None:
                    # Still settling, in the air: held where it is for this frame, and settles on
                    # from there (knees pressed together in a pirouette: the legs could not bring
                    # the foot down, the soft contacts let it slide).
                    self._approach[i] = current
                    moved = True
            if moved:
                self.version += 1
                return True
        self._hard = False
        self._band_hard = False
        for i, (task, name) in enumerate(zip(self._tasks, SOLE_FRAMES)):
            if self._active[i]:
                self._configure(task, name, hard=False)
        return True

    def pause_settling(self, early: bool = False) -> bool:
        """Relaxation stage 1 (also tried before any other relaxation, ``early``, by
        ``FrameSolver``): a planted foot still settling in the air pauses where it is for the
        frame (it settles on over the next frames; nothing slides, every hard constraint is kept).
        Its way down, with the other foot held in the low band and a leg at its limits, or turning
        flat into the other foot, was what made the frame infeasible. Early pauses are only for a
        foot settling next to the other planted one (footprints within ``_EARLY_PAUSE_GAP_M`` of
        each other: the conflict is then between the two feet) and at most ``_EARLY_PAUSE_S`` per
        contact (paused first on every frame, TALOS's feet hovered 1.2 cm up through a double
        support, CMU 05_03; paused in an ordinary walk, where the balance was what had to give,
        the whole-clip refinement could no longer smooth it). Returns whether a foot was paused
        (once per frame).
        """
        if not self._hard or self._paused or self._robot is None or self.settling:
            return False
        budget = max(2, int(np.ceil(_EARLY_PAUSE_S * self._fps)))
        paused = False
        for i, name in enumerate(SOLE_FRAMES):
            if self._active[i] and self._approach[i] is not None and not (early and self._early_pauses[i] >= budget):
                current = np.array(self._robot.get_T_world_frame(name))  # type: ignore[attr-defined]
                if early and not self._beside_other(current, i):
                    continue
                if self.lowest_m(current, i) > _REPLANT_HEIGHT_M:
                    self._approach[i] = current
                    self._early_pauses[i] += int(early)
                    paused = True
        if paused:
            self._paused = True
            self.version += 1
        return paused

    def _beside_other(self, pose: NDArray[np.float64], foot: int) -> bool:
        """Whether foot ``foot`` at ``pose`` (4, 4) is within ``_EARLY_PAUSE_GAP_M`` of the other
        foot's planted pose (footprints, ground projection)."""
        other = self.poses[1 - foot]
        if other is None:
            return False
        gap, _ = separation(self._footprint(pose, foot), self._footprint(other, 1 - foot))
        return gap < _EARLY_PAUSE_GAP_M

    def tighten(self) -> None:
        if not self._band_hard:
            # A foot whose low-band hold was relaxed moved off its held position: held where it
            # is from the next frame on (pulled back to the old one, the hold would be out of
            # reach again and the foot slide on, frame after frame).
            self._low_xy = [None, None]
            self._low_rot = [None, None]
        self._hard = True
        self._band_hard = True
        self._replanted = False
        self._paused = False


@dataclass(frozen=True)
class CollisionBodies:
    """The solver's collision pairs and a bounding capsule per shape, for a per-frame broad phase.

    Attributes:
        self_pairs / ground_pairs: (a, b) geometry indices of limb pairs and body-ground pairs.
        frames: per geometry, the placo frame its capsule is expressed in ("" for a plane).
        ends_a, ends_b: (G, 3) capsule segment ends in those frames (metres).
        radii: (G,) capsule radii (metres); each capsule contains its geometry.
        plane_z: (G,) height of each plane geometry (the ground, the swing floor; metres).
        swing_floor: geometry index of the raised swing-foot floor (-1: none).
        foot_geometries: per foot (``problem.feet`` order), its geometry indices.
    """

    self_pairs: tuple[tuple[int, int], ...]
    ground_pairs: tuple[tuple[int, int], ...]
    frames: tuple[str, ...]
    ends_a: NDArray[np.float64]
    ends_b: NDArray[np.float64]
    radii: NDArray[np.float64]
    plane_z: NDArray[np.float64]
    swing_floor: int = -1
    foot_geometries: tuple[tuple[int, ...], ...] = ()


class CollisionConstraint:
    """placo's hard avoidance constraint over the solver's collision pairs (limbs and ground).

    Shared by ``SelfCollision`` and ``Ground``, which relax their own pairs independently: a frame
    whose limbs cannot avoid each other still keeps every body above the ground, and vice versa.
    placo computes the exact distance of every pair it holds (≈3.6 µs each, the largest cost of
    its QP) but adds a row only for those closer than the trigger distance. Before each QP
    (``sync``) it is handed only the pairs whose bounding capsules are within the trigger at the
    current pose: the capsules contain the bodies, so every pair left out is beyond the trigger
    and would get no row; the QP is the same, with a third of the distances.
    """

    def __init__(self, model: RobotModel, bodies: CollisionBodies) -> None:
        self.margin = model.problem.margin_m
        self.trigger = model.problem.trigger_distance_m
        self.active = {"self": True, "ground": True}
        self._bodies = bodies
        self._robot: object | None = None
        self._constraint: object | None = None
        self._hard = True
        self._attached = False
        self._handed: set[tuple[int, int]] | None = None  # the pairs placo holds (``sync``)
        self._swing: tuple[bool, ...] = ()
        # Every pair the solver can use: limb pairs, body-ground pairs, and each foot geometry
        # against the swing floor. Which of them are active depends on the switches and on which
        # feet keep above the swing floor (``_active_pairs``).
        sp = np.asarray(bodies.self_pairs, dtype=np.int64).reshape(-1, 2)
        gp = np.asarray(bodies.ground_pairs, dtype=np.int64).reshape(-1, 2)
        fp = [(g, bodies.swing_floor) for geoms in bodies.foot_geometries for g in geoms] if bodies.swing_floor >= 0 else []
        wp = np.asarray(fp, dtype=np.int64).reshape(-1, 2)
        self._all = np.concatenate([sp, gp, wp], axis=0)
        self._kind = np.repeat(np.arange(3), [len(sp), len(gp), len(wp)])  # 0 limb, 1 ground, 2 swing floor
        self._foot_of = np.full(len(self._all), -1, dtype=np.int64)  # the foot a pair's first body belongs to
        for i, geoms in enumerate(bodies.foot_geometries):
            self._foot_of[np.isin(self._all[:, 0], np.asarray(geoms, dtype=np.int64))] = i
        self._active_key: tuple[object, ...] | None = None
        self._active_memo: dict[tuple[object, ...], tuple[tuple[tuple[int, int], ...], NDArray[np.int64], NDArray[np.int64]]] = {}
        self._active: tuple[tuple[tuple[int, int], ...], NDArray[np.int64], NDArray[np.int64]] = ((), np.zeros((0, 2), dtype=np.int64), np.zeros(0, dtype=np.int64))
        self._gap_cache: tuple[NDArray[np.float64], NDArray[np.float64]] | None = None
        # Capsule transforms: one pose per distinct link, not per geometry (``_world_capsules``).
        self._frame_names = tuple(sorted({f for f in bodies.frames if f}))
        lookup = {f: k for k, f in enumerate(self._frame_names)}
        self._frame_of = np.array([lookup.get(f, 0) for f in bodies.frames], dtype=np.int64)
        self._live = np.array([bool(f) for f in bodies.frames], dtype=bool)
        self._live_frames = self._frame_of[self._live]  # per live geometry, its link's index
        self._caps: tuple[NDArray[np.float64], NDArray[np.float64]] = (bodies.ends_a, bodies.ends_b)
        self._caps_q: NDArray[np.float64] | None = None
        self._ends = np.stack([bodies.ends_a[self._live], bodies.ends_b[self._live]], axis=2)  # (L, 3, 2)
        plane = ~self._live[self._all[:, 1]]
        self._limb_idx = np.flatnonzero(~plane)
        self._plane_idx = np.flatnonzero(plane)
        self._limb_first, self._limb_second = self._all[self._limb_idx, 0], self._all[self._limb_idx, 1]
        spheres = bodies.radii + 0.5 * np.linalg.norm(bodies.ends_b - bodies.ends_a, axis=1)  # each contains its capsule
        self._sphere_sum = spheres[self._limb_first] + spheres[self._limb_second]
        self._radius_sum = bodies.radii[self._limb_first] + bodies.radii[self._limb_second]
        self._plane_first = self._all[self._plane_idx, 0]
        self._plane_offset = bodies.radii[self._plane_first] + bodies.plane_z[self._all[self._plane_idx, 1]]

    def attach(self, solver: object, robot: object) -> None:
        """Create the constraint once (both components call this)."""
        if self._attached:
            return
        c = solver.add_avoid_self_collisions_constraint()  # type: ignore[attr-defined]
        c.configure("self_collisions", "hard", 1.0)
        c.self_collisions_margin = self.margin
        c.self_collisions_trigger = self.trigger
        self._constraint = c
        self._robot = robot
        # The capsules' link poses, from a pinocchio data of our own (placo's is not reachable
        # from Python): one forward pass and a read per link, half the cost of placo's lookups.
        import pinocchio as pin

        self._forward = pin.framesForwardKinematics
        self._pin_model = robot.model  # type: ignore[attr-defined]
        self._pin_data = self._pin_model.createData()
        self._frame_ids = [int(self._pin_model.getFrameId(name)) for name in self._frame_names]
        self._attached = True

    def _world_capsules(self) -> tuple[NDArray[np.float64], NDArray[np.float64]]:
        """(G, 3) world segment ends of every geometry's capsule at the robot's current pose
        (planes: zeros), computed once per pose."""
        robot = self._robot
        q = np.asarray(robot.state.q)  # type: ignore[union-attr]
        if self._caps_q is not None and np.array_equal(q, self._caps_q):
            return self._caps
        self._forward(self._pin_model, self._pin_data, q)
        placements = self._pin_data.oMf
        poses = np.array([placements[i].homogeneous for i in self._frame_ids])
        idx = self._live_frames
        ends = poses[idx, :3, :3] @ self._ends + poses[idx, :3, 3:4]  # (L, 3, 2)
        wa = np.zeros_like(self._bodies.ends_a)
        wb = np.zeros_like(self._bodies.ends_b)
        wa[self._live], wb[self._live] = ends[:, :, 0], ends[:, :, 1]
        self._caps, self._caps_q = (wa, wb), q.copy()
        return self._caps

    def _all_gaps(self) -> NDArray[np.float64]:
        """(N,) lower bounds of the distances of every pair at the current pose (m), once per pose.

        Limb pairs: the capsules' gap (the bounding spheres' beyond the trigger); a body and a
        plane: the capsule's lowest point above the plane. Each capsule contains its geometry and
        each sphere its capsule, so none exceeds the exact distance.
        """
        q = np.asarray(self._robot.state.q)  # type: ignore[union-attr]
        if self._gap_cache is not None and np.array_equal(self._gap_cache[0], q):
            return self._gap_cache[1]
        wa, wb = self._world_capsules()
        b = self._bodies
        out = np.empty(len(self._all))
        f, g = self._limb_first, self._limb_second
        # Limb pairs: the bounding spheres' gap first (a looser bound, a few operations), the
        # capsules' only where that is within the trigger (a third of the pairs).
        centres = 0.5 * (wa + wb)
        d = centres[f] - centres[g]
        gaps = np.sqrt(np.einsum("ij,ij->i", d, d)) - self._sphere_sum
        near = np.flatnonzero(gaps < self.trigger)
        fn, gn = f[near], g[near]
        gaps[near] = segment_segment_distance(wa[fn], wb[fn], wa[gn], wb[gn]) - self._radius_sum[near]
        out[self._limb_idx] = gaps
        f = self._plane_first
        out[self._plane_idx] = np.minimum(wa[f, 2], wb[f, 2]) - self._plane_offset
        self._gap_cache = (q.copy(), out)
        return out

    def _active_pairs(self) -> tuple[tuple[tuple[int, int], ...], NDArray[np.int64], NDArray[np.int64]]:
        """The active pairs: as tuples, as a (P, 2) array, and their indices among all pairs.

        Limb pairs while self-collision is on; with the ground on, every body against the ground,
        except a foot kept above the swing floor, which is paired with the floor instead (placo
        keeps one of two half-space pairs of the same body; the floor is the stricter).
        """
        key = (self.active["self"], self.active["ground"], self._swing)
        if key == self._active_key:
            return self._active
        known = self._active_memo.get(key)
        if known is not None:  # a few switch and swing states recur all clip long
            self._active, self._active_key = known, key
            return known
        kind, foot = self._kind, self._foot_of
        lifted = np.array([bool(self._swing[i]) if 0 <= i < len(self._swing) else False for i in foot.tolist()], dtype=bool)
        mask = np.zeros(len(self._all), dtype=bool)
        if self.active["self"]:
            mask |= kind == 0
        if self.active["ground"]:
            mask |= ((kind == 1) & ~lifted) | ((kind == 2) & lifted)
        idx = np.flatnonzero(mask)
        arr = self._all[idx]
        self._active = (tuple((int(a), int(c)) for a, c in arr.tolist()), arr, idx)
        self._active_key = key
        self._active_memo[key] = self._active
        return self._active

    def lower_bounds(self) -> tuple[tuple[tuple[int, int], ...], NDArray[np.float64]]:
        """The active pairs and (P,) lower bounds of their distances at the current pose (see
        ``_all_gaps``; metres)."""
        pairs, _, idx = self._active_pairs()
        return pairs, self._all_gaps()[idx]

    def selected_array(self) -> NDArray[np.int64]:
        """(P, 2) the active pairs (geometry indices), in ``lower_bounds`` order."""
        return self._active_pairs()[1]

    def sync(self) -> None:
        """Hand placo, for the coming QP, the active pairs that can be within the trigger distance."""
        pairs, bounds = self.lower_bounds()
        cm = self._robot.collision_model  # type: ignore[union-attr]
        if self._handed is None:
            cm.removeAllCollisionPairs()
            self._handed = set()
        new = {pairs[i] for i in np.flatnonzero(bounds < self.trigger).tolist()}
        old = self._handed
        if new == old:
            return
        import pinocchio as pin

        for a, c in old - new:  # only the pairs that changed (the list changes a little at a time)
            cm.removeCollisionPair(pin.CollisionPair(a, c))
        for a, c in new - old:
            cm.addCollisionPair(pin.CollisionPair(a, c))
        self._handed = new

    def reset(self) -> None:
        """Forget the pairs placo holds: the next ``sync`` rebuilds its list from scratch (a new
        clip's solution does not depend on the previous clip's pair order)."""
        self._handed = None

    def set_swing(self, feet: tuple[bool, ...]) -> None:
        """Which feet keep above the swing floor (paired with it from the next QP on)."""
        self._swing = tuple(bool(f) for f in feet)

    def set_hard(self, hard: bool) -> bool:
        """Hard, or soft with a large weight; returns whether anything changed."""
        if self._hard == hard:
            return False
        self._hard = hard
        if hard:
            self._constraint.configure("self_collisions", "hard", 1.0)  # type: ignore[union-attr]
        else:
            self._constraint.configure("self_collisions", "soft", 1e6)  # type: ignore[union-attr]
        return True

    def set_active(self, key: str, on: bool) -> bool:
        """Switch one pair family on or off; returns whether anything changed."""
        if self.active[key] == on:
            return False
        self.active[key] = on
        return True


class _SharedCollisionComponent:
    """A component that is one face of the shared ``CollisionConstraint``."""

    name = "collision"

    def __init__(self, shared: CollisionConstraint) -> None:
        self._shared = shared

    def attach(self, solver: object, robot: object) -> None:
        self._shared.attach(solver, robot)

    def update(self, frame: FrameInput, robot: object) -> None:
        pass  # the pairs are chosen before each QP (``CollisionConstraint.sync``)


class SelfCollision(_SharedCollisionComponent):
    """No self-collision: capsule/hull pairs of the limbs keep the margin (hard).

    Relaxed, the constraint becomes soft with a large weight rather than dropped: a pose that
    already penetrates (the hard QP is then infeasible) is pushed back out over the next frames
    instead of sinking deeper, and the ground pairs stay in it.
    """

    name = "self_collision"

    def relax(self) -> bool:
        return self._shared.set_hard(False)

    def tighten(self) -> None:
        self._shared.set_hard(True)


class Ground(_SharedCollisionComponent):
    """No body below the ground: limb and foot shapes against a half-space at z = 0 (hard)."""

    name = "ground"

    def __init__(self, shared: CollisionConstraint, feet: FootContacts | None = None) -> None:
        super().__init__(shared)
        self._feet = feet

    def update(self, frame: FrameInput, robot: object) -> None:
        if self._feet is not None:
            self._shared.set_swing(tuple(self._feet.swing_clear))

    def relax(self) -> bool:
        return self._shared.set_active("ground", False)

    def tighten(self) -> None:
        self._shared.set_active("ground", True)


class VelocityLimits:
    """Hard joint velocity limits (URDF) at the clip's frame rate (never relaxed by the solver)."""

    name = "velocity_limits"

    def __init__(self, enabled: bool) -> None:
        self._enabled = enabled
        self._solver: object | None = None
        self._hard = True

    def attach(self, solver: object, robot: object) -> None:
        self._solver = solver
        solver.enable_velocity_limits(self._enabled)  # type: ignore[attr-defined]

    def update(self, frame: FrameInput, robot: object) -> None:
        pass

    def relax(self) -> bool:
        if not (self._enabled and self._hard):
            return False
        self._hard = False
        self._solver.enable_velocity_limits(False)  # type: ignore[union-attr]
        return True

    def tighten(self) -> None:
        if self._enabled and not self._hard:
            self._hard = True
            self._solver.enable_velocity_limits(True)  # type: ignore[union-attr]


class Balance:
    """While a foot is in contact, the CoM stays over the support polygon (static); or, in the zmp
    mode, the CoM stays near a whole-clip plan whose ZMP is over the planned support.

    static: the CoM's ground projection inside the support polygon of the planted feet, shrunk by
    the margin (hard while the contacts are). zmp: the CoM within ``box_m`` of the plan of
    ``wbr.solve.com_plan`` (``set_plan``) at every frame, flight included (hard likewise); without
    a plan, static.
    """

    name = "com_polygon"

    def __init__(self, config: SolverConfig, model: RobotModel, feet: FootContacts) -> None:
        self._mode = config.balance
        self._margin = config.balance_margin_m
        self._model = model
        self._feet = feet
        self._constraint: object | None = None
        self._hard = True
        self._cached_version = -1
        self._plan: NDArray[np.float64] | None = None
        self._box = 0.0
        self._history: list[NDArray[np.float64]] = []

    def attach(self, solver: object, robot: object) -> None:
        # Always attached and hard; with no foot in contact its polygon is a 200 m square, i.e.
        # inactive. (A zero-weight soft constraint leaves placo's QP a free slack variable, which
        # it reports as infeasible; removing and re-adding constraints is not safe in placo.)
        c = solver.add_com_polygon_constraint(_FREE_POLYGON, 0.0)  # type: ignore[attr-defined]
        c.configure("com_polygon", "hard", 1.0)
        self._constraint = c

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
        return self._mode == "zmp" and self._plan is not None

    def record(self, com: NDArray[np.float64]) -> None:
        """Store the CoM reached at a solved frame."""
        self._history.append(np.asarray(com, dtype=float))
        if len(self._history) > 64:
            del self._history[:-64]

    def _configure(self, hard: bool) -> None:
        if hard:
            self._constraint.configure("com_polygon", "hard", 1.0)  # type: ignore[union-attr]
        else:
            self._constraint.configure("com_polygon", "soft", 1e3)  # type: ignore[union-attr]

    def update(self, frame: FrameInput, robot: object) -> None:
        c = self._constraint
        # A support polygon is only as firm as the contacts that make it: with the contacts
        # relaxed, a hard CoM bound would drag the whole robot (feet included) over it.
        hard = self._hard and self._feet.contacts_hard
        if self.planned:
            centre = self._plan[min(frame.index, len(self._plan) - 1)]  # type: ignore[index]
            b = self._box
            c.polygon = [centre + np.array(v) for v in ((-b, b), (b, b), (b, -b), (-b, -b))]  # type: ignore[union-attr]
            c.margin = 0.0  # type: ignore[union-attr]
            self._configure(hard)
            return
        if self._cached_version == self._feet.version:
            self._configure(hard)
            return
        self._cached_version = self._feet.version
        poly = self._feet.support_polygon(self._model)
        if len(poly) < 3:
            c.polygon = _FREE_POLYGON  # type: ignore[union-attr]
            return
        pts = np.asarray(poly)
        centre = pts.mean(axis=0)
        # Shrink by the margin towards the centroid (placo's own margin is applied as well).
        pts = centre + (pts - centre) * np.maximum(0.0, 1.0 - self._margin / np.maximum(np.linalg.norm(pts - centre, axis=1), 1e-9))[:, None]
        c.polygon = convex_polygon_clockwise(pts)  # type: ignore[union-attr]
        c.margin = 0.0  # type: ignore[union-attr]
        self._configure(hard)

    def relax(self) -> bool:
        if not self._hard:
            return False
        self._hard = False
        self._constraint.configure("com_polygon", "soft", 1e3)  # type: ignore[union-attr]
        return True

    def tighten(self) -> None:
        self._hard = True
