"""Forward kinematics as casadi expressions, built from the pinocchio model (no casadi bindings needed).

The chain is written from ``model.jointPlacements``, each joint's motion (revolute about x, y, z or
an unaligned axis; prismatic likewise) and ``model.frames[f].placement``:
``oMi[j] = oMi[parent(j)] · jointPlacement[j] · motion_j(θ_j)``, ``oMf = oMi[parentJoint] · placement``.
"""

from __future__ import annotations

from dataclasses import dataclass
from typing import Any

import casadi as ca
import numpy as np

from wbr.errors import RobotModelError
from wbr.refine.kinematics import RefinePoints
from wbr.robot.model import RobotModel

_AXES = {"X": np.array([1.0, 0.0, 0.0]), "Y": np.array([0.0, 1.0, 0.0]), "Z": np.array([0.0, 0.0, 1.0])}


@dataclass(frozen=True)
class CasadiFK:
    """A casadi Function ``fk(p, R, θ) -> (points, foot_pos, foot_rot, com)``.

    Inputs: base position p (3,), base rotation R (3, 3), joint angles θ (n,) (model order).
    Outputs: points (3, P) world positions of the refinement points (keypoints, then sole
    corners); foot_pos (3, 2) foot frame origins; foot_rot (3, 6) the two foot rotations side by
    side (left, right); com (3, 1) the centre of mass (m).

    Attributes:
        function: the casadi ``Function``.
        num_points: P.
        n: number of joints.
    """

    function: ca.Function
    num_points: int
    n: int


def _axis_rotation(axis: np.ndarray, angle: ca.SX) -> ca.SX:
    """Rodrigues rotation about a fixed unit ``axis`` by a symbolic ``angle``."""
    k = np.array([[0.0, -axis[2], axis[1]], [axis[2], 0.0, -axis[0]], [-axis[1], axis[0], 0.0]])
    eye, kd, k2 = ca.DM(np.eye(3)), ca.DM(k), ca.DM(k @ k)
    return eye + ca.sin(angle) * kd + (1.0 - ca.cos(angle)) * k2


def _joint_motion(shortname: str, joint: Any, angle: ca.SX) -> tuple[ca.SX | ca.DM, ca.SX | ca.DM]:
    """(rotation, translation) of a 1-DoF joint's motion at ``angle`` (``joint``: a pinocchio
    ``JointModel``)."""
    zero = ca.DM.zeros(3, 1)
    if shortname in ("JointModelRX", "JointModelRY", "JointModelRZ"):
        return _axis_rotation(_AXES[shortname[-1]], angle), zero
    if shortname == "JointModelRevoluteUnaligned":
        axis = np.asarray(joint.extract().axis, dtype=np.float64)
        return _axis_rotation(axis / np.linalg.norm(axis), angle), zero
    if shortname in ("JointModelPX", "JointModelPY", "JointModelPZ"):
        return ca.DM(np.eye(3)), ca.DM(_AXES[shortname[-1]]) * angle
    if shortname == "JointModelPrismaticUnaligned":
        axis = np.asarray(joint.extract().axis, dtype=np.float64)
        return ca.DM(np.eye(3)), ca.DM(axis / np.linalg.norm(axis)) * angle
    raise RobotModelError(
        f"casadi FK: joint type {shortname} is not supported (expected a 1-DoF revolute or prismatic joint)"
    )


def build_casadi_fk(robot: RobotModel, pts: RefinePoints) -> CasadiFK:
    """Build the casadi forward kinematics of ``robot`` for the refinement points ``pts``."""
    model = robot.model
    n = len(robot.joint_names)
    p = ca.SX.sym("p", 3)
    rot = ca.SX.sym("R", 3, 3)
    theta = ca.SX.sym("theta", n)
    placements: dict[int, tuple[Any, Any]] = {1: (rot, p)}
    for j in range(2, model.njoints):
        parent = int(model.parents[j])
        jm = model.joints[j]
        place = model.jointPlacements[j]
        r_par, p_par = placements[parent]
        r_motion, p_motion = _joint_motion(jm.shortname(), jm, theta[jm.idx_q - 7])
        r_fixed = ca.mtimes(r_par, ca.DM(place.rotation))
        p_j = p_par + ca.mtimes(r_par, ca.DM(place.translation)) + ca.mtimes(r_fixed, p_motion)
        placements[j] = (ca.mtimes(r_fixed, r_motion), p_j)

    def frame(fid: int) -> tuple[Any, Any]:
        fr = model.frames[fid]
        r_i, p_i = placements[int(fr.parentJoint)]
        r_f = ca.mtimes(r_i, ca.DM(fr.placement.rotation))
        return r_f, p_i + ca.mtimes(r_i, ca.DM(fr.placement.translation))

    cache: dict[int, tuple[Any, Any]] = {}
    cols = []
    for fid, off in zip(pts.frame_ids, pts.offsets):
        if int(fid) not in cache:
            cache[int(fid)] = frame(int(fid))
        r_f, p_f = cache[int(fid)]
        cols.append(p_f + ca.mtimes(r_f, ca.DM(off)))
    feet = [cache.get(int(f)) or frame(int(f)) for f in pts.foot_frame_ids]
    mass = sum(float(model.inertias[j].mass) for j in range(1, model.njoints))
    inertias = model.inertias
    com = sum(
        float(inertias[j].mass) * (placements[j][1] + ca.mtimes(placements[j][0], ca.DM(inertias[j].lever)))
        for j in range(1, model.njoints)
    ) / mass
    fn = ca.Function(
        "fk",
        [p, rot, theta],
        [ca.horzcat(*cols), ca.horzcat(feet[0][1], feet[1][1]), ca.horzcat(feet[0][0], feet[1][0]), com],
        ["p", "R", "theta"],
        ["points", "foot_pos", "foot_rot", "com"],
    )
    return CasadiFK(fn, len(cols), n)
