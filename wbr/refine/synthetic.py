"""A synthetic jittery per-frame solution, for tests and benchmarks of the refinement.

The clean motion is the nominal pose with smooth sinusoids on the upper-body joints and, over the
middle third of the clip, the left foot lifted (hip −a, knee +2a, ankle −a) while the right foot
stays planted. The "per-frame solution" is the clean motion plus white noise (jitter) on the
joints that do not carry a planted foot (the upper body always, the left leg while it swings),
the way a per-frame solver with hard contact constraints jitters; the targets are the keypoints
of the clean motion.
"""

from __future__ import annotations

import numpy as np

from wbr.refine.kinematics import refine_points
from wbr.robot.kinematics import keypoint_positions
from wbr.robot.model import RobotModel
from wbr.skeleton import CANONICAL_JOINTS
from wbr.types import Contacts, RobotTrajectory, Targets

#: Left-leg (hip pitch, knee, ankle pitch) joints used to lift the left foot.
LIFT_JOINTS = {
    "talos": ("leg_left_3_joint", "leg_left_4_joint", "leg_left_5_joint"),
    "g1": ("left_hip_pitch_joint", "left_knee_joint", "left_ankle_pitch_joint"),
}


def synthetic_clip(
    robot: RobotModel,
    seconds: float = 4.0,
    fps: float = 30.0,
    noise_rad: float = 0.01,
    seed: int = 0,
    lift_rad: float = 0.3,
) -> tuple[RobotTrajectory, Targets, Contacts]:
    """A jittery trajectory of ``robot``, its clean keypoint targets and its foot contacts.

    Args:
        robot: the robot (``LIFT_JOINTS`` names its left-leg joints; other robots keep both feet down).
        seconds: clip length (s).
        fps: frame rate.
        noise_rad: standard deviation of the joint jitter (rad).
        seed: random seed.
        lift_rad: amplitude ``a`` of the left-foot lift (rad).

    Returns:
        (trajectory, targets, contacts): T = round(seconds·fps) + 1 frames.
    """
    rng = np.random.default_rng(seed)
    t_count = round(seconds * fps) + 1
    time = np.arange(t_count) / fps
    n = len(robot.joint_names)
    q = np.tile(robot.q_nominal, (t_count, 1))
    pts = refine_points(robot)
    leg = (pts.foot_masks[0] | pts.foot_masks[1])[6:]
    upper = np.flatnonzero(~leg)
    freq = rng.uniform(0.3, 0.8, size=len(upper))
    phase = rng.uniform(0.0, 2.0 * np.pi, size=len(upper))
    amp = np.minimum(0.25, 0.4 * robot.velocity_limit[upper] / (2.0 * np.pi * freq))
    q[:, 7 + upper] += amp * np.sin(2.0 * np.pi * freq * time[:, None] + phase)
    left = np.ones(t_count, dtype=bool)
    if robot.name in LIFT_JOINTS:
        a, b = t_count // 3, 2 * t_count // 3
        bump = np.zeros(t_count)
        bump[a:b] = np.sin(np.linspace(0.0, np.pi, b - a)) ** 2
        idx = [robot.joint_names.index(j) for j in LIFT_JOINTS[robot.name]]
        for j, sign in zip(idx, (-1.0, 2.0, -1.0)):
            q[:, 7 + j] += sign * lift_rad * bump
        left = bump < 1e-3
    margin = 0.02
    q[:, 7:] = np.clip(q[:, 7:], robot.lower + margin, robot.upper - margin)
    clean = keypoint_positions(robot, q)
    jitter = np.zeros((t_count, n), dtype=bool)
    jitter[:, upper] = True
    jitter[np.ix_(~left, np.flatnonzero(pts.foot_masks[0][6:]))] = True
    noisy = q.copy()
    noisy[:, 7:] += noise_rad * rng.standard_normal((t_count, n)) * jitter
    noisy[:, 7:] = np.clip(noisy[:, 7:], robot.lower, robot.upper)
    contacts = Contacts(left=left, right=np.ones(t_count, dtype=bool))
    weights = np.array([robot.problem.keypoint(k).weight for k in CANONICAL_JOINTS])
    targets = Targets(clean, CANONICAL_JOINTS, weights, fps, "synthetic")
    traj = RobotTrajectory(
        root_pos=noisy[:, 0:3],
        root_quat_xyzw=noisy[:, 3:7],
        joint_names=robot.joint_names,
        dof_pos=noisy[:, 7:],
        fps=fps,
        robot=robot.name,
        targets=clean,
        keypoints=keypoint_positions(robot, noisy),
        keypoint_names=CANONICAL_JOINTS,
        contacts=contacts.as_array(),
        prior="synthetic",
    )
    return traj, targets, contacts
