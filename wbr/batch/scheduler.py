"""Hands clips to the workers of a pool, one at a time each, and enforces the timeout.

The same loop drives every executor. A clip's timeout counts from when its worker receives
it; a clip past it, or whose worker dies, gets a failed record, its worker is replaced and
the batch goes on. Every record goes to ``on_record`` as soon as it is known.
"""

from __future__ import annotations

import logging
import time
from collections import deque
from collections.abc import Callable, Sequence
from dataclasses import dataclass
from typing import Protocol

from wbr.batch.manifest import FAILED, ClipRecord
from wbr.batch.pool import Died, Done, Progress, Ready, WorkerPool
from wbr.batch.task import ClipTask

log = logging.getLogger(__name__)


class TaskObserver(Protocol):
    """Is told what the workers are doing (the CLI's progress bar; every method optional in effect)."""

    def task_started(self, worker: str, task: ClipTask) -> None:
        """A worker (its label) started a clip."""

    def frames_solved(self, worker: str, frames: int) -> None:
        """A worker solved ``frames`` more frames of its clip."""

    def task_finished(self, worker: str, record: ClipRecord) -> None:
        """A worker's clip ended (ok or failed)."""


@dataclass
class _Running:
    task: ClipTask
    started: float
    deadline: float | None


def run_tasks(
    pool: WorkerPool,
    tasks: Sequence[ClipTask],
    *,
    timeout_s: float | None,
    on_record: Callable[[ClipRecord], None],
    observer: TaskObserver | None = None,
) -> None:
    """Run every task on ``pool`` (started here, closed at the end).

    Args:
        pool: the workers.
        tasks: clips × robots, run in this order.
        timeout_s: most seconds a clip may run on its worker; None: no limit.
        on_record: called with each task's record (ok or failed) as it ends.
        observer: told about starts, frames and ends.
    """
    pending = deque(tasks)
    running: dict[int, _Running] = {}
    idle: list[int] = []
    labels: dict[int, str] = {}
    pool.start()
    try:
        while pending or running:
            while idle and pending:
                worker, task = idle.pop(0), pending.popleft()
                now = time.monotonic()
                running[worker] = _Running(task, now, None if timeout_s is None else now + timeout_s)
                pool.submit(worker, task)
                if observer is not None:
                    observer.task_started(labels[worker], task)
            deadlines = [r.deadline for r in running.values() if r.deadline is not None]
            wait = None if not deadlines else max(0.0, min(deadlines) - time.monotonic())
            for event in pool.events(wait):
                if isinstance(event, Ready):
                    labels[event.worker] = event.label
                    idle.append(event.worker)
                elif isinstance(event, Progress):
                    if observer is not None and event.worker in running:
                        observer.frames_solved(labels[event.worker], event.frames)
                elif isinstance(event, Done):
                    run = running.pop(event.worker, None)
                    if run is None:
                        continue
                    idle.append(event.worker)
                    _finish(event.record, labels[event.worker], on_record, observer)
                elif isinstance(event, Died):
                    if event.worker in idle:
                        idle.remove(event.worker)
                    run = running.pop(event.worker, None)
                    if run is not None:
                        record = run.task.record(
                            FAILED,
                            error=f"the worker died while solving the clip: {event.reason}",
                            error_kind="worker_died",
                            timings_s={"total": time.monotonic() - run.started},
                            worker=labels.get(event.worker, ""),
                        )
                        _finish(record, labels.get(event.worker, ""), on_record, observer)
            now = time.monotonic()
            for worker, run in list(running.items()):
                if run.deadline is not None and now >= run.deadline:
                    del running[worker]
                    pool.kill(worker, replace=len(pending) > len(idle))
                    record = run.task.record(
                        FAILED,
                        error=f"timed out: still solving after {timeout_s:g} s (--timeout-s); its worker was killed",
                        error_kind="timeout",
                        timings_s={"total": now - run.started},
                        worker=labels.get(worker, ""),
                    )
                    _finish(record, labels.get(worker, ""), on_record, observer)
    finally:
        pool.close()


def _finish(
    record: ClipRecord, worker: str, on_record: Callable[[ClipRecord], None], observer: TaskObserver | None
) -> None:
    if record.status == FAILED:
        log.warning("failed: %s (%s) on %s: %s", record.input, record.robot, worker, record.error)
    on_record(record)
    if observer is not None:
        observer.task_finished(worker, record)
