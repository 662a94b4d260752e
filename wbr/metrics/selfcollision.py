"""Self-collision depth per frame: coal signed distances on the convex hulls, with a sphere broad phase.

Only pairs whose bounding spheres overlap on a frame can penetrate (a shape inside a sphere cannot
penetrate deeper than its sphere), so coal's GJK/EPA runs only on those (frame, pair) candidates.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np
from numpy.typing import NDArray

from wbr.metrics.geometry import RobotGeometry
from wbr.metrics.kinematics import TrajectoryKinematics
from wbr.robot.model import RobotModel


@dataclass(frozen=True)
class SelfCollision:
    """Worst self-penetration of each frame.

    Attributes:
        depth: (T,) deepest penetration among the checked pairs (metres, 0 when none penetrate).
        worst_pair: (T, 2) geometry indices of the deepest pair, (-1, -1) when none penetrate.
        checked: number of (frame, pair) candidates handed to coal after the broad phase.
    """

    depth: NDArray[np.float64]
    worst_pair: NDArray[np.int64]
    checked: int


def self_collision_depths(robot: RobotModel, geom: RobotGeometry, kin: TrajectoryKinematics) -> SelfCollision:
    """Deepest penetration between the collision model's pairs on every frame."""
    import pinocchio as pin

    t = kin.num_frames
    depth = np.zeros(t)
    worst = np.full((t, 2), -1, dtype=np.int64)
    if geom.pairs.shape[0] == 0:
        return SelfCollision(depth, worst, 0)
    joints = np.array([s.joint for s in geom.shapes])
    local = np.stack([s.sphere_center for s in geom.shapes])  # (G, 3) in joint frames
    radii = np.array([s.sphere_radius for s in geom.shapes])
    centres = np.einsum("tgij,gj->tgi", kin.joint_rot[:, joints], local) + kin.joint_pos[:, joints]
    a, b = geom.pairs[:, 0], geom.pairs[:, 1]
    gap = np.linalg.norm(centres[:, a] - centres[:, b], axis=-1) - (radii[a] + radii[b])  # (T, P)
    candidates = gap < 0.0
    model, coll = robot.model, robot.collision_model
    data = model.createData()
    gdata = pin.GeometryData(coll)
    checked = 0
    for k in np.flatnonzero(candidates.any(axis=1)):
        pin.forwardKinematics(model, data, kin.qs[k])
        pin.updateGeometryPlacements(model, data, coll, gdata)
        for p in np.flatnonzero(candidates[k]):
            res = pin.computeDistance(coll, gdata, int(geom.pair_index[p]))
            checked += 1
            if -res.min_distance > depth[k]:
                depth[k] = -res.min_distance
                worst[k] = geom.pairs[p]
    return SelfCollision(depth, worst, checked)
