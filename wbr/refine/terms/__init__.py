"""The refinement's terms, one module per family, and the order the window QP stacks them in.

Importing this package imports every term module, which registers its classes in
``registry.TERMS``. ``DEFAULT_TERMS`` is the order of the default QP: its cost is the sum of the
cost terms in that order, ``G`` the inequality rows in that order (the "linear" limit rows first,
``RefineQP.linear_rows``), ``A`` the equality rows, the bounds the intersection of the trust
region with every term's box. ``RefineConfig.terms.extra`` names further terms, stacked after
the default ones (their inequality rows after the default inequalities, and so on).

Adding a term is one new module here (``clearance.py`` is the example): a ``BaseTerm`` subclass
with a unique ``name``, decorated with ``@register``, that reads what it needs from the
``Linearisation`` (the ``WindowProblem`` and the iterate's ``Kinematics``; its own parameters from
``self.config``) and returns ``RowBlock`` s from ``rows`` (with ``J = −∂h/∂dx``), their right-hand
sides at a new iterate from ``bounds``, its constraint's slacks from ``slacks`` (for the SQP's
merit) and/or a ``CostBlock`` from ``cost``; name it in ``RefineConfig.terms.extra`` (this
package imports every module in it). The window problem, ``build_qp`` and the SQP are not edited.
"""

from __future__ import annotations

import importlib
import pkgutil

from wbr.errors import SolverError
from wbr.refine.config import RefineConfig
from wbr.refine.term import Term
from wbr.refine.terms.registry import TERMS, register

# Every module of this package, in name order: each registers its terms on import, so that a new
# term is a new file and nothing else.
for _module in sorted(m.name for m in pkgutil.iter_modules(__path__)):
    importlib.import_module(f"{__name__}.{_module}")

__all__ = ["DEFAULT_TERMS", "TERMS", "configured_terms", "default_terms", "register"]

#: The default terms, in stacking order.
DEFAULT_TERMS = (
    "tracking", "proximity", "smoothness",
    "limits", "ground", "balance", "self_collision", "hull_repair", "ground_repair",
    "contacts",
)


def _make(name: str, config: RefineConfig) -> Term:
    if name not in TERMS:
        raise SolverError(f"RefineConfig.terms.extra: unknown refinement term {name!r}; expected one of "
                          f"{sorted(TERMS)}")
    return TERMS[name](config)


def configured_terms(config: RefineConfig) -> tuple[Term, ...]:
    """The terms of ``config``: ``DEFAULT_TERMS`` then ``config.terms.extra``, each once."""
    names = list(DEFAULT_TERMS)
    for name in config.terms.extra:
        if name not in names:
            names.append(name)
    return tuple(_make(name, config) for name in names)


_DEFAULT: tuple[Term, ...] | None = None


def default_terms() -> tuple[Term, ...]:
    """The default terms with the default configuration (built once)."""
    global _DEFAULT
    if _DEFAULT is None:
        _DEFAULT = configured_terms(RefineConfig())
    return _DEFAULT
