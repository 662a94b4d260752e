"""``wbr batch``: retarget whole datasets on a pool of workers (local processes or Ray), resumably."""

from __future__ import annotations

import sys
from pathlib import Path
from typing import TYPE_CHECKING, Any

import click

from wbr.cli.common import solve_options

if TYPE_CHECKING:
    from wbr.batch.manifest import ClipRecord
    from wbr.batch.task import ClipTask


class _ProgressBar:
    """One bar over clips × robots; its postfix shows frames solved and each worker's clip."""

    def __init__(self, disable: bool) -> None:
        self._disable = disable
        self._bar: Any = None
        self._frames = 0
        self._current: dict[str, str] = {}
        self._reported: dict[str, int] = {}  # frames of the worker's current clip counted so far

    def planned(self, total: int, skipped: int, workers: int) -> None:
        from tqdm import tqdm

        self._bar = tqdm(total=total, initial=skipped, desc="clips", unit="clip", disable=self._disable)

    def task_started(self, worker: str, task: ClipTask) -> None:
        self._current[worker] = f"{task.input_rel}→{task.robot_name}"
        self._reported[worker] = 0
        self._refresh()

    def frames_solved(self, worker: str, frames: int) -> None:
        self._frames += frames
        self._reported[worker] = self._reported.get(worker, 0) + frames
        self._refresh()

    def task_finished(self, worker: str, record: ClipRecord) -> None:
        self._current.pop(worker, None)
        # Ray actors report no frames as they go: count a solved clip's frames when it ends.
        if record.frames is not None:
            self._frames += max(0, record.frames - self._reported.get(worker, 0))
        self._reported.pop(worker, None)
        if self._bar is not None:
            self._bar.update(1)
        self._refresh()

    def _refresh(self) -> None:
        if self._bar is None:
            return
        shown = ", ".join(f"{w.rsplit(' ', 1)[-1]}: {c}" for w, c in self._current.items())
        self._bar.set_postfix_str(f"{self._frames} frames | {shown}" if shown else f"{self._frames} frames")

    def close(self) -> None:
        if self._bar is not None:
            self._bar.close()


@click.command("batch")
@click.argument("inputs", nargs=-1, required=True)
@click.option("--robot", "-r", "robots", multiple=True, required=True,
              help="Robot name (see `wbr robots`) or a problem TOML; repeat for several robots.")
@click.option("-o", "--out-dir", "out_dir", required=True, type=click.Path(file_okay=False, path_type=Path),
              help="OUTDIR: outputs in OUTDIR/<robot>/ mirroring the inputs, and OUTDIR/manifest.jsonl.")
@click.option("--workers", "-j", type=click.IntRange(min=1), default=None,
              help="Worker processes (default: one per CPU; with Ray, one per CPU of the cluster).")
@click.option("--executor", type=click.Choice(["local", "ray"]), default="local", show_default=True,
              help="local: worker processes on this machine. ray: Ray actors (pip install 'wbr[ray]').")
@click.option("--ray-address", default=None,
              help="With --executor ray: the cluster to join (e.g. auto, ray://head:10001); default a local Ray.")
@click.option("--timeout-s", type=click.FloatRange(min=0.0, min_open=True), default=None,
              help="Fail a clip still solving after this many seconds (its worker is killed and replaced).")
@click.option("--memory-limit-mb", type=click.IntRange(min=1), default=None,
              help="Cap each worker's private memory (MiB): a clip needing more fails as out of memory.")
@click.option("--force", is_flag=True, help="Solve every clip again, even those already done.")
@click.option("--quiet", "-q", is_flag=True, help="No progress bar and no summary table.")
@solve_options
def batch_cmd(
    inputs: tuple[str, ...],
    robots: tuple[str, ...],
    out_dir: Path,
    workers: int | None,
    executor: str,
    ray_address: str | None,
    timeout_s: float | None,
    memory_limit_mb: int | None,
    force: bool,
    quiet: bool,
    **solve_kw: Any,
) -> None:
    """Retarget every clip of INPUTS to each ROBOT, on a pool of workers.

    INPUTS are clip files (.bvh, .npz), directories (searched recursively), glob patterns
    ('data/**/*.bvh', quoted) or text files listing such paths one per line. Each output
    mirrors its input's place in the tree under OUTDIR/<robot>/. OUTDIR/manifest.jsonl gets
    one record per clip × robot (status, error, SHA-256s, options, timings, metrics). A rerun
    skips the clips already done with the same options and solves the rest, also after a
    crash. Exit status: 0 when every clip succeeded, 1 when some failed, 2 on a usage error.
    """
    from wbr.batch import BatchConfig, SolveOptions, run_batch
    from wbr.batch.summary import summary_table

    if ray_address is not None and executor != "ray":
        raise click.UsageError("--ray-address needs --executor ray")
    from wbr.cli.common import solver_config_from_options
    from wbr.config import to_toml

    config_path = solve_kw.pop("config_path", None)
    if config_path is not None:
        solver_config = solver_config_from_options(str(solve_kw["balance"]), config_path)
        solve_kw["balance"] = solver_config.balance  # recorded as it is solved
        solve_kw["solver_config"] = to_toml(solver_config)
    config = BatchConfig(
        inputs=inputs,
        robots=robots,
        out_dir=out_dir,
        options=SolveOptions.from_kwargs(solve_kw),
        workers=workers,
        executor=executor,
        ray_address=ray_address,
        timeout_s=timeout_s,
        memory_limit_mb=memory_limit_mb,
        force=force,
    )
    bar = _ProgressBar(disable=quiet or not sys.stderr.isatty())
    from tqdm.contrib.logging import logging_redirect_tqdm

    try:
        with logging_redirect_tqdm():
            result = run_batch(config, observer=bar)
    finally:
        bar.close()
    if not quiet:
        click.echo(summary_table(result.records, result.wall_time_s, result.workers))
        click.echo(f"manifest: {result.out_dir / 'manifest.jsonl'}")
    sys.exit(result.exit_code)


COMMANDS = [batch_cmd]
