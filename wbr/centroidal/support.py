"""The support a solved trajectory has: which bodies touch, their footprint, the momentum it makes.

The centroidal plan is made on what the robot does, not on the contacts planned from the human:
a landing foot that reaches the ground a frame late must not carry the CoM on that frame. The
rule is the dynamics check's (``wbr.metrics.dynamics``): a body touches when its lowest collision
point is low enough, and pushes on its support points at that height; here "low enough" is
``support_height_m``, a little under the check's 1 cm, so that a body the plan leans on still
touches after the refinement moves it by a millimetre or two.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np
from numpy.typing import NDArray

from wbr.geometry.polygon import convex_hull_ccw
from wbr.metrics.dynamics import (
    angular_momentum_rate,
    body_points,
    centroidal_velocities,
    contact_points,
    touching_bodies,
)
from wbr.metrics.geometry import lowest_points, robot_geometry
from wbr.metrics.kinematics import compute_kinematics
from wbr.robot.model import RobotModel
from wbr.types import RobotTrajectory

#: A body the plan leans on has its lowest point at most this high (m): 2 mm under the check's
#: touch height (a margin for the refinement's small moves).
SUPPORT_HEIGHT_M = 0.008


@dataclass(frozen=True)
class Support:
    """What a trajectory's contacts can carry, frame by frame.

    Attributes:
        com: (T, 3) centre of mass (m).
        touching: (T,) bool, some body touches the ground.
        polygons: per frame, the (N, 2) counter-clockwise convex hull of the touching bodies'
            support points, or None (nothing touches, or the points span no area).
        ground: (T,) lowest touching point's height (m; 0 where nothing touches).
        ldot: (T, 3) rate of the angular momentum about the CoM, central differences (N m; zero
            on the first and last two frames).
        mass: total mass (kg).
    """

    com: NDArray[np.float64]
    touching: NDArray[np.bool_]
    polygons: tuple[NDArray[np.float64] | None, ...]
    ground: NDArray[np.float64]
    ldot: NDArray[np.float64]
    mass: float

    def frames(self, index: NDArray[np.int64]) -> Support:
        """The same support on the frames ``index`` (a sub-sampled clip)."""
        return Support(self.com[index], self.touching[index], tuple(self.polygons[int(t)] for t in index),
                       self.ground[index], self.ldot[index], self.mass)


def _extreme_points(xy: NDArray[np.float64]) -> NDArray[np.float64]:
    """The vertices of the convex hull of (N, 2) points (Qhull), or the points themselves when
    they span no area: the same hull, from the few points ``convex_hull_ccw`` then orders (a G1
    foot has 1,235 hull vertices, and that chain is Python)."""
    from scipy.spatial import ConvexHull, QhullError

    if len(xy) <= 8:
        return xy
    try:
        return xy[ConvexHull(xy).vertices]
    except QhullError:  # collinear or coincident points
        return xy


def trajectory_support(robot: RobotModel, traj: RobotTrajectory, height_m: float = SUPPORT_HEIGHT_M) -> Support:
    """The ``Support`` of ``traj`` on ``robot`` (bodies touching at most ``height_m`` high)."""
    import pinocchio as pin

    geom = robot_geometry(robot)
    kin = compute_kinematics(robot, traj)
    low = lowest_points(geom, kin)
    bodies = body_points(geom)
    n = kin.num_frames
    touch, heights = touching_bodies(bodies, low, np.arange(n), height_m)
    polygons: list[NDArray[np.float64] | None] = []
    ground = np.zeros(n)
    for t in range(n):
        pts, _ = contact_points(bodies, kin, low, t, touch[t], heights[t])
        if not len(pts):
            polygons.append(None)
            continue
        ground[t] = float(pts[:, 2].min())
        hull = convex_hull_ccw(_extreme_points(pts[:, :2]))
        polygons.append(hull if len(hull) >= 3 else None)
    _, ang = centroidal_velocities(robot, kin.qs, kin.fps)
    ldot = angular_momentum_rate(ang, kin.fps)
    return Support(np.asarray(kin.com, dtype=float), np.asarray(touch.any(axis=1), dtype=bool), tuple(polygons), ground, ldot,
                   float(pin.computeTotalMass(robot.model)))
