"""``wbr solve``: retarget a human clip (npz or BVH) to a robot and write the trajectory."""

from __future__ import annotations

import time
from pathlib import Path

import click

from wbr.cli.common import load_clip_from_options, progress_bar, solve_options, solver_config_from_options


@click.command("solve")
@click.argument("clip", type=click.Path(dir_okay=False, path_type=Path))
@click.option("--robot", "-r", default="talos", show_default=True, help="Robot name (see `wbr robots`) or a problem TOML.")
@solve_options
@click.option(
    "-o",
    "--output",
    type=click.Path(dir_okay=False, path_type=Path),
    default=None,
    help="Output file (default: <clip>_<robot>.npz next to the clip; .csv for the CSV formats, _motion.npz for npz-motion).",
)
@click.option("--quiet", "-q", is_flag=True, help="No progress bar and no summary.")
def solve_cmd(
    clip: Path,
    robot: str,
    prior: str,
    model_path: str | None,
    balance: str,
    refine: str,
    max_rate: float,
    output: Path | None,
    fmt: str,
    output_fps: float | None,
    config_path: Path | None,
    quiet: bool,
    **clip_kw: object,
) -> None:
    """Retarget CLIP (a human clip .npz or a .bvh file) to ROBOT and write the trajectory."""
    from wbr.io.writers import default_output_name, write_trajectory
    from wbr.metrics_summary import summarize
    from wbr.pipeline import solve_clip
    from wbr.robot.model import load_robot

    cfg = solver_config_from_options(balance, config_path)
    human = load_clip_from_options(clip, clip_kw)
    model = load_robot(robot)
    out = output or clip.with_name(default_output_name(clip.stem, model.name, fmt))
    t0 = time.perf_counter()
    with progress_bar(human.num_frames, f"solve {clip.name} → {model.name}", disable=quiet or human.duration_s < 3.0) as bar:
        traj = solve_clip(human, robot, prior, refine=refine, model_path=model_path, progress=bar.update, config=cfg, max_rate_hz=max_rate)
    written = write_trajectory(traj, model, out, fmt, output_fps=output_fps)
    if not quiet:
        click.echo(summarize(written.trajectory, model, time.perf_counter() - t0, out))


COMMANDS = [solve_cmd]
