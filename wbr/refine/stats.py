"""Where a refinement's time goes: counters the refinement fills while it runs, by phase.

``refine(..., on_stats=...)`` opens a ``counting`` scope; while it is open the window loop, the
SQP and the OSQP calls of the refinement add to it (``note_window``, ``note_linearisation``, ...),
and ``refine`` hands the frozen ``RefineStats`` to ``on_stats`` when it ends. Outside such a scope
every ``note_*`` call does nothing. The counters only count: which rows enter a QP, which step is
accepted, every number the refinement computes is the same with or without them.

The scope lives in a ``ContextVar`` rather than in an argument threaded through every window
solver (``WindowSolver`` stays a plain function of the problem), so that nested refinements or
threads each count their own.
"""

from __future__ import annotations

import contextlib
import time
from collections.abc import Iterator
from contextvars import ContextVar
from dataclasses import asdict, dataclass, field, fields
from types import SimpleNamespace

#: The refinement's phases, in order: set-up (targets, per-frame kinematics, the clip's rows),
#: the windows of the first pass, the repair pass (checks and local re-solves), the fallbacks to
#: the per-frame solution (seams and velocity fallbacks), and the result (final kinematics).
PHASES = ("setup", "windows", "repair", "fallback", "finish")


@dataclass(frozen=True)
class PhaseStats:
    """What one phase of a refinement did.

    Attributes:
        seconds: wall time of the phase (s).
        window_solves: calls of the window solver (re-seamed retries and relaxation attempts included).
        iterations: iterations of those solves (SQP iterations; IPOPT's for ``nlp``).
        linearisations: fresh SQP linearisations (a QP built from new Jacobians).
        chord_steps: chord QPs solved on an earlier linearisation's factorisation.
        osqp_setups: OSQP set-ups (one per lazy-row round of a fresh QP).
        osqp_solves: OSQP solves (set-ups' and chord steps').
        osqp_s: seconds inside OSQP's set-up and solve.
    """

    seconds: float = 0.0
    window_solves: int = 0
    iterations: int = 0
    linearisations: int = 0
    chord_steps: int = 0
    osqp_setups: int = 0
    osqp_solves: int = 0
    osqp_s: float = 0.0


@dataclass(frozen=True)
class RefineStats:
    """Where the time of one ``refine`` call went.

    Attributes:
        method: the refinement method ("sqp", "nlp").
        frames: frames refined.
        seconds: wall time of the whole call (s); the phases' seconds add up to it (to the
            timer's resolution).
        windows: windows of the first pass.
        repair_passes: local re-solve passes of the repair (0: the first pass was clean).
        repaired_frames: frames the repair passes were run for, summed over the passes.
        fallback_frames: frames replaced by (or blended with) the per-frame solution.
        relaxed_windows: windows of any pass that needed a relaxation (or kept their start).
        setup, windows_phase, repair, fallback, finish: each phase (``PHASES``).
    """

    method: str
    frames: int
    seconds: float
    windows: int
    repair_passes: int
    repaired_frames: int
    fallback_frames: int
    relaxed_windows: int
    setup: PhaseStats
    windows_phase: PhaseStats
    repair: PhaseStats
    fallback: PhaseStats
    finish: PhaseStats

    def phases(self) -> dict[str, PhaseStats]:
        """The phases by name (``PHASES`` order)."""
        return {"setup": self.setup, "windows": self.windows_phase, "repair": self.repair,
                "fallback": self.fallback, "finish": self.finish}

    def total(self) -> PhaseStats:
        """Every phase's counts and seconds summed."""
        parts = list(self.phases().values())
        return PhaseStats(**{f.name: sum(getattr(p, f.name) for p in parts) for f in fields(PhaseStats)})


def _open_phase() -> SimpleNamespace:
    """Mutable counts of one phase, ``PhaseStats``'s fields at zero (``_frozen`` makes the record)."""
    return SimpleNamespace(**asdict(PhaseStats()))


def _frozen(phase: SimpleNamespace) -> PhaseStats:
    return PhaseStats(**vars(phase))


@dataclass
class Counters:
    """The counts of one open ``counting`` scope (mutable; ``frozen`` makes the record)."""

    method: str
    frames: int
    phase: str = PHASES[0]
    t0: float = field(default_factory=time.perf_counter)
    phase_t0: float = -1.0
    by_phase: dict[str, SimpleNamespace] = field(default_factory=lambda: {p: _open_phase() for p in PHASES})
    windows: int = 0
    repair_passes: int = 0
    repaired_frames: int = 0
    fallback_frames: int = 0
    relaxed_windows: int = 0

    def __post_init__(self) -> None:
        if self.phase_t0 < 0:
            self.phase_t0 = self.t0

    @property
    def current(self) -> SimpleNamespace:
        return self.by_phase[self.phase]

    def enter(self, phase: str) -> None:
        """End the current phase (its time) and start ``phase`` (one of ``PHASES``)."""
        if phase not in self.by_phase:
            raise ValueError(f"unknown refinement phase {phase!r}; expected one of {PHASES}")
        now = time.perf_counter()
        self.current.seconds += now - self.phase_t0
        self.phase, self.phase_t0 = phase, now

    def frozen(self) -> RefineStats:
        """The record, the current phase ended now."""
        self.enter(self.phase)
        p = {name: _frozen(ph) for name, ph in self.by_phase.items()}
        return RefineStats(
            method=self.method, frames=self.frames, seconds=self.phase_t0 - self.t0, windows=self.windows,
            repair_passes=self.repair_passes, repaired_frames=self.repaired_frames,
            fallback_frames=self.fallback_frames, relaxed_windows=self.relaxed_windows,
            setup=p["setup"], windows_phase=p["windows"], repair=p["repair"], fallback=p["fallback"],
            finish=p["finish"],
        )


_ACTIVE: ContextVar[Counters | None] = ContextVar("wbr_refine_counters", default=None)


@contextlib.contextmanager
def counting(method: str, frames: int) -> Iterator[Counters]:
    """Open a scope the refinement's ``note_*`` calls count into (see the module docstring)."""
    counters = Counters(method, frames)
    token = _ACTIVE.set(counters)
    try:
        yield counters
    finally:
        _ACTIVE.reset(token)


def active() -> Counters | None:
    """The open scope, or None (nothing is counted)."""
    return _ACTIVE.get()


def enter_phase(phase: str) -> None:
    """Start ``phase`` (``PHASES``) in the open scope, if any."""
    c = _ACTIVE.get()
    if c is not None:
        c.enter(phase)


def note_window(iterations: int) -> None:
    """One window-solver call of ``iterations`` iterations."""
    c = _ACTIVE.get()
    if c is not None:
        c.current.window_solves += 1
        c.current.iterations += int(iterations)


def note_relaxed_window() -> None:
    """A window that needed a relaxation (or kept its starting iterate)."""
    c = _ACTIVE.get()
    if c is not None:
        c.relaxed_windows += 1


def note_windows(count: int) -> None:
    """The first pass's ``count`` windows."""
    c = _ACTIVE.get()
    if c is not None:
        c.windows += int(count)


def note_linearisation() -> None:
    """A fresh SQP linearisation (QP built from new Jacobians)."""
    c = _ACTIVE.get()
    if c is not None:
        c.current.linearisations += 1


def note_chord() -> None:
    """A chord step solved on an earlier factorisation."""
    c = _ACTIVE.get()
    if c is not None:
        c.current.chord_steps += 1


def note_osqp(seconds: float, setups: int, solves: int = 1) -> None:
    """``setups`` OSQP set-ups and ``solves`` solves that took ``seconds``."""
    c = _ACTIVE.get()
    if c is not None:
        c.current.osqp_setups += setups
        c.current.osqp_solves += solves
        c.current.osqp_s += seconds


def note_repair_pass(frames: int) -> None:
    """A repair re-solve pass for ``frames`` frames."""
    c = _ACTIVE.get()
    if c is not None:
        c.repair_passes += 1
        c.repaired_frames += int(frames)


def note_fallback(frames: int) -> None:
    """``frames`` frames replaced by or blended with the per-frame solution."""
    c = _ACTIVE.get()
    if c is not None:
        c.fallback_frames += int(frames)
