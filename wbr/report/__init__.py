"""The ``wbr eval`` report: report.md, metrics.csv, metrics.json and PNG plots in one directory.

Every file is written through ``atomic_open``.
"""

from __future__ import annotations

import logging
import os
import re
from collections.abc import Mapping, Sequence
from dataclasses import dataclass
from pathlib import Path

import numpy as np
from numpy.typing import NDArray

from wbr.io.atomic import atomic_open
from wbr.metrics.spec import METRIC_SPECS
from wbr.report.tables import (
    EvalResult,
    aggregate,
    aggregate_table,
    clip_tables,
    corruption_table,
    has_corrupted,
    metrics_csv,
    metrics_json,
    timing_lines,
    unique,
)
from wbr.robot.model import RobotModel

log = logging.getLogger(__name__)

__all__ = ["EvalResult", "ReportFiles", "aggregate", "render_markdown", "trajectory_plots", "write_report"]


@dataclass(frozen=True)
class ReportFiles:
    """Paths written by ``write_report``.

    Attributes:
        report_md, metrics_csv, metrics_json: the three tables.
        figures: every PNG written.
    """

    report_md: Path
    metrics_csv: Path
    metrics_json: Path
    figures: tuple[Path, ...]


def slug(text: str) -> str:
    """A file-name-safe version of a label."""
    return re.sub(r"[^A-Za-z0-9._-]+", "_", text).strip("_") or "x"


def trajectory_plots(
    result: EvalResult,
    robot: RobotModel,
    out_dir: str | os.PathLike[str],
    human_contacts: NDArray[np.bool_] | None = None,
) -> tuple[Path, ...]:
    """Joint-limit, foot-height and dynamics plots of one result's trajectory; returns their paths."""
    from wbr.metrics import analyse
    from wbr.report.plots import plot_dynamics, plot_foot_heights, plot_joint_limits

    if result.trajectory is None:
        raise ValueError(f"result {result.clip}/{result.label} has no trajectory to plot")
    an = analyse(result.trajectory, robot)
    stem = f"{slug(result.clip)}_{slug(result.label)}"
    label = f"{result.clip}, {result.label}, {robot.name}"
    d = Path(out_dir)
    joints = plot_joint_limits(
        an, robot, d / f"joints_{stem}.png", f"joint angles against URDF limits: {label}"
    )
    feet = plot_foot_heights(an, d / f"feet_{stem}.png", human_contacts, f"foot height and contacts: {label}")
    dyn = plot_dynamics(an, d / f"dynamics_{stem}.png", f"dynamic consistency and torques: {label}")
    return joints, feet, dyn


def render_markdown(results: Sequence[EvalResult], robot: str, figures: Sequence[Path] = ()) -> str:
    """The whole report.md text."""
    clips = unique([r.clip for r in results])
    priors = unique([r.label for r in results])
    parts = [
        f"# wbr eval: {robot}",
        "",
        (
            f"{len(clips)} clip(s) × {len(priors)} prior(s): {', '.join(priors)}. Metrics as rows, priors as "
            "columns; the best value of each row is in **bold** (definitions at the end, and in wbr's docs/metrics.md)."
        ),
        "",
        *timing_lines(results),
        "",
        f"## Aggregate (mean over {len(clips)} clip(s))",
        "",
        aggregate_table(results),
        "",
    ]
    if has_corrupted(results):
        parts += [
            f"## Clean and corrupted input (mean over {len(clips)} clip(s))",
            "",
            (
                "Each prior read the input named in the first column (`wbr eval --corrupt`, presets in "
                "wbr's docs/learned-prior.md); bone direction, hands/feet and contact F1 are measured "
                "against the clean clip, tracking against the prior's own targets. The best prior of "
                "each input is in **bold**."
            ),
            "",
            corruption_table(results),
            "",
        ]
    for clip, table in clip_tables(results).items():
        parts += [f"## Clip: {clip}", "", table, ""]
    if figures:
        parts += ["## Figures", ""]
        parts += [f"![{p.stem}]({p.name})" for p in figures]
        parts.append("")
    parts += ["## Definitions", ""]
    parts += [
        f"- **{s.label}** (`{s.name}`, {s.unit}, {s.better} is better): {s.description}."
        for s in METRIC_SPECS
    ]
    return "\n".join(parts) + "\n"


def write_report(
    results: Sequence[EvalResult],
    robot: RobotModel,
    out_dir: str | os.PathLike[str],
    *,
    human_contacts: Mapping[str, NDArray[np.bool_]] | None = None,
    plots: bool = True,
) -> ReportFiles:
    """Write report.md, metrics.csv, metrics.json and (optionally) the plots into ``out_dir``.

    Args:
        results: one entry per (clip, prior).
        robot: the robot the trajectories are for (plots recompute foot heights on it).
        out_dir: output directory (created).
        human_contacts: clip -> (T, 2) human contacts, drawn in the foot-height plots.
        plots: write the PNG figures.
    """
    d = Path(out_dir)
    d.mkdir(parents=True, exist_ok=True)
    figures: list[Path] = []
    if plots and results:
        from wbr.report.plots import plot_metric_bars

        figures.append(plot_metric_bars(results, d / "metrics_bars.png"))
        for r in results:
            if r.trajectory is not None:
                hc = (human_contacts or {}).get(r.clip)
                figures.extend(trajectory_plots(r, robot, d, hc))
    md, csv_path, json_path = d / "report.md", d / "metrics.csv", d / "metrics.json"
    with atomic_open(md, "w") as fh:
        fh.write(render_markdown(results, robot.name, figures))
    with atomic_open(csv_path, "w") as fh:
        fh.write(metrics_csv(results))
    with atomic_open(json_path, "w") as fh:
        fh.write(metrics_json(results, robot.name))
    log.info("wrote %s, %s, %s and %d figure(s)", md, csv_path, json_path, len(figures))
    return ReportFiles(md, csv_path, json_path, tuple(figures))
