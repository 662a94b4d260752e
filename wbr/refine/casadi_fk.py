"""Forward kinematics as casadi expressions, built from the pinocchio model (no casadi bindings needed).

The chain is written from ``model.jointPlacements``, each joint's motion (revolute about x, y, z or
an unaligned axis; prismatic likewise) and ``model.frames[f].placement``:
``oMi[j] = oMi[parent(j)] · jointPlacement[j] · motion_j(θ_j)``, ``oMf = oMi[parentJoint] · placement``.
"""

from __future__ import annotations

from dataclasses import dataclass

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

    function: object
    num_points: int
    n: int


def _axis_rotation(ca: object, axis: np.ndarray, angle: object) -> object:
    """Rodrigues rotation about a fixed unit ``axis`` by a symbolic ``angle``."""
    k = np.array([[0.0, -axis[2], axis[1]], [axis[2], 0.0, -axis[0]], [-axis[1], axis[0], 0.0]])
    eye, kd, k2 = ca.DM(np.eye(3)), ca.DM(k), ca.DM(k @ k)  # type: ignore[attr-defined]
    return eye + ca.sin(angle) * kd + (1.0 - ca.cos(angle)) * k2  # type: ignore[attr-defined]


def _joint_motion(ca: object, shortname: str, joint: object, angle: object) -> tuple[object, object]:
    """(rotation, translation) of a 1-DoF joint's motion at ``angle``."""
    zero = ca.DM.zeros(3, 1)  # type: ignore[attr-defined]
    if shortname in ("JointModelRX", "JointModelRY", "JointModelRZ"):
        return _axis_rotation(ca, _AXES[shortname[-1]], angle), zero
    if shortname == "JointModelRevoluteUnaligned":
        axis = np.asarray(joint.extract().axis, dtype=np.float64)  # type: ignore[attr-defined]
        return _axis_rotation(ca, axis / np.linalg.norm(axis), angle), zero
    if shortname in ("JointModelPX", "JointModelPY", "JointModelPZ"):
        return ca.DM(np.eye(3)), ca.DM(_AXES[shortname[-1]]) * angle  # type: ignore[attr-defined]
    if shortname == "JointModelPrismaticUnaligned":
        axis = np.asarray(joint.extract().axis, dtype=np.float64)  # type: ignore[attr-defined]
        return ca.DM(np.eye(3)), ca.DM(axis / np.linalg.norm(axis)) * angle  # type: ignore[attr-defined]
    raise RobotModelError(
        f"casadi FK: joint type {shortname} is not supported (expected a 1-DoF revolute or prismatic joint)"
    )


def build_casadi_fk(robot: RobotModel, pts: RefinePoints) -> CasadiFK:
    """Build the casadi forward kinematics of ``robot`` for the refinement points ``pts``."""
    import casadi as ca

    model = robot.model
    n = len(robot.joint_names)
    p = ca.SX.sym("p", 3)
    rot = ca.SX.sym("R", 3, 3)
    theta = ca.SX.sym("theta", n)
    placements: dict[int, tuple[object, object]] = {1: (rot, p)}
    for j in range(2, model.njoints):  # type: ignore[attr-defined]
        parent = int(model.parents[j])  # type: ignore[attr-defined]
        jm = model.joints[j]  # type: ignore[attr-defined]
        place = model.jointPlacements[j]  # type: ignore[attr-defined]
        r_par, p_par = placements[parent]
        r_motion, p_motion = _joint_motion(ca, jm.shortname(), jm, theta[jm.idx_q - 7])
        r_fixed = ca.mtimes(r_par, ca.DM(place.rotation))
        p_j = p_par + ca.mtimes(r_par, ca.DM(place.translation)) + ca.mtimes(r_fixed, p_motion)
        placements[j] = (ca.mtimes(r_fixed, r_motion), p_j)

    def frame(fid: int) -> tuple[object, object]:
        fr = model.frames[fid]  # type: ignore[attr-defined]
        r_i, p_i = placements[int(fr.parentJoint)]
        r_f = ca.mtimes(r_i, ca.DM(fr.placement.rotation))
        return r_f, p_i + ca.mtimes(r_i, ca.DM(fr.placement.translation))

    cache: dict[int, tuple[object, object]] = {}
    cols = []
    for fid, off in zip(pts.frame_ids, pts.offsets):
        if int(fid) not in cache:
            cache[int(fid)] = frame(int(fid))
        r_f, p_f = cache[int(fid)]
        cols.append(p_f + ca.mtimes(r_f, ca.DM(off)))
    feet = [cache.get(int(f)) or frame(int(f)) for f in pts.foot_frame_ids]
    mass = sum(float(model.inertias[j].mass) for j in range(1, model.njoints))  # type: ignore[attr-defined]
    inertias = model.inertias  # type: ignore[attr-defined]
    com = sum(
        float(inertias[j].mass) * (placements[j][1] + ca.mtimes(placements[j][0], ca.DM(inertias[j].lever)))
        for j in range(1, model.njoints)  # type: ignore[attr-defined]
    ) / mass
    fn = ca.Function(
        "fk",
        [p, rot, theta],
        [ca.horzcat(*cols), ca.horzcat(feet[0][1], feet[1][1]), ca.horzcat(feet[0][0], feet[1][0]), com],
        ["p", "R", "theta"],
        ["points", "foot_pos", "foot_rot", "com"],
    )
    return CasadiFK(fn, len(cols), n)
