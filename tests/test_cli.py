"""`wbr solve` end to end: outputs, formats, and bad input failing cleanly with no output file."""

from __future__ import annotations

import subprocess
import sys
from pathlib import Path

import numpy as np
import pytest
from click.testing import CliRunner

from wbr.cli import cli
from wbr.io.trajectory import load_trajectory_npz

CLIPS = Path(__file__).resolve().parents[1] / "examples" / "clips"


def _write_clip(path: Path, **overrides: object) -> Path:
    with np.load(CLIPS / "walk.npz") as d:
        data = {k: d[k] for k in d.files}
    data.update(overrides)
    data = {k: v for k, v in data.items() if v is not None}
    np.savez(path, **data)
    return path


def test_solve_writes_npz_and_csv(tmp_path: Path) -> None:
    out = tmp_path / "walk_talos.npz"
    res = CliRunner().invoke(cli, ["solve", str(CLIPS / "walk.npz"), "--robot", "talos", "-o", str(out), "--quiet"])
    assert res.exit_code == 0, res.output
    traj = load_trajectory_npz(out)
    assert traj.robot == "talos" and traj.dof_pos.shape[1] == 32
    assert traj.keypoints is not None and traj.keypoints.shape == (traj.num_frames, 18, 3)
    csv = tmp_path / "walk.csv"
    res = CliRunner().invoke(cli, ["solve", str(CLIPS / "walk.npz"), "--robot", "g1", "-o", str(csv), "--format", "csv", "--quiet"])
    assert res.exit_code == 0, res.output
    rows = csv.read_text().splitlines()
    assert rows[0].startswith("root_x,root_y,root_z,root_qx,root_qy,root_qz,root_qw,")
    assert len(rows[0].split(",")) == 7 + 29 and len(rows) == traj.num_frames + 1


@pytest.mark.parametrize(
    "overrides, fragment",
    [
        ({"positions": None}, "positions"),
        ({"positions": np.zeros((1, 18, 3))}, "at least 2 frames"),
        ({"positions": np.full((10, 18, 3), np.nan)}, "NaN"),
        ({"fps": np.float64(0.0)}, "fps"),
        ({"fps": np.float64(-30.0)}, "fps"),
        ({"positions": np.zeros((10, 18))}, "positions"),
    ],
)
def test_bad_clip_fails_cleanly(tmp_path: Path, overrides: dict, fragment: str) -> None:
    clip = _write_clip(tmp_path / "bad.npz", **overrides)
    out = tmp_path / "out.npz"
    res = CliRunner().invoke(cli, ["solve", str(clip), "--robot", "talos", "-o", str(out)])
    assert res.exit_code == 2
    assert "bad.npz" in res.output and fragment in res.output
    assert not out.exists() and list(tmp_path.iterdir()) == [clip]


def test_unknown_robot_and_truncated_bvh(tmp_path: Path) -> None:
    out = tmp_path / "out.npz"
    res = CliRunner().invoke(cli, ["solve", str(CLIPS / "walk.npz"), "--robot", "asimo", "-o", str(out)])
    assert res.exit_code == 2 and "asimo" in res.output and "talos" in res.output
    bvh = tmp_path / "cut.bvh"
    bvh.write_text("HIERARCHY\nROOT Hips\n{\n  OFFSET 0 0 0\n  CHANNELS 6 Xposition")
    res = CliRunner().invoke(cli, ["solve", str(bvh), "--robot", "talos", "-o", str(out)])
    assert res.exit_code == 2 and "cut.bvh" in res.output
    assert not out.exists()


def test_non_learned_solve_does_not_import_torch(tmp_path: Path) -> None:
    code = (
        "import sys; from click.testing import CliRunner; from wbr.cli import cli; "
        f"r = CliRunner().invoke(cli, ['solve', {str(CLIPS / 'walk.npz')!r}, '--robot', 'g1', '-o', {str(tmp_path / 'o.npz')!r}, '-q']); "
        "assert r.exit_code == 0, r.output; print('torch' in sys.modules)"
    )
    res = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, check=True)
    assert res.stdout.strip().splitlines()[-1] == "False"


def test_resample_keeps_linear_motion_exact() -> None:
    from wbr.io.resample import resample_clip
    from wbr.types import HumanClip

    t = np.arange(121) / 120.0
    pos = np.zeros((121, 2, 3))
    pos[:, 1, 0] = 0.5 * t  # 0.5 m/s along x
    clip = HumanClip(pos, ("a", "b"), np.array([-1, 0]), 120.0)
    out = resample_clip(clip, 30.0)
    assert out.fps == 30.0 and out.num_frames == 31
    np.testing.assert_allclose(out.positions[:, 1, 0], 0.5 * np.arange(31) / 30.0, atol=1e-12)


def test_solve_resample_option(tmp_path: Path) -> None:
    out = tmp_path / "w.npz"
    res = CliRunner().invoke(cli, ["solve", str(CLIPS / "walk.npz"), "--robot", "g1", "--resample", "15", "-o", str(out), "-q"])
    assert res.exit_code == 0, res.output
    traj = load_trajectory_npz(out)
    assert traj.fps == 15.0 and traj.num_frames == 62


def test_atomic_write_has_plain_permissions_and_leaves_nothing_on_failure(tmp_path: Path) -> None:
    import os
    import stat

    from wbr.io.atomic import atomic_open

    old = os.umask(0o022)
    try:
        new = tmp_path / "new.bin"
        with atomic_open(new) as fh:
            fh.write(b"x")
        assert stat.S_IMODE(new.stat().st_mode) == 0o644  # as open() would make it, not mkstemp's 0600
        kept = tmp_path / "kept.bin"
        kept.write_bytes(b"old")
        kept.chmod(0o640)
        with atomic_open(kept) as fh:
            fh.write(b"new")
        assert kept.read_bytes() == b"new" and stat.S_IMODE(kept.stat().st_mode) == 0o640
        with pytest.raises(RuntimeError), atomic_open(tmp_path / "failed.bin") as fh:
            fh.write(b"partial")
            raise RuntimeError("boom")
        assert sorted(p.name for p in tmp_path.iterdir()) == ["kept.bin", "new.bin"]
    finally:
        os.umask(old)


def test_summary_counts_relaxations_and_says_whose_acceleration_limit(tmp_path: Path) -> None:
    import dataclasses

    from wbr.metrics_summary import summarize
    from wbr.robot.model import load_robot
    from wbr.types import Relaxation

    robot = load_robot("talos")
    n = 5
    traj = dataclasses.replace(
        _still_trajectory(robot, n),
        relaxations=(Relaxation(1, "com_polygon"), Relaxation(2, "acceleration_limit"), Relaxation(3, "acceleration_limit")),
    )
    text = summarize(traj, robot, 1.0, tmp_path / "t.npz")
    line = [ln for ln in text.splitlines() if "relaxed:" in ln][0]
    limit = robot.problem.acceleration_limit_rad_s2
    assert "com_polygon on 1 frame(s)" in line
    assert f"acceleration_limit on 2 frame(s) (joint acceleration over the problem file's {limit:g} rad/s²)" in line
    clean = summarize(dataclasses.replace(traj, relaxations=()), robot, 1.0, tmp_path / "t.npz")
    assert "every hard constraint held on every frame" in clean


def _still_trajectory(robot, n: int):  # type: ignore[no-untyped-def]
    """``n`` frames of the robot standing still in its nominal pose, at 30 fps."""
    from wbr.types import RobotTrajectory

    q = np.tile(robot.q_nominal, (n, 1))
    return RobotTrajectory(q[:, 0:3], q[:, 3:7], tuple(robot.joint_names), q[:, 7:], 30.0, "talos")
