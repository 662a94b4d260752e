"""A benchmark's tables (text) and its JSON record (every number, written atomically)."""

from __future__ import annotations

import dataclasses
import json
import math
import os
from collections.abc import Sequence
from dataclasses import dataclass
from pathlib import Path
from typing import Any

from wbr.bench.machine import Machine
from wbr.bench.prior import PriorRow, prior_table
from wbr.bench.records import PerFrameRow, Run, Startup, rate
from wbr.io.atomic import atomic_open
from wbr.io.json_values import json_finite
from wbr.refine.stats import PhaseStats

#: Version of the JSON layout (``BenchReport.as_dict``).
SCHEMA = 1


@dataclass(frozen=True)
class BenchReport:
    """Everything one ``wbr bench`` measured.

    Attributes:
        machine: where.
        options: the command's options (clips, robots, configurations, repeat, fps, seconds).
        startup: per robot and balance mode.
        runs: the real clips' runs, then the synthetic rows.
        per_frame: the per-frame comparison rows (``--per-frame``), else empty.
        priors: the learned prior's network alone, per robot (when ``learned`` is among the priors).
    """

    machine: Machine
    options: dict[str, Any]
    startup: tuple[Startup, ...]
    runs: tuple[Run, ...]
    per_frame: tuple[PerFrameRow, ...] = ()
    priors: tuple[PriorRow, ...] = ()

    def startup_s(self, robot: str, balance: str) -> float:
        """Start-up seconds of ``robot`` with ``balance`` (0 when not measured)."""
        return sum(s.seconds for s in self.startup if s.robot == robot and s.balance == balance)

    def run_dict(self, run: Run) -> dict[str, Any]:
        """One run's numbers, raw and derived (rates in frames/s, NaN written as null)."""
        out: dict[str, Any] = {
            k: v for k, v in dataclasses.asdict(run).items() if k not in ("steps", "stages", "passes", "refine_stats")
        }
        out["steps_s"] = [{"name": n, "seconds": s} for n, s in run.steps]
        out["stages_s"] = dict(run.stages)
        out["passes"] = [dataclasses.asdict(p) for p in run.passes]
        out["refine_stats"] = [_refine_dict(r) for r in run.refine_stats]
        qp = run.qp_solves
        startup = 0.0 if run.synthetic else self.startup_s(run.robot, run.balance)
        out["derived"] = {
            "prior_s": run.step_s("prior"),
            "solve_s": run.step_s("solve"),
            "plan_s": run.step_s("solve.plan"),
            "refine_s": run.step_s("refine"),
            "upsample_s": run.step_s("refine.upsample"),
            "check_s": run.step_s("check"),
            "fallback_s": run.step_s("fallback"),
            "startup_s": startup,
            "prior_fps": rate(run.frames, run.step_s("prior")),
            "solve_fps": rate(run.frames, run.step_s("solve")),
            "refine_fps": rate(run.frames, run.step_s("refine")),
            "path_fps": rate(run.frames, run.path_s),
            "path_with_startup_fps": rate(run.frames, run.path_s + startup),
            "qp_solves": qp,
            "qps_per_frame": qp / run.frames if run.passes else math.nan,
            "ms_per_qp": 1000.0 * run.qp_s / qp if qp else math.nan,
            "qp_share": run.qp_s / run.solve_wall_s if run.solve_wall_s > 0 else math.nan,
        }
        return out

    def as_dict(self) -> dict[str, Any]:
        """The JSON record."""
        return json_finite({
            "schema": SCHEMA,
            "machine": dataclasses.asdict(self.machine),
            "options": self.options,
            "startup": [{**dataclasses.asdict(s), "seconds": s.seconds} for s in self.startup],
            "runs": [self.run_dict(r) for r in self.runs],
            "per_frame": [_per_frame_dict(r) for r in self.per_frame],
            "prior_network": [{**dataclasses.asdict(r), "single_fps": r.single_fps, "batch_fps": r.batch_fps}
                              for r in self.priors],
        })


def _refine_dict(stats: Any) -> dict[str, Any]:
    out = dataclasses.asdict(stats)
    out["total"] = dataclasses.asdict(stats.total())
    return out


def _per_frame_dict(row: PerFrameRow) -> dict[str, Any]:
    out = dataclasses.asdict(row)
    out["fps"] = rate(row.frames, row.best_s)
    return out



def write_json(report: BenchReport, path: str | os.PathLike[str]) -> Path:
    """Write ``report.as_dict()`` to ``path`` atomically (``wbr.io.atomic``)."""
    with atomic_open(path, "w") as fh:
        json.dump(report.as_dict(), fh, indent=1, allow_nan=False)
        fh.write("\n")
    return Path(path)


def _num(value: float, fmt: str, width: int) -> str:
    return f"{'-':>{width}}" if not math.isfinite(value) else f"{value:>{width}{fmt}}"


#: Columns of the runs table: (header, width).
_COLUMNS = (
    ("clip", 18), ("frames", 6), ("fps", 4), ("robot", 5), ("prior/balance/refine", 28),
    ("prior f/s", 9), ("solve f/s", 9), ("QPs", 6), ("QP/fr", 5), ("ms/QP", 5), ("inQP", 4), ("plan s", 6),
    ("refine f/s", 10), ("SQP it", 6), ("OSQP set/sol", 12), ("OSQP s", 6), ("repair", 6), ("fb fr", 5),
    ("check s", 7), ("path f/s", 8), ("+start", 6), ("write s", 7), ("metr s", 6),
)


def _row(report: BenchReport, run: Run) -> str:
    d = report.run_dict(run)["derived"]
    total = _refine_total(run)
    repairs = sum(r.repair_passes for r in run.refine_stats)
    fallback_frames = sum(r.fallback_frames for r in run.refine_stats)
    config = "refinement only" if run.synthetic else f"{run.prior}/{run.balance}/{run.refine}"
    if run.fell_back:
        config += " (fb)"
    has_refine = bool(run.refine_stats)
    cells = [
        f"{run.clip[-18:]:<18}", f"{run.frames:>6}", f"{run.fps:>4.0f}", f"{run.robot:<5}", f"{config:<28}",
        _num(d["prior_fps"], ".0f", 9), _num(d["solve_fps"], ".0f", 9),
        f"{d['qp_solves']:>6}" if run.passes else f"{'-':>6}", _num(d["qps_per_frame"], ".2f", 5),
        _num(d["ms_per_qp"], ".2f", 5), _num(100.0 * d["qp_share"], ".0f", 3) + ("%" if math.isfinite(d["qp_share"]) else " "),
        _num(d["plan_s"] if any(n == "solve.plan" for n, _ in run.steps) else math.nan, ".2f", 6),
        _num(d["refine_fps"] if has_refine else math.nan, ".0f", 10),
        f"{total.iterations:>6}" if has_refine else f"{'-':>6}",
        f"{f'{total.osqp_setups}/{total.osqp_solves}':>12}" if has_refine else f"{'-':>12}",
        _num(total.osqp_s if has_refine else math.nan, ".2f", 6),
        f"{repairs:>6}" if has_refine else f"{'-':>6}", f"{fallback_frames:>5}" if has_refine else f"{'-':>5}",
        _num(d["check_s"] if any(n == "check" for n, _ in run.steps) else math.nan, ".2f", 7),
        _num(d["path_fps"], ".0f", 8), _num(d["path_with_startup_fps"] if not run.synthetic else math.nan, ".0f", 6),
        _num(run.write_s, ".3f", 7), _num(run.metrics_s, ".2f", 6),
    ]
    return " ".join(cells)


def _refine_total(run: Run) -> PhaseStats:
    totals = [r.total() for r in run.refine_stats]
    return PhaseStats(
        seconds=sum(t.seconds for t in totals), window_solves=sum(t.window_solves for t in totals),
        iterations=sum(t.iterations for t in totals), linearisations=sum(t.linearisations for t in totals),
        chord_steps=sum(t.chord_steps for t in totals), osqp_setups=sum(t.osqp_setups for t in totals),
        osqp_solves=sum(t.osqp_solves for t in totals), osqp_s=sum(t.osqp_s for t in totals),
    )


def startup_table(startup: Sequence[Startup]) -> list[str]:
    """Lines of the start-up table."""
    lines = [f"{'robot':<8} {'balance':<11} {'load_robot s':>12} {'get_solver s':>12} {'cold':>9}"]
    for s in startup:
        cold = "/".join("yes" if c else "no" for c in (s.load_cold, s.solver_cold))
        lines.append(f"{s.robot:<8} {s.balance:<11} {s.load_robot_s:>12.3f} {s.solver_s:>12.3f} {cold:>9}")
    return lines


def runs_table(report: BenchReport) -> list[str]:
    """Lines of the runs table: real clips, a line per robot and configuration over all of them
    (the headline), then the synthetic rows."""
    header = " ".join(f"{h:<{w}}" if i in (0, 3, 4) else f"{h:>{w}}" for i, (h, w) in enumerate(_COLUMNS))
    lines = [header]
    real = [r for r in report.runs if not r.synthetic]
    lines += [_row(report, r) for r in real]
    groups: dict[tuple[str, str, str, str], list[Run]] = {}
    for r in real:
        groups.setdefault((r.robot, r.prior, r.balance, r.refine), []).append(r)
    if len(real) > len(groups):
        lines.append("all clips (frames / summed seconds; +start: start-up once):")
        for (robot, prior, balance, refine), rs in groups.items():
            frames = sum(r.frames for r in rs)
            path = sum(r.path_s for r in rs)
            stage = {k: sum(r.step_s(k) for r in rs) for k in ("prior", "solve", "refine")}
            # With --refine none the refine stage is bookkeeping only: a rate would read as millions of f/s.
            refine_rate = f"{rate(frames, stage['refine']):.0f} f/s" if refine != "none" else "-"
            lines.append(
                f"  {robot:<5} {prior}/{balance}/{refine}: {len(rs)} clips, {frames} frames; prior "
                f"{rate(frames, stage['prior']):.0f} f/s, solve {rate(frames, stage['solve']):.0f} f/s, refine "
                f"{refine_rate}; path {rate(frames, path):.0f} f/s, with start-up "
                f"{rate(frames, path + report.startup_s(robot, balance)):.0f} f/s"
            )
    synthetic = [r for r in report.runs if r.synthetic]
    if synthetic:
        lines.append("synthetic (refinement alone, not a real clip):")
        lines += [_row(report, r) for r in synthetic]
    return lines


def per_frame_table(rows: Sequence[PerFrameRow]) -> list[str]:
    """Lines of the per-frame comparison: frames/s against the baseline of the same clip and robot."""
    header = (f"{'clip':<14} {'robot':<8} {'config':<10} {'frames/s':>9} {'ms/frame':>9} {'ratio':>6} "
              f"{'QPs/frame':>9} {'ms/QP':>6} {'in QP':>6}")
    lines = [header]
    base = {(r.clip, r.robot): r.best_s for r in rows if r.config == "baseline"}
    for r in rows:
        st = r.stats
        fps = rate(r.frames, r.best_s)
        ratio = base[(r.clip, r.robot)] / r.best_s if (r.clip, r.robot) in base else math.nan
        lines.append(
            f"{r.clip[-14:]:<14} {r.robot:<8} {r.config:<10} {fps:>9.0f} {1000.0 * r.best_s / r.frames:>9.3f} "
            f"{ratio:>6.2f} {st.qp_solves / max(st.frames, 1):>9.2f} {1000.0 * st.qp_s / max(st.qp_solves, 1):>6.3f} "
            f"{st.qp_s / st.wall_s if st.wall_s > 0 else math.nan:>6.0%}"
        )
    return lines


def text(report: BenchReport) -> str:
    """The whole report as text: the machine line first, then the tables."""
    lines = [report.machine.line()]
    imported = report.options.get("imported") or []
    if imported:
        lines.append(f"imports (cold, once per process): {report.options.get('imports_s', math.nan):.2f} s for "
                     f"{', '.join(imported)}")
    if report.startup:
        lines += ["", "start-up (once per process):", *startup_table(report.startup)]
    if report.runs:
        lines += ["", "runs (one core; frames/s = clip frames / seconds of the stage):", *runs_table(report)]
    if report.priors:
        lines += ["", "learned prior's network alone (frames/s; one clip per call, and all clips' windows in one call):",
                  *prior_table(report.priors)]
    if report.per_frame:
        lines += ["", "per-frame solver alone (ratio: frames/s over the baseline's):", *per_frame_table(report.per_frame)]
    return "\n".join(lines)
