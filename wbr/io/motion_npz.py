"""A self-describing motion ``.npz`` with body poses and velocities, what BeyondMimic-style trackers load.

Keys (B bodies, n joints, T frames; float64 unless stated):

- ``fps`` (1,) frames per second; ``quat_order`` "wxyz" (the order of every quaternion here);
- ``joint_names`` (n,) str, ``joint_pos`` (T, n) rad, ``joint_vel`` (T, n) rad/s;
- ``body_names`` (B,) str: the robot's links, one per joint (the root link, then the child link of
  each actuated joint in model order; links on fixed joints are merged into their parent, as
  Isaac Lab's importer does);
- ``body_pos_w`` (T, B, 3) m and ``body_quat_w`` (T, B, 4) w x y z (w >= 0): each link frame's
  pose in the world, from pinocchio's forward kinematics of the trajectory;
- ``body_lin_vel_w`` (T, B, 3) m/s: velocity of the link frame's origin, world axes;
  ``body_ang_vel_w`` (T, B, 3) rad/s, world axes; both by central differences of the poses
  (one-sided on the first and last frames), like ``joint_vel``, so they are consistent with the
  positions rather than with a simulator's state (the angular one averages the rotation steps
  into and out of each frame);
- ``robot``, ``wbr_version`` str.

The joint and body orders are the robot's (for the G1, Unitree's joint order); a consumer whose
simulator orders them differently reorders by name.
"""

from __future__ import annotations

import os
from pathlib import Path

import numpy as np
from numpy.typing import NDArray

from wbr import __version__
from wbr.errors import TrajectoryFormatError
from wbr.io.atomic import atomic_open
from wbr.io.csv_unitree import vendor_joint_order
from wbr.robot.model import RobotModel
from wbr.types import RobotTrajectory

MOTION_KEYS = (
    "fps", "joint_names", "body_names", "joint_pos", "joint_vel", "body_pos_w", "body_quat_w",
    "body_lin_vel_w", "body_ang_vel_w",
)  # fmt: skip


def motion_bodies(robot: RobotModel) -> list[tuple[str, int]]:
    """(link name, pinocchio frame id) of the bodies: link frames whose parent frame is a joint."""
    import pinocchio as pin

    model = robot.model
    out = []
    for fid, frame in enumerate(model.frames):
        if frame.type == pin.FrameType.BODY and model.frames[frame.parentFrame].type == pin.FrameType.JOINT:  # type: ignore[attr-defined]  # pinocchio has no stubs for FrameType
            out.append((str(frame.name), fid))
    return out


def body_poses(robot: RobotModel, qs: NDArray[np.float64]) -> tuple[list[str], NDArray[np.float64], NDArray[np.float64]]:
    """Body names, (T, B, 3) positions and (T, B, 3, 3) rotations of configurations (T, nq)."""
    import pinocchio as pin

    bodies = motion_bodies(robot)
    data = robot.model.createData()
    pos = np.empty((len(qs), len(bodies), 3))
    rot = np.empty((len(qs), len(bodies), 3, 3))
    for t, q in enumerate(qs):
        pin.framesForwardKinematics(robot.model, data, q)
        for b, (_, fid) in enumerate(bodies):
            pos[t, b] = data.oMf[fid].translation
            rot[t, b] = data.oMf[fid].rotation
    return [n for n, _ in bodies], pos, rot


def angular_velocity_w(rot: NDArray[np.float64], fps: float) -> NDArray[np.float64]:
    """(T, ..., 3) world-frame angular velocity of rotations (T, ..., 3, 3), rad/s.

    Central difference on the rotation group: the mean of the backward and forward steps,
    (log(R[t] R[t-1]^T) + log(R[t+1] R[t]^T)) fps / 2; one-sided on the first and last frames.
    Each step is taken over one frame, so a link turning fast (up to pi per frame) is not aliased.
    """
    from scipy.spatial.transform import Rotation

    t = rot.shape[0]
    flat = rot.reshape(t, -1, 3, 3)
    rel = np.einsum("tbij,tbkj->tbik", flat[1:], flat[:-1])
    step = Rotation.from_matrix(rel.reshape(-1, 3, 3)).as_rotvec().reshape(t - 1, -1, 3) * fps
    out = np.empty((t, flat.shape[1], 3))
    out[0], out[-1] = step[0], step[-1]
    out[1:-1] = 0.5 * (step[:-1] + step[1:])
    return out.reshape(*rot.shape[:-2], 3)


def rotation_to_wxyz(rot: NDArray[np.float64]) -> NDArray[np.float64]:
    """(..., 4) quaternions w x y z with w >= 0 of rotation matrices (..., 3, 3)."""
    from scipy.spatial.transform import Rotation

    xyzw = Rotation.from_matrix(rot.reshape(-1, 3, 3)).as_quat()
    xyzw = np.where(xyzw[:, 3:4] < 0, -xyzw, xyzw)
    return xyzw[:, [3, 0, 1, 2]].reshape(*rot.shape[:-2], 4)


def motion_arrays(traj: RobotTrajectory, robot: RobotModel) -> dict[str, np.ndarray]:
    """The arrays of the motion file for ``traj`` on ``robot`` (see the module docstring)."""
    from wbr.robot.kinematics import trajectory_configurations

    if traj.num_frames < 2:
        raise TrajectoryFormatError("npz-motion: a trajectory needs at least 2 frames for velocities")
    order = vendor_joint_order(robot.name, robot.joint_names)
    index = {n: i for i, n in enumerate(traj.joint_names)}
    missing = [n for n in order if n not in index]
    if missing:
        raise TrajectoryFormatError(f"npz-motion: the trajectory lacks joints {missing} of {robot.name}")
    joint_pos = traj.dof_pos[:, [index[n] for n in order]]
    qs = trajectory_configurations(robot, traj)
    names, pos, rot = body_poses(robot, qs)
    dt = 1.0 / traj.fps
    return {
        "fps": np.array([traj.fps], dtype=np.float64),
        "quat_order": np.array("wxyz"),
        "joint_names": np.array(order),
        "body_names": np.array(names),
        "joint_pos": joint_pos,
        "joint_vel": np.gradient(joint_pos, dt, axis=0),
        "body_pos_w": pos,
        "body_quat_w": rotation_to_wxyz(rot),
        "body_lin_vel_w": np.gradient(pos, dt, axis=0),
        "body_ang_vel_w": angular_velocity_w(rot, traj.fps),
        "robot": np.array(robot.name),
        "wbr_version": np.array(__version__),
    }


def save_motion_npz(traj: RobotTrajectory, robot: RobotModel, path: str | os.PathLike[str]) -> Path:
    """Write the motion ``.npz`` of ``traj`` atomically. Returns the path written."""
    arrays = motion_arrays(traj, robot)
    with atomic_open(path, "wb") as fh:
        np.savez_compressed(fh, **arrays)  # type: ignore[arg-type]  # numpy types **kwds as the allow_pickle flag's type
    return Path(path)


def is_motion_npz(files: list[str]) -> bool:
    """True when an npz's keys are a motion file's (this layout or BeyondMimic's)."""
    return all(k in files for k in ("joint_pos", "body_pos_w", "body_quat_w"))
