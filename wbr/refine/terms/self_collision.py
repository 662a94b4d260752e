"""Self-collision: capsule pairs near each other keep their least allowed distance.

Row per (frame, capsule pair) that ``evaluate`` found closer than ``TRIGGER_M`` (with a Jacobian):
``−J_d δ ≤ d − d_min`` (m), ``d_min`` from ``WindowProblem.coll_min`` (−inf: no row), free frames.
"""

from __future__ import annotations

from typing import ClassVar

import numpy as np
from numpy.typing import NDArray

from wbr.refine.term import BaseTerm, Linearisation, Quantity, RowBlock, frame_block
from wbr.refine.terms.registry import register


@register
class SelfCollision(BaseTerm):
    """Capsule-pair surface distances (``wbr.refine.collision``), hard and linearised."""

    name: ClassVar[str] = "self_collision"
    needs: ClassVar[tuple[Quantity, ...]] = ("coll_dist", "coll_near", "coll_jac")

    def rows(self, lin: Linearisation) -> tuple[RowBlock, ...]:
        """One block; ids: (M, 2) (frame, capsule pair)."""
        if not lin.has(self.needs):
            return ()
        problem, kin, jac = lin.problem, lin.kin, lin.jac
        assert jac.coll_near is not None and jac.coll_jac is not None and kin.coll_dist is not None
        if not len(jac.coll_near):
            return ()
        tn, mn = jac.coll_near[:, 0], jac.coll_near[:, 1]
        keep = lin.free[tn] & np.isfinite(problem.coll_min[tn, mn])
        tn, mn, jd = tn[keep], mn[keep], jac.coll_jac[keep]
        bound = kin.coll_dist[tn, mn] - problem.coll_min[tn, mn]
        return (frame_block(tn, -jd, bound, problem.nv, np.stack([tn, mn], axis=1)),)

    def bounds(self, lin: Linearisation, blocks: tuple[RowBlock, ...]) -> tuple[NDArray[np.float64], ...]:
        """``d − d_min`` of the same (frame, pair) rows at ``lin`` (m)."""
        out = []
        dist = lin.kin.coll_dist
        for b in blocks:
            if not b.count:
                out.append(np.zeros(0))
                continue
            assert dist is not None
            tn, mn = b.ids[:, 0], b.ids[:, 1]
            out.append(dist[tn, mn] - lin.problem.coll_min[tn, mn])
        return tuple(out)
