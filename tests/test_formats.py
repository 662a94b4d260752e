"""Output formats (csv-unitree, npz-motion, --output-fps) and other tools' trajectory files."""

from __future__ import annotations

import dataclasses
import logging
import pickle
from pathlib import Path

import numpy as np
import pytest
from click.testing import CliRunner

from wbr.cli import cli
from wbr.errors import TrajectoryFormatError
from wbr.io.csv_unitree import UNITREE_G1_JOINTS, save_trajectory_csv_unitree, sidecar_path
from wbr.io.foreign import load_any_trajectory, quat_order_warning
from wbr.io.motion_npz import MOTION_KEYS, motion_bodies, save_motion_npz
from wbr.io.safe_pickle import UnsafePickleError, load_data_pickle
from wbr.io.traj_resample import resample_trajectory, velocity_violations
from wbr.io.trajectory import save_trajectory_npz
from wbr.io.writers import write_trajectory
from wbr.robot.kinematics import trajectory_configurations
from wbr.robot.model import RobotModel
from wbr.types import RobotTrajectory

ROOT = Path(__file__).resolve().parents[1]
WALK = ROOT / "examples" / "clips" / "walk.npz"


@pytest.fixture(scope="module")
def g1_walk(g1: RobotModel) -> RobotTrajectory:
    """40 frames of the shipped walk solved on the G1 (per-frame solver only: fast)."""
    from wbr.io.load import load_clip
    from wbr.pipeline import solve_clip

    clip = load_clip(WALK)
    clip = dataclasses.replace(clip, positions=clip.positions[:40])
    return solve_clip(clip, g1, "rotation-copy", refine="none")


def test_g1_model_joints_are_unitree_joints(g1: RobotModel) -> None:
    assert set(g1.joint_names) == set(UNITREE_G1_JOINTS) and len(UNITREE_G1_JOINTS) == 29


def test_csv_unitree_round_trip_is_exact(tmp_path: Path, g1_walk: RobotTrajectory) -> None:
    out = save_trajectory_csv_unitree(g1_walk, tmp_path / "walk.csv")
    rows = out.read_text().splitlines()
    assert len(rows) == g1_walk.num_frames
    assert all(len(r.split(",")) == 36 for r in rows)
    float(rows[0].split(",")[0])  # no header: the first line is numbers
    side = sidecar_path(out).read_text().splitlines()
    assert side[0].startswith("#") and "robot g1" in side[0] and "30 fps" in side[0]
    assert side[1:8] == ["root_x", "root_y", "root_z", "root_qx", "root_qy", "root_qz", "root_qw"]
    assert tuple(side[8:]) == UNITREE_G1_JOINTS
    back = load_any_trajectory(out)
    assert back.robot == "g1" and back.fps == g1_walk.fps and back.joint_names == UNITREE_G1_JOINTS
    index = [g1_walk.joint_names.index(n) for n in UNITREE_G1_JOINTS]
    assert np.array_equal(back.dof_pos, g1_walk.dof_pos[:, index])
    assert np.array_equal(back.root_pos, g1_walk.root_pos)
    assert np.array_equal(back.root_quat_xyzw, g1_walk.root_quat_xyzw)
    # Without the sidecar (a file from the Unitree release), --robot g1 names the 36 columns.
    sidecar_path(out).unlink()
    with pytest.raises(TrajectoryFormatError, match="36 columns and no header"):
        load_any_trajectory(out, fps=30.0)
    with pytest.raises(TrajectoryFormatError, match="--trajectory-fps"):
        load_any_trajectory(out, robot="g1")
    bare = load_any_trajectory(out, robot="g1", fps=30.0)
    assert np.array_equal(bare.dof_pos, back.dof_pos) and bare.joint_names == UNITREE_G1_JOINTS


def test_csv_unitree_maps_joints_by_name(tmp_path: Path, g1_walk: RobotTrajectory) -> None:
    perm = np.random.default_rng(0).permutation(len(g1_walk.joint_names))
    shuffled = dataclasses.replace(
        g1_walk, joint_names=tuple(g1_walk.joint_names[i] for i in perm), dof_pos=g1_walk.dof_pos[:, perm]
    )
    a = save_trajectory_csv_unitree(g1_walk, tmp_path / "a.csv").read_text()
    b = save_trajectory_csv_unitree(shuffled, tmp_path / "b.csv").read_text()
    assert a == b
    lacking = dataclasses.replace(g1_walk, joint_names=g1_walk.joint_names[:-1], dof_pos=g1_walk.dof_pos[:, :-1])
    with pytest.raises(TrajectoryFormatError, match=r"c\.csv: the g1 CSV needs joints \['right_wrist_yaw_joint'\]"):
        save_trajectory_csv_unitree(lacking, tmp_path / "c.csv")
    assert not (tmp_path / "c.csv").exists()


def test_wbr_csv_with_a_header_reads_back(tmp_path: Path, g1_walk: RobotTrajectory) -> None:
    from wbr.io.trajectory import save_trajectory_csv

    out = save_trajectory_csv(g1_walk, tmp_path / "h.csv")
    back = load_any_trajectory(out, fps=30.0)
    assert back.joint_names == g1_walk.joint_names
    np.testing.assert_allclose(back.dof_pos, g1_walk.dof_pos, rtol=1e-8, atol=1e-9)  # written with 9 digits


def test_csv_for_another_robot_writes_its_order_beside_it(tmp_path: Path, talos: RobotModel) -> None:
    from conftest import standing

    traj = standing(talos, frames=5)
    out = save_trajectory_csv_unitree(traj, tmp_path / "t.csv")
    assert len(out.read_text().splitlines()[0].split(",")) == 7 + len(talos.joint_names)
    assert tuple(sidecar_path(out).read_text().splitlines()[8:]) == talos.joint_names
    back = load_any_trajectory(out)
    assert back.robot == "talos" and back.joint_names == talos.joint_names
    assert np.array_equal(back.dof_pos, traj.dof_pos)


def test_npz_motion_body_poses_are_pinocchio_forward_kinematics(
    tmp_path: Path, g1: RobotModel, g1_walk: RobotTrajectory
) -> None:
    import pinocchio as pin

    out = save_motion_npz(g1_walk, g1, tmp_path / "m.npz")
    d = np.load(out)
    assert all(k in d.files for k in MOTION_KEYS) and str(d["quat_order"]) == "wxyz"
    assert float(d["fps"][0]) == g1_walk.fps and str(d["robot"]) == "g1"
    names = [str(n) for n in d["body_names"]]
    assert names[0] == "pelvis" and len(names) == 30 and "torso_link" in names
    assert tuple(str(n) for n in d["joint_names"]) == UNITREE_G1_JOINTS
    t, b = d["body_pos_w"].shape[:2]
    assert (t, b) == (g1_walk.num_frames, len(names)) and d["body_quat_w"].shape == (t, b, 4)
    qs = trajectory_configurations(g1, g1_walk)
    data = g1.model.createData()
    fids = [g1.model.getFrameId(n) for n in names]
    quat = d["body_quat_w"]
    assert np.all(quat[..., 0] >= 0) and np.allclose(np.linalg.norm(quat, axis=-1), 1.0)
    for k in (0, 17, t - 1):
        pin.framesForwardKinematics(g1.model, data, qs[k])
        for i, fid in enumerate(fids):
            np.testing.assert_allclose(d["body_pos_w"][k, i], data.oMf[fid].translation, atol=1e-12)
            w, x, y, z = quat[k, i]
            rot = pin.Quaternion(w, x, y, z).toRotationMatrix()
            np.testing.assert_allclose(rot, data.oMf[fid].rotation, atol=1e-12)
    dt = 1.0 / g1_walk.fps
    np.testing.assert_allclose(d["body_lin_vel_w"], np.gradient(d["body_pos_w"], dt, axis=0), atol=1e-12)
    np.testing.assert_allclose(d["joint_vel"], np.gradient(d["joint_pos"], dt, axis=0), atol=1e-12)
    # Angular velocity: the mean of the one-frame rotation steps (pinocchio's log3), world axes.
    rot = np.stack([[pin.Quaternion(*q).toRotationMatrix() for q in row] for row in quat])
    for k in (0, 9, t - 1):
        for i in (0, 7, b - 1):
            steps = [pin.log3(rot[s + 1, i] @ rot[s, i].T) / dt for s in (k - 1, k) if 0 <= s < t - 1]
            np.testing.assert_allclose(d["body_ang_vel_w"][k, i], np.mean(steps, axis=0), atol=1e-9)
    # ... which is what finite differences of the rotation matrices approximate where motion is smooth.
    d_rot = (rot[2:] - rot[:-2]) / (2 * dt)
    omega = np.einsum("tbij,tbkj->tbik", d_rot, rot[1:-1])
    est = 0.5 * np.stack([omega[..., 2, 1] - omega[..., 1, 2], omega[..., 0, 2] - omega[..., 2, 0],
                          omega[..., 1, 0] - omega[..., 0, 1]], axis=-1)
    # (The matrix difference is a chord: it departs from the mean of the two log steps where the
    # rotation's speed changes within the frame pair, so the agreement is asked of nearly all
    # slow frames, not of every one.)
    slow = np.linalg.norm(d["body_ang_vel_w"][1:-1], axis=-1) < 3.0
    assert slow.mean() > 0.5
    close = np.all(np.abs(d["body_ang_vel_w"][1:-1][slow] - est[slow]) < 0.1, axis=-1)
    assert close.mean() > 0.99, f"{(~close).sum()} of {close.size} slow body-frames disagree by 0.1 rad/s or more"
    assert np.max(np.abs(d["body_ang_vel_w"][1:-1][slow] - est[slow])) < 0.5
    # Read back as a trajectory: the root is body 0.
    back = load_any_trajectory(out)
    assert back.robot == "g1"
    np.testing.assert_allclose(back.root_pos, g1_walk.root_pos, atol=1e-12)
    np.testing.assert_allclose(np.abs(np.sum(back.root_quat_xyzw * g1_walk.root_quat_xyzw, axis=1)), 1.0, atol=1e-12)


def test_motion_bodies_are_one_link_per_joint(talos: RobotModel) -> None:
    names = [n for n, _ in motion_bodies(talos)]
    assert names[0] == "base_link" and len(names) == 1 + len(talos.joint_names)


def test_resampled_output_keeps_the_hard_limits(g1: RobotModel, g1_walk: RobotTrajectory) -> None:
    assert not velocity_violations(g1_walk, g1.joint_names, g1.velocity_limit)
    for fps in (50.0, 60.0, 20.0, 47.3):
        out = resample_trajectory(g1_walk, fps)
        assert out.fps == fps
        assert out.num_frames == int(np.floor((g1_walk.num_frames - 1) / g1_walk.fps * fps + 1e-9)) + 1
        index = [out.joint_names.index(n) for n in g1.joint_names]
        q = out.dof_pos[:, index]
        assert np.all(q >= g1.lower - 1e-12) and np.all(q <= g1.upper + 1e-12)
        assert not velocity_violations(out, g1.joint_names, g1.velocity_limit)
        np.testing.assert_allclose(np.linalg.norm(out.root_quat_xyzw, axis=1), 1.0, atol=1e-12)
        assert out.contacts is not None and out.contacts.shape == (out.num_frames, 2)
    # Frames at the original times are the original frames (60 fps: every other one).
    up = resample_trajectory(g1_walk, 60.0)
    np.testing.assert_allclose(up.dof_pos[::2], g1_walk.dof_pos, atol=1e-12)
    np.testing.assert_allclose(np.abs(np.sum(up.root_quat_xyzw[::2] * g1_walk.root_quat_xyzw, axis=1)), 1.0, atol=1e-12)
    # Between them the root orientation is the slerp midpoint.
    from scipy.spatial.transform import Rotation

    r0, r1 = Rotation.from_quat(g1_walk.root_quat_xyzw[3]), Rotation.from_quat(g1_walk.root_quat_xyzw[4])
    mid = r0 * Rotation.from_rotvec(0.5 * (r0.inv() * r1).as_rotvec())
    assert (Rotation.from_quat(up.root_quat_xyzw[7]).inv() * mid).magnitude() < 1e-9


def test_output_fps_warns_where_velocity_limits_are_exceeded(
    tmp_path: Path, g1: RobotModel, g1_walk: RobotTrajectory, caplog: pytest.LogCaptureFixture
) -> None:
    fast = g1_walk.dof_pos.copy()
    k = g1_walk.joint_names.index("left_knee_joint")
    fast[20:, k] += 1.2  # a 1.2 rad step between frames 19 and 20: 36 rad/s at 30 fps, the limit is 20
    traj = dataclasses.replace(g1_walk, dof_pos=fast)
    with caplog.at_level(logging.WARNING):
        written = write_trajectory(traj, g1, tmp_path / "f.npz", "npz", output_fps=50.0)
    assert written.trajectory.fps == 50.0 and written.warnings
    # At 50 fps the step falls between frames 32 and 33 (0.64 s and 0.66 s): 60 rad/s.
    assert "left_knee_joint: frames 33" in written.warnings[0] and "velocity limit" in written.warnings[0]
    assert "left_knee_joint" in caplog.text


# --- other tools' files ---------------------------------------------------------------------------


def _gmr(traj: RobotTrajectory, order: str = "xyzw") -> dict:
    rot = traj.root_quat_xyzw if order == "xyzw" else traj.root_quat_xyzw[:, [3, 0, 1, 2]]
    return {
        "fps": int(traj.fps), "root_pos": traj.root_pos.astype(np.float32), "root_rot": rot.astype(np.float32),
        "dof_pos": traj.dof_pos.astype(np.float32), "local_body_pos": None,
        "link_body_list": ["pelvis", "torso_link"],
    }


@pytest.mark.parametrize("protocol", [2, 4, 5])
def test_gmr_pickle_is_read_without_running_code(
    tmp_path: Path, g1_walk: RobotTrajectory, protocol: int
) -> None:
    path = tmp_path / "walk.pkl"
    with open(path, "wb") as fh:
        pickle.dump(_gmr(g1_walk), fh, protocol=protocol)
    back = load_any_trajectory(path, robot="g1", robot_joints=g1_walk.joint_names)
    assert back.fps == 30.0 and back.joint_names == UNITREE_G1_JOINTS
    np.testing.assert_allclose(back.dof_pos, g1_walk.dof_pos, atol=1e-6)
    np.testing.assert_allclose(back.root_quat_xyzw, g1_walk.root_quat_xyzw, atol=1e-6)
    with pytest.raises(TrajectoryFormatError, match="names no robot or joints: give --robot"):
        load_any_trajectory(path)


def test_gmr_quaternion_order_option_and_warning(
    tmp_path: Path, g1_walk: RobotTrajectory, caplog: pytest.LogCaptureFixture
) -> None:
    # Turn the walk 90 degrees about z: read in the wrong order, the root then lies on its side.
    from scipy.spatial.transform import Rotation

    turned = Rotation.from_euler("z", 90, degrees=True) * Rotation.from_quat(g1_walk.root_quat_xyzw)
    traj = dataclasses.replace(g1_walk, root_quat_xyzw=turned.as_quat())
    path = tmp_path / "old_gmr.pkl"
    with open(path, "wb") as fh:
        pickle.dump(_gmr(traj, "wxyz"), fh)
    with caplog.at_level(logging.WARNING):
        load_any_trajectory(path, robot="g1", robot_joints=g1_walk.joint_names)
    assert "look like wxyz; pass --quat-order wxyz" in caplog.text
    caplog.clear()
    with caplog.at_level(logging.WARNING):
        back = load_any_trajectory(path, robot="g1", robot_joints=g1_walk.joint_names, quat_order="wxyz")
    assert "quat-order" not in caplog.text
    np.testing.assert_allclose(np.abs(np.sum(back.root_quat_xyzw * traj.root_quat_xyzw, axis=1)), 1.0, atol=1e-6)
    assert quat_order_warning(traj.root_quat_xyzw, "xyzw", "x") is None


def test_a_pickle_that_would_run_code_is_refused(tmp_path: Path, g1_walk: RobotTrajectory) -> None:
    marker = tmp_path / "pwned"

    class Payload:
        def __reduce__(self) -> tuple:
            return (open, (str(marker), "w"))

    evil = {**_gmr(g1_walk), "fps": Payload()}
    path = tmp_path / "evil.pkl"
    with open(path, "wb") as fh:
        pickle.dump(evil, fh)
    with pytest.raises(UnsafePickleError, match=r"evil\.pkl: refused to load: .*open"):
        load_any_trajectory(path, robot="g1", robot_joints=g1_walk.joint_names)
    assert not marker.exists()
    # The classic payload (os.system) and a class of some package are refused the same way.
    import os

    class System:
        def __reduce__(self) -> tuple:
            return (os.system, (f"touch {marker}",))

    with open(path, "wb") as fh:
        pickle.dump([System()], fh)
    with pytest.raises(UnsafePickleError, match=r"references '(posix|os|nt)\.system'"):
        load_data_pickle(path)
    res = CliRunner().invoke(cli, ["eval", "--trajectory", str(path), "--robot", "g1", "-o", str(tmp_path / "ev")])
    assert res.exit_code == 2 and "refused to load" in res.output and "Traceback" not in res.output
    assert not marker.exists()
    # Not a pickle at all: a clear error, not a traceback.
    path.write_bytes(b"not a pickle")
    with pytest.raises(TrajectoryFormatError, match="not a readable pickle"):
        load_any_trajectory(path, robot="g1", robot_joints=g1_walk.joint_names)


def test_holosoma_qpos_npz(tmp_path: Path, g1_walk: RobotTrajectory) -> None:
    qpos = np.concatenate([g1_walk.root_pos, g1_walk.root_quat_xyzw[:, [3, 0, 1, 2]], g1_walk.dof_pos], axis=1)
    np.savez(tmp_path / "h.npz", qpos=qpos, fps=30)
    back = load_any_trajectory(tmp_path / "h.npz", robot="g1", robot_joints=g1_walk.joint_names)
    assert back.fps == 30.0 and back.joint_names == UNITREE_G1_JOINTS
    np.testing.assert_allclose(back.root_quat_xyzw, g1_walk.root_quat_xyzw, atol=1e-12)
    np.testing.assert_allclose(back.dof_pos, g1_walk.dof_pos, atol=1e-12)
    np.savez(tmp_path / "nofps.npz", qpos=qpos)
    with pytest.raises(TrajectoryFormatError, match=r"nofps\.npz: the file has no frame rate: give --trajectory-fps"):
        load_any_trajectory(tmp_path / "nofps.npz", robot="g1")
    assert load_any_trajectory(tmp_path / "nofps.npz", robot="g1", fps=50.0).fps == 50.0
    np.savez(tmp_path / "short.npz", qpos=qpos[:, :-2], fps=30)
    with pytest.raises(TrajectoryFormatError, match="27 joint values per frame, but g1 has 29 joints"):
        load_any_trajectory(tmp_path / "short.npz", robot="g1")
    bad = qpos.copy()
    bad[4, 12] = np.inf
    np.savez(tmp_path / "inf.npz", qpos=bad, fps=30)
    with pytest.raises(TrajectoryFormatError, match=r"joint positions at frame 4 \('left_ankle_roll_joint'\) is not finite"):
        load_any_trajectory(tmp_path / "inf.npz", robot="g1")


def test_cli_solve_formats_and_eval_reads_them(tmp_path: Path, g1_walk: RobotTrajectory) -> None:
    from wbr.io.clip_npz import save_clip_npz
    from wbr.io.load import load_clip

    clip = load_clip(WALK)
    short = save_clip_npz(dataclasses.replace(clip, positions=clip.positions[:30]), tmp_path / "short.npz")
    runner = CliRunner()
    res = runner.invoke(cli, ["solve", str(short), "-r", "g1", "--refine", "none", "--format", "csv-unitree",
                              "--output-fps", "50", "-q"])
    assert res.exit_code == 0, res.output
    out = tmp_path / "short_g1.csv"
    assert out.is_file() and sidecar_path(out).is_file()
    assert len(out.read_text().splitlines()) == int(29 / 30 * 50) + 1
    res = runner.invoke(cli, ["solve", str(short), "-r", "g1", "--refine", "none", "--format", "npz-motion", "-q"])
    assert res.exit_code == 0, res.output
    assert (tmp_path / "short_g1_motion.npz").is_file()
    res = runner.invoke(cli, ["eval", "--trajectory", str(out), "--trajectory", str(tmp_path / "short_g1_motion.npz"),
                              "-o", str(tmp_path / "ev"), "--no-plots"])
    assert res.exit_code == 0, res.output
    assert "short_g1" in res.output and "short_g1_motion" in res.output
    res = runner.invoke(cli, ["solve", str(short), "-r", "g1", "--format", "npz-motion", "--output-fps", "0"])
    assert res.exit_code == 2
    # A trajectory file the robot cannot hold: exit 2, one line, no traceback.
    save_trajectory_npz(g1_walk, tmp_path / "w.npz")
    np.savez(tmp_path / "h.npz", qpos=np.zeros((5, 20)))
    res = runner.invoke(cli, ["eval", "--trajectory", str(tmp_path / "h.npz"), "-r", "g1", "--trajectory-fps", "30",
                              "-o", str(tmp_path / "ev2")])
    assert res.exit_code == 2 and "13 joint values per frame" in res.output
