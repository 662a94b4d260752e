"""Smoothness: ``w_acc |D²g|² f⁴ + w_jerk |D³g|² f⁶`` over the window (f: the smoothing rate).

``g`` stacks the base position (m), the joint angles (rad) and the base rotation entries R/√2;
the base's coordinates are weighed by ``WindowProblem.base_smoothing``, each difference by
``difference_weights(step_weight)``. The cost is ``1/T Σ L[t, t'] g_t·g_t'`` with the banded
``L = smoothing_matrix(...)``, a Hessian coupling frames (entries over the whole matrix).
"""

from __future__ import annotations

from typing import ClassVar

import numpy as np

from wbr.refine.problem import smoothing_matrix
from wbr.refine.term import BaseTerm, CostBlock, Linearisation, Quantity, Triplets
from wbr.refine.terms.registry import register


@register
class Smoothness(BaseTerm):
    """Finite-difference acceleration and jerk of every coordinate (``RefineConfig.cost.w_acc``, ``w_jerk``)."""

    name: ClassVar[str] = "smoothness"
    needs: ClassVar[tuple[Quantity, ...]] = ()

    def cost(self, lin: Linearisation) -> CostBlock | None:
        """Gradient and (frame-coupling) Hessian of the smoothness cost."""
        problem = lin.problem
        t_count, nv = problem.num_frames, problem.nv
        inv_t = 1.0 / t_count
        lmat = smoothing_matrix(t_count, problem.smoothing_rate, problem.w_acc, problem.w_jerk,
                                problem.step_weight)
        coo = lmat.tocoo() if lin.hessian else None
        # The gradient reads L as CSR: converted back from the COO form the Hessian reads, when
        # there is one (the same CSR arrays either way; kept so that the sums run identically).
        lcsr = coo.tocsr() if coo is not None else lmat
        lin_idx = np.concatenate([np.arange(3), np.arange(6, nv)])
        sb = float(problem.base_smoothing)
        col_scale = np.ones(len(lin_idx))
        col_scale[:3] = sb
        base_p = lin.qs[:, 0:3]
        g_lin = np.concatenate([base_p, lin.theta], axis=1)  # (T, 3 + n)
        grad = np.empty((t_count, nv))
        grad[:, lin_idx] = 2.0 * inv_t * (lcsr @ g_lin) * col_scale
        grad[:, 3:6] = sb * inv_t * np.einsum("tai,ta->ti", lin.brot, lcsr @ lin.rot.reshape(t_count, 9))
        if coo is None:
            return CostBlock(grad)
        brot = lin.brot
        lr, lc, lv = coo.row, coo.col, coo.data
        linear = Triplets(
            (lr[:, None] * nv + lin_idx).ravel(),
            (lc[:, None] * nv + lin_idx).ravel(),
            (2.0 * inv_t * lv[:, None] * col_scale[None, :]).ravel(),
        )
        rr = sb * inv_t * lv[:, None, None] * np.einsum("sai,saj->sij", brot[lr], brot[lc])  # (nnzL, 3, 3)
        ii, jj = np.meshgrid(np.arange(3), np.arange(3), indexing="ij")
        rotation = Triplets(
            (lr[:, None, None] * nv + 3 + ii).ravel(),
            (lc[:, None, None] * nv + 3 + jj).ravel(),
            rr.ravel(),
        )
        return CostBlock(grad, (), (linear, rotation))
