"""Pinocchio kinematics of the refinement: keypoints, sole corners and feet, with their Jacobians.

The increment of a configuration is ``dx = (δp, δφ, δθ)`` per frame: base translation in the world
frame (m), base rotation as a world-frame rotation vector about the base origin (rad), joint
increments (rad). ``retract`` applies it: ``p ← p + δp``, ``R ← exp(δφ) R``, ``θ ← θ + δθ``. In these
coordinates finite differences of the base position over frames are exactly linear, and every
point of the robot moves by ``δp + δφ × (x − p)`` under a base increment.
"""

from __future__ import annotations

from dataclasses import dataclass, field
from typing import TYPE_CHECKING, Any

import numpy as np
from numpy.typing import NDArray

from wbr.geometry.polygon import sole_rectangle
from wbr.geometry.rotations import skew
from wbr.geometry.shapes import geometry_points
from wbr.refine.collision import (
    BROAD_PHASE_M,
    TRIGGER_M,
    CapsuleSet,
    build_capsules,
    capsule_distances,
    capsule_distances_at,
)
from wbr.robot.model import RobotModel
from wbr.robot.typing import GeometryModel, PinData, PinModel
from wbr.skeleton import CANONICAL_JOINTS

if TYPE_CHECKING:  # scipy.spatial costs a second to import: imported where used
    from scipy.spatial.transform import Rotation


@dataclass(frozen=True)
class RefinePoints:
    """The robot points the refinement looks at (precomputed once per robot).

    Attributes:
        frame_ids: (P,) pinocchio frame of each point; points 0..K-1 are the canonical keypoints,
            then 4 sole corners of the left foot, then 4 of the right foot, then the corners of a
            box around each hand (``hand_ground_points``; ground rows only).
        offsets: (P, 3) offset of each point in its frame (m).
        masks: (P, nv) True where a velocity column moves the point (its joint supports the frame).
        foot_frame_ids: (2,) frames of the left and right foot.
        foot_masks: (2, nv) support masks of the feet.
        sole_centres: (2, 3) sole centre of each foot in its frame (m).
        num_keypoints: K.
        nv: velocity dimension of the model (6 + n).
        capsules: the self-collision capsules, or None (no self-collision constraint).
        capsule_masks: (C, nv) support masks of the capsules' joints.
        robot: the robot the points belong to (for terms that need its dynamics), or None.
    """

    frame_ids: NDArray[np.int64]
    offsets: NDArray[np.float64]
    masks: NDArray[np.bool_]
    foot_frame_ids: NDArray[np.int64]
    foot_masks: NDArray[np.bool_]
    sole_centres: NDArray[np.float64]
    num_keypoints: int
    nv: int
    capsules: CapsuleSet | None = None
    capsule_masks: NDArray[np.bool_] | None = None
    robot: RobotModel | None = field(default=None, compare=False, repr=False)

    @property
    def num_points(self) -> int:
        """P, keypoints plus sole corners."""
        return len(self.frame_ids)


@dataclass(frozen=True)
class Kinematics:
    """Forward kinematics of T configurations (and optionally Jacobians in increment coordinates).

    Attributes:
        points: (T, P, 3) world positions of the refinement points (m).
        foot_pos: (T, 2, 3) world position of each foot frame origin (m).
        foot_rot: (T, 2, 3, 3) world orientation of each foot frame.
        com: (T, 3) centre of mass (m), or None when not computed.
        point_jac: (T, P, 3, nv) d points / d dx, or None.
        foot_jac: (T, 2, 6, nv) d (foot position, foot world rotation vector) / d dx, or None.
        com_jac: (T, 3, nv) d com / d dx, or None.
        coll_dist: (T, M) surface distance of each capsule pair (m), or None.
        coll_near: (N, 2) (frame, pair) of the pairs closer than ``TRIGGER_M``, with Jacobians.
        coll_jac: (N, nv) d distance / d dx of those pairs.
        hull_dist: (H,) signed distance of each requested (frame, collision pair) of the
            collision model's convex hulls (m; ``evaluate(..., hull=...)``), or None.
        hull_jac: (H, nv) d distance / d dx of those, or None.
        low_z: (R,) height of the lowest point of each requested (frame, collision shape) (m;
            ``evaluate(..., low=...)``, the metrics' support point straight down), or None.
        low_jac: (R, nv) d height / d dx of those (the support point held on its body), or None.
    """

    points: NDArray[np.float64]
    foot_pos: NDArray[np.float64]
    foot_rot: NDArray[np.float64]
    com: NDArray[np.float64] | None = None
    point_jac: NDArray[np.float64] | None = None
    foot_jac: NDArray[np.float64] | None = None
    com_jac: NDArray[np.float64] | None = None
    coll_dist: NDArray[np.float64] | None = None
    coll_near: NDArray[np.int64] | None = None
    coll_jac: NDArray[np.float64] | None = None
    hull_dist: NDArray[np.float64] | None = None
    hull_jac: NDArray[np.float64] | None = None
    low_z: NDArray[np.float64] | None = None
    low_jac: NDArray[np.float64] | None = None


def sole_plane_z(robot: RobotModel, foot: int) -> float:
    """Height in the foot frame of the lowest point of the foot's collision hulls (m).

    Falls back to the sole offset's height when the foot link carries no convex geometry.
    """
    model, coll = robot.model, robot.collision_model
    frame = model.frames[model.getFrameId(robot.problem.feet[foot].frame)]
    lowest = float(robot.problem.feet[foot].sole_offset[2])
    for go in coll.geometryObjects:
        points = getattr(go.geometry, "points", None)
        if go.parentJoint != frame.parentJoint or not callable(points):
            continue
        f_m_g = frame.placement.inverse() * go.placement
        z = (np.asarray(points()) @ f_m_g.rotation.T + f_m_g.translation)[:, 2]
        lowest = min(lowest, float(z.min()))
    return lowest


#: The refinement's sole corner order (its points and ground rows are indexed by it).
_CORNER_ORDER = ((1, 1), (1, -1), (-1, 1), (-1, -1))


def sole_corners(robot: RobotModel) -> NDArray[np.float64]:
    """(2, 4, 3) sole rectangle corners of (left, right) foot, in the foot frame (m).

    The rectangle is the problem file's sole; its height is the lowest point of the foot's
    collision hulls, so that corners above the ground mean a sole above the ground.
    """
    out = np.empty((2, 4, 3))
    for i, foot in enumerate(robot.problem.feet):
        c = np.asarray(foot.sole_offset, dtype=np.float64).copy()
        c[2] = sole_plane_z(robot, i)
        out[i] = c + sole_rectangle(foot.half_length, foot.half_width, order=_CORNER_ORDER)
    return out


def _support_mask(model: PinModel, frame_id: int) -> NDArray[np.bool_]:
    mask = np.zeros(model.nv, dtype=np.bool_)
    joint = int(model.frames[frame_id].parentJoint)
    for j in model.supports[joint]:
        jm = model.joints[j]
        if jm.nv > 0:
            mask[jm.idx_v : jm.idx_v + jm.nv] = True
    return mask


#: Keypoints whose link and everything beyond it (a hand with its gripper) also get ground points.
HAND_KEYPOINTS = ("left_wrist", "right_wrist")


def hand_ground_points(robot: RobotModel, keypoint: str) -> NDArray[np.float64]:
    """(8, 3) corners of a box around a hand's collision geometry, in the wrist keypoint's frame (m).

    The box holds the hull vertices of every geometry on the wrist's joint and the joints beyond
    it (fingers, gripper), placed at the nominal configuration; a corner above the ground keeps
    the hull above it (the fingers move little: the posture task holds them). Empty (0, 3) when
    the hand has no collision geometry.
    """
    import pinocchio as pin


    model, cm = robot.model, robot.collision_model
    fid = int(model.getFrameId(robot.problem.keypoint(keypoint).frame))
    joint = int(model.frames[fid].parentJoint)
    beyond = {int(j) for j in model.subtrees[joint]}
    data = model.createData()
    pin.framesForwardKinematics(model, data, robot.q_nominal)
    world_to_frame = data.oMf[fid].inverse()
    pts = []
    for go in cm.geometryObjects:
        if int(go.parentJoint) not in beyond:
            continue
        placement = world_to_frame * data.oMi[int(go.parentJoint)] * go.placement
        v = geometry_points(go.geometry)
        pts.append(v @ np.asarray(placement.rotation).T + np.asarray(placement.translation))
    if not pts:
        return np.zeros((0, 3))
    allp = np.concatenate(pts)
    lo, hi = allp.min(axis=0), allp.max(axis=0)
    return np.array([[x, y, z] for x in (lo[0], hi[0]) for y in (lo[1], hi[1]) for z in (lo[2], hi[2])])


def refine_points(robot: RobotModel, self_collision: bool = True) -> RefinePoints:
    """The keypoints (canonical order), sole corners and hand box corners of ``robot`` (and its capsules)."""
    model = robot.model
    kps = [robot.problem.keypoint(name) for name in CANONICAL_JOINTS]
    frames = [int(model.getFrameId(k.frame)) for k in kps]
    offsets = [np.asarray(k.offset, dtype=np.float64) for k in kps]
    corners = sole_corners(robot)
    foot_ids = [int(model.getFrameId(f.frame)) for f in robot.problem.feet]
    for i in range(2):
        frames += [foot_ids[i]] * 4
        offsets += list(corners[i])
    for name in HAND_KEYPOINTS:  # ground points only (after the sole corners)
        box = hand_ground_points(robot, name)
        frames += [int(model.getFrameId(robot.problem.keypoint(name).frame))] * len(box)
        offsets += list(box)
    caps = build_capsules(robot) if self_collision else None
    cap_masks = None
    if caps is not None:
        cap_masks = np.zeros((len(caps.joint_ids), int(model.nv)), dtype=np.bool_)
        for c, joint in enumerate(caps.joint_ids):
            for j in model.supports[int(joint)]:
                jm = model.joints[j]
                if jm.nv > 0:
                    cap_masks[c, jm.idx_v : jm.idx_v + jm.nv] = True
    return RefinePoints(
        frame_ids=np.array(frames, dtype=np.int64),
        offsets=np.array(offsets),
        masks=np.array([_support_mask(model, f) for f in frames]),
        foot_frame_ids=np.array(foot_ids, dtype=np.int64),
        foot_masks=np.array([_support_mask(model, f) for f in foot_ids]),
        sole_centres=np.array([np.asarray(f.sole_offset, dtype=np.float64) for f in robot.problem.feet]),
        num_keypoints=len(kps),
        nv=int(model.nv),
        capsules=caps,
        capsule_masks=cap_masks,
        robot=robot,
    )


def base_rotations(qs: NDArray[np.float64]) -> NDArray[np.float64]:
    """(T, 3, 3) base rotation matrices of (T, nq) configurations (quaternion xyzw at 3:7)."""
    from scipy.spatial.transform import Rotation

    return Rotation.from_quat(qs[:, 3:7]).as_matrix()


def retract(qs: NDArray[np.float64], dx: NDArray[np.float64]) -> NDArray[np.float64]:
    """Apply increments (T, nv) to configurations (T, nq); see the module docstring."""
    from scipy.spatial.transform import Rotation

    return moved_configurations(qs, dx, Rotation.from_rotvec(dx[:, 3:6]) * Rotation.from_quat(qs[:, 3:7]))


def moved_configurations(qs: NDArray[np.float64], dx: NDArray[np.float64], rot: Rotation) -> NDArray[np.float64]:
    """(T, nq) configurations ``qs`` moved by the increments ``dx`` (T, nv): the base position by
    ``dx[:, 0:3]`` (m), the base rotation set to ``rot`` (T rotations), the joints by ``dx[:, 6:]``.

    The quaternion keeps the hemisphere of ``qs``'s, so consecutive frames stay continuous.
    """
    out = qs.copy()
    out[:, 0:3] += dx[:, 0:3]
    quat = rot.as_quat()
    flip = np.sum(quat * qs[:, 3:7], axis=1) < 0.0
    quat[flip] *= -1.0
    out[:, 3:7] = quat
    out[:, 7:] += dx[:, 6:]
    return out


def evaluate_chunked(
    robot: RobotModel,
    pts: RefinePoints,
    qs: NDArray[np.float64],
    chunk: int = 500,
    coll_reach: float = BROAD_PHASE_M,
) -> Kinematics:
    """``evaluate`` without Jacobians, ``chunk`` frames at a time: bounded temporaries on long clips.

    The capsule-pair distances of a whole clip are kept (exact up to ``coll_reach``, m, lower
    bounds beyond); the witness points are not.
    """
    parts = [evaluate(robot, pts, qs[s : s + chunk], coll_reach=coll_reach) for s in range(0, len(qs), chunk)]

    def cat(name: str) -> NDArray[np.float64] | None:
        values = [getattr(p, name) for p in parts]
        return None if values[0] is None else np.concatenate(values)

    def cat_all(name: str) -> NDArray[np.float64]:
        return np.concatenate([getattr(p, name) for p in parts])

    return Kinematics(
        cat_all("points"), cat_all("foot_pos"), cat_all("foot_rot"), cat("com"), coll_dist=cat("coll_dist")
    )


def _joint_masks(robot: RobotModel) -> NDArray[np.bool_]:
    """(njoints, nv) support mask of every pinocchio joint (velocity columns that move it)."""
    model = robot.model
    out = np.zeros((int(model.njoints), int(model.nv)), dtype=np.bool_)
    for joint in range(int(model.njoints)):
        for j in model.supports[joint]:
            jm = model.joints[j]
            if jm.nv > 0:
                out[joint, jm.idx_v : jm.idx_v + jm.nv] = True
    return out


def _rows_times(
    rows: NDArray[np.float64], frames: NDArray[np.int64], jw: NDArray[np.float64]
) -> NDArray[np.float64]:
    """(N, nv) ``rows[n] @ jw[frames[n]]``: rows (N, 6) times the (T, 6, nv) Jacobians of their frames,
    one product per frame (no (N, 6, nv) gather)."""
    out = np.empty((len(frames), jw.shape[-1]))
    if not len(frames):
        return out
    order = np.argsort(frames, kind="stable")
    bounds = np.searchsorted(frames[order], np.arange(jw.shape[0] + 1))
    for t in np.flatnonzero(np.diff(bounds)):
        sel = order[bounds[t] : bounds[t + 1]]
        out[sel] = rows[sel] @ jw[t]
    return out


@dataclass(frozen=True)
class _RobotStatics:
    """What ``evaluate`` reads from a robot's models on every call, computed once per robot.

    Attributes:
        joint_masks: (njoints, nv) ``_joint_masks``.
        pair_joints: (H, 2) parent joints of the two geometries of each collision pair.
        frame_joint: (nframes,) parent joint of each frame.
        frame_rot: (nframes, 3, 3) frame placements in their parent joint's frame (rotation).
        frame_pos: (nframes, 3) the same (translation, m).
    """

    joint_masks: NDArray[np.bool_]
    pair_joints: NDArray[np.int64]
    frame_joint: NDArray[np.int64]
    frame_rot: NDArray[np.float64]
    frame_pos: NDArray[np.float64]


#: ``_RobotStatics`` by robot: (the robot, its statics); the robot is kept so that its id stays its own.
_STATICS: dict[int, tuple[RobotModel, _RobotStatics]] = {}


def _statics(robot: RobotModel) -> _RobotStatics:
    """``_RobotStatics`` of ``robot`` (cached)."""
    hit = _STATICS.get(id(robot))
    if hit is not None and hit[0] is robot:
        return hit[1]
    model, coll = robot.model, robot.collision_model
    geoms = coll.geometryObjects
    pair_joints = np.array(
        [[int(geoms[int(cp.first)].parentJoint), int(geoms[int(cp.second)].parentJoint)]
         for cp in coll.collisionPairs],
        dtype=np.int64,
    ).reshape(-1, 2)
    frames = list(model.frames)
    out = _RobotStatics(
        joint_masks=_joint_masks(robot),
        pair_joints=pair_joints,
        frame_joint=np.array([int(f.parentJoint) for f in frames], dtype=np.int64),
        frame_rot=np.array([np.asarray(f.placement.rotation) for f in frames]).reshape(-1, 3, 3),
        frame_pos=np.array([np.asarray(f.placement.translation) for f in frames]).reshape(-1, 3),
    )
    if len(_STATICS) >= 16:
        _STATICS.pop(next(iter(_STATICS)))
    _STATICS[id(robot)] = (robot, out)
    return out


#: pinocchio ``Data`` that ``evaluate`` reuses, by (robot, thread): (robot, data).
_SCRATCH: dict[tuple[int, int], tuple[RobotModel, PinData]] = {}


def _scratch(robot: RobotModel) -> PinData:
    """pinocchio Data of ``robot`` for this thread, created once: each call of ``evaluate``
    overwrites what it reads (creating one cost a twentieth of a window's evaluation). The
    collision data is not reused: coal starts each distance from the last one's witness guess,
    so that results would depend (by ~1e-17 m) on earlier calls."""
    import threading

    key = (id(robot), threading.get_ident())
    hit = _SCRATCH.get(key)
    if hit is not None and hit[0] is robot:
        return hit[1]
    data = robot.model.createData()
    if len(_SCRATCH) >= 16:
        _SCRATCH.pop(next(iter(_SCRATCH)))
    _SCRATCH[key] = (robot, data)
    return data


#: Per (robot, thread): (robot, a GeometryModel with the robot's collision geometries and only the
#: collision pairs asked for so far, {index in ``robot.collision_model.collisionPairs``: index in it}).
_HULL_MODELS: dict[tuple[int, int], tuple[RobotModel, GeometryModel, dict[int, int]]] = {}


def _hull_model(robot: RobotModel, pairs: list[int]) -> tuple[GeometryModel, list[int]]:
    """A collision model for the hull rows' ``pairs`` (indices into the robot's collision pairs)
    and their indices in it.

    ``evaluate`` creates a fresh ``GeometryData`` per call (its results then do not depend on
    earlier calls); for the robot's full model (883 pairs on TALOS) that is 0.6 ms, a twentieth of
    a window's evaluation, for the ~10 pairs the rows use. This model holds the same geometry
    objects (shared) and only the pairs asked for so far, so its data is built in microseconds; a
    pair's distance is computed exactly as in the full model.
    """
    import threading

    import pinocchio as pin

    key = (id(robot), threading.get_ident())
    hit = _HULL_MODELS.get(key)
    if hit is None or hit[0] is not robot:
        model: GeometryModel = pin.GeometryModel()
        for go in robot.collision_model.geometryObjects:
            model.addGeometryObject(go)
        hit = (robot, model, {})
        if len(_HULL_MODELS) >= 16:
            _HULL_MODELS.pop(next(iter(_HULL_MODELS)))
        _HULL_MODELS[key] = hit
    _, model, index = hit
    for p in pairs:
        if p not in index:
            cp = robot.collision_model.collisionPairs[p]
            model.addCollisionPair(pin.CollisionPair(int(cp.first), int(cp.second)))
            index[p] = len(index)
    return model, [index[p] for p in pairs]


def evaluate(
    robot: RobotModel,
    pts: RefinePoints,
    qs: NDArray[np.float64],
    jacobians: bool = False,
    hull: tuple[NDArray[np.int64], NDArray[np.int64]] | None = None,
    coll_active: NDArray[np.bool_] | None = None,
    coll_reach: float = BROAD_PHASE_M,
    low: tuple[NDArray[np.int64], NDArray[np.int64]] | None = None,
) -> Kinematics:
    """Forward kinematics (and Jacobians with respect to the increments) of (T, nq) configurations.

    ``hull``: (frames, pair indices into ``robot.collision_model.collisionPairs``) whose convex-hull
    signed distances (coal, as the metrics measure them) are computed too, with their Jacobians
    when ``jacobians``. ``coll_active``: (T, M) capsule pairs that may get a row (default all);
    the others get no Jacobian, and those whose bounding estimate is ``TRIGGER_M`` or more apart
    get that lower bound as their distance (they get no row and violate nothing either way).
    Without ``coll_active``, every pair's distance is exact up to ``coll_reach`` (m), a lower
    bound beyond (``capsule_distances``). ``low``: (frames, indices into the metrics'
    ``robot_geometry(robot).shapes``) whose lowest points' heights are computed too (with their
    Jacobians when ``jacobians``).

    Per frame, pinocchio computes the joint placements (and the joint Jacobians and the CoM's);
    the frames, points and capsules are placed from their joints' placements in numpy.
    """
    import pinocchio as pin

    model = robot.model
    data = _scratch(robot)
    st = _statics(robot)
    t_count = qs.shape[0]
    caps = pts.capsules
    # Joints whose placements are read: the points' and feet's frames' parents, the capsules'.
    p_joint = st.frame_joint[pts.frame_ids]
    f_joint = st.frame_joint[pts.foot_frame_ids]
    cj = np.zeros(0, dtype=np.int64) if caps is None else np.asarray(caps.joint_ids, dtype=np.int64)
    low_frames = np.zeros(0, dtype=np.int64) if low is None else np.asarray(low[0], dtype=np.int64)
    low_shapes = np.zeros(0, dtype=np.int64) if low is None else np.asarray(low[1], dtype=np.int64)
    shapes = None
    if len(low_frames):
        from wbr.metrics.geometry import robot_geometry

        shapes = robot_geometry(robot).shapes
    low_joint = np.array([shapes[int(i)].joint for i in low_shapes] if shapes else [], dtype=np.int64)
    joints, inverse = np.unique(np.concatenate([p_joint, f_joint, cj, low_joint]), return_inverse=True)
    p_col = inverse[: len(p_joint)]
    f_col = inverse[len(p_joint) : len(p_joint) + len(f_joint)]
    c_col = inverse[len(p_joint) + len(f_joint) : len(p_joint) + len(f_joint) + len(cj)]
    l_col = inverse[len(p_joint) + len(f_joint) + len(cj) :]
    joint_list = [int(j) for j in joints]
    placements = np.empty((t_count, len(joint_list), 4, 4))
    jw = np.empty((t_count, 6, pts.nv)) if jacobians else None
    jc = np.empty((t_count, 3, pts.nv)) if jacobians else None
    com = np.empty((t_count, 3))
    h_frames = np.zeros(0, dtype=np.int64) if hull is None else np.asarray(hull[0], dtype=np.int64)
    h_pairs = np.zeros(0, dtype=np.int64) if hull is None else np.asarray(hull[1], dtype=np.int64)
    h_dist = np.empty(len(h_frames))
    h_w = np.empty((len(h_frames), 2, 3))
    h_n = np.empty((len(h_frames), 3))
    # Hull rows frame by frame (stable: in row order within a frame): rows h_sort[lo[t]:lo[t + 1]].
    h_sort = np.argsort(h_frames, kind="stable")
    h_lo = np.searchsorted(h_frames[h_sort], np.arange(t_count + 1)).tolist()
    coll_model, h_pair_list = _hull_model(robot, h_pairs[h_sort].tolist())
    gdata = pin.GeometryData(coll_model) if len(h_frames) else None
    o_mi = data.oMi
    # Hull results in the order computed (rows by frame), then put in row order.
    h_out: list[float] = []
    h_p1: list[NDArray[np.float64]] = []
    h_p2: list[NDArray[np.float64]] = []
    h_nn: list[NDArray[np.float64]] = []
    for t in range(t_count):
        if jw is not None and jc is not None:
            pin.computeJointJacobians(model, data, qs[t])
            jw[t] = data.J
            jc[t] = pin.jacobianCenterOfMass(model, data, True)
        else:
            pin.centerOfMass(model, data, qs[t], False)  # runs the forward kinematics too
        com[t] = data.com[0]
        # ``tolist`` first: one call for the whole vector (indexing it costs a call per joint).
        o_list = o_mi.tolist()
        placements[t] = [o_list[j].homogeneous for j in joint_list]
        if h_lo[t] < h_lo[t + 1]:
            pin.updateGeometryPlacements(model, data, coll_model, gdata)
            for p in h_pair_list[h_lo[t] : h_lo[t + 1]]:
                res = pin.computeDistance(coll_model, gdata, p)
                h_out.append(res.min_distance)
                if jacobians:
                    # Copies: the result is the pair's own, overwritten at the pair's next frame.
                    h_p1.append(np.array(res.getNearestPoint1()))
                    h_p2.append(np.array(res.getNearestPoint2()))
                    h_nn.append(np.array(res.normal))
    if h_out:
        h_done = h_sort[h_lo[0] : h_lo[t_count]]
        h_dist[h_done] = h_out
        if jacobians:
            h_w[h_done, 0] = h_p1
            h_w[h_done, 1] = h_p2
            h_n[h_done] = h_nn
    j_rot, j_pos = placements[..., :3, :3], placements[..., :3, 3]
    # Points: their offsets brought into the parent joint's frame, then placed with the joint.
    p_off = np.einsum("pij,pj->pi", st.frame_rot[pts.frame_ids], pts.offsets) + st.frame_pos[pts.frame_ids]
    points = j_pos[:, p_col] + np.einsum("tpij,pj->tpi", j_rot[:, p_col], p_off)
    foot_pos = j_pos[:, f_col] + np.einsum("tpij,pj->tpi", j_rot[:, f_col], st.frame_pos[pts.foot_frame_ids])
    foot_rot = np.matmul(j_rot[:, f_col], st.frame_rot[pts.foot_frame_ids][None])
    # (distances, witness points...) of the capsule pairs: ``capsule_distances``' or ``..._at``'s.
    coll: tuple[Any, ...] | None = None
    if caps is not None:
        c_rot, c_pos = j_rot[:, c_col], j_pos[:, c_col]
        if coll_active is None:
            coll = capsule_distances(caps, c_rot, c_pos, coll_reach)
        else:
            # Only the (frame, pair) entries that may carry a row; +inf elsewhere. The witness
            # points are kept for the entries closer than TRIGGER_M (those that get a Jacobian).
            at, am = np.nonzero(coll_active)
            d_at, c1_at, c2_at = capsule_distances_at(caps, c_rot, c_pos, at, am, reach=TRIGGER_M)
            dense = np.full(coll_active.shape, np.inf)
            dense[at, am] = d_at
            close_at = d_at < TRIGGER_M
            coll = (dense, (at[close_at], am[close_at], c1_at[close_at], c2_at[close_at]))
    hull_dist = h_dist if hull is not None else None
    # Lowest points: each shape's support point straight down, placed with its joint.
    low_x = np.zeros((len(low_frames), 3))
    if shapes is not None:
        for i in np.unique(low_shapes):
            sel = np.flatnonzero(low_shapes == i)
            s = shapes[int(i)]
            rot_j = j_rot[low_frames[sel], l_col[sel]]  # (n, 3, 3)
            support = s.lowest_in_joint(rot_j[:, 2, :])
            low_x[sel] = j_pos[low_frames[sel], l_col[sel]] + np.einsum("nij,nj->ni", rot_j, support)
    low_z = low_x[:, 2].copy() if low is not None else None
    if not jacobians:
        return Kinematics(points, foot_pos, foot_rot, com, coll_dist=None if coll is None else coll[0],
                          hull_dist=hull_dist, low_z=low_z)
    assert jw is not None and jc is not None
    ang = jw[:, 3:]
    base = qs[:, None, 0:3]

    def point_jacobian(x: NDArray[np.float64], masks: NDArray[np.bool_]) -> NDArray[np.float64]:
        # Joint columns: spatial velocity at the world origin, v + ω × x = [I, −[x]×] (v, ω) at x.
        at_x = np.zeros(x.shape + (6,))
        at_x[..., 0:3] = np.eye(3)
        at_x[..., 3:6] = -skew(x)
        jac = np.matmul(at_x, jw[:, None])
        jac *= masks[None, :, None, :]
        jac[..., 0:3] = np.eye(3)
        jac[..., 3:6] = -skew(x - base)
        return jac

    point_jac = point_jacobian(points, pts.masks)
    foot_jac = np.zeros((t_count, 2, 6, pts.nv))
    foot_jac[:, :, :3] = point_jacobian(foot_pos, pts.foot_masks)
    foot_jac[:, :, 3:] = ang[:, None] * pts.foot_masks[None, :, None, :]
    foot_jac[:, :, 3:, 0:3] = 0.0
    foot_jac[:, :, 3:, 3:6] = np.eye(3)
    # pinocchio's base columns are the local free-flyer velocity; ours are world increments.
    jc[..., 0:3] = np.eye(3)
    jc[..., 3:6] = -skew(com - qs[:, 0:3])
    near = jac_near = None
    if coll is not None and caps is not None and pts.capsule_masks is not None:
        if coll_active is None:
            dist, w1, w2 = coll
            tn, mn = np.nonzero(dist < TRIGGER_M)
            x1, x2 = w1[tn, mn], w2[tn, mn]
        else:
            tn, mn, x1, x2 = coll[1]
        near = np.stack([tn, mn], axis=1)
        i, k = caps.pairs[mn, 0], caps.pairs[mn, 1]
        normal = x1 - x2
        normal /= np.maximum(np.linalg.norm(normal, axis=-1, keepdims=True), 1e-12)
        # d distance = n · (v(x1) − v(x2)), v(x) = lin + ang × x per joint column, so
        # n · v(x) = n · lin + (x × n) · ang. The base columns cancel (both points move with the
        # base, and (x1 − x2) × n = 0).
        jac_near = _rows_times(np.concatenate([normal, np.cross(x1, normal)], axis=1), tn, jw)
        jac_near *= pts.capsule_masks[i]
        jac_near -= (_rows_times(np.concatenate([normal, np.cross(x2, normal)], axis=1), tn, jw)
                     * pts.capsule_masks[k])
        jac_near[:, 0:6] = 0.0
    hull_jac = None
    if hull is not None:
        masks = st.joint_masks
        hull_jac = np.zeros((len(h_frames), pts.nv))
        if len(h_frames):
            tf = h_frames
            h_joint = st.pair_joints[h_pairs]

            # coal's normal points from the first shape to the second: d grows as they part along
            # it, d distance = n · (v(x2) − v(x1)); per joint column n · v(x) = n · lin + (x × n) · ang
            # (times the body's support mask); the base translation cancels, and a base rotation
            # δφ moves x by δφ × (x − p): n · (δφ × (x2 − x1)) = δφ · ((x2 − x1) × n).
            x1, x2 = h_w[:, 0], h_w[:, 1]
            hull_jac = _rows_times(np.concatenate([h_n, np.cross(x2, h_n)], axis=1), tf, jw)
            hull_jac *= masks[h_joint[:, 1]]
            hull_jac -= (_rows_times(np.concatenate([h_n, np.cross(x1, h_n)], axis=1), tf, jw)
                         * masks[h_joint[:, 0]])
            hull_jac[:, 0:3] = 0.0
            hull_jac[:, 3:6] = np.cross(x2 - x1, h_n)
    low_jac = None
    if low is not None:
        # d z = e_z · v(x): per joint column e_z · lin + (x × e_z) · ang, (x × e_z) = (x_y, −x_x, 0),
        # times the body's support mask; the base: δp_z, and δφ × (x − p), whose z is
        # (x − p)_y δφ_x − (x − p)_x δφ_y.
        rows6 = np.zeros((len(low_frames), 6))
        rows6[:, 2] = 1.0
        rows6[:, 3], rows6[:, 4] = low_x[:, 1], -low_x[:, 0]
        low_jac = _rows_times(rows6, low_frames, jw) * st.joint_masks[low_joint]
        rel = low_x - qs[low_frames, 0:3]
        low_jac[:, 0:6] = 0.0
        low_jac[:, 2] = 1.0
        low_jac[:, 3], low_jac[:, 4] = rel[:, 1], -rel[:, 0]
    return Kinematics(
        points, foot_pos, foot_rot, com, point_jac, foot_jac, jc,
        coll_dist=None if coll is None else coll[0], coll_near=near, coll_jac=jac_near,
        hull_dist=hull_dist, hull_jac=hull_jac, low_z=low_z, low_jac=low_jac,
    )


def foot_heights(robot: RobotModel, qs: NDArray[np.float64]) -> NDArray[np.float64]:
    """(T, 2) height of the lowest collision point of the left and right foot (m).

    The metrics' definition (``wbr.metrics``: the support point of each collision shape on the
    foot's joint, straight down), so that "touching" means here what it means to ``wbr eval``.
    """
    import pinocchio as pin

    from wbr.metrics.geometry import robot_geometry

    geom = robot_geometry(robot)
    model = robot.model
    data = model.createData()
    joints = sorted({geom.shapes[i].joint for members in geom.feet for i in members})
    rot = np.empty((len(qs), len(joints), 3, 3))
    pos = np.empty((len(qs), len(joints), 3))
    for t in range(len(qs)):
        pin.forwardKinematics(model, data, qs[t])
        for c, j in enumerate(joints):
            m = data.oMi[j]
            rot[t, c] = m.rotation
            pos[t, c] = m.translation
    out = np.full((len(qs), 2), np.inf)
    for f, members in enumerate(geom.feet):
        for i in members:
            s = geom.shapes[i]
            c = joints.index(s.joint)
            row = rot[:, c, 2, :]  # world z in the joint frame
            p_joint = s.lowest_in_joint(row)
            out[:, f] = np.minimum(out[:, f], np.einsum("tj,tj->t", row, p_joint) + pos[:, c, 2])
    return out
