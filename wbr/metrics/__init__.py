"""Feasibility and fidelity metrics of a robot trajectory (definitions: docs/metrics.md).

``evaluate(traj, robot, clip)`` judges a trajectory from the file alone and the robot model
(pinocchio kinematics, the collision model's convex hulls through coal), whatever produced it.

Modules, one family each: ``kinematics`` (one FK pass), ``geometry`` (lowest points of the
collision shapes), ``selfcollision`` (coal distances with a sphere broad phase), ``feasibility``,
``fidelity``, ``dynamics`` (dynamic consistency, joint torques); ``spec`` is the table of names,
units and directions.
"""

from __future__ import annotations

import math
import time
from collections.abc import Mapping
from dataclasses import dataclass, field

import numpy as np
from numpy.typing import NDArray

from wbr.metrics import feasibility as fe
from wbr.metrics import fidelity as fi
from wbr.metrics.dynamics import DynamicsAnalysis, analyse_dynamics, dynamics_metrics
from wbr.metrics.geometry import FootPoints, LowestPoints, foot_points, lowest_points, robot_geometry
from wbr.metrics.kinematics import TrajectoryKinematics, compute_kinematics
from wbr.metrics.selfcollision import SelfCollision, self_collision_depths
from wbr.metrics.spec import METRIC_NAMES, METRIC_SPECS, SPEC_BY_NAME, MetricSpec
from wbr.robot.model import RobotModel
from wbr.skeleton import canonical_positions
from wbr.types import HumanClip, RobotTrajectory

__all__ = [
    "METRIC_NAMES",
    "METRIC_SPECS",
    "MetricSpec",
    "Metrics",
    "TrajectoryAnalysis",
    "analyse",
    "evaluate",
]


@dataclass(frozen=True)
class Metrics:
    """Named metric values of one trajectory.

    Attributes:
        values: metric name -> value, units in ``wbr.metrics.spec.METRIC_SPECS`` (NaN = not
            applicable, e.g. fidelity without a human clip).
        robot: robot name.
        num_frames: T.
        timings_s: metric family -> seconds spent computing it.
    """

    values: Mapping[str, float]
    robot: str
    num_frames: int
    timings_s: Mapping[str, float] = field(default_factory=dict)

    def __getitem__(self, name: str) -> float:
        return self.values[name]

    def unit(self, name: str) -> str:
        """Unit of metric ``name``."""
        return SPEC_BY_NAME[name].unit

    def as_dict(self) -> dict[str, float | None]:
        """Values as a JSON-ready dict (NaN -> None)."""
        return {k: (None if math.isnan(v) else v) for k, v in self.values.items()}


@dataclass(frozen=True)
class TrajectoryAnalysis:
    """Per-frame quantities the feasibility metrics (and the plots) are computed from.

    Attributes:
        kin: forward kinematics of every frame.
        lowest: lowest point of every collision geometry on every frame.
        feet: lowest point of each foot on every frame.
        touching: (T, 2) bool, each foot's lowest point is below 1 cm.
        contacts: (T, 2) bool, contacts used by the balance metric (the trajectory's, else ``touching``).
        self_collision: deepest self-penetration on every frame.
        timings_s: stage name -> seconds.
        dynamics: dynamic residual, contacts and torques on the strided (about 30 fps) frames.
    """

    kin: TrajectoryKinematics
    lowest: LowestPoints
    feet: FootPoints
    touching: NDArray[np.bool_]
    contacts: NDArray[np.bool_]
    self_collision: SelfCollision
    timings_s: Mapping[str, float]
    dynamics: DynamicsAnalysis | None = None


def analyse(traj: RobotTrajectory, robot: RobotModel) -> TrajectoryAnalysis:
    """Compute the per-frame kinematic and geometric quantities of a trajectory.

    Raises:
        TrajectoryFormatError: the trajectory does not fit the robot (unknown joints, shapes).
    """
    clock = time.perf_counter()
    timings: dict[str, float] = {}

    def lap(name: str) -> None:
        nonlocal clock
        now = time.perf_counter()
        timings[name] = now - clock
        clock = now

    geom = robot_geometry(robot)
    kin = compute_kinematics(robot, traj)
    lap("kinematics")
    low = lowest_points(geom, kin)
    feet = foot_points(geom, low)
    touch = fe.touching(feet)
    lap("lowest_points")
    sc = self_collision_depths(robot, geom, kin)
    lap("self_collision")
    dyn = analyse_dynamics(robot, geom, kin, low)
    lap("dynamics")
    contacts = touch
    if traj.contacts is not None:
        c = np.asarray(traj.contacts, dtype=bool)
        if c.shape == (traj.num_frames, 2):
            contacts = c
    return TrajectoryAnalysis(kin, low, feet, touch, contacts, sc, timings, dyn)


def evaluate(traj: RobotTrajectory, robot: RobotModel, clip: HumanClip | None = None) -> Metrics:
    """Every metric of ``METRIC_SPECS`` for one trajectory.

    Args:
        traj: the robot trajectory (joints matched to the model by name).
        robot: the robot model it was made for.
        clip: the human clip on the canonical skeleton, time-aligned with ``traj`` (same T); without
            it, bone direction and end-effector metrics are NaN and contact F1 uses ``traj.contacts``.

    Raises:
        TrajectoryFormatError: bad trajectory, or clip and trajectory of different lengths.
        UnknownJointError: the clip is not on the canonical skeleton.
    """
    from wbr.robot.kinematics import keypoint_positions

    if clip is not None:
        fi.check_aligned(clip, traj)
    an = analyse(traj, robot)
    clock = time.perf_counter()
    kin = an.kin
    dof = kin.qs[:, 7:]
    values: dict[str, float] = {}
    values.update(fe.joint_limit_metrics(dof, robot.lower, robot.upper))
    values.update(fe.velocity_metrics(dof, robot.velocity_limit, kin.fps))
    values.update(fe.ground_metrics(an.lowest))
    values.update(fe.slip_metrics(an.feet, kin))
    values.update(fe.self_collision_metrics(an.self_collision))
    values.update(fe.balance_metrics(robot, kin, an.contacts))
    values.update(fe.jerk_metrics(dof, kin.fps))
    dyn = an.dynamics if an.dynamics is not None else analyse_dynamics(robot, robot_geometry(robot), kin, an.lowest)
    values.update(dynamics_metrics(dyn))
    t_feas = time.perf_counter() - clock

    clock = time.perf_counter()
    robot_kp = keypoint_positions(robot, kin.qs)
    values.update(fi.tracking_metrics(traj, robot_kp))
    if clip is not None:
        human = canonical_positions(clip)
        values.update(fi.bone_cosine(human, robot_kp))
        values.update(fi.end_effector_error(human, robot_kp))
    else:
        values.update({"bone_cosine": float("nan"), "end_effector_err": float("nan")})
    hc = fi.human_contacts(clip, traj)
    values.update(fi.contact_f1(an.touching, hc) if hc is not None else {"contact_f1": float("nan")})
    t_fid = time.perf_counter() - clock

    ordered = {name: float(values[name]) for name in METRIC_NAMES}
    timings = dict(an.timings_s)
    timings.update({"feasibility": t_feas, "fidelity": t_fid})
    return Metrics(values=ordered, robot=robot.name, num_frames=traj.num_frames, timings_s=timings)
