"""Resample a robot trajectory to another frame rate, and re-check its joint velocity limits.

Root position and joints are interpolated linearly, the root orientation by slerp, at times
k / fps for k = 0 .. floor(duration * fps). A linear interpolant stays between neighbouring
frames, so joint position limits hold exactly, and the slope between two resampled frames is an
average of the original frame-to-frame slopes, so a trajectory within its velocity limits stays
within them; :func:`velocity_violations` checks the result anyway (the original may already
exceed them, and the check is what a user relies on). Targets and keypoints are interpolated
linearly, contacts and relaxed frames taken from the nearest original frame.
"""

from __future__ import annotations

import dataclasses
import logging

import numpy as np
from numpy.typing import NDArray

from wbr.errors import TrajectoryFormatError
from wbr.types import Relaxation, RobotTrajectory

log = logging.getLogger(__name__)

#: Velocity excess tolerated by :func:`velocity_violations` (relative), as the metrics do.
VELOCITY_TOLERANCE = 1e-6


def _interp(t_new: NDArray[np.float64], t_old: NDArray[np.float64], values: NDArray[np.float64]) -> NDArray[np.float64]:
    flat = values.reshape(len(t_old), -1)
    out = np.empty((len(t_new), flat.shape[1]))
    for k in range(flat.shape[1]):
        out[:, k] = np.interp(t_new, t_old, flat[:, k])
    return out.reshape(len(t_new), *values.shape[1:])


def resample_trajectory(traj: RobotTrajectory, fps: float) -> RobotTrajectory:
    """``traj`` at ``fps`` frames per second over the same duration.

    Raises:
        TrajectoryFormatError: ``fps`` is not a finite number > 0, or leaves fewer than 2 frames.
    """
    from scipy.spatial.transform import Rotation, Slerp

    if not (np.isfinite(fps) and fps > 0):
        raise TrajectoryFormatError(f"--output-fps must be a finite number > 0, found {fps}")
    if abs(fps - traj.fps) < 1e-9:
        return traj
    t_old = np.arange(traj.num_frames) / traj.fps
    duration = t_old[-1]
    n_new = int(np.floor(duration * fps + 1e-9)) + 1
    if n_new < 2:
        raise TrajectoryFormatError(f"--output-fps {fps:g}: {duration:.3f} s leaves {n_new} frame(s); need 2")
    t_new = np.minimum(np.arange(n_new) / fps, duration)
    quat = Slerp(t_old, Rotation.from_quat(traj.root_quat_xyzw))(t_new).as_quat()
    # Keep consecutive quaternions in one hemisphere (q and -q are the same rotation).
    for k in range(1, n_new):
        if np.dot(quat[k], quat[k - 1]) < 0:
            quat[k] = -quat[k]
    nearest = np.clip(np.rint(t_new * traj.fps).astype(np.int64), 0, traj.num_frames - 1)
    relax: list[Relaxation] = []
    for r in traj.relaxations:
        k = int(np.argmin(np.abs(t_new - r.frame / traj.fps)))
        if Relaxation(k, r.constraint) not in relax:
            relax.append(Relaxation(k, r.constraint))
    return dataclasses.replace(
        traj,
        root_pos=_interp(t_new, t_old, traj.root_pos),
        root_quat_xyzw=quat,
        dof_pos=_interp(t_new, t_old, traj.dof_pos),
        fps=float(fps),
        targets=None if traj.targets is None else _interp(t_new, t_old, traj.targets),
        keypoints=None if traj.keypoints is None else _interp(t_new, t_old, traj.keypoints),
        contacts=None if traj.contacts is None else traj.contacts[nearest],
        relaxations=tuple(relax),
    )


def velocity_violations(
    traj: RobotTrajectory, joint_names: tuple[str, ...], limits: NDArray[np.float64]
) -> dict[str, NDArray[np.int64]]:
    """Joints whose finite-difference velocity exceeds its limit, with the frames where it does.

    Args:
        traj: the trajectory (velocity between frames t and t + 1 is charged to frame t + 1).
        joint_names: (n,) robot joint names, matched by name with ``traj.joint_names``.
        limits: (n,) velocity limits (rad/s); non-positive or non-finite entries are not checked.

    Returns:
        joint name -> frame indices, for the joints over their limit.
    """
    index = {n: i for i, n in enumerate(traj.joint_names)}
    vel = np.abs(np.diff(traj.dof_pos, axis=0)) * traj.fps
    out: dict[str, NDArray[np.int64]] = {}
    for name, lim in zip(joint_names, limits):
        if name not in index or not (np.isfinite(lim) and lim > 0):
            continue
        over = np.flatnonzero(vel[:, index[name]] > lim * (1.0 + VELOCITY_TOLERANCE)) + 1
        if over.size:
            out[name] = over
    return out


def describe_violations(violations: dict[str, NDArray[np.int64]], fps: float, limit: int = 6) -> str:
    """One line per joint: name and its frames over the velocity limit (first ``limit`` shown)."""
    lines = []
    for name, frames in violations.items():
        shown = ", ".join(str(int(f)) for f in frames[:limit])
        more = f" ... ({frames.size} frames)" if frames.size > limit else ""
        lines.append(f"{name}: frames {shown}{more}")
    return f"at {fps:g} fps the velocity limit is exceeded by " + "; ".join(lines)
