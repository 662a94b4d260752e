"""Draft a problem file from a URDF alone: ``wbr robots init ROBOT.urdf [--srdf S] -o problems/name.toml``.

The draft reads the kinematic tree and the geometry at q = 0:

- feet: the two joints carrying the lowest geometry, on either side; left and right from the link
  names (``left``/``l_``/``L...``), else from the side they are on;
- forward: the left foot minus the right foot, crossed with up (z); where the URDF's root link has
  other axes, ``[model] base_rpy`` turns the floating base so that x is forward, y left, z up;
- legs: the chains from the root to the feet; hip, knee and ankle by where the chain bends;
- arms and head: at the first joint above the root with several moving branches (the chest), the
  two branches reaching furthest left and right are the arms, the highest other one the head;
- keypoints: the 18 canonical joints on those chains' links (offsets for the pelvis, spine,
  neck, head and toes), with frames added (``[frames]``) where a link's axes are not the solver's;
- feet rectangles: the underside of each foot's collision mesh (its visual mesh where the
  collision geometry is a few contact points), inset;
- nominal pose: an SRDF group state, else a slight crouch; ankles turned so the soles are flat,
  shoulders opened until the arms clear the body by 2 cm;
- collision groups per chain and the group pairs a human motion can bring together; links with
  visual meshes and no collision geometry take the visual meshes.

Every choice is written as a comment beside its key; what the draft cannot decide is listed
(``Draft.undecided``) and written at the top of the file.
"""

from __future__ import annotations

import logging
import os
import re
import xml.etree.ElementTree as ET
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import numpy as np
from numpy.typing import NDArray

from wbr.errors import RobotModelError
from wbr.robot.problem import ExtraFrame

log = logging.getLogger(__name__)

#: Crouch of the drafted nominal pose without an SRDF state: knee bend (rad), hip and ankle take half.
CROUCH_KNEE_RAD = 0.4
#: Clearance (m) the drafted nominal pose leaves between the arms and the body.
ARM_CLEARANCE_M = 0.02
#: Inset (m) of the support rectangle from the underside of the foot mesh (at least; 5% of its size).
SOLE_INSET_M = 0.004
#: Points of the foot mesh within this of its lowest point (m) make its underside.
SOLE_BAND_M = 0.004
#: A URDF velocity limit at or above this (rad/s) is a placeholder, capped in the draft.
PLACEHOLDER_VELOCITY_RAD_S = 50.0
#: The cap (rad/s) put on placeholder velocity limits.
DRAFT_VELOCITY_CAP_RAD_S = 10.0

#: The group pairs a human motion can bring together (the shipped robots' list).
PAIRS: tuple[tuple[str, str, str], ...] = (
    ("left_arm", "torso", ""), ("right_arm", "torso", ""),
    ("left_arm", "left_leg", ""), ("right_arm", "right_leg", ""),
    ("left_arm", "right_leg", ""), ("right_arm", "left_leg", ""),
    ("left_arm", "head", ""), ("right_arm", "head", ""),
    ("left_arm", "right_arm", ""), ("left_leg", "right_leg", ""),
    ("left_arm", "pelvis", ""), ("right_arm", "pelvis", ""),
    ("left_arm", "left_arm", "a hand against its own upper arm"), ("right_arm", "right_arm", ""),
    ("left_leg", "pelvis", "a thigh against the pelvis"), ("right_leg", "pelvis", ""),
    ("left_leg", "torso", "a knee raised against the chest"), ("right_leg", "torso", ""),
    ("left_leg", "left_leg", "a heel against its own thigh"), ("right_leg", "right_leg", ""),
    ("left_leg", "head", "curled up on the floor"), ("right_leg", "head", ""),
    ("head", "torso", "the head bowed onto the chest"),
    ("pelvis", "pelvis", "the hip links against the pelvis"), ("pelvis", "torso", ""),
)

_WEIGHTS = """[weights]
keypoint = 1.0
foot_orientation = 1.0
torso_orientation = 0.3
pelvis_orientation = 0.3
posture = 1e-3

[weights.keypoints]                               # the shipped robots' weights
pelvis = 3.0
left_ankle = 2.0
right_ankle = 2.0
left_toe = 1.0
right_toe = 1.0
left_wrist = 2.0
right_wrist = 2.0
head = 0.5
neck = 0.5
"""


@dataclass(frozen=True)
class Draft:
    """A drafted problem file: its TOML text and what the draft could not decide (one line each)."""

    text: str
    undecided: tuple[str, ...] = field(default=())

    def write(self, path: Path) -> None:
        """Write the TOML atomically to ``path``."""
        from wbr.io.atomic import atomic_open

        with atomic_open(path, "w") as fh:
            fh.write(self.text)


_LEFT = re.compile(r"(^|[_\W])(l|left)([_\W]|$)|^L[A-Z]|left", re.IGNORECASE)
_RIGHT = re.compile(r"(^|[_\W])(r|right)([_\W]|$)|^R[A-Z]|right", re.IGNORECASE)


def _side_score(names: list[str]) -> int:
    """+1 per name that reads left, -1 per name that reads right (case matters for ``LHip``-style names)."""
    score = 0
    for n in names:
        left = bool(re.search(r"(^|[_\W])(l|left)([_\W]|$)", n, re.IGNORECASE) or re.match(r"^L[A-Z]", n) or "left" in n.lower())
        right = bool(re.search(r"(^|[_\W])(r|right)([_\W]|$)", n, re.IGNORECASE) or re.match(r"^R[A-Z]", n) or "right" in n.lower())
        score += int(left) - int(right)
    return score


class _Tree:
    """The pinocchio model of a URDF (free-flyer root), its geometry and world poses at a configuration."""

    def __init__(self, urdf: Path, search: tuple[Path, ...], base_rpy: tuple[float, float, float] = (0.0, 0.0, 0.0),
                 frames: tuple[ExtraFrame, ...] = ()) -> None:
        import pinocchio as pin

        from wbr.robot.urdf import _cached, rewritten_urdf

        self.text = rewritten_urdf(urdf, search, base_rpy, frames)
        self.path = _cached(urdf.stem + "-init", self.text)
        self.model: Any = pin.buildModelFromUrdf(str(self.path), pin.JointModelFreeFlyer())
        self.coll: Any = pin.buildGeomFromUrdf(self.model, str(self.path), pin.GeometryType.COLLISION)
        self.vis: Any = pin.buildGeomFromUrdf(self.model, str(self.path), pin.GeometryType.VISUAL)
        m = self.model
        self.children: dict[int, list[int]] = {j: [] for j in range(m.njoints)}
        for j in range(2, m.njoints):
            self.children[int(m.parents[j])].append(j)
        self.q = pin.neutral(m)
        self.update(self.q)

    def update(self, q: NDArray[np.float64]) -> None:
        import pinocchio as pin

        self.q = np.asarray(q, dtype=float).copy()
        self.data: Any = self.model.createData()
        pin.framesForwardKinematics(self.model, self.data, self.q)

    def link_of(self, joint: int) -> str:
        """The URDF link a joint moves (its first body frame)."""
        for f in self.model.frames:
            if int(f.parentJoint) == joint and f.type.name == "BODY":
                return str(f.name)
        raise RobotModelError(f"joint {self.model.names[joint]} has no link")

    def links_on(self, joint: int) -> list[str]:
        """Every link rigidly attached to ``joint``."""
        return [str(f.name) for f in self.model.frames if int(f.parentJoint) == joint and f.type.name == "BODY"]

    def pos(self, joint: int) -> NDArray[np.float64]:
        return np.asarray(self.data.oMi[joint].translation, dtype=float)

    def frame_pose(self, name: str) -> Any:
        return self.data.oMf[self.model.getFrameId(name)]

    def points(self, joint: int, visual: bool = False) -> NDArray[np.float64]:
        """(N, 3) world points of the geometry on ``joint`` (collision, or visual)."""
        from wbr.geometry.shapes import geometry_points

        gm = self.vis if visual else self.coll
        pts = [np.zeros((0, 3))]
        for go in gm.geometryObjects:
            if int(go.parentJoint) == joint:
                geom = go.geometry
                try:
                    local = geometry_points(geom)
                except TypeError:
                    local = np.asarray(geom.vertices(), dtype=float).reshape(-1, 3)
                placement = self.data.oMi[joint] * go.placement
                pts.append(local @ np.asarray(placement.rotation).T + np.asarray(placement.translation))
        return np.concatenate(pts)

    def subtree(self, joint: int) -> list[int]:
        out, stack = [], [joint]
        while stack:
            j = stack.pop()
            out.append(j)
            stack.extend(self.children[j])
        return out

    def chain(self, joint: int) -> list[int]:
        """Joints from the root's first child down to ``joint``."""
        out = []
        while joint > 1:
            out.append(joint)
            joint = int(self.model.parents[joint])
        return out[::-1]

    def axis(self, joint: int) -> NDArray[np.float64]:
        """World axis of a 1-DoF revolute joint at the current configuration (zero if it does not turn)."""
        import pinocchio as pin

        jm = self.model.joints[joint]
        if jm.nq != 1:
            return np.zeros(3)
        trial = self.q.copy()
        trial[jm.idx_q] += 1e-4
        data = self.model.createData()
        pin.forwardKinematics(self.model, data, trial)
        r0 = np.asarray(self.data.oMi[joint].rotation)
        w = pin.log3(r0.T @ np.asarray(data.oMi[joint].rotation)) / 1e-4
        return r0 @ w

    def lowest(self, joint: int) -> float:
        pts = np.concatenate([self.points(joint), self.points(joint, visual=True)])
        return float(pts[:, 2].min()) if len(pts) else np.inf


def _fmt(v: Any, digits: int = 4) -> str:
    return "[" + ", ".join(f"{float(x):.{digits}g}" for x in v) + "]"


def _rpy_of(rot: NDArray[np.float64]) -> tuple[float, float, float]:
    import pinocchio as pin

    r = pin.rpy.matrixToRpy(np.asarray(rot, dtype=float))
    r = np.where(np.abs(r) < 1e-9, 0.0, r)
    return (float(r[0]), float(r[1]), float(r[2]))


def draft_problem(urdf: Path, srdf: Path | None, out: Path, package_dirs: tuple[str, ...] = ()) -> Draft:
    """Draft the problem file for ``urdf`` (see the module docstring) to be written at ``out``.

    Raises:
        RobotModelError: the URDF cannot be loaded, or it has no two feet (the lowest links on
            either side) to stand on.
    """
    import pinocchio as pin

    from wbr.robot.urdf import search_path

    urdf = urdf.resolve()
    search = search_path(tuple(str(Path(d).resolve()) for d in package_dirs))
    undecided: list[str] = []
    notes: dict[str, str] = {}

    tree = _Tree(urdf, search)
    m = tree.model
    if m.njoints < 8:
        raise RobotModelError(f"{urdf}: {m.njoints - 2} moving joints; a humanoid needs legs and arms")
    # Feet: the lowest geometry on two joints that are not on one chain, at least 5 cm apart sideways.
    order = sorted(range(2, m.njoints), key=tree.lowest)
    first = order[0]
    second = next(
        (j for j in order[1:] if j not in tree.chain(first) and first not in tree.chain(j)
         and np.linalg.norm((tree.pos(j) - tree.pos(first))[:2]) > 0.05),
        None,
    )
    if second is None or not np.isfinite(tree.lowest(first)):
        raise RobotModelError(f"{urdf}: no two feet found (the joints carrying the lowest geometry on either side)")
    feet = [first, second]
    scores = [_side_score([m.names[j] for j in tree.chain(f)] + [tree.link_of(j) for j in tree.chain(f)]) for f in feet]
    if scores[0] != scores[1]:
        left, right = (feet[0], feet[1]) if scores[0] > scores[1] else (feet[1], feet[0])
        notes["side"] = "left and right from the link names"
    else:
        left, right = (feet[0], feet[1]) if tree.pos(feet[0])[1] > tree.pos(feet[1])[1] else (feet[1], feet[0])
        notes["side"] = "left and right from the side of the root link's y axis they are on (the names do not say)"
        undecided.append("[keypoints] left/right: the link names do not say which leg is the left; taken as +y of the root link")
    lateral = tree.pos(left) - tree.pos(right)
    lateral[2] = 0.0
    lateral /= np.linalg.norm(lateral)
    # Feet a few mm apart along x would turn the base by a fraction of a degree: snap to the axes.
    k = int(np.argmax(np.abs(lateral)))
    if abs(lateral[k]) > np.cos(np.radians(3.0)):
        lateral = np.sign(lateral[k]) * np.eye(3)[k]
    up = np.array([0.0, 0.0, 1.0])
    forward = np.cross(lateral, up)
    rot_root_base = np.column_stack([forward, lateral, up])
    base_rpy = _rpy_of(rot_root_base.T)
    if any(abs(v) > 1e-6 for v in base_rpy):
        tree = _Tree(urdf, search, base_rpy)
        m = tree.model
    # Toes ahead of the ankles, else left and right were read the wrong way round.
    toe_check = [tree.points(f, visual=True) for f in (left, right)]
    reach = [(float(p[:, 0].max() - tree.pos(f)[0]), float(tree.pos(f)[0] - p[:, 0].min())) for p, f in zip(toe_check, (left, right)) if len(p)]
    if reach and all(back > 1.5 * fwd for fwd, back in reach):
        undecided.append("[model] base_rpy: the feet reach further back than forward from the ankles; left and right may be swapped")

    legs = {side: tree.chain(f) for side, f in (("left", left), ("right", right))}
    leg_joints = {j for chain in legs.values() for j in chain}
    # The chest: the first joint above the root with two or more moving branches outside the legs.
    upper_roots = [c for c in tree.children[1] if c not in leg_joints]
    chest = 1
    spine: list[int] = []
    branches = upper_roots
    while len(branches) == 1:
        chest = branches[0]
        spine.append(chest)
        branches = tree.children[chest]
    if len(branches) < 2:
        raise RobotModelError(f"{urdf}: no two arms found (no joint above the root with two or more branches)")

    def reach_y(j: int) -> float:
        return max(float(tree.pos(k)[1]) for k in tree.subtree(j))

    def reach_ny(j: int) -> float:
        return max(-float(tree.pos(k)[1]) for k in tree.subtree(j))

    left_arm_root = max(branches, key=reach_y)
    right_arm_root = max((b for b in branches if b != left_arm_root), key=reach_ny)
    rest = [b for b in branches if b not in (left_arm_root, right_arm_root)]
    head_root = max(rest, key=lambda j: max(float(tree.pos(k)[2]) for k in tree.subtree(j))) if rest else None

    def main_chain(j: int) -> list[int]:
        out = [j]
        while len(tree.children[out[-1]]) == 1:
            out.append(tree.children[out[-1]][0])
        if len(tree.children[out[-1]]) > 1:
            undecided.append(f"[keypoints] wrist: the arm chain of {m.names[j]} branches at {m.names[out[-1]]} (a hand?): taken as the wrist")
        return out

    arms = {"left": main_chain(left_arm_root), "right": main_chain(right_arm_root)}

    def bend(chain: list[int], a: NDArray[np.float64], b: NDArray[np.float64]) -> int:
        """The chain joint nearest half-way from ``a`` to ``b`` (the knee, the elbow)."""
        def badness(j: int) -> float:
            p = tree.pos(j)
            da, db = float(np.linalg.norm(p - a)), float(np.linalg.norm(b - p))
            return abs(da / max(da + db, 1e-9) - 0.5)
        return min(chain, key=badness)

    # --- nominal pose ----------------------------------------------------------------------------
    q = pin.neutral(m)
    state_name = ""
    srdf_rel = ""
    if srdf is not None:
        srdf = srdf.resolve()
        root = ET.parse(srdf).getroot()
        states = [gs for gs in root.iter("group_state")]
        pick = next((gs for gs in states if gs.get("name") == "half_sitting"), states[0] if states else None)
        if pick is not None:
            state_name = str(pick.get("name"))
            for jt in pick.iter("joint"):
                n = jt.get("name", "")
                if n != "root_joint" and m.existJointName(n):
                    jm = m.joints[m.getJointId(n)]
                    vals = [float(v) for v in (jt.get("value") or "").split()]
                    if jm.nq == len(vals):
                        q[jm.idx_q : jm.idx_q + jm.nq] = vals
        else:
            undecided.append(f"[model] nominal_state: {srdf.name} has no group_state; the nominal pose is a drafted crouch")
    lo, hi = m.lowerPositionLimit, m.upperPositionLimit
    q_start = q.copy()  # the SRDF state (or q = 0): [nominal] lists what differs from it

    def set_joint(qv: NDArray[np.float64], j: int, v: float) -> None:
        idx = m.joints[j].idx_q
        qv[idx] = float(np.clip(v, lo[idx], hi[idx]))

    def get_joint(qv: NDArray[np.float64], j: int) -> float:
        return float(qv[m.joints[j].idx_q])

    overrides: dict[int, float] = {}
    knees = {}
    for side, chain in legs.items():
        hip_p, ankle_p = tree.pos(chain[0]), tree.pos(chain[-1])
        pitch = [j for j in chain if abs(tree.axis(j)[1]) > 0.9]  # axes along y: hip, knee, ankle pitch
        knee = bend(pitch or chain, hip_p, ankle_p)
        knees[side] = knee
        if not state_name:
            hip = next((j for j in pitch if j != knee and chain.index(j) < chain.index(knee)), None)
            # Signs from the model: the knee bends the way that takes the ankle back, the hip the way
            # that takes the knee forward.
            for j, probe, target, amount in ((knee, chain[-1], -1.0, CROUCH_KNEE_RAD), (hip, knee, 1.0, CROUCH_KNEE_RAD / 2)):
                if j is None:
                    continue
                trial = q.copy()
                set_joint(trial, j, get_joint(q, j) + 0.05)
                before = tree.pos(probe)[0]
                tree.update(trial)
                after = tree.pos(probe)[0]
                tree.update(q)
                sign = 1.0 if (after - before) * target > 0 else -1.0
                set_joint(q, j, get_joint(q, j) + sign * amount)
                overrides[j] = get_joint(q, j)
    tree.update(q)

    # Feet frames: a link named *sole* on the foot joint, else the foot link with the sole offset.
    def foot_points(j: int) -> tuple[NDArray[np.float64], bool]:
        """The foot's points, from its visual mesh where its collision geometry is contact spheres."""
        import coal

        coll, vis = tree.points(j), tree.points(j, visual=True)
        spheres = all(isinstance(go.geometry, coal.Sphere) for go in tree.coll.geometryObjects if int(go.parentJoint) == j)
        if len(vis) and (len(coll) == 0 or spheres or np.ptp(coll[:, 0]) < 0.5 * np.ptp(vis[:, 0])):
            return vis, True
        return coll, False

    from_visual: list[str] = []
    foot_spec = {}
    extra_frames: list[ExtraFrame] = []
    for side, j in (("left", left), ("right", right)):
        sole = next((n for n in tree.links_on(j) if "sole" in n.lower()), None)
        frame = sole or tree.link_of(j)
        pts, vis = foot_points(j)
        if vis:
            from_visual.append(tree.link_of(j))
            notes[f"foot_{side}"] = "its collision geometry is a few contact points: the visual mesh is used"
        foot_spec[side] = (frame, pts)

    # Flatten the soles: the two ankle joints nearest the foot with lateral and forward axes.
    for side, j in (("left", left), ("right", right)):
        chain = legs[side]
        knee_i = chain.index(knees[side])
        below = chain[knee_i + 1 :]
        pitch_j = next((k for k in reversed(below) if abs(tree.axis(k)[1]) > 0.9), None)
        roll_j = next((k for k in reversed(below) if abs(tree.axis(k)[0]) > 0.9), None)
        frame = foot_spec[side][0]
        for _ in range(30):
            tree.update(q)
            rot = np.asarray(tree.frame_pose(frame).rotation)
            # Tilt of the sole normal: its x and y components (small angles).
            err = np.array([rot[0, 2], rot[1, 2]])
            if np.abs(err).max() < 1e-5:
                break
            for k, comp in ((j_, c_) for j_, c_ in ((pitch_j, 0), (roll_j, 1)) if j_ is not None):
                trial = q.copy()
                set_joint(trial, k, get_joint(q, k) + 1e-4)
                tree.update(trial)
                d = (np.asarray(tree.frame_pose(frame).rotation)[comp, 2] - rot[comp, 2]) / 1e-4
                if abs(d) > 1e-6:
                    set_joint(q, k, get_joint(q, k) - err[comp] / d)
                    overrides[k] = get_joint(q, k)
        tree.update(q)
        rot = np.asarray(tree.frame_pose(frame).rotation)
        if np.degrees(np.arccos(np.clip(rot[2, 2], -1, 1))) > 1.0:
            undecided.append(f"[nominal] the {side} sole is {np.degrees(np.arccos(rot[2, 2])):.1f} degrees from flat: set its ankle joints")

    # Sole frames whose axes are not the base's get a frame with the base's axes at the sole.
    feet_out = {}
    for side, j in (("left", left), ("right", right)):
        frame, _ = foot_spec[side]
        pose = tree.frame_pose(frame)
        pts, _ = foot_points(j)
        local = (pts - np.asarray(pose.translation)) @ np.asarray(pose.rotation)
        if np.linalg.norm(np.asarray(pose.rotation) - np.eye(3)) > 0.05:
            name = f"wbr_sole_{side}"
            fr = ExtraFrame(name, frame, (0.0, 0.0, 0.0), _rpy_of(np.asarray(pose.rotation).T))
            extra_frames.append(fr)
            frame = name
            local = (pts - np.asarray(pose.translation)) @ np.eye(3)
            notes[f"sole_{side}"] = f"{fr.parent}'s axes are not x forward, z up: a frame with those axes on it"
        bottom = float(local[:, 2].min())
        band = local[local[:, 2] < bottom + SOLE_BAND_M]
        if len(band) < 3:
            band = local
        x0, x1 = float(band[:, 0].min()), float(band[:, 0].max())
        y0, y1 = float(band[:, 1].min()), float(band[:, 1].max())
        hl = max(0.5 * (x1 - x0) - max(SOLE_INSET_M, 0.05 * (x1 - x0)), 0.01)
        hw = max(0.5 * (y1 - y0) - max(SOLE_INSET_M, 0.05 * (y1 - y0)), 0.01)
        feet_out[side] = (frame, (0.5 * (x0 + x1), 0.5 * (y0 + y1), bottom), hl, hw, (x0, x1, y0, y1, bottom), float(local[:, 0].max()))

    # Torso frame: the chest's link (the base's when the root branches), with the base's axes.
    torso_joint = max(1, chest)
    torso_link = tree.link_of(torso_joint)
    trot = np.asarray(tree.frame_pose(torso_link).rotation)
    if np.linalg.norm(trot - np.eye(3)) > 0.05:
        extra_frames.append(ExtraFrame("wbr_torso", torso_link, (0.0, 0.0, 0.0), _rpy_of(trot.T)))
        notes["torso"] = f"{torso_link}'s axes are not x forward, y left, z up: a frame with those axes on it"
        torso_frame = "wbr_torso"
    else:
        torso_frame = torso_link
    pelvis_frame = "wbr_base" if any(abs(v) > 1e-6 for v in base_rpy) else tree.link_of(1)
    if extra_frames:
        tree = _Tree(urdf, search, base_rpy, tuple(extra_frames))
        m = tree.model
    tree.update(q)

    # --- keypoints -------------------------------------------------------------------------------
    def in_frame(frame: str, world: NDArray[np.float64]) -> tuple[float, float, float]:
        pose = tree.frame_pose(frame)
        v = np.asarray(pose.rotation).T @ (world - np.asarray(pose.translation))
        return (float(v[0]), float(v[1]), float(v[2]))

    kps: dict[str, tuple[str, tuple[float, float, float], str]] = {}
    hips = {}
    for side, chain in legs.items():
        knee = knees[side]
        above = chain[: chain.index(knee)]
        hip_j = max(above, key=lambda j: float(tree.pos(j)[2])) if above else chain[0]
        hips[side] = tree.pos(hip_j)
        kps[f"{side}_hip"] = (tree.link_of(hip_j), (0.0, 0.0, 0.0), "the highest hip joint")
        kps[f"{side}_knee"] = (tree.link_of(knee), (0.0, 0.0, 0.0), "the leg joint half-way from hip to ankle")
        kps[f"{side}_ankle"] = (tree.link_of(chain[-1]), (0.0, 0.0, 0.0), "the foot joint")
        frame, centre, hl, hw, box, front = feet_out[side]
        toe = (round(0.8 * front, 3), round(centre[1], 3), round(centre[2] + 0.015, 3))
        kps[f"{side}_toe"] = (frame, toe, "80% of the way to the front of the foot mesh, 1.5 cm up")
    hip_centre = 0.5 * (hips["left"] + hips["right"])
    kps["pelvis"] = (pelvis_frame, in_frame(pelvis_frame, hip_centre), "between the hips, like a human pelvis")
    shoulders = {}
    elbows = {}
    for side, chain in arms.items():
        shoulder_p = tree.pos(chain[0])
        wrist = chain[-1]
        elbow = bend(chain, shoulder_p, tree.pos(wrist))
        shoulders[side] = shoulder_p
        elbows[side] = elbow
        kps[f"{side}_shoulder"] = (tree.link_of(chain[0]), (0.0, 0.0, 0.0), "the first arm joint")
        kps[f"{side}_elbow"] = (tree.link_of(elbow), (0.0, 0.0, 0.0), "the arm joint half-way from shoulder to wrist")
        kps[f"{side}_wrist"] = (tree.link_of(wrist), (0.0, 0.0, 0.0), "the last joint of the arm's chain")
    shoulder_centre = 0.5 * (shoulders["left"] + shoulders["right"])
    # Head: the geometry highest up on the head chain (on the chest when the neck has no joint).
    head_joints = tree.subtree(head_root) if head_root is not None else []
    carriers = head_joints or [torso_joint]
    top_joint = max(carriers, key=lambda j: float(np.concatenate([tree.points(j), tree.points(j, True), [[0, 0, -np.inf]]])[:, 2].max()))
    pts = np.concatenate([tree.points(top_joint), tree.points(top_joint, True)])
    if len(pts) == 0 or pts[:, 2].max() < shoulder_centre[2]:
        undecided.append("[keypoints.head] no geometry above the shoulders: the head keypoint is a guess 25 cm above them")
        head_p = shoulder_centre + [0.0, 0.0, 0.25]
        neck_p = shoulder_centre + [0.0, 0.0, 0.08]
    else:
        above = pts[pts[:, 2] > shoulder_centre[2]]
        head_p = 0.5 * (above.min(axis=0) + above.max(axis=0))
        neck_p = np.array([head_p[0], head_p[1], shoulder_centre[2] + 0.4 * (head_p[2] - shoulder_centre[2])])
    head_frame = tree.link_of(top_joint) if head_joints else torso_frame
    neck_frame = tree.link_of(head_joints[0]) if head_joints else torso_frame
    kps["head"] = (head_frame, in_frame(head_frame, head_p), "the middle of the highest geometry")
    kps["neck"] = (neck_frame, in_frame(neck_frame, neck_p), "40% of the way from the shoulders up to the head")
    if not head_joints:
        notes["head"] = "the neck has no moving joint: the head and neck keypoints are on the torso"
    spine_p = hip_centre + 0.6 * (shoulder_centre - hip_centre)
    kps["spine"] = (torso_frame, in_frame(torso_frame, spine_p), "60% of the way from the hips to the shoulders")

    # --- arms clear of the body -------------------------------------------------------------------
    groups: dict[str, list[str]] = {}

    def with_geometry(joints: list[int]) -> list[str]:
        links = []
        for j in joints:
            for link in tree.links_on(j):
                fid = m.getFrameId(link)
                has = any(int(go.parentFrame) == fid for go in tree.coll.geometryObjects) or any(
                    int(go.parentFrame) == fid for go in tree.vis.geometryObjects)
                if has:
                    links.append(link)
        return links

    pelvis_joints = [1]
    for side, chain in legs.items():
        thigh = chain.index(knees[side]) - 1
        pelvis_joints += chain[: max(thigh, 0)]
        groups[f"{side}_leg"] = with_geometry(chain[max(thigh, 0) :])
    groups["pelvis"] = with_geometry(pelvis_joints)
    groups["torso"] = with_geometry(spine) if spine else []
    if not groups["torso"]:
        del groups["torso"]
    head_links = with_geometry(head_joints)
    if head_links:
        groups["head"] = head_links
    for side, chain in arms.items():
        groups[f"{side}_arm"] = with_geometry(tree.subtree(chain[0]))
    coll_links = {str(m.frames[go.parentFrame].name) for go in tree.coll.geometryObjects}
    for links in groups.values():
        for link in links:
            if link not in coll_links and link not in from_visual:
                from_visual.append(link)

    def arm_clearance(qv: NDArray[np.float64], side: str) -> float:
        tree.update(qv)
        # From the elbow down: the shoulder's links sit against the chest by construction.
        arm = np.concatenate([tree.points(j, True) for j in tree.subtree(elbows[side])] + [np.zeros((0, 3))])
        body_joints = [1, *spine, *legs["left"], *legs["right"]]
        body = np.concatenate([tree.points(j, True) for j in body_joints] + [np.zeros((0, 3))])
        if len(arm) == 0 or len(body) == 0:
            return np.inf
        arm = arm[:: max(1, len(arm) // 600)]
        body = body[:: max(1, len(body) // 3000)]
        d2 = ((arm[:, None, :] - body[None, :, :]) ** 2).sum(-1)
        return float(np.sqrt(d2.min()))

    opened = []
    for side, chain in arms.items():
        outward = 1.0 if side == "left" else -1.0
        roll = next((j for j in chain[:3] if abs(tree.axis(j)[0]) > 0.8), None)
        if roll is None:
            continue
        base_clear = arm_clearance(q, side)
        if base_clear >= ARM_CLEARANCE_M:
            continue
        trial = q.copy()
        set_joint(trial, roll, get_joint(q, roll) + 0.05)
        tree.update(trial)
        moved_out = (tree.pos(chain[-1])[1] - tree.pos(chain[0])[1]) * outward
        tree.update(q)
        sign = 1.0 if moved_out > (tree.pos(chain[-1])[1] - tree.pos(chain[0])[1]) * outward else -1.0
        for _ in range(12):
            if arm_clearance(q, side) >= ARM_CLEARANCE_M:
                break
            set_joint(q, roll, get_joint(q, roll) + sign * 0.05)
            overrides[roll] = get_joint(q, roll)
        opened.append(side)
    tree.update(q)

    # --- limits ----------------------------------------------------------------------------------
    vel = np.asarray(m.velocityLimit[6:], dtype=float)
    eff = np.asarray(m.effortLimit[6:], dtype=float)
    placeholder = bool(np.any(vel >= PLACEHOLDER_VELOCITY_RAD_S))
    missing_vel = [m.names[j] for j in range(2, m.njoints) if not vel[m.joints[j].idx_v - 6] > 0]
    if missing_vel:
        undecided.append(f"[limits] the URDF gives no velocity limit for {missing_vel}: add them to the URDF")
    if not np.all(eff > 0):
        undecided.append("[limits] some joints have no effort limit in the URDF: the torque metrics skip them")
    mass = float(pin.computeTotalMass(m))
    accel = 60.0 if mass > 50.0 else 100.0

    # --- self-collision margin from the nominal distances ------------------------------------------
    margin = _margin_for(tree, q, groups, from_visual)

    # --- write -----------------------------------------------------------------------------------
    from wbr.robot.model import robots_dir

    def rel(p: Path) -> str:
        try:
            erd = robots_dir().resolve()
            if p.is_relative_to(erd):
                return str(p.relative_to(erd))
        except RobotModelError:
            pass
        return os.path.relpath(p, out.resolve().parent)

    if srdf is not None:
        srdf_rel = rel(srdf)
    name = out.stem
    lines: list[str] = []
    lines += [
        f'description = "{name} (drafted from {urdf.name})"',
        "",
        "[model]",
        f'urdf = "{rel(urdf)}"' + ("   # relative to example-robot-data's robots/" if _in_erd(urdf) else "   # relative to this file"),
        f'srdf = "{srdf_rel}"',
        f'nominal_state = "{state_name}"' + ("   # the SRDF's group state" if state_name else "   # no SRDF state: a drafted crouch under [nominal]"),
    ]
    if package_dirs:
        dirs = [os.path.relpath(Path(d).resolve(), out.resolve().parent) for d in package_dirs]
        lines.append(f"package_dirs = [{', '.join(repr(d).replace(chr(39), chr(34)) for d in dirs)}]   # where package:// meshes resolve (relative to this file)")
    if any(abs(v) > 1e-6 for v in base_rpy):
        lines.append(f"base_rpy = {_fmt(base_rpy, 10)}   # the root link's axes are not x forward, y left, z up ({notes['side']})")
    lines += [
        f'pelvis_frame = "{pelvis_frame}"' + ("   # the new root link, x forward" if pelvis_frame == "wbr_base" else "   # the URDF's root link"),
        f'torso_frame = "{torso_frame}"' + (f"   # {notes['torso']}" if "torso" in notes else "   # the link at the top of the spine chain"),
        f"collision_from_visual = {_quoted(from_visual)}" + ("   # links with visual meshes and no collision geometry (or feet with only contact points)" if from_visual else ""),
        "",
    ]
    for fr in extra_frames:
        lines += [f"[frames.{fr.name}]", f'parent = "{fr.parent}"', f"rpy = {_fmt(fr.rpy, 10)}", ""]
    lines.append("[nominal]" + ("   # overrides of the SRDF state (rad)" if state_name else "   # a slight crouch (rad)"))
    if not state_name:
        lines.append(f"# Knees bent {CROUCH_KNEE_RAD} rad, hips half that; ankles turned so the soles are flat.")
    if opened:
        lines.append(f"# Shoulders opened until the arms clear the body by {100 * ARM_CLEARANCE_M:.0f} cm ({', '.join(opened)}).")
    for j in sorted(overrides):
        if abs(overrides[j] - q_start[m.joints[j].idx_q]) > 1e-4:
            lines.append(f"{m.names[j]} = {overrides[j]:.4f}")
    lines += ["", "# Canonical joint -> robot frame (+ offset in that frame, metres).", "[keypoints]"]
    for kp in ("pelvis", "left_hip", "left_knee", "left_ankle", "left_toe", "right_hip", "right_knee", "right_ankle",
               "right_toe", "spine", "neck", "head", "left_shoulder", "left_elbow", "left_wrist", "right_shoulder",
               "right_elbow", "right_wrist"):
        frame, off, why = kps[kp]
        off_s = f", offset = {_fmt(off)}" if any(abs(v) > 1e-4 for v in off) else ""
        lines.append(f'{kp} = {{ frame = "{frame}"{off_s} }}   # {why}')
    lines.append("")
    for side in ("left", "right"):
        frame, centre, hl, hw, box, _ = feet_out[side]
        x0, x1, y0, y1, bottom = box
        src = "visual" if tree.link_of(left if side == "left" else right) in from_visual else "collision"
        lines += [
            f"# The foot's {src} mesh underside spans x {x0:.3f}..{x1:.3f}, y {y0:.3f}..{y1:.3f} at z = {bottom:.3f}",
            "# in the sole frame; the rectangle is inset.",
            f"[feet.{side}]",
            f'frame = "{frame}"',
            f"sole_offset = {_fmt(centre)}",
            f"half_length = {hl:.3f}",
            f"half_width = {hw:.3f}",
            "",
        ]
    lines.append(_WEIGHTS)
    lines.append("[limits]")
    if placeholder:
        lines.append(f"# The URDF gives velocity limits of {vel.max():g} rad/s, placeholders: capped (an assumption;")
        lines.append("# set the actuators' rated speeds).")
        lines.append(f"velocity_cap_rad_s = {DRAFT_VELOCITY_CAP_RAD_S}")
        undecided.append(f"[limits] velocity_cap_rad_s: the URDF's {vel.max():g} rad/s look like placeholders; capped at {DRAFT_VELOCITY_CAP_RAD_S} (an assumption)")
    lines.append(f"# No acceleration limits in a URDF; {accel:g} rad/s^2 for a {mass:.0f} kg robot (an assumption).")
    lines.append(f"acceleration_rad_s2 = {accel}")
    lines += ["", "[self_collision]", "trigger_distance_m = 0.08"]
    if margin < 0.005:
        lines.append("# Some hulls sit close at rest: a smaller margin keeps those pairs checked by the solver")
        lines.append("# (a pair closer than margin + 2 mm at rest counts as a structural overlap).")
    lines.append(f"margin_m = {margin:.3f}")
    lines.append("pairs = [")
    for a, b, why in PAIRS:
        if a in groups and b in groups and groups[a] and groups[b]:
            lines.append(f'  ["{a}", "{b}"],' + (f"   # {why}" if why else ""))
    lines += ["]", "", "[self_collision.groups]"]
    for g in ("pelvis", "torso", "head", "left_arm", "right_arm", "left_leg", "right_leg"):
        if groups.get(g):
            lines.append(f"{g} = {_quoted(groups[g])}")
    head = [
        f"# {name}: drafted by `wbr robots init` from {urdf.name} (review every commented choice).",
        "# Every key is documented in README.md, \"Adding a robot\".",
    ]
    if undecided:
        head += ["# Not decided from the model (see the keys named):"] + [f"#   - {u}" for u in undecided]
    text = "\n".join(head + lines) + "\n"
    return Draft(text, tuple(undecided))


def _in_erd(path: Path) -> bool:
    from wbr.robot.model import robots_dir

    try:
        return path.is_relative_to(robots_dir().resolve())
    except RobotModelError:
        return False


def _quoted(names: list[str]) -> str:
    return "[" + ", ".join(f'"{n}"' for n in names) + "]"


def _margin_for(tree: _Tree, q: NDArray[np.float64], groups: dict[str, list[str]], from_visual: list[str]) -> float:
    """The self-collision margin (m): 5 mm, less where grouped hulls sit closer than 7 mm at rest.

    The evaluation checks every pair at least 1 mm apart at rest; the solver takes a pair closer
    than margin + 2 mm for a structural overlap: the margin keeps such pairs below that.
    """
    import coal

    m = tree.model
    links = {link for ls in groups.values() for link in ls}
    shapes = []
    for gm, visual in ((tree.coll, False), (tree.vis, True)):
        for go in gm.geometryObjects:
            link = str(m.frames[go.parentFrame].name)
            if link not in links or (visual != (link in from_visual)):
                continue
            g = go.geometry
            if isinstance(g, coal.BVHModelBase):
                g.buildConvexHull(True, "Qt")
                g = g.convex
            shapes.append((int(go.parentJoint), g, tree.data.oMi[int(go.parentJoint)] * go.placement))
    parents = m.parents
    closest = np.inf
    for i in range(len(shapes)):
        for k in range(i + 1, len(shapes)):
            ji, jk = shapes[i][0], shapes[k][0]
            if ji == jk or parents[ji] == jk or parents[jk] == ji:
                continue
            res = coal.DistanceResult()
            d = coal.distance(shapes[i][1], coal.Transform3s(shapes[i][2]), shapes[k][1], coal.Transform3s(shapes[k][2]),
                              coal.DistanceRequest(), res)
            if d >= 1e-3:
                closest = min(closest, float(d))
    if closest >= 0.0075:
        return 0.005
    return float(max(0.001, np.floor((closest - 0.0022) * 1000.0) / 1000.0))
