"""`wbr batch` end to end on real clips, robots and worker processes (and a real local Ray).

Clips are the shipped ones cut to 30 frames and solved with ``--refine none`` so each run
takes seconds; a clip "that hangs" is a long one given a short ``--timeout-s``.
"""

from __future__ import annotations

import json
import os
import signal
import subprocess
import sys
import time
from pathlib import Path
from typing import Any

import click
import numpy as np
import pytest
from click.testing import CliRunner

from wbr.batch import BatchConfig, SolveOptions, read_manifest, run_batch
from wbr.batch.inputs import BatchInputError, check_unique_outputs, discover
from wbr.batch.manifest import FAILED, OK, SKIPPED, ClipRecord, ManifestWriter, latest_by_output
from wbr.batch.run import locked
from wbr.cli import cli
from wbr.cli.common import solve_options
from wbr.io.trajectory import load_trajectory_npz

CLIPS = Path(__file__).resolve().parents[1] / "examples" / "clips"
FAST = ["--refine", "none", "--quiet"]
#: Long enough for every 30-frame clip on a loaded 2-core machine, far too short for LONG_FRAMES.
TIMEOUT_S = 5.0
LONG_FRAMES = 8000
CORRUPT_BVH = "HIERARCHY\nROOT Hips\n{\n  OFFSET 0 0\n"


def cut_clip(name: str, dst: Path, frames: int = 30) -> Path:
    """A shipped clip cut to its first ``frames`` frames, written to ``dst``."""
    with np.load(CLIPS / f"{name}.npz") as d:
        data = {k: d[k] for k in d.files}
    data["positions"] = data["positions"][:frames]
    dst.parent.mkdir(parents=True, exist_ok=True)
    np.savez(dst, **data)
    return dst


def long_clip(dst: Path, frames: int = LONG_FRAMES) -> Path:
    """The walk played forwards and backwards until it has ``frames`` frames (continuous motion)."""
    with np.load(CLIPS / "walk.npz") as d:
        data = {k: d[k] for k in d.files}
    there_and_back = np.concatenate([data["positions"], data["positions"][::-1]])
    data["positions"] = np.resize(there_and_back, (frames, *there_and_back.shape[1:]))
    dst.parent.mkdir(parents=True, exist_ok=True)
    np.savez(dst, **data)
    return dst


def mixed_dir(root: Path) -> Path:
    """Two good clips (one in a subfolder), a corrupt BVH and a clip too long for TIMEOUT_S."""
    cut_clip("walk", root / "walk.npz")
    cut_clip("dance", root / "sub" / "dance.npz")
    (root / "sub" / "broken.bvh").write_text(CORRUPT_BVH)
    long_clip(root / "long.npz")
    return root


def batch(args: list[str]) -> Any:
    return CliRunner().invoke(cli, ["batch", *args], catch_exceptions=False)


def by_input(records: list[ClipRecord]) -> dict[str, ClipRecord]:
    return {r.input_rel: r for r in latest_by_output(records).values()}


def trajectory_arrays(path: Path) -> dict[str, np.ndarray]:
    """Every array of a trajectory file but its wall time (which no two runs share)."""
    with np.load(path) as d:
        return {k: d[k] for k in d.files if k != "wall_time_s"}


def temp_files(root: Path) -> list[Path]:
    return [p for p in root.rglob("*") if p.name.endswith(".tmp")]


@pytest.fixture(scope="module")
def mixed_batch(tmp_path_factory: pytest.TempPathFactory) -> tuple[Path, Path, Any]:
    """The mixed directory run once on two local workers: (inputs, OUTDIR, CLI result)."""
    root = tmp_path_factory.mktemp("mixed")
    inputs = mixed_dir(root / "in")
    out = root / "out"
    res = batch([str(inputs), "-r", "talos", "-o", str(out), "-j", "2", "--timeout-s", str(TIMEOUT_S), "--refine", "none"])
    return inputs, out, res


def test_bad_clips_are_recorded_and_the_good_ones_written(mixed_batch: tuple[Path, Path, Any]) -> None:
    _, out, res = mixed_batch
    assert res.exit_code == 1, res.output
    records = by_input(read_manifest(out / "manifest.jsonl"))
    assert set(records) == {"walk.npz", "sub/dance.npz", "sub/broken.bvh", "long.npz"}
    for name in ("walk.npz", "sub/dance.npz"):
        r = records[name]
        assert r.status == OK and r.error is None
        traj = load_trajectory_npz(out / r.output)
        assert traj.num_frames == 30 and traj.robot == "talos"
        assert r.output == f"talos/{name}" and r.frames == 30
        assert set(r.timings_s) >= {"load", "prior", "solve", "refine", "write", "metrics", "total"}
        assert r.metrics["joint_limit_max_rad"] is not None and r.metrics["tracking_mm"] is not None
        assert r.options["refine"] == "none" and r.wbr_version
        assert r.input_sha256 and r.output_sha256 and r.peak_rss_mb and r.peak_rss_mb > 0
    broken = records["sub/broken.bvh"]
    assert broken.status == FAILED and broken.error_kind == "exception" and broken.error_type == "ClipFormatError"
    assert "broken.bvh" in (broken.error or "") and "OFFSET" in (broken.error or "")
    hung = records["long.npz"]
    assert hung.status == FAILED and hung.error_kind == "timeout" and "timed out" in (hung.error or "")
    assert hung.timings_s["total"] >= TIMEOUT_S
    assert not (out / "talos" / "sub" / "broken.npz").exists() and not (out / "talos" / "long.npz").exists()
    assert temp_files(out) == []
    # The summary table: one row per robot, then the failures.
    assert "failed (2):" in res.output and "broken.bvh" in res.output and "[timeout]" in res.output


@pytest.fixture(scope="module")
def ray_session() -> Any:
    """One real local Ray for the module (its start-up costs seconds)."""
    ray = pytest.importorskip("ray")
    ray.init(num_cpus=2, include_dashboard=False, logging_level="WARNING")
    yield ray
    ray.shutdown()


def test_ray_gives_bit_identical_outputs(
    mixed_batch: tuple[Path, Path, Any], ray_session: Any, tmp_path: Path
) -> None:
    inputs, local_out, _ = mixed_batch
    out = tmp_path / "ray"
    res = batch([str(inputs), "-r", "talos", "-o", str(out), "--executor", "ray", "-j", "2",
                 "--timeout-s", str(TIMEOUT_S), *FAST])
    assert res.exit_code == 1, res.output
    local, remote = by_input(read_manifest(local_out / "manifest.jsonl")), by_input(read_manifest(out / "manifest.jsonl"))
    assert {k: r.status for k, r in remote.items()} == {k: r.status for k, r in local.items()}
    assert remote["long.npz"].error_kind == "timeout" and remote["sub/broken.bvh"].error == local["sub/broken.bvh"].error
    for name in ("walk.npz", "sub/dance.npz"):
        a, b = trajectory_arrays(local_out / local[name].output), trajectory_arrays(out / remote[name].output)
        assert a.keys() == b.keys()
        for key in a:
            assert np.array_equal(a[key], b[key]), f"{name}: {key} differs between local and Ray"
        assert remote[name].metrics == local[name].metrics


def test_eval_writes_the_dataset_report_without_solving(mixed_batch: tuple[Path, Path, Any], tmp_path: Path) -> None:
    _, out, _ = mixed_batch
    before = (out / "manifest.jsonl").read_bytes()
    report = tmp_path / "report"
    res = CliRunner().invoke(cli, ["eval", str(out), "-o", str(report), "--no-plots"], catch_exceptions=False)
    assert res.exit_code == 0, res.output
    md = (report / "report.md").read_text()
    assert "talos: worst clips per metric" in md and "Failures (2)" in md and "broken.bvh" in md
    rows = (report / "clips.csv").read_text().splitlines()
    assert len(rows) == 1 + 4 and rows[0].startswith("robot,clip,status,frames,total_s,")
    doc = json.loads((report / "dataset.json").read_text())
    assert doc["robots"]["talos"]["done"] == 2 and doc["robots"]["talos"]["failed"] == 2
    assert (out / "manifest.jsonl").read_bytes() == before


def _batch_subprocess(args: list[str]) -> subprocess.Popen[bytes]:
    env = dict(os.environ, PYTHONPATH=str(Path(__file__).resolve().parents[1]))
    code = "import sys; from wbr.cli import main; sys.argv[0] = 'wbr'; main()"
    return subprocess.Popen([sys.executable, "-c", code, "batch", *args], env=env,
                            stdout=subprocess.DEVNULL, stderr=subprocess.DEVNULL)


def _children(pid: int) -> list[int]:
    """Process ids whose parent is ``pid`` (Linux /proc; [] elsewhere)."""
    out = []
    for stat in Path("/proc").glob("[0-9]*/stat"):
        try:
            fields = stat.read_text().rsplit(")", 1)[1].split()
        except OSError:
            continue
        if int(fields[1]) == pid:
            out.append(int(stat.parent.name))
    return out


def _alive(pid: int) -> bool:
    try:
        state = Path(f"/proc/{pid}/stat").read_text().rsplit(")", 1)[1].split()[0]
    except OSError:
        return False
    return state != "Z"


def _ok_lines(manifest: Path) -> int:
    try:
        return manifest.read_bytes().count(b'"status": "ok"')
    except FileNotFoundError:
        return 0


def test_kill_9_mid_batch_then_rerun_solves_each_clip_exactly_once(tmp_path: Path) -> None:
    names = ["walk", "dance", "gesture", "leap"]
    clips = [cut_clip(names[i % 4], tmp_path / "in" / f"c{i:02d}.npz", frames=20) for i in range(8)]
    out = tmp_path / "out"
    manifest = out / "manifest.jsonl"
    args = [str(tmp_path / "in"), "-r", "talos", "-o", str(out), "-j", "1", *FAST]
    proc = _batch_subprocess(args)
    deadline = time.monotonic() + 240
    while _ok_lines(manifest) < 2 and proc.poll() is None and time.monotonic() < deadline:
        time.sleep(0.02)
    assert proc.poll() is None, "the batch ended before it could be killed"
    workers = _children(proc.pid)
    assert workers or not sys.platform.startswith("linux")
    proc.send_signal(signal.SIGKILL)
    proc.wait()
    # Its workers die with it (none goes on solving, or writing, for a batch that is gone).
    give_up = time.monotonic() + 10
    while any(_alive(w) for w in workers) and time.monotonic() < give_up:
        time.sleep(0.05)
    assert not any(_alive(w) for w in workers)
    first = read_manifest(manifest)
    assert 2 <= sum(r.status == OK for r in first) < len(clips)
    res = batch(args)
    assert res.exit_code == 0, res.output
    records = read_manifest(manifest)
    for clip in clips:
        mine = [r for r in records if r.input_rel == clip.name]
        assert sum(r.status == OK for r in mine) == 1, f"{clip.name} solved {sum(r.status == OK for r in mine)} times"
        assert all(r.status in (OK, SKIPPED) for r in mine)
        assert load_trajectory_npz(out / "talos" / clip.name).num_frames == 20
    killed_run = {r.run_id for r in first}
    assert len(killed_run) == 1
    assert sum(r.status == SKIPPED for r in records if r.run_id not in killed_run) == sum(r.status == OK for r in first)
    assert temp_files(out) == []


def test_rerun_skips_done_clips_and_resolves_changed_ones(tmp_path: Path) -> None:
    walk, dance = cut_clip("walk", tmp_path / "in" / "walk.npz"), cut_clip("dance", tmp_path / "in" / "dance.npz")
    out = tmp_path / "out"
    args = [str(tmp_path / "in"), "-r", "talos", "-o", str(out), "-j", "1", *FAST]
    assert batch(args).exit_code == 0
    manifest = out / "manifest.jsonl"

    # A torn last line (a crash mid-append) is ignored and cut off; that clip is solved again.
    data = manifest.read_bytes()
    last_start = data.rstrip(b"\n").rfind(b"\n") + 1
    torn_input = json.loads(data[last_start:])["input_rel"]
    manifest.write_bytes(data[: last_start + 40])
    assert batch(args).exit_code == 0
    lines = manifest.read_bytes().split(b"\n")
    assert lines[-1] == b"" and all(json.loads(line) for line in lines[:-1])
    latest = by_input(read_manifest(manifest))
    assert latest[torn_input].status == OK
    other = "dance.npz" if torn_input == "walk.npz" else "walk.npz"
    assert latest[other].status == SKIPPED

    # Nothing to do: every clip skipped, no output touched.
    solved = latest_by_output(read_manifest(manifest))
    mtimes = {p: p.stat().st_mtime_ns for p in (out / "talos").iterdir()}
    assert batch(args).exit_code == 0
    latest = by_input(read_manifest(manifest))
    assert [r.status for r in latest.values()] == [SKIPPED, SKIPPED]
    assert all(r.output_sha256 == solved[r.output].output_sha256 for r in latest.values())
    assert all(r.solved_run_id == solved[r.output].solved_run_id for r in latest.values())
    assert {p: p.stat().st_mtime_ns for p in (out / "talos").iterdir()} == mtimes

    # An output altered after the fact and a changed input are solved again, as are changed options.
    (out / "talos" / "walk.npz").write_bytes(b"not a trajectory")
    cut_clip("dance", dance, frames=25)
    assert batch(args).exit_code == 0
    latest = by_input(read_manifest(manifest))
    assert latest["walk.npz"].status == OK and load_trajectory_npz(out / "talos" / "walk.npz").num_frames == 30
    assert latest["dance.npz"].status == OK and latest["dance.npz"].frames == 25
    assert batch([*args, "--prior", "ik-only"]).exit_code == 0
    latest = by_input(read_manifest(manifest))
    assert all(r.status == OK and r.options["prior"] == "ik-only" for r in latest.values())
    assert walk.exists()


def test_a_worker_killed_mid_clip_is_recorded_and_replaced(tmp_path: Path) -> None:
    # The dance is the longest clip, so it is handed out first (longest first) and the other two
    # run after the kill, on the replacement.
    for i, (name, frames) in enumerate([("walk", 30), ("dance", 45), ("gesture", 30)]):
        cut_clip(name, tmp_path / "in" / f"{i}_{name}.npz", frames)

    class KillOnDance:
        """Kills the worker that starts the dance clip, as the out-of-memory killer would."""

        def __init__(self) -> None:
            self.killed: list[int] = []

        def planned(self, total: int, skipped: int, workers: int) -> None:
            pass

        def task_started(self, worker: str, task: Any) -> None:
            if "dance" in task.input_rel:
                pid = int(worker.rsplit(" ", 1)[-1])
                self.killed.append(pid)
                os.kill(pid, signal.SIGKILL)

        def frames_solved(self, worker: str, frames: int) -> None:
            pass

        def task_finished(self, worker: str, record: ClipRecord) -> None:
            pass

    observer = KillOnDance()
    config = BatchConfig((str(tmp_path / "in"),), ("talos",), tmp_path / "out", SolveOptions(refine="none"), workers=1)
    result = run_batch(config, observer=observer)
    assert result.exit_code == 1 and len(observer.killed) == 1
    records = {r.input_rel: r for r in result.records}
    dead = records["1_dance.npz"]
    assert dead.status == FAILED and dead.error_kind == "worker_died" and "SIGKILL" in (dead.error or "")
    assert records["0_walk.npz"].status == OK and records["2_gesture.npz"].status == OK
    # The replacement is a fresh process.
    assert str(observer.killed[0]) not in records["2_gesture.npz"].worker
    assert str(observer.killed[0]) not in records["0_walk.npz"].worker


@pytest.mark.skipif(not sys.platform.startswith("linux"), reason="--memory-limit-mb caps RLIMIT_DATA (Linux semantics)")
def test_a_clip_out_of_memory_is_recorded_and_its_worker_replaced(tmp_path: Path) -> None:
    for name in ("walk", "dance"):
        cut_clip(name, tmp_path / "in" / f"{name}.npz")
    out = tmp_path / "out"
    # Resampled to 3 MHz, a 1 s clip needs 1.3 GB for its positions alone: past a 700 MiB cap at once.
    res = batch([str(tmp_path / "in"), "-r", "talos", "-o", str(out), "-j", "1", "--memory-limit-mb", "700",
                 "--resample", "3e6", *FAST])
    assert res.exit_code == 1
    records = by_input(read_manifest(out / "manifest.jsonl"))
    assert [r.error_kind for r in records.values()] == ["out_of_memory", "out_of_memory"]
    assert all("load stage" in (r.error or "") for r in records.values())
    assert records["dance.npz"].worker != records["walk.npz"].worker  # a fresh worker after each
    assert not list(out.rglob("*.npz")) and temp_files(out) == []


def test_inputs_directories_globs_and_lists(tmp_path: Path) -> None:
    a = cut_clip("walk", tmp_path / "data" / "cmu" / "a.npz", 3)
    b = cut_clip("walk", tmp_path / "data" / "cmu" / "deep" / "b.npz", 3)
    c = tmp_path / "data" / "bandai" / "c.bvh"
    c.parent.mkdir()
    c.write_text(CORRUPT_BVH)
    (tmp_path / "data" / "cmu" / "notes.txt").write_text("not a clip")
    (tmp_path / "data" / "cmu" / ".a.npz.abcd1234.tmp").write_text("a temporary file")
    # A directory: recursive, sorted, its own root.
    found = discover([str(tmp_path / "data" / "cmu")])
    assert [(f.path, str(f.rel)) for f in found] == [(a, "a.npz"), (b, "deep/b.npz")]
    # Two directories: the common parent is the root, so both trees keep their names.
    found = discover([str(tmp_path / "data" / "cmu"), str(tmp_path / "data" / "bandai")])
    assert [str(f.rel) for f in found] == ["cmu/a.npz", "cmu/deep/b.npz", "bandai/c.bvh"]
    # A recursive glob, and the same files named twice count once.
    found = discover([str(tmp_path / "data" / "**" / "*.npz"), str(a)])
    assert sorted(str(f.rel) for f in found) == ["a.npz", "deep/b.npz"]
    # A list of paths: relative to the list's folder, comments and blank lines skipped.
    listing = tmp_path / "data" / "clips.txt"
    listing.write_text("# my clips\ncmu/a.npz\n\nbandai/c.bvh\n")
    found = discover([str(listing)])
    assert [(f.path, str(f.rel)) for f in found] == [(a, "cmu/a.npz"), (c, "bandai/c.bvh")]
    for bad, fragment in [
        ([str(tmp_path / "missing")], "no such file"),
        ([str(tmp_path / "nothing" / "*.bvh")], "matches no"),
        ([], "no inputs"),
    ]:
        with pytest.raises(BatchInputError, match=fragment):
            discover(bad)
    # OUTDIR inside an input directory: its outputs are never read back as inputs.
    cut_clip("walk", tmp_path / "data" / "cmu" / "out" / "talos" / "a.npz", 3)
    found = discover([str(tmp_path / "data" / "cmu")], exclude=tmp_path / "data" / "cmu" / "out")
    assert [str(f.rel) for f in found] == ["a.npz", "deep/b.npz"]
    twin = tmp_path / "data" / "cmu" / "a.bvh"
    twin.write_text(CORRUPT_BVH)
    with pytest.raises(BatchInputError, match="would both write"):
        check_unique_outputs(discover([str(tmp_path / "data" / "cmu")], exclude=tmp_path / "data" / "cmu" / "out"), "npz")


def test_usage_errors_exit_2_and_write_nothing(tmp_path: Path) -> None:
    cut_clip("walk", tmp_path / "in" / "walk.npz", 3)
    out = tmp_path / "out"
    for args, fragment in [
        ([str(tmp_path / "missing"), "-r", "talos"], "no such file"),
        ([str(tmp_path / "in"), "-r", "no_such_robot"], "no_such_robot"),
        ([str(tmp_path / "in"), "-r", "talos", "--workers", "0"], "--workers"),
    ]:
        res = CliRunner().invoke(cli, ["batch", *args, "-o", str(out)])
        assert res.exit_code == 2, res.output
        assert fragment in res.output
    assert not (out / "manifest.jsonl").exists()
    # A second batch on an OUTDIR another one is writing is refused.
    out.mkdir()
    with locked(out):
        res = CliRunner().invoke(cli, ["batch", str(tmp_path / "in"), "-r", "talos", "-o", str(out)])
    assert res.exit_code == 2 and "another wbr batch" in res.output


def test_manifest_torn_last_line_is_ignored_and_cut(tmp_path: Path) -> None:
    path = tmp_path / "manifest.jsonl"
    record = ClipRecord(OK, "talos", "/x/a.npz", "a.npz", "talos/a.npz", {"prior": "ik-only"}, "f" * 64, "0.1.0",
                        metrics={"tracking_mm": float("nan")})
    with ManifestWriter(path) as writer:
        writer.append(record)
        writer.append(record)
    whole = path.read_bytes()
    path.write_bytes(whole + whole[:25])
    assert read_manifest(path) == [record.__class__.from_json(record.to_json())] * 2
    assert read_manifest(path)[0].metrics["tracking_mm"] is None  # NaN is written as null
    with ManifestWriter(path) as writer:
        assert path.read_bytes() == whole
        writer.append(record)
    assert len(read_manifest(path)) == 3 and path.read_bytes().count(b"\n") == 3


def test_every_solve_option_is_known_to_the_batch() -> None:
    """An option added to ``wbr solve``'s shared decorator must reach the batch's SolveOptions too."""

    seen: dict[str, Any] = {}

    @click.command()
    @solve_options
    def probe(**kw: Any) -> None:
        seen.update(kw)

    assert CliRunner().invoke(probe, []).exit_code == 0
    # --config reaches the batch as the configuration's text (SolveOptions.solver_config; batch_cmd).
    assert seen.pop("config_path") is None
    options = SolveOptions.from_kwargs(seen)
    assert options == SolveOptions()
    assert SolveOptions.from_dict(options.as_dict()).fingerprint() == options.fingerprint()
    assert SolveOptions(prior="ik-only").fingerprint() != options.fingerprint()
