"""``wbr solve``: retarget a human clip (npz or BVH) to a robot and write the trajectory."""

from __future__ import annotations

import time
from pathlib import Path

import click

from wbr.cli.common import clip_options, load_clip_from_options, progress_bar


@click.command("solve")
@click.argument("clip", type=click.Path(dir_okay=False, path_type=Path))
@click.option("--robot", "-r", default="talos", show_default=True, help="Robot name (see `wbr robots`) or a problem TOML.")
@click.option(
    "--prior",
    type=click.Choice(["ik-only", "rotation-copy", "learned"]),
    default="rotation-copy",
    show_default=True,
    help="How human motion becomes keypoint targets.",
)
@click.option("--model", "model_path", default=None, help="Learned-prior checkpoint directory (with --prior learned).")
@click.option(
    "--balance",
    type=click.Choice(["static", "zmp", "off"]),
    default="static",
    show_default=True,
    help="static: the CoM over the support polygon while a foot is down (hard; walks lurch at the "
    "foot switch). zmp: the CoM follows a whole-clip plan whose zero-moment point stays over the "
    "planned support and that flies ballistically (smooth walks, runs and jumps). off: no balance.",
)
@click.option(
    "--refine",
    type=click.Choice(["none", "sqp", "nlp"]),
    default="sqp",
    show_default=True,
    help="Whole-clip refinement after the per-frame QP: sqp smooths the motion under the same hard "
    "limits plus acceleration limits (jerk 0.02-0.5x per-frame); none is the per-frame solution, "
    "fastest; nlp is exact and slow (casadi/IPOPT).",
)
@click.option(
    "--max-rate",
    "max_rate",
    type=click.FloatRange(min=0.0),
    default=0.0,
    show_default=True,
    help="Preview: solve at most this many frames per second and interpolate to the clip's rate "
    "(about 4x faster on 120 fps mocap). The interpolated frames keep the joint limits, not the "
    "other constraints (feet slip, bodies dip into the ground). 0: every frame (feasible).",
)
@click.option(
    "--config",
    "config_path",
    type=click.Path(exists=True, dir_okay=False, path_type=Path),
    default=None,
    help="Per-frame solver configuration (TOML, wbr.solve.config.SolverConfig; missing keys keep their defaults; "
    "an explicit --balance overrides its balance). The configuration used is recorded in the output npz.",
)
@click.option("-o", "--output", type=click.Path(dir_okay=False, path_type=Path), default=None, help="Output file (default: <clip>_<robot>.npz next to the clip).")
@click.option("--format", "fmt", type=click.Choice(["npz", "csv"]), default="npz", show_default=True, help="Output format.")
@click.option("--quiet", "-q", is_flag=True, help="No progress bar and no summary.")
@clip_options
def solve_cmd(
    clip: Path,
    robot: str,
    prior: str,
    model_path: str | None,
    balance: str,
    refine: str,
    max_rate: float,
    config_path: Path | None,
    output: Path | None,
    fmt: str,
    quiet: bool,
    **clip_kw: object,
) -> None:
    """Retarget CLIP (a human clip .npz or a .bvh file) to ROBOT and write the trajectory."""
    import dataclasses

    from wbr.config import ConfigError, from_toml, to_toml
    from wbr.io.trajectory import save_trajectory_csv, save_trajectory_npz
    from wbr.metrics_summary import summarize
    from wbr.pipeline import solve_clip
    from wbr.robot.model import load_robot
    from wbr.solve.config import SolverConfig

    cfg = SolverConfig(balance=balance)
    if config_path is not None:
        try:
            cfg = from_toml(SolverConfig, config_path.read_text(), str(config_path))
        except ConfigError as e:
            raise click.BadParameter(str(e), param_hint="--config") from e
        if click.get_current_context().get_parameter_source("balance") != click.core.ParameterSource.DEFAULT:
            cfg = dataclasses.replace(cfg, balance=balance)
    human = load_clip_from_options(clip, clip_kw)
    model = load_robot(robot)
    out = output or clip.with_name(f"{clip.stem}_{model.name}.{fmt}")
    t0 = time.perf_counter()
    with progress_bar(human.num_frames, f"solve {clip.name} → {model.name}", disable=quiet or human.duration_s < 3.0) as bar:
        traj = solve_clip(human, robot, prior, refine=refine, model_path=model_path, progress=bar.update, config=cfg, max_rate_hz=max_rate)
    traj = dataclasses.replace(traj, config_toml=to_toml(cfg))
    (save_trajectory_csv if fmt == "csv" else save_trajectory_npz)(traj, out)
    if not quiet:
        click.echo(summarize(traj, model, time.perf_counter() - t0, out))


COMMANDS = [solve_cmd]
