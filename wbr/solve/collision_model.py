"""The solver's collision model: capsules around the hulls of the limbs, foot hulls, and the ground.

Placo's self-collision constraint over the URDF meshes costs ~300 ms per solve; capsules fitted
to contain each hull (so that avoiding capsule contact avoids hull contact) and a pair list limited
to what a human motion can bring together keep it well under a millisecond. The ground is a
half-space attached to the universe, so the same constraint keeps every listed body above z = 0.
Building it takes hulls and distances (a tenth of a second or more); it is kept in the disk cache
(``wbr.robot.cache``), keyed on the robot's collision model, the margins and this code.
"""

from __future__ import annotations

import logging
from dataclasses import dataclass, field
from typing import Any

import numpy as np
from numpy.typing import NDArray

from wbr.geometry.capsules import Capsule, fit_capsule
from wbr.geometry.shapes import body_points, placed_points
from wbr.robot.model import RobotModel
from wbr.robot.typing import GeometryModel, PinModel
from wbr.solve.config import FeetConfig
from wbr.solve.placo_types import CollisionGeometry, PlacoRobot, SolverGeometryModel

log = logging.getLogger(__name__)

GROUND_NAME = "wbr_ground"
#: A second ground plane, raised, that swing feet keep above (see ``wbr.solve.constraints.feet``).
SWING_FLOOR_NAME = "wbr_swing_floor"
#: A pair closer than margin + this in the nominal pose is a structural overlap, not checked (m).
REST_SLACK_M = 0.002


def _pin(robot: RobotModel) -> PinModel:
    """The robot's pinocchio model (typed ``Any``: pinocchio ships no stubs)."""
    return robot.model


def _capsule_geometry(cap: Capsule) -> tuple[CollisionGeometry, Any]:
    """coal.Capsule and its placement (pinocchio SE3) for a capsule given by its segment."""
    import coal
    import pinocchio as pin

    axis = cap.b - cap.a
    length = float(np.linalg.norm(axis))
    z = axis / length if length > 1e-9 else np.array([0.0, 0.0, 1.0])
    helper = np.array([1.0, 0.0, 0.0]) if abs(z[0]) < 0.9 else np.array([0.0, 1.0, 0.0])
    x = np.cross(helper, z)
    x /= np.linalg.norm(x)
    rot = np.column_stack([x, np.cross(z, x), z])
    # coal.Capsule(radius, lz) takes the full segment length (halfLength = lz / 2).
    return coal.Capsule(cap.radius, max(length, 1e-6)), pin.SE3(rot, 0.5 * (cap.a + cap.b))


def _hull_geometry(points: NDArray[np.float64]) -> CollisionGeometry:
    """coal convex hull of (N, 3) points."""
    import coal

    vec = coal.StdVec_Vec3s()
    for p in np.asarray(points, dtype=np.float64):
        vec.append(p)
    return coal.Convex.convexHull(vec, False, "Qt")


@dataclass(frozen=True)
class SolverCollisionInfo:
    """What was built: counts and the foot clearance (sole frame to lowest hull point, metres)."""

    num_capsules: int
    num_pairs: int
    num_ground_pairs: int
    foot_clearance_m: tuple[float, float]
    num_hulls: int = 0
    #: Per foot, (N, 3) the hull vertices of every shape on the foot's joint, in the sole frame (m).
    foot_points: tuple[NDArray[np.float64], ...] = field(default=(), repr=False)


#: The solver collision models' entries in the cache (``wbr.robot.cache``).
SOLVER_CACHE = "solver-collision"
#: Prefix of an entry's arrays holding the points a hull was taken around (then its geometry index).
_HULL_POINTS = "hull_points_"


def build_solver_collision_model(
    robot: RobotModel, placo_robot: PlacoRobot, margin_m: float, swing_floor_m: float = FeetConfig().swing_floor_m
) -> SolverCollisionInfo:
    """Replace ``placo_robot.collision_model`` by capsules, foot hulls and a ground half-space.

    Read from the cache (``wbr.robot.cache``) when it holds the model built from the same robot
    collision model, placo model, margins and code; else built, then stored.

    Args:
        robot: the robot (its collision model holds the convex hulls).
        placo_robot: a placo RobotWrapper of the same URDF (extra fixed frames allowed).
        margin_m: the self-collision margin; the ground plane is placed ``margin_m + 1 mm`` below
            z = 0 so that a body held at z >= 0 satisfies the constraint.
        swing_floor_m: height of the raised floor a lifted swing foot keeps its lowest point
            above (``FeetConfig.swing_floor_m``), placed likewise below it.
    """
    from wbr.robot.cache import load_entry, save_entry

    key = _solver_key(robot, placo_robot, margin_m, swing_floor_m)
    entry = load_entry(SOLVER_CACHE, robot.name, key) if key else None
    info = _info_from_arrays(entry[1]) if entry is not None else None
    if entry is not None and info is not None:
        geom, arrays = entry
        for name, pts in arrays.items():
            if name.startswith(_HULL_POINTS):
                geom.geometryObjects[int(name[len(_HULL_POINTS) :])].geometry = _hull_geometry(pts)
        _replace_geometry(placo_robot.collision_model, geom)
        log.info("solver collision model (cached): %s", info)
        return info
    info, hull_points = _build(robot, placo_robot, margin_m, swing_floor_m)
    if key:
        import coal

        # pinocchio cannot serialise the hulls coal's convexHull returns: the entry holds a
        # placeholder and the points, and the hull is taken again on loading (the same hull).
        stored = placo_robot.collision_model.copy()
        for gid in hull_points:
            stored.geometryObjects[gid].geometry = coal.Sphere(1.0)
        arrays = _info_arrays(info) | {f"{_HULL_POINTS}{gid}": pts for gid, pts in hull_points.items()}
        save_entry(SOLVER_CACHE, robot.name, key, stored, arrays)
    return info


def _solver_key(robot: RobotModel, placo_robot: PlacoRobot, margin_m: float, swing_floor_m: float) -> str:
    """The cache key of the solver collision model ("" when the robot's model has none: the cache
    is disabled or did not cover it)."""
    import sys

    from wbr.geometry import capsules, shapes
    from wbr.robot.cache import digest, source_parts
    from wbr.solve import placo_robot as placo_robot_module

    if not robot.collision_key:
        return ""
    pmodel = placo_robot.model
    frames = "\n".join(str(f.name) for f in pmodel.frames)
    return digest(source_parts(sys.modules[__name__], capsules, shapes, placo_robot_module) + [
        ("robot collision model", robot.collision_key.encode()),
        ("placo model", f"nq {pmodel.nq} nv {pmodel.nv}\n{frames}".encode()),
        ("margin_m", repr(float(margin_m)).encode()),
        ("swing_floor_m", repr(float(swing_floor_m)).encode()),
    ])


def _info_arrays(info: SolverCollisionInfo) -> dict[str, NDArray]:
    """``info`` as arrays for the cache (``_info_from_arrays`` reads them back exactly)."""
    arrays: dict[str, NDArray] = {
        "counts": np.array([info.num_capsules, info.num_pairs, info.num_ground_pairs, info.num_hulls], dtype=np.int64),
        "foot_clearance_m": np.array(info.foot_clearance_m, dtype=np.float64),
    }
    for i, pts in enumerate(info.foot_points):
        arrays[f"foot_points_{i}"] = np.asarray(pts, dtype=np.float64)
    return arrays


def _info_from_arrays(arrays: dict[str, NDArray]) -> SolverCollisionInfo | None:
    """The ``SolverCollisionInfo`` of ``_info_arrays``, or None if they are not such arrays."""
    counts, clearance = arrays.get("counts"), arrays.get("foot_clearance_m")
    if counts is None or clearance is None or counts.shape != (4,) or clearance.shape != (2,):
        log.warning("solver collision cache entry without its counts: rebuilding it")
        return None
    feet = tuple(arrays[f"foot_points_{i}"] for i in range(len(clearance)) if f"foot_points_{i}" in arrays)
    n_caps, n_pairs, n_ground, n_hulls = (int(c) for c in counts)
    return SolverCollisionInfo(n_caps, n_pairs, n_ground, (float(clearance[0]), float(clearance[1])), n_hulls, feet)


def _replace_geometry(dst: SolverGeometryModel, src: GeometryModel) -> None:
    """Make ``dst`` hold ``src``'s geometries and pairs, in their order."""
    import pinocchio as pin

    for name in [str(dst.geometryObjects[i].name) for i in range(dst.ngeoms)]:
        dst.removeGeometryObject(name)
    dst.removeAllCollisionPairs()
    for go in src.geometryObjects:
        dst.addGeometryObject(go)
    for cp in src.collisionPairs:
        dst.addCollisionPair(pin.CollisionPair(int(cp.first), int(cp.second)))


def _build(
    robot: RobotModel, placo_robot: PlacoRobot, margin_m: float, swing_floor_m: float
) -> tuple[SolverCollisionInfo, dict[int, NDArray[np.float64]]]:
    """``build_solver_collision_model`` without the cache; also the input points of the hulls it
    took (by geometry index, see ``_populate``)."""
    import coal
    import pinocchio as pin

    problem = robot.problem
    src: GeometryModel = robot.collision_model
    pmodel = placo_robot.model
    dst = placo_robot.collision_model
    group_of: dict[str, str] = {}
    for gname, links in problem.collision_groups.items():
        for link in links:
            group_of[link] = gname
    foot_joints = {_pin(robot).frames[_pin(robot).getFrameId(f.frame)].parentJoint for f in problem.feet}

    # Hull world placements in the nominal pose, to tell a capsule overlap from a real one.
    rdata = _pin(robot).createData()
    src_gdata = pin.GeometryData(src)
    pin.updateGeometryPlacements(robot.model, rdata, src, src_gdata, robot.q_nominal)

    def hull_distance(members_a: tuple[int, ...], members_b: tuple[int, ...]) -> float:
        best = np.inf
        for ia in members_a:
            for ib in members_b:
                res = coal.DistanceResult()
                d = coal.distance(
                    src.geometryObjects[ia].geometry, coal.Transform3s(src_gdata.oMg[ia]),
                    src.geometryObjects[ib].geometry, coal.Transform3s(src_gdata.oMg[ib]),
                    coal.DistanceRequest(), res,
                )
                best = min(best, float(d))
        return best

    use_hull: set[tuple[int, ...]] = set()
    for _ in range(3):  # capsules first; a pair whose capsules overlap at rest but hulls do not -> hulls
        kept, pruned, ground_ids, n_caps, hull_points = _populate(robot, dst, pmodel, group_of, foot_joints, use_hull, margin_m, swing_floor_m)
        switch = {m for pair in pruned if hull_distance(*pair) > margin_m + REST_SLACK_M for m in pair} - use_hull
        if not switch:
            break
        use_hull |= switch
    ground_id = dst.getGeometryId(GROUND_NAME)
    for gid in ground_ids:
        dst.addCollisionPair(pin.CollisionPair(gid, ground_id))

    # How far the foot's hull reaches below its sole plane, in the sole frame (so the nominal
    # pose's foot tilt does not matter): the contact target lifts the sole by that much.
    clearance = []
    foot_points = []
    for foot in problem.feet:
        fid = _pin(robot).getFrameId(foot.frame)
        frame = _pin(robot).frames[fid]
        sole_in_joint = frame.placement * pin.SE3(np.eye(3), np.asarray(foot.sole_offset))
        lowest = 0.0
        points = [np.zeros((0, 3))]
        for go in src.geometryObjects:
            if go.parentJoint == frame.parentJoint:
                pts = placed_points(go.geometry, go.placement)
                local = (pts - np.asarray(sole_in_joint.translation)) @ np.asarray(sole_in_joint.rotation)
                lowest = min(lowest, float(local[:, 2].min()))
                points.append(local)
        clearance.append(-lowest)
        foot_points.append(np.concatenate(points))
    _add_sole_corners(robot, dst, pmodel, clearance, ground_id)
    info = SolverCollisionInfo(n_caps, len(kept), len(ground_ids), (clearance[0], clearance[1]), len(use_hull), tuple(foot_points))
    log.info("solver collision model: %s", info)
    return info, hull_points


#: Pseudo-group of the links in no self-collision group: bodies paired with the ground only.
_GROUND_ONLY = "(ground only)"

#: Radius (m) of the spheres at each sole corner (see ``_add_sole_corners``).
CORNER_RADIUS_M = 0.005


def _add_sole_corners(robot: RobotModel, dst: SolverGeometryModel, pmodel: PinModel, clearance: list[float], ground_id: int) -> None:
    """Four small spheres at each sole's corners, at the hull's lowest level, paired with the ground.

    placo's avoidance constraint holds one witness point per pair: a foot hull that pitches or
    rolls in a step can dip the opposite end through the ground (or the swing floor) while its
    witness point stays clear. A sphere per corner gives each end its own witness point.
    """
    import coal
    import pinocchio as pin

    for foot, drop in zip(robot.problem.feet, clearance):
        fid = pmodel.getFrameId(foot.frame)
        frame = pmodel.frames[fid]
        sole_in_joint = frame.placement * pin.SE3(np.eye(3), np.asarray(foot.sole_offset))
        for c, (sx, sy) in enumerate(((1, 1), (1, -1), (-1, -1), (-1, 1))):
            local = np.array([sx * foot.half_length, sy * foot.half_width, -drop + CORNER_RADIUS_M])
            placement = pin.SE3(np.eye(3), sole_in_joint.act(local))
            gid = dst.addGeometryObject(
                pin.GeometryObject(f"wbr_corner{c}_{foot.frame}", frame.parentJoint, fid, placement, coal.Sphere(CORNER_RADIUS_M))
            )
            dst.addCollisionPair(pin.CollisionPair(gid, ground_id))


def _populate(
    robot: RobotModel,
    dst: SolverGeometryModel,
    pmodel: PinModel,
    group_of: dict[str, str],
    foot_joints: set[int],
    use_hull: set[tuple[int, ...]],
    margin_m: float,
    swing_floor_m: float,
) -> tuple[list[tuple[int, int]], list[tuple[tuple[int, ...], tuple[int, ...]]], list[int], int, dict[int, NDArray[np.float64]]]:
    """Fill ``dst`` with the links' shapes (those in no group for the ground only), a ground plane last,
    and the group pairs.

    The hulls of one group carried by one joint (a hand: wrist, sensor, gripper links) become one
    capsule containing them all, unless that body is in ``use_hull`` (then each hull is kept).
    Feet always keep their hulls. Returns the kept pairs, the body pairs pruned because they are
    within ``margin_m + REST_SLACK_M`` in the nominal pose (as tuples of source geometry indices),
    the geometries to pair with the ground, the capsule count, and the points each hull made here
    was taken around (by geometry index: ``wbr.robot.cache`` cannot store such a hull, only redo it).
    """
    import coal
    import pinocchio as pin

    for name in [str(dst.geometryObjects[i].name) for i in range(dst.ngeoms)]:
        dst.removeGeometryObject(name)
    dst.removeAllCollisionPairs()
    problem = robot.problem
    src: GeometryModel = robot.collision_model
    bodies: dict[tuple[int, str], list[int]] = {}
    for i, go in enumerate(src.geometryObjects):
        link = _pin(robot).frames[go.parentFrame].name
        # A link in no self-collision group still has to stay above the ground: it becomes a
        # body paired with the ground only.
        bodies.setdefault((int(go.parentJoint), group_of.get(link, _GROUND_ONLY)), []).append(i)
    ids: dict[str, list[tuple[tuple[int, ...], list[int]]]] = {g: [] for g in problem.collision_groups}
    ids[_GROUND_ONLY] = []
    ground_ids: list[int] = []
    n_caps = 0
    hull_points: dict[int, NDArray[np.float64]] = {}
    for (joint, group), members in bodies.items():
        key = tuple(members)
        gids = []
        first = src.geometryObjects[members[0]]
        link = _pin(robot).frames[first.parentFrame].name
        if len(members) == 1 and (joint in foot_joints or key in use_hull):
            geom, placement = first.geometry, first.placement
        else:
            allpts = body_points(src.geometryObjects[i] for i in members)
            if joint in foot_joints or key in use_hull:  # one hull around the body's hulls
                geom, placement = _hull_geometry(allpts), pin.SE3.Identity()
                hull_points[dst.ngeoms] = np.asarray(allpts, dtype=np.float64)
            else:
                geom, placement = _capsule_geometry(fit_capsule(allpts))
                n_caps += 1
        gids.append(dst.addGeometryObject(pin.GeometryObject(f"{first.name}_body", joint, pmodel.getFrameId(link), placement, geom)))
        ids[group].append((key, gids))
        # Every body, the trunk's and the head's too (floor work: lying, rolling, cartwheels).
        ground_ids.extend(gids)
    body_pairs: set[tuple[tuple[int, ...], tuple[int, ...]]] = set()
    gid_of: dict[tuple[int, ...], list[int]] = {}
    joint_of: dict[tuple[int, ...], int] = {}
    for entries in ids.values():
        for key, gids in entries:
            gid_of[key] = gids
            joint_of[key] = int(src.geometryObjects[key[0]].parentJoint)
    parents = _pin(robot).parents
    for g1, g2 in problem.collision_pairs:
        for ka, _ in ids[g1]:
            for kb, _ in ids[g2]:
                ja, jb = joint_of[ka], joint_of[kb]
                # A group paired with itself (a wrist against its own forearm): never a body with
                # its parent or child, which touch at the joint by construction.
                if ka != kb and ja != jb and parents[ja] != jb and parents[jb] != ja:
                    body_pairs.add((min(ka, kb), max(ka, kb)))
    data = pmodel.createData()
    kept: list[tuple[int, int]] = []
    pruned: list[tuple[tuple[int, ...], tuple[int, ...]]] = []
    geom_pairs = {(a, b): [(min(x, y), max(x, y)) for x in gid_of[a] for y in gid_of[b]] for a, b in body_pairs}
    for pairs in geom_pairs.values():
        for x, y in pairs:
            dst.addCollisionPair(pin.CollisionPair(x, y))
    gdata = pin.GeometryData(dst)
    pin.updateGeometryPlacements(pmodel, data, dst, gdata, robot.q_nominal)
    pin.computeDistances(dst, gdata)
    dist = {(cp.first, cp.second): res.min_distance for cp, res in zip(dst.collisionPairs, gdata.distanceResults)}
    for body_pair, pairs in geom_pairs.items():
        if min(dist[p] for p in pairs) > margin_m + REST_SLACK_M:
            kept.extend(pairs)
        else:
            pruned.append(body_pair)
    dst.removeAllCollisionPairs()
    for a, b in kept:
        dst.addCollisionPair(pin.CollisionPair(a, b))
    plane = coal.Halfspace(np.array([0.0, 0.0, 1.0]), 0.0)
    ground = pin.GeometryObject(GROUND_NAME, 0, 0, pin.SE3(np.eye(3), np.array([0.0, 0.0, -margin_m - 1e-3])), plane)
    dst.addGeometryObject(ground)
    floor = pin.GeometryObject(SWING_FLOOR_NAME, 0, 0, pin.SE3(np.eye(3), np.array([0.0, 0.0, swing_floor_m - margin_m - 1e-3])), coal.Halfspace(np.array([0.0, 0.0, 1.0]), 0.0))
    dst.addGeometryObject(floor)
    return kept, pruned, ground_ids, n_caps, hull_points


def _bounding_capsule(geometry: CollisionGeometry, placement: Any) -> tuple[NDArray[np.float64], NDArray[np.float64], float]:
    """Segment ends (in the parent joint's frame) and radius of a capsule containing ``geometry``.

    Capsules, cylinders and spheres are bounded exactly; convex meshes and boxes by the capsule
    fitted to their vertices (a capsule is convex, so containing the vertices contains the hull).
    """
    import coal

    rot, trans = np.asarray(placement.rotation), np.asarray(placement.translation)
    if isinstance(geometry, (coal.Capsule, coal.Cylinder)):
        hl = float(geometry.halfLength)
        ends = np.array([[0.0, 0.0, -hl], [0.0, 0.0, hl]]) @ rot.T + trans
        return ends[0], ends[1], float(geometry.radius)
    if isinstance(geometry, coal.Sphere):
        return trans.copy(), trans.copy(), float(geometry.radius)
    cap = fit_capsule(placed_points(geometry, placement))
    return cap.a, cap.b, float(cap.radius)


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




def collision_bodies(placo_robot: PlacoRobot, robot: RobotModel | None = None) -> CollisionBodies:
    """Pairs and bounding capsules of the solver collision model (read once, before any solve).

    With ``robot``, also the geometries of each foot (``problem.feet`` order) and the swing floor.
    """
    cm = placo_robot.collision_model
    model = placo_robot.model
    ground = cm.getGeometryId(GROUND_NAME)
    floor = cm.getGeometryId(SWING_FLOOR_NAME) if cm.existGeometryName(SWING_FLOOR_NAME) else -1
    feet: list[tuple[int, ...]] = []
    if robot is not None:
        for foot in robot.problem.feet:
            joint = model.frames[model.getFrameId(foot.frame)].parentJoint
            feet.append(tuple(i for i, go in enumerate(cm.geometryObjects) if go.parentJoint == joint and i not in (ground, floor)))
    self_pairs, ground_pairs = [], []
    for cp in cm.collisionPairs:
        if ground in (cp.first, cp.second):
            body = cp.second if cp.first == ground else cp.first
            ground_pairs.append((int(body), int(ground)))
        else:
            self_pairs.append((int(cp.first), int(cp.second)))
    n = len(cm.geometryObjects)
    frames: list[str] = []
    ends_a, ends_b, radii, plane_z = np.zeros((n, 3)), np.zeros((n, 3)), np.zeros(n), np.zeros(n)
    for i, go in enumerate(cm.geometryObjects):
        if i in (ground, floor):
            frames.append("")
            plane_z[i] = float(go.placement.translation[2])
            continue
        a, b, radii[i] = _bounding_capsule(go.geometry, go.placement)
        frame = model.frames[go.parentFrame]
        # Express the segment in the geometry's link frame (what placo can give a pose for).
        fp = frame.placement
        rot_t, trans = np.asarray(fp.rotation).T, np.asarray(fp.translation)
        ends_a[i], ends_b[i] = rot_t @ (a - trans), rot_t @ (b - trans)
        frames.append(str(frame.name))
    return CollisionBodies(
        tuple(self_pairs), tuple(ground_pairs), tuple(frames), ends_a, ends_b, radii, plane_z,
        swing_floor=int(floor), foot_geometries=tuple(feet),
    )


class ExactDistances:
    """Exact distances of chosen pairs of the solver collision model, at a given configuration.

    placo's ``distances()`` computes every pair it holds (≈0.3 ms for 130 pairs); checking a
    step for interpenetration needs only the few pairs whose bounding capsules overlap. This keeps
    its own copy of the model with every pair the solver can select, and pinocchio/coal data.
    """

    def __init__(self, placo_robot: PlacoRobot, bodies: CollisionBodies) -> None:
        import pinocchio as pin

        self._model = placo_robot.model
        self._data = self._model.createData()
        geom = placo_robot.collision_model.copy()
        geom.removeAllCollisionPairs()
        pairs = list(bodies.self_pairs) + list(bodies.ground_pairs)
        if bodies.swing_floor >= 0:
            pairs += [(g, bodies.swing_floor) for geoms in bodies.foot_geometries for g in geoms]
        self._index: dict[tuple[int, int], int] = {}
        for a, b in pairs:
            if (a, b) not in self._index:
                self._index[(a, b)] = len(self._index)
                geom.addCollisionPair(pin.CollisionPair(a, b))
        self._geom = geom
        self._gdata = geom.createData()
        self._q: NDArray[np.float64] | None = None
        planes = {b for _, b in bodies.ground_pairs} | ({bodies.swing_floor} if bodies.swing_floor >= 0 else set())
        self._limb = {p: p[1] not in planes for p in self._index}
        # Limb distances depend on the joints only (not on where the whole robot stands): kept
        # per joint configuration, a step that only moves the floating base reuses them.
        self._joints: NDArray[np.float64] | None = None
        self._limb_cache: dict[tuple[int, int], float] = {}

    def __call__(self, q: NDArray[np.float64], pairs: list[tuple[int, int]]) -> NDArray[np.float64]:
        """(P,) signed distances (m; negative: penetration depth) of ``pairs`` at configuration ``q``."""
        import pinocchio as pin

        q = np.asarray(q)
        if self._joints is None or not np.array_equal(q[7:], self._joints):
            self._joints = np.array(q[7:], copy=True)
            self._limb_cache = {}
        cache = self._limb_cache
        out = np.empty(len(pairs))
        placed = False  # the geometry placements are at ``q`` (checked once per call)
        for k, p in enumerate(pairs):
            d = cache.get(p)
            if d is None:
                if not placed:
                    if self._q is None or not np.array_equal(q, self._q):
                        pin.updateGeometryPlacements(self._model, self._data, self._geom, self._gdata, q)
                        self._q = np.array(q, copy=True)
                    placed = True
                d = pin.computeDistance(self._geom, self._gdata, self._index[p]).min_distance
                if self._limb[p]:
                    cache[p] = d
            out[k] = d
        return out
