"""Nested frozen configurations to TOML and back (``wbr.config``)."""

from __future__ import annotations

import dataclasses
from dataclasses import dataclass, field

import pytest

from wbr.config import ConfigError, from_toml, to_toml
from wbr.solve.config import FeetConfig, SolverConfig, SubstepConfig


@dataclass(frozen=True)
class _Inner:
    depth_m: float = 0.1
    names: tuple[str, ...] = ("a", 'b "quoted"')


@dataclass(frozen=True)
class _Middle:
    count: int = 3
    inner: _Inner = field(default_factory=_Inner)


@dataclass(frozen=True)
class _Outer:
    flag: bool = False
    label: str = "x\ty"
    tiny: float = 1e-300
    third: float = 1.0 / 3.0
    middle: _Middle = field(default_factory=_Middle)
    optional: float | None = 2.0


def test_the_solver_config_round_trips_bit_for_bit() -> None:
    config = SolverConfig(
        balance="zmp",
        max_substeps=6,
        extra_components=("foot_clearance",),
        feet=FeetConfig(lock_s=0.123456789012345, settle_rad_s=2.0 / 3.0),
        substeps=SubstepConfig(crossing_scales=(0.7, 0.3, 0.1)),
    )
    text = to_toml(config)
    assert from_toml(SolverConfig, text) == config
    assert from_toml(SolverConfig, to_toml(SolverConfig())) == SolverConfig()


def test_deeper_nesting_strings_and_unions_round_trip() -> None:
    value = _Outer(flag=True, middle=_Middle(count=-2, inner=_Inner(depth_m=-0.0, names=())))
    text = to_toml(value)
    assert "[middle.inner]" in text
    back = from_toml(_Outer, text)
    assert back == value and str(back.middle.inner.depth_m) == "-0.0"
    assert from_toml(_Outer, to_toml(_Outer())) == _Outer()


def test_a_partial_text_keeps_the_defaults() -> None:
    config = from_toml(SolverConfig, "balance = 'zmp'\n[feet]\nswing_floor_m = 0.02\n")
    assert config == dataclasses.replace(SolverConfig(balance="zmp"), feet=FeetConfig(swing_floor_m=0.02))


@pytest.mark.parametrize(
    ("text", "message"),
    [
        ("bogus = 1\n", "unknown key(s) ['bogus']"),
        ("[feet]\nlock_s = 'slow'\n", "feet.lock_s: expected a number"),
        ("[feet]\nlock_s = -1.0\n", "FeetConfig.lock_s: expected a value > 0"),
        ("max_substeps = 2.5\n", "max_substeps: expected an integer"),
        ("balance = 'dance'\n", "SolverConfig.balance: expected one of"),
        ("ground = 1\n", "ground: expected true or false"),
        ("[substeps]\ncrossing_scales = 0.5\n", "substeps.crossing_scales: expected an array"),
        ("balance = \n", "not valid TOML"),
    ],
)
def test_bad_texts_name_the_file_the_key_and_what_was_expected(text: str, message: str) -> None:
    with pytest.raises(ConfigError, match="^my.toml: ") as err:
        from_toml(SolverConfig, text, "my.toml")
    assert message in str(err.value)


def test_a_trajectory_keeps_its_solver_config(tmp_path) -> None:
    import numpy as np

    from wbr.io.trajectory import load_trajectory_npz, save_trajectory_npz
    from wbr.types import RobotTrajectory

    config = SolverConfig(balance="zmp", feet=FeetConfig(lock_s=0.2))
    quat = np.tile([0.0, 0.0, 0.0, 1.0], (3, 1))
    traj = RobotTrajectory(np.zeros((3, 3)), quat, ("j",), np.zeros((3, 1)), 30.0, "talos", config_toml=to_toml(config))
    back = load_trajectory_npz(save_trajectory_npz(traj, tmp_path / "t.npz"))
    assert from_toml(SolverConfig, back.config_toml) == config


def test_wbr_solve_reads_a_config_file_and_records_it(tmp_path) -> None:
    from pathlib import Path

    from click.testing import CliRunner

    from wbr.cli import cli
    from wbr.io.trajectory import load_trajectory_npz

    clip = Path(__file__).resolve().parents[1] / "examples" / "clips" / "walk.npz"
    bad = tmp_path / "bad.toml"
    bad.write_text("[feet]\nlock_s = -1\n")
    out = tmp_path / "out.npz"
    res = CliRunner().invoke(cli, ["solve", str(clip), "--refine", "none", "-q", "--config", str(bad), "-o", str(out)])
    assert res.exit_code == 2 and "FeetConfig.lock_s: expected a value > 0" in res.output and not out.exists()
    misspelt = tmp_path / "misspelt.toml"
    misspelt.write_text("extra_components = ['com_sped']\n")
    res = CliRunner().invoke(cli, ["solve", str(clip), "--refine", "none", "-q", "--config", str(misspelt), "-o", str(out)])
    assert res.exit_code == 2 and "misspelt.toml" in res.output and "'com_sped'" in res.output, res.output
    assert "com_speed" in res.output and not out.exists()
    good = tmp_path / "good.toml"
    good.write_text("balance = 'zmp'\n[feet]\nlock_s = 0.12\n")
    res = CliRunner().invoke(cli, ["solve", str(clip), "-r", "g1", "--refine", "none", "-q", "--config", str(good), "-o", str(out)])
    assert res.exit_code == 0, res.output
    recorded = from_toml(SolverConfig, load_trajectory_npz(out).config_toml)
    assert recorded == SolverConfig(balance="zmp", feet=FeetConfig(lock_s=0.12))
