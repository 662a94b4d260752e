"""Repair rows: the metrics' own geometry where the repair pass found the result worse than per-frame.

``wbr.refine.repair`` checks a refined clip with the convex hulls and every collision shape's
lowest point (what ``wbr eval`` measures) and gives the window problem rows on what it found:

- hull rows (``WindowProblem.hull_frames``/``hull_pairs``/``hull_min``): ``−J_h δ ≤ d − d_min`` on
  the signed distance of a pair of convex hulls (m);
- ground repair rows (``low_frames``/``low_shapes``/``low_min``): ``−J_z δ ≤ z − z_min`` on the
  height of a collision shape's lowest point (m).

Each on free frames only; the ids are the indices of the problem's rows.
"""

from __future__ import annotations

from typing import ClassVar

import numpy as np
from numpy.typing import NDArray

from wbr.refine.term import BaseTerm, Linearisation, Quantity, RowBlock, frame_block
from wbr.refine.terms.registry import register


@register
class HullRepair(BaseTerm):
    """Convex-hull distances of the pairs the metrics found too close."""

    name: ClassVar[str] = "hull_repair"
    needs: ClassVar[tuple[Quantity, ...]] = ("hull_dist", "hull_jac")

    def rows(self, lin: Linearisation) -> tuple[RowBlock, ...]:
        """One block; ids: (M, 1) index into the problem's hull rows."""
        problem = lin.problem
        if not lin.has(self.needs) or not len(problem.hull_frames):
            return ()
        assert lin.kin.hull_dist is not None and lin.jac.hull_jac is not None
        th = problem.hull_frames
        keep = lin.free[th]
        bound = lin.kin.hull_dist[keep] - problem.hull_min[keep]
        return (frame_block(th[keep], -lin.jac.hull_jac[keep], bound, problem.nv, np.flatnonzero(keep)[:, None]),)

    def bounds(self, lin: Linearisation, blocks: tuple[RowBlock, ...]) -> tuple[NDArray[np.float64], ...]:
        """``d − d_min`` of the same rows at ``lin`` (m)."""
        out = []
        for b in blocks:
            keep = np.zeros(len(lin.problem.hull_frames), dtype=bool)
            keep[b.ids[:, 0]] = True
            if not keep.any():
                out.append(np.zeros(0))
                continue
            assert lin.kin.hull_dist is not None
            out.append(lin.kin.hull_dist[keep] - lin.problem.hull_min[keep])
        return tuple(out)


@register
class GroundRepair(BaseTerm):
    """Lowest points of the collision shapes the metrics found under the ground."""

    name: ClassVar[str] = "ground_repair"
    needs: ClassVar[tuple[Quantity, ...]] = ("low_z", "low_jac")

    def rows(self, lin: Linearisation) -> tuple[RowBlock, ...]:
        """One block; ids: (M, 1) index into the problem's ground repair rows."""
        problem = lin.problem
        if not lin.has(self.needs) or not len(problem.low_frames):
            return ()
        assert lin.kin.low_z is not None and lin.jac.low_jac is not None
        tl = problem.low_frames
        keep = lin.free[tl]
        bound = lin.kin.low_z[keep] - problem.low_min[keep]
        return (frame_block(tl[keep], -lin.jac.low_jac[keep], bound, problem.nv, np.flatnonzero(keep)[:, None]),)

    def bounds(self, lin: Linearisation, blocks: tuple[RowBlock, ...]) -> tuple[NDArray[np.float64], ...]:
        """``z − z_min`` of the same rows at ``lin`` (m)."""
        out = []
        for b in blocks:
            keep = np.zeros(len(lin.problem.low_frames), dtype=bool)
            keep[b.ids[:, 0]] = True
            if not keep.any():
                out.append(np.zeros(0))
                continue
            assert lin.kin.low_z is not None
            out.append(lin.kin.low_z[keep] - lin.problem.low_min[keep])
        return tuple(out)
