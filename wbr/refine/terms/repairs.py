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

#: (frames, minima, value, Jacobian) of one kind of repair rows: (M,) window frames, (M,) least
#: values allowed (m), the (M,) values and (M, nv) Jacobians at the linearisation (None when not
#: evaluated).
_Parts = tuple[NDArray[np.int64], NDArray[np.float64], NDArray[np.float64] | None, NDArray[np.float64] | None]


class _RepairRows(BaseTerm):
    """Rows ``−J δ ≤ v − v_min`` on the free frames of one kind of the problem's repair rows; a
    subclass names them (``_parts``)."""

    def _parts(self, lin: Linearisation) -> _Parts:
        raise NotImplementedError

    def rows(self, lin: Linearisation) -> tuple[RowBlock, ...]:
        """One block; ids: (M, 1) index into the problem's rows of this kind."""
        frames, minimum, value, jac = self._parts(lin)
        if not lin.has(self.needs) or not len(frames):
            return ()
        assert value is not None and jac is not None
        keep = lin.free[frames]
        bound = value[keep] - minimum[keep]
        return (frame_block(frames[keep], -jac[keep], bound, lin.problem.nv, np.flatnonzero(keep)[:, None]),)

    def bounds(self, lin: Linearisation, blocks: tuple[RowBlock, ...]) -> tuple[NDArray[np.float64], ...]:
        """``v − v_min`` of the same rows at ``lin``."""
        frames, minimum, value, _ = self._parts(lin)
        out = []
        for b in blocks:
            keep = np.zeros(len(frames), dtype=bool)
            keep[b.ids[:, 0]] = True
            if not keep.any():
                out.append(np.zeros(0))
                continue
            assert value is not None
            out.append(value[keep] - minimum[keep])
        return tuple(out)


@register
class HullRepair(_RepairRows):
    """Convex-hull distances of the pairs the metrics found too close: ``d − d_min`` (m)."""

    name: ClassVar[str] = "hull_repair"
    needs: ClassVar[tuple[Quantity, ...]] = ("hull_dist", "hull_jac")

    def _parts(self, lin: Linearisation) -> _Parts:
        return lin.problem.hull_frames, lin.problem.hull_min, lin.kin.hull_dist, lin.jac.hull_jac


@register
class GroundRepair(_RepairRows):
    """Lowest points of the collision shapes the metrics found under the ground: ``z − z_min`` (m)."""

    name: ClassVar[str] = "ground_repair"
    needs: ClassVar[tuple[Quantity, ...]] = ("low_z", "low_jac")

    def _parts(self, lin: Linearisation) -> _Parts:
        return lin.problem.low_frames, lin.problem.low_min, lin.kin.low_z, lin.jac.low_jac
