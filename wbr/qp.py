"""OSQP construction shared by the CoM planner (wbr.solve) and the refinement (wbr.refine)."""

from __future__ import annotations

from typing import Any

#: The algebra ``osqp.OSQP()`` picks (osqp >= 1.0), found once: ``OSQP()`` looks for it on every call
#: by trying to import the CUDA and MKL modules first, a failed import (a search of ``sys.path``)
#: each, 2 ms per QP. None: not looked up yet; "": osqp < 1.0 (no algebras).
_OSQP_ALGEBRA: str | None = None


def new_osqp() -> Any:
    """A fresh ``osqp.OSQP()`` with the default algebra (looked up once per process).

    Typed ``Any``: osqp ships no type stubs.
    """
    import osqp

    global _OSQP_ALGEBRA
    if _OSQP_ALGEBRA is None:
        finder = getattr(osqp, "default_algebra", None) or getattr(getattr(osqp, "interface", None),
                                                                  "default_algebra", None)
        _OSQP_ALGEBRA = str(finder()) if callable(finder) else ""
    return osqp.OSQP(algebra=_OSQP_ALGEBRA) if _OSQP_ALGEBRA else osqp.OSQP()
