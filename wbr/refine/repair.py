"""Check a refined clip with the metrics' own geometry and find what to re-solve.

The refinement's self-collision rows use capsules fitted around the links, and its balance rows a
linearisation; the metrics (``wbr.metrics``) judge the convex hulls and the true centre of mass.
After each pass, ``hull_repairs`` finds the frames where the refined trajectory penetrates the
hulls more deeply than the per-frame solution did (and more than ``repair_depth_m``), and
``balance_repairs`` the frames where the CoM left the support polygon that the per-frame solution
kept it in; ``wbr.refine.refine`` then re-solves the windows of those frames with hull-distance
rows on the offending pairs (``WindowProblem.hull_*``) and tighter support edges.
"""

from __future__ import annotations

import logging
from collections.abc import Iterable
from dataclasses import dataclass
from typing import Any, Self

import numpy as np
from numpy.typing import NDArray

from wbr.geometry.polygon import COUNTERCLOCKWISE_CORNERS, point_in_hull, sole_rectangle
from wbr.robot.model import RobotModel
from wbr.robot.typing import PinModel

log = logging.getLogger(__name__)

#: Frames whose placements the clip-level checks hold at once (``_pair_distances``, ``shape_heights``).
CHUNK = 500


@dataclass(frozen=True)
class ClipRows:
    """Rows over a whole clip: one (frame, index, bound) triple each (``HullRows``, ``GroundRows``).

    Attributes:
        frames: (R,) clip frame of each row.
        index: (R,) what the row holds (a collision pair, a shape: see the subclass).
        bound: (R,) the row's bound (m).
    """

    frames: NDArray[np.int64]
    index: NDArray[np.int64]
    bound: NDArray[np.float64]

    @classmethod
    def empty(cls) -> Self:
        """No rows."""
        return cls(np.zeros(0, dtype=np.int64), np.zeros(0, dtype=np.int64), np.zeros(0))

    def merged(self, other: Self) -> Self:
        """Both sets of rows sorted by (frame, index); a (frame, index) in both keeps ``other``'s bound."""
        keys = {(int(f), int(i)): float(v) for f, i, v in zip(self.frames, self.index, self.bound)}
        for f, i, v in zip(other.frames, other.index, other.bound):
            keys[(int(f), int(i))] = float(v)
        items = sorted(keys.items())
        return type(self)(
            np.array([k[0] for k, _ in items], dtype=np.int64),
            np.array([k[1] for k, _ in items], dtype=np.int64),
            np.array([v for _, v in items], dtype=float),
        )

    def window(
        self, start: int, end: int
    ) -> tuple[NDArray[np.int64], NDArray[np.int64], NDArray[np.float64]]:
        """(frames, index, bound) of the rows of frames ``[start, end)``, frames relative to ``start``."""
        sel = (self.frames >= start) & (self.frames < end)
        return self.frames[sel] - start, self.index[sel], self.bound[sel]


@dataclass(frozen=True)
class HullRows(ClipRows):
    """Hull-distance rows: ``index`` into ``robot.collision_model.collisionPairs``, ``bound`` the
    least signed distance allowed between the pair's hulls (m)."""


@dataclass(frozen=True)
class GroundRows(ClipRows):
    """Ground rows: ``index`` into ``wbr.metrics.geometry.robot_geometry(robot).shapes``, ``bound``
    the least height allowed for the shape's lowest point (m)."""


def _joint_placements(model: PinModel, data: Any, qs: NDArray[np.float64], joints: list[int]) -> NDArray[np.float64]:
    """(F, J, 4, 4) world placements of the joints ``joints`` of ``model`` at each configuration
    of ``qs`` (F, nq); ``data``: a data of ``model`` (overwritten)."""
    import pinocchio as pin

    placements = np.empty((len(qs), len(joints), 4, 4))
    for n, q in enumerate(qs):
        pin.forwardKinematics(model, data, q)
        o_list = data.oMi.tolist()  # one call (indexing data.oMi costs one per joint)
        placements[n] = [o_list[j].homogeneous for j in joints]
    return placements


def shape_heights(
    robot: RobotModel, qs: NDArray[np.float64], below: float | None = None
) -> NDArray[np.float64]:
    """(T, S) height of the lowest point of every collision shape (m), as the metrics measure it
    (``wbr.metrics.geometry.lowest_points``: each shape's support point straight down).

    ``below``: only heights that may be below this are exact; a shape whose bounding sphere is
    higher gets the sphere's lowest height (a lower bound, at least ``below``).
    """
    from wbr.metrics.geometry import robot_geometry

    geom = robot_geometry(robot)
    if len(qs) > CHUNK:
        parts = [shape_heights(robot, qs[c : c + CHUNK], below) for c in range(0, len(qs), CHUNK)]
        return np.concatenate(parts)
    joints = sorted({s.joint for s in geom.shapes})
    col = {j: c for c, j in enumerate(joints)}
    model = robot.model
    placements = _joint_placements(model, model.createData(), qs, joints)
    which = np.array([col[s.joint] for s in geom.shapes], dtype=np.int64)
    rot_z = placements[:, which, 2, :3]  # (T, S, 3): world z row of each shape's joint rotation
    centre_z = np.einsum("tsj,sj->ts", rot_z, np.stack([s.sphere_center for s in geom.shapes]))
    z = centre_z + placements[:, which, 2, 3] - np.array([s.sphere_radius for s in geom.shapes])
    for i, s in enumerate(geom.shapes):
        rows = np.arange(len(qs)) if below is None else np.flatnonzero(z[:, i] < below)
        if not len(rows):
            continue
        p_joint = s.lowest_in_joint(rot_z[rows, i])
        z[rows, i] = np.einsum("tj,tj->t", rot_z[rows, i], p_joint) + placements[rows, which[i], 2, 3]
    return z


def ground_repairs(
    robot: RobotModel,
    q_ref: NDArray[np.float64],
    qs: NDArray[np.float64],
    depth_m: float,
    margin_m: float = 0.0,
    spread: int = 2,
    frames: NDArray[np.int64] | None = None,
    worse_m: float = 5e-4,
) -> tuple[GroundRows, NDArray[np.int64]]:
    """Ground rows for the shapes ``qs`` puts deeper than ``depth_m`` under the ground and lower
    than ``q_ref`` does (by more than ``worse_m``); ``frames``: only these are checked (default all).

    Each offending (frame, shape) gets a row on its frame and the ``spread`` frames either side:
    the shape's lowest point at least ``margin_m`` high, or no lower than in ``q_ref`` where that
    was lower.

    Returns:
        (rows, offending frames).
    """
    t_count = len(qs)
    sel = np.arange(t_count) if frames is None else np.asarray(frames, dtype=np.int64)
    z_now = shape_heights(robot, qs[sel], below=-depth_m)
    fn, sn = np.nonzero(z_now < -depth_m)
    if not len(fn):
        return GroundRows.empty(), np.zeros(0, dtype=np.int64)
    deep_frames = np.unique(sel[fn])
    z_ref_deep = shape_heights(robot, q_ref[deep_frames])
    ref_at = z_ref_deep[np.searchsorted(deep_frames, sel[fn]), sn]
    worse = z_now[fn, sn] < ref_at - worse_m
    fn, sn = fn[worse], sn[worse]
    if not len(fn):
        return GroundRows.empty(), np.zeros(0, dtype=np.int64)
    bad = np.unique(sel[fn]).astype(np.int64)
    kf, ks, z_ref = _spread_rows(robot, q_ref, zip(sel[fn].tolist(), sn.tolist()), spread)
    log.info("refine: %d frames put a body deeper under the ground than the per-frame solution; re-solving",
             len(bad))
    return GroundRows(kf, ks, np.minimum(margin_m, z_ref)), bad


def _spread_keys(hits: Iterable[tuple[int, int]], spread: int, t_count: int) -> list[tuple[int, int]]:
    """Each (frame, index) of ``hits`` and the ``spread`` frames either side of it (within the
    clip's ``t_count`` frames), sorted, without repeats."""
    return sorted({(f, int(i)) for t, i in hits
                   for f in range(max(0, int(t) - spread), min(t_count, int(t) + spread + 1))})


def _key_arrays(keys: list[tuple[int, int]]) -> tuple[NDArray[np.int64], NDArray[np.int64]]:
    """(frames, index) int64 arrays of (frame, index) keys."""
    return np.array([k[0] for k in keys], dtype=np.int64), np.array([k[1] for k in keys], dtype=np.int64)


def _spread_rows(
    robot: RobotModel, q_ref: NDArray[np.float64], hits: Iterable[tuple[int, int]], spread: int
) -> tuple[NDArray[np.int64], NDArray[np.int64], NDArray[np.float64]]:
    """Each (frame, shape) of ``hits`` and the ``spread`` frames either side of it: (frames, shapes,
    the shape's lowest-point height in ``q_ref`` there), sorted, without repeats."""
    kf, ks = _key_arrays(_spread_keys(hits, spread, len(q_ref)))
    spread_frames = np.unique(kf)
    z_ref = shape_heights(robot, q_ref[spread_frames])[np.searchsorted(spread_frames, kf), ks]
    return kf, ks, z_ref


def touch_repairs(
    robot: RobotModel,
    q_ref: NDArray[np.float64],
    qs: NDArray[np.float64],
    touch_m: float,
    spread: int = 2,
    frames: NDArray[np.int64] | None = None,
) -> tuple[GroundRows, NDArray[np.int64]]:
    """Ground rows for the feet that ``qs`` brings down to touching (lowest point below
    ``touch_m``, the metrics' rule) on frames where ``q_ref`` keeps them clear.

    A swing foot that touches while it moves counts as slipping. The refinement's swing rows hold
    the sole corners, and a pitched foot's hull reaches lower than its corners (the toe or heel
    of the hull is below the sole rectangle). Each offending (frame, foot) gets rows on the foot's shapes
    at its frame and the ``spread`` frames either side: each shape's lowest point at least 1 mm
    above ``touch_m``, or no lower than in ``q_ref`` where that was lower.

    Returns:
        (rows, offending frames).
    """
    from wbr.metrics.geometry import robot_geometry
    from wbr.refine.kinematics import foot_heights

    t_count = len(qs)
    sel = np.arange(t_count) if frames is None else np.asarray(frames, dtype=np.int64)
    if not len(sel):
        return GroundRows.empty(), np.zeros(0, dtype=np.int64)
    now = foot_heights(robot, qs[sel])
    ref = foot_heights(robot, q_ref[sel])
    fn, feet = np.nonzero((now < touch_m) & (ref >= touch_m))
    if not len(fn):
        return GroundRows.empty(), np.zeros(0, dtype=np.int64)
    geom = robot_geometry(robot)
    bad = np.unique(sel[fn]).astype(np.int64)
    hits = [(int(t), shape) for t, foot in zip(sel[fn], feet) for shape in geom.feet[int(foot)]]
    kf, ks, z_ref = _spread_rows(robot, q_ref, hits, spread)
    log.info("refine: %d frames bring a swing foot down to touching; re-solving", len(bad))
    return GroundRows(kf, ks, np.minimum(touch_m + 1e-3, z_ref)), bad


def _pair_distances(
    robot: RobotModel,
    qs: NDArray[np.float64],
    frames: NDArray[np.int64],
    pairs: NDArray[np.int64] | None,
    skip: NDArray[np.bool_] | None = None,
) -> dict[tuple[int, int], float]:
    """Signed hull distances {(frame, collision pair): m} of the metrics' checked pairs at ``frames``.

    ``pairs`` None: every checked pair whose bounding spheres overlap (the metrics' broad phase);
    else exactly those collision pairs. ``skip``: (T, len(geom.pairs)) (frame, checked pair) not
    wanted (with ``pairs`` None only).
    """
    import pinocchio as pin

    from wbr.metrics.geometry import robot_geometry

    geom = robot_geometry(robot)
    model, coll = robot.model, robot.collision_model
    data = model.createData()
    gdata = pin.GeometryData(coll)
    frames = np.asarray(frames, dtype=np.int64)
    out: dict[tuple[int, int], float] = {}
    if pairs is None:
        # The broad phase of CHUNK frames at once (bounded temporaries on long clips), then the
        # distances of the frames with candidates.
        joints = np.array([s.joint for s in geom.shapes])
        unique, which = np.unique(joints, return_inverse=True)
        joint_list = [int(j) for j in unique]
        sphere = np.stack([s.sphere_center for s in geom.shapes])
        local = np.concatenate([sphere, np.ones((len(joints), 1))], axis=1)
        radii = np.array([s.sphere_radius for s in geom.shapes])
        a, b = geom.pairs[:, 0], geom.pairs[:, 1]
        todo_of: list[list[int]] = []
        for c0 in range(0, len(frames), CHUNK):
            chunk = frames[c0 : c0 + CHUNK]
            placements = _joint_placements(model, data, qs[chunk], joint_list)
            centres = np.einsum("fgij,gj->fgi", placements[:, which, :3], local)  # (F, G, 3)
            # np.linalg.norm's own arithmetic (sqrt of the squares summed in order) on np.take's
            # contiguous gathers: 3x faster than norm(centres[:, a] - centres[:, b]), same values.
            diff = np.take(centres, a, axis=1) - np.take(centres, b, axis=1)
            dx, dy, dz = diff[..., 0], diff[..., 1], diff[..., 2]
            gap = np.sqrt(dx * dx + dy * dy + dz * dz) - (radii[a] + radii[b])
            wanted = gap < 0.0
            if skip is not None:
                wanted &= ~skip[chunk]
            todo_of += [geom.pair_index[w].tolist() for w in wanted]
    else:
        todo_of = [[int(p) for p in pairs]] * len(frames)
    for t, todo in zip(frames.tolist(), todo_of):
        if not todo:
            continue
        pin.forwardKinematics(model, data, qs[t])
        pin.updateGeometryPlacements(model, data, coll, gdata)
        for p in todo:
            out[(t, p)] = pin.computeDistance(coll, gdata, p).min_distance
    return out


def hull_repairs(
    robot: RobotModel,
    q_ref: NDArray[np.float64],
    qs: NDArray[np.float64],
    depth_m: float,
    spread: int = 2,
    clearance_m: float = 5e-4,
    frames: NDArray[np.int64] | None = None,
) -> tuple[HullRows, NDArray[np.int64]]:
    """Hull rows for the pairs ``qs`` penetrates deeper than ``depth_m`` and than ``q_ref`` does.

    ``frames``: only these frames are checked (default: all).

    Each offending (frame, pair) gets a row on its frame and the ``spread`` frames either side:
    at least ``clearance_m`` apart, or no closer than in ``q_ref`` where that was closer.

    Returns:
        (rows, offending frames).
    """
    t_count = len(qs)
    now = _pair_distances(robot, qs, np.arange(t_count) if frames is None else np.asarray(frames), None)
    deep = [(t, p) for (t, p), d in now.items() if d < -depth_m]
    if not deep:
        return HullRows.empty(), np.zeros(0, dtype=np.int64)
    ref = _pair_distances(
        robot, q_ref, np.array(sorted({t for t, _ in deep})), np.array(sorted({p for _, p in deep}))
    )
    bad = [(t, p) for t, p in deep if now[(t, p)] < ref[(t, p)] - 5e-4]
    if not bad:
        return HullRows.empty(), np.zeros(0, dtype=np.int64)
    keys = _spread_keys(bad, spread, t_count)
    frames = np.array(sorted({s for s, _ in keys}))
    pair_ids = np.array(sorted({p for _, p in keys}))
    ref_all = _pair_distances(robot, q_ref, frames, pair_ids)
    d_min = np.array([min(ref_all[k], clearance_m) for k in keys])
    log.info("refine: %d frames penetrate the collision hulls more than the per-frame solution; re-solving",
             len({t for t, _ in bad}))
    rows = HullRows(*_key_arrays(keys), d_min)
    return rows, np.array(sorted({t for t, _ in bad}), dtype=np.int64)


def hull_rows_near(
    robot: RobotModel,
    q_ref: NDArray[np.float64],
    reach_m: float,
    covered: dict[tuple[str, str], NDArray[np.bool_]] | None = None,
    clearance_m: float = 5e-4,
) -> HullRows:
    """Hull rows, before any refinement, on the pairs the per-frame solution has near each other.

    Every (frame, checked pair) whose hulls are closer than ``reach_m`` in ``q_ref`` (only pairs
    whose bounding spheres overlap are measured) gets a row: at least ``clearance_m`` apart, or
    no closer than in ``q_ref`` where that was closer (as ``hull_repairs``). ``covered``: link-name
    pairs (both orders) -> (T,) frames where a capsule row already keeps them apart (capsules
    contain the hulls); those (frame, pair) get no hull row.

    The capsules of some links are much fatter than their hulls (a hand's capsule may overlap the
    pelvis's while the hulls are apart), so the capsule rows leave those pairs free, and smoothing
    could push one hull into the other, deeper than the repair pass can pull it back out.
    """
    from wbr.metrics.geometry import robot_geometry

    geom = robot_geometry(robot)
    coll = robot.collision_model
    skip = None
    if covered:
        # Covered (frame, pair) are not measured at all.
        skip = np.zeros((len(q_ref), len(geom.pair_index)), dtype=bool)
        for c, p in enumerate(geom.pair_index):
            cp = coll.collisionPairs[int(p)]
            rows = covered.get((geom.shapes[int(cp.first)].link, geom.shapes[int(cp.second)].link))
            if rows is not None:
                skip[:, c] = rows
    dist = _pair_distances(robot, q_ref, np.arange(len(q_ref)), None, skip)
    keys: list[tuple[int, int]] = []
    d_min: list[float] = []
    for (t, p), d in sorted(dist.items()):
        if d >= reach_m:
            continue
        keys.append((t, p))
        d_min.append(min(d, clearance_m))
    if not keys:
        return HullRows.empty()
    return HullRows(*_key_arrays(keys), np.array(d_min))


def hull_depths(robot: RobotModel, qs: NDArray[np.float64]) -> NDArray[np.float64]:
    """(T,) deepest hull penetration of each frame (m, 0 when none), as the metrics measure it."""
    depth = np.zeros(len(qs))
    for (t, _), d in _pair_distances(robot, qs, np.arange(len(qs)), None).items():
        depth[t] = max(depth[t], -d)
    return depth


def support_corners(
    robot: RobotModel, foot_pos: NDArray[np.float64], foot_rot: NDArray[np.float64]
) -> NDArray[np.float64]:
    """(T, 2, 4, 2) ground projections of the problem file's sole rectangles at the given foot poses."""
    out = np.empty(foot_pos.shape[:2] + (4, 2))
    for f, foot in enumerate(robot.problem.feet):
        rectangle = sole_rectangle(foot.half_length, foot.half_width, order=COUNTERCLOCKWISE_CORNERS)
        for c, offset in enumerate(rectangle):
            corner = np.asarray(foot.sole_offset, dtype=np.float64) + offset
            out[:, f, c] = (foot_pos[:, f] + foot_rot[:, f] @ corner)[:, :2]
    return out


def com_outside(
    robot: RobotModel,
    com: NDArray[np.float64],
    foot_pos: NDArray[np.float64],
    foot_rot: NDArray[np.float64],
    contact: NDArray[np.bool_],
) -> NDArray[np.bool_]:
    """(T,) the metrics' balance test: a foot in contact and the CoM outside the support polygon."""
    corners = support_corners(robot, foot_pos, foot_rot)
    out = np.zeros(len(com), dtype=bool)
    for feet in ((True, False), (False, True), (True, True)):
        frames = np.flatnonzero(np.all(contact == np.array(feet), axis=1))
        if not len(frames):
            continue
        points = corners[frames][:, np.array(feet)].reshape(len(frames), -1, 2)
        margin = _support_margin(points, com[frames, :2])
        out[frames] = margin < 0.0
        # Within 10 µm of an edge (or a degenerate polygon): the metrics' own test decides.
        for n in np.flatnonzero(~(np.abs(margin) > MARGIN_SURE_M)):
            t = int(frames[n])
            out[t] = not point_in_hull(com[t, :2], corners[t, contact[t]].reshape(-1, 2))
    return out


#: ``com_outside`` decides by ``_support_margin`` beyond this distance from the polygon's edges (m).
MARGIN_SURE_M = 1e-5


def _support_margin(points: NDArray[np.float64], c: NDArray[np.float64]) -> NDArray[np.float64]:
    """(F,) signed distance (m, positive inside) of ``c`` (F, 2) to the convex hulls of ``points``
    (F, n, 2), by their edge lines; NaN where it is not sure (an edge under 1 mm).

    Every line through two of the points with all of them on its left (to 1e-12 m) is an edge
    line of the hull or lies along one (within 1e-12 m), and every edge of the hull is such a
    line: ``c`` is inside (outside) the hull by at least the margin when it is positive (negative)
    and larger than the rounding of these tests. Near zero the caller uses the metrics' test.
    """
    d = points[:, None, :, :] - points[:, :, None, :]  # (F, a, b, 2): b - a
    length = np.hypot(d[..., 0], d[..., 1])
    rel = points[:, None, None, :, :] - points[:, :, None, None, :]  # (F, a, 1, k, 2): k - a
    cross = d[..., None, 0] * rel[..., 1] - d[..., None, 1] * rel[..., 0]  # (F, a, b, k)
    ok = length > 1e-12
    safe = np.where(ok, length, 1.0)
    support = ok & np.all(cross / safe[..., None] >= -1e-12, axis=-1)
    rc = c[:, None, :] - points  # (F, a, 2)
    side = (d[..., 0] * rc[:, :, None, 1] - d[..., 1] * rc[:, :, None, 0]) / safe
    margin = np.min(np.where(support, side, np.inf), axis=(1, 2))
    short = np.any(support & (length < 1e-3), axis=(1, 2))
    return np.where(np.isfinite(margin) & ~short, margin, np.nan)
