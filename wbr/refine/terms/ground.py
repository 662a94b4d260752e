"""Ground: the refinement points (keypoints, sole corners, hand box corners) stay above their floor.

Row per (frame, point) near the ground: ``−J_z δ ≤ z − floor`` (m), ``floor`` from
``WindowProblem.ground_floor()``. Points rigidly on a foot in contact get none (the contact
equalities hold the foot), nor do points higher than ``ground_check_height_m`` above their floor
(they cannot reach it within one trust-region step), nor fixed frames.
"""

from __future__ import annotations

from typing import ClassVar

import numpy as np
from numpy.typing import NDArray

from wbr.refine.term import BaseTerm, Linearisation, Quantity, RowBlock, frame_block
from wbr.refine.terms.registry import register


@register
class Ground(BaseTerm):
    """Heights of the refinement points above their floor (hard, linearised)."""

    name: ClassVar[str] = "ground"
    needs: ClassVar[tuple[Quantity, ...]] = ("points", "point_jac")

    def rows(self, lin: Linearisation) -> tuple[RowBlock, ...]:
        """One block; ids: (M, 2) (frame, point)."""
        problem, kin = lin.problem, lin.kin
        assert lin.jac.point_jac is not None
        z = kin.points[..., 2]
        floor = problem.ground_floor()
        near = (z - floor < problem.ground_check_height_m) & lin.free[:, None]
        on_contact_foot = np.zeros_like(near)
        for i in range(2):
            on_contact_foot[:, problem.point_foot == i] = problem.contact[:, i : i + 1]
        near &= ~on_contact_foot
        tg, pg = np.nonzero(near)
        if not len(tg):
            return ()
        return (frame_block(tg, -lin.jac.point_jac[tg, pg, 2, :], z[tg, pg] - floor[tg, pg], problem.nv,
                            np.stack([tg, pg], axis=1)),)

    def bounds(self, lin: Linearisation, blocks: tuple[RowBlock, ...]) -> tuple[NDArray[np.float64], ...]:
        """``z − floor`` of the same (frame, point) rows at ``lin`` (m)."""
        floor = lin.problem.ground_floor()
        return tuple(lin.kin.points[b.ids[:, 0], b.ids[:, 1], 2] - floor[b.ids[:, 0], b.ids[:, 1]] for b in blocks)
