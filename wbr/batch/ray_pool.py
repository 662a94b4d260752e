"""The Ray executor: one Ray actor per worker, each running ``wbr.batch.task.run_task``.

Actors rather than free tasks, for the same reasons the local pool keeps its own processes:
an actor loads the robots once (in its constructor) for all its clips, the batch knows when
a clip starts on it (so a timeout counts from then, not from when it was queued), and a
clip past its timeout is stopped by killing its actor, which a fresh one replaces. Actors
run with one solver thread (``THREAD_ENV``), like local workers, so the outputs are the same
bits. Ray is an optional dependency (``pip install 'wbr[ray]'``); on a cluster every node
needs wbr installed and the inputs and OUTDIR on a shared filesystem.
"""

from __future__ import annotations

import logging
from collections.abc import Sequence
from typing import Any

from wbr.batch.manifest import ClipRecord
from wbr.batch.pool import MAX_START_FAILURES_PER_SLOT, Died, Done, Event, Ready, WorkerStartError
from wbr.batch.task import THREAD_ENV, ClipTask, limit_memory, prepare_worker, run_task, worker_name
from wbr.errors import WbrError

log = logging.getLogger(__name__)


class RayUnavailableError(WbrError):
    """``--executor ray`` without Ray installed, or no Ray cluster at the address given."""


def import_ray() -> Any:
    """The ``ray`` module.

    Raises:
        RayUnavailableError: Ray is not installed.
    """
    try:
        import ray
    except ImportError as exc:
        raise RayUnavailableError(
            "--executor ray needs Ray: pip install 'wbr[ray]' (or pip install 'ray>=2.9')"
        ) from exc
    return ray


class _Worker:
    """The actor's class: prepared once, then one ``run`` call per clip."""

    def __init__(
        self, robots: Sequence[str], options: dict[str, Any], log_level: int, memory_limit_mb: int | None
    ) -> None:
        logging.getLogger().setLevel(log_level)
        limit_memory(memory_limit_mb)
        prepare_worker(robots, options)

    def label(self) -> str:
        return worker_name()

    def run(self, task_json: str) -> str:
        return run_task(ClipTask.from_json(task_json)).to_json()


class RayPool:
    """``size`` Ray actors (see ``wbr.batch.pool.WorkerPool``).

    Connects to Ray unless a Ray session is already up in this process (which it then leaves
    running): a local Ray with ``size`` CPUs by default, or the cluster at ``address``.

    Args:
        size: number of actors; None: one per CPU of the Ray cluster.
        robots: robots each actor loads.
        options: ``SolveOptions.as_dict()``.
        address: Ray cluster address ("auto", "ray://host:10001", ...); None: a local Ray.
        memory_limit_mb: cap of each actor's private memory (MiB, ``limit_memory``); None: no cap.
    """

    def __init__(
        self,
        size: int | None,
        robots: list[str],
        options: dict[str, Any],
        address: str | None = None,
        memory_limit_mb: int | None = None,
    ) -> None:
        self._ray = ray = import_ray()
        self._owns_session = not ray.is_initialized()
        if self._owns_session:
            kwargs: dict[str, Any] = {"include_dashboard": False, "logging_level": logging.WARNING}
            if address is None and size is not None:
                kwargs["num_cpus"] = size
            try:
                ray.init(address=address, **kwargs)
            except ConnectionError as exc:
                raise RayUnavailableError(f"no Ray cluster at --ray-address {address!r} ({exc})") from exc
        self.size = size or max(1, int(ray.cluster_resources().get("CPU", 1)))
        self._args = (robots, options, logging.getLogger().getEffectiveLevel(), memory_limit_mb)
        self._actor_class = ray.remote(
            num_cpus=1, max_restarts=0, max_task_retries=0, runtime_env={"env_vars": dict(THREAD_ENV)}
        )(_Worker)
        self._actors: dict[int, Any] = {}
        self._ready: set[int] = set()
        # object ref -> (worker id, "label" or "run")
        self._pending: dict[Any, tuple[int, str]] = {}
        self._next_id = 0
        self._start_failures = 0

    def start(self) -> None:
        """Start ``size`` actors."""
        for _ in range(self.size):
            self._spawn()

    def _spawn(self) -> None:
        actor = self._actor_class.remote(*self._args)
        worker = self._next_id
        self._next_id += 1
        self._actors[worker] = actor
        self._pending[actor.label.remote()] = (worker, "label")

    def submit(self, worker: int, task: ClipTask) -> None:
        """Run ``task`` on an idle, ready actor."""
        self._pending[self._actors[worker].run.remote(task.to_json())] = (worker, "run")

    def events(self, timeout_s: float | None) -> list[Event]:
        """What the actors finished within ``timeout_s`` seconds; dead actors are replaced."""
        ray = self._ray
        if not self._pending:
            return []
        refs = list(self._pending)
        done, rest = ray.wait(refs, num_returns=1, timeout=timeout_s)
        if done and rest:
            more, _ = ray.wait(rest, num_returns=len(rest), timeout=0)
            done += more
        out: list[Event] = []
        for ref in done:
            worker, kind = self._pending.pop(ref)
            if worker not in self._actors:  # killed; its late answer is dropped
                continue
            try:
                value = ray.get(ref)
            except ray.exceptions.RayError as exc:
                out.append(self._reap(worker, kind, exc))
                continue
            if kind == "label":
                self._ready.add(worker)
                self._start_failures = 0
                out.append(Ready(worker, f"ray {value}"))
            else:
                record = ClipRecord.from_json(value)
                out.append(Done(worker, record))
                if record.error_kind == "out_of_memory":
                    # Its heap may be fragmented or half-built: a fresh actor takes its place.
                    self.kill(worker)
                    out.append(Died(worker, "Ray worker retired after running out of memory"))
        return out

    def _reap(self, worker: int, kind: str, exc: Exception) -> Died:
        """Replace an actor whose call failed, and say how it ended."""
        ray = self._ray
        reason = str(exc).strip().splitlines()[0] if str(exc).strip() else type(exc).__name__
        if isinstance(exc, ray.exceptions.OutOfMemoryError):
            reason = f"out of memory (Ray's memory monitor killed the worker): {reason}"
        was_ready = worker in self._ready
        self._discard(worker)
        if not was_ready:
            self._start_failures += 1
            construction_failed = isinstance(exc, ray.exceptions.RayTaskError) or "__init__" in str(exc)
            if construction_failed or self._start_failures >= MAX_START_FAILURES_PER_SLOT * self.size:
                raise WorkerStartError(f"a Ray batch worker could not start: {exc}")
            log.warning("a Ray batch worker died while starting (%s); starting another", reason)
        self._spawn()
        return Died(worker, f"Ray worker {reason}")

    def _discard(self, worker: int) -> None:
        actor = self._actors.pop(worker, None)
        self._ready.discard(worker)
        for ref in [r for r, (w, _) in self._pending.items() if w == worker]:
            del self._pending[ref]
        if actor is not None:
            self._ray.kill(actor, no_restart=True)

    def kill(self, worker: int, replace: bool = True) -> None:
        """Kill an actor now (its clip ran past the timeout) and start its replacement if asked."""
        if worker in self._actors:
            self._discard(worker)
            if replace:
                self._spawn()

    def close(self) -> None:
        """Kill every actor; shut Ray down if this pool started it."""
        for worker in list(self._actors):
            self._discard(worker)
        if self._owns_session:
            self._ray.shutdown()
