"""The collision constraint's pairs while the floating base moves further than the trigger in one QP.

placo is handed only the pairs within the trigger distance; a frame whose step sinks a body
through a plane with its pair left out hands it every body-plane pair for the rest of the frame
(``wbr.solve.constraints.collision.CollisionAvoidance``).
"""

from __future__ import annotations

import dataclasses

import numpy as np
import pytest
from conftest import assert_main_job_targets

from wbr.robot.model import RobotModel
from wbr.solve.component import ClipInput, FrameInput
from wbr.solve.constraints.collision import GROUND, WIDE_TRIGGER_M, CollisionAvoidance


def _plane_pairs(ca: CollisionAvoidance, pairs: set[tuple[int, int]]) -> set[tuple[int, int]]:
    return {p for p in pairs if not ca._live[p[1]]}


def test_a_body_sunk_through_the_ground_unseen_widens_the_frames_pairs(talos: RobotModel) -> None:
    """TALOS 0.3 m up: no body-plane pair is within the trigger, none is handed to placo. Moved
    0.4 m down in one step (10 cm under the ground), the step check reports the ground, and the
    frame's next QPs hold every active body-plane pair with placo's trigger beyond any body's
    height; the next frame hands the pairs within the trigger again."""
    from wbr.robot.kinematics import rest_keypoints
    from wbr.solve.frame_solver import FrameSolver

    fs = FrameSolver(talos)
    targets = np.repeat(rest_keypoints(talos)[None], 3, axis=0)
    _, stack = fs.build(np.ones(targets.shape[1]), 30.0)
    stack.prepare(ClipInput(targets, np.zeros((3, 2), dtype=bool), 30.0))
    ca = next(c for c in stack.components if isinstance(c, CollisionAvoidance))
    pr = fs.placo_robot
    fs._initial_state(targets[0])
    q = np.array(pr.state.q)
    frame = FrameInput(1, targets[1], np.zeros(2, dtype=bool), 30.0)

    q_up = q.copy()
    q_up[2] += 0.3
    pr.state.q = q_up
    pr.update_kinematics()
    stack.update(frame, pr)
    ca.sync()
    assert not _plane_pairs(ca, ca._handed or set())  # everything far above the ground

    q_down = q.copy()
    q_down[2] -= 0.1
    pr.state.q = q_down
    pr.update_kinematics()
    assert ca.check_step(pr) == GROUND
    ca.sync()
    every = _plane_pairs(ca, set(ca._active_pairs()[0]))
    assert every and _plane_pairs(ca, ca._handed or set()) == every
    assert ca._constraint is not None and ca._constraint.self_collisions_trigger == WIDE_TRIGGER_M

    pr.state.q = q_up
    pr.update_kinematics()
    stack.update(dataclasses.replace(frame, index=2), pr)
    ca.sync()
    assert not _plane_pairs(ca, ca._handed or set())
    assert ca._constraint.self_collisions_trigger == ca.trigger


@pytest.mark.slow
def test_romeo_keeps_above_the_ground_through_a_fast_dance(mocap_dir) -> None:
    """Romeo on the Bandai short dance (static balance, per frame, 30 fps, whole clip): its legs
    lag the dance by up to 55 cm and a contact starts with the foot 17 cm up, no foot planted;
    the tracking then moved the floating base by 20-28 cm per QP, through the ground with the
    pairs out of the QP (182 mm deep). Every hard target holds."""
    from wbr.io.load import load_clip
    from wbr.metrics import evaluate
    from wbr.pipeline import solve_clip
    from wbr.robot.model import load_robot

    path = mocap_dir / "bandai-namco-1" / "dataset-1_dance-short_normal_001.bvh"
    if not path.is_file():
        pytest.skip(f"{path} is not in the corpus")
    clip = load_clip(path)
    step = max(1, round(clip.fps / 30.0))
    clip = dataclasses.replace(clip, positions=clip.positions[::step], fps=clip.fps / step)
    traj = solve_clip(clip, "romeo", "rotation-copy", balance="static", refine="none")
    assert_main_job_targets(evaluate(traj, load_robot("romeo"), clip).values)
