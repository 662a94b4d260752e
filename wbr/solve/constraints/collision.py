"""Collision avoidance: placo's avoidance constraint over the solver's pairs (limbs and ground).

One component owns the placo constraint (``CollisionAvoidance``: the pairs handed to placo before
each QP, the step check at the pose reached); two faces relax its pair families independently
(``SelfCollision``, ``Ground``), so a frame whose limbs cannot avoid each other still keeps every
body above the ground, and vice versa.
"""

from __future__ import annotations

import numpy as np
from numpy.typing import NDArray

from wbr.geometry.capsules import segment_segment_distance
from wbr.robot.model import RobotModel
from wbr.solve.collision_model import CollisionBodies, ExactDistances
from wbr.solve.component import ClipInput, ComponentBase, ComponentState, FrameInput, SupportFeet, SwingFeet
from wbr.solve.config import RelaxConfig
from wbr.solve.placo_types import CollisionConstraintTask, KinematicsSolver, PlacoRobot

#: The relaxation names of the two pair families (``SelfCollision``, ``Ground``).
SELF_COLLISION, GROUND = "self_collision", "ground"

#: placo's trigger distance (m) while every body-plane pair is handed to it (``CollisionAvoidance``:
#: a frame whose step crossed a plane with a pair left out): beyond any body's height.
WIDE_TRIGGER_M = 1e3


class CollisionAvoidance(ComponentBase):
    """placo's hard avoidance constraint over the solver's collision pairs (limbs and ground).

    Shared by ``SelfCollision`` and ``Ground``, which relax their own pairs independently: a frame
    whose limbs cannot avoid each other still keeps every body above the ground, and vice versa.
    placo computes the exact distance of every pair it holds (≈3.6 µs each, the largest cost of
    its QP) but adds a row only for those closer than the trigger distance. Before each QP
    (``sync``) it is handed only the pairs whose bounding capsules are within the trigger at the
    current pose: the capsules contain the bodies, so every pair left out is beyond the trigger
    and would get no row; the QP is the same, with a third of the distances.

    That holds while no body moves further than the trigger in one QP. The joints are
    velocity-limited (a finer split shortens their steps), the floating base is not: with no foot
    planted hard, a full Newton step on the tracking can translate the whole robot by decimetres in
    one QP, at any split, and a body beyond the trigger before it sinks through a plane with no row
    to stop it. A frame whose step crosses a plane, no foot planted hard, with a pair that was left
    out of the QP (``check_step``) is therefore solved on, redone included, with every active
    body-plane pair handed to placo and its trigger beyond any body's height: the ground's rows then
    hold for the base's translation exactly. Every other frame hands the pairs as above.

    Never relaxed itself (its faces are); it is stacked before every task, so its rows come
    first in the QP.

    Args:
        model: the robot (collision margin and trigger distance).
        bodies: the solver's collision pairs and bounding capsules.
        exact: exact distances of chosen pairs (the step check).
        feet: the feet (a planted foot's ground pairs need no step check), or None.
        self_collision / ground: which pair families are on.
        config: the relaxed weight and the step check's tolerance.
    """

    name = "collision"

    def __init__(
        self,
        model: RobotModel,
        bodies: CollisionBodies,
        exact: ExactDistances,
        feet: SupportFeet | None = None,
        self_collision: bool = True,
        ground: bool = True,
        config: RelaxConfig | None = None,
    ) -> None:
        cfg = config or RelaxConfig()
        self.margin = model.problem.margin_m
        self.trigger = model.problem.trigger_distance_m
        self.active = {"self": True, "ground": True}
        self._bodies = bodies
        self._exact = exact
        self._feet = feet
        self._soft_weight = cfg.self_collision_weight
        self._robot: PlacoRobot | None = None
        self._constraint: CollisionConstraintTask | None = None
        self._hard = True
        self._attached = False
        self._handed: set[tuple[int, int]] | None = None  # the pairs placo holds (``sync``)
        self._frame = -1  # the frame being solved (``update``)
        self._wide_frame = -2  # the frame whose QPs hold every body-plane pair (``check_step``)
        self._placo_trigger = self.trigger  # placo's trigger distance now (m)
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
        # The step check: per geometry, whether it is a ground or swing-floor plane; a pair with
        # a plane counts as crossing below margin - slack (the half-spaces sit margin + 1 mm low).
        n_geoms = len(bodies.frames)
        floors = {bodies.swing_floor} | {b for _, b in bodies.ground_pairs}
        self._floor_mask = np.zeros(n_geoms, dtype=bool)
        self._floor_mask[[g for g in floors if g >= 0]] = True
        self._no_planted = np.zeros(n_geoms, dtype=bool)
        self._plane_limit = model.problem.margin_m - cfg.penetration_slack_m
        self.set_active("self", self_collision)
        self.set_active("ground", ground)

    def attach(self, solver: KinematicsSolver, robot: PlacoRobot) -> None:
        """Create the constraint (once)."""
        if self._attached:
            return
        c = solver.add_avoid_self_collisions_constraint()
        c.configure("self_collisions", "hard", 1.0)
        c.self_collisions_margin = self.margin
        c.self_collisions_trigger = self.trigger
        self._constraint = c
        self._robot = robot
        # The capsules' link poses, from a pinocchio data of our own (placo's is not reachable
        # from Python): one forward pass and a read per link, half the cost of placo's lookups.
        import pinocchio as pin

        self._forward = pin.framesForwardKinematics
        self._pin_model = robot.model
        self._pin_data = self._pin_model.createData()
        self._frame_ids = [int(self._pin_model.getFrameId(name)) for name in self._frame_names]
        self._attached = True

    def _world_capsules(self) -> tuple[NDArray[np.float64], NDArray[np.float64]]:
        """(G, 3) world segment ends of every geometry's capsule at the robot's current pose
        (planes: zeros), computed once per pose."""
        assert self._robot is not None  # attached
        q = np.asarray(self._robot.state.q)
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
        assert self._robot is not None  # attached
        q = np.asarray(self._robot.state.q)
        if self._gap_cache is not None and np.array_equal(self._gap_cache[0], q):
            return self._gap_cache[1]
        wa, wb = self._world_capsules()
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
        assert self._robot is not None and self._constraint is not None  # attached
        cm = self._robot.collision_model
        if self._handed is None:
            cm.removeAllCollisionPairs()
            self._handed = set()
        near = bounds < self.trigger
        wide = self._wide_frame == self._frame
        if wide:
            near |= ~self._live[self.selected_array()[:, 1]]  # every body-plane pair
        trigger = WIDE_TRIGGER_M if wide else self.trigger
        if trigger != self._placo_trigger:
            self._constraint.self_collisions_trigger = trigger
            self._placo_trigger = trigger
        new = {pairs[i] for i in np.flatnonzero(near).tolist()}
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

    def prepare(self, clip: ClipInput) -> None:
        self.reset()
        self._frame, self._wide_frame = -1, -2

    def update(self, frame: FrameInput, robot: PlacoRobot) -> None:
        self._frame = frame.index

    def before_qp(self) -> None:
        self.sync()

    def check_step(self, robot: PlacoRobot) -> str | None:
        """``SELF_COLLISION`` if two solver bodies interpenetrate, ``GROUND`` if a body is more
        than the slack below the ground (or a lifted foot below the swing floor), else None.

        Every active pair at the pose reached, an exact distance where its bounding capsules
        overlap (or reach below the plane's limit): each capsule contains its body, so only those
        pairs can cross. A planted foot is held at ground level by its hard contact: its ground
        pairs need no check.
        """
        feet = self._feet
        planted = self._no_planted
        if feet is not None and any(feet.planted):
            planted = np.zeros_like(self._floor_mask)
            for down, geoms in zip(feet.planted, self._bodies.foot_geometries):
                if down:
                    planted[list(geoms)] = True
        _, bounds = self.lower_bounds()
        if not len(bounds):
            return None
        pairs = self.selected_array()
        a, b = pairs[:, 0], pairs[:, 1]
        plane = self._floor_mask[a] | self._floor_mask[b]
        limits = np.where(plane, self._plane_limit, 0.0)
        check = (bounds < limits) & ~(plane & (planted[a] | planted[b]))
        if not check.any():
            return None
        idx = np.flatnonzero(check)
        exact = self._exact(np.asarray(robot.state.q), [(int(pairs[i, 0]), int(pairs[i, 1])) for i in idx])
        hit = exact < limits[idx]
        if not hit.any():
            return None
        handed = self._handed or set()
        crossed = idx[hit]
        free = feet is None or not feet.contacts_hard or not any(feet.planted)  # nothing holds the base
        if free and any(plane[i] and (int(pairs[i, 0]), int(pairs[i, 1])) not in handed for i in crossed.tolist()):
            self._wide_frame = self._frame  # a body sank through a plane with no row: see the class docstring
        return SELF_COLLISION if bool(np.any(~plane[crossed])) else GROUND

    def export_state(self) -> ComponentState:
        """The pairs placo holds, in its order (a replay hands them in the same order: the QP's
        rows follow it; other components' pairs included), those this component handed, and the
        switches."""
        assert self._robot is not None  # attached
        held = [(int(p.first), int(p.second)) for p in self._robot.collision_model.collisionPairs] if self._handed is not None else []
        return {
            "pairs": np.asarray(held, dtype=np.int64).reshape(-1, 2),
            "handed": np.asarray(sorted(self._handed or ()), dtype=np.int64).reshape(-1, 2),
            "synced": np.array(self._handed is not None),
            "flags": np.array([self.active["self"], self.active["ground"], self._hard], dtype=bool),
            "swing": np.array(self._swing, dtype=bool),
        }

    def import_state(self, state: ComponentState) -> None:
        import pinocchio as pin

        assert self._robot is not None  # attached
        cm = self._robot.collision_model
        cm.removeAllCollisionPairs()
        pairs = [(int(a), int(b)) for a, b in np.asarray(state["pairs"]).tolist()]
        for a, b in pairs:
            cm.addCollisionPair(pin.CollisionPair(a, b))
        handed = {(int(a), int(b)) for a, b in np.asarray(state["handed"]).tolist()}
        self._handed = handed if bool(state["synced"]) else None
        on_self, on_ground, hard = (bool(x) for x in state["flags"])
        self.set_active("self", on_self)
        self.set_active("ground", on_ground)
        self.set_hard(hard)
        self.set_swing(tuple(bool(x) for x in state["swing"]))

    def set_swing(self, feet: tuple[bool, ...]) -> None:
        """Which feet keep above the swing floor (paired with it from the next QP on)."""
        self._swing = tuple(bool(f) for f in feet)

    def set_hard(self, hard: bool) -> bool:
        """Hard, or soft with a large weight; returns whether anything changed."""
        if self._hard == hard:
            return False
        assert self._constraint is not None  # attached
        self._hard = hard
        if hard:
            self._constraint.configure("self_collisions", "hard", 1.0)
        else:
            self._constraint.configure("self_collisions", "soft", self._soft_weight)
        return True

    def set_active(self, key: str, on: bool) -> bool:
        """Switch one pair family on or off; returns whether anything changed."""
        if self.active[key] == on:
            return False
        self.active[key] = on
        return True


class SelfCollision(ComponentBase):
    """No self-collision: capsule/hull pairs of the limbs keep the margin (hard).

    Relaxed, the constraint becomes soft with a large weight rather than dropped: a pose that
    already penetrates (the hard QP is then infeasible) is pushed back out over the next frames
    instead of sinking deeper, and the ground pairs stay in it. Relaxed first, and first tried
    alone: the frame's other constraints stay hard.
    """

    name = SELF_COLLISION
    relax_rank: int | None = 0
    relax_alone = True

    def __init__(self, shared: CollisionAvoidance) -> None:
        self._shared = shared

    def relax(self) -> bool:
        return self._shared.set_hard(False)

    def tighten(self) -> None:
        self._shared.set_hard(True)


class Ground(ComponentBase):
    """No body below the ground: limb and foot shapes against a half-space at z = 0 (hard); a
    lifted swing foot (``SwingFeet.swing_clear``) against the raised swing floor instead.

    Relaxed last: a body through the floor is the most visible failure.
    """

    name = GROUND
    relax_rank: int | None = 3

    def __init__(self, shared: CollisionAvoidance, feet: SwingFeet | None = None) -> None:
        self._shared = shared
        self._feet = feet

    def update(self, frame: FrameInput, robot: PlacoRobot) -> None:
        if self._feet is not None:
            self._shared.set_swing(self._feet.swing_clear)

    def relax(self) -> bool:
        return self._shared.set_active("ground", False)

    def tighten(self) -> None:
        self._shared.set_active("ground", True)
