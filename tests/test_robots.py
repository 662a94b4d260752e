"""``wbr robots init`` and ``wbr robots check``, and URDFs outside example-robot-data.

A drafted problem file must pass ``check`` and solve a cut of the shipped walk with every hard
target of the main job met, from a URDF inside example-robot-data and from a copy moved elsewhere
whose ``package://`` meshes resolve through ``--package-dir``. ``check`` must name the key of a
broken file.
"""

from __future__ import annotations

import dataclasses
import re
import shutil
from pathlib import Path

import pytest
from click.testing import CliRunner
from conftest import assert_main_job_targets

from wbr.cli import cli
from wbr.errors import RobotModelError
from wbr.io.clip_npz import load_clip_npz
from wbr.metrics import evaluate
from wbr.pipeline import solve_clip
from wbr.robot.check import check_problem
from wbr.robot.model import load_robot, robots_dir

ROOT = Path(__file__).resolve().parents[1]
WALK = ROOT / "examples" / "clips" / "walk.npz"
#: Frames of the walk solved (2 s at 30 fps: a few steps).
CUT = 60


def _walk_cut():
    clip = load_clip_npz(WALK)
    return dataclasses.replace(clip, positions=clip.positions[:CUT])


def _assert_hard_targets(problem_file: Path) -> None:
    clip = _walk_cut()
    traj = solve_clip(clip, str(problem_file), "rotation-copy")
    m = evaluate(traj, load_robot(str(problem_file)), clip)
    assert_main_job_targets(m)


def _init(args: list[str]) -> None:
    result = CliRunner().invoke(cli, ["robots", "init", *args])
    assert result.exit_code == 0, result.output


def test_init_on_romeo_passes_check_and_solves_the_walk(tmp_path: Path) -> None:
    erd = robots_dir()
    out = tmp_path / "romeo_draft.toml"
    _init([str(erd / "romeo_description/urdf/romeo_small.urdf"), "--srdf",
           str(erd / "romeo_description/srdf/romeo_small.srdf"), "-o", str(out)])
    text = out.read_text()
    assert 'nominal_state = "half_sitting"' in text
    report = check_problem(str(out))
    assert report.ok, [str(f) for f in report.errors]
    assert report.dof == 31
    _assert_hard_targets(out)


def _moved_icub(tmp_path: Path) -> Path:
    """iCub's URDF and meshes copied out of example-robot-data, meshes as ``package://icub_moved/...``."""
    src = robots_dir() / "icub_description"
    pkg = tmp_path / "pkgs" / "icub_moved"
    shutil.copytree(src / "meshes", pkg / "meshes")
    urdf = tmp_path / "robot" / "icub.urdf"
    urdf.parent.mkdir()
    text = (src / "robots" / "icub_reduced.urdf").read_text()
    text = text.replace("package://example-robot-data/robots/icub_description/meshes/", "package://icub_moved/meshes/")
    urdf.write_text(text)
    return urdf


def test_init_on_a_urdf_outside_example_robot_data(tmp_path: Path) -> None:
    """iCub's root link faces -x and its meshes are Y-up COLLADA: the draft turns both."""
    urdf = _moved_icub(tmp_path)
    out = tmp_path / "problems" / "icub_moved.toml"
    out.parent.mkdir()
    _init([str(urdf), "--srdf", str(robots_dir() / "icub_description/srdf/icub.srdf"), "-o", str(out),
           "--package-dir", str(tmp_path / "pkgs")])
    text = out.read_text()
    assert 'urdf = "../robot/icub.urdf"' in text
    assert 'package_dirs = ["../pkgs"]' in text
    assert re.search(r"base_rpy = \[0, 0, -?3\.14159", text)
    report = check_problem(str(out))
    assert report.ok, [str(f) for f in report.errors]
    _assert_hard_targets(out)


def test_a_missing_mesh_names_the_file_and_the_link(tmp_path: Path) -> None:
    urdf = _moved_icub(tmp_path)
    out = tmp_path / "icub_nopkg.toml"
    result = CliRunner().invoke(cli, ["robots", "init", str(urdf), "-o", str(out)])
    assert result.exit_code != 0
    assert re.search(r"icub.urdf: link 'chest' visual mesh 'package://icub_moved/meshes/\S+' not found", result.output)
    assert not out.exists()
    with pytest.raises(RobotModelError, match=r"link '\w+' \w+ mesh 'package://icub_moved/"):
        from wbr.robot.urdf import rewritten_urdf

        rewritten_urdf(urdf, ())


def _broken(tmp_path: Path, edit) -> Path:
    text = (ROOT / "problems" / "icub.toml").read_text()
    path = tmp_path / "broken.toml"
    path.write_text(edit(text))
    return path


def test_check_names_a_missing_frame(tmp_path: Path) -> None:
    path = _broken(tmp_path, lambda t: t.replace('left_knee = { frame = "l_lower_leg" }', 'left_knee = { frame = "l_shin" }'))
    result = CliRunner().invoke(cli, ["robots", "check", str(path)])
    assert result.exit_code == 1
    assert "[keypoints.left_knee] frame: 'l_shin' is not a frame of the URDF" in result.output


def test_check_names_a_missing_keypoint(tmp_path: Path) -> None:
    path = _broken(tmp_path, lambda t: re.sub(r"\nright_elbow = .*\n", "\n", t))
    report = check_problem(str(path))
    assert not report.ok
    assert any(f.key == "[keypoints]" and "right_elbow" in f.message for f in report.errors)


def test_check_catches_a_tilted_sole(tmp_path: Path) -> None:
    path = _broken(tmp_path, lambda t: t.replace("l_ankle_pitch = 0.035", "l_ankle_pitch = 0.2"))
    report = check_problem(str(path))
    assert "[feet.left] frame / [nominal]" in {f.key for f in report.errors}


def test_check_catches_a_base_facing_backward(tmp_path: Path) -> None:
    """iCub's root link without the turn: its x axis points backward."""
    path = _broken(tmp_path, lambda t: t.replace("base_rpy = [0.0, 0.0, 3.141592653589793]", "")
                   .replace('"wbr_base"', '"root_link"'))
    report = check_problem(str(path))
    assert "[model] pelvis_frame / base_rpy" in {f.key for f in report.errors}


@pytest.mark.parametrize("robot", ["icub", "romeo"])
def test_shipped_new_robots_pass_check(robot: str) -> None:
    report = check_problem(robot)
    assert report.ok, [str(f) for f in report.errors]
    assert not report.warnings, [str(f) for f in report.warnings]


def test_robots_lists_every_robot_with_its_checks() -> None:
    result = CliRunner().invoke(cli, ["robots"])
    assert result.exit_code == 0, result.output
    for name in ("talos", "g1", "icub", "romeo"):
        row = next(line for line in result.output.splitlines() if line.startswith(name + " "))
        assert " pass " in row, row
