"""Swing-foot clearance: a foot in mid-swing keeps its sole at least ``clearance_m`` above the ground.

Off by default; on with ``RefineConfig(terms=TermsConfig(extra=("swing_clearance",)))``, its
parameters in ``RefineConfig.terms.clearance``. Frame t is mid-swing for a foot when the foot is
in no contact (nor held, ``WindowProblem.contact``) on every frame within ``edge_s`` of t; frames
beyond the window's ends count as its first / last frame. Rows, per free mid-swing frame and sole
corner (whose height is the lowest point of the foot's collision hulls, ``sole_corners``):
``−J_z δ ≤ z − clearance_m`` (m).
"""

from __future__ import annotations

from typing import ClassVar

import numpy as np
from numpy.typing import NDArray

from wbr.refine.kinematics import Kinematics, RefinePoints
from wbr.refine.problem import WindowProblem
from wbr.refine.term import BaseTerm, Linearisation, Quantity, RowBlock, frame_block
from wbr.refine.terms.registry import register

#: Sole corners per foot among the refinement points (after the keypoints: left foot's, right's).
CORNERS = 4


@register
class SwingClearance(BaseTerm):
    """The sole corners of a mid-swing foot at least ``RefineConfig.terms.clearance.clearance_m`` high."""

    name: ClassVar[str] = "swing_clearance"
    needs: ClassVar[tuple[Quantity, ...]] = ("points", "point_jac")

    def mid_swing(self, problem: WindowProblem) -> NDArray[np.bool_]:
        """(T, 2) bool, free frames where each foot is mid-swing (see the module docstring)."""
        m = round(self.config.terms.clearance.edge_s * problem.fps)
        swing = ~problem.contact
        padded = np.concatenate([np.repeat(swing[:1], m, axis=0), swing, np.repeat(swing[-1:], m, axis=0)])
        mid = np.ones_like(swing)
        for j in range(2 * m + 1):
            mid &= padded[j : j + len(swing)]
        return mid & ~problem.fixed[:, None]

    def _ids(self, problem: WindowProblem, num_keypoints: int) -> NDArray[np.int64]:
        """(M, 2) (frame, point) of the sole corners of the mid-swing feet."""
        tf, feet = np.nonzero(self.mid_swing(problem))
        points = num_keypoints + CORNERS * feet[:, None] + np.arange(CORNERS)[None, :]
        return np.stack([np.repeat(tf, CORNERS), points.ravel()], axis=1)

    def rows(self, lin: Linearisation) -> tuple[RowBlock, ...]:
        """One block; ids: (M, 2) (frame, sole corner point)."""
        ids = self._ids(lin.problem, lin.pts.num_keypoints)
        if not len(ids) or not lin.has(self.needs):
            return ()
        assert lin.jac.point_jac is not None
        t, p = ids[:, 0], ids[:, 1]
        bound = lin.kin.points[t, p, 2] - self.config.terms.clearance.clearance_m
        return (frame_block(t, -lin.jac.point_jac[t, p, 2, :], bound, lin.nv, ids),)

    def bounds(self, lin: Linearisation, blocks: tuple[RowBlock, ...]) -> tuple[NDArray[np.float64], ...]:
        """``z − clearance_m`` of the same rows at ``lin`` (m)."""
        clearance = self.config.terms.clearance.clearance_m
        return tuple(lin.kin.points[b.ids[:, 0], b.ids[:, 1], 2] - clearance for b in blocks)

    def slacks(
        self, problem: WindowProblem, pts: RefinePoints, qs: NDArray[np.float64], kin: Kinematics
    ) -> NDArray[np.float64] | None:
        """(M,) ``z − clearance_m`` of every mid-swing sole corner (m)."""
        ids = self._ids(problem, pts.num_keypoints)
        return kin.points[ids[:, 0], ids[:, 1], 2] - self.config.terms.clearance.clearance_m
