"""Start-up: the disk cache of the robot's and the solver's collision models (``wbr.robot.cache``)
and placo's robot built without meshes (``wbr.solve.placo_robot``).

A cache hit must give the collision model a cold build gives (every geometry, every hull vertex
bit for bit, every pair), and the solver's collision model (capsules, hulls, ground) with its
counts, clearances and broad-phase capsules the same; a damaged entry is rebuilt with a warning; a changed input (URDF text,
mesh bytes) misses; ``WBR_CACHE_DIR=off`` writes nothing. placo's model without the meshes must be
the model with them. Each test uses its own cache directory; ``load_robot.__wrapped__`` skips the
per-process memo so that every call loads from disk.
"""

from __future__ import annotations

import json
import logging
import re
import shutil
from pathlib import Path
from typing import Any

import coal
import numpy as np
import pytest

from wbr.robot.cache import CACHE_ENV, DISABLED, cache_dir
from wbr.robot.model import COLLISION_CACHE, RobotModel, load_robot, robots_dir
from wbr.solve.collision_model import SOLVER_CACHE, build_solver_collision_model, collision_bodies
from wbr.solve.placo_robot import augmented_urdf, make_placo_robot

ROOT = Path(__file__).resolve().parents[1]
ROBOTS = ("talos", "g1")
TALOS_URDF = "talos_data/robots/talos_reduced.urdf"
ARM_MESH = "package://example-robot-data/robots/talos_data/meshes/arm/arm_1_collision.STL"


def _load(robot: str) -> RobotModel:
    """``robot`` loaded afresh (not from ``load_robot``'s per-process memo)."""
    return load_robot.__wrapped__(robot)


def _entries(cache: Path) -> list[Path]:
    return sorted((cache / COLLISION_CACHE).glob("*.npz"))


def _signature(geom: Any) -> tuple[list[tuple[Any, ...]], list[tuple[int, int]]]:
    """Every geometry (name, shape type, joint, frame, placement bytes, hull vertices and polygons
    bytes) and every pair, exactly."""
    objects: list[tuple[Any, ...]] = []
    for go in geom.geometryObjects:
        shape = go.geometry
        hull: tuple[bytes, bytes] = (b"", b"")
        if isinstance(shape, coal.ConvexBase):
            count = getattr(shape, "num_polygons", 0)  # a bare ConvexBase (coal's convexHull) has none
            polygons = np.array([[shape.polygons(i)[k] for k in range(3)] for i in range(count)], dtype=np.int64)
            hull = (np.asarray(shape.points()).tobytes(), polygons.tobytes())
        objects.append((go.name, type(shape).__name__, int(go.parentJoint), int(go.parentFrame),
                        np.asarray(go.placement.homogeneous).tobytes(), hull))
    return objects, [(int(cp.first), int(cp.second)) for cp in geom.collisionPairs]


def _talos_copy(tmp_path: Path, edit_urdf=lambda text: text) -> Path:
    """A problem file like TALOS's whose URDF is a copy (edited by ``edit_urdf``) in ``tmp_path``."""
    urdf = tmp_path / "talos_copy.urdf"
    urdf.write_text(edit_urdf((robots_dir() / TALOS_URDF).read_text()))
    toml = tmp_path / "talos_copy.toml"
    text = (ROOT / "problems" / "talos.toml").read_text()
    toml.write_text(re.sub(r'(?m)^urdf = "[^"]*"', f'urdf = "{urdf}"', text, count=1))
    return toml


@pytest.mark.parametrize("robot", ROBOTS)
def test_a_cache_hit_gives_the_cold_build(robot: str, tmp_path: Path, monkeypatch: pytest.MonkeyPatch,
                                          caplog: pytest.LogCaptureFixture, request: pytest.FixtureRequest) -> None:
    monkeypatch.setenv(CACHE_ENV, str(tmp_path))
    cold = _load(robot)
    assert len(_entries(tmp_path)) == 1
    with caplog.at_level(logging.DEBUG, logger="wbr.robot.cache"):
        warm = _load(robot)
    assert "cache hit" in caplog.text
    assert warm.collision_model == cold.collision_model  # pinocchio's own comparison, shapes included
    assert _signature(warm.collision_model) == _signature(cold.collision_model)
    session: RobotModel = request.getfixturevalue(robot)
    assert _signature(warm.collision_model) == _signature(session.collision_model)
    assert warm.q_nominal.tobytes() == cold.q_nominal.tobytes()
    assert len(warm.collision_model.collisionPairs) > 100


@pytest.mark.parametrize("robot", ROBOTS)
def test_the_cached_solver_collision_model_is_the_built_one(robot: str, tmp_path: Path, monkeypatch: pytest.MonkeyPatch,
                                                            caplog: pytest.LogCaptureFixture) -> None:
    monkeypatch.setenv(CACHE_ENV, str(tmp_path))
    rm = _load(robot)
    assert rm.collision_key
    built: Any = make_placo_robot(rm)
    cached: Any = make_placo_robot(rm)
    info_built = build_solver_collision_model(rm, built, rm.problem.margin_m)
    assert len(list((tmp_path / SOLVER_CACHE).glob("*.npz"))) == 1
    with caplog.at_level(logging.DEBUG, logger="wbr.robot.cache"):
        info_cached = build_solver_collision_model(rm, cached, rm.problem.margin_m)
    assert "cache hit" in caplog.text
    assert cached.collision_model == built.collision_model
    assert _signature(cached.collision_model) == _signature(built.collision_model)
    assert repr(info_cached) == repr(info_built)
    assert info_cached.foot_clearance_m == info_built.foot_clearance_m
    assert [p.tobytes() for p in info_cached.foot_points] == [p.tobytes() for p in info_built.foot_points]
    a, b = collision_bodies(cached, rm), collision_bodies(built, rm)
    assert (a.self_pairs, a.ground_pairs, a.frames, a.swing_floor, a.foot_geometries) == \
        (b.self_pairs, b.ground_pairs, b.frames, b.swing_floor, b.foot_geometries)
    for name in ("ends_a", "ends_b", "radii", "plane_z"):
        assert getattr(a, name).tobytes() == getattr(b, name).tobytes()


def _garbage(entry: Path) -> None:
    entry.write_bytes(b"not a cache entry")


def _truncated(entry: Path) -> None:
    entry.write_bytes(entry.read_bytes()[: entry.stat().st_size // 2])


def _flipped(entry: Path) -> None:
    """One payload byte changed, the entry otherwise intact: only its checksum can tell."""
    with np.load(entry, allow_pickle=False) as npz:
        meta, payload = npz["meta"], npz["payload"].copy()
    payload[len(payload) // 2] ^= 0xFF
    np.savez(entry, meta=meta, payload=payload)


def _other_format(entry: Path) -> None:
    with np.load(entry, allow_pickle=False) as npz:
        meta, payload = json.loads(bytes(npz["meta"]).decode()), npz["payload"]
    meta["format"] = -1
    np.savez(entry, meta=np.frombuffer(json.dumps(meta).encode(), dtype=np.uint8), payload=payload)


@pytest.mark.parametrize("damage", [_garbage, _truncated, _flipped, _other_format], ids=lambda f: f.__name__[1:])
def test_a_damaged_entry_is_rebuilt_with_a_warning(damage, tmp_path: Path, monkeypatch: pytest.MonkeyPatch,
                                                   caplog: pytest.LogCaptureFixture) -> None:
    monkeypatch.setenv(CACHE_ENV, str(tmp_path))
    cold = _load("talos")
    (entry,) = _entries(tmp_path)
    damage(entry)
    with caplog.at_level(logging.WARNING, logger="wbr.robot.cache"):
        rebuilt = _load("talos")
    assert f"cache entry {entry} is unusable" in caplog.text
    assert _signature(rebuilt.collision_model) == _signature(cold.collision_model)
    caplog.clear()
    with caplog.at_level(logging.DEBUG, logger="wbr.robot.cache"):
        again = _load("talos")
    assert "cache hit" in caplog.text and "unusable" not in caplog.text  # the entry was written again
    assert _signature(again.collision_model) == _signature(cold.collision_model)


def test_a_changed_urdf_misses(tmp_path: Path, monkeypatch: pytest.MonkeyPatch) -> None:
    monkeypatch.setenv(CACHE_ENV, str(tmp_path / "cache"))
    first = _load(str(_talos_copy(tmp_path)))
    assert len(_entries(tmp_path / "cache")) == 1
    # The same URDF less the first collision element: one geometry fewer, from a new entry.
    edited = _talos_copy(tmp_path, lambda text: re.sub(r"<collision>.*?</collision>", "", text, count=1, flags=re.DOTALL))
    second = _load(str(edited))
    assert len(_entries(tmp_path / "cache")) == 2
    assert len(second.collision_model.geometryObjects) == len(first.collision_model.geometryObjects) - 1


def test_a_changed_mesh_file_misses(tmp_path: Path, monkeypatch: pytest.MonkeyPatch) -> None:
    """A mesh whose bytes change (here its STL header, not its triangles) is a new key."""
    monkeypatch.setenv(CACHE_ENV, str(tmp_path / "cache"))
    mesh = tmp_path / "arm_1_collision.STL"
    shutil.copy(robots_dir() / "talos_data" / "meshes" / "arm" / "arm_1_collision.STL", mesh)
    toml = _talos_copy(tmp_path, lambda text: text.replace(ARM_MESH, str(mesh)))
    first = _load(str(toml))
    data = bytearray(mesh.read_bytes())
    data[70:80] = b"wbr-test.."  # free text of a binary STL's 80-byte header
    mesh.write_bytes(bytes(data))
    second = _load(str(toml))
    assert len(_entries(tmp_path / "cache")) == 2
    assert _signature(second.collision_model) == _signature(first.collision_model)


def test_the_cache_can_be_disabled(tmp_path: Path, monkeypatch: pytest.MonkeyPatch, talos: RobotModel) -> None:
    monkeypatch.setenv(CACHE_ENV, DISABLED)
    monkeypatch.chdir(tmp_path)
    assert cache_dir() is None
    built = _load("talos")
    assert built.collision_key == ""
    assert _signature(built.collision_model) == _signature(talos.collision_model)
    build_solver_collision_model(built, make_placo_robot(built), built.problem.margin_m)
    assert list(tmp_path.iterdir()) == []  # nothing written (no directory named "off" either)


def test_the_cache_directory(tmp_path: Path, monkeypatch: pytest.MonkeyPatch) -> None:
    """``$WBR_CACHE_DIR``, else ``$XDG_CACHE_HOME/wbr``, else ``~/.cache/wbr``."""
    monkeypatch.setenv(CACHE_ENV, str(tmp_path / "explicit"))
    monkeypatch.setenv("XDG_CACHE_HOME", str(tmp_path / "xdg"))
    monkeypatch.setenv("HOME", str(tmp_path / "home"))
    assert cache_dir() == tmp_path / "explicit"
    monkeypatch.delenv(CACHE_ENV)
    assert cache_dir() == tmp_path / "xdg" / "wbr"
    monkeypatch.delenv("XDG_CACHE_HOME")
    assert cache_dir() == tmp_path / "home" / ".cache" / "wbr"


@pytest.mark.parametrize("robot", ROBOTS)
def test_placo_without_meshes_has_the_same_model(robot: str, request: pytest.FixtureRequest) -> None:
    import placo

    rm: RobotModel = request.getfixturevalue(robot)
    lean: Any = make_placo_robot(rm)
    full = placo.RobotWrapper(str(rm.urdf_path.parent), placo.Flags.ignore_collisions, augmented_urdf(rm))
    for name, v in zip(rm.joint_names, rm.velocity_limit):  # as make_placo_robot sets them
        full.set_velocity_limit(name, 0.97 * float(v))
    assert full.visual_model.ngeoms > 0
    assert lean.collision_model.ngeoms == 0 and lean.visual_model.ngeoms == 0
    assert lean.model == full.model  # pinocchio's comparison: joints, frames, inertias, limits
    assert list(lean.frame_names()) == list(full.frame_names())
    assert list(lean.joint_names()) == list(full.joint_names())
    for name in ("lowerPositionLimit", "upperPositionLimit", "velocityLimit", "effortLimit"):
        assert np.asarray(getattr(lean.model, name)).tobytes() == np.asarray(getattr(full.model, name)).tobytes()
    for a, b in zip(lean.model.inertias, full.model.inertias):
        assert a.toDynamicParameters().tobytes() == b.toDynamicParameters().tobytes()
