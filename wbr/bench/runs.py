"""Time the default path on a clip: start-up, then ``solve_clip`` step by step, then writing and metrics.

Every run goes through ``wbr.pipeline.solve_clip`` (what ``wbr solve`` runs) with its ``on_stage``
and ``on_step`` hooks, so the per-frame solver's and the refinement's own counts come with the
times. Nothing here changes what is computed.
"""

from __future__ import annotations

import functools
import math
import tempfile
import time
from collections.abc import Callable
from dataclasses import dataclass
from pathlib import Path

from wbr.bench.clips import BenchClip
from wbr.bench.records import PerFrameRow, Run, Startup
from wbr.refine.stats import RefineStats
from wbr.solve.frame_solver import SolveStats

#: The synthetic refinement row: ``wbr.refine.synthetic.synthetic_clip`` at this rate, jitter
#: and seed (what ``examples/bench_refine.py`` refined), ``SYNTHETIC_SECONDS`` long.
SYNTHETIC_FPS = 30.0
SYNTHETIC_NOISE_RAD = 0.01
SYNTHETIC_SEED = 0
SYNTHETIC_SECONDS = 10.0


@dataclass(frozen=True)
class Config:
    """One configuration of the default path: prior, balance mode, refinement method."""

    prior: str
    balance: str
    refine: str

    def label(self) -> str:
        return f"{self.prior}/{self.balance}/{self.refine}"


def _timed_cached(cached: Callable[..., object], call: Callable[[], object]) -> tuple[float, bool]:
    """(seconds of ``call()``, whether the lru cache ``cached`` missed: a cold call)."""
    misses = cached.cache_info().misses  # type: ignore[attr-defined]
    t0 = time.perf_counter()
    call()
    seconds = time.perf_counter() - t0
    return seconds, cached.cache_info().misses > misses  # type: ignore[attr-defined]


def startup(robot: str, balances: tuple[str, ...]) -> list[Startup]:
    """Time ``load_robot`` once and ``get_solver`` for each of ``balances`` (cold when first in the process)."""
    from wbr.pipeline import get_solver
    from wbr.robot.model import load_robot
    from wbr.solve.config import SolverConfig

    load_s, load_cold = _timed_cached(load_robot, lambda: load_robot(robot))
    out = []
    for balance in balances:
        config = SolverConfig(balance=balance)
        solver_s, solver_cold = _timed_cached(get_solver, functools.partial(get_solver, robot, config))
        out.append(Startup(robot, balance, load_s, solver_s, load_cold, solver_cold))
    return out


def run_clip(clip: BenchClip, robot: str, config: Config, repeat: int = 1, outputs: bool = True) -> Run:
    """``solve_clip`` on ``clip`` ``repeat`` times; the fastest repetition's numbers.

    ``outputs``: also time writing the trajectory (npz, to a temporary directory) and
    ``wbr.metrics.evaluate`` of it, once.
    """
    from wbr.io.writers import write_trajectory
    from wbr.metrics import evaluate
    from wbr.pipeline import Step, canonical, solve_clip
    from wbr.robot.model import load_robot

    if repeat < 1:
        raise ValueError(f"repeat must be >= 1, found {repeat}")
    best: tuple[float, list[Step], list[tuple[str, float]], object] | None = None
    repeats = []
    for _ in range(repeat):
        steps: list[Step] = []
        stages: list[tuple[str, float]] = []

        def on_stage(name: str, seconds: float, out: list[tuple[str, float]] = stages) -> None:
            out.append((name, seconds))

        t0 = time.perf_counter()
        traj = solve_clip(clip.clip, robot, config.prior, balance=config.balance, refine=config.refine,
                          on_stage=on_stage, on_step=steps.append)
        path_s = time.perf_counter() - t0
        repeats.append(path_s)
        if best is None or path_s < best[0]:
            best = (path_s, steps, stages, traj)
    assert best is not None
    path_s, steps, stages, traj_best = best
    write_s = metrics_s = math.nan
    if outputs:
        from wbr.types import RobotTrajectory

        assert isinstance(traj_best, RobotTrajectory)
        model = load_robot(robot)
        with tempfile.TemporaryDirectory(prefix="wbr-bench-") as tmp:
            t0 = time.perf_counter()
            written = write_trajectory(traj_best, model, Path(tmp) / "out.npz", "npz").trajectory
            write_s = time.perf_counter() - t0
        t0 = time.perf_counter()
        evaluate(written, model, canonical(clip.clip))
        metrics_s = time.perf_counter() - t0
    return Run(
        clip=clip.name, robot=robot, prior=config.prior, balance=config.balance, refine=config.refine,
        synthetic=False, frames=clip.clip.num_frames, fps=clip.clip.fps,
        steps=tuple((s.name, s.seconds) for s in steps), stages=tuple(stages), path_s=path_s,
        passes=tuple(s.stats for s in steps if isinstance(s.stats, SolveStats)),
        refine_stats=tuple(s.stats for s in steps if isinstance(s.stats, RefineStats)),
        write_s=write_s, metrics_s=metrics_s, repeats_s=tuple(repeats),
        fell_back=any(s.name == "fallback" for s in steps),
    )


def run_synthetic(robot: str, method: str, seconds: float = SYNTHETIC_SECONDS, repeat: int = 1) -> Run:
    """The refinement alone (``method``, default configuration) on the synthetic clip of ``robot``."""
    from wbr.refine import refine
    from wbr.refine.synthetic import synthetic_clip
    from wbr.robot.model import load_robot

    model = load_robot(robot)
    traj, targets, contacts = synthetic_clip(model, seconds=seconds, fps=SYNTHETIC_FPS,
                                             noise_rad=SYNTHETIC_NOISE_RAD, seed=SYNTHETIC_SEED)
    best: tuple[float, RefineStats | None] | None = None
    repeats = []
    for _ in range(max(repeat, 1)):
        got: list[RefineStats] = []
        t0 = time.perf_counter()
        refine(traj, model, targets, contacts, method, on_stats=got.append)
        elapsed = time.perf_counter() - t0
        repeats.append(elapsed)
        if best is None or elapsed < best[0]:
            best = (elapsed, got[0] if got else None)
    assert best is not None
    elapsed, stats = best
    return Run(
        clip=f"synthetic {seconds:g} s", robot=robot, prior="", balance="", refine=method, synthetic=True,
        frames=traj.num_frames, fps=traj.fps, steps=(("refine.refine", elapsed),), stages=(("refine", elapsed),),
        path_s=elapsed, passes=(), refine_stats=() if stats is None else (stats,), write_s=math.nan,
        metrics_s=math.nan, repeats_s=tuple(repeats), fell_back=False,
    )


#: The per-frame comparison's configurations: the baseline (joint and velocity limits and
#: contacts kept; self-collision, ground and balance off), then static and zmp balance.
PER_FRAME_CONFIGS = ("baseline", "static", "zmp")


def run_per_frame(clip: BenchClip, robot: str, repeat: int = 3) -> list[PerFrameRow]:
    """The per-frame solver alone on ``clip`` (rotation-copy targets), in each of ``PER_FRAME_CONFIGS``."""
    from wbr.pipeline import get_solver, prepare
    from wbr.robot.model import load_robot
    from wbr.solve.config import SolverConfig

    _, contacts, targets = prepare(clip.clip, load_robot(robot), "rotation-copy")
    configs = {
        "baseline": SolverConfig(balance="off", self_collision=False, ground=False),
        "static": SolverConfig(balance="static"),
        "zmp": SolverConfig(balance="zmp"),
    }
    rows = []
    for name in PER_FRAME_CONFIGS:
        solver = get_solver(robot, configs[name])
        best, stats = math.inf, None
        for _ in range(max(repeat, 1)):
            t0 = time.perf_counter()
            solver.solve(targets, contacts)
            elapsed = time.perf_counter() - t0
            if elapsed < best:
                best, stats = elapsed, solver.last_stats
        assert stats is not None
        rows.append(PerFrameRow(clip.name, robot, name, clip.clip.num_frames, best, stats))
    return rows
