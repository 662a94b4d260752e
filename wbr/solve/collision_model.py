"""The solver's collision model: capsules around the hulls of the limbs, foot hulls, and the ground.

Placo's self-collision constraint over the URDF meshes costs ~300 ms per solve; capsules fitted
to contain each hull (so that avoiding capsule contact avoids hull contact) and a pair list limited
to what a human motion can bring together keep it well under a millisecond. The ground is a
half-space attached to the universe, so the same constraint keeps every listed body above z = 0.
"""

from __future__ import annotations

import logging
from dataclasses import dataclass

import numpy as np
from numpy.typing import NDArray

from wbr.robot.model import RobotModel
from wbr.solve.capsules import Capsule, fit_capsule

log = logging.getLogger(__name__)

GROUND_NAME = "wbr_ground"
#: A pair closer than margin + this in the nominal pose is a structural overlap, not checked (m).
REST_SLACK_M = 0.002


def geometry_points(geometry: object) -> NDArray[np.float64]:
    """(N, 3) points whose convex hull is ``geometry`` (convex, sphere, box, cylinder, capsule)."""
    import coal

    if isinstance(geometry, coal.ConvexBase):
        return np.asarray(geometry.points(), dtype=np.float64).reshape(-1, 3)
    ang = np.linspace(0.0, 2.0 * np.pi, 24, endpoint=False)
    if isinstance(geometry, coal.Sphere):
        r = geometry.radius
        u, v = np.meshgrid(ang, np.linspace(-np.pi / 2, np.pi / 2, 9))
        return (r * np.stack([np.cos(v) * np.cos(u), np.cos(v) * np.sin(u), np.sin(v)], -1)).reshape(-1, 3)
    if isinstance(geometry, coal.Box):
        h = np.asarray(geometry.halfSide)
        signs = np.array([[x, y, z] for x in (-1, 1) for y in (-1, 1) for z in (-1, 1)], dtype=float)
        return signs * h
    if isinstance(geometry, (coal.Cylinder, coal.Capsule)):
        r, hl = geometry.radius, geometry.halfLength
        ring = np.stack([r * np.cos(ang), r * np.sin(ang)], -1)
        pts = [np.c_[ring, np.full(len(ang), z)] for z in (-hl, hl)]
        if isinstance(geometry, coal.Capsule):
            pts += [np.array([[0.0, 0.0, -hl - r], [0.0, 0.0, hl + r]])]
        return np.concatenate(pts)
    raise TypeError(f"unsupported collision geometry {type(geometry).__name__}")


def _capsule_geometry(cap: Capsule) -> tuple[object, object]:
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
    return coal.Capsule(cap.radius, max(length / 2.0, 1e-6)), pin.SE3(rot, 0.5 * (cap.a + cap.b))


@dataclass(frozen=True)
class SolverCollisionInfo:
    """What was built: counts and the foot clearance (sole frame to lowest hull point, metres)."""

    num_capsules: int
    num_pairs: int
    num_ground_pairs: int
    foot_clearance_m: tuple[float, float]
    num_hulls: int = 0


def build_solver_collision_model(robot: RobotModel, placo_robot: object, margin_m: float) -> SolverCollisionInfo:
    """Replace ``placo_robot.collision_model`` by capsules, foot hulls and a ground half-space.

    Args:
        robot: the robot (its collision model holds the convex hulls).
        placo_robot: a placo RobotWrapper of the same URDF (extra fixed frames allowed).
        margin_m: the self-collision margin; the ground plane is placed ``margin_m + 1 mm`` below
            z = 0 so that a body held at z >= 0 satisfies the constraint.
    """
    import coal
    import pinocchio as pin

    problem = robot.problem
    src = robot.collision_model
    pmodel = placo_robot.model  # type: ignore[attr-defined]
    dst = placo_robot.collision_model  # type: ignore[attr-defined]
    group_of: dict[str, str] = {}
    for gname, links in problem.collision_groups.items():
        for link in links:
            group_of[link] = gname
    foot_joints = {robot.model.frames[robot.model.getFrameId(f.frame)].parentJoint for f in problem.feet}  # type: ignore[attr-defined]

    # Hull world placements in the nominal pose, to tell a capsule overlap from a real one.
    rdata = robot.model.createData()  # type: ignore[attr-defined]
    src_gdata = pin.GeometryData(src)
    pin.updateGeometryPlacements(robot.model, rdata, src, src_gdata, robot.q_nominal)
    src_index = {str(go.name): i for i, go in enumerate(src.geometryObjects)}

    def hull_distance(name_a: str, name_b: str) -> float:
        ia, ib = src_index[name_a], src_index[name_b]
        res = coal.DistanceResult()
        return float(
            coal.distance(
                src.geometryObjects[ia].geometry, coal.Transform3s(src_gdata.oMg[ia]),
                src.geometryObjects[ib].geometry, coal.Transform3s(src_gdata.oMg[ib]),
                coal.DistanceRequest(), res,
            )
        )

    use_hull: set[str] = set()
    for _ in range(3):  # capsules first; a pair whose capsules overlap at rest but hulls do not -> hulls
        kept, pruned, ground_ids, n_caps = _populate(robot, dst, pmodel, group_of, foot_joints, use_hull, margin_m)
        switch = {n for pair in pruned if hull_distance(*pair) > margin_m + REST_SLACK_M for n in pair} - use_hull
        if not switch:
            break
        use_hull |= switch
    ground_id = dst.ngeoms - 1
    for gid in ground_ids:
        dst.addCollisionPair(pin.CollisionPair(gid, ground_id))

    clearance = []
    for foot in problem.feet:
        link = robot.model.frames[robot.model.getFrameId(foot.frame)].name  # type: ignore[attr-defined]
        lowest = np.inf
        rdata = robot.model.createData()  # type: ignore[attr-defined]
        pin.framesForwardKinematics(robot.model, rdata, robot.q_nominal)
        pin.updateGeometryPlacements(robot.model, rdata, src, pin.GeometryData(src))
        sole = rdata.oMf[robot.model.getFrameId(foot.frame)].act(np.asarray(foot.sole_offset))  # type: ignore[attr-defined]
        for go in src.geometryObjects:
            if go.parentJoint == robot.model.frames[robot.model.getFrameId(link)].parentJoint:  # type: ignore[attr-defined]
                pts = geometry_points(go.geometry)
                world = rdata.oMi[go.parentJoint].act(go.placement)
                z = (pts @ np.asarray(world.rotation).T + np.asarray(world.translation))[:, 2]
                lowest = min(lowest, float(z.min()))
        clearance.append(float(sole[2] - lowest) if np.isfinite(lowest) else 0.0)
    info = SolverCollisionInfo(n_caps, len(kept), len(ground_ids), (clearance[0], clearance[1]), len(use_hull))
    log.info("solver collision model: %s", info)
    return info


def _populate(
    robot: RobotModel,
    dst: object,
    pmodel: object,
    group_of: dict[str, str],
    foot_joints: set[int],
    use_hull: set[str],
    margin_m: float,
) -> tuple[list[tuple[int, int]], list[tuple[str, str]], list[int], int]:
    """Fill ``dst`` with the group links' shapes, a ground plane last, and the group pairs.

    Returns the kept pairs, the pairs pruned because they are within ``margin_m + 1 cm`` in the
    nominal pose (by geometry name), the geometries to pair with the ground, and the capsule count.
    """
    import coal
    import pinocchio as pin

    for name in [str(dst.geometryObjects[i].name) for i in range(dst.ngeoms)]:  # type: ignore[attr-defined]
        dst.removeGeometryObject(name)  # type: ignore[attr-defined]
    dst.removeAllCollisionPairs()  # type: ignore[attr-defined]
    problem = robot.problem
    ids: dict[str, list[int]] = {g: [] for g in problem.collision_groups}
    ground_ids: list[int] = []
    n_caps = 0
    for go in robot.collision_model.geometryObjects:  # type: ignore[attr-defined]
        link = robot.model.frames[go.parentFrame].name  # type: ignore[attr-defined]
        if link not in group_of:
            continue
        if go.parentJoint in foot_joints or str(go.name) in use_hull:  # feet keep hulls: flat soles
            geom, placement = go.geometry, go.placement
        else:
            pts = geometry_points(go.geometry)
            pts_joint = pts @ np.asarray(go.placement.rotation).T + np.asarray(go.placement.translation)
            geom, placement = _capsule_geometry(fit_capsule(pts_joint))
            n_caps += 1
        gid = dst.addGeometryObject(pin.GeometryObject(go.name, int(go.parentJoint), pmodel.getFrameId(link), placement, geom))  # type: ignore[attr-defined]
        ids[group_of[link]].append(gid)
        if group_of[link] not in ("torso", "head", "pelvis"):
            ground_ids.append(gid)
    pairs: set[tuple[int, int]] = set()
    objs = dst.geometryObjects  # type: ignore[attr-defined]
    for g1, g2 in problem.collision_pairs:
        for a in ids[g1]:
            for b in ids[g2]:
                if a != b and objs[a].parentJoint != objs[b].parentJoint:
                    pairs.add((min(a, b), max(a, b)))
    for a, b in sorted(pairs):
        dst.addCollisionPair(pin.CollisionPair(a, b))  # type: ignore[attr-defined]
    data = pmodel.createData()  # type: ignore[attr-defined]
    gdata = pin.GeometryData(dst)
    pin.updateGeometryPlacements(pmodel, data, dst, gdata, robot.q_nominal)
    pin.computeDistances(dst, gdata)
    kept, pruned = [], []
    for cp, res in zip(list(dst.collisionPairs), gdata.distanceResults):  # type: ignore[attr-defined]
        if res.min_distance > margin_m + REST_SLACK_M:
            kept.append((cp.first, cp.second))
        else:
            pruned.append((str(objs[cp.first].name), str(objs[cp.second].name)))
    dst.removeAllCollisionPairs()  # type: ignore[attr-defined]
    for a, b in kept:
        dst.addCollisionPair(pin.CollisionPair(a, b))  # type: ignore[attr-defined]
    plane = coal.Halfspace(np.array([0.0, 0.0, 1.0]), 0.0)
    ground = pin.GeometryObject(GROUND_NAME, 0, 0, pin.SE3(np.eye(3), np.array([0.0, 0.0, -margin_m - 1e-3])), plane)
    dst.addGeometryObject(ground)  # type: ignore[attr-defined]
    return kept, pruned, ground_ids, n_caps
