"""The ``wbr`` command line. Each command lives in its own module; this one only groups them.

Errors deriving from ``WbrError`` are printed as one line and exit with status 2.
"""

from __future__ import annotations

import logging
import sys

import click

from wbr import __version__
from wbr.errors import WbrError


class _Group(click.Group):
    def invoke(self, ctx: click.Context) -> object:
        try:
            return super().invoke(ctx)
        except WbrError as exc:
            click.echo(f"error: {exc}", err=True)
            sys.exit(2)


@click.group(cls=_Group, context_settings={"help_option_names": ["-h", "--help"]})
@click.version_option(__version__, prog_name="wbr")
@click.option("-v", "--verbose", count=True, help="More log output (-v info, -vv debug).")
def cli(verbose: int) -> None:
    """wbr: retarget recorded human motion to humanoid robots, with hard feasibility constraints."""
    level = logging.WARNING - 10 * min(verbose, 2)
    logging.basicConfig(level=level, format="%(levelname)s %(name)s: %(message)s")


def _register() -> None:
    import importlib

    for module in _COMMAND_MODULES:
        try:
            mod = importlib.import_module(f"wbr.cli.{module}")
        except ModuleNotFoundError as exc:  # a command module not written yet
            if exc.name == f"wbr.cli.{module}":
                continue
            raise
        for command in getattr(mod, "COMMANDS", ()):
            cli.add_command(command)


#: Command modules, each exporting ``COMMANDS`` (a list of click commands).
_COMMAND_MODULES = ("solve_cmd", "import_cmd", "robots_cmd", "bench_cmd", "eval_cmd", "view_cmd", "train_cmd", "batch_cmd")

_register()


def main() -> None:
    """Console-script entry point."""
    cli()
