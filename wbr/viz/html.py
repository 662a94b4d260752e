"""A self-contained HTML page that plays a robot trajectory (meshes) beside the human skeleton.

Everything is inline: the robot's decimated visual meshes and the per-frame joint poses as base64
float32/uint32 arrays in a JSON block, and a plain-WebGL player (``static/viewer.js``). The page makes
no network request, so it works from a ``file://`` URL on a machine without internet.
"""

from __future__ import annotations

import base64
import html
import json
import math
import os
from importlib import resources
from pathlib import Path

import numpy as np
from numpy.typing import NDArray

from wbr.io.atomic import atomic_open
from wbr.metrics.dynamics import analyse_dynamics, dynamics_metrics
from wbr.metrics.fidelity import check_aligned
from wbr.metrics.geometry import lowest_points, robot_geometry
from wbr.metrics.kinematics import TrajectoryKinematics, compute_kinematics
from wbr.robot.model import RobotModel
from wbr.skeleton import BONES, JOINT_INDEX, canonical_positions, leg_length
from wbr.types import HumanClip, RobotTrajectory
from wbr.viz.meshes import VisualMesh, robot_visual_meshes

#: Lateral gap between the robot and the human skeleton drawn beside it (metres).
SKELETON_OFFSET_M = 0.9


def _b64(a: NDArray) -> str:
    return base64.b64encode(np.ascontiguousarray(a).tobytes()).decode("ascii")


def skeleton_beside(clip: HumanClip, robot: RobotModel, root_xy: NDArray[np.float64]) -> NDArray[np.float32]:
    """(T, 18, 3) the human's canonical joints scaled to the robot's leg length, set beside the robot.

    Scaled about the ground origin (so z = 0 stays the ground and the path scales with the body),
    then shifted so that the first frame's pelvis is ``SKELETON_OFFSET_M`` to the robot's left.
    """
    from wbr.robot.kinematics import rest_keypoints

    human = canonical_positions(clip)
    scale = leg_length(rest_keypoints(robot)) / leg_length(human)
    p = human * scale
    pelvis0 = p[0, JOINT_INDEX["pelvis"], :2]
    shift = np.array([root_xy[0] - pelvis0[0], root_xy[1] - pelvis0[1] + SKELETON_OFFSET_M, 0.0])
    return (p + shift).astype(np.float32)


def _dynamics(traj: RobotTrajectory, robot: RobotModel, kin: TrajectoryKinematics, data: dict[str, object]) -> str:
    """Adds the dynamics check's per-frame residual to the viewer's ``data`` (the clock shows
    the current frame's) and returns the clip's dynamics summary for the legend."""
    geom = robot_geometry(robot)
    dyn = analyse_dynamics(robot, geom, kin, lowest_points(geom, kin))
    ev = dyn.evaluated
    data["dynamics"] = {
        "frames": [int(f) for f in dyn.frames[ev]],
        "residual": [round(float(r), 3) for r in dyn.residual[ev]],
        "threshold": dyn.config.consistent_residual,
    }
    m = dynamics_metrics(dyn)
    if not ev.any():
        return "dynamics: too short to check"
    torque = m["torque_max_ratio"]
    return (f"dynamics: {m['dyn_consistent_frac']:.0%} of frames consistent, root up to "
            f"{m['root_speed_max_m_s']:.2f} m/s, CoM acceleration up to {m['com_acc_max_g']:.2f} g"
            + ("" if math.isnan(torque) else f", torque up to {torque:.2f}x its limit"))


def viewer_html(
    traj: RobotTrajectory,
    robot: RobotModel,
    clip: HumanClip | None = None,
    *,
    title: str = "",
    meshes: tuple[VisualMesh, ...] | None = None,
    max_triangles: int = 60000,
    renderer: str = "auto",
) -> str:
    """The viewer page as one HTML string.

    Args:
        traj: the robot trajectory.
        robot: its robot model.
        clip: the human clip (canonical, same T), drawn scaled beside the robot; optional.
        title: page title (default: robot, prior and length).
        meshes: visual meshes (default: ``robot_visual_meshes(robot, max_triangles)``).
        max_triangles: triangle budget of the decimated meshes.
        renderer: "auto" (WebGL, 2-D canvas if WebGL is unavailable) or "canvas2d" (always the 2-D
            painter's renderer, for browsers without WebGL).

    Raises:
        TrajectoryFormatError: the trajectory does not fit the robot, or the clip has another length.
    """
    if renderer not in ("auto", "canvas2d"):
        raise ValueError(f"renderer must be 'auto' or 'canvas2d', found {renderer!r}")
    if clip is not None:
        check_aligned(clip, traj)
    kin = compute_kinematics(robot, traj)
    meshes = meshes if meshes is not None else robot_visual_meshes(robot, max_triangles)
    used = sorted({m.joint for m in meshes} | {1})
    slot = {j: k for k, j in enumerate(used)}
    rot = kin.joint_rot[:, used].reshape(kin.num_frames, len(used), 9)
    poses = np.concatenate([rot, kin.joint_pos[:, used]], axis=2).astype(np.float32)
    height = float(robot.height_m())
    data: dict[str, object] = {
        "frames": kin.num_frames,
        "fps": float(traj.fps),
        "num_joints": len(used),
        "root_joint": slot[1],
        "poses": _b64(poses),
        "meshes": [
            {
                "joint": slot[m.joint],
                "color": [round(c, 3) for c in m.color],
                "v": _b64(m.vertices.astype(np.float32)),
                "i": _b64(m.triangles.astype(np.uint32)),
            }
            for m in meshes
        ],
        "camera": {
            "azimuth": 0.5, "elevation": 0.25, "distance": 2.6 * height + 0.8, "target_z": 0.5 * height
        },
        "skeleton": None,
        "force_2d": renderer == "canvas2d",
    }
    if clip is not None:
        data["skeleton"] = _b64(skeleton_beside(clip, robot, kin.joint_pos[0, 1, :2]))
        data["skeleton_joints"] = len(JOINT_INDEX)
        data["bones"] = [list(b) for b in BONES]
    what = traj.prior or "trajectory"
    label = title or f"{robot.name}: {what}, {kin.num_frames} frames at {traj.fps:g} fps"
    script = resources.files("wbr.viz").joinpath("static/viewer.js").read_text(encoding="utf-8")
    summary = _dynamics(traj, robot, kin, data)
    payload = json.dumps(data, separators=(",", ":")).replace("</", "<\\/")
    legend = "robot (meshes)"
    if clip is not None:
        legend += ", human skeleton scaled to the robot's leg length (orange), beside it"
    legend += "; " + summary
    return _TEMPLATE.format(
        title=html.escape(label),
        legend=html.escape(legend),
        data=payload,
        script=script.replace("</", "<\\/"),
    )


def write_viewer(
    path: str | os.PathLike[str],
    traj: RobotTrajectory,
    robot: RobotModel,
    clip: HumanClip | None = None,
    **kwargs: object,
) -> Path:
    """Write ``viewer_html(...)`` to ``path`` atomically; returns the path."""
    page = viewer_html(traj, robot, clip, **kwargs)  # type: ignore[arg-type]  # viewer_html's keyword options, passed through
    with atomic_open(path, "w") as fh:
        fh.write(page)
    return Path(path)


_TEMPLATE = """<!DOCTYPE html>
<html lang="en">
<head>
<meta charset="utf-8">
<title>{title}</title>
<style>
  html, body {{ margin: 0; height: 100%; font: 13px sans-serif; background: #eef2f7; }}
  #wrap {{ display: flex; flex-direction: column; height: 100%; }}
  #view {{ flex: 1; width: 100%; min-height: 0; display: block; cursor: grab; }}
  #bar {{ display: flex; gap: 8px; align-items: center; padding: 6px 10px; background: #dde3ea; }}
  #time {{ flex: 1; }}
  #clock {{ min-width: 330px; font-variant-numeric: tabular-nums; }}
</style>
</head>
<body>
<div id="wrap">
  <div id="bar"><b>{title}</b><span id="status">{legend}; drag to orbit, wheel to zoom</span></div>
  <canvas id="view"></canvas>
  <div id="bar2" style="display:flex;gap:8px;align-items:center;padding:6px 10px;background:#dde3ea">
    <button id="play">pause</button>
    <input id="time" type="range" min="0" max="0" value="0" step="1" style="flex:1">
    <span id="clock"></span>
    <label>speed <select id="speed"><option>0.25</option><option>0.5</option><option selected>1</option><option>2</option></select></label>
  </div>
</div>
<script id="wbr-data" type="application/json">{data}</script>
<script>
{script}
</script>
</body>
</html>
"""
