"""``run_batch``: every clip × robot of a batch, resumed from OUTDIR's manifest, on one executor.

Resuming: a clip × robot whose latest manifest record is ok (or skipped) is skipped when the
record was made with the same options, the input's SHA-256 is the recorded one, and the
output exists with the recorded SHA-256; anything else (no record, a failure, other options,
a changed input, a missing or altered output) is solved again. Crash safety comes from three
things: outputs are written atomically (``wbr.io.atomic``) before their record, the manifest
is appended one fsynced line at a time by this process alone, and OUTDIR is locked so two
batches never write it at once; temporary files a killed batch left behind are removed.
"""

from __future__ import annotations

import contextlib
import dataclasses
import logging
import os
import re
import time
from collections.abc import Iterator, Sequence
from dataclasses import dataclass, field
from datetime import datetime, timezone
from pathlib import Path
from typing import Protocol

from wbr.batch.inputs import InputClip, check_unique_outputs, discover, output_rel
from wbr.batch.manifest import (
    FAILED,
    MANIFEST_NAME,
    OK,
    SKIPPED,
    ClipRecord,
    ManifestWriter,
    latest_by_output,
    read_manifest,
)
from wbr.batch.options import BatchOptionsError, SolveOptions
from wbr.batch.pool import WorkerPool
from wbr.batch.scheduler import TaskObserver, run_tasks
from wbr.batch.task import ClipTask, sha256_file, utc_now
from wbr.errors import WbrError

log = logging.getLogger(__name__)

EXECUTORS = ("local", "ray")
LOCK_NAME = ".wbr-batch.lock"
#: Names of the temporary files ``wbr.io.atomic.atomic_open`` writes (``.<name>.<8 random chars>.tmp``).
_TEMP_FILE = re.compile(r"^\..+\.[a-z0-9_]{8}\.tmp$")


class BatchLockedError(WbrError):
    """Another batch is writing the same OUTDIR."""


@dataclass(frozen=True)
class BatchConfig:
    """One batch.

    Attributes:
        inputs: clip files, directories, glob patterns or text lists of paths.
        robots: robot names or problem TOML paths (each clip is solved for each).
        out_dir: OUTDIR: outputs under ``<robot>/``, the manifest, the lock.
        options: how each clip is solved and written.
        workers: number of workers; None: one per CPU (local) or per CPU of the Ray cluster.
        executor: "local" (worker processes here) or "ray" (Ray actors).
        ray_address: Ray cluster address; None: a local Ray.
        timeout_s: most seconds one clip may take on its worker; None: no limit.
        memory_limit_mb: cap of each worker's private memory (MiB, ``limit_memory``); None: no cap.
        force: solve every clip again, even those with a valid output.
    """

    inputs: tuple[str, ...]
    robots: tuple[str, ...]
    out_dir: Path
    options: SolveOptions = field(default_factory=SolveOptions)
    workers: int | None = None
    executor: str = "local"
    ray_address: str | None = None
    timeout_s: float | None = None
    memory_limit_mb: int | None = None
    force: bool = False


@dataclass(frozen=True)
class BatchResult:
    """What a batch did.

    Attributes:
        run_id: this run's id (in every record it wrote).
        out_dir: OUTDIR.
        records: this run's records, one per clip × robot (skipped ones first, then in the
            order the clips finished).
        wall_time_s: seconds from start to end.
        workers: number of workers it ran.
    """

    run_id: str
    out_dir: Path
    records: tuple[ClipRecord, ...]
    wall_time_s: float
    workers: int

    def count(self, status: str) -> int:
        """Number of records with ``status``."""
        return sum(r.status == status for r in self.records)

    @property
    def exit_code(self) -> int:
        """0 when no clip failed, else 1."""
        return 1 if self.count(FAILED) else 0


class BatchObserver(TaskObserver, Protocol):
    """Is told the plan, then what the workers do (``TaskObserver``)."""

    def planned(self, total: int, skipped: int, workers: int) -> None:
        """``total`` clips × robots, of which ``skipped`` are already done, on ``workers`` workers."""


def default_workers() -> int:
    """The CPUs this process may run on."""
    try:
        return len(os.sched_getaffinity(0))
    except AttributeError:  # macOS, Windows
        return os.cpu_count() or 1


def new_run_id() -> str:
    """A run id: the UTC start time and this process's id."""
    return f"{datetime.now(timezone.utc).strftime('%Y%m%dT%H%M%SZ')}-{os.getpid()}"


def robot_names(robots: Sequence[str]) -> dict[str, str]:
    """Robot as given -> the robot's name (its output folder), each robot once.

    Raises:
        UnknownRobotError, ProblemFileError: see ``wbr.robot.problem.load_problem``.
        BatchOptionsError: two robots with the same name, or none.
    """
    from wbr.robot.problem import load_problem

    if not robots:
        raise BatchOptionsError("no robot: give --robot (e.g. --robot talos), repeatable")
    names: dict[str, str] = {}
    for robot in dict.fromkeys(robots):
        name = load_problem(robot).name
        if name in names.values():
            raise BatchOptionsError(f"two robots are named {name!r} ({robot!r}): their outputs would collide")
        names[robot] = name
    return names


@contextlib.contextmanager
def locked(out_dir: Path) -> Iterator[None]:
    """Hold OUTDIR's lock (released by the kernel when the process dies, ``kill -9`` included).

    Raises:
        BatchLockedError: another batch holds it.
    """
    try:
        import fcntl
    except ImportError:  # Windows: no advisory locks; one batch per OUTDIR is then the user's care
        yield
        return
    fd = os.open(out_dir / LOCK_NAME, os.O_RDWR | os.O_CREAT, 0o666)
    try:
        try:
            fcntl.flock(fd, fcntl.LOCK_EX | fcntl.LOCK_NB)
        except BlockingIOError as exc:
            raise BatchLockedError(f"{out_dir}: another wbr batch is writing this directory") from exc
        yield
    finally:
        os.close(fd)


def remove_stale_temporaries(out_dir: Path) -> int:
    """Delete the temporary files of atomic writes a killed batch left in OUTDIR; returns how many.

    Only called with OUTDIR's lock held, so no live batch is writing them.
    """
    removed = 0
    for dirpath, _, filenames in os.walk(out_dir):
        for name in filenames:
            if _TEMP_FILE.match(name):
                with contextlib.suppress(FileNotFoundError):
                    os.unlink(os.path.join(dirpath, name))
                    removed += 1
    if removed:
        log.info("%s: removed %d temporary file(s) of an interrupted batch", out_dir, removed)
    return removed


def why_not_reusable(
    previous: ClipRecord | None, clip: InputClip, options_sha256: str, out_dir: Path
) -> str | None:
    """None when ``previous`` is a valid output of ``clip`` with these options, else why not."""
    if previous is None:
        return "not solved yet"
    if previous.status not in (OK, SKIPPED):
        return f"the last attempt {previous.status}"
    if previous.options_sha256 != options_sha256:
        return "the options changed"
    output = out_dir / previous.output
    if not output.is_file():
        return "the output is missing"
    if sha256_file(output) != previous.output_sha256:
        return "the output differs from the one recorded"
    if sha256_file(clip.path) != previous.input_sha256:
        return "the input changed"
    return None


def run_batch(
    config: BatchConfig, observer: BatchObserver | None = None, pool: WorkerPool | None = None
) -> BatchResult:
    """Solve every clip × robot of ``config`` not already done, recording each in the manifest.

    Args:
        config: inputs, robots, OUTDIR, options, executor.
        observer: told the plan and the workers' progress (the CLI's progress bar).
        pool: the workers to use instead of the executor's (``config.executor`` is then unused).

    Returns:
        This run's records and timing; a failed clip is a record, never an exception.

    Raises:
        BatchInputError, BatchOptionsError, BatchLockedError, WbrError: a usage error, before any
            clip is solved (an unknown robot, an input that names nothing, ...).
        WorkerStartError: the workers cannot start.
    """
    t0 = time.perf_counter()
    options = config.options
    if config.executor not in EXECUTORS:
        raise BatchOptionsError(f"executor must be one of {list(EXECUTORS)}, found {config.executor!r}")
    from wbr.io.writers import FORMAT_SUFFIXES

    if options.fmt not in FORMAT_SUFFIXES:
        raise BatchOptionsError(f"output format must be one of {sorted(FORMAT_SUFFIXES)}, found {options.fmt!r}")
    if config.workers is not None and config.workers < 1:
        raise BatchOptionsError(f"--workers must be at least 1, found {config.workers}")
    if config.timeout_s is not None and not config.timeout_s > 0:
        raise BatchOptionsError(f"--timeout-s must be > 0, found {config.timeout_s}")
    if config.executor == "ray" and pool is None:
        from wbr.batch.ray_pool import import_ray

        import_ray()  # Ray missing is a usage error, found before OUTDIR is touched
    names = robot_names(config.robots)
    out_dir = Path(config.out_dir)
    clips = discover(config.inputs, exclude=out_dir)
    check_unique_outputs(clips, options.fmt)
    out_dir.mkdir(parents=True, exist_ok=True)
    run_id = new_run_id()
    opts = options.as_dict()
    fingerprint = options.fingerprint()
    with locked(out_dir), ManifestWriter(out_dir / MANIFEST_NAME) as manifest:
        remove_stale_temporaries(out_dir)
        latest = latest_by_output(read_manifest(manifest.path))
        records: list[ClipRecord] = []
        tasks: list[ClipTask] = []
        for clip in clips:
            for robot, name in names.items():
                rel = output_rel(clip, name, options.fmt)
                previous = latest.get(str(rel))
                reason = "--force" if config.force else why_not_reusable(previous, clip, fingerprint, out_dir)
                if reason is None and previous is not None:
                    record = dataclasses.replace(
                        previous,
                        status=SKIPPED,
                        input=str(clip.path),
                        input_rel=str(clip.rel),
                        run_id=run_id,
                        solved_run_id=previous.solved_run_id or previous.run_id,
                        time_utc=utc_now(),
                    )
                    records.append(record)
                    continue
                log.debug("%s (%s): solving, %s", clip.path, name, reason)
                tasks.append(
                    ClipTask(robot, name, str(clip.path), str(clip.rel), str(out_dir / rel), str(rel), opts, run_id)
                )
        manifest.append_many(records)  # the skipped ones, with one fsync
        # Longest first (file size stands for the clip's length): the last clips to finish are
        # then short ones, so the workers run out of work together instead of one finishing a
        # long clip alone (the order of the outputs does not change what each one is).
        tasks.sort(key=lambda task: -_size(task.input))
        if tasks and pool is None:
            pool = _make_pool(config, list(names), opts, len(tasks))
        workers = pool.size if tasks and pool is not None else 0
        if records:
            log.info("%d of %d clip × robot output(s) already done, skipped", len(records), len(records) + len(tasks))
        if observer is not None:
            observer.planned(len(records) + len(tasks), len(records), workers)

        def on_record(record: ClipRecord) -> None:
            manifest.append(record)
            records.append(record)

        if tasks and pool is not None:
            try:
                run_tasks(pool, tasks, timeout_s=config.timeout_s, on_record=on_record, observer=observer)
            finally:
                # A worker killed mid-write (timeout, crash) leaves its temporary file; every worker is
                # stopped now and OUTDIR is still locked.
                remove_stale_temporaries(out_dir)
    return BatchResult(run_id, out_dir, tuple(records), time.perf_counter() - t0, workers)


def _size(path: str) -> int:
    """Bytes of ``path`` (0 if it cannot be read: the task then fails and is recorded as usual)."""
    try:
        return os.path.getsize(path)
    except OSError:
        return 0


def _make_pool(config: BatchConfig, robots: list[str], options: dict, n_tasks: int) -> WorkerPool:
    """The executor's pool, no larger than the number of tasks."""
    if config.executor == "ray":
        from wbr.batch.ray_pool import RayPool

        size = None if config.workers is None else min(config.workers, max(n_tasks, 1))
        return RayPool(size, robots, options, config.ray_address, config.memory_limit_mb)
    from wbr.batch.local import LocalPool

    size = min(config.workers or default_workers(), max(n_tasks, 1))
    return LocalPool(size, robots, options, config.memory_limit_mb)
