"""Robot trajectory reader and writers (``.npz`` and ``.csv``; layout in docs/design.md)."""

from __future__ import annotations

import os
from pathlib import Path
from typing import Any

import numpy as np

from wbr import __version__
from wbr.errors import TrajectoryFormatError
from wbr.io.atomic import atomic_open
from wbr.io.npz import npz_errors, require_keys
from wbr.types import Relaxation, RobotTrajectory

REQUIRED_KEYS = ("root_pos", "root_quat_xyzw", "joint_names", "dof_pos", "fps")


def save_trajectory_npz(traj: RobotTrajectory, path: str | os.PathLike[str]) -> Path:
    """Write a trajectory ``.npz`` atomically. Returns the path written."""
    arrays: dict[str, Any] = {
        "root_pos": traj.root_pos.astype(np.float64),
        "root_quat_xyzw": traj.root_quat_xyzw.astype(np.float64),
        "joint_names": np.array(traj.joint_names),
        "dof_pos": traj.dof_pos.astype(np.float64),
        "fps": np.float64(traj.fps),
        "robot": np.array(traj.robot),
        "prior": np.array(traj.prior),
        "wall_time_s": np.float64(traj.wall_time_s),
        "wbr_version": np.array(__version__),
        "keypoint_names": np.array(traj.keypoint_names, dtype=str),
        "relaxed_frames": np.array([r.frame for r in traj.relaxations], dtype=np.int64),
        "relaxed_constraints": np.array([r.constraint for r in traj.relaxations], dtype=str),
        "config_toml": np.array(traj.config_toml),
    }
    if traj.targets is not None:
        arrays["targets"] = traj.targets.astype(np.float64)
    if traj.keypoints is not None:
        arrays["keypoints"] = traj.keypoints.astype(np.float64)
    if traj.contacts is not None:
        arrays["contacts"] = traj.contacts.astype(bool)
    with atomic_open(path, "wb") as fh:
        np.savez_compressed(fh, **arrays)
    return Path(path)


def save_trajectory_csv(traj: RobotTrajectory, path: str | os.PathLike[str]) -> Path:
    """Write one row per frame: root x y z, root quaternion x y z w, joint angles; header first."""
    header = ["root_x", "root_y", "root_z", "root_qx", "root_qy", "root_qz", "root_qw", *traj.joint_names]
    table = np.concatenate([traj.root_pos, traj.root_quat_xyzw, traj.dof_pos], axis=1)
    with atomic_open(path, "w") as fh:
        fh.write(",".join(header) + "\n")
        np.savetxt(fh, table, delimiter=",", fmt="%.9g")
    return Path(path)


def load_trajectory_npz(path: str | os.PathLike[str]) -> RobotTrajectory:
    """Read a trajectory ``.npz`` (written by wbr or by another tool in the same layout).

    Raises:
        TrajectoryFormatError: unreadable file, missing key, or inconsistent shapes/values.
    """
    where = str(path)
    with npz_errors(where, TrajectoryFormatError, "trajectory npz"), np.load(path, allow_pickle=False) as d:
        require_keys(d, REQUIRED_KEYS, where, TrajectoryFormatError, "a trajectory npz")
        root_pos = np.asarray(d["root_pos"], dtype=np.float64)
        quat = np.asarray(d["root_quat_xyzw"], dtype=np.float64)
        names = tuple(str(n) for n in np.atleast_1d(d["joint_names"]))
        dof = np.asarray(d["dof_pos"], dtype=np.float64)
        fps = float(np.asarray(d["fps"]).reshape(()))
        get = lambda k: np.asarray(d[k]) if k in d.files else None
        targets, keypoints, contacts = get("targets"), get("keypoints"), get("contacts")
        kp_names = tuple(str(n) for n in np.atleast_1d(d["keypoint_names"])) if "keypoint_names" in d.files else ()
        robot = str(d["robot"]) if "robot" in d.files else ""
        prior = str(d["prior"]) if "prior" in d.files else ""
        wall = float(d["wall_time_s"]) if "wall_time_s" in d.files else 0.0
        config_toml = str(d["config_toml"]) if "config_toml" in d.files else ""
        rel: tuple[Relaxation, ...] = ()
        if "relaxed_frames" in d.files and "relaxed_constraints" in d.files:
            rel = tuple(
                Relaxation(int(f), str(c)) for f, c in zip(d["relaxed_frames"], d["relaxed_constraints"])
            )
    t = dof.shape[0] if dof.ndim == 2 else -1
    if dof.ndim != 2 or dof.shape[1] != len(names):
        raise TrajectoryFormatError(f"{where}: 'dof_pos' must be (T, {len(names)}), found {dof.shape}")
    if root_pos.shape != (t, 3):
        raise TrajectoryFormatError(f"{where}: 'root_pos' must be ({t}, 3), found {root_pos.shape}")
    if quat.shape != (t, 4):
        raise TrajectoryFormatError(f"{where}: 'root_quat_xyzw' must be ({t}, 4), found {quat.shape}")
    for key, arr in (("root_pos", root_pos), ("root_quat_xyzw", quat), ("dof_pos", dof)):
        if not np.all(np.isfinite(arr)):
            raise TrajectoryFormatError(f"{where}: '{key}' has NaN or infinite values")
    if not np.isfinite(fps) or fps <= 0:
        raise TrajectoryFormatError(f"{where}: 'fps' must be > 0, found {fps}")
    norms = np.linalg.norm(quat, axis=1)
    if np.any(np.abs(norms - 1.0) > 1e-3):
        raise TrajectoryFormatError(f"{where}: 'root_quat_xyzw' rows must be unit quaternions (x y z w)")
    return RobotTrajectory(
        root_pos=root_pos,
        root_quat_xyzw=quat / norms[:, None],
        joint_names=names,
        dof_pos=dof,
        fps=fps,
        robot=robot,
        targets=None if targets is None else targets.astype(np.float64),
        keypoints=None if keypoints is None else keypoints.astype(np.float64),
        keypoint_names=kp_names,
        contacts=None if contacts is None else contacts.astype(bool),
        prior=prior,
        wall_time_s=wall,
        relaxations=rel,
        config_toml=config_toml,
    )
