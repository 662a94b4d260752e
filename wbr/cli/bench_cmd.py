"""``wbr bench``: the default path timed stage by stage on real clips, on one core (``wbr.bench``)."""

from __future__ import annotations

from pathlib import Path

import click

from wbr.priors.registry import DEFAULT_PRIOR
from wbr.refine.config import DEFAULT_METHOD as DEFAULT_REFINE
from wbr.solve.config import DEFAULT_BALANCE


def _names(value: str) -> tuple[str, ...]:
    return tuple(v.strip() for v in value.split(",") if v.strip())


@click.command("bench")
@click.argument("inputs", nargs=-1, type=str)
@click.option("--robots", default="talos,g1", show_default=True, help="Comma-separated robots.")
@click.option("--priors", "--prior", "priors", default=DEFAULT_PRIOR, show_default=True,
              help="Comma-separated priors (a row each).")
@click.option("--balance", "balances", default=DEFAULT_BALANCE, show_default=True,
              help="Comma-separated balance modes (a row each).")
@click.option("--refine", "refines", default=DEFAULT_REFINE, show_default=True,
              help="Comma-separated refinement methods (a row each).")
@click.option("--repeat", type=click.IntRange(min=1), default=1, show_default=True,
              help="Repetitions of each run: the fastest is reported, every one is in the JSON.")
@click.option("--fps", type=click.FloatRange(min=0.0), default=0.0, show_default=True,
              help="Resample BVH clips to this rate before solving (0: their own rate).")
@click.option("--seconds", type=click.FloatRange(min=0.0), default=0.0, show_default=True,
              help="Cut each clip to its first SECONDS (0: whole clips).")
@click.option("--synthetic/--no-synthetic", default=True, show_default=True,
              help="Add the synthetic refinement row (a smooth clip with 0.01 rad jitter) per robot.")
@click.option("--per-frame", "per_frame", is_flag=True,
              help="Time the per-frame solver alone instead: a baseline (self-collision, ground and balance "
              "off), static and zmp, on each clip (default: the shipped walk).")
@click.option("--no-outputs", "no_outputs", is_flag=True, help="Do not time writing and metrics.")
@click.option("--json", "json_path", type=click.Path(dir_okay=False, path_type=Path), default=None,
              help="Also write every number to this JSON file (atomically).")
def bench_cmd(
    inputs: tuple[str, ...],
    robots: str,
    priors: str,
    balances: str,
    refines: str,
    repeat: int,
    fps: float,
    seconds: float,
    synthetic: bool,
    per_frame: bool,
    no_outputs: bool,
    json_path: Path | None,
) -> None:
    """Time the default path on INPUTS (clip files and directories; default: the shipped clips).

    Each clip × robot × configuration runs through ``solve_clip`` as ``wbr solve`` does, on one
    core (one BLAS/OpenMP thread, pinned even where numpy was loaded first): start-up (robot
    loading, solver construction, once per robot), the prior, the per-frame passes (QPs, QPs per
    frame, ms per QP, share inside placo), the refinement by phase (SQP iterations, OSQP set-ups
    and solves, repair passes, fallback frames), the hard-target check, writing and metrics,
    each as frames per second. See docs/benchmarks.md ("wbr bench") for every column.
    """
    from wbr.bench import BenchOptions, run_bench, text, write_json
    from wbr.bench.clips import SHIPPED_CLIPS

    if per_frame and not inputs:
        inputs = (str(SHIPPED_CLIPS / "walk.npz"),)
    options = BenchOptions(
        inputs=inputs, robots=_names(robots), priors=_names(priors), balances=_names(balances),
        refines=_names(refines), repeat=repeat, fps=fps, seconds=seconds, synthetic=synthetic,
        per_frame=per_frame, outputs=not no_outputs,
    )
    report = run_bench(options, progress=lambda line: click.echo(line, err=True))
    click.echo(text(report))
    if json_path is not None:
        write_json(report, json_path)
        click.echo(f"wrote {json_path}", err=True)


COMMANDS = [bench_cmd]
