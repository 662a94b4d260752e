"""The dataset report of a batch directory: read from its manifest, nothing solved again.

Per robot: how many clips succeeded and failed, the distribution of every metric over the
clips (mean, median, 95th percentile, worst), the worst clips of each metric, the time each
stage took, and the failures with their errors. Written as report.md, clips.csv (one row per
clip × robot, one column per metric), dataset.json and, optionally, a histogram figure.
Every file goes through ``atomic_open``.
"""

from __future__ import annotations

import csv
import io
import json
import logging
import math
import os
from collections.abc import Sequence
from dataclasses import dataclass
from pathlib import Path

import numpy as np

from wbr.batch.manifest import FAILED, MANIFEST_NAME, OK, SKIPPED, ClipRecord, latest_by_output, read_manifest
from wbr.io.atomic import atomic_open
from wbr.metrics import Metrics
from wbr.metrics.spec import METRIC_SPECS, MetricSpec
from wbr.report.tables import EvalResult, aggregate_table, format_value, unique

log = logging.getLogger(__name__)

#: Stages whose time the report sums (the manifest's ``timings_s`` keys).
STAGES = ("load", "prior", "solve", "refine", "write", "metrics", "total")
#: Clips listed per metric in "worst clips".
WORST_COUNT = 5


@dataclass(frozen=True)
class DatasetReportFiles:
    """Paths written by ``write_dataset_report``."""

    report_md: Path
    clips_csv: Path
    dataset_json: Path
    figures: tuple[Path, ...]


def is_batch_dir(path: str | os.PathLike[str]) -> bool:
    """A directory holding a batch manifest."""
    return (Path(path) / MANIFEST_NAME).is_file()


def load_batch(batch_dir: str | os.PathLike[str], robot: str | None = None) -> list[ClipRecord]:
    """The current record of every clip × robot of a batch directory (optionally one robot's)."""
    records = list(latest_by_output(read_manifest(Path(batch_dir) / MANIFEST_NAME)).values())
    return [r for r in records if robot is None or r.robot == robot]


def _results(records: Sequence[ClipRecord]) -> list[EvalResult]:
    """Done records as EvalResults, the robot in the column slot (``prior``)."""
    out = []
    for r in records:
        if r.status in (OK, SKIPPED) and r.metrics:
            values = {k: (math.nan if v is None else float(v)) for k, v in r.metrics.items()}
            metrics = Metrics(values, r.robot, r.frames or 0)
            out.append(EvalResult(r.input_rel, r.robot, metrics, None, float(r.timings_s.get("total", 0.0))))
    return out


def _values(results: Sequence[EvalResult], robot: str, spec: MetricSpec) -> list[tuple[float, str]]:
    """(value, clip) of one metric over a robot's clips, NaN left out."""
    pairs = [(r.metrics.values.get(spec.name, math.nan), r.clip) for r in results if r.prior == robot]
    return [(v, c) for v, c in pairs if not math.isnan(v)]


def _worst(pairs: Sequence[tuple[float, str]], spec: MetricSpec, count: int) -> list[tuple[float, str]]:
    """The ``count`` worst (value, clip) pairs; for a lower-is-better metric only values above 0
    (a clip with no violation at all is never "worst")."""
    if spec.better == "lower":
        pairs = [p for p in pairs if p[0] > 0]
    return sorted(pairs, key=lambda p: (-p[0] if spec.better == "lower" else p[0], p[1]))[:count]


def _label(spec: MetricSpec) -> str:
    """The metric's label, safe in a Markdown table cell."""
    return spec.label.replace("|", "\\|")


def distribution_table(results: Sequence[EvalResult], robot: str) -> str:
    """Markdown: one row per metric, its mean, median, 95th percentile (of the bad side) and worst over clips."""
    lines = [
        "| metric | unit | better | clips | mean | median | p95 (bad side) | worst |",
        "|---|---|---|---:|---:|---:|---:|---:|",
    ]
    for spec in METRIC_SPECS:
        vals = np.array([v for v, _ in _values(results, robot, spec)], dtype=float)
        if vals.size == 0:
            cells = ["0", "–", "–", "–", "–"]
        else:
            bad_q = 95 if spec.better == "lower" else 5
            worst = vals.max() if spec.better == "lower" else vals.min()
            stats = (vals.mean(), np.median(vals), np.percentile(vals, bad_q), worst)
            cells = [str(vals.size), *(format_value(float(x)) for x in stats)]
        lines.append(f"| {_label(spec)} | {spec.unit} | {spec.better} | " + " | ".join(cells) + " |")
    return "\n".join(lines)


def worst_table(results: Sequence[EvalResult], robot: str, count: int = WORST_COUNT) -> str:
    """Markdown: for each metric, the ``count`` clips with the worst values."""
    lines = ["| metric | unit | worst clips (value) |", "|---|---|---|"]
    for spec in METRIC_SPECS:
        worst = _worst(_values(results, robot, spec), spec, count)
        cells = ", ".join(f"`{clip}` ({format_value(v)})" for v, clip in worst) or "– (none above 0)"
        lines.append(f"| {_label(spec)} | {spec.unit} | {cells} |")
    return "\n".join(lines)


def timing_table(records: Sequence[ClipRecord], robots: Sequence[str]) -> str:
    """Markdown: per robot, clips solved, frames, and seconds per stage summed over clips."""
    lines = [
        "| robot | clips | frames | " + " | ".join(f"{s} s" for s in STAGES) + " | frames/s |",
        "|---|---:|---:|" + "---:|" * (len(STAGES) + 1),
    ]
    for robot in robots:
        done = [r for r in records if r.robot == robot and r.status in (OK, SKIPPED)]
        frames = sum(r.frames or 0 for r in done)
        sums = {s: sum(float(r.timings_s.get(s, 0.0)) for r in done) for s in STAGES}
        rate = f"{frames / sums['total']:.0f}" if sums["total"] > 0 else "–"
        cells = [str(len(done)), str(frames), *(f"{sums[s]:.2f}" for s in STAGES), rate]
        lines.append(f"| {robot} | " + " | ".join(cells) + " |")
    return "\n".join(lines)


def failure_table(records: Sequence[ClipRecord]) -> str:
    """Markdown: one row per failed clip × robot."""
    lines = ["| robot | clip | kind | error |", "|---|---|---|---|"]
    for r in records:
        if r.status == FAILED:
            error = (r.error or "").replace("|", "\\|").replace("\n", " ")
            lines.append(f"| {r.robot} | `{r.input_rel}` | {r.error_kind} | {error} |")
    return "\n".join(lines)


def render_dataset_markdown(
    records: Sequence[ClipRecord], batch_dir: str | os.PathLike[str], figures: Sequence[Path] = ()
) -> str:
    """The whole report.md text of a batch."""
    results = _results(records)
    robots = unique([r.robot for r in records])
    n_failed = sum(r.status == FAILED for r in records)
    parts = [
        f"# wbr dataset report: {batch_dir}",
        "",
        (
            f"{len(unique([r.input_rel for r in records]))} clip(s) × {len(robots)} robot(s) "
            f"({', '.join(robots)}): {len(records) - n_failed} done, {n_failed} failed. Read from "
            f"{MANIFEST_NAME} (the latest record of each output); metric definitions at the end."
        ),
        "",
    ]
    if results:
        parts += ["## Mean over clips, per robot", "", aggregate_table(results), ""]
    for robot in robots:
        parts += [
            f"## {robot}: distribution over clips",
            "",
            distribution_table(results, robot),
            "",
            f"## {robot}: worst clips per metric",
            "",
            worst_table(results, robot),
            "",
        ]
    parts += ["## Time per stage (seconds, summed over clips)", "", timing_table(records, robots), ""]
    if n_failed:
        parts += [f"## Failures ({n_failed})", "", failure_table(records), ""]
    if figures:
        parts += ["## Figures", "", *(f"![{p.stem}]({p.name})" for p in figures), ""]
    parts += ["## Definitions", ""]
    parts += [
        f"- **{s.label}** (`{s.name}`, {s.unit}, {s.better} is better): {s.description}." for s in METRIC_SPECS
    ]
    return "\n".join(parts) + "\n"


def clips_csv(records: Sequence[ClipRecord]) -> str:
    """Wide CSV: one row per clip × robot (status, frames, seconds, every metric, error)."""
    buf = io.StringIO()
    w = csv.writer(buf, lineterminator="\n")
    names = [s.name for s in METRIC_SPECS]
    w.writerow(["robot", "clip", "status", "frames", "total_s", *names, "error"])
    for r in records:
        metrics = [r.metrics.get(n) for n in names]
        w.writerow([
            r.robot,
            r.input_rel,
            r.status,
            "" if r.frames is None else r.frames,
            repr(float(r.timings_s.get("total", 0.0))),
            *("" if v is None else repr(float(v)) for v in metrics),
            r.error or "",
        ])
    return buf.getvalue()


def dataset_json(records: Sequence[ClipRecord]) -> str:
    """JSON: per robot, counts, the distribution of every metric and its worst clips."""
    results = _results(records)
    doc: dict[str, object] = {"metrics": [s.name for s in METRIC_SPECS], "robots": {}}
    robots: dict[str, object] = {}
    for robot in unique([r.robot for r in records]):
        mine = [r for r in records if r.robot == robot]
        summary: dict[str, object] = {
            "done": sum(r.status in (OK, SKIPPED) for r in mine),
            "failed": sum(r.status == FAILED for r in mine),
            "failures": [{"clip": r.input_rel, "kind": r.error_kind, "error": r.error} for r in mine if r.status == FAILED],
        }
        stats: dict[str, object] = {}
        for spec in METRIC_SPECS:
            pairs = _values(results, robot, spec)
            vals = np.array([v for v, _ in pairs], dtype=float)
            stats[spec.name] = {
                "clips": int(vals.size),
                "mean": float(vals.mean()) if vals.size else None,
                "median": float(np.median(vals)) if vals.size else None,
                "worst": [{"clip": c, "value": v} for v, c in _worst(pairs, spec, WORST_COUNT)],
            }
        summary["metrics"] = stats
        robots[robot] = summary
    doc["robots"] = robots
    return json.dumps(doc, indent=2, allow_nan=False)


def write_dataset_report(
    batch_dir: str | os.PathLike[str],
    out_dir: str | os.PathLike[str] | None = None,
    *,
    robot: str | None = None,
    plots: bool = True,
) -> DatasetReportFiles:
    """Write the dataset report of a batch directory.

    Args:
        batch_dir: OUTDIR of ``wbr batch`` (holds ``manifest.jsonl``).
        out_dir: where to write (default ``<batch_dir>/report``).
        robot: only this robot's clips (default: every robot).
        plots: write the histogram figure.

    Raises:
        FileNotFoundError: ``batch_dir`` holds no manifest.
    """
    if not is_batch_dir(batch_dir):
        raise FileNotFoundError(f"{batch_dir}: no {MANIFEST_NAME} (not a wbr batch directory)")
    records = load_batch(batch_dir, robot)
    d = Path(out_dir) if out_dir is not None else Path(batch_dir) / "report"
    d.mkdir(parents=True, exist_ok=True)
    figures: list[Path] = []
    results = _results(records)
    if plots and results:
        from wbr.report.plots import plot_metric_histograms

        figures.append(plot_metric_histograms(results, d / "metrics_hist.png"))
    md, csv_path, json_path = d / "report.md", d / "clips.csv", d / "dataset.json"
    with atomic_open(md, "w") as fh:
        fh.write(render_dataset_markdown(records, batch_dir, figures))
    with atomic_open(csv_path, "w") as fh:
        fh.write(clips_csv(records))
    with atomic_open(json_path, "w") as fh:
        fh.write(dataset_json(records))
    log.info("wrote %s, %s, %s and %d figure(s)", md, csv_path, json_path, len(figures))
    return DatasetReportFiles(md, csv_path, json_path, tuple(figures))
