"""The machine a benchmark ran on: CPU model, cores, Python, wbr's version and commit, threads."""

from __future__ import annotations

import os
import platform
import subprocess
from dataclasses import dataclass
from pathlib import Path

from wbr import __version__
from wbr.bench.threads import ThreadPool

#: The repository root (a git checkout when wbr runs from its source tree).
_ROOT = Path(__file__).resolve().parents[2]


@dataclass(frozen=True)
class Machine:
    """Where the numbers were measured.

    Attributes:
        cpu: CPU model name (``/proc/cpuinfo``; else ``platform.processor()``).
        cores: logical CPUs the OS reports.
        python: Python version.
        wbr_version: ``wbr.__version__``.
        commit: the source tree's git commit (12 hex digits, "+dirty" when files differ from it);
            "" when wbr does not run from a git checkout.
        thread_pools: the BLAS / OpenMP pools found loaded and pinned (``wbr.bench.threads``).
    """

    cpu: str
    cores: int
    python: str
    wbr_version: str
    commit: str
    thread_pools: tuple[ThreadPool, ...]

    def line(self) -> str:
        """One line for the top of a report."""
        pools = ", ".join(f"{p.library.split('-')[0]} {p.before}->{p.threads}" for p in self.thread_pools) or "none loaded"
        commit = f" ({self.commit})" if self.commit else ""
        return (f"machine: {self.cpu}, {self.cores} cores, python {self.python}, wbr {self.wbr_version}{commit}; "
                f"one thread per BLAS/OpenMP pool ({pools})")


def cpu_model() -> str:
    """The CPU's model name from ``/proc/cpuinfo`` (Linux), else what ``platform`` knows."""
    try:
        with open("/proc/cpuinfo", encoding="utf-8") as fh:
            for line in fh:
                if line.lower().startswith("model name"):
                    return line.split(":", 1)[1].strip()
    except OSError:
        pass
    return platform.processor() or platform.machine()


def git_commit(root: Path = _ROOT) -> str:
    """``root``'s git commit (12 digits, "+dirty" if its tracked files changed); "" if none."""
    if not (root / ".git").exists():
        return ""
    try:
        head = subprocess.run(["git", "-C", str(root), "rev-parse", "--short=12", "HEAD"], capture_output=True,
                              text=True, timeout=10, check=True).stdout.strip()
        dirty = subprocess.run(["git", "-C", str(root), "status", "--porcelain", "--untracked-files=no"],
                               capture_output=True, text=True, timeout=10, check=True).stdout.strip()
    except (OSError, subprocess.SubprocessError):
        return ""
    return head + ("+dirty" if dirty else "")


def this_machine(thread_pools: tuple[ThreadPool, ...]) -> Machine:
    """The machine this process runs on."""
    return Machine(cpu_model(), os.cpu_count() or 1, platform.python_version(), __version__, git_commit(),
                   thread_pools)
