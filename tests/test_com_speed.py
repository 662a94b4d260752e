"""The optional CoM speed bound (``wbr.solve.constraints.com_speed``): hand-computed pieces, and on
the shipped walk the CoM held to a bound the walk itself breaks."""

from __future__ import annotations

import dataclasses
from pathlib import Path

import numpy as np
import pytest

from wbr.io.clip_npz import load_clip_npz
from wbr.metrics.kinematics import compute_kinematics
from wbr.pipeline import prepare
from wbr.robot.model import RobotModel
from wbr.solve.config import SolverConfig
from wbr.solve.constraints import registry
from wbr.solve.constraints.com_speed import ComSpeed, octagon, pelvis_speed_max
from wbr.solve.frame_solver import FrameSolver

CLIPS = Path(__file__).resolve().parents[1] / "examples" / "clips"


def test_it_is_registered_and_off_by_default() -> None:
    assert "com_speed" in registry.names()
    assert "com_speed" not in SolverConfig().extra_components
    with pytest.raises(ValueError, match="com_speed_margin_m_s"):
        SolverConfig(com_speed_margin_m_s=-0.1)


def test_pelvis_speed_is_the_largest_central_difference() -> None:
    targets = np.zeros((5, 18, 3))
    targets[:, 0, 0] = [0.0, 0.1, 0.2, 0.4, 0.4]  # at 10 fps: 1.0, 1.5, 1.0 m/s
    targets[:, 0, 2] = [0.0, 5.0, 0.0, 5.0, 0.0]  # height does not count
    targets[:, 3, 1] = np.arange(5.0)  # nor another keypoint
    assert pelvis_speed_max(targets, 10.0) == pytest.approx(1.5)
    assert pelvis_speed_max(targets[:2], 10.0) == 0.0


def test_the_octagon_is_clockwise_and_inside_its_circle() -> None:
    pts = np.array(octagon(np.array([1.0, -2.0]), 0.5))
    np.testing.assert_allclose(np.linalg.norm(pts - [1.0, -2.0], axis=1), 0.5)
    x, y = pts[:, 0], pts[:, 1]
    area = 0.5 * float(np.sum(x * np.roll(y, -1) - np.roll(x, -1) * y))
    assert area == pytest.approx(-2.0 * np.sqrt(2.0) * 0.25)  # clockwise: negative; 2√2 r²


def test_the_com_keeps_to_the_bound_the_walk_breaks(talos: RobotModel) -> None:
    """The shipped walk with its pelvis target held still: the bound is then the margin alone
    (0.1 m/s, 3.3 mm a frame), which the walk's CoM (about 1 m/s) breaks on most frames without
    the component and on none with it (within 0.5 mm: the CoM's linearisation in each QP), but
    for frames that relaxed a hard constraint: their correction passes may take more time than
    the frame's (within twice the bound here)."""
    clip = load_clip_npz(CLIPS / "walk.npz")
    clip = dataclasses.replace(clip, positions=clip.positions[:45])
    _, contacts, targets = prepare(clip, talos)
    pos = targets.positions.copy()
    pos[:, 0, :2] = pos[0, 0, :2]
    targets = dataclasses.replace(targets, positions=pos)
    bound = 0.1 / targets.fps

    def steps(config: SolverConfig) -> tuple[np.ndarray, np.ndarray, FrameSolver]:
        fs = FrameSolver(talos, config)
        traj = fs.solve(targets, contacts)
        com = compute_kinematics(talos, traj).com[:, :2]
        relaxed = np.zeros(traj.num_frames, dtype=bool)
        relaxed[[r.frame for r in traj.relaxations]] = True
        return np.linalg.norm(np.diff(com, axis=0), axis=1), relaxed[1:], fs

    free, _, _ = steps(SolverConfig(balance="static"))
    held, relaxed, fs = steps(SolverConfig(balance="static", extra_components=("com_speed",), com_speed_margin_m_s=0.1))
    assert np.mean(free > 2.0 * bound) > 0.3
    assert fs.stack is not None
    comp = next(c for c in fs.stack.components if isinstance(c, ComSpeed))
    assert comp.speed_m_s == pytest.approx(0.1)
    assert (~relaxed).sum() > 10
    assert np.max(held[~relaxed]) <= bound + 5e-4
    assert np.max(held) <= 2.0 * bound
