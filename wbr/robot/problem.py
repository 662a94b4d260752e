"""Load and validate ``problems/<robot>.toml``: everything specific to one robot.

Adding a robot is adding one such file; no Python changes. The keys are documented in the
README ("Adding a robot") and in ``problems/talos.toml``.
"""

from __future__ import annotations

import os
import sys
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import numpy as np

if sys.version_info >= (3, 11):
    import tomllib
else:  # Python 3.10: the same parser, as a package
    import tomli as tomllib

from wbr.errors import ProblemFileError, UnknownRobotError
from wbr.skeleton import CANONICAL_JOINTS

#: Directory of the problem files shipped with the project (repository root / problems).
PROBLEMS_DIR = Path(__file__).resolve().parents[2] / "problems"


@dataclass(frozen=True)
class Keypoint:
    """A canonical joint's place on the robot: a frame plus a fixed offset in that frame (metres)."""

    name: str
    frame: str
    offset: tuple[float, float, float]
    weight: float


@dataclass(frozen=True)
class FootSpec:
    """One foot: its frame, the sole centre offset in that frame, the sole rectangle (metres)."""

    frame: str
    sole_offset: tuple[float, float, float]
    half_length: float
    half_width: float


@dataclass(frozen=True)
class ExtraFrame:
    """A fixed frame added to the URDF: ``name`` on link ``parent`` at ``xyz`` (m), turned by ``rpy`` (rad).

    Used where no URDF link has the axes the solver assumes (x forward, y left, z up) for the
    torso or a sole.
    """

    name: str
    parent: str
    xyz: tuple[float, float, float]
    rpy: tuple[float, float, float]


@dataclass(frozen=True)
class Weights:
    """Soft task weights of the per-frame QP (dimensionless, relative)."""

    keypoint: float
    foot_orientation: float
    torso_orientation: float
    pelvis_orientation: float
    posture: float


@dataclass(frozen=True)
class Problem:
    """Everything the pipeline needs to know about one robot.

    Attributes:
        name: robot name (file stem).
        path: the TOML file it came from.
        description: one line.
        urdf: URDF path: absolute, relative to the TOML file, or relative to example-robot-data's
            ``robots/`` directory (tried in that order).
        srdf: SRDF path, found the same way, or "" if none.
        nominal_state: SRDF group_state name for the nominal pose, or "".
        nominal_joints: joint name -> value overrides of the nominal pose (rad).
        collision_from_visual: links whose visual meshes are used as collision shapes.
        keypoints: the 18 canonical joints, each mapped to a robot frame.
        feet: (left, right) foot specifications.
        torso_frame: frame whose orientation follows the human chest.
        pelvis_frame: the floating-base frame.
        weights: soft task weights.
        acceleration_limit_rad_s2: joint acceleration limit used by the refinement.
        collision_groups: group name -> link names, for self-collision avoidance.
        collision_pairs: pairs of group names whose links must not collide.
        trigger_distance_m: self-collision constraint activation distance.
        margin_m: self-collision safety margin.
        package_dirs: directories ``package://`` URIs resolve against (absolute, or relative to
            the TOML file), searched before ``ROS_PACKAGE_PATH`` and example-robot-data.
        base_rpy: orientation (rad) of the URDF's root link in the floating base, whose axes are
            x forward, y left, z up; non-zero where the URDF's root link has other axes.
        frames: fixed frames added to the URDF (see ``ExtraFrame``).
        velocity_cap_rad_s: joint velocity limit (rad/s) where the URDF's is higher (a placeholder
            such as iCub's 100 rad/s), or None to keep the URDF's.
    """

    name: str
    path: Path
    description: str
    urdf: str
    srdf: str
    nominal_state: str
    nominal_joints: dict[str, float]
    collision_from_visual: tuple[str, ...]
    keypoints: tuple[Keypoint, ...]
    feet: tuple[FootSpec, FootSpec]
    torso_frame: str
    pelvis_frame: str
    weights: Weights
    acceleration_limit_rad_s2: float
    collision_groups: dict[str, tuple[str, ...]]
    collision_pairs: tuple[tuple[str, str], ...]
    trigger_distance_m: float
    margin_m: float
    package_dirs: tuple[str, ...] = ()
    base_rpy: tuple[float, float, float] = (0.0, 0.0, 0.0)
    frames: tuple[ExtraFrame, ...] = ()
    velocity_cap_rad_s: float | None = None

    def keypoint(self, name: str) -> Keypoint:
        """The keypoint of canonical joint ``name``."""
        for k in self.keypoints:
            if k.name == name:
                return k
        raise KeyError(name)


def list_problems(directory: Path | None = None) -> list[str]:
    """Names of the robots with a problem file in ``directory`` (default: the shipped ones)."""
    d = directory or _problems_dir()
    return sorted(p.stem for p in d.glob("*.toml"))


def _problems_dir() -> Path:
    env = os.environ.get("WBR_PROBLEMS_DIR")
    return Path(env) if env else PROBLEMS_DIR


def resolve_problem_path(robot: str) -> Path:
    """A robot name (``talos``) or a path to a TOML file -> the problem file path."""
    if robot.endswith(".toml") or os.sep in robot:
        p = Path(robot)
        if not p.is_file():
            raise UnknownRobotError(f"{robot}: problem file not found")
        return p
    p = _problems_dir() / f"{robot}.toml"
    if not p.is_file():
        known = ", ".join(list_problems()) or "(none)"
        raise UnknownRobotError(f"unknown robot '{robot}': no {p.name} in {p.parent}; known robots: {known}")
    return p


def _get(table: dict[str, Any], key: str, where: str, kind: type | tuple[type, ...], default: Any = ...) -> Any:
    if key not in table:
        if default is ...:
            raise ProblemFileError(f"{where}: missing key '{key}'")
        return default
    value = table[key]
    if not isinstance(value, kind) or isinstance(value, bool) and kind is not bool:
        raise ProblemFileError(f"{where}: key '{key}' must be {kind}, found {value!r}")
    return value


def _vec3(value: Any, where: str) -> tuple[float, float, float]:
    arr = np.asarray(value, dtype=float) if isinstance(value, list) else None
    if arr is None or arr.shape != (3,) or not np.all(np.isfinite(arr)):
        raise ProblemFileError(f"{where}: expected a list of 3 numbers, found {value!r}")
    return (float(arr[0]), float(arr[1]), float(arr[2]))


def load_problem(robot: str) -> Problem:
    """Load ``problems/<robot>.toml`` (or a TOML path) into a validated ``Problem``.

    Raises:
        UnknownRobotError: no such robot.
        ProblemFileError: a key is missing or invalid (the message names file and key).
    """
    path = resolve_problem_path(robot)
    f = str(path)
    try:
        doc = tomllib.loads(path.read_text())
    except tomllib.TOMLDecodeError as exc:
        raise ProblemFileError(f"{f}: invalid TOML ({exc})") from exc
    model = _get(doc, "model", f, dict)
    m = f"{f} [model]"
    kp_table = _get(doc, "keypoints", f, dict)
    missing = [j for j in CANONICAL_JOINTS if j not in kp_table]
    if missing:
        raise ProblemFileError(f"{f} [keypoints]: missing canonical joint(s) {missing}")
    weights_t = _get(doc, "weights", f, dict)
    w = f"{f} [weights]"
    kp_weights = _get(weights_t, "keypoints", w, dict, {})
    keypoints = []
    for j in CANONICAL_JOINTS:
        entry = kp_table[j]
        where = f"{f} [keypoints.{j}]"
        if not isinstance(entry, dict):
            raise ProblemFileError(f"{where}: expected a table with 'frame' and optional 'offset'")
        keypoints.append(
            Keypoint(
                name=j,
                frame=_get(entry, "frame", where, str),
                offset=_vec3(entry.get("offset", [0.0, 0.0, 0.0]), f"{where} offset"),
                weight=float(_get(kp_weights, j, w, (int, float), 1.0)),
            )
        )
    feet_t = _get(doc, "feet", f, dict)
    feet = []
    for side in ("left", "right"):
        where = f"{f} [feet.{side}]"
        t = _get(feet_t, side, f"{f} [feet]", dict)
        feet.append(
            FootSpec(
                frame=_get(t, "frame", where, str),
                sole_offset=_vec3(t.get("sole_offset", [0.0, 0.0, 0.0]), f"{where} sole_offset"),
                half_length=float(_get(t, "half_length", where, (int, float))),
                half_width=float(_get(t, "half_width", where, (int, float))),
            )
        )
    coll = _get(doc, "self_collision", f, dict)
    c = f"{f} [self_collision]"
    groups_t = _get(coll, "groups", c, dict)
    groups = {str(k): tuple(str(x) for x in v) for k, v in groups_t.items()}
    pairs = []
    for pair in _get(coll, "pairs", c, list):
        if not (isinstance(pair, list) and len(pair) == 2 and all(p in groups for p in pair)):
            raise ProblemFileError(f"{c}: each of 'pairs' must name two groups of {sorted(groups)}, found {pair!r}")
        pairs.append((str(pair[0]), str(pair[1])))
    limits = _get(doc, "limits", f, dict, {})
    return Problem(
        name=path.stem,
        path=path,
        description=str(doc.get("description", "")),
        urdf=_get(model, "urdf", m, str),
        srdf=_get(model, "srdf", m, str, ""),
        nominal_state=_get(model, "nominal_state", m, str, ""),
        nominal_joints={str(k): float(v) for k, v in _get(doc, "nominal", f, dict, {}).items()},
        collision_from_visual=tuple(_get(model, "collision_from_visual", m, list, [])),
        keypoints=tuple(keypoints),
        feet=(feet[0], feet[1]),
        torso_frame=_get(model, "torso_frame", m, str),
        pelvis_frame=_get(model, "pelvis_frame", m, str),
        weights=Weights(
            keypoint=float(_get(weights_t, "keypoint", w, (int, float))),
            foot_orientation=float(_get(weights_t, "foot_orientation", w, (int, float))),
            torso_orientation=float(_get(weights_t, "torso_orientation", w, (int, float))),
            pelvis_orientation=float(_get(weights_t, "pelvis_orientation", w, (int, float))),
            posture=float(_get(weights_t, "posture", w, (int, float))),
        ),
        acceleration_limit_rad_s2=float(_get(limits, "acceleration_rad_s2", f"{f} [limits]", (int, float), 60.0)),
        collision_groups=groups,
        collision_pairs=tuple(pairs),
        trigger_distance_m=float(_get(coll, "trigger_distance_m", c, (int, float), 0.05)),
        margin_m=float(_get(coll, "margin_m", c, (int, float), 0.005)),
        **_model_extras(doc, f),
    )


def _model_extras(doc: dict[str, Any], f: str) -> dict[str, Any]:
    """The optional keys for URDFs outside example-robot-data or with other link axes:
    ``[model] package_dirs``, ``[model] base_rpy``, ``[frames.<name>]``, ``[limits] velocity_cap_rad_s``."""
    model = doc.get("model", {})
    m = f"{f} [model]"
    dirs = _get(model, "package_dirs", m, list, [])
    if not all(isinstance(d, str) for d in dirs):
        raise ProblemFileError(f"{m}: 'package_dirs' must be a list of directory strings, found {dirs!r}")
    frames = []
    for name, t in _get(doc, "frames", f, dict, {}).items():
        where = f"{f} [frames.{name}]"
        if not isinstance(t, dict):
            raise ProblemFileError(f"{where}: expected a table with 'parent', optional 'xyz' and 'rpy'")
        frames.append(
            ExtraFrame(
                name=str(name),
                parent=_get(t, "parent", where, str),
                xyz=_vec3(t.get("xyz", [0.0, 0.0, 0.0]), f"{where} xyz"),
                rpy=_vec3(t.get("rpy", [0.0, 0.0, 0.0]), f"{where} rpy"),
            )
        )
    limits = _get(doc, "limits", f, dict, {})
    cap = _get(limits, "velocity_cap_rad_s", f"{f} [limits]", (int, float), None)
    if cap is not None and not cap > 0:
        raise ProblemFileError(f"{f} [limits]: 'velocity_cap_rad_s' must be > 0, found {cap!r}")
    return {
        "package_dirs": tuple(str(d) for d in dirs),
        "base_rpy": _vec3(model.get("base_rpy", [0.0, 0.0, 0.0]), f"{m} base_rpy"),
        "frames": tuple(frames),
        "velocity_cap_rad_s": None if cap is None else float(cap),
    }
