"""Comparison tables of metrics: per clip and aggregated, metrics as rows, priors as columns.

Written as Markdown (best value per row in bold), a long-format CSV and a JSON document.
"""

from __future__ import annotations

import csv
import io
import json
import math
from collections.abc import Sequence
from dataclasses import dataclass

import numpy as np

from wbr.metrics import Metrics
from wbr.metrics.spec import METRIC_SPECS, MetricSpec
from wbr.types import RobotTrajectory


@dataclass(frozen=True)
class EvalResult:
    """One trajectory's metrics, labelled by clip and prior.

    Attributes:
        clip: clip label (file stem).
        prior: prior name (or the producing tool's label for external trajectories).
        metrics: its metrics.
        trajectory: the trajectory (for plots), or None.
        solve_time_s: time to produce it (seconds; 0 when it was read from a file).
    """

    clip: str
    prior: str
    metrics: Metrics
    trajectory: RobotTrajectory | None = None
    solve_time_s: float = 0.0


def unique(seq: Sequence[str]) -> list[str]:
    """Items in first-seen order, without repeats."""
    return list(dict.fromkeys(seq))


def aggregate(results: Sequence[EvalResult]) -> dict[str, dict[str, float]]:
    """prior -> metric -> mean over the clips of that prior (NaN values ignored; NaN if all are)."""
    out: dict[str, dict[str, float]] = {}
    for prior in unique([r.prior for r in results]):
        rows = [r.metrics.values for r in results if r.prior == prior]
        out[prior] = {}
        for spec in METRIC_SPECS:
            vals = np.array([row.get(spec.name, math.nan) for row in rows], dtype=float)
            out[prior][spec.name] = float(np.nanmean(vals)) if np.any(~np.isnan(vals)) else math.nan
    return out


def best_columns(spec: MetricSpec, values: Sequence[float]) -> set[int]:
    """Indices of the best value(s) of one row (ties all count); empty with fewer than two finite values."""
    finite = [(i, v) for i, v in enumerate(values) if not math.isnan(v)]
    if len(finite) < 2:
        return set()
    target = min(v for _, v in finite) if spec.better == "lower" else max(v for _, v in finite)
    return {i for i, v in finite if math.isclose(v, target, rel_tol=1e-9, abs_tol=1e-12)}


def format_value(value: float) -> str:
    """Compact number for tables: 4 significant digits, "–" for NaN."""
    if math.isnan(value):
        return "–"
    if value == 0.0:
        return "0"
    return f"{value:.4g}"


def markdown_table(columns: Sequence[str], table: dict[str, dict[str, float]]) -> str:
    """A Markdown table: one row per metric, one column per prior, best value per row in bold.

    Args:
        columns: prior names, column order.
        table: prior -> metric -> value.
    """
    head = "| metric | unit | better | " + " | ".join(columns) + " |"
    rule = "|---|---|---|" + "---:|" * len(columns)
    lines = [head, rule]
    for spec in METRIC_SPECS:
        vals = [table[c].get(spec.name, math.nan) for c in columns]
        best = best_columns(spec, vals)
        cells = [f"**{format_value(v)}**" if i in best else format_value(v) for i, v in enumerate(vals)]
        lines.append(f"| {spec.label} | {spec.unit} | {spec.better} | " + " | ".join(cells) + " |")
    return "\n".join(lines)


def clip_tables(results: Sequence[EvalResult]) -> dict[str, str]:
    """clip -> Markdown table of its priors."""
    out = {}
    for clip in unique([r.clip for r in results]):
        rows = [r for r in results if r.clip == clip]
        columns = unique([r.prior for r in rows])
        out[clip] = markdown_table(columns, {r.prior: dict(r.metrics.values) for r in rows})
    return out


def aggregate_table(results: Sequence[EvalResult]) -> str:
    """Markdown table of the per-prior means over clips."""
    agg = aggregate(results)
    return markdown_table(list(agg), agg)


def timing_lines(results: Sequence[EvalResult]) -> list[str]:
    """One Markdown bullet per prior: frames, solve time and frames per second."""
    lines = []
    for prior in unique([r.prior for r in results]):
        rows = [r for r in results if r.prior == prior]
        frames = sum(r.metrics.num_frames for r in rows)
        secs = sum(r.solve_time_s for r in rows)
        rate = f", {frames / secs:.0f} frames/s" if secs > 0 else ""
        lines.append(f"- {prior}: {len(rows)} clip(s), {frames} frames, solve {secs:.2f} s{rate}")
    return lines


def _clean(v: float) -> float | None:
    return None if math.isnan(v) else float(v)


def metrics_csv(results: Sequence[EvalResult]) -> str:
    """Long-format CSV: clip, prior, metric, unit, value (empty for NaN); then the means as clip "mean"."""
    buf = io.StringIO()
    w = csv.writer(buf, lineterminator="\n")
    w.writerow(["clip", "prior", "metric", "unit", "value"])
    for r in results:
        for spec in METRIC_SPECS:
            v = r.metrics.values.get(spec.name, math.nan)
            w.writerow([r.clip, r.prior, spec.name, spec.unit, "" if math.isnan(v) else repr(float(v))])
    for prior, vals in aggregate(results).items():
        for spec in METRIC_SPECS:
            v = vals[spec.name]
            w.writerow(["mean", prior, spec.name, spec.unit, "" if math.isnan(v) else repr(float(v))])
    return buf.getvalue()


def metrics_json(results: Sequence[EvalResult], robot: str) -> str:
    """JSON document: robot, metric definitions, per-result values (NaN -> null) and per-prior means."""
    doc = {
        "robot": robot,
        "metrics": [
            {"name": s.name, "label": s.label, "unit": s.unit, "family": s.family, "better": s.better,
             "description": s.description}
            for s in METRIC_SPECS
        ],
        "results": [
            {
                "clip": r.clip,
                "prior": r.prior,
                "frames": r.metrics.num_frames,
                "solve_time_s": r.solve_time_s,
                "values": r.metrics.as_dict(),
            }
            for r in results
        ],
        "aggregate": {p: {k: _clean(v) for k, v in vals.items()} for p, vals in aggregate(results).items()},
    }
    return json.dumps(doc, indent=2, allow_nan=False)
