"""The hard targets' one definition (``wbr.metrics.targets``), on hand-built values and a real trajectory."""

from __future__ import annotations

import math

import numpy as np
from conftest import standing

from wbr.metrics.targets import HARD_TARGETS, hard_target_misses, hard_target_values
from wbr.robot.model import RobotModel


def test_bounds_are_inclusive_except_slip_and_nan_is_not_a_miss() -> None:
    ok = dict(HARD_TARGETS)  # every value at its bound
    assert hard_target_misses(ok) == ("slip_mean_m_s", "slip_frac")  # slip must be strictly below
    ok.update(slip_mean_m_s=0.0, slip_frac=math.nan)
    assert hard_target_misses(ok) == ()
    assert hard_target_misses({**ok, "penetration_max_m": 0.0051}) == ("penetration_max_m",)


def test_a_standing_robot_meets_them_and_one_sunk_into_the_floor_does_not(talos: RobotModel) -> None:
    still = standing(talos, frames=10)
    assert hard_target_misses(hard_target_values(still, talos)) == ()
    sunk = standing(talos, frames=10)
    sunk = type(sunk)(**{**sunk.__dict__, "root_pos": sunk.root_pos - np.array([0.0, 0.0, 0.02])})
    values = hard_target_values(sunk, talos)
    assert values["penetration_max_m"] > 0.019 and "penetration_max_m" in hard_target_misses(values)
