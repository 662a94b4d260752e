"""A local worker process: ``python -m wbr.batch.worker READ_FD WRITE_FD``.

It speaks JSON lines with the batch process over two pipes (never pickle): it reads an
``init`` message (robots, options, log level, memory limit), prepares the robots, answers
``ready``, then for each ``task`` message sends ``progress`` messages and one ``result``.
Its log records travel over the pipe too, so the batch process prints them in one place.
It exits when the batch process closes the pipe or dies (it never outlives it).
"""

from __future__ import annotations

import json
import logging
import os
import sys
import threading
import time
from collections.abc import Mapping
from typing import Any, BinaryIO

from wbr.batch.task import ClipTask, limit_memory, prepare_worker, run_task, worker_name


class _Channel:
    """The write end of the pipe to the batch process: one JSON object per line, thread-safe."""

    def __init__(self, fd: int) -> None:
        self._fh: BinaryIO = os.fdopen(fd, "wb", buffering=0)
        self._lock = threading.Lock()

    def send(self, message: Mapping[str, Any]) -> None:
        data = (json.dumps(message, allow_nan=False) + "\n").encode("utf-8")
        with self._lock:
            self._fh.write(data)


class _PipeHandler(logging.Handler):
    """Forwards log records to the batch process."""

    def __init__(self, channel: _Channel) -> None:
        super().__init__()
        self._channel = channel

    def emit(self, record: logging.LogRecord) -> None:
        try:
            self._channel.send(
                {"type": "log", "level": record.levelno, "name": record.name, "message": record.getMessage()}
            )
        except Exception:  # noqa: BLE001 - logging must never kill the worker
            self.handleError(record)


def _die_with_parent() -> None:
    """Exit as soon as the batch process is gone (``kill -9`` included), even mid-solve.

    On Linux the kernel sends SIGKILL when the parent dies (``PR_SET_PDEATHSIG``); elsewhere a
    thread polls the parent's pid.
    """
    parent = os.getppid()
    if sys.platform.startswith("linux"):
        try:
            import ctypes
            import signal

            libc = ctypes.CDLL(None, use_errno=True)
            pr_set_pdeathsig = 1
            libc.prctl(pr_set_pdeathsig, signal.SIGKILL, 0, 0, 0)
        except (OSError, AttributeError):
            pass
    if os.getppid() != parent:  # the parent died before the death signal was armed
        os._exit(1)

    def watch() -> None:
        while True:
            time.sleep(0.5)
            if os.getppid() != parent:
                os._exit(1)

    threading.Thread(target=watch, name="parent-watch", daemon=True).start()


def main(argv: list[str]) -> int:
    """Serve tasks until the pipe closes; returns the exit status."""
    _die_with_parent()
    read_fd, write_fd = int(argv[0]), int(argv[1])
    channel = _Channel(write_fd)
    reader = os.fdopen(read_fd, "rb")
    root = logging.getLogger()
    root.handlers[:] = [_PipeHandler(channel)]
    line = reader.readline()
    if not line:
        return 0
    init = json.loads(line)
    root.setLevel(int(init.get("log_level", logging.WARNING)))
    t0 = time.perf_counter()
    try:
        limit_memory(init.get("memory_limit_mb"))
        prepare_worker(init["robots"], init["options"])
    except Exception as exc:  # noqa: BLE001 - reported to the batch process, which stops
        channel.send({"type": "init_failed", "error": f"{type(exc).__name__}: {exc}"})
        return 1
    channel.send({"type": "ready", "label": worker_name(), "init_s": time.perf_counter() - t0})
    for line in reader:
        message = json.loads(line)
        task = ClipTask(**message["task"])
        record = run_task(task, progress=lambda n: channel.send({"type": "progress", "frames": int(n)}))
        # After running out of memory its heap may be fragmented or half-built: it exits, and
        # says so with the result, so that the pool starts a fresh worker in its place.
        retiring = record.error_kind == "out_of_memory"
        channel.send({"type": "result", "record": json.loads(record.to_json()), "retiring": retiring})
        if retiring:
            return 0
    return 0


if __name__ == "__main__":
    sys.exit(main(sys.argv[1:]))
