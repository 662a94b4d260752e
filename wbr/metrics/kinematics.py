"""One forward-kinematics pass over a trajectory, shared by every metric.

Joint placements and the centre of mass are computed once per frame with pinocchio and stored
as arrays, so the metrics themselves are vectorised numpy over frames.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np
from numpy.typing import NDArray

from wbr.errors import TrajectoryFormatError
from wbr.robot.kinematics import trajectory_configurations
from wbr.robot.model import RobotModel
from wbr.types import RobotTrajectory


@dataclass(frozen=True)
class TrajectoryKinematics:
    """Forward kinematics of a whole trajectory.

    Attributes:
        qs: (T, nq) pinocchio configurations (free-flyer root first, quaternion xyzw).
        joint_rot: (T, njoints, 3, 3) world rotation of every pinocchio joint (index 0 = universe).
        joint_pos: (T, njoints, 3) world position of every joint (metres).
        com: (T, 3) centre of mass (metres, world frame).
        fps: frame rate (frames per second).
    """

    qs: NDArray[np.float64]
    joint_rot: NDArray[np.float64]
    joint_pos: NDArray[np.float64]
    com: NDArray[np.float64]
    fps: float

    @property
    def num_frames(self) -> int:
        """Number of frames T."""
        return int(self.qs.shape[0])

    def transform(self, joint: int, local: NDArray[np.float64]) -> NDArray[np.float64]:
        """World positions of body-fixed points of one joint.

        Args:
            joint: pinocchio joint index.
            local: (3,) one point for all frames, or (T, 3) one point per frame, in the joint frame.

        Returns:
            (T, 3) world positions (metres).
        """
        rot, pos = self.joint_rot[:, joint], self.joint_pos[:, joint]
        loc = np.broadcast_to(local, (self.num_frames, 3))
        return np.einsum("tij,tj->ti", rot, loc) + pos


def check_trajectory(traj: RobotTrajectory, robot: RobotModel) -> None:
    """Raise ``TrajectoryFormatError`` if the trajectory cannot be evaluated on ``robot``.

    Trajectory joints unknown to the model are an error (a different robot); model joints the
    trajectory lacks keep their nominal value (a tool may leave out grippers or the head).
    """
    t = traj.num_frames
    if t < 2:
        raise TrajectoryFormatError(
            f"trajectory for '{traj.robot}': 'dof_pos' has {t} frame(s), need at least 2"
        )
    if traj.root_pos.shape != (t, 3) or traj.root_quat_xyzw.shape != (t, 4):
        raise TrajectoryFormatError(
            f"trajectory: 'root_pos' must be ({t}, 3) and 'root_quat_xyzw' ({t}, 4), found "
            f"{traj.root_pos.shape} and {traj.root_quat_xyzw.shape}"
        )
    unknown = [n for n in traj.joint_names if n not in set(robot.joint_names)]
    if unknown:
        raise TrajectoryFormatError(
            f"trajectory for '{traj.robot}': joint(s) {unknown[:5]}{'...' if len(unknown) > 5 else ''} "
            f"are not joints of robot '{robot.name}' (expected names among {list(robot.joint_names)[:4]}...)"
        )
    if not np.isfinite(traj.fps) or traj.fps <= 0:
        raise TrajectoryFormatError(f"trajectory: 'fps' must be > 0, found {traj.fps}")


def compute_kinematics(robot: RobotModel, traj: RobotTrajectory) -> TrajectoryKinematics:
    """Forward kinematics and centre of mass of every frame (one pinocchio pass, ~30 us/frame)."""
    import pinocchio as pin

    check_trajectory(traj, robot)
    model = robot.model
    data = model.createData()
    qs = trajectory_configurations(robot, traj)
    t, nj = qs.shape[0], int(model.njoints)
    rot = np.empty((t, nj, 3, 3))
    pos = np.empty((t, nj, 3))
    com = np.empty((t, 3))
    for k in range(t):
        com[k] = pin.centerOfMass(model, data, qs[k])  # also runs forward kinematics
        for j in range(nj):
            m = data.oMi[j]
            rot[k, j] = m.rotation
            pos[k, j] = m.translation
    return TrajectoryKinematics(qs=qs, joint_rot=rot, joint_pos=pos, com=com, fps=float(traj.fps))
