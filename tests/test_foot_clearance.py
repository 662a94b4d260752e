"""The optional minimum foot clearance component on the shipped walk (one new file, no solver edit)."""

from __future__ import annotations

from pathlib import Path

import numpy as np
import pytest

from wbr.io.clip_npz import load_clip_npz
from wbr.pipeline import prepare
from wbr.robot.model import load_robot
from wbr.solve.config import SolverConfig
from wbr.solve.constraints import registry
from wbr.solve.constraints.clearance import FootClearance
from wbr.solve.frame_solver import FrameSolver

CLIPS = Path(__file__).resolve().parents[1] / "examples" / "clips"


def test_it_is_registered_and_off_by_default() -> None:
    assert "foot_clearance" in registry.names()
    assert SolverConfig().extra_components == ()
    with pytest.raises(ValueError, match="unknown component 'nope'"):
        registry.create("nope", None)  # type: ignore[arg-type]


@pytest.mark.parametrize("clearance_m", [0.05])
def test_swing_feet_keep_their_clearance_on_the_walk(clearance_m: float) -> None:
    robot = load_robot("talos")
    _, contacts, targets = prepare(load_clip_npz(CLIPS / "walk.npz"), robot)
    fs = FrameSolver(robot, SolverConfig(extra_components=("foot_clearance",), foot_clearance_m=clearance_m))
    traj = fs.solve(targets, contacts)
    assert fs.stack is not None
    comp = next(c for c in fs.stack.components if isinstance(c, FootClearance))
    heights = np.array([h for _, _, h in comp.heights])
    assert len(heights) > 100  # both feet swing many frames
    assert heights.min() >= clearance_m - 1e-3  # the avoidance margin's linearisation: within 1 mm
    assert not any(r.constraint == "foot_clearance" for r in traj.relaxations)
    plain = FrameSolver(robot).solve(targets, contacts)
    assert not np.array_equal(plain.dof_pos, traj.dof_pos)  # it changed the motion
