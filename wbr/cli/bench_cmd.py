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
    limits and contacts kept), so the ratio shows what the feasibility constraints cost; the
    static balance and the zmp mode (CoM plan included) follow (the centroidal default is the zmp
    per-frame pass twice, with a plan between).
    Single-threaded BLAS is forced (one core). The last columns say what dominates: placo QP solves
    per frame (sub-steps, corrections and relaxation retries included), milliseconds per QP, and
    the share of the time spent inside placo's solve (the rest is Python around it).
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
    click.echo(f"{'robot':<8} {'config':<26} {'frames/s':>9} {'ms/frame':>9} {'ratio':>6} {'QPs/frame':>9} {'ms/QP':>6} {'in QP':>6}")
    for name in robots.split(","):
        model = load_robot(name)
        _, contacts, targets = prepare(human, model, "rotation-copy")
        results = {}
        for label, cfg in (
            ("baseline (limits+contacts)", SolverConfig(balance="off", self_collision=False, ground=False)),
            ("all constraints (static)", SolverConfig(balance="static")),
            ("all constraints (zmp)", SolverConfig(balance="zmp")),
        ):
            solver = get_solver(name, cfg)
            best, stats = float("inf"), None
            for _ in range(repeat):
                t0 = time.perf_counter()
                solver.solve(targets, contacts)
                elapsed = time.perf_counter() - t0
                if elapsed < best:
                    best, stats = elapsed, solver.last_stats
            results[label] = (human.num_frames / best, stats)
        base = results["baseline (limits+contacts)"][0]
        for label, (fps, st) in results.items():
            qps = st.qp_solves / st.frames if st else float("nan")
            ms_qp = 1000.0 * st.qp_s / max(st.qp_solves, 1) if st else float("nan")
            share = st.qp_s / st.wall_s if st else float("nan")
            click.echo(f"{name:<8} {label:<26} {fps:>9.0f} {1000.0 / fps:>9.3f} {fps / base:>6.2f} {qps:>9.2f} {ms_qp:>6.3f} {share:>6.0%}")


COMMANDS = [bench_cmd]
