"""What the scheduler asks of a pool of workers, local processes or Ray actors alike.

A pool keeps ``size`` workers. Each worker announces itself ready once it has loaded the
robots, then runs one task at a time. A worker that dies, or that the scheduler kills, is
replaced by a new one with a new id, so a late event of the old worker is never taken for
the new one's.
"""

from __future__ import annotations

from dataclasses import dataclass
from typing import Protocol

from wbr.batch.manifest import ClipRecord
from wbr.batch.task import ClipTask
from wbr.errors import WbrError


class WorkerStartError(WbrError):
    """Workers keep dying before they are ready (a broken environment, not a bad clip)."""


@dataclass(frozen=True)
class Ready:
    """Worker ``worker`` has loaded the robots and waits for a task."""

    worker: int
    label: str


@dataclass(frozen=True)
class Progress:
    """Worker ``worker`` solved ``frames`` more frames of its current clip."""

    worker: int
    frames: int


@dataclass(frozen=True)
class Done:
    """Worker ``worker`` finished its task (ok or failed, as ``record`` says) and is idle again."""

    worker: int
    record: ClipRecord


@dataclass(frozen=True)
class Died:
    """Worker ``worker`` is gone (crashed, killed, out of memory); ``reason`` says how."""

    worker: int
    reason: str


Event = Ready | Progress | Done | Died


class WorkerPool(Protocol):
    """A set of workers running ``wbr.batch.task.run_task``."""

    size: int

    def start(self) -> None:
        """Start ``size`` workers (each sends ``Ready`` once prepared)."""

    def submit(self, worker: int, task: ClipTask) -> None:
        """Give an idle, ready worker a task."""

    def events(self, timeout_s: float | None) -> list[Event]:
        """Wait up to ``timeout_s`` seconds (None: until something happens) and return what happened."""

    def kill(self, worker: int, replace: bool = True) -> None:
        """Kill a worker now (a task past its timeout) and start its replacement if ``replace``."""

    def close(self) -> None:
        """Stop every worker."""


#: A pool gives up when this many workers in a row, per slot, die before they are ready.
MAX_START_FAILURES_PER_SLOT = 3
