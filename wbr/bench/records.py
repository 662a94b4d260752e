"""What a benchmark measured: frozen records of the start-up, of each run and of the per-frame comparison.

Times are wall-clock seconds on one core (``wbr.bench.threads``); a run's numbers all come from
the same repetition (its fastest, by the whole path's time).
"""

from __future__ import annotations

import math
from dataclasses import dataclass

from wbr.refine.stats import RefineStats
from wbr.solve.frame_solver import SolveStats


@dataclass(frozen=True)
class Startup:
    """The process-level start-up of one robot and solver configuration.

    Attributes:
        robot: the robot name.
        balance: the solver configuration's balance mode.
        load_robot_s: ``wbr.robot.model.load_robot`` (URDF, meshes, collision model) (s), the
            robot's first call (the same for each of its balance modes).
        solver_s: ``wbr.pipeline.get_solver`` (placo robot, collision model, the stack's set-up) (s).
        load_cold, solver_cold: the call was the first in this process (False: a cache answered,
            the time is small).
    """

    robot: str
    balance: str
    load_robot_s: float
    solver_s: float
    load_cold: bool
    solver_cold: bool

    @property
    def seconds(self) -> float:
        """Robot loading and solver construction."""
        return self.load_robot_s + self.solver_s


@dataclass(frozen=True)
class Run:
    """One clip × robot × configuration through ``wbr.pipeline.solve_clip`` (or, ``synthetic``,
    the refinement alone on ``wbr.refine.synthetic.synthetic_clip``).

    Attributes:
        clip: the clip's name.
        robot, prior, balance, refine: the configuration ("" where a synthetic row has none).
        synthetic: the synthetic refinement row (no prior, no per-frame solve).
        frames: frames of the clip solved; fps: its rate.
        steps: (name, seconds) of every ``wbr.pipeline.Step`` in order.
        stages: (name, seconds) of the coarse ``on_stage`` stages ("prior", "solve", "refine").
        path_s: the whole ``solve_clip`` call (s): every step, the hard-target check and a fallback included.
        passes: the per-frame solver's counts of each pass (``SolveStats``; the fallback's too).
        refine_stats: the refinement's counts (``RefineStats``; the fallback's refinement is the
            second entry when there is one).
        write_s: writing the trajectory (npz, atomic) (s); NaN when not measured.
        metrics_s: ``wbr.metrics.evaluate`` of it (s); NaN when not measured.
        repeats_s: ``path_s`` of every repetition.
        fell_back: the centroidal result missed a hard target and was solved again with static balance.
    """

    clip: str
    robot: str
    prior: str
    balance: str
    refine: str
    synthetic: bool
    frames: int
    fps: float
    steps: tuple[tuple[str, float], ...]
    stages: tuple[tuple[str, float], ...]
    path_s: float
    passes: tuple[SolveStats, ...]
    refine_stats: tuple[RefineStats, ...]
    write_s: float
    metrics_s: float
    repeats_s: tuple[float, ...]
    fell_back: bool

    def step_s(self, prefix: str) -> float:
        """Seconds of the steps named ``prefix`` or starting with ``prefix + "."`` (the
        fallback's own steps excluded unless ``prefix`` names them)."""
        return sum(s for n, s in self.steps if n == prefix or n.startswith(prefix + "."))

    def stage_s(self, name: str) -> float:
        """Seconds of a coarse stage (0 when it did not run)."""
        return sum(s for n, s in self.stages if n == name)

    @property
    def qp_solves(self) -> int:
        """Per-frame QP solves over every pass."""
        return sum(p.qp_solves for p in self.passes)

    @property
    def qp_s(self) -> float:
        """Seconds inside placo's solve over every pass."""
        return sum(p.qp_s for p in self.passes)

    @property
    def solve_wall_s(self) -> float:
        """Seconds of the per-frame passes (the solver's own clock)."""
        return sum(p.wall_s for p in self.passes)


def rate(frames: int, seconds: float) -> float:
    """Frames per second (NaN for no time)."""
    return frames / seconds if seconds > 0 and math.isfinite(seconds) else math.nan


@dataclass(frozen=True)
class PerFrameRow:
    """The per-frame solver alone on one clip in one configuration (``wbr bench --per-frame``).

    Attributes:
        clip, robot: what was solved.
        config: "baseline" (self-collision, ground, balance off), "static" or "zmp".
        frames: frames per solve.
        best_s: the fastest of the repetitions (s).
        stats: the solver's counts of that repetition.
    """

    clip: str
    robot: str
    config: str
    frames: int
    best_s: float
    stats: SolveStats
