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

from typing import TYPE_CHECKING, ClassVar

import numpy as np
from numpy.typing import NDArray

from wbr.refine.term import BaseTerm, Linearisation, Quantity, RowBlock, frame_block
from wbr.refine.terms.registry import register

if TYPE_CHECKING:
    from wbr.refine.problem import WindowProblem


class _RepairRows(BaseTerm):
    """Rows ``−J δ ≤ v − v_min`` on the free frames of one kind of the problem's repair rows; a
    subclass names the rows' frames and minima, the value ``v`` and its Jacobian ``J``."""

    def _frames(self, problem: WindowProblem) -> NDArray[np.int64]:
        raise NotImplementedError

    def _minimum(self, problem: WindowProblem) -> NDArray[np.float64]:
        raise NotImplementedError

    def _value(self, lin: Linearisation) -> NDArray[np.float64] | None:
        raise NotImplementedError

    def _jacobian(self, lin: Linearisation) -> NDArray[np.float64] | None:
        raise NotImplementedError

    def rows(self, lin: Linearisation) -> tuple[RowBlock, ...]:
        """One block; ids: (M, 1) index into the problem's rows of this kind."""
        problem = lin.problem
        if not lin.has(self.needs) or not len(self._frames(problem)):
            return ()
        value, jac = self._value(lin), self._jacobian(lin)
        assert value is not None and jac is not None
        frames = self._frames(problem)
        keep = lin.free[frames]
        bound = value[keep] - self._minimum(problem)[keep]
        return (frame_block(frames[keep], -jac[keep], bound, problem.nv, np.flatnonzero(keep)[:, None]),)

    def bounds(self, lin: Linearisation, blocks: tuple[RowBlock, ...]) -> tuple[NDArray[np.float64], ...]:
        """``v − v_min`` of the same rows at ``lin``."""
        out = []
        for b in blocks:
            keep = np.zeros(len(self._frames(lin.problem)), dtype=bool)
            keep[b.ids[:, 0]] = True
            if not keep.any():
                out.append(np.zeros(0))
                continue
            value = self._value(lin)
            assert value is not None
            out.append(value[keep] - self._minimum(lin.problem)[keep])
        return tuple(out)


@register
class HullRepair(_RepairRows):
    """Convex-hull distances of the pairs the metrics found too close: ``d − d_min`` (m)."""

    name: ClassVar[str] = "hull_repair"
    needs: ClassVar[tuple[Quantity, ...]] = ("hull_dist", "hull_jac")

    def _frames(self, problem: WindowProblem) -> NDArray[np.int64]:
        return problem.hull_frames

    def _minimum(self, problem: WindowProblem) -> NDArray[np.float64]:
        return problem.hull_min

    def _value(self, lin: Linearisation) -> NDArray[np.float64] | None:
        return lin.kin.hull_dist

    def _jacobian(self, lin: Linearisation) -> NDArray[np.float64] | None:
        return lin.jac.hull_jac


@register
class GroundRepair(_RepairRows):
    """Lowest points of the collision shapes the metrics found under the ground: ``z − z_min`` (m)."""

    name: ClassVar[str] = "ground_repair"
    needs: ClassVar[tuple[Quantity, ...]] = ("low_z", "low_jac")

    def _frames(self, problem: WindowProblem) -> NDArray[np.int64]:
        return problem.low_frames

    def _minimum(self, problem: WindowProblem) -> NDArray[np.float64]:
        return problem.low_min

    def _value(self, lin: Linearisation) -> NDArray[np.float64] | None:
        return lin.kin.low_z

    def _jacobian(self, lin: Linearisation) -> NDArray[np.float64] | None:
        return lin.jac.low_jac
