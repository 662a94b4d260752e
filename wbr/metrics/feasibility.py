"""Feasibility metrics: what the robot alone does (limits, ground, slip, self-collision, balance, jerk).

Definitions are those of docs/metrics.md and ``wbr.metrics.spec``. Every function takes
arrays already computed by ``compute_kinematics`` / ``lowest_points`` and returns named floats.
"""

from __future__ import annotations

import numpy as np
from numpy.typing import NDArray

from wbr.geometry.polygon import COUNTERCLOCKWISE_CORNERS, point_in_hull, sole_rectangle
from wbr.metrics.geometry import FootPoints, LowestPoints
from wbr.metrics.kinematics import TrajectoryKinematics
from wbr.metrics.selfcollision import SelfCollision
from wbr.metrics.spec import (
    FLOATING_HEIGHT_M,
    LIMIT_TOLERANCE_RAD,
    PENETRATION_TOLERANCE_M,
    SELF_COLLISION_TOLERANCE_M,
    SLIP_SPEED_M_S,
    TOUCH_HEIGHT_M,
)
from wbr.robot.model import RobotModel


def joint_limit_metrics(
    dof: NDArray[np.float64], lower: NDArray[np.float64], upper: NDArray[np.float64]
) -> dict[str, float]:
    """Joint-limit violation.

    Args:
        dof: (T, n) joint positions (rad), model joint order.
        lower, upper: (n,) URDF limits (rad).

    Returns:
        ``joint_limit_max_rad``: max over frames and joints of max(q - upper, lower - q, 0);
        ``joint_limit_frac``: fraction of frames with any violation > 1e-3 rad.
    """
    excess = np.maximum(np.maximum(dof - upper, lower - dof), 0.0)
    per_frame = excess.max(axis=1)
    return {
        "joint_limit_max_rad": float(per_frame.max()),
        "joint_limit_frac": float(np.mean(per_frame > LIMIT_TOLERANCE_RAD)),
    }


def velocity_metrics(dof: NDArray[np.float64], limit: NDArray[np.float64], fps: float) -> dict[str, float]:
    """Joint velocity against the URDF limits.

    Velocities are backward differences (q[t] - q[t-1]) * fps, the quantity a per-frame solver bounds
    at the clip's frame rate; T - 1 steps. Joints with no (zero) limit are skipped.

    Returns:
        ``velocity_max_ratio``: max |q_dot| / limit; ``velocity_frac``: fraction of steps with any ratio > 1.
    """
    ok = limit > 0
    vel = np.diff(dof[:, ok], axis=0) * fps
    ratio = np.abs(vel) / limit[ok]
    per_step = ratio.max(axis=1) if ratio.shape[1] else np.zeros(vel.shape[0])
    return {"velocity_max_ratio": float(per_step.max()), "velocity_frac": float(np.mean(per_step > 1.0))}


def ground_metrics(low: LowestPoints) -> dict[str, float]:
    """Ground penetration and floating from the lowest point of every geometry.

    Returns:
        ``penetration_max_m``: max over frames of max(0, -lowest z) (m);
        ``penetration_frac``: fraction of frames deeper than 5 mm;
        ``floating_frac``: fraction of frames whose lowest point is above 3 cm.
    """
    lowest = low.z.min(axis=1)
    depth = np.maximum(-lowest, 0.0)
    return {
        "penetration_max_m": float(depth.max()),
        "penetration_frac": float(np.mean(depth > PENETRATION_TOLERANCE_M)),
        "floating_frac": float(np.mean(lowest > FLOATING_HEIGHT_M)),
    }


def touching(feet: FootPoints) -> NDArray[np.bool_]:
    """(T, 2) bool: each foot's lowest collision point is less than 1 cm above the ground."""
    return feet.height < TOUCH_HEIGHT_M


def slip_speeds(feet: FootPoints, kin: TrajectoryKinematics) -> NDArray[np.float64]:
    """(T, 2) horizontal speed of each foot's lowest material point (m/s).

    The point lowest at frame t is held fixed in the foot's body and moved with the foot's poses
    at t - 1 and t + 1 (central difference; one-sided at the ends), so a foot rolling from heel
    to toe, whose lowest point changes but does not move, has no slip.
    """
    t = kin.num_frames
    prev = np.maximum(np.arange(t) - 1, 0)
    nxt = np.minimum(np.arange(t) + 1, t - 1)
    dt = (nxt - prev) / kin.fps
    speed = np.empty((t, 2))
    for f, joint in enumerate(feet.joints):
        rot, pos = kin.joint_rot[:, joint], kin.joint_pos[:, joint]
        p = feet.local[:, f]
        after = np.einsum("tij,tj->ti", rot[nxt], p) + pos[nxt]
        before = np.einsum("tij,tj->ti", rot[prev], p) + pos[prev]
        speed[:, f] = np.linalg.norm((after - before)[:, :2], axis=1) / dt
    return speed


def slip_metrics(feet: FootPoints, kin: TrajectoryKinematics) -> dict[str, float]:
    """Foot slip over the touching foot-frames (both feet pooled).

    Returns:
        ``slip_mean_m_s``: mean slip speed over touching foot-frames (m/s; NaN if no foot ever touches);
        ``slip_frac``: fraction of touching foot-frames slipping faster than 0.1 m/s.
    """
    touch = touching(feet)
    speed = slip_speeds(feet, kin)[touch]
    if speed.size == 0:
        return {"slip_mean_m_s": float("nan"), "slip_frac": float("nan")}
    return {"slip_mean_m_s": float(speed.mean()), "slip_frac": float(np.mean(speed > SLIP_SPEED_M_S))}


def self_collision_metrics(sc: SelfCollision) -> dict[str, float]:
    """``self_collision_frac`` (frames deeper than 2 mm) and ``self_collision_max_m`` (worst depth, m)."""
    return {
        "self_collision_frac": float(np.mean(sc.depth > SELF_COLLISION_TOLERANCE_M)),
        "self_collision_max_m": float(sc.depth.max()),
    }


def sole_corners(robot: RobotModel, kin: TrajectoryKinematics) -> NDArray[np.float64]:
    """(T, 2, 4, 3) world corners of the left and right sole rectangles of ``problem.feet`` (m), counter-clockwise."""
    model = robot.model
    out = np.empty((kin.num_frames, 2, 4, 3))
    for f, foot in enumerate(robot.problem.feet):
        frame = model.frames[model.getFrameId(foot.frame)]
        rot, pos = np.array(frame.placement.rotation), np.array(frame.placement.translation)
        for c, offset in enumerate(sole_rectangle(foot.half_length, foot.half_width, order=COUNTERCLOCKWISE_CORNERS)):
            corner = np.asarray(foot.sole_offset) + offset
            out[:, f, c] = kin.transform(int(frame.parentJoint), rot @ corner + pos)
    return out


GRAVITY = 9.81


def com_outside_support(
    robot: RobotModel, kin: TrajectoryKinematics, contacts: NDArray[np.bool_], points: NDArray[np.float64] | None = None
) -> NDArray[np.bool_]:
    """(T,) bool: a foot is in contact and the CoM's ground projection is outside the support polygon.

    The support polygon is the convex hull of the ground projections of the sole rectangles of the
    feet in contact. ``points`` (T, 2): test these ground points instead of the CoM's (the ZMP).
    """
    corners = sole_corners(robot, kin)[..., :2]
    pts_xy = kin.com[:, :2] if points is None else points
    out = np.zeros(kin.num_frames, dtype=bool)
    for k in np.flatnonzero(contacts.any(axis=1)):
        pts = corners[k, contacts[k]].reshape(-1, 2)
        out[k] = not point_in_hull(pts_xy[k], pts)
    return out


def zero_moment_points(kin: TrajectoryKinematics) -> NDArray[np.float64]:
    """(T, 2) cart-table ZMP c_xy − (c_z / g)·c̈_xy (m), c̈ by central differences (NaN at both ends)."""
    com = kin.com
    out = np.full((kin.num_frames, 2), np.nan)
    if kin.num_frames >= 3:
        acc = (com[2:, :2] - 2.0 * com[1:-1, :2] + com[:-2, :2]) * kin.fps**2
        out[1:-1] = com[1:-1, :2] - com[1:-1, 2:3] / GRAVITY * acc
    return out


def balance_metrics(
    robot: RobotModel, kin: TrajectoryKinematics, contacts: NDArray[np.bool_]
) -> dict[str, float]:
    """``balance_frac``: among frames with a foot in contact, the fraction with the CoM outside the
    support; ``zmp_frac``: the same for the zero-moment point (frames 1..T-2).

    NaN when no frame has a foot in contact.
    """
    in_contact = np.asarray(contacts.any(axis=1), dtype=bool)
    if not in_contact.any():
        return {"balance_frac": float("nan"), "zmp_frac": float("nan")}
    outside = com_outside_support(robot, kin, contacts)
    out = {"balance_frac": float(outside[in_contact].mean())}
    zmp = zero_moment_points(kin)
    inner = in_contact.copy()
    inner[[0, -1]] = False  # no central difference at the ends
    if inner.any():
        z_out = com_outside_support(robot, kin, inner[:, None] & contacts, np.nan_to_num(zmp))
        out["zmp_frac"] = float(z_out[inner].mean())
    else:
        out["zmp_frac"] = float("nan")
    return out


def jerk_metrics(dof: NDArray[np.float64], fps: float) -> dict[str, float]:
    """``jerk_mean_rad_s3``: mean |third finite difference of the joint angles| * fps^3 (NaN if T < 4)."""
    if dof.shape[0] < 4:
        return {"jerk_mean_rad_s3": float("nan")}
    return {"jerk_mean_rad_s3": float(np.mean(np.abs(np.diff(dof, n=3, axis=0))) * fps**3)}
