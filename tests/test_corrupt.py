"""Pose-estimation-like corruption (``wbr.corrupt``) and ``wbr eval --corrupt``."""

from __future__ import annotations

import dataclasses
import json
import re
from pathlib import Path
from typing import Any

import numpy as np
import pytest
from click.testing import CliRunner

from wbr.cli import cli
from wbr.contacts import detect_contacts
from wbr.corrupt import (
    ARM_JOINTS,
    PRESET_NAMES,
    CorruptionConfig,
    corrupt_clip,
    get_preset,
)
from wbr.io.clip_npz import save_clip_npz
from wbr.io.load import load_clip
from wbr.io.trajectory import load_trajectory_npz
from wbr.metrics import evaluate
from wbr.priors import PRIOR_NAMES, get_prior
from wbr.robot.model import RobotModel
from wbr.skeleton import CANONICAL_JOINTS, JOINT_INDEX
from wbr.types import HumanClip

EXAMPLES = Path(__file__).resolve().parents[1] / "examples" / "clips"
LEFT, RIGHT = list(ARM_JOINTS["left"]), list(ARM_JOINTS["right"])
PELVIS = JOINT_INDEX["pelvis"]


def cut(clip: HumanClip, frames: int) -> HumanClip:
    return dataclasses.replace(clip, positions=clip.positions[:frames])


@pytest.fixture(scope="module")
def walk() -> HumanClip:
    """The shipped walk, its first second (30 frames at 30 fps)."""
    return cut(load_clip(EXAMPLES / "walk.npz"), 30)


@pytest.fixture(scope="module")
def walk_file(walk: HumanClip, tmp_path_factory: pytest.TempPathFactory) -> Path:
    path = tmp_path_factory.mktemp("clips") / "walk1s.npz"
    save_clip_npz(walk, path)
    return path


def test_deterministic_per_seed_and_different_across_seeds(walk: HumanClip) -> None:
    a = corrupt_clip(walk, get_preset("pose-estimator", seed=7))
    b = corrupt_clip(walk, get_preset("pose-estimator", seed=7))
    c = corrupt_clip(walk, get_preset("pose-estimator", seed=8))
    assert np.array_equal(a.clip.positions, b.clip.positions)
    assert np.array_equal(a.missing, b.missing) and np.array_equal(a.swapped, b.swapped)
    assert not np.array_equal(a.clip.positions, c.clip.positions)
    assert not np.array_equal(a.missing, c.missing)
    # The clean clip is left as it was.
    assert np.array_equal(walk.positions, load_clip(EXAMPLES / "walk.npz").positions[:30])


@pytest.mark.parametrize("preset, sigma", [("jitter-1cm", 0.01), ("jitter-2.5cm", 0.025)])
def test_jitter_std_matches_the_config(walk: HumanClip, preset: str, sigma: float) -> None:
    out = corrupt_clip(walk, get_preset(preset, seed=3))
    d = (out.clip.positions - walk.positions).ravel()
    n = d.size  # 30 frames x 18 joints x 3 axes = 1620 samples
    assert n == 1620
    # The sample standard deviation of n Gaussian draws has a relative spread of 1 / sqrt(2n) = 1.8 %:
    # 10 % is more than five spreads. The mean is within four standard errors of 0.
    std = float(np.sqrt(np.sum((d - d.mean()) ** 2) / (n - 1)))
    assert std == pytest.approx(sigma, rel=0.10)
    assert abs(d.mean()) < 4 * sigma / np.sqrt(n)
    assert not out.missing.any() and not out.occluded.any() and not out.swapped.any()


def last_seen(hidden: np.ndarray, t: int, j: int) -> int:
    """The frame a hidden sample is held at: the last observed frame before it, else the first after."""
    before = [s for s in range(t, -1, -1) if not hidden[s, j]]
    return before[0] if before else next(s for s in range(len(hidden)) if not hidden[s, j])


def test_missing_fraction_and_hold(walk: HumanClip) -> None:
    out = corrupt_clip(walk, get_preset("missing-5%", seed=1))
    t, j = walk.positions.shape[:2]
    assert out.missing.shape == (t, j)
    assert int(out.missing.sum()) == round(0.05 * t * j) == 27  # 5 % of 540 joint-frames
    p, clean = out.clip.positions, walk.positions
    for f in range(t):
        for k in range(j):
            s = last_seen(out.missing, f, k) if out.missing[f, k] else f
            if k == PELVIS:  # the pelvis is held in the world frame
                np.testing.assert_allclose(p[f, k], clean[s, k], atol=1e-12)
            else:  # every other joint at its offset from the pelvis
                np.testing.assert_allclose(p[f, k] - p[f, PELVIS], clean[s, k] - clean[s, PELVIS], atol=1e-12)
    assert not np.isnan(p).any()


@pytest.mark.parametrize("count, frames", [(1, 5), (2, 4), (3, 10)])
def test_swap_exchanges_exactly_the_named_frames_arms(walk: HumanClip, count: int, frames: int) -> None:
    out = corrupt_clip(walk, CorruptionConfig(seed=2, swap_count=count, swap_frames=frames))
    sw = out.swapped
    assert sw.sum() == count * frames
    part = len(sw) // count
    for i in range(count):  # one run of `frames` frames in each part of the clip
        inside = np.flatnonzero(sw[i * part:(i + 1) * part])
        assert len(inside) == frames and np.all(np.diff(inside) == 1)
    p, clean = out.clip.positions, walk.positions
    assert np.array_equal(p[sw][:, LEFT], clean[sw][:, RIGHT])
    assert np.array_equal(p[sw][:, RIGHT], clean[sw][:, LEFT])
    others = [k for k in range(len(CANONICAL_JOINTS)) if k not in LEFT + RIGHT]
    assert np.array_equal(p[:, others], clean[:, others])
    assert np.array_equal(p[~sw], clean[~sw])


def test_occlusion_hides_exactly_one_arm_for_the_named_frames(walk: HumanClip) -> None:
    out = corrupt_clip(walk, get_preset("occlude-arm", seed=4))
    rows, cols = np.nonzero(out.occluded)
    frames = np.unique(rows)
    assert len(frames) == 10 and np.all(np.diff(frames) == 1)
    assert set(cols.tolist()) == set(LEFT) and out.occluded.sum() == 10 * len(LEFT)
    p, clean = out.clip.positions, walk.positions
    changed = np.any(p != clean, axis=-1)
    assert not (changed & ~out.occluded).any()  # nothing else moves
    first = int(frames[0])
    held = first - 1 if first > 0 else int(frames[-1]) + 1
    for f in frames:  # the arm keeps its last offset from the pelvis
        np.testing.assert_allclose(p[f, LEFT] - p[f, PELVIS], clean[held, LEFT] - clean[held, PELVIS], atol=1e-12)


def test_pose_estimator_draws_what_its_parts_draw(walk: HumanClip) -> None:
    """Each corruption kind has its own random stream: a combined preset corrupts like its parts."""
    both = corrupt_clip(walk, get_preset("pose-estimator", seed=5))
    assert np.array_equal(both.swapped, corrupt_clip(walk, get_preset("swap", seed=5)).swapped)
    assert np.array_equal(both.missing, corrupt_clip(walk, get_preset("missing-5%", seed=5)).missing)
    visible = ~both.hidden
    jit = corrupt_clip(walk, get_preset("jitter-2.5cm", seed=5)).clip.positions
    swapped = both.swapped[:, None] & np.isin(np.arange(18), LEFT + RIGHT)[None, :]
    keep = visible & ~swapped & ~both.hidden[:, [PELVIS]]  # a hidden pelvis carries its whole frame
    np.testing.assert_array_equal(both.clip.positions[keep], jit[keep])


def test_config_and_preset_errors(walk: HumanClip) -> None:
    bad: list[tuple[str, Any, str]] = [
        ("jitter_m", -0.01, "metres >= 0"),
        ("jitter_m", float("nan"), "finite"),
        ("missing_fraction", 1.0, "[0, 1)"),
        ("seed", -1, "integer >= 0"),
        ("swap_count", 1.5, "integer >= 0"),
        ("occlusion_arm", "middle", "left, right"),
    ]
    for field, value, expected in bad:
        kwargs: dict[str, Any] = {field: value}
        with pytest.raises(ValueError, match=rf"CorruptionConfig\.{field}: expected .*{re.escape(expected)}"):
            CorruptionConfig(**kwargs)
    with pytest.raises(ValueError, match="swap_frames"):
        CorruptionConfig(swap_count=1, swap_frames=0)
    with pytest.raises(ValueError, match="expected one of jitter-1cm"):
        get_preset("blur")
    with pytest.raises(ValueError, match="occlusion_frames = 10 is longer than the clip"):
        corrupt_clip(cut(walk, 6), get_preset("occlude-arm"), "w.npz")
    with pytest.raises(ValueError, match="swap_count = 3 swaps of swap_frames = 5"):
        corrupt_clip(cut(walk, 12), CorruptionConfig(swap_count=3, swap_frames=5))


def test_every_prior_runs_on_a_corrupted_clip(walk: HumanClip, talos: RobotModel) -> None:
    cfg = CorruptionConfig(seed=0, jitter_m=0.025, missing_fraction=0.3, swap_count=2, swap_frames=5,
                           occlusion_arm="right", occlusion_frames=10)
    bad = corrupt_clip(walk, cfg).clip
    assert not np.isnan(bad.positions).any()
    contacts = detect_contacts(bad)
    for name in PRIOR_NAMES:
        targets = get_prior(name)(bad, talos, contacts)
        assert targets.positions.shape == (30, 18, 3), name
        assert np.isfinite(targets.positions).all(), name


def test_eval_corrupt_table_and_fidelity_against_the_clean_clip(
    walk: HumanClip, walk_file: Path, talos: RobotModel, tmp_path: Path
) -> None:
    out = tmp_path / "ev"
    res = CliRunner().invoke(cli, ["eval", str(walk_file), "--robot", "talos", "--priors", "ik-only,rotation-copy",
                                   "--corrupt", "pose-estimator", "--no-plots", "-o", str(out)])
    assert res.exit_code == 0, res.output
    md = (out / "report.md").read_text()
    section = md.split("## Clean and corrupted input")[1].split("\n## ")[0]
    rows = [line for line in section.splitlines() if line.startswith(("| clean", "| pose-"))]
    assert [r.split("|")[1:3] for r in rows] == [
        [" clean ", " ik-only "], [" clean ", " rotation-copy "],
        [" pose-estimator ", " ik-only "], [" pose-estimator ", " rotation-copy "],
    ]
    assert "clean and corrupted input" in res.output
    doc = json.loads((out / "metrics.json").read_text())
    got = {(r["prior"], r["input"]): r["values"] for r in doc["results"]}
    assert set(got) == {(p, i) for p in ("ik-only", "rotation-copy") for i in ("clean", "pose-estimator")}
    # Rotation copy lays the input's bone directions on the robot: jittered and swapped directions
    # are further from the clean ones. (Not asserted for ik-only, nor for hands/feet: noise
    # inflates the clip's bone lengths, hence ik-only's scale, and changes the detected contacts,
    # which can move the robot either way.)
    clean, noisy = got[("rotation-copy", "clean")], got[("rotation-copy", "pose-estimator")]
    assert noisy["bone_cosine"] < clean["bone_cosine"] - 0.01
    # The corrupted run is judged against the clean clip, not the clip it was solved from.
    traj = load_trajectory_npz(out / "trajectories" / "walk1s_rotation-copy_pose-estimator.npz")
    assert evaluate(traj, talos, walk).as_dict()["bone_cosine"] == pytest.approx(
        got[("rotation-copy", "pose-estimator")]["bone_cosine"], rel=1e-12)
    noisy_clip = corrupt_clip(walk, get_preset("pose-estimator")).clip
    assert evaluate(traj, talos, noisy_clip)["bone_cosine"] != pytest.approx(
        got[("rotation-copy", "pose-estimator")]["bone_cosine"], rel=1e-6)
    csv_head = (out / "metrics.csv").read_text().splitlines()[0]
    assert csv_head == "clip,prior,input,metric,unit,value"


@pytest.mark.parametrize("args, names", [
    (["--corrupt", "blur"], ["--corrupt", "'blur'", "pose-estimator"]),
    (["--corrupt", "swap,,jitter-1cm"], ["--corrupt", "empty name"]),
    (["--corrupt", "swap,swap"], ["--corrupt", "twice"]),
    (["--corrupt", "swap", "--corrupt-seed", "-1"], ["--corrupt-seed", "x>=0"]),
    (["--corrupt", "swap", "--corrupt-seed", "x"], ["--corrupt-seed", "integer"]),
])
def test_eval_corrupt_bad_options(walk_file: Path, tmp_path: Path, args: list[str], names: list[str]) -> None:
    out = tmp_path / "ev"
    res = CliRunner().invoke(cli, ["eval", str(walk_file), "--robot", "talos", "--no-plots", "-o", str(out), *args])
    assert res.exit_code != 0
    for n in names:
        assert n in res.output, res.output
    assert not out.exists()


def test_eval_corrupt_clip_too_short(walk: HumanClip, tmp_path: Path) -> None:
    short = tmp_path / "short.npz"
    save_clip_npz(cut(walk, 8), short)
    out = tmp_path / "ev"
    res = CliRunner().invoke(cli, ["eval", str(short), "--robot", "talos", "--no-plots", "-o", str(out),
                                   "--corrupt", "swap,occlude-arm"])
    assert res.exit_code != 0
    assert "--corrupt" in res.output and "occlusion_frames = 10 is longer than the clip (8 frames)" in res.output
    assert str(short) in res.output
    assert not out.exists()


def test_eval_corrupt_needs_clips(walk_file: Path, tmp_path: Path) -> None:
    res = CliRunner().invoke(cli, ["eval", "--trajectory", str(walk_file), "--corrupt", "swap", "-o", str(tmp_path / "x")])
    assert res.exit_code != 0 and "--corrupt" in res.output


def test_presets_are_valid_and_named() -> None:
    assert PRESET_NAMES == ("jitter-1cm", "jitter-2.5cm", "missing-5%", "swap", "occlude-arm", "pose-estimator")
    for name in PRESET_NAMES:
        cfg = get_preset(name, seed=11)
        assert cfg.seed == 11 and not cfg.is_clean and cfg.describe() != "none"
    assert CorruptionConfig().is_clean
