"""A relaxed frame's problem is saved and re-solved to the same configuration, bit for bit."""

from __future__ import annotations

from pathlib import Path

import numpy as np
import pytest

from wbr.errors import SolverError
from wbr.io.clip_npz import load_clip_npz
from wbr.pipeline import prepare
from wbr.robot.kinematics import trajectory_configurations
from wbr.robot.model import load_robot
from wbr.solve.config import SolverConfig
from wbr.solve.frame_solver import FrameSolver
from wbr.solve.replay import load_frame, replay

CLIPS = Path(__file__).resolve().parents[1] / "examples" / "clips"


def test_a_relaxed_frame_replays_to_the_same_bits(tmp_path: Path) -> None:
    robot = load_robot("talos")
    _, contacts, targets = prepare(load_clip_npz(CLIPS / "walk.npz"), robot)
    # Static balance: its walk relaxes frames at the foot switches (the centroidal default's does not).
    traj = FrameSolver(robot, SolverConfig(balance="static"), dump_dir=tmp_path).solve(targets, contacts)
    dumps = sorted(tmp_path.glob("frame_*.npz"))
    relaxed_frames = sorted({r.frame for r in traj.relaxations})
    assert relaxed_frames and [int(p.stem[6:]) for p in dumps] == relaxed_frames  # one file per relaxed frame
    start, recorded = load_frame(dumps[0])
    assert start.names[0] == "collision" and "foot_contact" in start.names
    qs = trajectory_configurations(robot, traj)
    assert np.allclose(recorded.q, qs[start.frame.index], atol=1e-12)  # what the clip's solve gave
    replayed, recorded = replay(dumps[0])
    assert np.array_equal(replayed.q, recorded.q)
    assert replayed.relaxations == recorded.relaxations and recorded.relaxations


def test_a_file_that_is_not_a_dump_is_refused(tmp_path: Path) -> None:
    path = tmp_path / "x.npz"
    np.savez(path, a=np.zeros(2))
    with pytest.raises(SolverError, match="not a wbr frame dump"):
        load_frame(path)
