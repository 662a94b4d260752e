"""The main job as one function: canonical clip -> contacts -> prior -> per-frame QP -> refinement."""

from __future__ import annotations

import dataclasses
import functools
import logging
import time
from collections.abc import Callable

from wbr.config import to_toml
from wbr.contacts import ContactConfig, detect_contacts
from wbr.io.load import to_canonical
from wbr.priors.registry import DEFAULT_PRIOR, get_prior
from wbr.priors.swing import plant_feet
from wbr.refine import refine as refine_trajectory
from wbr.refine.config import DEFAULT_METHOD as DEFAULT_REFINE
from wbr.refine.config import METHODS as REFINE_METHODS
from wbr.refine.config import BalanceConfig, CostConfig, RefineConfig
from wbr.robot.model import RobotModel, load_robot
from wbr.skeleton import CANONICAL_JOINTS
from wbr.solve.config import DEFAULT_BALANCE, SolverConfig
from wbr.solve.frame_solver import FrameSolver
from wbr.solve.rate import decimate_clip, decimation, upsample_trajectory
from wbr.types import Contacts, HumanClip, RobotTrajectory, Targets

log = logging.getLogger(__name__)

#: With ``balance="zmp"``, the refinement keeps each frame's CoM within this distance (m, per axis)
#: of the per-frame solution's, which follows the ZMP plan (``RefineConfig.com_box_m``).
ZMP_REFINE_BOX_M = 5e-5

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
) -> tuple[HumanClip, Contacts, Targets]:
    """The stages before the solver: canonical clip, detected contacts, planted prior targets."""
    human = canonical(clip)
    contacts = detect_contacts(human, contact_config)
    targets = plant_feet(get_prior(prior, model_path)(human, robot, contacts), contacts, robot)
    return human, contacts, targets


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
    _, contacts, targets = prepare(work, model, prior, model_path, CENTROIDAL_CONTACTS if centroidal else None)
    stage_done("prior")
    traj = solver.solve(targets, contacts, progress=step)
    if centroidal:
        # Imported here, not at start-up: nothing before the first frame needs it.
        from wbr.centroidal import DEFAULT_CENTROIDAL, plan_trajectory

        # Plan again on the support the solution has (a foot landing a frame late carries
        # nothing on that frame) and solve again on that plan.
        plan = plan_trajectory(model, traj, DEFAULT_CENTROIDAL)
        if plan is not None:
            traj = solver.solve(targets, contacts, com_plan=plan)
    stage_done("solve")
    if refine != "none":
        refine_cfg = CENTROIDAL_REFINE if centroidal else ZMP_REFINE if cfg.balance == "zmp" else None
        traj = refine_trajectory(traj, model, targets, contacts, method=refine, config=refine_cfg)
    traj = upsample_trajectory(traj, model, k, clip.num_frames)
    stage_done("refine")
    if centroidal:
        # The planned per-frame pass can fail where static balance does not (a sideways walk on
        # G1 whose CoM box drags the robot through the floor): a result that misses a hard target
        # is solved again with static balance, and the better of the two kept.
        from wbr.metrics.targets import hard_target_misses, hard_target_values

        misses = hard_target_misses(hard_target_values(traj, model))
        if misses:
            static_cfg = dataclasses.replace(cfg, balance="static")
            other = solve_clip(clip, model, prior, refine=refine, model_path=model_path, config=static_cfg,
                               max_rate_hz=max_rate_hz)
            other_misses = hard_target_misses(hard_target_values(other, model))
            log.warning("the centroidal balance misses %s; static balance %s: keeping %s", ", ".join(misses),
                        "misses " + ", ".join(other_misses) if other_misses else "meets every hard target",
                        "static" if len(other_misses) < len(misses) else "centroidal")
            if len(other_misses) < len(misses):
                return dataclasses.replace(other, wall_time_s=time.perf_counter() - t0)
    # The options it was solved with travel with the result (saved in the npz, read back by --config).
    return dataclasses.replace(traj, wall_time_s=time.perf_counter() - t0, config_toml=to_toml(solver.config))
