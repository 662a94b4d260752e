"""The interior-point QP wrapper (``wbr.qp.solve_clarabel``) on hand-computed problems."""

from __future__ import annotations

import numpy as np
import scipy.sparse as sp

from wbr.qp import solve_clarabel


def test_equality_bounds_and_free_rows_give_the_hand_computed_optimum() -> None:
    """min (x − 2)² + (y + 1)² subject to x + y = 0.5, 0 ≤ x ≤ 1, y ≤ 10 and a row with no bound.

    On the line y = 0.5 − x the unconstrained optimum is x = 1.75; the bound x ≤ 1 makes it
    (1, −0.5)."""
    p = sp.csc_matrix(2.0 * np.eye(2))
    q = np.array([-4.0, 2.0])
    a = sp.csc_matrix(np.array([[1.0, 1.0], [1.0, 0.0], [0.0, 1.0], [1.0, -1.0]]))
    lower = np.array([0.5, 0.0, -np.inf, -np.inf])
    upper = np.array([0.5, 1.0, 10.0, np.inf])
    x = solve_clarabel(p, q, a, lower, upper)
    assert x is not None
    np.testing.assert_allclose(x, [1.0, -0.5], atol=1e-7)


def test_an_infeasible_problem_gives_none() -> None:
    """x ≥ 1 and x ≤ 0 at once: no solution."""
    p = sp.csc_matrix(np.eye(1))
    a = sp.csc_matrix(np.array([[1.0], [1.0]]))
    assert solve_clarabel(p, np.zeros(1), a, np.array([1.0, -np.inf]), np.array([np.inf, 0.0])) is None
