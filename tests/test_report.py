"""Report writer (report.md / metrics.csv / metrics.json / plots) and the ``wbr eval`` / ``wbr plot`` CLI."""

from __future__ import annotations

import csv
import json
import math
from dataclasses import replace
from pathlib import Path

import numpy as np
import pytest
from conftest import standing as standing_still
from click.testing import CliRunner

from wbr.cli import cli
from wbr.io.trajectory import save_trajectory_npz
from wbr.metrics import METRIC_NAMES, evaluate
from wbr.metrics.spec import SPEC_BY_NAME
from wbr.report import EvalResult, write_report
from wbr.report.tables import aggregate, best_columns, markdown_table
from wbr.robot.model import RobotModel
from wbr.types import RobotTrajectory

EXAMPLES = Path(__file__).resolve().parents[1] / "examples" / "clips"




def standing(robot: RobotModel, frames: int = 20, prior: str = "") -> RobotTrajectory:
    return standing_still(robot, frames=frames, prior=prior)


def sunk(robot: RobotModel, depth: float, prior: str) -> RobotTrajectory:
    t = standing(robot, prior=prior)
    return replace(t, root_pos=t.root_pos - [0.0, 0.0, depth])


@pytest.fixture(scope="module")
def results(talos: RobotModel) -> list[EvalResult]:
    out = []
    for clip, depth_a, depth_b in (("clip_a", 0.0, 0.05), ("clip_b", 0.02, 0.01)):
        for prior, depth in (("good", depth_a), ("bad", depth_b)):
            traj = sunk(talos, depth, prior)
            out.append(EvalResult(clip, prior, evaluate(traj, talos), traj, 0.5))
    return out


def test_best_value_marking() -> None:
    lower, higher = SPEC_BY_NAME["penetration_max_m"], SPEC_BY_NAME["contact_f1"]
    assert best_columns(lower, [0.3, 0.1, 0.2]) == {1}
    assert best_columns(higher, [0.3, 0.1, 0.3]) == {0, 2}
    assert best_columns(lower, [math.nan, 0.1]) == set()  # nothing to compare against
    table = markdown_table(["a", "b"], {"a": {"penetration_max_m": 0.1}, "b": {"penetration_max_m": 0.2}})
    row = next(line for line in table.splitlines() if line.startswith("| ground penetration, max"))
    assert row.endswith("| **0.1** | 0.2 |")


def test_write_report_files(results: list[EvalResult], talos: RobotModel, tmp_path: Path) -> None:
    files = write_report(results, talos, tmp_path)
    md = files.report_md.read_text()
    assert "## Aggregate (mean over 2 clip(s))" in md
    assert "## Clip: clip_a" in md and "## Clip: clip_b" in md
    # clip_a: "good" stands on the floor, "bad" is 5 cm deep; clip_b: 2 cm vs 1 cm.
    section_a = md.split("## Clip: clip_a")[1].split("## Clip: clip_b")[0]
    row_a = next(line for line in section_a.splitlines() if line.startswith("| ground penetration, max"))
    cells = [c.strip() for c in row_a.strip("|").split("|")]
    assert cells[3].startswith("**") and not cells[4].startswith("**")

    # CSV: every metric of every result, values identical to the Metrics objects.
    rows = list(csv.DictReader(files.metrics_csv.open()))
    per_result = [r for r in rows if r["clip"] != "mean"]
    assert len(per_result) == len(results) * len(METRIC_NAMES)
    for r in per_result:
        m = next(x.metrics for x in results if x.clip == r["clip"] and x.prior == r["prior"])
        v = m[r["metric"]]
        assert (r["value"] == "" and math.isnan(v)) or float(r["value"]) == v
        assert r["unit"] == SPEC_BY_NAME[r["metric"]].unit

    # JSON: strict (no NaN), aggregate = mean over clips.
    doc = json.loads(files.metrics_json.read_text())
    assert doc["robot"] == "talos"
    assert [m["name"] for m in doc["metrics"]] == list(METRIC_NAMES)
    assert doc["results"][0]["values"]["bone_cosine"] is None  # no human clip
    good = [x.metrics["penetration_max_m"] for x in results if x.prior == "good"]
    assert doc["aggregate"]["good"]["penetration_max_m"] == pytest.approx(np.mean(good))
    assert aggregate(results)["bad"]["penetration_max_m"] == pytest.approx(
        np.mean([x.metrics["penetration_max_m"] for x in results if x.prior == "bad"])
    )

    # Figures: bars + joints and feet for each trajectory, real PNGs with content.
    import matplotlib.image as mpimg

    names = {p.name for p in files.figures}
    assert "metrics_bars.png" in names and "feet_clip_a_good.png" in names and "joints_clip_b_bad.png" in names
    assert len(files.figures) == 1 + 3 * len(results)
    img = mpimg.imread(tmp_path / "metrics_bars.png")
    assert img.ndim == 3 and np.ptp(img[..., :3]) > 0.5
    for p in files.figures:
        assert f"({p.name})" in md


def test_eval_external_trajectories(talos: RobotModel, tmp_path: Path) -> None:
    """Trajectories written by another tool are evaluated as they are, without re-solving."""
    a = save_trajectory_npz(sunk(talos, 0.03, "other-tool"), tmp_path / "other.npz")
    b = save_trajectory_npz(sunk(talos, 0.0, ""), tmp_path / "mine.npz")
    out = tmp_path / "out"
    res = CliRunner().invoke(cli, ["eval", "--trajectory", str(a), "--trajectory", str(b), "-o", str(out), "--no-plots"])
    assert res.exit_code == 0, res.output
    doc = json.loads((out / "metrics.json").read_text())
    by_prior = {r["prior"]: r["values"] for r in doc["results"]}
    assert set(by_prior) == {"other-tool", "mine"}  # unnamed prior -> file stem
    from wbr.io.trajectory import load_trajectory_npz

    expected = evaluate(load_trajectory_npz(a), talos).as_dict()
    assert by_prior["other-tool"] == pytest.approx(expected, nan_ok=True)
    assert by_prior["other-tool"]["penetration_max_m"] > 0.03
    assert "ground penetration, max" in res.output


def test_eval_trajectory_of_unknown_robot_needs_robot(talos: RobotModel, tmp_path: Path) -> None:
    p = save_trajectory_npz(replace(standing(talos), robot=""), tmp_path / "anon.npz")
    res = CliRunner().invoke(cli, ["eval", "--trajectory", str(p), "-o", str(tmp_path / "o")])
    assert res.exit_code != 0 and "--robot" in res.output


def test_eval_trajectory_length_mismatch_is_an_error(talos: RobotModel, tmp_path: Path) -> None:
    from wbr.io.clip_npz import save_clip_npz
    from wbr.skeleton import CANONICAL_JOINTS, CANONICAL_PARENTS
    from wbr.types import HumanClip

    rng = np.random.default_rng(0)
    pos = rng.normal(size=(7, 18, 3)) * 0.1 + [0, 0, 1]
    clip = save_clip_npz(HumanClip(pos, CANONICAL_JOINTS, np.array(CANONICAL_PARENTS), 30.0, "canonical"),
                         tmp_path / "c.npz")
    traj = save_trajectory_npz(standing(talos, frames=20), tmp_path / "t.npz")
    res = CliRunner().invoke(cli, ["eval", "--trajectory", str(traj), "--clip", str(clip), "-o", str(tmp_path / "o")])
    assert res.exit_code == 2
    assert "7 frames" in res.output and "20" in res.output


def test_plot_command(talos: RobotModel, tmp_path: Path) -> None:
    p = save_trajectory_npz(sunk(talos, 0.01, "x"), tmp_path / "t.npz")
    res = CliRunner().invoke(cli, ["plot", str(p), "-o", str(tmp_path)])
    assert res.exit_code == 0, res.output
    assert (tmp_path / "joints_t_x.png").stat().st_size > 1000
    assert (tmp_path / "feet_t_x.png").stat().st_size > 1000


def test_expand_clip_directories(tmp_path: Path) -> None:
    from wbr.cli.eval_cmd import expand_clips

    for name in ("b.bvh", "a.npz", "notes.txt"):
        (tmp_path / name).write_text("")
    assert [p.name for p in expand_clips([str(tmp_path)])] == ["a.npz", "b.bvh"]


def test_eval_solves_clips_with_each_prior(tmp_path: Path) -> None:
    """End to end on a short clip: both priors solved by the same solver, one column each."""
    pytest.importorskip("wbr.pipeline")
    from wbr.io.clip_npz import load_clip_npz, save_clip_npz

    src = EXAMPLES / "gesture.npz"
    if not src.is_file():
        pytest.skip(f"{src} not present")
    clip = load_clip_npz(src)
    short = save_clip_npz(replace(clip, positions=clip.positions[:20]), tmp_path / "clips" / "short.npz")
    out = tmp_path / "out"
    res = CliRunner().invoke(
        cli, ["eval", str(short.parent), "--robot", "talos", "--priors", "ik-only,rotation-copy", "-o", str(out), "--no-plots"]
    )
    assert res.exit_code == 0, res.output
    doc = json.loads((out / "metrics.json").read_text())
    assert [(r["clip"], r["prior"]) for r in doc["results"]] == [("short", "ik-only"), ("short", "rotation-copy")]
    assert all(r["frames"] == 20 for r in doc["results"])
    assert all(r["values"]["bone_cosine"] is not None for r in doc["results"])
    assert (out / "trajectories" / "short_ik-only.npz").is_file()
