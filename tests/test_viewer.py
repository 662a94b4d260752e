"""Browser viewer: mesh decimation, a self-contained page, and a real headless Chromium rendering it."""

from __future__ import annotations

import base64
import json
import re
import shutil
import subprocess
from pathlib import Path

import numpy as np
import pytest
from click.testing import CliRunner

from wbr.cli import cli
from wbr.errors import TrajectoryFormatError
from wbr.io.clip_npz import save_clip_npz
from wbr.io.trajectory import save_trajectory_npz
from wbr.robot.kinematics import keypoint_positions, trajectory_configurations
from wbr.robot.model import RobotModel
from wbr.skeleton import CANONICAL_JOINTS, CANONICAL_PARENTS
from wbr.types import HumanClip, RobotTrajectory
from wbr.viz import decimate, robot_visual_meshes, viewer_html

CHROMIUM = next((shutil.which(n) for n in ("chromium", "chromium-browser", "google-chrome") if shutil.which(n)), None)
CHROME_FLAGS = [
    "--headless", "--no-sandbox", "--disable-gpu", "--disable-quic", "--no-first-run",
    "--disable-background-networking", "--disable-component-update", "--disable-sync",
]  # fmt: skip




@pytest.fixture(scope="module")
def meshes(talos: RobotModel):  # type: ignore[no-untyped-def]
    return robot_visual_meshes(talos, max_triangles=20000)


def waving(robot: RobotModel, frames: int = 12) -> RobotTrajectory:
    q = robot.q_nominal
    dof = np.tile(q[7:], (frames, 1))
    dof[:, robot.joint_names.index("arm_left_1_joint")] = np.linspace(0.2, 0.5, frames)
    root = np.tile(q[:3], (frames, 1))
    root[:, 0] += np.linspace(0.0, 0.2, frames)
    return RobotTrajectory(root, np.tile(q[3:7], (frames, 1)), robot.joint_names, dof, 30.0, robot.name, prior="test")


def human_for(robot: RobotModel, traj: RobotTrajectory) -> HumanClip:
    kp = keypoint_positions(robot, trajectory_configurations(robot, traj)) * 1.1
    return HumanClip(kp, CANONICAL_JOINTS, np.array(CANONICAL_PARENTS), traj.fps, "canonical")


def test_decimate_merges_and_collapses() -> None:
    # Two triangles of a unit square, with the shared edge's vertices duplicated.
    v = np.array([[0, 0, 0], [1, 0, 0], [1, 1, 0], [0, 0, 0], [1, 1, 0], [0, 1, 0]], float)
    tri = np.array([[0, 1, 2], [3, 4, 5]])
    dv, dt = decimate(v, tri, 0.0)
    assert dv.shape == (4, 3) and dt.shape == (2, 3)  # duplicates merged, both faces kept
    assert np.allclose(np.sort(np.linalg.norm(dv, axis=1)), np.sort(np.linalg.norm(np.unique(v, axis=0), axis=1)))
    dv, dt = decimate(v, tri, 10.0)  # one cell holds everything: all faces collapse
    assert dt.shape == (0, 3)


def test_meshes_within_budget(meshes, talos: RobotModel) -> None:  # type: ignore[no-untyped-def]
    total = sum(m.triangles.shape[0] for m in meshes)
    assert 2000 < total <= 20000
    for m in meshes:
        assert m.triangles.max() < m.vertices.shape[0]
        assert 1 <= m.joint < talos.model.njoints
    # The meshes span the robot: from the soles to about its height, in the nominal pose.
    from wbr.metrics.kinematics import compute_kinematics

    kin = compute_kinematics(talos, waving(talos, 2))
    z = np.concatenate([m.vertices @ kin.joint_rot[0, m.joint].T + kin.joint_pos[0, m.joint] for m in meshes])[:, 2]
    assert z.min() == pytest.approx(0.0, abs=0.03)
    assert z.max() == pytest.approx(talos.height_m(), abs=0.25)


def test_page_is_self_contained_and_carries_the_trajectory(meshes, talos: RobotModel) -> None:  # type: ignore[no-untyped-def]
    traj = waving(talos)
    page = viewer_html(traj, talos, human_for(talos, traj), meshes=meshes)
    # No external resource of any kind: no src/href attributes, no fetch/XHR/imports, no URLs.
    tags = r"<(?:script|link|img|iframe|object|embed|source|video|audio|a|base)\b[^>]*\b(?:src|href)\s*="
    assert not re.search(tags, page)
    assert not re.search(r"fetch\(|XMLHttpRequest|import\s*\(|https?://", page)
    data = json.loads(re.search(r'<script id="wbr-data" type="application/json">(.*?)</script>', page, re.S).group(1))
    assert data["frames"] == 12 and data["skeleton"] is not None
    poses = np.frombuffer(base64.b64decode(data["poses"]), np.float32).reshape(12, data["num_joints"], 12)
    assert np.allclose(poses[:, data["root_joint"], 9:], traj.root_pos, atol=1e-6)
    skel = np.frombuffer(base64.b64decode(data["skeleton"]), np.float32).reshape(12, 18, 3)
    assert skel[:, :, 1].mean() > traj.root_pos[:, 1].mean() + 0.5  # beside the robot, not on it


def test_clip_of_another_length_is_refused(meshes, talos: RobotModel) -> None:  # type: ignore[no-untyped-def]
    traj = waving(talos)
    clip = human_for(talos, waving(talos, 5))
    with pytest.raises(TrajectoryFormatError, match="5 frames"):
        viewer_html(traj, talos, clip, meshes=meshes)


def _chromium(args: list[str], tmp: Path) -> subprocess.CompletedProcess[str]:
    profile = tmp / f"profile{len(list(tmp.glob('profile*')))}"
    cmd = [CHROMIUM or "chromium", *CHROME_FLAGS, f"--user-data-dir={profile}", "--virtual-time-budget=1000", *args]
    return subprocess.run(cmd, capture_output=True, text=True, timeout=90)


@pytest.mark.skipif(CHROMIUM is None, reason="chromium not installed (apt-get install chromium); browser check skipped")
@pytest.mark.parametrize("renderer", ["auto", "canvas2d"])
def test_chromium_renders_the_robot(renderer: str, talos: RobotModel, tmp_path: Path) -> None:
    import matplotlib.image as mpimg

    traj = waving(talos)
    tpath = save_trajectory_npz(traj, tmp_path / "t.npz")
    cpath = save_clip_npz(human_for(talos, traj), tmp_path / "c.npz")
    page = tmp_path / "view.html"
    res = CliRunner().invoke(cli, ["view", str(tpath), "--clip", str(cpath), "-o", str(page),
                                   "--max-triangles", "20000", "--renderer", renderer])
    assert res.exit_code == 0, res.output

    if renderer == "auto":  # the page's own report: which renderer ran, no script error, triangles drawn
        dom = _chromium(["--dump-dom", page.as_uri()], tmp_path).stdout
        body = re.search(r"<body[^>]*>", dom)
        assert body, dom[-2000:]
        tag = body.group(0)
        assert "data-error" not in tag, tag
        assert 'data-ready="1"' in tag and 'data-renderer="webgl"' in tag
        assert int(re.search(r'data-triangles="(\d+)"', tag).group(1)) > 2000

    shot = tmp_path / "shot.png"
    _chromium([f"--screenshot={shot}", "--window-size=800,600", page.as_uri()], tmp_path)
    img = mpimg.imread(shot)[..., :3]
    assert img.shape[:2] == (600, 800)
    view = img[80:520]  # the canvas, between the title and the controls bar
    assert np.ptp(view) > 0.5  # not uniform
    # TALOS's black and dark-grey links: dark pixels exist only where the robot is drawn.
    dark = np.all(view < 0.35, axis=-1)
    assert dark.mean() > 0.005
    # The human skeleton (orange) is drawn beside the robot: on its left, the right of the picture.
    right = view[:, 460:]
    orange = (right[..., 0] > 0.7) & (right[..., 1] < 0.55) & (right[..., 2] < 0.35)
    assert orange.sum() > 20


def test_the_page_shows_the_dynamics_check(meshes, talos: RobotModel) -> None:  # type: ignore[no-untyped-def]
    """Standing still is consistent on every checked frame, floating still 10 cm up on none: the
    legend gives the fraction and the page carries the per-frame residuals the clock shows."""
    from conftest import standing

    def payload(traj: RobotTrajectory) -> tuple[str, dict]:  # type: ignore[type-arg]
        page = viewer_html(traj, talos, meshes=meshes)
        data = json.loads(re.search(r'<script id="wbr-data" type="application/json">(.*?)</script>', page, re.S).group(1))
        return page, data["dynamics"]

    still = standing(talos, frames=12)
    page, dyn = payload(still)
    assert "100% of frames consistent" in page
    assert dyn["frames"] and max(dyn["residual"]) <= dyn["threshold"]
    floating = standing(talos, frames=12)
    floating = RobotTrajectory(**{**floating.__dict__, "root_pos": floating.root_pos + np.array([0.0, 0.0, 0.1])})
    page, dyn = payload(floating)
    assert "0% of frames consistent" in page and min(dyn["residual"]) > dyn["threshold"]
