"""Load a real robot model (pinocchio, with its collision geometry) from example-robot-data.

``package://`` URIs are resolved against the installed example-robot-data package, found on
``sys.path`` (its cmeel prefix) or in ``$EXAMPLE_ROBOT_DATA_DIR``; no machine path is hard-coded.
"""

from __future__ import annotations

import functools
import logging
import os
import sys
import xml.etree.ElementTree as ET
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import numpy as np
from numpy.typing import NDArray

from wbr.errors import RobotModelError
from wbr.robot.problem import Problem, load_problem
from wbr.robot.typing import GeometryModel, GeometryObject, PinModel

log = logging.getLogger(__name__)


@functools.lru_cache(maxsize=1)
def erd_share_dir() -> Path:
    """The directory holding ``example-robot-data/robots`` (what ``package://`` resolves against)."""
    env = os.environ.get("EXAMPLE_ROBOT_DATA_DIR")
    candidates = [Path(env)] if env else []
    for entry in sys.path:
        if entry:
            candidates.append(Path(entry) / "cmeel.prefix" / "share")
    candidates.append(Path(sys.prefix) / "share")
    for c in candidates:
        if (c / "example-robot-data" / "robots").is_dir():
            return c
    raise RobotModelError(
        "example-robot-data not found: install it (pip install example-robot-data) or set "
        "EXAMPLE_ROBOT_DATA_DIR to the directory that contains example-robot-data/robots"
    )


def robots_dir() -> Path:
    """example-robot-data's ``robots/`` directory."""
    return erd_share_dir() / "example-robot-data" / "robots"


def resolved_urdf_text(urdf_path: Path) -> str:
    """URDF text with every ``package://`` URI replaced by an absolute path."""
    share = str(erd_share_dir())
    return urdf_path.read_text().replace("package://", share + "/")


@dataclass(frozen=True)
class RobotModel:
    """A robot's kinematic model, collision geometry and nominal pose.

    Attributes:
        problem: the robot's problem file.
        urdf_path: absolute URDF path.
        model: pinocchio Model with a free-flyer root (nq = 7 + n, nv = 6 + n).
        collision_model: pinocchio GeometryModel; meshes replaced by their convex hulls, the links
            of ``problem.collision_from_visual`` given their visual meshes; collision pairs are the
            non-adjacent link pairs not disabled by the SRDF and not touching in the nominal pose.
        joint_names: (n,) actuated joint names in configuration order.
        q_nominal: (nq,) nominal configuration, feet on the ground (z = 0).
        collision_key: the cache key of ``collision_model`` (``wbr.robot.cache``; what the
            solver's own collision model is keyed on); "" when the cache is disabled.
    """

    problem: Problem
    urdf_path: Path
    model: PinModel
    collision_model: GeometryModel
    joint_names: tuple[str, ...]
    q_nominal: NDArray[np.float64]
    collision_key: str = ""

    @property
    def name(self) -> str:
        """Robot name."""
        return self.problem.name

    @property
    def lower(self) -> NDArray[np.float64]:
        """(n,) lower joint limits (rad)."""
        return np.asarray(self.model.lowerPositionLimit[7:], dtype=np.float64)

    @property
    def upper(self) -> NDArray[np.float64]:
        """(n,) upper joint limits (rad)."""
        return np.asarray(self.model.upperPositionLimit[7:], dtype=np.float64)

    @property
    def velocity_limit(self) -> NDArray[np.float64]:
        """(n,) joint velocity limits (rad/s) from the URDF."""
        return np.asarray(self.model.velocityLimit[6:], dtype=np.float64)

    def q_from(self, root_pos: NDArray, root_quat_xyzw: NDArray, dof_pos: NDArray) -> NDArray[np.float64]:
        """Configuration(s) from root position (.., 3), quaternion xyzw (.., 4), joints (.., n)."""
        return np.concatenate([root_pos, root_quat_xyzw, dof_pos], axis=-1).astype(np.float64)

    def height_m(self) -> float:
        """Standing height in the nominal pose: highest visual-free keypoint estimate (head keypoint z)."""
        import pinocchio as pin

        data = self.model.createData()
        pin.framesForwardKinematics(self.model, data, self.q_nominal)
        kp = self.problem.keypoint("head")
        fid = self.model.getFrameId(kp.frame)
        return float(data.oMf[fid].act(np.asarray(kp.offset))[2])


def _srdf_disabled_pairs(srdf: Path) -> set[frozenset[str]]:
    root = ET.parse(srdf).getroot()
    return {frozenset((e.get("link1", ""), e.get("link2", ""))) for e in root.iter("disable_collisions")}


def _srdf_state(srdf: Path, state: str) -> dict[str, list[float]]:
    root = ET.parse(srdf).getroot()
    for gs in root.iter("group_state"):
        if gs.get("name") == state:
            return {j.get("name", ""): [float(x) for x in (j.get("value") or "").split()] for j in gs.iter("joint")}
    raise RobotModelError(f"{srdf}: no group_state named '{state}'")


def _convex(geom: Any) -> Any:
    import coal

    if isinstance(geom, coal.BVHModelBase):
        geom.buildConvexHull(True, "Qt")
        return geom.convex
    return geom


def _link_of_geometry(model: PinModel, go: GeometryObject) -> str:
    return str(model.frames[go.parentFrame].name)


@functools.lru_cache(maxsize=8)
def load_robot(robot: str, package_dirs: tuple[str, ...] = ()) -> RobotModel:
    """Load the robot named ``robot`` (or a problem TOML path). Cached per process.

    Args:
        robot: robot name or problem TOML path.
        package_dirs: directories searched first for ``package://`` meshes (see ``wbr.robot.urdf``).

    Raises:
        UnknownRobotError, ProblemFileError: see ``load_problem``.
        RobotModelError: the URDF, SRDF, a mesh or a frame named in the problem file is missing.
    """
    import pinocchio as pin

    from wbr.robot.urdf import model_srdf, model_urdf, package_search_path

    problem = load_problem(robot)
    urdf = model_urdf(problem, package_dirs)
    model = pin.buildModelFromUrdf(str(urdf), pin.JointModelFreeFlyer())
    if problem.velocity_cap_rad_s is not None:
        model.velocityLimit[6:] = np.minimum(model.velocityLimit[6:], problem.velocity_cap_rad_s)
    mesh_dirs = [str(d) for d in package_search_path(problem, package_dirs)]
    for kp in problem.keypoints:
        if not model.existFrame(kp.frame):
            raise RobotModelError(f"{problem.path} [keypoints.{kp.name}]: frame '{kp.frame}' not in {urdf.name}")
    for foot in problem.feet:
        if not model.existFrame(foot.frame):
            raise RobotModelError(f"{problem.path} [feet]: frame '{foot.frame}' not in {urdf.name}")
    for name, links in problem.collision_groups.items():
        for link in links:
            if not model.existFrame(link):
                raise RobotModelError(f"{problem.path} [self_collision.groups.{name}]: link '{link}' not in {urdf.name}")
    srdf = model_srdf(problem)
    q = _nominal_configuration(problem, urdf, model, srdf)
    coll, key = _collision_model(problem, urdf, model, q, srdf, mesh_dirs)
    joint_names = tuple(model.names[j] for j in range(2, model.njoints))
    if any(model.joints[j].nq != 1 for j in range(2, model.njoints)):
        raise RobotModelError(f"{urdf}: only 1-DoF actuated joints are supported")
    log.info("loaded %s: %d joints, %d collision pairs", problem.name, len(joint_names), len(coll.collisionPairs))
    return RobotModel(problem, urdf, model, coll, joint_names, q, key)


def _nominal_configuration(problem: Problem, urdf: Path, model: PinModel, srdf: Path | None) -> NDArray[np.float64]:
    """(nq,) the problem's nominal pose (SRDF state, then ``[nominal]``), soles on z = 0."""
    import pinocchio as pin

    q = pin.neutral(model)
    if srdf is not None and problem.nominal_state:
        for jname, vals in _srdf_state(srdf, problem.nominal_state).items():
            if model.existJointName(jname):
                j = model.joints[model.getJointId(jname)]
                if j.nq == len(vals) and jname != "root_joint":
                    q[j.idx_q : j.idx_q + j.nq] = vals
    for jname, val in problem.nominal_joints.items():
        if not model.existJointName(jname):
            raise RobotModelError(f"{problem.path} [nominal]: joint '{jname}' not in {urdf.name}")
        q[model.joints[model.getJointId(jname)].idx_q] = val
    q[3:7] = [0.0, 0.0, 0.0, 1.0]
    data = model.createData()
    # Put the soles on the ground.
    pin.framesForwardKinematics(model, data, q)
    sole_z = [data.oMf[model.getFrameId(f.frame)].act(np.asarray(f.sole_offset))[2] for f in problem.feet]
    q[2] -= float(np.mean(sole_z))
    return q


#: The cache entries of ``_collision_model`` (a directory of the cache, ``wbr.robot.cache``).
COLLISION_CACHE = "collision"


def _mesh_elements(urdf: Path, visual: bool) -> list[str]:
    """The mesh URIs of every link's ``<collision>`` (and ``<visual>``, with ``visual``), in order."""
    root = ET.parse(urdf).getroot()
    kinds = ("collision", "visual") if visual else ("collision",)
    return [str(m.get("filename", "")) for link in root.iter("link") for kind in kinds for el in link.iter(kind) for m in el.iter("mesh")]


def _collision_key(problem: Problem, urdf: Path, srdf: Path | None, mesh_dirs: list[str]) -> tuple[str, set[Path]]:
    """The cache key of the collision model (everything ``_build_collision_model`` reads) and the
    mesh files it covers."""
    import coal
    import pinocchio as pin

    from wbr.robot import urdf as urdf_module
    from wbr.robot.cache import digest, source_parts
    from wbr.robot.urdf import resolve_mesh_uri

    parts: list[tuple[str, bytes]] = source_parts(sys.modules[__name__], urdf_module) + [
        ("libraries", f"pinocchio {pin.__version__} coal {coal.__version__}".encode()),
        ("problem", problem.path.read_bytes()),
        ("urdf", urdf.read_bytes()),
        ("srdf", srdf.read_bytes() if srdf is not None else b""),
        ("mesh_dirs", "\n".join(mesh_dirs).encode()),
    ]
    search = tuple(Path(d) for d in mesh_dirs)
    meshes: set[Path] = set()
    for uri in _mesh_elements(urdf, visual=bool(problem.collision_from_visual)):
        found = resolve_mesh_uri(uri, urdf.parent, search)
        parts.append(("mesh " + uri, str(found).encode() + b"\0" + (found.read_bytes() if found is not None else b"")))
        if found is not None:
            meshes.add(found.resolve())
    return digest(parts), meshes


def _collision_model(
    problem: Problem, urdf: Path, model: PinModel, q: NDArray[np.float64], srdf: Path | None, mesh_dirs: list[str]
) -> tuple[GeometryModel, str]:
    """The convex-hull collision model with its pairs, and its cache key ("" when the cache is
    disabled): from the cache (``wbr.robot.cache``) when it holds one built from the same inputs,
    else built and stored."""
    from wbr.robot.cache import cache_dir, load_geometry, save_geometry

    if cache_dir() is None:
        return _build_collision_model(problem, urdf, model, q, srdf, mesh_dirs)[0], ""
    key, hashed = _collision_key(problem, urdf, srdf, mesh_dirs)
    cached = load_geometry(COLLISION_CACHE, problem.name, key)
    if cached is not None:
        return cached, key
    coll, read = _build_collision_model(problem, urdf, model, q, srdf, mesh_dirs)
    # The key must cover every file the build read: one it did not (resolved some other way
    # than ``resolve_mesh_uri``) could change without changing the key, so nothing is stored.
    unkeyed = read - hashed
    if unkeyed:
        log.warning("collision model of %s not cached: meshes outside its key: %s", problem.name, sorted(map(str, unkeyed)))
        return coll, ""
    save_geometry(COLLISION_CACHE, problem.name, key, coll)
    return coll, key


def _build_collision_model(
    problem: Problem, urdf: Path, model: PinModel, q: NDArray[np.float64], srdf: Path | None, mesh_dirs: list[str]
) -> tuple[GeometryModel, set[Path]]:
    """The collision model (see ``RobotModel.collision_model``) and the mesh files it read."""
    import pinocchio as pin

    def files(geom: GeometryModel) -> set[Path]:
        return {Path(go.meshPath).resolve() for go in geom.geometryObjects if Path(go.meshPath).is_file()}

    coll = pin.buildGeomFromUrdf(model, str(urdf), pin.GeometryType.COLLISION, package_dirs=mesh_dirs)
    read = files(coll)
    if problem.collision_from_visual:
        vis = pin.buildGeomFromUrdf(model, str(urdf), pin.GeometryType.VISUAL, package_dirs=mesh_dirs)
        read |= files(vis)
        swap = set(problem.collision_from_visual)
        kept = pin.GeometryModel()
        for go in coll.geometryObjects:
            if _link_of_geometry(model, go) not in swap:
                kept.addGeometryObject(go)
        for go in vis.geometryObjects:
            if _link_of_geometry(model, go) in swap:
                kept.addGeometryObject(go)
        coll = kept
    for go in coll.geometryObjects:
        go.geometry = _convex(go.geometry)
    _set_collision_pairs(model, coll, q, srdf)
    return coll, read


def _set_collision_pairs(model: PinModel, coll: GeometryModel, q: NDArray[np.float64], srdf: Path | None) -> None:
    import pinocchio as pin

    disabled = _srdf_disabled_pairs(srdf) if srdf is not None else set()
    # Adjacent: links whose joints are parent and child (or the same joint).
    def joint_of(go: GeometryObject) -> int:
        return int(go.parentJoint)

    n = len(coll.geometryObjects)
    objs = coll.geometryObjects
    for i in range(n):
        for k in range(i + 1, n):
            ji, jk = joint_of(objs[i]), joint_of(objs[k])
            if ji == jk or model.parents[ji] == jk or model.parents[jk] == ji:
                continue
            li, lk = _link_of_geometry(model, objs[i]), _link_of_geometry(model, objs[k])
            if frozenset((li, lk)) in disabled:
                continue
            coll.addCollisionPair(pin.CollisionPair(i, k))
    # Pairs already touching in the nominal pose are structural overlaps of the meshes.
    gdata = pin.GeometryData(coll)
    data = model.createData()
    pin.computeDistances(model, data, coll, gdata, q)
    # Copies: removing a pair shifts the vector that references into it would point into.
    touching = [
        pin.CollisionPair(cp.first, cp.second)
        for cp, res in zip(coll.collisionPairs, gdata.distanceResults)
        if res.min_distance < 1e-3
    ]
    for cp in touching:
        coll.removeCollisionPair(cp)
    if touching:
        log.debug("removed %d collision pairs touching in the nominal pose", len(touching))


