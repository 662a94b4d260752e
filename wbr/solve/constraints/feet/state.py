"""The foot-contact state machine: pure numpy, no placo.

Per foot, the state moves through:

- *swing*: no contact wanted. Near the ground (lowest point under the *low band*, the swing
  floor plus ``low_band_m``) its horizontal position and orientation are held (hard) while it
  lifts or lands, so that every frame in which it touches sees it still; above the band it keeps
  above the swing floor (``swing_clear``, read by the ground constraint). A foot held in the band
  that begins ``band_aloft_frames`` frames off the ground is *released* until it comes down.
- *pending*: a contact is wanted but the foot is not down yet (lowest point above
  ``freeze_height_m``): it is pulled down over its landing point (soft). With no other foot
  planted, a pending foot within ``snap_height_m`` is planted at once.
- *frozen* (planted): its flat contact pose is fixed (horizontal position and yaw as reached, sole
  on the ground, moved clear of the other foot) and it *settles* onto that pose at bounded speeds
  (``settle``); once there it is held (hard) until the contact ends.

Relaxation stages, least important first: a settling foot *pauses* where it is (every hard
constraint kept; also tried before any other relaxation, the *early pause*), the low-band holds
become soft, the planted feet are re-planted where they are, the planted contacts become soft.

The state machine is driven by the robot's measured sole poses (``poses``: per foot, the (4, 4)
world pose of its sole frame) and the frame input; it returns, per foot, what the placo tasks
must be set to (``FootCommand``, applied by ``wbr.solve.constraints.feet.wiring``).
"""

from __future__ import annotations

from collections.abc import Sequence
from dataclasses import dataclass

import numpy as np
from numpy.typing import NDArray

from wbr.geometry.polygon import convex_polygon_clockwise, separation, sole_corners
from wbr.geometry.rotations import yaw_rotation
from wbr.skeleton import JOINT_INDEX
from wbr.solve.component import FrameInput
from wbr.solve.config import FeetConfig

#: Per foot, the ankle and toe keypoints whose targets give a landing point and heading.
_ANKLE_TOE = ((JOINT_INDEX["left_ankle"], JOINT_INDEX["left_toe"]), (JOINT_INDEX["right_ankle"], JOINT_INDEX["right_toe"]))

Poses = Sequence[NDArray[np.float64]]


@dataclass(frozen=True)
class FootGeometry:
    """The feet's shapes, in each foot's sole frame (metres), as the state machine needs them.

    Attributes:
        half_sizes: per foot, (half length, half width) of its sole rectangle.
        clearance_m: per foot, how far its hull reaches below the sole plane.
        footprints: per foot, (N, 2) ground projection of its collision geometry.
        hull_points: per foot, (N, 3) vertices of its hulls (may be empty: not checked).
        sole_from_ankle: per foot, (2,) the sole centre relative to the ankle keypoint in the
            foot's heading frame.
        feet_gap_m: two planted feet's footprints are kept this far apart.
    """

    half_sizes: tuple[tuple[float, float], ...]
    clearance_m: tuple[float, float]
    footprints: tuple[NDArray[np.float64], ...]
    hull_points: tuple[NDArray[np.float64], ...]
    sole_from_ankle: tuple[NDArray[np.float64], ...]
    feet_gap_m: float


#: ``FootCommand.sole`` modes: held hard, held soft (a relaxed contact), a free swing foot kept level.
HARD, RELAXED, SWING = "hard", "relaxed", "swing"


@dataclass(frozen=True)
class FootCommand:
    """What one foot's placo tasks are set to for the coming QPs.

    Attributes:
        sole_pose: (4, 4) target of the sole frame task.
        sole: ``HARD``, ``RELAXED`` or ``SWING`` (orientation only, soft, yaw free).
        drop_z: target height (m) of the vertical pull, None: target unchanged.
        drop_weight: weight of the vertical pull (soft; 0: off).
        lock_xy: (2,) target of the horizontal hold, None: target unchanged.
        lock_weight: its weight when soft (0: off).
        lock_hard: whether the horizontal hold is hard.
        turn_rot: (3, 3) target of the orientation hold, None: target unchanged.
        turn_weight: its weight when soft (0: off).
        turn_hard: whether the orientation hold is hard.
    """

    sole_pose: NDArray[np.float64]
    sole: str
    drop_z: float | None
    drop_weight: float
    lock_xy: NDArray[np.float64] | None
    lock_weight: float
    lock_hard: bool
    turn_rot: NDArray[np.float64] | None
    turn_weight: float
    turn_hard: bool


def settle(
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
    it came down), so a foot landing on a corner rolls onto its sole about that corner instead of
    dragging it along the ground. ``final`` must put the pivot where ``pose`` has it,
    horizontally, unless the frozen pose was moved clear of the other foot: the foot then first
    slides there, as it is, and only then comes down and turns flat (flattening next to the other
    foot would swing its heel or toe into it).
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


#: Snapshot keys of per-foot optional arrays, and their shapes.
_OPTIONAL = {"approach": (4, 4), "low_xy": (2,), "low_rot": (3, 3), "poses": (4, 4), "last_pose": (4, 4)}


class FeetState:
    """The contact state of both feet (index 0 left, 1 right), see the module docstring.

    Invariants: ``poses[i]`` is not None exactly when ``active[i]`` (the foot is planted);
    ``approach[i]`` is the pose a planted foot is settling through (None once settled);
    ``low_xy[i]`` is not None exactly while foot ``i`` is held in the low band; ``version``
    increases whenever a planted pose is frozen, released, settled or restored (the support
    polygon is cached on it).

    Args:
        geometry: the feet's shapes.
        config: thresholds and speeds.
        swing_floor: whether a lifted foot keeps above the swing floor (``swing_clear``).
    """

    def __init__(self, geometry: FootGeometry, config: FeetConfig | None = None) -> None:
        self.geometry = geometry
        self.config = config or FeetConfig()
        self.pending = [False, False]
        self.approach: list[NDArray[np.float64] | None] = [None, None]
        self._approach_frame = [-1, -1]
        self._pivots = [np.zeros(3), np.zeros(3)]  # per foot, the sole-frame point a settling foot turns about
        # The low band: the held horizontal position and orientation, decided once per frame.
        self.low_xy: list[NDArray[np.float64] | None] = [None, None]
        self.low_rot: list[NDArray[np.float64] | None] = [None, None]
        self._band_frame = [-1, -1]
        self._band_low = [False, False]
        # Per foot, frames begun off the ground (lowest point at or above the swing floor) since
        # it was held in the band; from ``band_aloft_frames`` on, the hold is off until the foot
        # comes down or its contact is pending.
        self._band_aloft = [0, 0]
        self.early_pauses = [0, 0]  # per foot, early pauses of its settling in this contact
        self.fps = 30.0  # the clip's rate, from the last step
        self.active = [False, False]
        self.hard = True  # the planted contacts are hard
        self.band_hard = True  # the low-band holds (a lifting or landing foot), relaxed first
        self.replanted = False  # this frame's planted feet were re-planted where they are (relax stage 3)
        self.paused = False  # this frame's settling feet were paused where they are (relax stage 1)
        self.poses: list[NDArray[np.float64] | None] = [None, None]
        self._last: list[tuple[int, NDArray[np.float64]] | None] = [None, None]
        self._next_start: NDArray[np.int64] = np.zeros((0, 2), dtype=np.int64)
        self._landing: NDArray[np.float64] = np.zeros((0, 2, 2))
        self._landing_yaw: NDArray[np.float64] = np.zeros((0, 2))
        self._plan_contacts: NDArray[np.bool_] = np.zeros((0, 2), dtype=bool)
        self._polygon: list[NDArray[np.float64]] = []
        self._polygon_key = -1
        self.version = 0
        #: Per foot: keep above the swing floor (read by the ground constraint; see ``step``).
        self.swing_clear = [False, False]
        #: While True (the solver converging onto the first frame), the state-based swing rules are off.
        self.settling = False

    # -- geometry of one foot ------------------------------------------------------------------

    @property
    def band_m(self) -> float:
        """Top of the low band: lowest point height (m) below which a foot is held."""
        return self.config.swing_floor_m + self.config.low_band_m

    def footprint(self, pose: NDArray[np.float64], foot: int) -> NDArray[np.float64]:
        """(N, 2) ground projection of foot ``foot`` flat at ``pose`` (4, 4)."""
        return self.geometry.footprints[foot] @ pose[:2, :2].T + pose[:2, 3]

    def lowest_corner(self, pose: NDArray[np.float64], foot: int) -> NDArray[np.float64]:
        """(3,) the lowest corner of foot ``foot``'s sole rectangle at ``pose`` (4, 4), in the sole
        frame, at the hull's reach below the sole plane (the point ``lowest_m`` measures)."""
        hl, hw = self.geometry.half_sizes[foot]
        r = pose[2, :3]
        return np.array([-np.sign(r[0]) * hl, -np.sign(r[1]) * hw, -self.geometry.clearance_m[foot]])

    def above_ground(self, pose: NDArray[np.float64], foot: int) -> NDArray[np.float64]:
        """``pose`` (4, 4) of foot ``foot``'s sole, raised (if needed) so that no vertex of the
        foot's hulls is below the ground (a tilted foot's mesh reaches below its sole rectangle's
        lowest corner)."""
        points = self.geometry.hull_points
        if foot >= len(points) or not len(points[foot]):
            return pose
        low = float(np.min(points[foot] @ pose[2, :3])) + float(pose[2, 3])
        if low >= 0.0:
            return pose
        out = pose.copy()
        out[2, 3] -= low
        return out

    def lowest_m(self, pose: NDArray[np.float64], foot: int) -> float:
        """Height (m) of the lowest point of foot ``foot``, its sole frame at ``pose`` (4, 4):
        the sole rectangle's lowest corner, less the hull's reach below the sole plane."""
        hl, hw = self.geometry.half_sizes[foot]
        r = pose[2, :3]
        return float(pose[2, 3] - self.geometry.clearance_m[foot] - abs(r[0]) * hl - abs(r[1]) * hw)

    def clear_of_other(
        self, pose: NDArray[np.float64], foot: int, other_pose: NDArray[np.float64] | None = None
    ) -> NDArray[np.float64]:
        """A flat contact pose for ``foot``, moved horizontally clear of the other foot.

        Two flat feet closer than the collision margin cannot both be held (the hard contacts and
        the hard self-collision constraint conflict for the whole stance): the new contact is
        moved along the separating axis of the two footprints by as little as is needed. The
        other foot is taken at its frozen pose when planted, else at ``other_pose``, if given.
        """
        other = 1 - foot
        held = self.poses[other] if self.poses[other] is not None else other_pose
        if held is None:
            return pose
        gap_m = self.geometry.feet_gap_m
        fixed = self.footprint(held, other)
        out = pose.copy()
        for _ in range(3):
            gap, axis = separation(self.footprint(out, foot), fixed)
            if gap >= gap_m - 1e-6:
                break
            out[:2, 3] += (gap_m - gap) * axis
        return out

    # -- the clip's plan -----------------------------------------------------------------------

    def plan(self, targets: NDArray[np.float64], contacts: NDArray[np.bool_]) -> None:
        """Precompute, per frame and foot, the next contact's first frame and landing point (xy).

        Args:
            targets: (T, K, 3) keypoint targets (m).
            contacts: (T, 2) left/right contacts.
        """
        n = contacts.shape[0]
        self._next_start = np.full((n, 2), -1, dtype=np.int64)
        self._landing = np.zeros((n, 2, 2))
        self._landing_yaw = np.zeros((n, 2))
        self._plan_contacts = np.asarray(contacts, dtype=bool).copy()
        for i, (ankle, toe) in enumerate(_ANKLE_TOE):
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
                    o = self.geometry.sole_from_ankle[i]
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
            for i, (hl, hw) in enumerate(self.geometry.half_sizes):
                if cts[i]:
                    pose = np.eye(4)
                    c, s_ = np.cos(self._landing_yaw[t, i]), np.sin(self._landing_yaw[t, i])
                    pose[:2, :2] = [[c, -s_], [s_, c]]
                    pose[:2, 3] = self._landing[t, i]
                    corners.append(sole_corners(pose, hl, hw))
            out.append(np.asarray(convex_polygon_clockwise(np.concatenate(corners))) if corners else None)
        return out

    # -- one frame -----------------------------------------------------------------------------

    def _wanted(self, frame: FrameInput, poses: Poses) -> tuple[list[bool], list[bool], list[float]]:
        """Per foot: (planted this frame, pending, lowest point height where measured).

        A contact is frozen once the foot is down; until then it is *pending* rather than
        snapped down in one frame, except when no other foot is planted and it is within
        ``snap_height_m`` of the ground.
        """
        wants = [bool(c) for c in frame.contacts]
        pending = [False, False]
        heights = [np.inf, np.inf]
        for i in range(2):
            if wants[i] and not self.active[i] and self.hard and not self.settling:
                heights[i] = self.lowest_m(np.asarray(poses[i]), i)
                pending[i] = heights[i] > self.config.freeze_height_m
        planted = [w and not p for w, p in zip(wants, pending)]
        if not any(planted) and any(pending):
            # The robot would stand on nothing (its free-floating base would jump): the lower
            # pending foot is planted now if it is nearly down.
            i = int(np.argmin([h if p else np.inf for h, p in zip(heights, pending)]))
            if heights[i] <= self.config.snap_height_m:
                planted[i], pending[i] = True, False
        return planted, pending, heights

    def step(self, frame: FrameInput, poses: Poses) -> tuple[FootCommand, ...]:
        """Advance the state to ``frame`` with the feet measured at ``poses`` (per foot, (4, 4)
        sole pose) and return each foot's task command. Called before every QP of the frame;
        the band decision is taken at a frame's first call and kept through its sub-steps."""
        cfg = self.config
        self.fps = frame.fps
        fps_lock = max(1.0, cfg.lock_s * frame.fps)
        planted, pendings, _ = self._wanted(frame, poses)
        self.pending = pendings
        out: list[FootCommand] = []
        for i in range(2):
            pending = pendings[i]
            if planted[i]:
                if not self.active[i]:
                    current = np.asarray(poses[i])
                    # Flat, at the yaw reached, with the sole's lowest corner where it came down.
                    self._pivots[i] = self.lowest_corner(current, i)
                    pose = np.eye(4)
                    pose[:3, :3] = yaw_rotation(current[:3, :3])
                    pose[:2, 3] = (current[:3, :3] @ self._pivots[i])[:2] + current[:2, 3] - (pose[:3, :3] @ self._pivots[i])[:2]
                    pose[2, 3] = max(self.geometry.clearance_m[i], 0.0) + 1e-4
                    other = np.asarray(poses[1 - i])
                    near = self.lowest_m(other, 1 - i) < self.band_m  # the other foot is down or in the low band
                    self.poses[i] = self.clear_of_other(pose, i, other if near else None)
                    self.active[i] = True
                    self.early_pauses[i] = 0
                    self.version += 1
                    # The foot is held where it is and settles onto that pose at a bounded speed:
                    # snapped down and flattened in one step, the linearised hard contacts of
                    # both feet would drift.
                    self.approach[i] = current.copy()
                    self._approach_frame[i] = frame.index
                approach = self.approach[i]
                final = self.poses[i]
                assert final is not None  # planted: active, so frozen
                if approach is not None and self._approach_frame[i] != frame.index:
                    self._approach_frame[i] = frame.index
                    approach = settle(
                        approach, final, self._pivots[i], cfg.settle_m_s / frame.fps, cfg.settle_rad_s / frame.fps, cfg.settle_xy_m_s / frame.fps
                    )
                    if approach is None:
                        self.version += 1
                    else:
                        approach = self.above_ground(approach, i)
                    self.approach[i] = approach
                target = final if approach is None else approach
                self._last[i] = (frame.index, final)
                self.swing_clear[i] = False
                self.low_xy[i] = None
                self._band_aloft[i] = 0
                out.append(FootCommand(target, HARD if self.hard else RELAXED, None, 0.0, None, 0.0, False, None, 0.0, False))
                continue
            if self.active[i]:
                self.active[i] = False
                self.poses[i] = None
                self.approach[i] = None
                self.version += 1
            out.append(self._swing(frame, i, np.array(poses[i]), pending, any(planted), fps_lock))
        return tuple(out)

    def _swing(
        self, frame: FrameInput, i: int, measured: NDArray[np.float64], pending: bool, standing: bool, fps_lock: float
    ) -> FootCommand:
        """The command of foot ``i``, not planted, measured at ``measured`` (4, 4)."""
        cfg = self.config
        # A swing foot is kept level (soft, yaw free): a pitched foot dips its heel or toe into
        # the ground while the keypoints above it clear it.
        current = measured.copy()
        height = self.lowest_m(current, i)
        current[:3, :3] = yaw_rotation(current[:3, :3])
        band = self.band_m
        # Near the ground (lowest point below the band) a foot moves only vertically, its
        # horizontal position and orientation held hard where it entered the band, so every
        # frame in which it touches (and the central difference that measures its slip) sees it
        # still. Decided at a frame's first step and kept through its sub-steps: a foot that rises
        # out of the band half-way through a frame must not slide in the rest of it.
        if self._band_frame[i] != frame.index or self.settling:
            self._band_frame[i] = frame.index
            held = self.low_xy[i] is not None
            # A held foot that stayed off the ground for ``band_aloft_frames`` frames is let go
            # until it next comes down (it keeps above the swing floor): held on, a foot the leg
            # cannot lift out of the band would stay pinned while the targets walk away.
            if height < cfg.swing_floor_m or pending:
                self._band_aloft[i] = 0
            elif held or self._band_aloft[i] >= cfg.band_aloft_frames:
                self._band_aloft[i] += 1
            released = self._band_aloft[i] >= cfg.band_aloft_frames
            self._band_low[i] = not self.settling and not released and (height < band or (held and height < band + cfg.band_hysteresis_m))
        low = self._band_low[i]
        drop_z: float | None = None
        drop_weight = 0.0
        if pending:
            # Down over the landing point at a bounded speed (a hard pull would swing the leg
            # through an arc and drag the foot back and forth).
            floor_z = max(self.geometry.clearance_m[i], 0.0)
            drop_z = max(floor_z, float(current[2, 3]) - cfg.descent_m_s / frame.fps)
            drop_weight = cfg.lock_weight
        if low:
            if self.low_xy[i] is None:
                self.low_xy[i] = current[:2, 3].copy()
                self.low_rot[i] = np.array(measured)[:3, :3]
            xy = self.low_xy[i]
            assert xy is not None
            if not pending:  # lift out of the band before moving on (soft)
                drop_z = float(current[2, 3]) + (band + cfg.band_exit_m - height)
                drop_weight = cfg.lock_weight
            self.swing_clear[i] = False
            # The orientation is held too: turning about the sole centre would move the foot's
            # corners (its lowest points) along the ground.
            relaxed = cfg.band_relaxed_scale * cfg.lock_weight
            return FootCommand(
                current, SWING, drop_z, drop_weight, np.array(xy), relaxed, self.band_hard, self.low_rot[i], relaxed, self.band_hard
            )
        self.low_xy[i] = None
        self.swing_clear[i] = not self.settling  # pending too: it reaches the band, then comes down vertically
        w_lift = w_land = 0.0
        last = self._last[i]
        if last is not None:
            w_lift = _smoothstep(1.0 - (frame.index - last[0] - 1) / fps_lock)
        start = int(self._next_start[frame.index, i]) if frame.index < len(self._next_start) else -1
        if start >= 0:
            w_land = _smoothstep(1.0 - (start - frame.index - 1) / fps_lock)
        if not standing:
            # In flight nothing holds the floating base: a pull back toward the contact a foot
            # left would drag the whole robot there, traded off against the other foot's pull
            # toward its landing point. The landing pulls stay: they agree with each other.
            w_lift = 0.0
        if pending:
            w_land = 1.0
        if max(w_lift, w_land) <= 0.0:
            return FootCommand(current, SWING, drop_z, drop_weight, None, 0.0, False, None, 0.0, False)
        if w_lift >= w_land and last is not None:
            target, w = last[1][:2, 3], w_lift
        else:
            target, w = self._landing[frame.index, i], w_land
        return FootCommand(current, SWING, drop_z, drop_weight, np.array(target), cfg.lock_weight * w, False, None, 0.0, False)

    # -- what the solver reads -----------------------------------------------------------------

    @property
    def contacts_hard(self) -> bool:
        """Whether the planted contacts are hard (not relaxed) now."""
        return self.hard

    def holding_low(self) -> bool:
        """Whether a foot is held in the low band (horizontally fixed near the ground) now."""
        return any(xy is not None for xy in self.low_xy)

    def single_hold(self) -> tuple[int, NDArray[np.float64]] | None:
        """The foot and (4, 4) target pose of the one foot held hard (planted, or settling onto
        its contact) when nothing else holds a foot (no other contact, no low-band hold); else
        None. Such a foot's residual is removed exactly by moving the whole robot."""
        if not self.hard or self.holding_low():
            return None
        held = [(i, final if approach is None else approach) for i, (final, approach) in enumerate(zip(self.poses, self.approach)) if final is not None]
        return held[0] if len(held) == 1 else None

    def residual_m(self, poses: Poses) -> float:
        """Largest distance (m) of a planted sole from its target pose, or of a sole held in the
        low band from its held horizontal position, the soles measured at ``poses``."""
        worst = 0.0
        if not self.hard:
            return worst
        for i, (final, approach, xy) in enumerate(zip(self.poses, self.approach, self.low_xy)):
            pose = final if approach is None else approach
            if pose is not None:
                current = np.asarray(poses[i])
                worst = max(worst, float(np.linalg.norm(current[:3, 3] - pose[:3, 3])))
            elif xy is not None and self.band_hard:  # a foot held in the low band (horizontal position only)
                current = np.asarray(poses[i])
                worst = max(worst, float(np.linalg.norm(current[:2, 3] - xy)))
        return worst

    def support_polygon(self) -> list[NDArray[np.float64]]:
        """Clockwise support polygon (ground plane) of the feet in contact; [] if none."""
        key = self.version
        if key == self._polygon_key:
            return self._polygon
        corners = [sole_corners(pose, hl, hw) for pose, (hl, hw) in zip(self.poses, self.geometry.half_sizes) if pose is not None]
        self._polygon = convex_polygon_clockwise(np.concatenate(corners)) if corners else []
        self._polygon_key = key
        return self._polygon

    # -- relaxation ----------------------------------------------------------------------------

    def relax(self, poses: Poses | None) -> bool:
        """Relax one more stage (``poses``: the soles measured now, None before the solver is
        attached); False when nothing is left.

        Stages: a planted foot still settling in the air pauses where it is for the frame; the
        low-band holds of a lifting or landing foot become soft; the planted feet's poses are
        re-planted where they are now, as they are, hard (a foot still settling from higher up
        is held where it is instead); the planted contacts become soft. The third stage is for a
        pose the leg cannot reach (an ankle at its limit in a stance wider than the legs'): soft
        contacts would let the feet slide, re-planted as they are they stay put.
        """
        if self.pause_settling(poses):
            return True
        if self.band_hard and self.holding_low():
            self.band_hard = False
            return True
        if not self.hard or not any(self.active):
            return False
        if not self.replanted and poses is not None and not self.settling:
            self.replanted = True
            moved = False
            for i in range(2):
                if not self.active[i]:
                    continue
                current = np.array(poses[i])
                if self.lowest_m(current, i) <= self.config.replant_height_m:  # down: planted as it is (none of it under the ground)
                    self.poses[i] = self.above_ground(current, i)
                    self.approach[i] = None
                    moved = True
                elif self.approach[i] is not None:
                    # Still settling, in the air: held where it is for this frame, and settles on
                    # from there (the legs could not bring the foot down; soft contacts would let
                    # it slide).
                    self.approach[i] = current
                    moved = True
            if moved:
                self.version += 1
                return True
        self.hard = False
        self.band_hard = False
        return True

    def pause_settling(self, poses: Poses | None, early: bool = False) -> bool:
        """A planted foot still settling in the air pauses where it is for the frame (it settles
        on over the next frames; nothing slides, every hard constraint is kept). Returns whether
        a foot was paused (once per frame).

        The first relaxation stage, and, ``early``, tried before any other relaxation: then only
        for a foot settling next to the other planted one (footprints within
        ``early_pause_gap_m``: the conflict is then between the two feet) and at most
        ``early_pause_s`` per contact (paused on every frame, a foot would hover through a double
        support; paused where the balance has to give, the refinement could no longer smooth it).
        """
        if not self.hard or self.paused or poses is None or self.settling:
            return False
        budget = max(2, int(np.ceil(self.config.early_pause_s * self.fps)))
        paused = False
        for i in range(2):
            if self.active[i] and self.approach[i] is not None and not (early and self.early_pauses[i] >= budget):
                current = np.array(poses[i])
                if early and not self._beside_other(current, i):
                    continue
                if self.lowest_m(current, i) > self.config.replant_height_m:
                    self.approach[i] = current
                    self.early_pauses[i] += int(early)
                    paused = True
        if paused:
            self.paused = True
            self.version += 1
        return paused

    def _beside_other(self, pose: NDArray[np.float64], foot: int) -> bool:
        """Whether foot ``foot`` at ``pose`` (4, 4) is within ``early_pause_gap_m`` of the other
        foot's planted pose (footprints, ground projection)."""
        other = self.poses[1 - foot]
        if other is None:
            return False
        gap, _ = separation(self.footprint(pose, foot), self.footprint(other, 1 - foot))
        return gap < self.config.early_pause_gap_m

    def tighten(self) -> None:
        """Every stage hard again. A foot whose low-band hold was relaxed moved off its held
        position: it is held where it is from the next frame on (pulled back to the old one, the
        hold would be out of reach again and the foot slide on, frame after frame)."""
        if not self.band_hard:
            self.low_xy = [None, None]
            self.low_rot = [None, None]
        self.hard = True
        self.band_hard = True
        self.replanted = False
        self.paused = False

    # -- snapshot ------------------------------------------------------------------------------

    def snapshot(self) -> dict[str, NDArray[np.generic]]:
        """The per-frame contact state (planted, pending, held, released) as arrays, for
        ``restore`` (a frame redone from its start) and for saving a frame's problem."""
        out: dict[str, NDArray[np.generic]] = {
            "pending": np.array(self.pending, dtype=bool),
            "approach_frame": np.array(self._approach_frame, dtype=np.int64),
            "pivots": np.array(self._pivots, dtype=float),
            "band_frame": np.array(self._band_frame, dtype=np.int64),
            "band_low": np.array(self._band_low, dtype=bool),
            "band_aloft": np.array(self._band_aloft, dtype=np.int64),
            "early_pauses": np.array(self.early_pauses, dtype=np.int64),
            "active": np.array(self.active, dtype=bool),
            "swing_clear": np.array(self.swing_clear, dtype=bool),
            "last_frame": np.array([-1 if x is None else x[0] for x in self._last], dtype=np.int64),
        }
        values = {
            "approach": self.approach,
            "low_xy": self.low_xy,
            "low_rot": self.low_rot,
            "poses": self.poses,
            "last_pose": [None if x is None else x[1] for x in self._last],
        }
        for key, items in values.items():
            shape = _OPTIONAL[key]
            out[f"{key}_set"] = np.array([x is not None for x in items], dtype=bool)
            out[key] = np.stack([np.zeros(shape) if x is None else np.asarray(x, dtype=float) for x in items])
        return out

    def restore(self, state: dict[str, NDArray[np.generic]]) -> None:
        """Return to a ``snapshot``: a frame redone from its start must not inherit a contact
        that a discarded attempt planted or released."""

        def optional(key: str) -> list[NDArray[np.float64] | None]:
            return [np.array(state[key][i], dtype=float) if state[f"{key}_set"][i] else None for i in range(2)]

        self.pending = [bool(x) for x in state["pending"]]
        self.approach = optional("approach")
        self._approach_frame = [int(x) for x in state["approach_frame"]]
        self._pivots = [np.array(p, dtype=float) for p in state["pivots"]]
        self.low_xy = optional("low_xy")
        self.low_rot = optional("low_rot")
        self._band_frame = [int(x) for x in state["band_frame"]]
        self._band_low = [bool(x) for x in state["band_low"]]
        self._band_aloft = [int(x) for x in state["band_aloft"]]
        self.early_pauses = [int(x) for x in state["early_pauses"]]
        self.active = [bool(x) for x in state["active"]]
        self.poses = optional("poses")
        last = optional("last_pose")
        self._last = [None if p is None else (int(state["last_frame"][i]), p) for i, p in enumerate(last)]
        self.swing_clear = [bool(x) for x in state["swing_clear"]]
        self.version += 1

    def plan_state(self) -> dict[str, NDArray[np.generic]]:
        """The clip's plan (``plan``) as arrays, for saving a frame's problem."""
        return {
            "next_start": self._next_start.copy(),
            "landing": self._landing.copy(),
            "landing_yaw": self._landing_yaw.copy(),
            "plan_contacts": self._plan_contacts.copy(),
            "fps": np.array(self.fps),
            "relax_flags": np.array([self.hard, self.band_hard, self.replanted, self.paused, self.settling], dtype=bool),
        }

    def load_plan_state(self, state: dict[str, NDArray[np.generic]]) -> None:
        """Restore a ``plan_state``."""
        self._next_start = np.asarray(state["next_start"], dtype=np.int64).copy()
        self._landing = np.asarray(state["landing"], dtype=float).copy()
        self._landing_yaw = np.asarray(state["landing_yaw"], dtype=float).copy()
        self._plan_contacts = np.asarray(state["plan_contacts"], dtype=bool).copy()
        self.fps = float(state["fps"])
        self.hard, self.band_hard, self.replanted, self.paused, self.settling = (bool(x) for x in state["relax_flags"])
