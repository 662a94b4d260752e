"""QP solvers shared by the CoM planners (wbr.solve, wbr.centroidal) and the refinement (wbr.refine):
OSQP's construction, and Clarabel (interior point) for ``l <= A x <= u`` problems."""

from __future__ import annotations

from typing import Any

import numpy as np
import scipy.sparse as sp
from numpy.typing import NDArray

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


def solve_clarabel(
    p_mat: sp.spmatrix,
    q: NDArray[np.float64],
    a_mat: sp.spmatrix,
    lower: NDArray[np.float64],
    upper: NDArray[np.float64],
    max_iter: int = 200,
) -> NDArray[np.float64] | None:
    """Minimise ½ xᵀ P x + qᵀ x subject to lower ≤ A x ≤ upper with Clarabel; None if it finds no
    solution.

    An interior-point method: its iteration count hardly depends on the problem's conditioning,
    where OSQP's (first order) grows with it, so an ill-conditioned QP (stiff rows next to weak
    ones) is solved to 1e-8 in a few tens of iterations.

    Args:
        p_mat: (n, n) symmetric positive semi-definite (only its upper triangle is read).
        q: (n,) linear cost.
        a_mat: (m, n) constraint matrix.
        lower, upper: (m,) bounds; ±inf for none; lower == upper for an equality.
        max_iter: iteration limit.
    """
    import clarabel

    a = sp.csr_matrix(a_mat)
    lo_b, up_b = np.asarray(lower, dtype=float), np.asarray(upper, dtype=float)
    eq = np.isfinite(lo_b) & np.isfinite(up_b) & (lo_b == up_b)
    lo = np.isfinite(lo_b) & ~eq
    up = np.isfinite(up_b) & ~eq
    # Clarabel's form: A' x + s = b, s in cones (zero cone: equalities; non-negative: A x <= b).
    rows = sp.vstack([a[eq], -a[lo], a[up]], format="csc")
    b = np.concatenate([up_b[eq], -lo_b[lo], up_b[up]])
    n_eq, n_ineq = int(eq.sum()), int(lo.sum() + up.sum())
    cones = ([clarabel.ZeroConeT(n_eq)] if n_eq else []) + ([clarabel.NonnegativeConeT(n_ineq)] if n_ineq else [])
    settings = clarabel.DefaultSettings()
    settings.verbose = False
    settings.max_iter = int(max_iter)
    solution = clarabel.DefaultSolver(sp.triu(p_mat, format="csc"), np.asarray(q, dtype=float), rows, b, cones,
                                      settings).solve()
    x = np.asarray(solution.x, dtype=float)
    if str(solution.status) not in ("Solved", "AlmostSolved") or x.shape != (a.shape[1],) or not np.all(np.isfinite(x)):
        return None
    return x
