"""The one list of refinement terms: name → term class, filled as each term's module is imported."""

from __future__ import annotations

from typing import TypeVar

from wbr.errors import SolverError
from wbr.refine.term import BaseTerm

#: Term classes by ``Term.name`` (``wbr.refine.terms`` imports every term module). Each is a
#: ``BaseTerm`` subclass (it implements ``Term``), built with the ``RefineConfig``.
TERMS: dict[str, type[BaseTerm]] = {}

_T = TypeVar("_T", bound=type[BaseTerm])


def register(cls: _T) -> _T:
    """Class decorator: add a term class to ``TERMS`` under its ``name`` (names are unique)."""
    name = getattr(cls, "name", "")
    if not name:
        raise SolverError(f"refine term {cls.__name__}: expected a non-empty class attribute 'name'")
    if name in TERMS and TERMS[name] is not cls:
        raise SolverError(f"refine term {cls.__name__}: the name {name!r} is already {TERMS[name].__name__}'s")
    TERMS[name] = cls
    return cls
