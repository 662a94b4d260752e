"""The summary table a batch ends with: per robot, how many clips were solved, skipped, failed."""

from __future__ import annotations

from collections.abc import Sequence

from wbr.batch.manifest import FAILED, OK, SKIPPED, ClipRecord


def _row(cells: Sequence[str], widths: Sequence[int]) -> str:
    return "  ".join(c.ljust(w) if i == 0 else c.rjust(w) for i, (c, w) in enumerate(zip(cells, widths)))


def summary_table(records: Sequence[ClipRecord], wall_time_s: float, workers: int) -> str:
    """A text table of a batch's records, then one line per failed clip.

    Columns per robot: clips, ok (solved now), skipped (done before), failed, frames solved
    and seconds spent on the solved clips (summed over workers).
    """
    robots = list(dict.fromkeys(r.robot for r in records))
    header = ["robot", "clips", "ok", "skipped", "failed", "frames", "solve s"]
    rows = []
    for robot in [*robots, None]:
        mine = [r for r in records if robot is None or r.robot == robot]
        solved = [r for r in mine if r.status == OK]
        rows.append([
            robot or "total",
            str(len(mine)),
            str(sum(r.status == OK for r in mine)),
            str(sum(r.status == SKIPPED for r in mine)),
            str(sum(r.status == FAILED for r in mine)),
            str(sum(r.frames or 0 for r in solved)),
            f"{sum(r.timings_s.get('total', 0.0) for r in solved):.1f}",
        ])
    if len(robots) == 1:
        rows.pop()  # the total repeats the only robot's row
    widths = [max(len(row[i]) for row in [header, *rows]) for i in range(len(header))]
    lines = [_row(header, widths), _row(["-" * w for w in widths], widths)]
    lines += [_row(row, widths) for row in rows]
    solved_now = sum(r.status != SKIPPED for r in records)
    rate = solved_now / wall_time_s if wall_time_s > 0 else 0.0
    lines.append(f"{solved_now} clip(s) run in {wall_time_s:.1f} s on {workers} worker(s) ({rate:.2f} clips/s)")
    failed = [r for r in records if r.status == FAILED]
    if failed:
        lines.append(f"failed ({len(failed)}):")
        lines += [f"  {r.robot}  {r.input_rel}  [{r.error_kind}] {r.error}" for r in failed]
    return "\n".join(lines)
