"""Fidelity metrics: the robot against the human (tracking, bone directions, end effectors, contacts).

Robot keypoints always come from forward kinematics of the trajectory on the robot model (not from
the file's ``keypoints``), so a trajectory written by another tool is judged on what it does.
Human and robot are assumed time-aligned frame by frame.
"""

from __future__ import annotations

import logging

import numpy as np
from numpy.typing import NDArray

from wbr.errors import TrajectoryFormatError
from wbr.skeleton import BONES, CANONICAL_JOINTS, HANDS_AND_FEET, JOINT_INDEX, leg_length
from wbr.types import HumanClip, RobotTrajectory

log = logging.getLogger(__name__)


def check_aligned(clip: HumanClip, traj: RobotTrajectory) -> None:
    """Raise ``TrajectoryFormatError`` unless human and robot have the same number of frames."""
    if clip.num_frames != traj.num_frames:
        raise TrajectoryFormatError(
            f"human clip has {clip.num_frames} frames but the robot trajectory has {traj.num_frames}; "
            "fidelity metrics need them time-aligned frame by frame (same T)"
        )


def tracking_metrics(traj: RobotTrajectory, robot_kp: NDArray[np.float64]) -> dict[str, float]:
    """``tracking_mm``: mean distance (mm) between the robot's keypoints and ``traj.targets``.

    Targets are matched by ``traj.keypoint_names`` (canonical order when the names are absent and
    K = 18). NaN when the trajectory carries no targets.
    """
    if traj.targets is None:
        return {"tracking_mm": float("nan")}
    targets = np.asarray(traj.targets, dtype=np.float64)
    names = traj.keypoint_names or (CANONICAL_JOINTS if targets.shape[1] == len(CANONICAL_JOINTS) else ())
    if targets.ndim != 3 or targets.shape[0] != traj.num_frames or len(names) != targets.shape[1]:
        raise TrajectoryFormatError(
            f"trajectory 'targets' must be ({traj.num_frames}, K, 3) with K keypoint_names, found "
            f"{targets.shape} and {len(names)} names"
        )
    unknown = [n for n in names if n not in JOINT_INDEX]
    if unknown:
        raise TrajectoryFormatError(f"trajectory 'keypoint_names': {unknown} are not canonical joints")
    reached = robot_kp[:, [JOINT_INDEX[n] for n in names]]
    return {"tracking_mm": float(np.mean(np.linalg.norm(reached - targets, axis=-1)) * 1000.0)}


def bone_cosine(human: NDArray[np.float64], robot_kp: NDArray[np.float64]) -> dict[str, float]:
    """``bone_cosine``: mean over frames and the 17 canonical bones of cos(human bone, robot bone).

    Args:
        human, robot_kp: (T, 18, 3) canonical positions (any scale).
    """
    parents = [p for p, _ in BONES]
    children = [c for _, c in BONES]

    def unit(p: NDArray[np.float64]) -> NDArray[np.float64]:
        v = p[:, children] - p[:, parents]
        n = np.linalg.norm(v, axis=-1, keepdims=True)
        return np.divide(v, n, out=np.zeros_like(v), where=n > 1e-9)

    return {"bone_cosine": float(np.mean(np.sum(unit(human) * unit(robot_kp), axis=-1)))}


def end_effector_error(human: NDArray[np.float64], robot_kp: NDArray[np.float64]) -> dict[str, float]:
    """``end_effector_err``: hands and ankles relative to the pelvis, each body divided by its own leg length.

    Offsets are taken in the world frame (pelvis translation removed); the value is the mean
    Euclidean distance between human and robot normalised offsets, in leg lengths.
    """
    pelvis = JOINT_INDEX["pelvis"]
    idx = list(HANDS_AND_FEET)
    h = (human[:, idx] - human[:, [pelvis]]) / leg_length(human)
    r = (robot_kp[:, idx] - robot_kp[:, [pelvis]]) / leg_length(robot_kp)
    return {"end_effector_err": float(np.mean(np.linalg.norm(h - r, axis=-1)))}


def contact_f1(robot_contacts: NDArray[np.bool_], human_contacts: NDArray[np.bool_]) -> dict[str, float]:
    """``contact_f1``: F1 of robot foot contacts against the human's, both feet and all frames pooled.

    Both (T, 2) bool. 1.0 when neither ever has a contact (nothing to preserve, nothing invented).
    """
    r, h = np.asarray(robot_contacts, bool), np.asarray(human_contacts, bool)
    if r.shape != h.shape:
        raise TrajectoryFormatError(f"contacts: robot {r.shape} and human {h.shape} must both be (T, 2)")
    tp = int(np.sum(r & h))
    fp = int(np.sum(r & ~h))
    fn = int(np.sum(~r & h))
    if tp + fp + fn == 0:
        return {"contact_f1": 1.0}
    return {"contact_f1": 2.0 * tp / (2.0 * tp + fp + fn)}


def human_contacts(clip: HumanClip | None, traj: RobotTrajectory) -> NDArray[np.bool_] | None:
    """(T, 2) human foot contacts: detected from the clip, else the trajectory's ``contacts``, else None."""
    if clip is not None:
        try:
            from wbr.contacts import detect_contacts
        except ImportError:
            log.warning("wbr.contacts is not available; using the trajectory's contacts as the human's")
        else:
            return np.asarray(detect_contacts(clip).as_array(), dtype=bool)
    if traj.contacts is not None:
        c = np.asarray(traj.contacts, dtype=bool)
        if c.shape != (traj.num_frames, 2):
            raise TrajectoryFormatError(
                f"trajectory 'contacts' must be ({traj.num_frames}, 2), found {c.shape}"
            )
        return c
    return None
