"""Validate a robot's problem file against its model: ``wbr robots check problems/<robot>.toml``.

Each finding names the problem-file key it is about and what was found. Errors make the file
unusable or its results wrong (a frame that does not exist, a nominal pose with a foot tilted or a
knee on the floor, a capsule that does not contain its hull); warnings are what the evaluation
would see that the solver does not (a link with visual meshes and no collision geometry, a pair
the evaluation checks that no collision group pair covers).
"""

from __future__ import annotations

import logging
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import numpy as np

from wbr.errors import ProblemFileError, RobotModelError, UnknownRobotError
from wbr.geometry.shapes import placed_points
from wbr.skeleton import CANONICAL_JOINTS

log = logging.getLogger(__name__)

#: A sole counts as flat when its normal is within this of the vertical (rad) ...
FLAT_TOL_RAD = np.radians(1.0)
#: ... and level when the two soles' heights differ by less than this (m).
LEVEL_TOL_M = 0.001
#: At the nominal pose no body but the feet may come within this of the ground (m): the metrics'
#: contact band.
GROUND_BAND_M = 0.01
#: A foot's lowest point may sit this far from the ground at the nominal pose (m).
FOOT_GROUND_TOL_M = 0.003
#: The evaluation checks pairs this far apart or more at the nominal pose (m; ``metrics.geometry``).
EVAL_REST_M = 1e-3


@dataclass(frozen=True)
class Finding:
    """One result: ``level`` "error" or "warning", the problem-file ``key`` it is about, the message."""

    level: str
    key: str
    message: str

    def __str__(self) -> str:
        return f"{self.level}: {self.key}: {self.message}"


@dataclass(frozen=True)
class CheckReport:
    """Everything ``check_problem`` found about one problem file.

    Attributes:
        path: the problem file.
        findings: errors and warnings, in the order checked.
        dof: actuated joints (0 if the model did not load).
        height_m: nominal standing height, highest collision point (m; NaN if not loaded).
        mass_kg: total mass (kg; NaN if not loaded).
        source: where the URDF came from (example-robot-data path or file path).
    """

    path: Path
    findings: tuple[Finding, ...] = field(default=())
    dof: int = 0
    height_m: float = float("nan")
    mass_kg: float = float("nan")
    source: str = ""

    @property
    def ok(self) -> bool:
        """No errors (warnings allowed)."""
        return not any(f.level == "error" for f in self.findings)

    @property
    def errors(self) -> tuple[Finding, ...]:
        return tuple(f for f in self.findings if f.level == "error")

    @property
    def warnings(self) -> tuple[Finding, ...]:
        return tuple(f for f in self.findings if f.level == "warning")


class _Findings:
    def __init__(self) -> None:
        self.items: list[Finding] = []

    def error(self, key: str, message: str) -> None:
        self.items.append(Finding("error", key, message))

    def warn(self, key: str, message: str) -> None:
        self.items.append(Finding("warning", key, message))


def check_problem(robot: str, package_dirs: tuple[str, ...] = ()) -> CheckReport:
    """Load ``robot`` (name or TOML path) and validate it; never raises for a bad file.

    Args:
        robot: robot name or problem TOML path.
        package_dirs: extra directories for ``package://`` meshes (``--package-dir``).
    """
    import pinocchio as pin

    from wbr.robot.model import load_robot
    from wbr.robot.problem import load_problem, resolve_problem_path
    from wbr.robot.urdf import model_urdf

    out = _Findings()
    try:
        path = resolve_problem_path(robot)
    except UnknownRobotError as exc:
        out.error("file", str(exc))
        return CheckReport(Path(robot), tuple(out.items))
    try:
        problem = load_problem(str(path))
    except ProblemFileError as exc:
        out.error(_key_of(str(exc)), str(exc))
        return CheckReport(path, tuple(out.items))
    try:
        urdf = model_urdf(problem, package_dirs)
        model = pin.buildModelFromUrdf(str(urdf), pin.JointModelFreeFlyer())
    except (RobotModelError, ValueError, RuntimeError) as exc:
        out.error("[model] urdf", str(exc))
        return CheckReport(path, tuple(out.items))
    _check_names(problem, model, out)
    if out.items:
        return CheckReport(path, tuple(out.items), dof=model.nv - 6)
    try:
        rm = load_robot(str(path), package_dirs)
    except (RobotModelError, ProblemFileError, ValueError, RuntimeError) as exc:
        out.error(_key_of(str(exc)), str(exc))
        return CheckReport(path, tuple(out.items), dof=model.nv - 6)
    _check_limits(rm, out)
    height = _check_nominal(rm, out)
    _check_collision_coverage(rm, out)
    _check_bounding_shapes(rm, out)
    source = problem.urdf
    return CheckReport(
        path, tuple(out.items), dof=len(rm.joint_names), height_m=height,
        mass_kg=float(pin.computeTotalMass(rm.model)), source=source,
    )


def _key_of(message: str) -> str:
    """The ``[table]`` a loader message names, else "file"."""
    start = message.find(" [")
    end = message.find("]", start)
    return message[start + 1 : end + 1] if start >= 0 and end > start else "file"


def _check_names(problem: Any, model: Any, out: _Findings) -> None:
    """Every frame, link and joint the problem file names exists in the URDF."""
    names = {j.name for j in problem.keypoints}
    missing = [j for j in CANONICAL_JOINTS if j not in names]
    if missing:
        out.error("[keypoints]", f"missing canonical joint(s) {missing}")
    for kp in problem.keypoints:
        if not model.existFrame(kp.frame):
            out.error(f"[keypoints.{kp.name}] frame", f"'{kp.frame}' is not a frame of the URDF")
    for side, foot in zip(("left", "right"), problem.feet):
        if not model.existFrame(foot.frame):
            out.error(f"[feet.{side}] frame", f"'{foot.frame}' is not a frame of the URDF")
        if not (foot.half_length > 0 and foot.half_width > 0):
            out.error(f"[feet.{side}]", f"half_length and half_width must be > 0, found {foot.half_length}, {foot.half_width}")
    for key, frame in (("[model] pelvis_frame", problem.pelvis_frame), ("[model] torso_frame", problem.torso_frame)):
        if not model.existFrame(frame):
            out.error(key, f"'{frame}' is not a frame of the URDF")
    for gname, links in problem.collision_groups.items():
        for link in links:
            if not model.existFrame(link):
                out.error(f"[self_collision.groups.{gname}]", f"link '{link}' is not in the URDF")
    for link in problem.collision_from_visual:
        if not model.existFrame(link):
            out.error("[model] collision_from_visual", f"link '{link}' is not in the URDF")
    for joint in problem.nominal_joints:
        if not model.existJointName(joint):
            out.error(f"[nominal] {joint}", "not a joint of the URDF")


def _check_limits(rm: Any, out: _Findings) -> None:
    """Position, velocity and effort limits present and sane for every actuated joint."""
    m = rm.model
    lo, hi = rm.lower, rm.upper
    vel = rm.velocity_limit
    eff = np.asarray(m.effortLimit[6:], dtype=float)
    for i, name in enumerate(rm.joint_names):
        if not (np.isfinite(lo[i]) and np.isfinite(hi[i]) and lo[i] < hi[i]):
            out.error(f"URDF joint '{name}' <limit lower/upper>", f"missing or empty range [{lo[i]}, {hi[i]}] rad")
        if not (np.isfinite(vel[i]) and vel[i] > 0):
            out.error(f"URDF joint '{name}' <limit velocity>", f"missing or not > 0 (found {vel[i]}); "
                      "set it in the URDF or cap it with [limits] velocity_cap_rad_s")
        if not (np.isfinite(eff[i]) and eff[i] > 0):
            out.warn(f"URDF joint '{name}' <limit effort>", f"missing or not > 0 (found {eff[i]}): the torque metrics skip it")
    if not rm.problem.acceleration_limit_rad_s2 > 0:
        out.error("[limits] acceleration_rad_s2", f"must be > 0, found {rm.problem.acceleration_limit_rad_s2}")


def _check_nominal(rm: Any, out: _Findings) -> float:
    """Feet flat and level, nothing else near the ground, the solver's frames with the expected axes.

    Returns the nominal height (highest collision point, m).
    """
    import pinocchio as pin

    from wbr.metrics.geometry import robot_geometry

    m, q, problem = rm.model, rm.q_nominal, rm.problem
    data = m.createData()
    pin.framesForwardKinematics(m, data, q)
    for lim_name, bad in (("lower", q[7:] < rm.lower - 1e-9), ("upper", q[7:] > rm.upper + 1e-9)):
        for name in np.asarray(rm.joint_names)[bad]:
            out.error(f"[nominal] {name}", f"beyond its {lim_name} limit")
    sole_z = []
    for side, foot in zip(("left", "right"), problem.feet):
        pose = data.oMf[m.getFrameId(foot.frame)]
        tilt = float(np.arccos(np.clip(pose.rotation[2, 2], -1.0, 1.0)))
        if tilt > FLAT_TOL_RAD:
            out.error(f"[feet.{side}] frame / [nominal]", f"sole '{foot.frame}' tilted {np.degrees(tilt):.1f} degrees "
                      "from flat at the nominal pose (its z axis must point up; adjust the ankles in [nominal])")
        sole_z.append(float(pose.act(np.asarray(foot.sole_offset))[2]))
    if abs(sole_z[0] - sole_z[1]) > LEVEL_TOL_M:
        out.error("[feet] / [nominal]", f"soles not level at the nominal pose: left at {sole_z[0]:+.4f} m, right at {sole_z[1]:+.4f} m")
    geom = robot_geometry(rm)
    gdata = pin.GeometryData(rm.collision_model)
    pin.updateGeometryPlacements(m, data, rm.collision_model, gdata, q)
    feet = {i for members in geom.feet for i in members}
    top = -np.inf
    for i, go in enumerate(rm.collision_model.geometryObjects):
        pts = placed_points(go.geometry, gdata.oMg[i])
        low = float(pts[:, 2].min())
        top = max(top, float(pts[:, 2].max()))
        link = str(m.frames[go.parentFrame].name)
        if i in feet:
            if abs(low) > FOOT_GROUND_TOL_M:
                out.error("[feet] / [nominal]", f"foot geometry '{go.name}' ({link}) lowest point at {low:+.4f} m at the "
                          "nominal pose (the soles stand on z = 0: is sole_offset at the underside of the foot?)")
        elif low < GROUND_BAND_M:
            out.error("[nominal]", f"'{go.name}' ({link}) comes to {low:+.4f} m of the ground at the nominal pose: "
                      "only the soles may touch it")
    # The solver's orientation targets use x forward, y left, z up for the pelvis and torso frames.
    base = data.oMf[m.getFrameId(problem.pelvis_frame)].rotation
    kp = {k.name: data.oMf[m.getFrameId(k.frame)].act(np.asarray(k.offset)) for k in problem.keypoints}
    left = kp["left_hip"] - kp["right_hip"]
    forward = 0.5 * (kp["left_toe"] + kp["right_toe"] - kp["left_ankle"] - kp["right_ankle"])
    if left @ base[:, 1] <= 0:
        out.error("[model] pelvis_frame / base_rpy", f"the left hip is on the -y side of '{problem.pelvis_frame}' "
                  "(its axes must be x forward, y left, z up: turn the base with [model] base_rpy, or swap left/right keypoints)")
    if forward @ base[:, 0] <= 0:
        out.error("[model] pelvis_frame / base_rpy", f"the toes point along -x of '{problem.pelvis_frame}' "
                  "(its x axis must point forward: [model] base_rpy = [0, 0, 3.14159] turns it)")
    if base[2, 2] < np.cos(np.radians(20.0)):
        out.error("[model] pelvis_frame", f"'{problem.pelvis_frame}' z axis is {np.degrees(np.arccos(np.clip(base[2, 2], -1, 1))):.0f} "
                  "degrees from vertical at the nominal pose (expected up)")
    torso = data.oMf[m.getFrameId(problem.torso_frame)].rotation
    if torso[2, 2] < np.cos(np.radians(30.0)) or torso[:, 0] @ base[:, 0] < np.cos(np.radians(30.0)):
        out.error("[model] torso_frame", f"'{problem.torso_frame}' axes are not x forward, z up at the nominal pose "
                  "(add a frame with those axes under [frames.<name>] and name it here)")
    if kp["head"][2] <= kp["pelvis"][2]:
        out.error("[keypoints.head]", "the head keypoint is not above the pelvis at the nominal pose")
    return float(top)


def _check_collision_coverage(rm: Any, out: _Findings) -> None:
    """Links the evaluation sees and the solver does not: no collision geometry, or no group pair."""
    import pinocchio as pin

    from wbr.robot.urdf import visual_geometry
    from wbr.solve.collision_model import REST_SLACK_M

    m, coll, problem = rm.model, rm.collision_model, rm.problem
    with_coll = {str(m.frames[go.parentFrame].name) for go in coll.geometryObjects}
    try:
        vis = visual_geometry(rm)
        with_vis = {str(m.frames[go.parentFrame].name) for go in vis.geometryObjects}
    except RobotModelError as exc:
        out.warn("[model] urdf", f"visual meshes not loaded ({exc})")
        with_vis = set()
    bare = sorted(with_vis - with_coll)
    if bare:
        out.warn("[model] collision_from_visual", f"links with visual meshes and no collision geometry: {bare} "
                 "(nothing keeps them apart; list those that can touch another link)")
    grouped = {link for links in problem.collision_groups.values() for link in links}
    for gname, links in problem.collision_groups.items():
        for link in links:
            if link not in with_coll:
                out.warn(f"[self_collision.groups.{gname}]", f"link '{link}' has no collision geometry")
    # Pairs the evaluation checks (apart at rest) that the solver prunes or has no group pair for.
    group_of = {link: g for g, links in problem.collision_groups.items() for link in links}
    paired = {frozenset(p) for p in problem.collision_pairs}
    data = m.createData()
    gdata = pin.GeometryData(coll)
    pin.computeDistances(m, data, coll, gdata, rm.q_nominal)
    unpaired, pruned = [], []
    for cp, res in zip(coll.collisionPairs, gdata.distanceResults):
        if res.min_distance < EVAL_REST_M:
            continue
        la = str(m.frames[coll.geometryObjects[cp.first].parentFrame].name)
        lb = str(m.frames[coll.geometryObjects[cp.second].parentFrame].name)
        ga, gb = group_of.get(la), group_of.get(lb)
        if ga is None or gb is None or frozenset((ga, gb)) not in paired:
            if res.min_distance < 0.05:
                unpaired.append(f"{la}/{lb} {1000 * res.min_distance:.0f} mm")
        elif res.min_distance <= problem.margin_m + REST_SLACK_M:
            pruned.append(f"{la}/{lb} {1000 * res.min_distance:.1f} mm")
    if pruned:
        out.warn("[self_collision] margin_m / [nominal]", f"pairs {1000 * EVAL_REST_M:.0f} mm to "
                 f"{1000 * (problem.margin_m + REST_SLACK_M):.0f} mm apart at the nominal pose: the evaluation checks them, "
                 f"the solver takes them for structural overlaps: {pruned} (open the nominal pose or lower margin_m)")
    if unpaired:
        out.warn("[self_collision] pairs", f"pairs within 5 cm at the nominal pose that no group pair covers "
                 f"(ungrouped links are kept above the ground only): {unpaired}")
    del grouped


def _check_bounding_shapes(rm: Any, out: _Findings) -> None:
    """Every collision hull lies inside the solver's shapes on its joint (capsules contain hulls)."""
    import coal

    from wbr.solve.collision_model import GROUND_NAME, SWING_FLOOR_NAME, build_solver_collision_model
    from wbr.solve.placo_robot import make_placo_robot

    placo_robot = make_placo_robot(rm)
    build_solver_collision_model(rm, placo_robot, rm.problem.margin_m)
    dst = placo_robot.collision_model
    by_joint: dict[int, list[Any]] = {}
    for go in dst.geometryObjects:
        if go.name in (GROUND_NAME, SWING_FLOOR_NAME) or go.name.startswith("wbr_corner"):
            continue
        by_joint.setdefault(int(go.parentJoint), []).append(go)
    m = rm.model
    for go in rm.collision_model.geometryObjects:
        # Joint indices agree: the placo model has the same joints (only fixed frames added).
        pts = placed_points(go.geometry, go.placement)
        inside = np.zeros(len(pts), dtype=bool)
        for shape in by_joint.get(int(go.parentJoint), []):
            local = (pts - np.asarray(shape.placement.translation)) @ np.asarray(shape.placement.rotation)
            g = shape.geometry
            if isinstance(g, coal.Capsule):
                z = np.clip(local[:, 2], -g.halfLength, g.halfLength)
                d = np.linalg.norm(local - np.c_[np.zeros((len(z), 2)), z], axis=1)
                inside |= d <= g.radius + 1e-6
            else:  # a hull (feet, bodies the solver keeps as hulls): built from these very points
                inside |= True
        if not inside.all():
            link = str(m.frames[go.parentFrame].name)
            out.error("[self_collision.groups]", f"the solver's shape for '{link}' leaves {int((~inside).sum())} of "
                      f"{len(pts)} hull points of '{go.name}' outside")
