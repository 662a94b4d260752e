"""Keypoint tracking: ``w_track Σ_k w_k |x_k(q) − y_k|²`` per frame, averaged over the window.

Gauss-Newton: the Hessian is ``2 w_track / T Σ_k w_k J_kᵀ J_k`` per frame (J_k: (3, nv) keypoint
Jacobian in the increments), the gradient ``2 w_track / T Σ_k w_k J_kᵀ (x_k − y_k)`` (m).
"""

from __future__ import annotations

from typing import ClassVar

import numpy as np

from wbr.refine.term import BaseTerm, CostBlock, FrameEntries, Linearisation, Quantity
from wbr.refine.terms.registry import register


@register
class Tracking(BaseTerm):
    """The keypoints of the robot against the targets (``WindowProblem.targets``, ``kp_weights``)."""

    name: ClassVar[str] = "tracking"
    needs: ClassVar[tuple[Quantity, ...]] = ("points", "point_jac")

    def cost(self, lin: Linearisation) -> CostBlock | None:
        """Gauss-Newton Hessian (full (nv, nv) frame blocks) and gradient of the tracking cost."""
        problem = lin.problem
        assert lin.jac.point_jac is not None
        t_count, nv = problem.num_frames, problem.nv
        k_count = problem.targets.shape[1]
        inv_t = 1.0 / t_count
        jk = lin.jac.point_jac[:, :k_count]  # (T, K, 3, nv)
        err = lin.kin.points[:, :k_count] - problem.targets
        wk = 2.0 * problem.w_track * inv_t * problem.kp_weights
        # Σ_k w_k J_kᵀ J_k as a batched product over frames (einsum: 8x slower).
        jw = (jk * wk[None, :, None, None]).reshape(t_count, 3 * k_count, nv)
        grad = np.matmul(jw.transpose(0, 2, 1), err.reshape(t_count, 3 * k_count, 1))[..., 0]
        if not lin.hessian:
            return CostBlock(grad)
        jflat = jk.reshape(t_count, 3 * k_count, nv)
        blocks = np.matmul(jw.transpose(0, 2, 1), jflat)
        rows, cols = np.divmod(np.arange(nv * nv), nv)
        return CostBlock(grad, (FrameEntries(rows, cols, blocks.reshape(t_count, nv * nv)),))
