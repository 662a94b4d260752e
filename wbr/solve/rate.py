"""The solver's working rate: high-rate clips are solved on every k-th frame and interpolated back.

Mocap is recorded at 60-240 frames per second; a per-frame QP gains nothing from steps of a few
milliseconds (the human moves millimetres between them) and its time-based contact rules, tuned in
seconds, see many more frames. ``pipeline.solve_clip`` therefore solves at the clip's rate divided
by ``k = ceil(fps / max_rate_hz)`` and writes the trajectory at the clip's own rate:

- joints and root position: linear between solved frames, so each full-rate step moves a joint at
  its solved speed (within the velocity limits the solver enforced) and no joint leaves the range
  of its two solved neighbours (position limits hold); a cubic was tried and let planted feet
  overshoot at touch-down; smoothing is the refinement's job (``--refine``);
- root orientation: normalised linear interpolation;
- contact feet: interpolating configurations moves a planted foot by a few millimetres between
  solved frames (second order in the joint step), which at 120 fps reads as slip; each foot in
  contact at both neighbours is put back on its solved pose by damped Gauss-Newton steps on the
  whole configuration (pinocchio frame Jacobians);
- contacts: a frame between two solved frames is in contact where both are;
- relaxations: reported on the full-rate frame of the solved one.
"""

from __future__ import annotations

import dataclasses
import math

import numpy as np
from numpy.typing import NDArray

from wbr.robot.kinematics import keypoint_positions, trajectory_configurations, trajectory_from_configurations
from wbr.robot.model import RobotModel
from wbr.robot.typing import PinModel
from wbr.types import HumanClip, Relaxation, RobotTrajectory


def decimation(fps: float, max_rate_hz: float) -> int:
    """Integer step k >= 1 so that ``fps / k <= max_rate_hz`` (1 when the cap is 0 or off)."""
    if max_rate_hz <= 0 or fps <= max_rate_hz:
        return 1
    return math.ceil(fps / max_rate_hz - 1e-9)


def decimate_clip(clip: HumanClip, k: int) -> HumanClip:
    """Every k-th frame of ``clip``, the last frame repeated so the solved frames cover the clip.

    Returns a clip of ``ceil((T - 1) / k) + 1`` frames at ``fps / k``.
    """
    if k <= 1:
        return clip
    n = clip.num_frames
    m = math.ceil((n - 1) / k)
    idx = np.minimum(np.arange(m + 1) * k, n - 1)
    return dataclasses.replace(clip, positions=clip.positions[idx].copy(), fps=clip.fps / k)


def _linear(y: NDArray[np.float64], k: int, n: int) -> NDArray[np.float64]:
    t = np.arange(n) / k
    i = np.minimum(np.floor(t).astype(int), len(y) - 2)
    s = (t - i)[:, None]
    return (1 - s) * y[i] + s * y[i + 1]


def upsample_trajectory(
    traj: RobotTrajectory,
    robot: RobotModel,
    k: int,
    num_frames: int,
    targets: NDArray[np.float64] | None = None,
) -> RobotTrajectory:
    """The trajectory solved on every k-th frame, at k times its rate, cut to ``num_frames``.

    Args:
        traj: solved trajectory (M frames at fps / k).
        robot: its robot (velocity limits, keypoints).
        k: decimation step it was solved with.
        num_frames: frames of the full-rate clip (<= (M - 1) k + 1).
        targets: (num_frames, K, 3) full-rate targets to store (default: interpolated linearly).

    Returns:
        A trajectory of ``num_frames`` frames at ``traj.fps * k`` (see the module docstring).
    """
    if k <= 1:
        return traj
    q = trajectory_configurations(robot, traj)
    fps = traj.fps * k
    # Linear: each full-rate step moves a joint at the solved speed, within the solver's limits.
    out = _linear(q, k, num_frames)
    out[:, 7:] = np.clip(out[:, 7:], robot.lower, robot.upper)
    quat = _linear(_continuous_quaternions(q[:, 3:7]), k, num_frames)
    out[:, 3:7] = quat / np.linalg.norm(quat, axis=1, keepdims=True)
    if traj.contacts is not None:
        _pin_contact_feet(robot, q, out, np.asarray(traj.contacts, dtype=bool), k)
    if targets is None and traj.targets is not None:
        targets = _linear(traj.targets.reshape(len(q), -1), k, num_frames).reshape(num_frames, *traj.targets.shape[1:])
    contacts = None
    if traj.contacts is not None:
        c = np.asarray(traj.contacts, dtype=bool)
        t = np.arange(num_frames)
        lo, hi = np.minimum(t // k, len(c) - 1), np.minimum(-(-t // k), len(c) - 1)
        contacts = c[lo] & c[hi]
    relax = tuple(Relaxation(min(r.frame * k, num_frames - 1), r.constraint) for r in traj.relaxations)
    return trajectory_from_configurations(
        robot,
        out,
        fps,
        targets=targets,
        keypoints=keypoint_positions(robot, out),
        keypoint_names=traj.keypoint_names,
        contacts=contacts,
        prior=traj.prior,
        wall_time_s=traj.wall_time_s,
        relaxations=relax,
        config_toml=traj.config_toml,
    )


def _continuous_quaternions(quat: NDArray[np.float64]) -> NDArray[np.float64]:
    """Quaternions with signs flipped so consecutive ones are in the same hemisphere."""
    out = quat.copy()
    for t in range(1, len(out)):
        if float(out[t] @ out[t - 1]) < 0.0:
            out[t] = -out[t]
    return out


def _pin_contact_feet(
    robot: RobotModel,
    knots: NDArray[np.float64],
    out: NDArray[np.float64],
    contacts: NDArray[np.bool_],
    k: int,
    iterations: int = 3,
    damping: float = 1e-6,
    still_m: float = 0.002,
) -> None:
    """Move the interpolated frames of ``out`` (in place) so planted feet keep their solved pose."""
    import pinocchio as pin

    model: PinModel = robot.model
    data = model.createData()
    fids = [model.getFrameId(f.frame) for f in robot.problem.feet]
    poses = []
    for q in knots:
        pin.framesForwardKinematics(model, data, q)
        poses.append([pin.SE3(data.oMf[f]) for f in fids])
    lower, upper = robot.lower, robot.upper
    for t in range(out.shape[0]):
        i = t // k
        if t % k == 0 or i + 1 >= len(knots):
            continue
        # Only feet that stand still between the two solved frames (a foot the solver moved in
        # contact, e.g. where the contact was relaxed, is left as interpolated).
        feet = [
            f
            for f in range(len(fids))
            if contacts[i, f]
            and contacts[i + 1, f]
            and np.linalg.norm(poses[i][f].translation - poses[i + 1][f].translation) < still_m
        ]
        if not feet:
            continue
        s = (t - i * k) / k
        targets = []
        for f in feet:
            a, b = poses[i][f], poses[i + 1][f]
            targets.append(pin.SE3(a.rotation, (1.0 - s) * a.translation + s * b.translation))
        q = out[t].copy()
        for _ in range(iterations):
            errs, jacs = [], []
            pin.computeJointJacobians(model, data, q)
            pin.updateFramePlacements(model, data)
            for f, target in zip(feet, targets):
                errs.append(pin.log6(data.oMf[fids[f]].actInv(target)).vector)
                jacs.append(pin.getFrameJacobian(model, data, fids[f], pin.LOCAL))
            e = np.concatenate(errs)
            if float(np.max(np.abs(e))) < 1e-6:
                break
            j = np.vstack(jacs)
            dq = j.T @ np.linalg.solve(j @ j.T + damping * np.eye(j.shape[0]), e)
            q = pin.integrate(model, q, dq)
            q[7:] = np.clip(q[7:], lower, upper)
        out[t] = q
