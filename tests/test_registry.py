"""One registry per name list: the CLI offers exactly the names the library accepts."""

from __future__ import annotations

import click
import pytest

from wbr.cli.solve_cmd import solve_cmd
from wbr.cli.train_cmd import train_cmd
from wbr.learn.config import METHODS as LEARN_METHODS
from wbr.priors.registry import DEFAULT_PRIOR, PRIOR_NAMES, get_prior
from wbr.refine.config import METHODS as REFINE_METHODS
from wbr.solve.config import BALANCE_MODES, SolverConfig


def _choices(command: click.Command, option: str) -> tuple[str, ...]:
    param = next(p for p in command.params if p.name == option)
    assert isinstance(param.type, click.Choice)
    return tuple(param.type.choices)


def test_cli_choices_are_the_registries() -> None:
    assert _choices(solve_cmd, "prior") == PRIOR_NAMES
    assert _choices(solve_cmd, "balance") == BALANCE_MODES
    assert _choices(solve_cmd, "refine") == REFINE_METHODS
    assert _choices(train_cmd, "method") == LEARN_METHODS


@pytest.mark.parametrize("name", [n for n in PRIOR_NAMES if n != "learned"])
def test_every_non_learned_prior_builds_under_its_name(name: str) -> None:
    assert get_prior(name).name == name


def test_default_prior_and_bad_names() -> None:
    assert DEFAULT_PRIOR in PRIOR_NAMES
    with pytest.raises(ValueError, match="expected one of ik-only, rotation-copy, learned"):
        get_prior("nope")
    for mode in BALANCE_MODES:
        assert SolverConfig(balance=mode).balance == mode
