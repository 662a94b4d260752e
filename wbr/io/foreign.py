"""Robot trajectories written by other tools, read as ``RobotTrajectory`` for ``wbr eval --trajectory``.

| file | detected by | root quaternion | joint names |
|---|---|---|---|
| wbr ``.npz`` | ``root_quat_xyzw`` key | x y z w | ``joint_names`` |
| motion ``.npz`` (``--format npz-motion``, BeyondMimic) | ``joint_pos`` + ``body_pos_w`` | body 0, w x y z | ``joint_names``, else the robot's vendor order |
| holosoma ``.npz`` | ``qpos`` (T, 7 + n): x y z, quaternion, joints | w x y z (MuJoCo) | the robot's vendor order |
| GMR ``.pkl`` | ``root_pos``, ``root_rot``, ``dof_pos``, ``fps`` | x y z w (current GMR; older wrote w x y z) | the robot's vendor order |
| ``.csv`` | suffix | x y z w | header, sidecar, vendor order (wbr.io.csv_unitree) |

GMR pickles are read by the restricted unpickler (wbr.io.safe_pickle): numpy arrays and plain
containers only; a pickle naming anything else is refused before any of it runs.

``quat_order`` overrides a format's quaternion order. :func:`quat_order_warning` checks the
choice: a humanoid's root (pelvis) stays roughly upright, so an order under which the root's z
axis points sideways or down on most frames, while the other order keeps it up, is reported. A
rotation about the vertical alone reads as a valid rotation about the vertical under both orders
(it is then the heading that is wrong), which no check on the root alone can tell apart.
"""

from __future__ import annotations

import dataclasses
import logging
import os
from collections.abc import Sequence
from pathlib import Path
from typing import Any

import numpy as np
from numpy.typing import NDArray

from wbr.errors import TrajectoryFormatError
from wbr.io.csv_unitree import load_trajectory_csv, vendor_joint_order
from wbr.io.motion_npz import is_motion_npz
from wbr.io.npz import npz_errors
from wbr.io.safe_pickle import load_data_pickle
from wbr.io.trajectory import load_trajectory_npz
from wbr.types import RobotTrajectory

log = logging.getLogger(__name__)

QUAT_ORDERS = ("xyzw", "wxyz")
#: Fraction of frames whose root z axis must point up (z component > UPRIGHT_COS) for an order
#: to look plausible.
UPRIGHT_FRACTION = 0.5
UPRIGHT_COS = 0.5


def _to_xyzw(quat: NDArray[np.float64], order: str) -> NDArray[np.float64]:
    return quat if order == "xyzw" else quat[:, [1, 2, 3, 0]]


def _upright_fraction(quat_xyzw: NDArray[np.float64]) -> float:
    """Fraction of frames whose body z axis has a world z component above UPRIGHT_COS."""
    q = quat_xyzw / np.linalg.norm(quat_xyzw, axis=1, keepdims=True)
    x, y = q[:, 0], q[:, 1]
    r22 = 1.0 - 2.0 * (x * x + y * y)
    return float(np.mean(r22 > UPRIGHT_COS))


def quat_order_warning(quat: NDArray[np.float64], order: str, where: str) -> str | None:
    """A warning text when ``order`` makes the root implausibly tilted and the other order does not."""
    other = "wxyz" if order == "xyzw" else "xyzw"
    chosen = _upright_fraction(_to_xyzw(quat, order))
    alternative = _upright_fraction(_to_xyzw(quat, other))
    if chosen < UPRIGHT_FRACTION <= alternative:
        return (
            f"{where}: read as {order}, the root is upright on {100 * chosen:.0f}% of frames, as {other} on "
            f"{100 * alternative:.0f}%: the quaternions look like {other}; pass --quat-order {other}"
        )
    return None


def _quat(raw: NDArray[np.float64], order: str, where: str, key: str) -> NDArray[np.float64]:
    """Root quaternions (T, 4) in ``order`` -> unit x y z w, checked, with the order warning logged."""
    if raw.ndim != 2 or raw.shape[1] != 4:
        raise TrajectoryFormatError(f"{where}: '{key}' must be (T, 4), found {raw.shape}")
    if not np.all(np.isfinite(raw)):
        t = int(np.argwhere(~np.isfinite(raw))[0][0])
        raise TrajectoryFormatError(f"{where}: '{key}' row {t} is not finite")
    norms = np.linalg.norm(raw, axis=1)
    if np.any(np.abs(norms - 1.0) > 1e-3):
        t = int(np.argmax(np.abs(norms - 1.0)))
        raise TrajectoryFormatError(f"{where}: '{key}' row {t} has norm {norms[t]:.4g}; expected unit quaternions")
    warning = quat_order_warning(raw, order, where)
    if warning:
        log.warning("%s", warning)
    return _to_xyzw(raw / norms[:, None], order)


def _robot_order(robot: str, robot_joints: Sequence[str], n: int, where: str, fmt: str) -> tuple[str, ...]:
    if not robot:
        raise TrajectoryFormatError(f"{where}: a {fmt} file names no robot or joints: give --robot")
    order = vendor_joint_order(robot, robot_joints)
    if len(order) != n:
        raise TrajectoryFormatError(
            f"{where}: {n} joint values per frame, but {robot} has {len(order)} joints ({fmt} files list "
            "them in the robot's order)"
        )
    return order


def _rate(value: Any, fps: float | None, where: str) -> float:
    if fps is not None:
        return float(fps)
    if value is None:
        raise TrajectoryFormatError(f"{where}: the file has no frame rate: give --trajectory-fps")
    rate = float(np.asarray(value, dtype=np.float64).reshape(-1)[0])
    if not (np.isfinite(rate) and rate > 0):
        raise TrajectoryFormatError(f"{where}: frame rate must be > 0, found {rate}")
    return rate


def _finish(
    root_pos: Any, quat_xyzw: NDArray[np.float64], names: tuple[str, ...], dof: Any, fps: float, robot: str,
    where: str,
) -> RobotTrajectory:
    pos = np.asarray(root_pos, dtype=np.float64)
    q = np.asarray(dof, dtype=np.float64)
    t = len(quat_xyzw)
    if pos.shape != (t, 3) or q.shape != (t, len(names)):
        raise TrajectoryFormatError(
            f"{where}: root position {pos.shape} and joints {q.shape} must be ({t}, 3) and ({t}, {len(names)})"
        )
    for key, arr in (("root position", pos), ("joint positions", q)):
        if not np.all(np.isfinite(arr)):
            row, col = (int(v) for v in np.argwhere(~np.isfinite(arr))[0])
            what = names[col] if key == "joint positions" else "xyz"[col]
            raise TrajectoryFormatError(f"{where}: {key} at frame {row} ('{what}') is not finite")
    if t < 2:
        raise TrajectoryFormatError(f"{where}: a trajectory needs at least 2 frames, found {t}")
    return RobotTrajectory(pos, quat_xyzw, names, q, fps, robot, prior=Path(where).stem)


def load_gmr_pickle(
    path: str, *, robot: str, robot_joints: Sequence[str], quat_order: str | None, fps: float | None
) -> RobotTrajectory:
    """A GMR ``.pkl`` (dict: root_pos (T, 3), root_rot (T, 4), dof_pos (T, n), fps), never running code."""
    data = load_data_pickle(path, error=TrajectoryFormatError)
    if not isinstance(data, dict):
        raise TrajectoryFormatError(f"{path}: a GMR pickle holds a dict, found {type(data).__name__}")
    missing = [k for k in ("root_pos", "root_rot", "dof_pos") if k not in data]
    if missing:
        raise TrajectoryFormatError(f"{path}: missing key(s) {missing}; GMR files have root_pos, root_rot, dof_pos, fps")
    dof = np.asarray(data["dof_pos"], dtype=np.float64)
    if dof.ndim != 2:
        raise TrajectoryFormatError(f"{path}: 'dof_pos' must be (T, n), found {dof.shape}")
    names = _robot_order(robot, robot_joints, dof.shape[1], path, "GMR")
    quat = _quat(np.asarray(data["root_rot"], dtype=np.float64), quat_order or "xyzw", path, "root_rot")
    return _finish(data["root_pos"], quat, names, dof, _rate(data.get("fps"), fps, path), robot, path)


def _load_npz_foreign(
    path: str, files: list[str], *, robot: str, robot_joints: Sequence[str], quat_order: str | None,
    fps: float | None,
) -> RobotTrajectory:
    with np.load(path, allow_pickle=False) as d:
        if "qpos" in files:
            qpos = np.asarray(d["qpos"], dtype=np.float64)
            if qpos.ndim != 2 or qpos.shape[1] < 8:
                raise TrajectoryFormatError(f"{path}: 'qpos' must be (T, 7 + n), found {qpos.shape}")
            rate_value = d["fps"] if "fps" in files else None
            if rate_value is not None and 0 < float(np.asarray(rate_value).reshape(-1)[0]) < 1:
                # Some holosoma files store the frame period under 'fps' (their loader inverts it).
                rate_value = 1.0 / float(np.asarray(rate_value).reshape(-1)[0])
            file_robot = str(d["robot"]) if "robot" in files else ""
            n = qpos.shape[1] - 7
            names = _robot_order(robot or file_robot, robot_joints, n, path, "holosoma")
            quat = _quat(qpos[:, 3:7], quat_order or "wxyz", path, "qpos[:, 3:7]")
            return _finish(qpos[:, :3], quat, names, qpos[:, 7:], _rate(rate_value, fps, path), robot or file_robot, path)
        if is_motion_npz(files):
            body_pos = np.asarray(d["body_pos_w"], dtype=np.float64)
            body_quat = np.asarray(d["body_quat_w"], dtype=np.float64)
            joint_pos = np.asarray(d["joint_pos"], dtype=np.float64)
            if body_pos.ndim != 3 or body_quat.ndim != 3 or joint_pos.ndim != 2:
                raise TrajectoryFormatError(
                    f"{path}: body_pos_w (T, B, 3), body_quat_w (T, B, 4), joint_pos (T, n) expected, found "
                    f"{body_pos.shape}, {body_quat.shape}, {joint_pos.shape}"
                )
            file_robot = str(d["robot"]) if "robot" in files else ""
            if "joint_names" in files:
                names = tuple(str(n) for n in d["joint_names"])
            else:
                names = _robot_order(robot or file_robot, robot_joints, joint_pos.shape[1], path, "motion npz")
            order = str(d["quat_order"]) if "quat_order" in files else "wxyz"
            quat = _quat(body_quat[:, 0], quat_order or order, path, "body_quat_w[:, 0]")
            rate = _rate(d["fps"] if "fps" in files else None, fps, path)
            return _finish(body_pos[:, 0], quat, names, joint_pos, rate, robot or file_robot, path)
    raise TrajectoryFormatError(
        f"{path}: not a trajectory npz: expected wbr's keys (root_pos, root_quat_xyzw, joint_names, dof_pos, fps), "
        f"holosoma's 'qpos' or a motion file's joint_pos/body_pos_w/body_quat_w; found {files}"
    )


def load_any_trajectory(
    path: str | os.PathLike[str],
    *,
    robot: str = "",
    robot_joints: Sequence[str] = (),
    quat_order: str | None = None,
    fps: float | None = None,
) -> RobotTrajectory:
    """Read a trajectory in any supported format (see the module table).

    Args:
        path: the file (.npz, .pkl, .csv).
        robot: the robot's name (files without joint names list the robot's vendor order).
        robot_joints: the robot model's joint names.
        quat_order: "xyzw" or "wxyz" to override the format's quaternion order; None: the format's.
        fps: frame rate override (required for a file that has none).

    Raises:
        TrajectoryFormatError: unreadable, refused (unsafe pickle) or inconsistent file.
    """
    where = str(path)
    if quat_order is not None and quat_order not in QUAT_ORDERS:
        raise TrajectoryFormatError(f"--quat-order must be one of {list(QUAT_ORDERS)}, found '{quat_order}'")
    suffix = Path(where).suffix.lower()
    if suffix == ".pkl":
        return load_gmr_pickle(where, robot=robot, robot_joints=robot_joints, quat_order=quat_order, fps=fps)
    if suffix == ".csv":
        order = quat_order or "xyzw"
        traj = load_trajectory_csv(where, robot=robot, robot_joints=robot_joints, fps=fps, quat_order=order)
        raw = traj.root_quat_xyzw if order == "xyzw" else traj.root_quat_xyzw[:, [3, 0, 1, 2]]
        warning = quat_order_warning(raw, order, where)
        if warning:
            log.warning("%s", warning)
        return traj
    if suffix != ".npz":
        raise TrajectoryFormatError(f"{where}: unsupported trajectory format '{suffix}'; expected .npz, .pkl or .csv")
    with npz_errors(where, TrajectoryFormatError, "trajectory npz"):
        with np.load(where, allow_pickle=False) as d:
            files = list(d.files)
        if "root_quat_xyzw" in files:
            traj = load_trajectory_npz(where)
            if fps is not None:
                traj = dataclasses.replace(traj, fps=float(fps))
            return traj
        return _load_npz_foreign(
            where, files, robot=robot, robot_joints=robot_joints, quat_order=quat_order, fps=fps
        )
