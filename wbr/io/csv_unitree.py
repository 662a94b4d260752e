"""The headerless CSV of the Unitree LAFAN1 G1 release, as BeyondMimic, unitree_rl_lab and mjlab read it.

One row per frame, ``7 + n`` columns, no header: root x y z (metres, world), root quaternion
x y z w, then the joint angles (radians). For the G1 the joints are in Unitree's order (29: left leg
6, right leg 6, waist yaw roll pitch, left arm 7, right arm 7; :data:`UNITREE_G1_JOINTS`), mapped
by name from the trajectory, so 36 columns exactly as the release. Other robots get the same layout
in the robot's joint order. Beside every file wbr writes ``<file>.joints.txt``: the column names,
one a line, after a comment line giving the robot and the frame rate (the CSV itself has neither).
"""

from __future__ import annotations

import logging
import os
import re
from collections.abc import Sequence
from pathlib import Path

import numpy as np

from wbr.errors import TrajectoryFormatError
from wbr.io.atomic import atomic_open
from wbr.types import RobotTrajectory

log = logging.getLogger(__name__)

#: The 29 joints of the Unitree G1 (29-DoF) in the order of Unitree's SDK and LAFAN1 G1 release.
UNITREE_G1_JOINTS: tuple[str, ...] = (
    "left_hip_pitch_joint", "left_hip_roll_joint", "left_hip_yaw_joint", "left_knee_joint",
    "left_ankle_pitch_joint", "left_ankle_roll_joint",
    "right_hip_pitch_joint", "right_hip_roll_joint", "right_hip_yaw_joint", "right_knee_joint",
    "right_ankle_pitch_joint", "right_ankle_roll_joint",
    "waist_yaw_joint", "waist_roll_joint", "waist_pitch_joint",
    "left_shoulder_pitch_joint", "left_shoulder_roll_joint", "left_shoulder_yaw_joint", "left_elbow_joint",
    "left_wrist_roll_joint", "left_wrist_pitch_joint", "left_wrist_yaw_joint",
    "right_shoulder_pitch_joint", "right_shoulder_roll_joint", "right_shoulder_yaw_joint", "right_elbow_joint",
    "right_wrist_roll_joint", "right_wrist_pitch_joint", "right_wrist_yaw_joint",
)  # fmt: skip

#: Vendor joint orders of the tracker formats, by robot name; other robots use their model's order.
VENDOR_JOINT_ORDERS: dict[str, tuple[str, ...]] = {"g1": UNITREE_G1_JOINTS}
ROOT_COLUMNS: tuple[str, ...] = ("root_x", "root_y", "root_z", "root_qx", "root_qy", "root_qz", "root_qw")


def vendor_joint_order(robot: str, joint_names: Sequence[str]) -> tuple[str, ...]:
    """The joint order the tracker formats use for ``robot``: the vendor's, else ``joint_names``."""
    return VENDOR_JOINT_ORDERS.get(robot, tuple(joint_names))


def sidecar_path(path: str | os.PathLike[str]) -> Path:
    """``<file>.joints.txt`` beside ``path``."""
    p = Path(path)
    return p.with_name(p.name + ".joints.txt")


def _columns(traj: RobotTrajectory, where: str) -> tuple[tuple[str, ...], np.ndarray]:
    order = vendor_joint_order(traj.robot, traj.joint_names)
    index = {n: i for i, n in enumerate(traj.joint_names)}
    missing = [n for n in order if n not in index]
    if missing:
        raise TrajectoryFormatError(
            f"{where}: the {traj.robot} CSV needs joints {missing} that the trajectory lacks "
            f"(it has {list(traj.joint_names)})"
        )
    extra = [n for n in traj.joint_names if n not in set(order)]
    if extra:
        log.warning("%s: joints %s are not in the %s vendor order and are not written", where, extra, traj.robot)
    return order, traj.dof_pos[:, [index[n] for n in order]]


def save_trajectory_csv_unitree(traj: RobotTrajectory, path: str | os.PathLike[str]) -> Path:
    """Write the headerless 7 + n column CSV and its ``.joints.txt`` sidecar (both atomically).

    Values are written with 17 significant digits, so reading the file back gives the same float64s.
    """
    where = str(path)
    order, dof = _columns(traj, where)
    table = np.concatenate([traj.root_pos, traj.root_quat_xyzw, dof], axis=1)
    with atomic_open(path, "w") as fh:
        np.savetxt(fh, table, delimiter=",", fmt="%.17g")
    with atomic_open(sidecar_path(path), "w") as fh:
        fh.write(
            f"# columns of {Path(where).name}: robot {traj.robot}, {traj.fps:.17g} fps, "
            "root position (m), root quaternion x y z w, joint angles (rad); one name per column\n"
        )
        fh.write("\n".join((*ROOT_COLUMNS, *order)) + "\n")
    return Path(path)


def read_sidecar(path: str | os.PathLike[str]) -> tuple[tuple[str, ...], float | None, str]:
    """(column names, fps or None, robot or "") from a ``.joints.txt`` sidecar."""
    names: list[str] = []
    fps: float | None = None
    robot = ""
    for line in Path(path).read_text().splitlines():
        line = line.strip()
        if line.startswith("#"):
            m = re.search(r"robot (\S+?),", line)
            robot = m.group(1) if m else robot
            m = re.search(r"([0-9.eE+-]+) fps", line)
            fps = float(m.group(1)) if m else fps
        elif line:
            names.append(line)
    return tuple(names), fps, robot


def load_trajectory_csv(
    path: str | os.PathLike[str],
    *,
    robot: str = "",
    robot_joints: Sequence[str] = (),
    fps: float | None = None,
    quat_order: str = "xyzw",
) -> RobotTrajectory:
    """Read a trajectory CSV: the headerless tracker layout (this module) or wbr's ``--format csv``.

    Joint names come from, in order: the header line (wbr csv), the ``.joints.txt`` sidecar, the
    vendor order of ``robot`` (36 columns for the G1), ``robot_joints`` when the count matches.
    The frame rate from ``fps``, else the sidecar.

    Args:
        path: the CSV.
        robot: robot name (the trajectory's ``robot``; picks the vendor order).
        robot_joints: the robot model's joint names.
        fps: frame rate (the CSV has none).
        quat_order: order of the 4 quaternion columns, "xyzw" (the release) or "wxyz".

    Raises:
        TrajectoryFormatError: unreadable, ragged or non-numeric rows, unknown column count, no fps.
    """
    where = str(path)
    try:
        with open(path) as fh:
            first = fh.readline()
    except FileNotFoundError as exc:
        raise TrajectoryFormatError(f"{where}: file not found") from exc
    except (OSError, UnicodeDecodeError) as exc:
        raise TrajectoryFormatError(f"{where}: not a readable CSV ({exc})") from exc
    header: tuple[str, ...] = ()
    # A header has names; a data row only numbers (nan and inf spelled in any case).
    if first and re.search(r"[a-z_]{2,}", first.lower().replace("nan", "").replace("inf", "")):
        header = tuple(c.strip() for c in first.split(","))
    try:
        table = np.loadtxt(path, delimiter=",", skiprows=1 if header else 0, ndmin=2, dtype=np.float64)
    except ValueError as exc:
        raise TrajectoryFormatError(f"{where}: rows must be numbers separated by commas ({exc})") from exc
    if table.shape[0] < 2 or table.shape[1] < 8:
        raise TrajectoryFormatError(f"{where}: expected at least 2 rows of 7 + n columns, found {table.shape}")
    side = sidecar_path(path)
    side_fps: float | None = None
    if header:
        names = header[7:]
    elif side.is_file():
        cols, side_fps, side_robot = read_sidecar(side)
        robot = robot or side_robot
        names = cols[7:]
    elif robot in VENDOR_JOINT_ORDERS and table.shape[1] == 7 + len(VENDOR_JOINT_ORDERS[robot]):
        names = VENDOR_JOINT_ORDERS[robot]
    elif robot_joints and table.shape[1] == 7 + len(robot_joints):
        names = tuple(robot_joints)
    else:
        raise TrajectoryFormatError(
            f"{where}: {table.shape[1]} columns and no header or {side.name} sidecar to name them; "
            f"give --robot (the G1's {7 + len(UNITREE_G1_JOINTS)}-column Unitree layout, or 7 + the robot's joints)"
        )
    if len(names) != table.shape[1] - 7:
        raise TrajectoryFormatError(
            f"{where}: {table.shape[1] - 7} joint columns but {len(names)} joint names "
            f"({'header' if header else side.name})"
        )
    rate = fps if fps is not None else side_fps
    if rate is None or not (np.isfinite(rate) and rate > 0):
        raise TrajectoryFormatError(
            f"{where}: a CSV has no frame rate: give --trajectory-fps (the Unitree LAFAN1 G1 release is 30 fps)"
        )
    if not np.all(np.isfinite(table)):
        t, c = (int(v) for v in np.argwhere(~np.isfinite(table))[0])
        col = (*ROOT_COLUMNS, *names)[c]
        raise TrajectoryFormatError(f"{where}: row {t}, column '{col}' is not finite")
    quat = table[:, 3:7] if quat_order == "xyzw" else table[:, [4, 5, 6, 3]]
    norms = np.linalg.norm(quat, axis=1)
    if np.any(np.abs(norms - 1.0) > 1e-3):
        t = int(np.argmax(np.abs(norms - 1.0)))
        raise TrajectoryFormatError(f"{where}: row {t}: the root quaternion has norm {norms[t]:.4g}, not 1")
    return RobotTrajectory(
        root_pos=table[:, 0:3].copy(),
        # Renormalise only what is not unit already, so a written file reads back bit for bit.
        root_quat_xyzw=np.where(np.abs(norms - 1.0)[:, None] > 1e-12, quat / norms[:, None], quat),
        joint_names=tuple(names),
        dof_pos=table[:, 7:].copy(),
        fps=float(rate),
        robot=robot,
        prior=Path(where).stem,
    )
