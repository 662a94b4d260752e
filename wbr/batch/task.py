"""The one task function every executor runs: solve one clip for one robot, write it, measure it.

``run_task`` is what a local worker process and a Ray actor both call, with the same inputs,
so the executors give bit-identical outputs. It never raises for a bad clip: a failure comes
back as a failed ``ClipRecord``. ``prepare_worker`` loads the robots and builds their solvers
once per worker process, before its first task.
"""

from __future__ import annotations

import dataclasses
import hashlib
import json
import logging
import os
import socket
import sys
import time
import traceback
from collections import Counter
from collections.abc import Callable, Mapping, Sequence
from dataclasses import dataclass
from datetime import datetime, timezone
from pathlib import Path
from typing import Any

from wbr import __version__
from wbr.batch.manifest import FAILED, OK, ClipRecord
from wbr.batch.options import SolveOptions

log = logging.getLogger(__name__)

#: Environment of a worker process: one solver thread (BLAS/OpenMP pools would oversubscribe the
#: cores the workers already share, and change nothing in the results).
THREAD_ENV: Mapping[str, str] = {
    "OMP_NUM_THREADS": "1",
    "OPENBLAS_NUM_THREADS": "1",
    "MKL_NUM_THREADS": "1",
    "VECLIB_MAXIMUM_THREADS": "1",
    "NUMEXPR_NUM_THREADS": "1",
}


#: The stages of a task, in order (keys of ``ClipRecord.timings_s``, with "total").
STAGES = ("load", "prior", "solve", "refine", "write", "metrics")


@dataclass(frozen=True)
class ClipTask:
    """One clip × robot to solve; plain values only, so it crosses process and machine boundaries.

    Attributes:
        robot: the robot as given (a name or a problem TOML path).
        robot_name: the robot model's name (the output folder).
        input: absolute path of the clip.
        input_rel: the clip's path below the inputs' common root.
        output: absolute path of the output file.
        output_rel: the output's path relative to OUTDIR (the manifest key).
        options: ``SolveOptions.as_dict()``.
        run_id: the batch run.
    """

    robot: str
    robot_name: str
    input: str
    input_rel: str
    output: str
    output_rel: str
    options: Mapping[str, Any]
    run_id: str

    def to_json(self) -> str:
        """The task as JSON (what is sent to a worker)."""
        return json.dumps(dataclasses.asdict(self))

    @classmethod
    def from_json(cls, text: str) -> ClipTask:
        """Inverse of ``to_json``."""
        return cls(**json.loads(text))

    def record(self, status: str, **fields: Any) -> ClipRecord:
        """A manifest record of this task with ``status`` and the given fields."""
        opts = SolveOptions.from_dict(self.options)
        return ClipRecord(
            status=status,
            robot=self.robot_name,
            input=self.input,
            input_rel=self.input_rel,
            output=self.output_rel,
            options=dict(self.options),
            options_sha256=opts.fingerprint(),
            wbr_version=__version__,
            run_id=self.run_id,
            solved_run_id=self.run_id,
            time_utc=utc_now(),
            **fields,
        )


def utc_now() -> str:
    """The current time, ISO 8601 in UTC to the second."""
    return datetime.now(timezone.utc).isoformat(timespec="seconds")


def sha256_file(path: str | os.PathLike[str]) -> str:
    """SHA-256 (hex) of a file's bytes, read in 1 MiB chunks."""
    digest = hashlib.sha256()
    with open(path, "rb") as fh:
        for chunk in iter(lambda: fh.read(1 << 20), b""):
            digest.update(chunk)
    return digest.hexdigest()


def worker_name() -> str:
    """This process as a worker label: ``<host> pid <pid>``."""
    return f"{socket.gethostname()} pid {os.getpid()}"


def peak_rss_mb() -> float | None:
    """This process's peak resident set size in MiB (None where ``resource`` is unavailable)."""
    try:
        import resource
    except ImportError:  # Windows
        return None
    peak = resource.getrusage(resource.RUSAGE_SELF).ru_maxrss
    # ru_maxrss is in KiB on Linux, in bytes on macOS.
    return peak / (1 << 20) if sys.platform == "darwin" else peak / 1024


def limit_memory(limit_mb: int | None) -> None:
    """Cap this process's private writable memory (MiB), so a clip that needs more raises MemoryError.

    The cap is ``RLIMIT_DATA`` (heap and private anonymous mappings, the ``VmData`` of
    ``/proc/<pid>/status``): unlike the address-space cap it leaves out shared mappings such as
    Ray's object store, so it means the same for a local worker and a Ray actor. It counts
    memory reserved but not yet touched: set it well above the worker's ``peak_rss_mb``.
    """
    if not limit_mb:
        return
    import resource

    limit = int(limit_mb) << 20
    resource.setrlimit(resource.RLIMIT_DATA, (limit, limit))


def prepare_worker(robots: Sequence[str], options: Mapping[str, Any]) -> None:
    """Load every robot and build its per-frame solver, once per worker process.

    ``wbr.pipeline`` caches both per process, so every task of the worker reuses them.
    """
    from wbr.pipeline import get_solver
    from wbr.robot.model import load_robot
    from wbr.solve.config import SolverConfig

    opts = SolveOptions.from_dict(options)
    for robot in robots:
        load_robot(robot)
        get_solver(robot, SolverConfig(balance=opts.balance))


def run_task(task: ClipTask, progress: Callable[[int], None] | None = None) -> ClipRecord:
    """Solve one clip for one robot, write the output atomically, and measure it.

    Args:
        task: the clip, robot, output path and options.
        progress: called with the number of frames solved since the last call.

    Returns:
        An ok record (output SHA-256, stage timings, metrics), or a failed record naming the
        error when loading, solving or writing raised. A failed clip leaves no output file.
    """
    timings: dict[str, float] = {}
    state: dict[str, Any] = {}
    t_start = time.perf_counter()
    try:
        _solve_and_write(task, progress, timings, state)
    except MemoryError as exc:
        log.debug("%s: out of memory", task.input, exc_info=True)
        stage = next((s for s in STAGES if s not in timings), "metrics")
        return _failed(task, timings, t_start, state, "out_of_memory", exc, f"out of memory in the {stage} stage")
    except Exception as exc:  # noqa: BLE001 - a clip's failure is recorded, never fatal to the batch
        log.debug("%s: %s", task.input, "".join(traceback.format_exception(exc)))
        return _failed(task, timings, t_start, state, "exception", exc, str(exc) or repr(exc))
    timings["total"] = time.perf_counter() - t_start
    return task.record(
        OK,
        input_sha256=state["input_sha256"],
        output_sha256=state["output_sha256"],
        timings_s=timings,
        frames=state["frames"],
        fps=state["fps"],
        metrics=state.get("metrics", {}),
        metrics_error=state.get("metrics_error"),
        relaxations=state["relaxations"],
        worker=worker_name(),
        peak_rss_mb=peak_rss_mb(),
    )


def _failed(
    task: ClipTask,
    timings: dict[str, float],
    t_start: float,
    state: Mapping[str, Any],
    kind: str,
    exc: BaseException,
    message: str,
) -> ClipRecord:
    timings["total"] = time.perf_counter() - t_start
    return task.record(
        FAILED,
        input_sha256=state.get("input_sha256"),
        error=message,
        error_kind=kind,
        error_type=type(exc).__name__,
        timings_s=timings,
        worker=worker_name(),
        peak_rss_mb=peak_rss_mb(),
    )


def _solve_and_write(
    task: ClipTask,
    progress: Callable[[int], None] | None,
    timings: dict[str, float],
    state: dict[str, Any],
) -> None:
    """The stages of ``run_task``; fills ``timings`` (seconds per stage) and ``state`` as they end."""
    from wbr.io.load import InputOptions, load_clip
    from wbr.io.resample import resample_clip
    from wbr.io.writers import write_trajectory
    from wbr.pipeline import solve_clip
    from wbr.robot.model import load_robot

    opts = SolveOptions.from_dict(task.options)
    t0 = time.perf_counter()
    state["input_sha256"] = sha256_file(task.input)
    human = load_clip(
        task.input,
        skeleton=opts.skeleton,
        units=opts.units,
        fps=opts.clip_fps,
        keep_tpose=opts.keep_tpose,
        inputs=InputOptions(
            body_model=opts.body_model, gender=opts.gender, up=opts.up_axis, min_confidence=opts.min_confidence
        ),
    )
    if opts.resample is not None:
        human = resample_clip(human, opts.resample)
    timings["load"] = time.perf_counter() - t0

    def on_stage(name: str, seconds: float) -> None:
        timings[name] = seconds

    solver_config = None
    if opts.solver_config is not None:
        from wbr.config import from_toml
        from wbr.solve.config import SolverConfig

        solver_config = from_toml(SolverConfig, opts.solver_config, "the batch's --config")
    traj = solve_clip(
        human,
        task.robot,
        opts.prior,
        config=solver_config,
        balance=opts.balance,
        refine=opts.refine,
        model_path=opts.model_path,
        progress=progress,
        max_rate_hz=opts.max_rate,
        on_stage=on_stage,
    )
    t0 = time.perf_counter()
    output = Path(task.output)
    # Atomic (wbr.io.atomic): a killed worker leaves no partial output.
    traj = write_trajectory(traj, load_robot(task.robot), output, opts.fmt, output_fps=opts.output_fps).trajectory
    state["output_sha256"] = sha256_file(output)
    timings["write"] = time.perf_counter() - t0
    state["frames"], state["fps"] = traj.num_frames, traj.fps
    state["relaxations"] = dict(Counter(r.constraint for r in traj.relaxations))
    t0 = time.perf_counter()
    try:
        from wbr.metrics import evaluate

        state["metrics"] = evaluate(traj, load_robot(task.robot), human).as_dict()
    except Exception as exc:  # noqa: BLE001 - the output is written and valid; only its metrics are missing
        log.warning("%s: metrics failed (%s: %s)", task.input, type(exc).__name__, exc)
        state["metrics_error"] = f"{type(exc).__name__}: {exc}"
    timings["metrics"] = time.perf_counter() - t0
