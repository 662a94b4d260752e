"""The foot-contact state machine, transition by transition, on hand-built poses (no placo)."""

from __future__ import annotations

import numpy as np
import pytest

from wbr.skeleton import JOINT_INDEX
from wbr.solve.component import FrameInput
from wbr.solve.config import FeetConfig
from wbr.solve.constraints.feet.state import HARD, RELAXED, SWING, FeetState, FootGeometry

HL, HW = 0.1, 0.05
FPS = 30.0


def _rect() -> np.ndarray:
    return np.array([[HL, HW], [HL, -HW], [-HL, -HW], [-HL, HW]])


def _state(config: FeetConfig | None = None, contacts: np.ndarray | None = None) -> FeetState:
    """Feet with sole rectangles, no hulls, planned on ``contacts`` (T, 2) (default: 20 frames
    of double support) with every target at the origin."""
    geometry = FootGeometry(
        half_sizes=((HL, HW), (HL, HW)),
        clearance_m=(0.0, 0.0),
        footprints=(_rect(), _rect()),
        hull_points=((), ()),  # type: ignore[arg-type]  # no hulls: nothing to raise
        sole_from_ankle=(np.zeros(2), np.zeros(2)),
        feet_gap_m=0.03,
    )
    feet = FeetState(geometry, config)
    cts = np.ones((20, 2), dtype=bool) if contacts is None else contacts
    feet.plan(np.zeros((len(cts), 18, 3)), cts)
    return feet


def _pose(x: float, y: float, z: float, pitch: float = 0.0, yaw: float = 0.0) -> np.ndarray:
    cy, sy, cp, sp = np.cos(yaw), np.sin(yaw), np.cos(pitch), np.sin(pitch)
    out = np.eye(4)
    out[:3, :3] = np.array([[cy, -sy, 0], [sy, cy, 0], [0, 0, 1]]) @ np.array([[cp, 0, sp], [0, 1, 0], [-sp, 0, cp]])
    out[:3, 3] = [x, y, z]
    return out


def _frame(t: int, left: bool, right: bool) -> FrameInput:
    return FrameInput(t, np.zeros((18, 3)), np.array([left, right]), FPS)


LEFT_AT = (0.0, 0.1)
RIGHT_AT = (0.0, -0.1)


def test_a_foot_that_is_down_is_frozen_flat_and_held_hard() -> None:
    feet = _state()
    poses = [_pose(*LEFT_AT, 0.005, yaw=0.3), _pose(*RIGHT_AT, 0.0)]
    cmds = feet.step(_frame(0, True, True), poses)
    assert feet.active == [True, True] and feet.pending == [False, False]
    left = feet.poses[0]
    assert left is not None
    assert np.allclose(left[:3, :3], _pose(0, 0, 0, yaw=0.3)[:3, :3])  # flat, at the yaw reached
    assert left[2, 3] == pytest.approx(1e-4)  # the sole on the ground
    assert all(c.sole == HARD for c in cmds)
    assert feet.version > 0


def test_a_foot_still_up_is_pending_and_pulled_down_over_its_landing_point() -> None:
    feet = _state(contacts=np.array([[False, True]] + [[True, True]] * 5))
    feet.step(_frame(0, False, True), [_pose(*LEFT_AT, 0.1), _pose(*RIGHT_AT, 0.0)])  # the right foot planted
    cmds = feet.step(_frame(1, True, True), [_pose(*LEFT_AT, 0.06), _pose(*RIGHT_AT, 0.0)])
    assert feet.pending[0] and not feet.active[0] and feet.poses[0] is None
    assert cmds[0].sole == SWING
    assert cmds[0].drop_z == pytest.approx(0.06 - feet.config.descent_m_s / FPS)
    assert cmds[0].drop_weight == feet.config.lock_weight
    assert cmds[0].lock_weight == pytest.approx(feet.config.lock_weight)  # the landing pull at full weight


def test_with_no_other_foot_planted_a_nearly_down_foot_is_planted_at_once() -> None:
    feet = _state()
    feet.step(_frame(0, True, False), [_pose(*LEFT_AT, 0.03), _pose(*RIGHT_AT, 0.2)])
    assert feet.active[0] and not feet.pending[0]  # 3 cm < snap_height_m: the base must not jump
    feet2 = _state()
    feet2.step(_frame(0, True, False), [_pose(*LEFT_AT, 0.08), _pose(*RIGHT_AT, 0.2)])
    assert feet2.pending[0] and not feet2.active[0]  # 8 cm: pending


def test_a_foot_snapped_down_from_a_few_centimetres_is_on_the_ground_after_one_frame() -> None:
    """A run's landing foot is planted while still up to ``snap_height_m`` (5 cm) in the air (no
    other foot holds the robot); it must carry load on its next frame, not four frames later: the
    settling target it is held at reaches the ground (lowest point under the dynamics check's
    1 cm) one frame after it was frozen."""
    feet = _state(contacts=np.array([[True, False]] * 5))
    up = _pose(*LEFT_AT, 0.045)
    cmds = feet.step(_frame(0, True, False), [up, _pose(*RIGHT_AT, 0.3)])
    assert feet.active[0] and np.allclose(cmds[0].sole_pose, up)  # held where it was frozen
    cmds = feet.step(_frame(1, True, False), [up, _pose(*RIGHT_AT, 0.3)])
    assert feet.lowest_m(cmds[0].sole_pose, 0) < 0.01
    slow = _state(FeetConfig(settle_m_s=0.3), contacts=np.array([[True, False]] * 5))
    slow.step(_frame(0, True, False), [up, _pose(*RIGHT_AT, 0.3)])
    cmds = slow.step(_frame(1, True, False), [up, _pose(*RIGHT_AT, 0.3)])
    assert slow.lowest_m(cmds[0].sole_pose, 0) > 0.03  # the old speed: 1 cm a frame


def test_a_tilted_frozen_foot_settles_flat_over_frames_then_is_held_at_its_pose() -> None:
    feet = _state()
    tilted = _pose(*LEFT_AT, 0.0, pitch=0.3)
    tilted[2, 3] = -feet.lowest_m(tilted, 0)  # its lowest corner on the ground
    poses = [tilted, _pose(*RIGHT_AT, 0.0)]
    cmds = feet.step(_frame(0, True, True), poses)
    assert np.allclose(cmds[0].sole_pose, tilted)  # held where it came down first
    frames = 0
    while feet.approach[0] is not None:
        frames += 1
        version = feet.version
        cmds = feet.step(_frame(frames, True, True), poses)
        assert frames < 40
    assert feet.version == version + 1  # settled: the support polygon changes once more
    assert frames > 1  # at a bounded speed, not in one frame
    assert np.array_equal(cmds[0].sole_pose, feet.poses[0])


def test_an_ended_contact_releases_the_foot() -> None:
    feet = _state()
    feet.step(_frame(0, True, True), [_pose(*LEFT_AT, 0.0), _pose(*RIGHT_AT, 0.0)])
    version = feet.version
    cmds = feet.step(_frame(1, False, True), [_pose(*LEFT_AT, 0.0), _pose(*RIGHT_AT, 0.0)])
    assert not feet.active[0] and feet.poses[0] is None and feet.version > version
    assert cmds[0].sole == SWING
    assert len(feet.support_polygon()) == 4  # the right foot's sole alone


def test_a_lifting_foot_is_held_in_the_low_band_then_kept_over_the_swing_floor() -> None:
    feet = _state()
    feet.step(_frame(0, True, True), [_pose(*LEFT_AT, 0.0), _pose(*RIGHT_AT, 0.0)])
    cmds = feet.step(_frame(1, False, True), [_pose(*LEFT_AT, 0.0), _pose(*RIGHT_AT, 0.0)])
    assert feet.holding_low() and cmds[0].lock_hard and cmds[0].turn_hard  # horizontal position and orientation held
    assert np.allclose(cmds[0].lock_xy, LEFT_AT)
    assert cmds[0].drop_z == pytest.approx(feet.band_m + feet.config.band_exit_m)  # lifted out of the band
    assert not feet.swing_clear[0]
    high = feet.band_m + feet.config.band_hysteresis_m + 0.01
    cmds = feet.step(_frame(2, False, True), [_pose(*LEFT_AT, high), _pose(*RIGHT_AT, 0.0)])
    assert not feet.holding_low() and not cmds[0].lock_hard
    assert feet.swing_clear[0]  # above the band: kept over the swing floor


def test_the_band_decision_is_kept_through_a_frames_substeps() -> None:
    feet = _state()
    feet.step(_frame(0, True, True), [_pose(*LEFT_AT, 0.0), _pose(*RIGHT_AT, 0.0)])
    feet.step(_frame(1, False, True), [_pose(*LEFT_AT, 0.0), _pose(*RIGHT_AT, 0.0)])
    cmds = feet.step(_frame(1, False, True), [_pose(*LEFT_AT, 0.2), _pose(*RIGHT_AT, 0.0)])  # same frame, risen
    assert feet.holding_low() and cmds[0].lock_hard


def test_a_held_foot_that_stays_off_the_ground_is_released() -> None:
    feet = _state()
    feet.step(_frame(0, True, True), [_pose(*LEFT_AT, 0.0), _pose(*RIGHT_AT, 0.0)])
    aloft = feet.config.swing_floor_m + 0.002  # off the ground, still in the band
    held = []
    for t in range(1, 6):
        feet.step(_frame(t, False, True), [_pose(*LEFT_AT, aloft), _pose(*RIGHT_AT, 0.0)])
        held.append(feet.holding_low())
    assert held[: feet.config.band_aloft_frames - 1] == [True] * (feet.config.band_aloft_frames - 1)
    assert not held[-1]  # let go: the leg could not lift it out of the band
    feet.step(_frame(6, False, True), [_pose(*LEFT_AT, 0.0), _pose(*RIGHT_AT, 0.0)])
    assert feet.holding_low()  # down again: held again


def test_relaxation_stages_pause_then_band_then_replant_then_soft() -> None:
    feet = _state()
    feet.step(_frame(0, True, True), [_pose(*LEFT_AT, 0.0), _pose(*RIGHT_AT, 0.0)])
    poses = [_pose(*LEFT_AT, 0.02), _pose(*RIGHT_AT, 0.001)]
    feet.approach[0] = _pose(*LEFT_AT, 0.01)  # the left foot still settling, 2 cm up now
    feet.low_xy[1] = np.array(RIGHT_AT)  # (a band hold to relax)
    assert feet.relax(poses) and feet.paused and np.allclose(feet.approach[0], poses[0])  # 1: paused where it is
    assert feet.relax(poses) and not feet.band_hard and feet.hard  # 2: the band holds soft
    assert feet.relax(poses) and feet.replanted  # 3: re-planted where they are
    assert np.allclose(feet.poses[1], poses[1])  # the right foot, down, re-planted as it is
    assert feet.relax(poses) and not feet.hard  # 4: the contacts soft
    assert not feet.relax(poses)  # nothing left
    cmds = feet.step(_frame(0, True, True), poses)
    assert cmds[1].sole == RELAXED
    feet.tighten()
    assert feet.hard and feet.band_hard and not feet.paused and not feet.replanted
    assert feet.low_xy == [None, None]  # a relaxed band hold is taken where the foot is next


def test_early_pauses_only_beside_the_other_foot_and_at_most_a_budget_per_contact() -> None:
    feet = _state()
    feet.step(_frame(0, True, True), [_pose(*LEFT_AT, 0.0), _pose(*RIGHT_AT, 0.0)])
    up = [_pose(*LEFT_AT, 0.02), _pose(*RIGHT_AT, 0.0)]
    feet.approach[0] = _pose(*LEFT_AT, 0.01)
    feet.poses[1] = _pose(0.0, -0.5, 0.0)  # the other foot far away
    assert not feet.pause_settling(up, early=True)
    feet.poses[1] = _pose(0.0, LEFT_AT[1] - 2 * HW - 0.02, 0.0)  # footprints 2 cm apart: beside it
    budget = max(2, int(np.ceil(feet.config.early_pause_s * FPS)))
    for _ in range(budget):
        assert feet.pause_settling(up, early=True)
        feet.tighten()
    assert not feet.pause_settling(up, early=True)  # spent
    assert feet.pause_settling(up)  # as a relaxation stage it still pauses


def test_residual_and_single_hold() -> None:
    feet = _state()
    feet.step(_frame(0, False, True), [_pose(*LEFT_AT, 0.2), _pose(*RIGHT_AT, 0.0)])
    hold = feet.single_hold()
    assert hold is not None and hold[0] == 1
    off = _pose(RIGHT_AT[0] + 0.003, RIGHT_AT[1] + 0.004, 0.0)  # (settling from where it came down, z = 0)
    assert feet.residual_m([_pose(*LEFT_AT, 0.2), off]) == pytest.approx(0.005)
    feet.step(_frame(1, True, True), [_pose(*LEFT_AT, 0.0), _pose(*RIGHT_AT, 0.0)])
    assert feet.single_hold() is None  # two feet hold the robot


def test_snapshot_restores_every_per_frame_field() -> None:
    feet = _state()
    feet.step(_frame(0, True, True), [_pose(*LEFT_AT, 0.005, pitch=0.2), _pose(*RIGHT_AT, 0.0)])
    saved = feet.snapshot()
    before = {k: v.copy() for k, v in saved.items()}
    feet.step(_frame(1, False, False), [_pose(*LEFT_AT, 0.3), _pose(*RIGHT_AT, 0.3)])
    assert feet.active == [False, False]
    version = feet.version
    feet.restore(saved)
    assert feet.active == [True, True] and feet.version > version
    after = feet.snapshot()
    assert before.keys() == after.keys()
    assert all(np.array_equal(before[k], after[k]) for k in before)


def test_landing_points_come_from_the_contacts_first_frame() -> None:
    feet = _state()
    n = 10
    targets = np.zeros((n, 18, 3))
    targets[:, JOINT_INDEX["left_ankle"], :2] = [0.5, 0.1]
    targets[:, JOINT_INDEX["left_toe"], :2] = [0.6, 0.1]
    contacts = np.zeros((n, 2), dtype=bool)
    contacts[6:, 0] = True
    contacts[:, 1] = True
    feet.plan(targets, contacts)
    supports = feet.planned_supports()
    assert len(supports) == n and all(s is not None for s in supports)
    assert len(supports[0]) == 4 and len(supports[8]) > 4  # one foot, then both
    # Just before the landing the foot is pulled over the landing point.
    feet.step(_frame(0, False, True), [_pose(0.0, 0.1, 0.2), _pose(*RIGHT_AT, 0.0)])
    cmds = feet.step(_frame(5, False, True), [_pose(0.0, 0.1, 0.2), _pose(*RIGHT_AT, 0.0)])
    assert cmds[0].lock_xy is not None and np.allclose(cmds[0].lock_xy, [0.5, 0.1])
