"""One core for a benchmark: one BLAS / OpenMP thread, whenever those libraries were loaded.

``OPENBLAS_NUM_THREADS`` and its siblings are read when the library loads: in a process where
numpy is already imported (the ``wbr`` command line imports it before any command runs), setting
them changes nothing for numpy's and scipy's OpenBLAS. So ``one_thread`` sets the variables (for
libraries loaded later and child processes) and also calls the thread setter of every OpenBLAS
and OpenMP runtime already mapped into the process, then reads the count back; it puts both back
when its block ends. (A runtime loaded inside the block reads the variables: one thread too.)
"""

from __future__ import annotations

import contextlib
import ctypes
import logging
import os
import re
from collections.abc import Iterator
from dataclasses import dataclass

from wbr.batch.task import THREAD_ENV

log = logging.getLogger(__name__)

#: (setter, getter) symbol names of the OpenBLAS builds numpy and scipy ship (64-bit integer
#: interface with a suffix, plain) and of a system OpenBLAS.
_OPENBLAS_SYMBOLS = (
    ("scipy_openblas_set_num_threads64_", "scipy_openblas_get_num_threads64_"),
    ("scipy_openblas_set_num_threads", "scipy_openblas_get_num_threads"),
    ("openblas_set_num_threads64_", "openblas_get_num_threads64_"),
    ("openblas_set_num_threads", "openblas_get_num_threads"),
)
_OMP_SYMBOLS = (("omp_set_num_threads", "omp_get_max_threads"),)
_RUNTIME = re.compile(r"(openblas|libgomp|libiomp|libomp)[^/]*\.so", re.IGNORECASE)


@dataclass(frozen=True)
class ThreadPool:
    """A thread pool found loaded in the process.

    Attributes:
        library: the shared library's file name.
        before: its thread count when found (-1: no getter found).
        threads: its thread count after pinning (-1: no getter found).
    """

    library: str
    before: int
    threads: int


def _loaded_runtimes() -> list[str]:
    """Paths of the OpenBLAS / OpenMP shared libraries mapped into this process (Linux)."""
    try:
        with open("/proc/self/maps", encoding="utf-8") as fh:
            paths = {line.split()[-1] for line in fh if "/" in line}
    except OSError:  # not Linux: the variables are all there is
        return []
    return sorted(p for p in paths if _RUNTIME.search(os.path.basename(p)))


def _pin(path: str, count: int | None) -> ThreadPool | None:
    """Set the thread count of the runtime at ``path`` to ``count`` (None: leave it) and read it back."""
    try:
        lib = ctypes.CDLL(path)
    except OSError as exc:
        log.debug("%s: not loadable (%s)", path, exc)
        return None
    symbols = _OMP_SYMBOLS if "omp" in os.path.basename(path).lower() else _OPENBLAS_SYMBOLS
    for setter, getter in symbols:
        set_fn = getattr(lib, setter, None)
        if set_fn is None:
            continue
        set_fn.argtypes, set_fn.restype = [ctypes.c_int], None
        get_fn = getattr(lib, getter, None)
        if get_fn is not None:
            get_fn.argtypes, get_fn.restype = [], ctypes.c_int
        before = int(get_fn()) if get_fn is not None else -1
        if count is not None:
            set_fn(count)
        after = int(get_fn()) if get_fn is not None else -1
        return ThreadPool(os.path.basename(path), before, after)
    return None


@contextlib.contextmanager
def one_thread() -> Iterator[tuple[ThreadPool, ...]]:
    """Pin this process to one BLAS / OpenMP thread while the block runs; yields the pools
    found and their counts (before, after).

    Sets ``wbr.batch.task.THREAD_ENV`` in ``os.environ`` (overriding what was there) and calls
    the thread setter of each loaded runtime (see the module docstring); on exit the variables
    and the counts that could be read are put back.
    """
    saved_env = {k: os.environ.get(k) for k in THREAD_ENV}
    os.environ.update(THREAD_ENV)
    paths = _loaded_runtimes()
    pinned = [(path, pool) for path in paths if (pool := _pin(path, 1)) is not None]
    try:
        yield tuple(pool for _, pool in pinned)
    finally:
        for path, pool in pinned:
            if pool.before > 0:
                _pin(path, pool.before)
        for key, value in saved_env.items():
            if value is None:
                os.environ.pop(key, None)
            else:
                os.environ[key] = value
