"""``wbr view``: write a self-contained HTML viewer of a trajectory (and the human clip beside it)."""

from __future__ import annotations

import click


@click.command("view")
@click.argument("trajectory", type=click.Path(exists=True, dir_okay=False))
@click.option("--clip", "clip_path", default=None, type=click.Path(exists=True, dir_okay=False),
              help="Human clip (npz/BVH) to draw beside the robot, scaled to its leg length.")
@click.option("-r", "--robot", default=None, help="Robot (default: the one named in the trajectory file).")
@click.option("-o", "--out", default="view.html", show_default=True, help="Output HTML file.")
@click.option("--max-triangles", default=60000, show_default=True,
              help="Mesh triangle budget after decimation.")
@click.option("--renderer", type=click.Choice(["auto", "canvas2d"]), default="auto", show_default=True,
              help="auto: WebGL (2-D canvas when WebGL is missing); canvas2d: always the 2-D renderer.")
def view_cmd(
    trajectory: str, clip_path: str | None, robot: str | None, out: str, max_triangles: int, renderer: str
) -> None:
    """Write OUT, an HTML page that plays TRAJECTORY with the robot's meshes (works offline, file://)."""
    from pathlib import Path

    from wbr.io.trajectory import load_trajectory_npz
    from wbr.robot.model import load_robot
    from wbr.viz import write_viewer

    traj = load_trajectory_npz(trajectory)
    name = robot or traj.robot
    if not name:
        raise click.UsageError(f"{trajectory} names no robot: give --robot")
    clip = None
    if clip_path:
        from wbr.io.load import load_clip

        clip = load_clip(clip_path)
    path = write_viewer(out, traj, load_robot(name), clip, max_triangles=max_triangles, renderer=renderer)
    click.echo(f"wrote {path} ({Path(path).stat().st_size / 1e6:.1f} MB); open it in a browser")


COMMANDS = [view_cmd]
