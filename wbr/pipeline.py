"""The main job as one function: canonical clip -> contacts -> prior -> per-frame QP -> refinement."""

from __future__ import annotations

import dataclasses
import functools
import logging
import time
from collections.abc import Callable
from dataclasses import dataclass

from wbr.config import to_toml
from wbr.contacts import ContactConfig, detect_contacts
from wbr.io.load import to_canonical
from wbr.priors.registry import DEFAULT_PRIOR, get_prior
from wbr.priors.swing import plant_feet
from wbr.refine import refine as refine_trajectory
from wbr.refine.config import DEFAULT_METHOD as DEFAULT_REFINE
from wbr.refine.config import METHODS as REFINE_METHODS
from wbr.refine.config import BalanceConfig, CostConfig, RefineConfig
from wbr.refine.stats import RefineStats
from wbr.robot.model import RobotModel, load_robot
from wbr.skeleton import CANONICAL_JOINTS
from wbr.solve.config import DEFAULT_BALANCE, SolverConfig
from wbr.solve.frame_solver import FrameSolver, SolveStats
from wbr.solve.rate import decimate_clip, decimation, upsample_trajectory
from wbr.types import Contacts, HumanClip, RobotTrajectory, Targets

log = logging.getLogger(__name__)

#: With ``balance="zmp"``, the refinement keeps each frame's CoM within this distance (m, per axis)
#: of the per-frame solution's, which follows the ZMP plan (``RefineConfig.com_box_m``).
ZMP_REFINE_BOX_M = 5e-5

#: The static mode's refinement (and the refinement with no balance): the defaults.
STATIC_REFINE = RefineConfig()

#: The zmp mode's refinement: the CoM on the per-frame solution's, which follows the ZMP plan.
ZMP_REFINE = RefineConfig(balance=BalanceConfig(com_box_m=ZMP_REFINE_BOX_M))

#: The centroidal mode's contacts: a landing foot is down 0.1 s before the other lifts (the
#: per-frame solver needs a frame or two to settle it; until then it carries nothing).
CENTROIDAL_CONTACTS = ContactConfig(double_support_s=0.1)

#: The centroidal mode's refinement: the CoM on the per-frame solution's (on the plan), and the
#: floating base's accelerations weighted 1000 times the joints': the pelvis pitching back and
#: forth as the legs swing is what makes most of the angular momentum rate no support can carry.
CENTROIDAL_REFINE = RefineConfig(balance=BalanceConfig(com_box_m=ZMP_REFINE_BOX_M, box_free_start=True),
                                 cost=CostConfig(base_smoothing=1000.0))


#: The steps ``solve_clip`` reports to ``on_step``, in order (each only when it runs): the prior's
#: canonical mapping, contact detection and targets (the coarse "prior" stage); the per-frame
#: pass, the centroidal plan and the pass on it ("solve"); the refinement and the interpolation
#: back to the clip's rate ("refine"); the hard-target check of a centroidal result, and the whole
#: static-balance re-solve when it misses one (its own steps follow, prefixed "fallback.").
STEPS = ("prior.canonical", "prior.contacts", "prior.targets", "solve.first", "solve.plan", "solve.second",
         "refine.refine", "refine.upsample", "check", "fallback")


@dataclass(frozen=True)
class Step:
    """One step of ``solve_clip`` as it ends (``on_step``).

    Attributes:
        name: one of ``STEPS`` ("fallback." + a step for the static re-solve's own).
        seconds: its wall time (s).
        stats: the per-frame solver's ``SolveStats`` (the "solve.first" and "solve.second"
            passes), the refinement's ``RefineStats`` ("refine.refine"), else None.
    """

    name: str
    seconds: float
    stats: SolveStats | RefineStats | None = None


@functools.lru_cache(maxsize=4)
def get_solver(robot: str, config: SolverConfig) -> FrameSolver:
    """A per-frame solver for ``robot``, built once per process and configuration."""
    return FrameSolver(load_robot(robot), config)


def canonical(clip: HumanClip) -> HumanClip:
    """The clip on the canonical skeleton (passed through when it already is)."""
    if tuple(clip.joint_names) == CANONICAL_JOINTS:
        return clip
    return to_canonical(clip)


def prepare(
    clip: HumanClip,
    robot: RobotModel,
    prior: str = DEFAULT_PRIOR,
    model_path: str | None = None,
    contact_config: ContactConfig | None = None,
    on_step: Callable[[Step], None] | None = None,
) -> tuple[HumanClip, Contacts, Targets]:
    """The stages before the solver: canonical clip, detected contacts, planted prior targets.

    ``on_step``: called as each of the three ends ("prior.canonical", "prior.contacts",
    "prior.targets"; ``Step``).
    """
    clock = _Clock(on_step)
    human = canonical(clip)
    clock.done("prior.canonical")
    contacts = detect_contacts(human, contact_config)
    clock.done("prior.contacts")
    targets = plant_feet(get_prior(prior, model_path)(human, robot, contacts), contacts, robot)
    clock.done("prior.targets")
    return human, contacts, targets


class _Clock:
    """Reports the time since the last report (or ``restart``) to ``on_step``, if any."""

    def __init__(self, on_step: Callable[[Step], None] | None) -> None:
        self.on_step = on_step
        self.t0 = time.perf_counter()

    def restart(self) -> None:
        self.t0 = time.perf_counter()

    def done(self, name: str, stats: SolveStats | RefineStats | None = None) -> None:
        now = time.perf_counter()
        if self.on_step is not None:
            self.on_step(Step(name, now - self.t0, stats))
        self.t0 = now


def _prefixed(on_step: Callable[[Step], None] | None, prefix: str) -> Callable[[Step], None] | None:
    """``on_step`` with ``prefix`` before every step's name (None stays None)."""
    if on_step is None:
        return None
    report = on_step
    return lambda st: report(dataclasses.replace(st, name=prefix + st.name))


def solve_clip(
    clip: HumanClip,
    robot: RobotModel | str,
    prior: str = DEFAULT_PRIOR,
    *,
    balance: str = DEFAULT_BALANCE,
    refine: str = DEFAULT_REFINE,
    model_path: str | None = None,
    progress: Callable[[int], None] | None = None,
    config: SolverConfig | None = None,
    max_rate_hz: float = 0.0,
    on_stage: Callable[[str, float], None] | None = None,
    on_step: Callable[[Step], None] | None = None,
) -> RobotTrajectory:
    """Retarget a human clip to a robot.

    Args:
        clip: human clip (any skeleton with a preset; mapped to canonical here).
        robot: robot name, problem TOML path, or a loaded model.
        prior: one of ``wbr.priors.registry.PRIOR_NAMES``.
        balance: one of ``wbr.solve.config.BALANCE_MODES`` (ignored when ``config`` is given).
        refine: the whole-clip refinement, one of ``wbr.refine.config.METHODS`` ("none": the
            per-frame solution).
        model_path: checkpoint directory for the learned prior (default: the shipped one).
        progress: called with the number of frames done since the last call.
        config: full solver configuration (overrides ``balance``).
        max_rate_hz: solve at most this many frames per second: a faster clip is solved on every
            k-th frame (k = ceil(fps / max_rate_hz)) and interpolated back to its own rate
            (``wbr.solve.rate``); 0 solves every frame.
        on_stage: called as each stage ends with its name and wall time in seconds: "prior"
            (canonical mapping, contacts, prior targets), "solve" (per-frame QP), "refine"
            (refinement and interpolation back to the clip's rate; 0 s when neither runs).
        on_step: called as each finer step ends (``Step``: the steps of ``STEPS``, with the
            per-frame solver's and the refinement's counts); each coarse stage's time covers its
            steps' ("check" and "fallback" come after the stages: ``wall_time_s`` covers them).

    Returns:
        The robot trajectory (``wall_time_s`` covers the prior, the solve and the refinement).
    """
    name = robot if isinstance(robot, str) else str(robot.problem.path)
    model = load_robot(name)
    cfg = config or SolverConfig(balance=balance)
    if refine not in REFINE_METHODS:
        raise ValueError(f"refine must be one of {REFINE_METHODS}, found {refine!r}")
    solver = get_solver(name, cfg)
    t0 = time.perf_counter()
    if not max_rate_hz >= 0:
        raise ValueError(f"max_rate_hz must be >= 0, found {max_rate_hz!r}")
    k = decimation(clip.fps, max_rate_hz)
    if k > 1:
        log.warning(
            "solving every %d-th frame (%.4g fps) and interpolating to %.4g fps: the interpolated frames keep "
            "the joint limits, not the contacts, ground or self-collision constraints (a preview; 0 solves every frame)",
            k,
            clip.fps / k,
            clip.fps,
        )
    work = decimate_clip(clip, k)
    # Progress counts the clip's own frames.
    step = None if progress is None else (lambda n: progress(n * k))
    stage_t0 = time.perf_counter()

    def stage_done(name: str) -> None:
        nonlocal stage_t0
        now = time.perf_counter()
        if on_stage is not None:
            on_stage(name, now - stage_t0)
        stage_t0 = now

    centroidal = cfg.balance == "centroidal"
    clock = _Clock(on_step)
    _, contacts, targets = prepare(work, model, prior, model_path, CENTROIDAL_CONTACTS if centroidal else None,
                                   on_step=on_step)
    stage_done("prior")
    clock.restart()
    traj = solver.solve(targets, contacts, progress=step)
    clock.done("solve.first", solver.last_stats)
    if centroidal:
        # Imported here, not at start-up: nothing before the first frame needs it.
        from wbr.centroidal import DEFAULT_CENTROIDAL, plan_trajectory

        # Plan again on the support the solution has (a foot landing a frame late carries
        # nothing on that frame) and solve again on that plan.
        plan = plan_trajectory(model, traj, DEFAULT_CENTROIDAL)
        clock.done("solve.plan")
        if plan is not None:
            traj = solver.solve(targets, contacts, com_plan=plan)
            clock.done("solve.second", solver.last_stats)
    stage_done("solve")
    clock.restart()
    if refine != "none":
        refine_cfg = CENTROIDAL_REFINE if centroidal else ZMP_REFINE if cfg.balance == "zmp" else STATIC_REFINE
        refined: list[RefineStats] = []
        traj = refine_trajectory(traj, model, targets, contacts, method=refine, config=refine_cfg,
                                 on_stats=None if on_step is None else refined.append)
        clock.done("refine.refine", refined[0] if refined else None)
    traj = upsample_trajectory(traj, model, k, clip.num_frames)
    clock.done("refine.upsample")
    stage_done("refine")
    if centroidal:
        # The planned per-frame pass can fail where static balance does not (a sideways walk on
        # G1 whose CoM box drags the robot through the floor): a result that misses a hard target
        # is solved again with static balance, and the better of the two kept.
        from wbr.metrics.targets import hard_target_misses, hard_target_values

        clock.restart()
        misses = hard_target_misses(hard_target_values(traj, model))
        clock.done("check")
        if misses:
            static_cfg = dataclasses.replace(cfg, balance="static")
            other = solve_clip(clip, model, prior, refine=refine, model_path=model_path, config=static_cfg,
                               max_rate_hz=max_rate_hz, on_step=_prefixed(on_step, "fallback."))
            other_misses = hard_target_misses(hard_target_values(other, model))
            clock.done("fallback")
            log.warning("the centroidal balance misses %s; static balance %s: keeping %s", ", ".join(misses),
                        "misses " + ", ".join(other_misses) if other_misses else "meets every hard target",
                        "static" if len(other_misses) < len(misses) else "centroidal")
            if len(other_misses) < len(misses):
                return dataclasses.replace(other, wall_time_s=time.perf_counter() - t0)
    # The options it was solved with travel with the result (saved in the npz, read back by --config).
    return dataclasses.replace(traj, wall_time_s=time.perf_counter() - t0, config_toml=to_toml(solver.config))
