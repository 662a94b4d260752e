"""The support a solved trajectory has: which bodies touch, their footprint, the momentum it makes.

The centroidal plan is made on what the robot does, not on the contacts planned from the human:
a landing foot that reaches the ground a frame late must not carry the CoM on that frame. The
rule is the dynamics check's (``wbr.metrics.dynamics``): a body touches when its lowest collision
point is low enough, and pushes on its support points at that height; here "low enough" is
``support_height_m``, a little under the check's 1 cm, so that a body the plan leans on still
touches after the refinement moves it by a millimetre or two.

A foot's footprint can be larger than the region its ankle can push the centre of pressure to: a
vertical load F at a point p of the sole needs the torque ((p − o_j) × F e_z)·a_j at each ankle
joint j (origin o_j, world axis a_j), the foot's own weight and inertia aside (a few hundredths of
the limit). With ``torque_load`` = F > 0 the support keeps only the foot's points where that torque
is within the joint's URDF effort limit for the foot's joint and its parent (the ankle roll and
pitch of G1 and TALOS), so that the plan never asks the ankles for more than they have at that
load; a foot none of whose points qualify keeps them all (no centre of pressure on it would do).
"""

from __future__ import annotations

from dataclasses import dataclass
from typing import Any

import numpy as np
from numpy.typing import NDArray

from wbr.geometry.polygon import convex_hull_ccw
from wbr.metrics.dynamics import (
    DEFAULT_DYNAMICS,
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

#: g (m/s²), as in the dynamics check.
GRAVITY_M_S2 = DEFAULT_DYNAMICS.gravity_m_s2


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


def _ankle_joints(robot: RobotModel, joints: tuple[int, ...]) -> dict[int, tuple[int, ...]]:
    """Body index -> the joints whose torque bounds its footprint: for each body carrying a foot
    frame of the problem file, its joint and that joint's parent, those with an effort limit > 0."""
    model: Any = robot.model
    effort = np.asarray(model.effortLimit, dtype=np.float64)
    out: dict[int, tuple[int, ...]] = {}
    for foot in robot.problem.feet:
        j = int(model.frames[model.getFrameId(foot.frame)].parentJoint)
        if j not in joints:
            continue
        chain = [j, int(model.parents[j])]
        out[joints.index(j)] = tuple(
            k for k in chain if k > 1 and model.joints[k].nv == 1 and effort[model.joints[k].idx_v] > 0.0)
    return out


def torque_feasible(
    robot: RobotModel, q: NDArray[np.float64], points: NDArray[np.float64], joints: tuple[int, ...], load_n: float
) -> NDArray[np.bool_]:
    """(k,) which of a foot's support points a vertical load ``load_n`` (N) can push on with every
    joint of ``joints`` (pinocchio joint indices) within its effort limit (module docstring).

    Args:
        robot: the robot.
        q: (nq,) configuration.
        points: (k, 3) the foot's support points (m, world).
        joints: the ankle joints (``_ankle_joints``).
        load_n: vertical force (N).
    """
    import pinocchio as pin

    model: Any = robot.model
    data = model.createData()
    pin.computeJointJacobians(model, data, q)
    keep = np.ones(len(points), dtype=bool)
    for j in joints:
        idx = model.joints[j].idx_v
        axis = np.asarray(data.J[3:, idx], dtype=np.float64)  # world axis of the joint
        origin = np.asarray(data.oMi[j].translation, dtype=np.float64)
        arm = points - origin
        # ((p − o) × F e_z)·a = F (arm_y a_x − arm_x a_y)
        torque = load_n * (arm[:, 1] * axis[0] - arm[:, 0] * axis[1])
        keep &= np.abs(torque) <= float(model.effortLimit[idx])
    return keep


def trajectory_support(
    robot: RobotModel, traj: RobotTrajectory, height_m: float = SUPPORT_HEIGHT_M, torque_load_g: float = 0.0
) -> Support:
    """The ``Support`` of ``traj`` on ``robot`` (bodies touching at most ``height_m`` high).

    Args:
        robot: the robot.
        traj: the solved trajectory.
        height_m: touch height (m).
        torque_load_g: feet keep only the points their ankles can carry this many body weights on
            (module docstring); 0: every point.
    """
    import pinocchio as pin

    geom = robot_geometry(robot)
    kin = compute_kinematics(robot, traj)
    low = lowest_points(geom, kin)
    bodies = body_points(geom)
    n = kin.num_frames
    touch, heights = touching_bodies(bodies, low, np.arange(n), height_m)
    polygons: list[NDArray[np.float64] | None] = []
    ground = np.zeros(n)
    mass = float(pin.computeTotalMass(robot.model))
    ankles = _ankle_joints(robot, bodies.joints) if torque_load_g > 0.0 else {}
    load = torque_load_g * mass * GRAVITY_M_S2
    for t in range(n):
        pts, owner = contact_points(bodies, kin, low, t, touch[t], heights[t])
        for b, chain in ankles.items():
            mine = owner == b
            if chain and mine.any():
                ok = torque_feasible(robot, kin.qs[t], pts[mine], chain, load)
                if ok.any():
                    drop = np.flatnonzero(mine)[~ok]
                    keep = np.ones(len(pts), dtype=bool)
                    keep[drop] = False
                    pts, owner = pts[keep], owner[keep]
        if not len(pts):
            polygons.append(None)
            continue
        ground[t] = float(pts[:, 2].min())
        hull = convex_hull_ccw(_extreme_points(pts[:, :2]))
        polygons.append(hull if len(hull) >= 3 else None)
    _, ang = centroidal_velocities(robot, kin.qs, kin.fps)
    ldot = angular_momentum_rate(ang, kin.fps)
    return Support(np.asarray(kin.com, dtype=float), np.asarray(touch.any(axis=1), dtype=bool), tuple(polygons), ground, ldot,
                   mass)
