"""Whole-clip trajectory refinement after the per-frame solver.

``refine(traj, robot, targets, contacts, method)`` optimises all frames at once: keypoint tracking,
proximity to the per-frame solution and a jerk (and/or acceleration) penalty, under hard joint
position, velocity and acceleration limits, contact feet fixed and flat, and the ground.
``method="sqp"`` linearises and solves sparse QPs with OSQP (fast path); ``"nlp"`` solves the same
problem exactly with casadi + IPOPT; ``"none"`` returns the input.
"""

from __future__ import annotations

import dataclasses
import logging
import time

import numpy as np

from wbr.errors import SolverError
from wbr.refine.config import METHODS, RefineConfig
from wbr.refine.kinematics import evaluate_chunked, refine_points
from wbr.refine.sqp import solve_window_sqp
from wbr.refine.windows import WindowSolver, clip_data, refine_clip
from wbr.robot.kinematics import trajectory_configurations
from wbr.robot.model import RobotModel
from wbr.skeleton import CANONICAL_JOINTS
from wbr.types import Contacts, RobotTrajectory, Targets

__all__ = ["METHODS", "RefineConfig", "refine"]

log = logging.getLogger(__name__)

#: Per-frame relaxations after which the per-frame solver re-froze its contacts (see ``clip_data``).
RELEASING = ("foot_contact", "hold")


def _targets_canonical(targets: Targets, t_count: int) -> tuple[np.ndarray, np.ndarray]:
    pos = np.asarray(targets.positions, dtype=np.float64)
    if pos.ndim != 3 or pos.shape[0] != t_count or pos.shape[2] != 3:
        raise SolverError(f"refine: targets.positions must be ({t_count}, K, 3), found {pos.shape}")
    names = tuple(targets.names) if targets.names else CANONICAL_JOINTS
    missing = [j for j in CANONICAL_JOINTS if j not in names]
    if missing:
        raise SolverError(f"refine: targets lack canonical keypoint(s) {missing}")
    idx = [names.index(j) for j in CANONICAL_JOINTS]
    weights = np.asarray(targets.weights, dtype=np.float64)
    if weights.shape != (len(names),):
        raise SolverError(f"refine: targets.weights must be ({len(names)},), found {weights.shape}")
    return pos[:, idx], weights[idx]


def _solver(method: str) -> WindowSolver:
    if method == "sqp":
        return solve_window_sqp
    from wbr.refine.nlp import solve_window_nlp

    return solve_window_nlp


def refine(
    traj: RobotTrajectory,
    robot: RobotModel,
    targets: Targets,
    contacts: Contacts,
    method: str = "sqp",
    config: RefineConfig | None = None,
) -> RobotTrajectory:
    """Refine a per-frame solution over the whole clip.

    Args:
        traj: the per-frame solver's trajectory (T frames).
        robot: the robot it was solved for.
        targets: the prior's keypoint targets, positions (T, 18, 3) metres and weights (18,).
        contacts: foot contacts (T,) each, held fixed and flat on the ground where True, except
            at frames where the per-frame solver reported releasing them (``RELEASING``).
        method: "sqp" (OSQP, fast), "nlp" (casadi + IPOPT, exact FK) or "none".
        config: weights and solver settings (defaults: ``RefineConfig()``).

    Returns:
        A new trajectory: same joint names, fps and contacts; keypoints recomputed; relaxations of
        the input plus any frame whose acceleration limit had to be relaxed; ``wall_time_s``
        increased by the refinement time.

    Raises:
        SolverError: unknown method, or inputs whose shapes do not match the trajectory.
    """
    if method not in METHODS:
        raise SolverError(f"refine: unknown method '{method}', expected one of {', '.join(METHODS)}")
    if method == "none":
        return traj
    cfg = config or RefineConfig()
    t0 = time.perf_counter()
    t_count = traj.num_frames
    if contacts.left.shape != (t_count,) or contacts.right.shape != (t_count,):
        raise SolverError(
            f"refine: contacts must have {t_count} frames, "
            f"found {contacts.left.shape} and {contacts.right.shape}"
        )
    if t_count < 4:
        return traj
    y, w = _targets_canonical(targets, t_count)
    pts = refine_points(robot, cfg.self_collision and method == "sqp")
    q_ref = trajectory_configurations(robot, traj)
    released = np.zeros(t_count, dtype=bool)
    for r in traj.relaxations:
        if r.constraint in RELEASING and 0 <= r.frame < t_count:
            released[r.frame] = True
    data = clip_data(robot, pts, q_ref, y, w, contacts.as_array(), traj.fps, cfg, released)
    qs, relaxations = refine_clip(robot, pts, data, cfg, _solver(method))
    kin = evaluate_chunked(robot, dataclasses.replace(pts, capsules=None, capsule_masks=None), qs)
    index = {name: k for k, name in enumerate(robot.joint_names)}
    dof = np.array(traj.dof_pos, dtype=np.float64, copy=True)
    for col, name in enumerate(traj.joint_names):
        if name in index:
            dof[:, col] = qs[:, 7 + index[name]]
    elapsed = time.perf_counter() - t0
    log.info("refine (%s): %d frames in %.2f s", method, t_count, elapsed)
    return RobotTrajectory(
        root_pos=qs[:, 0:3],
        root_quat_xyzw=qs[:, 3:7],
        joint_names=traj.joint_names,
        dof_pos=dof,
        fps=traj.fps,
        robot=traj.robot,
        targets=y,
        keypoints=kin.points[:, : len(CANONICAL_JOINTS)],
        keypoint_names=CANONICAL_JOINTS,
        contacts=contacts.as_array(),
        prior=traj.prior,
        wall_time_s=traj.wall_time_s + elapsed,
        relaxations=traj.relaxations + relaxations,
    )
