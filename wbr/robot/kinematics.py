"""Forward kinematics helpers on a ``RobotModel``: keypoints, configurations of a trajectory."""

from __future__ import annotations

from typing import Any

import numpy as np
from numpy.typing import NDArray

from wbr.robot.model import RobotModel
from wbr.types import RobotTrajectory


def trajectory_configurations(robot: RobotModel, traj: RobotTrajectory) -> NDArray[np.float64]:
    """(T, nq) pinocchio configurations of a trajectory, joints matched by name.

    Joints of the model missing from the trajectory keep their nominal value; trajectory joints
    unknown to the model are ignored.
    """
    t = traj.num_frames
    q = np.tile(robot.q_nominal, (t, 1))
    q[:, 0:3] = traj.root_pos
    q[:, 3:7] = traj.root_quat_xyzw
    index = {n: i for i, n in enumerate(traj.joint_names)}
    for k, name in enumerate(robot.joint_names):
        if name in index:
            q[:, 7 + k] = traj.dof_pos[:, index[name]]
    return q


def trajectory_from_configurations(
    robot: RobotModel, qs: NDArray[np.float64], fps: float, **fields: Any
) -> RobotTrajectory:
    """A trajectory from (T, nq) configurations (inverse of ``trajectory_configurations``).

    The root quaternion is renormalised; ``fields`` are passed on to ``RobotTrajectory``
    (targets, keypoints, contacts, prior, ...; typed by its constructor, so ``Any`` here).
    """
    q = np.atleast_2d(np.asarray(qs, dtype=np.float64))
    quat = q[:, 3:7] / np.linalg.norm(q[:, 3:7], axis=1, keepdims=True)
    return RobotTrajectory(
        root_pos=q[:, 0:3].copy(),
        root_quat_xyzw=quat,
        joint_names=robot.joint_names,
        dof_pos=q[:, 7:].copy(),
        fps=fps,
        robot=robot.name,
        **fields,
    )


def keypoint_positions(robot: RobotModel, qs: NDArray[np.float64]) -> NDArray[np.float64]:
    """Canonical keypoints of the robot for each configuration.

    Args:
        robot: the robot.
        qs: (T, nq) or (nq,) configurations.

    Returns:
        (T, 18, 3) or (18, 3) keypoint positions (metres, world frame), canonical order.
    """
    import pinocchio as pin

    model = robot.model
    data = model.createData()
    q2 = np.atleast_2d(qs)
    kps = robot.problem.keypoints
    fids = [model.getFrameId(k.frame) for k in kps]
    offsets = [np.asarray(k.offset) for k in kps]
    out = np.empty((q2.shape[0], len(kps), 3))
    for t, q in enumerate(q2):
        pin.framesForwardKinematics(model, data, q)
        for i, (fid, off) in enumerate(zip(fids, offsets)):
            out[t, i] = data.oMf[fid].act(off)
    return out if np.ndim(qs) == 2 else out[0]


def rest_keypoints(robot: RobotModel) -> NDArray[np.float64]:
    """(18, 3) canonical keypoints in the nominal pose (metres); l_B of the learned prior derives from it."""
    return keypoint_positions(robot, robot.q_nominal)
