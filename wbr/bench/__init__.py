"""``wbr bench``: the default path timed stage by stage on real clips, on one core.

One module per concept: ``threads`` (one BLAS / OpenMP thread), ``machine`` (where it ran),
``clips`` (which clips, read as ``wbr solve`` reads them), ``runs`` (start-up, ``solve_clip``
with its stage hooks, the synthetic refinement row, the per-frame comparison), ``records``
(what was measured), ``report`` (tables and JSON). ``run_bench`` ties them together; the command
line (``wbr.cli.bench_cmd``) only parses options.
"""

from __future__ import annotations

import importlib
import math
import sys
import time
from collections.abc import Callable
from dataclasses import asdict, dataclass

from wbr.bench.clips import BenchInputError, clip_files, load_bench_clip
from wbr.bench.machine import this_machine
from wbr.bench.prior import PriorRow, run_prior_network
from wbr.bench.records import PerFrameRow, Run, Startup
from wbr.bench.report import BenchReport, text, write_json
from wbr.bench.runs import SYNTHETIC_SECONDS, Config, run_clip, run_per_frame, run_synthetic, startup
from wbr.bench.threads import ThreadPool, one_thread
from wbr.priors.registry import LEARNED

__all__ = ["BenchInputError", "BenchOptions", "BenchReport", "run_bench", "text", "write_json"]

#: Modules a cold process imports before its first solve (timed once when not yet loaded).
_COLD_IMPORTS = ("wbr.pipeline", "wbr.metrics", "wbr.io.writers", "placo", "osqp")


@dataclass(frozen=True)
class BenchOptions:
    """What ``run_bench`` measures.

    Attributes:
        inputs: clip files and directories (empty: the shipped clips).
        robots: robot names.
        priors, balances, refines: the configurations (every combination is a row per clip).
        repeat: repetitions of each run (the fastest is reported; all are in the JSON).
        fps: resample BVH clips to this rate (0: their own).
        seconds: cut clips to their first seconds (0: whole; the synthetic clip too, at most
            ``SYNTHETIC_SECONDS``).
        synthetic: add the synthetic refinement row per robot and refinement method.
        per_frame: the per-frame solver comparison (baseline, static, zmp) instead of the runs.
        outputs: time writing and metrics too.
    """

    inputs: tuple[str, ...] = ()
    robots: tuple[str, ...] = ("talos", "g1")
    priors: tuple[str, ...] = ("rotation-copy",)
    balances: tuple[str, ...] = ("centroidal",)
    refines: tuple[str, ...] = ("sqp",)
    repeat: int = 1
    fps: float = 0.0
    seconds: float = 0.0
    synthetic: bool = True
    per_frame: bool = False
    outputs: bool = True

    def validated(self) -> BenchOptions:
        """``self`` once every name and number is checked.

        Raises:
            BenchInputError: an unknown prior, balance mode or refinement method, no robot,
                ``repeat`` < 1, a negative ``fps`` or ``seconds``.
        """
        from wbr.priors.registry import PRIOR_NAMES
        from wbr.refine.config import METHODS
        from wbr.solve.config import BALANCE_MODES

        for field, values, allowed in (("prior", self.priors, PRIOR_NAMES), ("balance", self.balances, BALANCE_MODES),
                                       ("refine", self.refines, METHODS)):
            if not values:
                raise BenchInputError(f"--{field}: give at least one of {', '.join(allowed)}")
            bad = [v for v in values if v not in allowed]
            if bad:
                raise BenchInputError(f"--{field}: unknown {', '.join(map(repr, bad))}; expected one of {', '.join(allowed)}")
        if not self.robots or not all(self.robots):
            raise BenchInputError("--robots: give at least one robot name")
        if self.repeat < 1:
            raise BenchInputError(f"--repeat must be >= 1, found {self.repeat}")
        if not (self.fps >= 0 and math.isfinite(self.fps)) or not (self.seconds >= 0 and math.isfinite(self.seconds)):
            raise BenchInputError(f"--fps and --seconds must be >= 0 (0: the clip's own), found {self.fps}, {self.seconds}")
        return self


def _cold_imports(priors: tuple[str, ...]) -> tuple[float, tuple[str, ...]]:
    """Seconds to import those of ``_COLD_IMPORTS`` not loaded yet (and the learned prior's
    module, torch with it, when ``priors`` name it), and their names."""
    wanted = _COLD_IMPORTS + (("wbr.priors.learned",) if LEARNED in priors else ())
    missing = tuple(name for name in wanted if name not in sys.modules)
    t0 = time.perf_counter()
    for name in missing:
        importlib.import_module(name)
    return time.perf_counter() - t0, missing


def run_bench(options: BenchOptions, progress: Callable[[str], None] | None = None) -> BenchReport:
    """Measure what ``options`` asks (see ``BenchOptions``); ``progress`` gets a line per run.

    Every clip is read before anything is timed, so that a bad input fails first.

    Raises:
        BenchInputError: bad options or inputs.
        ClipFormatError, UnknownJointError: a clip file that cannot be read as a clip.
    """
    opts = options.validated()
    with one_thread() as pools:
        return _run(opts, pools, progress or (lambda _line: None))


def _run(opts: BenchOptions, pools: tuple[ThreadPool, ...], say: Callable[[str], None]) -> BenchReport:
    """``run_bench`` inside the one-thread block."""
    clips = [load_bench_clip(name, path, opts.fps, opts.seconds) for name, path in clip_files(list(opts.inputs))]
    machine = this_machine(pools)
    imports_s, imported = _cold_imports(opts.priors)
    startups: list[Startup] = []
    runs: list[Run] = []
    per_frame: list[PerFrameRow] = []
    prior_rows: list[PriorRow] = []
    configs = [Config(p, b, r) for p in opts.priors for b in opts.balances for r in opts.refines]
    for robot in opts.robots:
        # Robot-major: the solvers of one robot stay in ``get_solver``'s cache while its runs use them.
        startups += startup(robot, opts.balances)
        if opts.per_frame:
            for clip in clips:
                say(f"per-frame {clip.name} on {robot}")
                per_frame += run_per_frame(clip, robot, opts.repeat)
            continue
        for clip in clips:
            for config in configs:
                say(f"{clip.name} ({clip.clip.num_frames} frames) on {robot}, {config.label()}")
                runs.append(run_clip(clip, robot, config, opts.repeat, opts.outputs))
        if LEARNED in opts.priors and clips:
            say(f"learned prior's network on {robot}")
            prior_rows.append(run_prior_network(robot, clips, opts.repeat))
    if opts.synthetic and not opts.per_frame:
        seconds = min(SYNTHETIC_SECONDS, opts.seconds) if opts.seconds > 0 else SYNTHETIC_SECONDS
        for robot in opts.robots:
            for method in (m for m in opts.refines if m != "none"):
                say(f"synthetic {seconds:g} s on {robot}, refine {method}")
                runs.append(run_synthetic(robot, method, seconds, opts.repeat))
    options_dict = asdict(opts)
    options_dict["clips"] = [{"name": c.name, "path": str(c.path), "file_fps": c.file_fps, "file_frames": c.file_frames,
                              "fps": c.clip.fps, "frames": c.clip.num_frames} for c in clips]
    options_dict["imports_s"] = imports_s
    options_dict["imported"] = list(imported)
    return BenchReport(machine, options_dict, tuple(startups), tuple(runs), tuple(per_frame), tuple(prior_rows))
