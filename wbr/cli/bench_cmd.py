"""``wbr bench``: per-frame solver throughput (frames/s on one core), per robot, with a baseline."""

from __future__ import annotations

import os
import platform
from pathlib import Path

import click

EXAMPLE_WALK = Path(__file__).resolve().parents[2] / "examples" / "clips" / "walk.npz"


@click.command("bench")
@click.option("--clip", type=click.Path(dir_okay=False, path_type=Path), default=EXAMPLE_WALK, show_default=True)
@click.option("--robots", default="talos,g1", show_default=True, help="Comma-separated robots.")
@click.option("--repeat", type=int, default=3, show_default=True, help="Timed repetitions (best is reported).")
def bench_cmd(clip: Path, robots: str, repeat: int) -> None:
    """Time the per-frame solver on CLIP: every constraint on, against a baseline in the same run.

    The baseline is the same QP with self-collision, ground and balance off (joint and velocity
    limits and contacts kept), so the ratio shows what the feasibility constraints cost.
    Single-threaded BLAS is forced (one core).
    """
    for var in ("OMP_NUM_THREADS", "OPENBLAS_NUM_THREADS", "MKL_NUM_THREADS"):
        os.environ.setdefault(var, "1")
    import time

    from wbr.io.load import load_clip
    from wbr.pipeline import get_solver, prepare
    from wbr.robot.model import load_robot
    from wbr.solve.config import SolverConfig

    human = load_clip(clip)
    click.echo(f"machine: {platform.machine()} {platform.processor() or ''} {os.cpu_count()} cores, python {platform.python_version()}")
    click.echo(f"clip: {clip.name}, {human.num_frames} frames at {human.fps:g} fps")
    click.echo(f"{'robot':<8} {'config':<26} {'frames/s':>9} {'ms/frame':>9} {'ratio':>6}")
    for name in robots.split(","):
        model = load_robot(name)
        _, contacts, targets = prepare(human, model, "rotation-copy")
        results = {}
        for label, cfg in (
            ("baseline (limits+contacts)", SolverConfig(balance="off", self_collision=False, ground=False)),
            ("all constraints (static)", SolverConfig(balance="static")),
        ):
            solver = get_solver(name, cfg)
            best = float("inf")
            for _ in range(repeat):
                t0 = time.perf_counter()
                solver.solve(targets, contacts)
                best = min(best, time.perf_counter() - t0)
            results[label] = human.num_frames / best
        base = results["baseline (limits+contacts)"]
        for label, fps in results.items():
            click.echo(f"{name:<8} {label:<26} {fps:>9.0f} {1000.0 / fps:>9.3f} {fps / base:>6.2f}")


COMMANDS = [bench_cmd]
