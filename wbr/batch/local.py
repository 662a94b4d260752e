"""The local executor: a pool of ``wbr.batch.worker`` processes on this machine.

Each worker is a plain subprocess with two pipes, not a ``concurrent.futures`` pool: one that
dies (a segfault, the out-of-memory killer) or is killed past its timeout breaks nothing else;
its clip is recorded and a fresh worker takes its place. Workers run with one solver thread
(``THREAD_ENV``) and die with the batch process.
"""

from __future__ import annotations

import json
import logging
import os
import selectors
import signal
import subprocess
import sys
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import wbr
from wbr.batch.manifest import ClipRecord
from wbr.batch.pool import (
    MAX_START_FAILURES_PER_SLOT,
    Died,
    Done,
    Event,
    Progress,
    Ready,
    WorkerStartError,
)
from wbr.batch.task import THREAD_ENV, ClipTask

log = logging.getLogger(__name__)


@dataclass
class _Worker:
    """A worker process and the parent's ends of its pipes."""

    id: int
    proc: subprocess.Popen[bytes]
    to_worker: int
    from_worker: int
    buffer: bytearray = field(default_factory=bytearray)
    ready: bool = False
    busy: bool = False
    init_error: str | None = None


def _worker_env() -> dict[str, str]:
    """The batch's environment, one solver thread, and this copy of wbr first on the path."""
    env = dict(os.environ)
    env.update(THREAD_ENV)
    package_root = str(Path(wbr.__file__).resolve().parents[1])
    env["PYTHONPATH"] = os.pathsep.join(p for p in (package_root, env.get("PYTHONPATH", "")) if p)
    return env


def describe_exit(returncode: int | None) -> str:
    """How a worker process ended, in words."""
    if returncode is None:
        return "still running"
    if returncode < 0:
        try:
            name = signal.Signals(-returncode).name
        except ValueError:
            name = f"signal {-returncode}"
        hint = " (out of memory? the kernel's OOM killer sends SIGKILL)" if -returncode == signal.SIGKILL else ""
        return f"killed by {name}{hint}"
    return f"exited with status {returncode}"


class LocalPool:
    """``size`` worker processes (see ``wbr.batch.pool.WorkerPool``).

    Args:
        size: number of workers.
        robots: robots each worker loads before its first task.
        options: ``SolveOptions.as_dict()`` (the solver each worker builds depends on them).
        memory_limit_mb: cap of each worker's private memory (MiB, ``limit_memory``); None: no cap.
    """

    def __init__(
        self, size: int, robots: list[str], options: dict[str, Any], memory_limit_mb: int | None = None
    ) -> None:
        if size < 1:
            raise ValueError(f"a pool needs at least 1 worker, found {size}")
        self.size = size
        self._init = {
            "type": "init",
            "robots": robots,
            "options": options,
            "log_level": logging.getLogger().getEffectiveLevel(),
            "memory_limit_mb": memory_limit_mb,
        }
        self._workers: dict[int, _Worker] = {}
        self._selector = selectors.DefaultSelector()
        self._next_id = 0
        self._start_failures = 0
        self._env = _worker_env()

    def start(self) -> None:
        """Start ``size`` workers."""
        for _ in range(self.size):
            self._spawn()

    def _spawn(self) -> None:
        child_read, to_worker = os.pipe()
        from_worker, child_write = os.pipe()
        try:
            proc = subprocess.Popen(
                [sys.executable, "-m", "wbr.batch.worker", str(child_read), str(child_write)],
                pass_fds=(child_read, child_write),
                env=self._env,
                stdin=subprocess.DEVNULL,
                stdout=sys.__stderr__.fileno() if sys.__stderr__ is not None else None,
                close_fds=True,
            )
        finally:
            os.close(child_read)
            os.close(child_write)
        worker = _Worker(self._next_id, proc, to_worker, from_worker)
        self._next_id += 1
        self._workers[worker.id] = worker
        os.set_blocking(from_worker, False)
        self._selector.register(from_worker, selectors.EVENT_READ, worker.id)
        self._send(worker, self._init)

    def _send(self, worker: _Worker, message: dict[str, Any]) -> None:
        data = (json.dumps(message) + "\n").encode("utf-8")
        try:
            view = memoryview(data)
            while view:
                view = view[os.write(worker.to_worker, view) :]
        except BrokenPipeError:
            pass  # the worker is dying; its end of file arrives through events()

    def submit(self, worker: int, task: ClipTask) -> None:
        """Send ``task`` to an idle, ready worker."""
        w = self._workers[worker]
        w.busy = True
        self._send(w, {"type": "task", "task": json.loads(task.to_json())})

    def events(self, timeout_s: float | None) -> list[Event]:
        """What the workers reported within ``timeout_s`` seconds; dead workers are replaced."""
        out: list[Event] = []
        for key, _ in self._selector.select(timeout_s):
            worker = self._workers.get(int(key.data))
            if worker is None:
                continue
            try:
                chunk = os.read(worker.from_worker, 1 << 16)
            except BlockingIOError:
                continue
            except OSError:
                chunk = b""
            if chunk:
                worker.buffer += chunk
                out.extend(self._messages(worker))
            else:
                out.extend(self._messages(worker))
                if worker.id in self._workers:
                    out.append(self._reap(worker))
        return out

    def _messages(self, worker: _Worker) -> list[Event]:
        """Whole lines of the worker's buffer as events."""
        out: list[Event] = []
        while True:
            end = worker.buffer.find(b"\n")
            if end < 0:
                return out
            line = bytes(worker.buffer[:end])
            del worker.buffer[: end + 1]
            message = json.loads(line)
            kind = message["type"]
            if kind == "ready":
                worker.ready = True
                self._start_failures = 0
                out.append(Ready(worker.id, message["label"]))
            elif kind == "progress":
                out.append(Progress(worker.id, int(message["frames"])))
            elif kind == "result":
                worker.busy = False
                out.append(Done(worker.id, ClipRecord.from_dict(message["record"])))
                if message.get("retiring"):
                    # The worker exits after this result: replace it now, before the scheduler
                    # could hand the idle-looking worker another clip.
                    out.append(self._reap(worker, "retired after running out of memory"))
                    return out
            elif kind == "log":
                logging.getLogger(message["name"]).log(
                    int(message["level"]), "[worker %d] %s", worker.proc.pid, message["message"]
                )
            elif kind == "init_failed":
                worker.init_error = message["error"]

    def _reap(self, worker: _Worker, why: str | None = None) -> Died:
        """Close a worker that ended (or says it will), start its replacement, and say how it ended."""
        returncode = self._discard(worker)
        reason = f"worker pid {worker.proc.pid} {why or describe_exit(returncode)}"
        if not worker.ready:
            self._start_failures += 1
            detail = worker.init_error or reason
            if worker.init_error is not None or self._start_failures >= MAX_START_FAILURES_PER_SLOT * self.size:
                raise WorkerStartError(f"a batch worker could not start: {detail}")
            log.warning("a batch worker died while starting (%s); starting another", detail)
        self._spawn()
        return Died(worker.id, reason)

    def _discard(self, worker: _Worker) -> int | None:
        self._selector.unregister(worker.from_worker)
        for fd in (worker.to_worker, worker.from_worker):
            os.close(fd)
        del self._workers[worker.id]
        try:
            return worker.proc.wait(timeout=10)
        except subprocess.TimeoutExpired:
            worker.proc.kill()
            return worker.proc.wait()

    def kill(self, worker: int, replace: bool = True) -> None:
        """SIGKILL a worker now (its clip ran past the timeout) and start its replacement if asked."""
        w = self._workers.get(worker)
        if w is None:
            return
        w.proc.kill()
        self._discard(w)
        if replace:
            self._spawn()

    def pid(self, worker: int) -> int | None:
        """The process id of a live worker (None once it is gone)."""
        w = self._workers.get(worker)
        return None if w is None else w.proc.pid

    def close(self) -> None:
        """Close every worker's pipe (an idle one exits); kill those starting, busy or lingering.

        A worker is busy only when the batch stops early (an interrupt or an error).
        """
        for w in list(self._workers.values()):
            os.close(w.to_worker)
            w.to_worker = -1
            if not w.ready or w.busy:
                w.proc.kill()
        for w in list(self._workers.values()):
            try:
                w.proc.wait(timeout=5)
            except subprocess.TimeoutExpired:
                w.proc.kill()
                w.proc.wait()
            self._selector.unregister(w.from_worker)
            os.close(w.from_worker)
        self._workers.clear()
        self._selector.close()
