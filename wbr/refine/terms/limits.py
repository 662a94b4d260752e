"""Joint limits: position (bounds on the joint increments), velocity and acceleration (rows).

Velocity and acceleration are finite differences of the joint angles, linear in the increments:
``|Σ_j c_j (θ + δ)_{s+j}| ≤ bound`` for every window of frames s touching a free frame, with
``c = (−1, 1)``, bound ``vel_max / fps`` (rad per frame) and ``c = D2``, bound ``acc_max / fps²``.
Each row is divided by its bound, so that the rows, OSQP's tolerance on them and their activation
band read as fractions of the limit at every frame rate ("linear" rows, ``RefineQP.linear_rows``).
"""

from __future__ import annotations

from typing import ClassVar, cast

import numpy as np
from numpy.typing import NDArray

from wbr.refine.problem import D2, WindowProblem
from wbr.refine.term import BaseTerm, Box, Linearisation, Quantity, RowBlock, Triplets
from wbr.refine.terms.registry import register


def difference_bounds(problem: WindowProblem) -> list[tuple[NDArray[np.float64], NDArray[np.float64]]]:
    """(coefficients, bound per frame step) of the velocity and acceleration rows, in ``G``'s order."""
    return [
        (np.array([-1.0, 1.0]), problem.vel_max / problem.fps),
        (D2, problem.acc_limits()[1:] / problem.fps**2),
    ]


def difference_rhs(
    problem: WindowProblem, theta: NDArray[np.float64], coef: NDArray[np.float64], bound: NDArray[np.float64]
) -> tuple[NDArray[np.int64], NDArray[np.float64], NDArray[np.float64], NDArray[np.float64]]:
    """Rows ``|Σ_j c_j (θ + δ)_{s+j}| ≤ bound`` for the windows s touching a free frame: (s indices,
    (S n,) inverse bounds, right-hand sides of the + and − rows (fractions of the limit))."""
    t_count = problem.num_frames
    k = len(coef)
    empty = np.zeros(0)
    if t_count < k:
        return np.zeros(0, dtype=np.int64), empty, empty, empty
    free = ~problem.fixed
    s_all = np.arange(t_count - k + 1)
    touch = np.zeros(len(s_all), dtype=bool)
    for j in range(k):
        touch |= free[s_all + j]
    s_idx = s_all[touch]
    if len(s_idx) == 0:
        return s_idx, empty, empty, empty
    n = theta.shape[1]
    cur = cast(NDArray[np.float64], sum(c * theta[s_idx + j] for j, c in enumerate(coef)))  # (S, n)
    bnd = bound[s_idx] if bound.ndim == 2 else np.broadcast_to(bound, (len(s_idx), n))
    inv = 1.0 / bnd.ravel()
    rel = cur.ravel() * inv
    return s_idx, inv, 1.0 - rel, 1.0 + rel


@register
class Limits(BaseTerm):
    """Joint position limits (box), velocity and acceleration limits (linear rows, + and − each)."""

    name: ClassVar[str] = "limits"
    needs: ClassVar[tuple[Quantity, ...]] = ()

    def rows(self, lin: Linearisation) -> tuple[RowBlock, ...]:
        """Velocity (+, −) then acceleration (+, −) rows; ids: (S n, 3) (first frame s, joint,
        which: 0 velocity +, 1 velocity −, 2 acceleration +, 3 acceleration −)."""
        problem = lin.problem
        nv = problem.nv
        n = nv - 6
        joint_cols = 6 + np.arange(n)
        out: list[RowBlock] = []
        for family, (coef, bound) in enumerate(difference_bounds(problem)):
            k = len(coef)
            s_idx, inv, h_pos, h_neg = difference_rhs(problem, lin.theta, coef, bound)
            if len(s_idx) == 0:
                continue
            m = len(s_idx) * n
            r = np.repeat(np.arange(m), k)
            frames = s_idx[:, None, None] + np.arange(k)[None, None, :]
            c_idx = (frames * nv + joint_cols[None, :, None]).reshape(-1)
            v = (coef[None, :] * inv[:, None]).ravel()
            ids = np.stack([np.repeat(s_idx, n), np.tile(np.arange(n), len(s_idx)), np.zeros(m, dtype=np.int64)],
                           axis=1)
            ids_neg = ids.copy()
            ids[:, 2], ids_neg[:, 2] = 2 * family, 2 * family + 1
            out.append(RowBlock(Triplets(r, c_idx, v), m, h_pos, "linear", False, ids))
            out.append(RowBlock(Triplets(r, c_idx, -v), m, h_neg, "linear", False, ids_neg))
        return tuple(out)

    def bounds(self, lin: Linearisation, blocks: tuple[RowBlock, ...]) -> tuple[NDArray[np.float64], ...]:
        """The rows' right-hand sides at ``lin`` (which rows exist depends on the window only)."""
        sides: dict[int, NDArray[np.float64]] = {}
        for family, (coef, bound) in enumerate(difference_bounds(lin.problem)):
            s_idx, _, h_pos, h_neg = difference_rhs(lin.problem, lin.theta, coef, bound)
            if len(s_idx):
                sides[2 * family], sides[2 * family + 1] = h_pos, h_neg
        return tuple(sides[int(b.ids[0, 2])] for b in blocks)

    def box(self, lin: Linearisation) -> Box | None:
        """``lower − θ ≤ δθ ≤ upper − θ`` (rad); the base is free."""
        problem = lin.problem
        shape = (problem.num_frames, problem.nv)
        lower, upper = np.full(shape, -np.inf), np.full(shape, np.inf)
        lower[:, 6:] = problem.lower - lin.theta
        upper[:, 6:] = problem.upper - lin.theta
        return Box(lower, upper)
