"""``wbr bench``: it runs the default path on a real clip and its numbers are consistent (no timing thresholds)."""

from __future__ import annotations

import json
import math
from pathlib import Path

import numpy as np
import pytest
from click.testing import CliRunner

from wbr.cli import cli
from wbr.pipeline import STEPS

CLIPS = Path(__file__).resolve().parents[1] / "examples" / "clips"


def _steps_of(run: dict, stage: str) -> float:
    return sum(s["seconds"] for s in run["steps_s"] if s["name"].startswith(stage + "."))


def test_bench_on_a_shipped_clip_writes_consistent_json(tmp_path: Path) -> None:
    """One shipped clip, one second of it, TALOS: the JSON holds every stage, and the numbers add up."""
    out = tmp_path / "bench.json"
    res = CliRunner().invoke(cli, ["bench", str(CLIPS / "walk.npz"), "--robots", "talos", "--seconds", "1",
                                   "--json", str(out)])
    assert res.exit_code == 0, res.output
    assert res.stdout.splitlines()[0].startswith("machine: ")
    d = json.loads(out.read_text())
    assert {"schema", "machine", "options", "startup", "runs", "per_frame"} <= d.keys()
    assert all(p["threads"] == 1 for p in d["machine"]["thread_pools"])
    (startup,) = d["startup"]
    assert startup["robot"] == "talos" and startup["load_robot_s"] >= 0 and startup["solver_s"] > 0
    real = [r for r in d["runs"] if not r["synthetic"]]
    synthetic = [r for r in d["runs"] if r["synthetic"]]
    assert len(real) == 1 and len(synthetic) == 1
    run = real[0]
    clip = d["options"]["clips"][0]
    assert clip["file_frames"] == 123 and run["frames"] == clip["frames"] == 31
    assert (run["prior"], run["balance"], run["refine"]) == ("rotation-copy", "centroidal", "sqp")
    # The coarse stages batch records, each covering its finer steps; all within the whole call.
    assert set(run["stages_s"]) == {"prior", "solve", "refine"}
    names = [s["name"] for s in run["steps_s"]]
    assert set(names) <= set(STEPS) | {n for n in names if n.startswith("fallback.")}
    assert {"prior.targets", "solve.first", "solve.plan", "refine.refine", "check"} <= set(names)
    for stage in ("prior", "solve", "refine"):
        assert 0.0 < _steps_of(run, stage) <= run["stages_s"][stage] + 1e-9
    assert sum(s["seconds"] for s in run["steps_s"]) <= run["path_s"]
    assert sum(run["stages_s"].values()) <= run["path_s"]
    # The per-frame passes: every frame costs a QP, QP time is part of the pass's time.
    assert len(run["passes"]) in (1, 2)
    for p in run["passes"]:
        assert p["frames"] == run["frames"] and p["qp_solves"] >= p["frames"] and 0.0 < p["qp_s"] < p["wall_s"]
    der = run["derived"]
    assert der["qp_solves"] == sum(p["qp_solves"] for p in run["passes"]) > 0
    assert math.isclose(der["path_fps"], run["frames"] / run["path_s"])
    assert der["path_with_startup_fps"] < der["path_fps"]
    # The refinement by phase: the phases make the call, OSQP solves at least once per set-up.
    (rs,) = run["refine_stats"]
    assert rs["frames"] == run["frames"] and rs["windows"] >= 1
    phases = [rs[k] for k in ("setup", "windows_phase", "repair", "fallback", "finish")]
    assert math.isclose(sum(p["seconds"] for p in phases), rs["seconds"], rel_tol=1e-6, abs_tol=1e-6)
    assert rs["seconds"] <= run["stages_s"]["refine"]
    total = rs["total"]
    assert total["window_solves"] >= rs["windows"] and total["iterations"] >= total["window_solves"]
    assert total["osqp_solves"] >= total["osqp_setups"] > 0 and 0.0 < total["osqp_s"] < rs["seconds"]
    # Every SQP iteration solves a chord step or a fresh linearisation's QP (or both, the chord failing).
    assert total["linearisations"] + total["chord_steps"] >= total["iterations"] and total["linearisations"] >= 1
    assert run["write_s"] > 0 and run["metrics_s"] > 0
    # The synthetic row: the refinement alone, marked, cut to the same second.
    syn = synthetic[0]
    assert syn["frames"] == 31 and syn["refine_stats"] and not syn["passes"] and syn["prior"] == ""
    assert "synthetic" in res.stdout


def test_bench_times_the_learned_prior_network_per_clip_and_batched(tmp_path: Path) -> None:
    out = tmp_path / "bench.json"
    res = CliRunner().invoke(cli, ["bench", str(CLIPS / "walk.npz"), str(CLIPS / "gesture.npz"), "--robots", "g1",
                                   "--priors", "learned", "--refine", "none", "--no-synthetic", "--json", str(out)])
    assert res.exit_code == 0, res.output
    (row,) = json.loads(out.read_text())["prior_network"]
    clips = json.loads(out.read_text())["options"]["clips"]
    assert row["robot"] == "g1" and row["clips"] == 2 and row["frames"] == sum(c["frames"] for c in clips)
    # Every whole window of every clip is in the batch, none twice.
    assert row["windows"] == sum(c["frames"] // row["window"] for c in clips) > 0
    assert row["single_fps"] > 0 and row["batch_fps"] > 0
    assert "learned prior's network alone" in res.stdout


def test_bench_per_frame_keeps_the_baseline_comparison(tmp_path: Path) -> None:
    out = tmp_path / "pf.json"
    res = CliRunner().invoke(cli, ["bench", "--per-frame", "--robots", "talos", "--seconds", "1", "--json", str(out)])
    assert res.exit_code == 0, res.output
    rows = json.loads(out.read_text())["per_frame"]
    assert [r["config"] for r in rows] == ["baseline", "static", "zmp"]
    assert all(r["clip"] == "walk.npz" and r["frames"] == 31 and r["stats"]["qp_solves"] >= 31 for r in rows)
    assert "ratio" in res.stdout


@pytest.mark.parametrize(
    ("name", "content", "fragment"),
    [
        ("missing.npz", None, "no such file or directory"),
        ("notes.txt", b"not a clip\n", "not a clip file"),
        ("empty_dir", "dir", "holds no"),
        ("junk.npz", b"PK\x03\x04 truncated", "junk.npz"),
    ],
)
def test_bench_bad_input_fails_cleanly(tmp_path: Path, name: str, content: bytes | str | None, fragment: str) -> None:
    """A bad input: a clear error naming it, exit status 2, no JSON written, nothing solved."""
    path = tmp_path / name
    if content == "dir":
        path.mkdir()
    elif isinstance(content, bytes):
        path.write_bytes(content)
    out = tmp_path / "bench.json"
    res = CliRunner().invoke(cli, ["bench", str(path), "--robots", "talos", "--json", str(out)])
    assert res.exit_code == 2, res.output
    assert fragment in res.output
    assert not out.exists()


def test_bench_rejects_unknown_configuration(tmp_path: Path) -> None:
    out = tmp_path / "bench.json"
    res = CliRunner().invoke(cli, ["bench", str(CLIPS / "walk.npz"), "--balance", "wobbly", "--json", str(out)])
    assert res.exit_code == 2 and "wobbly" in res.output and "centroidal" in res.output
    assert not out.exists()


def test_refine_stats_change_no_result(talos) -> None:
    """Counting the refinement's work leaves every number it computes as it was."""
    from wbr.refine import refine
    from wbr.refine.stats import RefineStats
    from wbr.refine.synthetic import synthetic_clip

    traj, targets, contacts = synthetic_clip(talos, seconds=2.0, fps=30.0, noise_rad=0.01, seed=0)
    got: list[RefineStats] = []
    counted = refine(traj, talos, targets, contacts, "sqp", on_stats=got.append)
    plain = refine(traj, talos, targets, contacts, "sqp")
    for field in ("root_pos", "root_quat_xyzw", "dof_pos", "keypoints"):
        assert np.array_equal(getattr(counted, field), getattr(plain, field)), field
    assert counted.relaxations == plain.relaxations
    (st,) = got
    assert st.frames == traj.num_frames and st.windows_phase.window_solves >= st.windows >= 1
    assert st.total().osqp_setups >= 1 and st.total().iterations >= 1


def test_one_thread_pins_loaded_blas_and_restores() -> None:
    """numpy is loaded before any command runs: its OpenBLAS is pinned all the same, and put back after."""
    import os

    from wbr.bench.threads import one_thread

    env = dict(os.environ)
    with one_thread() as pools:
        assert pools and all(p.threads == 1 for p in pools)
        assert os.environ["OPENBLAS_NUM_THREADS"] == "1"
    with one_thread() as again:
        assert [p.before for p in again] == [p.before for p in pools]
    assert dict(os.environ) == env
