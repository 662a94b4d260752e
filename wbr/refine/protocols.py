"""Typed views of OSQP, which ships no stubs: what the refinement reads or calls.

The pinocchio views (``PinModel``, ``PinData``, ``GeometryModel``) are ``wbr.robot.typing``'s.
"""

from __future__ import annotations

from typing import Any, Protocol

import numpy as np
from numpy.typing import NDArray


class OsqpInfo(Protocol):
    """``result.info`` of an OSQP solve (``rho_estimate`` only in osqp >= 1.0: read with getattr)."""

    status: str
    iter: int


class OsqpResult(Protocol):
    """An OSQP solve's result: primal ``x`` (N,), dual ``y`` (m,), ``info``."""

    x: NDArray[np.float64] | None
    y: NDArray[np.float64]
    info: OsqpInfo


class OsqpSolver(Protocol):
    """An ``osqp.OSQP`` object (the public methods the refinement calls)."""

    def setup(self, P: Any, q: NDArray[np.float64], A: Any, l: NDArray[np.float64],
              u: NDArray[np.float64], **settings: Any) -> None:
        """Build the solver for ``min ½xᵀPx + qᵀx, l ≤ Ax ≤ u`` (one KKT factorisation)."""
        ...

    def update(self, **vectors: NDArray[np.float64]) -> None:
        """Replace ``q``, ``l``, ``u`` (the factorisation is kept)."""
        ...

    def update_settings(self, **settings: Any) -> None:
        """Change settings that need no new factorisation."""
        ...

    def warm_start(self, x: NDArray[np.float64] | None = None, y: NDArray[np.float64] | None = None) -> None:
        """Start the next solve from ``x``, ``y``."""
        ...

    def solve(self, *args: Any, **kwargs: Any) -> OsqpResult:
        """Solve; ``raise_error=False`` (osqp >= 1.0) returns the status instead of raising."""
        ...
