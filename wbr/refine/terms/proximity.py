"""Proximity to the per-frame solution: ``w_prox (|θ − θ⁰|² + |p − p⁰|² + ½|R − R⁰|²_F)`` per frame.

Averaged over the window's frames; θ joint angles (rad), p base position (m), R base rotation.
The rotation part's Gauss-Newton Hessian is ``½ w' BᵀB`` with B = d vec(R) / d δφ
(``rotation_jacobians``), w' = 2 w_prox / T.
"""

from __future__ import annotations

from typing import ClassVar

import numpy as np

from wbr.refine.kinematics import base_rotations
from wbr.refine.term import BaseTerm, CostBlock, FrameEntries, Linearisation, Quantity
from wbr.refine.terms.registry import register


@register
class Proximity(BaseTerm):
    """Stay near ``WindowProblem.q_ref`` (the per-frame solution)."""

    name: ClassVar[str] = "proximity"
    needs: ClassVar[tuple[Quantity, ...]] = ()

    def cost(self, lin: Linearisation) -> CostBlock | None:
        """Diagonal Hessian entries (rotation: a 3x3 block) and the gradient of the proximity cost."""
        problem = lin.problem
        t_count, nv = problem.num_frames, problem.nv
        inv_t = 1.0 / t_count
        base_p = lin.qs[:, 0:3]
        wp = 2.0 * problem.w_prox * inv_t
        ref_rot = base_rotations(problem.q_ref)
        grad = np.empty((t_count, nv))
        grad[:, 0:3] = wp * (base_p - problem.q_ref[:, 0:3])
        grad[:, 6:] = wp * (lin.theta - problem.q_ref[:, 7:])
        grad[:, 3:6] = 0.5 * wp * np.einsum("tai,ta->ti", lin.brot, (lin.rot - ref_rot).reshape(t_count, 9))
        if not lin.hessian:
            return CostBlock(grad)
        diag = np.full(nv, wp)
        # The rotation block replaces the diagonal's wp by ½ wp BᵀB: added after it, as a correction.
        rot_block = 0.5 * wp * np.einsum("tai,taj->tij", lin.brot, lin.brot) - wp * np.eye(3)
        ii, jj = np.divmod(np.arange(9), 3)
        return CostBlock(grad, (
            FrameEntries(np.arange(nv), np.arange(nv), np.broadcast_to(diag, (t_count, nv))),
            FrameEntries(3 + ii, 3 + jj, rot_block.reshape(t_count, 9)),
        ))
