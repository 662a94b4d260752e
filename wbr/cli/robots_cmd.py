"""``wbr robots``: the robots with a problem file; ``robots init`` drafts one, ``robots check`` validates one."""

from __future__ import annotations

import sys

import click

_PACKAGE_DIR = click.option(
    "--package-dir", "package_dirs", multiple=True, type=click.Path(file_okay=False),
    help="Directory that package:// mesh URIs resolve against (repeatable; before ROS_PACKAGE_PATH "
         "and example-robot-data).",
)


@click.group("robots", invoke_without_command=True)
@click.pass_context
def robots_cmd(ctx: click.Context) -> None:
    """List the robots wbr can retarget to (DoF, height, mass, source, checks)."""
    if ctx.invoked_subcommand is not None:
        return
    from wbr.robot.check import check_problem
    from wbr.robot.problem import list_problems, load_problem

    click.echo(f"{'robot':<10} {'dof':>4} {'height_m':>9} {'mass_kg':>8}  {'checks':<7} source / limits / description")
    for name in list_problems():
        rep = check_problem(name)
        problem = load_problem(name) if rep.dof else None
        status = "pass" if rep.ok else f"FAIL({len(rep.errors)})"
        if problem is None:
            click.echo(f"{name:<10} {'-':>4} {'-':>9} {'-':>8}  {status:<7} {rep.findings[0] if rep.findings else ''}")
            continue
        cap = f", capped at {problem.velocity_cap_rad_s:g} rad/s" if problem.velocity_cap_rad_s else ""
        click.echo(
            f"{name:<10} {rep.dof:>4} {rep.height_m:>9.2f} {rep.mass_kg:>8.1f}  {status:<7} URDF {problem.urdf} "
            f"(position + velocity{cap}); acceleration {problem.acceleration_limit_rad_s2:g} rad/s² from {problem.path.name}"
        )
        click.echo(f"{'':<10} {'':>4} {'':>9} {'':>8}  {'':<7} {problem.description}")


@robots_cmd.command("check")
@click.argument("problem_file")
@_PACKAGE_DIR
def check_cmd(problem_file: str, package_dirs: tuple[str, ...]) -> None:
    """Validate PROBLEM_FILE (a robot name or a TOML path) against its URDF; exit 1 on errors."""
    from wbr.robot.check import check_problem

    rep = check_problem(problem_file, package_dirs)
    for f in rep.findings:
        click.echo(str(f), err=f.level == "error")
    n_err, n_warn = len(rep.errors), len(rep.warnings)
    summary = f"{rep.path}: {'ok' if rep.ok else 'FAILED'} ({n_err} error(s), {n_warn} warning(s))"
    if rep.dof:
        summary += f"; {rep.dof} DoF"
        if rep.height_m == rep.height_m:
            summary += f", {rep.height_m:.2f} m, {rep.mass_kg:.1f} kg"
    click.echo(summary)
    if not rep.ok:
        sys.exit(1)


@robots_cmd.command("init")
@click.argument("urdf", type=click.Path(exists=True, dir_okay=False))
@click.option("--srdf", type=click.Path(exists=True, dir_okay=False), default=None, help="SRDF (group states, disabled pairs).")
@click.option("-o", "--output", required=True, type=click.Path(dir_okay=False), help="Problem file to write (.toml).")
@click.option("--force", is_flag=True, help="Overwrite an existing output file.")
@_PACKAGE_DIR
def init_cmd(urdf: str, srdf: str | None, output: str, force: bool, package_dirs: tuple[str, ...]) -> None:
    """Draft a problem file for URDF from the model alone; every choice is commented."""
    from pathlib import Path

    from wbr.errors import ProblemFileError
    from wbr.robot.init import draft_problem

    out = Path(output)
    if out.exists() and not force:
        raise ProblemFileError(f"{out}: exists (use --force to overwrite)")
    draft = draft_problem(Path(urdf), Path(srdf) if srdf else None, out, package_dirs)
    draft.write(out)
    for item in draft.undecided:
        click.echo(f"undecided: {item}")
    click.echo(f"wrote {out}; next: wbr robots check {out}")


COMMANDS = [robots_cmd]
