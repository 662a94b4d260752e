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

from wbr.corrupt import CLEAN
from wbr.metrics import Metrics
from wbr.metrics.spec import METRIC_SPECS, SPEC_BY_NAME, MetricSpec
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
        input: the corruption preset of the input the prior read (``wbr.corrupt``), "clean" when
            it read the clip as recorded; fidelity is always against the clean clip.
    """

    clip: str
    prior: str
    metrics: Metrics
    trajectory: RobotTrajectory | None = None
    solve_time_s: float = 0.0
    input: str = CLEAN

    @property
    def label(self) -> str:
        """The column label: the prior, followed by " @ PRESET" when the input was corrupted."""
        return self.prior if self.input == CLEAN else f"{self.prior} @ {self.input}"


def unique(seq: Sequence[str]) -> list[str]:
    """Items in first-seen order, without repeats."""
    return list(dict.fromkeys(seq))


def aggregate(results: Sequence[EvalResult]) -> dict[str, dict[str, float]]:
    """label -> metric -> mean over the clips of that label (NaN values ignored; NaN if all are).

    A label is a prior, or a prior on a corrupted input (``EvalResult.label``).
    """
    out: dict[str, dict[str, float]] = {}
    for prior in unique([r.label for r in results]):
        rows = [r.metrics.values for r in results if r.label == prior]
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
        columns = unique([r.label for r in rows])
        out[clip] = markdown_table(columns, {r.label: dict(r.metrics.values) for r in rows})
    return out


def aggregate_table(results: Sequence[EvalResult]) -> str:
    """Markdown table of the per-prior means over clips."""
    agg = aggregate(results)
    return markdown_table(list(agg), agg)


def timing_lines(results: Sequence[EvalResult]) -> list[str]:
    """One Markdown bullet per prior: frames, solve time and frames per second."""
    lines = []
    for prior in unique([r.label for r in results]):
        rows = [r for r in results if r.label == prior]
        frames = sum(r.metrics.num_frames for r in rows)
        secs = sum(r.solve_time_s for r in rows)
        rate = f", {frames / secs:.0f} frames/s" if secs > 0 else ""
        lines.append(f"- {prior}: {len(rows)} clip(s), {frames} frames, solve {secs:.2f} s{rate}")
    return lines


def _clean(v: float) -> float | None:
    return None if math.isnan(v) else float(v)


def metrics_csv(results: Sequence[EvalResult]) -> str:
    """Long-format CSV: clip, prior, input, metric, unit, value (empty for NaN); then the means as clip "mean".

    ``input`` is the corruption preset the prior read ("clean": the clip as recorded).
    """
    buf = io.StringIO()
    w = csv.writer(buf, lineterminator="\n")
    w.writerow(["clip", "prior", "input", "metric", "unit", "value"])
    for r in results:
        for spec in METRIC_SPECS:
            v = r.metrics.values.get(spec.name, math.nan)
            w.writerow([r.clip, r.prior, r.input, spec.name, spec.unit, "" if math.isnan(v) else repr(float(v))])
    first = {r.label: r for r in reversed(results)}
    for label, vals in aggregate(results).items():
        for spec in METRIC_SPECS:
            v = vals[spec.name]
            w.writerow(["mean", first[label].prior, first[label].input, spec.name, spec.unit,
                        "" if math.isnan(v) else repr(float(v))])
    return buf.getvalue()


def metrics_json(results: Sequence[EvalResult], robot: str) -> str:
    """JSON document: robot, metric definitions, per-result values (NaN -> null) and per-label means
    (``EvalResult.label``: the prior, and the corruption preset of its input when not clean)."""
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
                "input": r.input,
                "frames": r.metrics.num_frames,
                "solve_time_s": r.solve_time_s,
                "values": r.metrics.as_dict(),
            }
            for r in results
        ],
        "aggregate": {p: {k: _clean(v) for k, v in vals.items()} for p, vals in aggregate(results).items()},
    }
    return json.dumps(doc, indent=2, allow_nan=False)


#: The columns of the corrupted-input table: the fidelity metrics, each against the clean clip.
CORRUPTION_COLUMNS: tuple[str, ...] = ("bone_cosine", "end_effector_err", "tracking_mm", "contact_f1")


def has_corrupted(results: Sequence[EvalResult]) -> bool:
    """True when some result's prior read a corrupted input."""
    return any(r.input != CLEAN for r in results)


def corruption_table(results: Sequence[EvalResult]) -> str:
    """Markdown table of priors on clean and corrupted input: one row per (input, prior).

    Columns: the means over clips of the fidelity metrics of ``CORRUPTION_COLUMNS`` (bone
    direction, hands/feet and contacts against the clean clip; tracking against the prior's own
    targets) and how many clips miss a hard target (``wbr.metrics.targets``), with the targets
    missed. The best prior of each input is in bold.
    """
    from wbr.metrics.targets import hard_target_misses

    specs = [SPEC_BY_NAME[n] for n in CORRUPTION_COLUMNS]
    arrow = {"higher": "↑", "lower": "↓"}
    head = ("| input | prior | " + " | ".join(f"{s.label} [{s.unit}] {arrow[s.better]}" for s in specs)
            + " | clips missing a hard target |")
    lines = [head, "|---|---|" + "---:|" * len(specs) + "---|"]
    agg = aggregate(results)
    for inp in unique([r.input for r in results]):
        rows = [r for r in results if r.input == inp]
        labels = unique([r.label for r in rows])
        priors = {r.label: r.prior for r in rows}
        best = {s.name: best_columns(s, [agg[lab][s.name] for lab in labels]) for s in specs}
        for i, lab in enumerate(labels):
            mine = [r for r in rows if r.label == lab]
            missed = [hard_target_misses(dict(r.metrics.values)) for r in mine]
            names = unique([n for m in missed for n in m])
            miss = f"{sum(1 for m in missed if m)} of {len(mine)}" + (f" ({', '.join(names)})" if names else "")
            cells = [f"**{format_value(agg[lab][s.name])}**" if i in best[s.name] else format_value(agg[lab][s.name])
                     for s in specs]
            lines.append(f"| {inp} | {priors[lab]} | " + " | ".join(cells) + f" | {miss} |")
    return "\n".join(lines)
