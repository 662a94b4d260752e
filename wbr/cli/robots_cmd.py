"""``wbr robots``: the robots with a problem file, their DoF, height and limits source."""

from __future__ import annotations

import click


@click.command("robots")
def robots_cmd() -> None:
    """List the robots wbr can retarget to."""
    from wbr.robot.model import load_robot
    from wbr.robot.problem import list_problems

    click.echo(f"{'robot':<10} {'dof':>4} {'height_m':>9}  limits source / description")
    for name in list_problems():
        m = load_robot(name)
        click.echo(
            f"{name:<10} {len(m.joint_names):>4} {m.height_m():>9.2f}  URDF {m.problem.urdf} "
            f"(position + velocity); acceleration {m.problem.acceleration_limit_rad_s2:g} rad/s² from {m.problem.path.name}"
        )
        click.echo(f"{'':<10} {'':>4} {'':>9}  {m.problem.description}")


COMMANDS = [robots_cmd]
