"""Find a problem file's URDF and SRDF, resolve its meshes, and add the frames the problem asks for.

A problem file names its URDF by path: absolute, relative to the TOML file, or relative to
example-robot-data's ``robots/`` directory (tried in that order). ``package://NAME/rest`` mesh URIs
resolve against, in order: the directories given by the caller (``--package-dir``), the problem
file's ``[model] package_dirs``, ``ROS_PACKAGE_PATH``, and example-robot-data; in each directory D,
``D/NAME/rest`` or, when D itself is the package NAME, ``D/rest``. Relative mesh paths resolve
against the URDF's directory.

COLLADA meshes declared ``<up_axis>Y_UP</up_axis>`` (iCub's) are authored for viewers that turn
them Z-up; coal's loader reads the raw vertices, which would put iCub's thighs above its hips and
its feet across its legs. The rewrite turns such a mesh by +90 degrees about x in its origin.

A URDF inside example-robot-data, with no base rotation, extra frames or Y-up meshes, is used as
it is (the loader and placo resolve its ``package://`` URIs against example-robot-data). Any other
is rewritten once, with every mesh an absolute path, Y-up meshes turned, the base rotation and the
extra frames in it, to a cache file named after the content's hash; every consumer (pinocchio,
placo, the viewer) reads that file.
"""

from __future__ import annotations

import hashlib
import logging
import os
import tempfile
import xml.etree.ElementTree as ET
from pathlib import Path
from typing import Any

from wbr.errors import RobotModelError
from wbr.robot.problem import ExtraFrame, Problem

log = logging.getLogger(__name__)

#: Name of the link added as the new URDF root when ``[model] base_rpy`` turns the original root.
BASE_LINK = "wbr_base"


def _erd_robots_dir() -> Path | None:
    from wbr.robot.model import robots_dir

    try:
        return robots_dir()
    except RobotModelError:
        return None


def locate_model_file(problem_path: Path, rel: str, key: str) -> Path:
    """The file named by ``[model] <key>``: absolute, relative to the TOML, or under example-robot-data.

    Raises:
        RobotModelError: no such file in any of those places (the message lists where it looked).
    """
    p = Path(rel).expanduser()
    tried = []
    if p.is_absolute():
        tried.append(p)
    else:
        tried.append(problem_path.parent / p)
        erd = _erd_robots_dir()
        if erd is not None:
            tried.append(erd / p)
    for c in tried:
        if c.is_file():
            return c.resolve()
    raise RobotModelError(
        f"{problem_path} [model]: {key} '{rel}' not found (looked for {', '.join(str(t) for t in tried)})"
    )


def package_search_path(problem: Problem, extra: tuple[str, ...] = ()) -> tuple[Path, ...]:
    """Directories ``package://`` URIs resolve against, in order (see the module docstring)."""
    own = tuple(str(problem.path.parent / Path(d).expanduser()) for d in problem.package_dirs)
    return search_path(tuple(extra) + own)


def search_path(first: tuple[str, ...] = ()) -> tuple[Path, ...]:
    """``first``, then ``ROS_PACKAGE_PATH``, then example-robot-data's share directory (resolved)."""
    dirs = [Path(d).expanduser() for d in first]
    dirs += [Path(d) for d in os.environ.get("ROS_PACKAGE_PATH", "").split(os.pathsep) if d]
    erd = _erd_robots_dir()
    if erd is not None:
        dirs.append(erd.parents[1])  # the share directory holding example-robot-data/
    return tuple(d.resolve() for d in dirs)


def resolve_mesh_uri(uri: str, urdf_dir: Path, search: tuple[Path, ...]) -> Path | None:
    """The file a URDF mesh ``filename`` names, or None if it is in none of the places searched."""
    if uri.startswith("package://"):
        name, _, rest = uri[len("package://") :].partition("/")
        for d in search:
            for c in (d / name / rest, d / rest if d.name == name else None):
                if c is not None and c.is_file():
                    return c
        return None
    path = Path(uri.removeprefix("file://"))
    c = path if path.is_absolute() else urdf_dir / path
    return c if c.is_file() else None


def _is_inside_erd(urdf: Path) -> bool:
    erd = _erd_robots_dir()
    return erd is not None and urdf.resolve().is_relative_to(erd.resolve())


def model_urdf(problem: Problem, extra_package_dirs: tuple[str, ...] = ()) -> Path:
    """The URDF every consumer of ``problem`` loads (the original, or its rewritten copy).

    Raises:
        RobotModelError: the URDF is missing, is not valid XML, a mesh cannot be found (the message
            names the URDF, the link and the URI), or an extra frame's parent is not a link.
    """
    urdf = locate_model_file(problem.path, problem.urdf, "urdf")
    rewrite = (
        any(problem.base_rpy) or bool(problem.frames) or bool(extra_package_dirs) or bool(problem.package_dirs)
        or not _is_inside_erd(urdf) or _has_y_up_mesh(urdf, package_search_path(problem))
    )
    if not rewrite:
        return urdf
    text = rewritten_urdf(urdf, package_search_path(problem, extra_package_dirs), problem.base_rpy, problem.frames)
    return _cached(urdf.stem, text)


def model_srdf(problem: Problem) -> Path | None:
    """The SRDF ``problem`` names, or None (``[model] srdf = ""``)."""
    return locate_model_file(problem.path, problem.srdf, "srdf") if problem.srdf else None


def rewritten_urdf(
    urdf: Path,
    search: tuple[Path, ...],
    base_rpy: tuple[float, float, float] = (0.0, 0.0, 0.0),
    frames: tuple[ExtraFrame, ...] = (),
) -> str:
    """URDF text with every mesh an absolute path, the root turned by ``base_rpy`` and ``frames`` added."""
    try:
        root = ET.parse(urdf).getroot()
    except ET.ParseError as exc:
        raise RobotModelError(f"{urdf}: not a valid URDF ({exc})") from exc
    for link in root.iter("link"):
        for kind in ("visual", "collision"):
            for el in link.iter(kind):
                for mesh in el.iter("mesh"):
                    uri = mesh.get("filename", "")
                    found = resolve_mesh_uri(uri, urdf.parent, search)
                    if found is None:
                        where = ", ".join(str(d) for d in search) or "(no package directories)"
                        raise RobotModelError(
                            f"{urdf}: link '{link.get('name')}' {kind} mesh '{uri}' not found "
                            f"(package directories searched: {where}; add one with --package-dir or "
                            "[model] package_dirs)"
                        )
                    mesh.set("filename", str(found))
                    if _is_y_up(found):
                        _turn_z_up(el, mesh)
    links = {str(e.get("name")) for e in root.findall("link")}
    children = {str(c.get("link")) for j in root.findall("joint") for c in j.findall("child")}
    if any(base_rpy):
        roots = sorted(links - children)
        if len(roots) != 1:
            raise RobotModelError(f"{urdf}: expected one root link, found {roots}")
        if BASE_LINK in links:
            raise RobotModelError(f"{urdf}: already has a link named '{BASE_LINK}'")
        _add_fixed(root, BASE_LINK, roots[0], (0.0, 0.0, 0.0), base_rpy, child_is_new=False)
        links.add(BASE_LINK)
    for fr in frames:
        if fr.parent not in links:
            raise RobotModelError(f"{urdf}: [frames.{fr.name}] parent '{fr.parent}' is not a link")
        if fr.name in links:
            raise RobotModelError(f"{urdf}: [frames.{fr.name}] a link of that name exists already")
        _add_fixed(root, fr.name, fr.parent, fr.xyz, fr.rpy, child_is_new=True)
        links.add(fr.name)
    return ET.tostring(root, encoding="unicode")


def _is_y_up(mesh: Path) -> bool:
    """A COLLADA file whose header declares ``<up_axis>Y_UP</up_axis>``."""
    if mesh.suffix.lower() != ".dae":
        return False
    with mesh.open("rb") as fh:
        head = fh.read(4096)
    return b"<up_axis>Y_UP</up_axis>" in head


def _has_y_up_mesh(urdf: Path, search: tuple[Path, ...]) -> bool:
    try:
        root = ET.parse(urdf).getroot()
    except ET.ParseError as exc:
        raise RobotModelError(f"{urdf}: not a valid URDF ({exc})") from exc
    for mesh in root.iter("mesh"):
        uri = mesh.get("filename", "")
        if uri.lower().endswith(".dae"):
            found = resolve_mesh_uri(uri, urdf.parent, search)
            if found is not None and _is_y_up(found):
                return True
    return False


def _turn_z_up(geometry_owner: ET.Element, mesh: ET.Element) -> None:
    """Compose +90 degrees about x into the ``<origin>`` of a visual/collision holding a Y-up mesh."""
    import numpy as np
    import pinocchio as pin

    origin = geometry_owner.find("origin")
    if origin is None:
        origin = ET.SubElement(geometry_owner, "origin", xyz="0 0 0", rpy="0 0 0")
    rpy = np.array([float(v) for v in (origin.get("rpy") or "0 0 0").split()])
    rot = pin.rpy.rpyToMatrix(rpy) @ pin.rpy.rpyToMatrix(np.array([np.pi / 2, 0.0, 0.0]))
    origin.set("rpy", " ".join(f"{v:.12g}" for v in pin.rpy.matrixToRpy(rot)))
    scale = mesh.get("scale")
    if scale:  # the scale applies in the mesh frame: its y and z swap under the turn
        sx, sy, sz = scale.split()
        mesh.set("scale", f"{sx} {sz} {sy}")


def _add_fixed(
    root: ET.Element,
    new: str,
    other: str,
    xyz: tuple[float, float, float],
    rpy: tuple[float, float, float],
    child_is_new: bool,
) -> None:
    """Add link ``new`` and a fixed joint: ``other`` -> ``new`` (child_is_new) or ``new`` -> ``other``."""
    parent, child = (other, new) if child_is_new else (new, other)
    link = ET.Element("link", name=new)
    joint = ET.Element("joint", name=f"{new}_fixed", type="fixed")
    ET.SubElement(joint, "parent", link=parent)
    ET.SubElement(joint, "child", link=child)
    ET.SubElement(joint, "origin", xyz=" ".join(f"{v:.12g}" for v in xyz), rpy=" ".join(f"{v:.12g}" for v in rpy))
    if child_is_new:
        root.append(link)
    else:
        root.insert(0, link)  # the new root first: some parsers take the first link as the root
    root.append(joint)


def _cache_dir() -> Path:
    """Where rewritten URDFs go: ``$WBR_CACHE_DIR/urdf``, else a per-user temporary directory.

    Every consumer reads the rewritten file, so it is written even when the cache is disabled
    (``WBR_CACHE_DIR=off``, see ``wbr.robot.cache``): then to the temporary directory.
    """
    from wbr.robot.cache import CACHE_ENV, cache_dir

    root = cache_dir() if os.environ.get(CACHE_ENV) else None
    return root / "urdf" if root is not None else Path(tempfile.gettempdir()) / f"wbr-{os.getuid()}" / "urdf"


def _cached(stem: str, text: str) -> Path:
    """``text`` written (once) to the cache as ``<stem>-<hash>.urdf``; its path."""
    from wbr.io.atomic import atomic_open

    digest = hashlib.sha256(text.encode()).hexdigest()[:16]
    path = _cache_dir() / f"{stem}-{digest}.urdf"
    if not path.is_file():
        with atomic_open(path, "w") as fh:
            fh.write(text)
        log.debug("wrote the resolved URDF %s", path)
    return path


def visual_geometry(robot: Any) -> Any:
    """The pinocchio visual GeometryModel of a loaded ``RobotModel`` (meshes as loaded, not hulls).

    Raises:
        RobotModelError: a visual mesh cannot be loaded.
    """
    import pinocchio as pin

    dirs = [str(d) for d in package_search_path(robot.problem)]
    try:
        return pin.buildGeomFromUrdf(robot.model, str(robot.urdf_path), pin.GeometryType.VISUAL, package_dirs=dirs)
    except (ValueError, RuntimeError) as exc:
        raise RobotModelError(f"{robot.urdf_path}: visual geometry not loaded ({exc})") from exc
