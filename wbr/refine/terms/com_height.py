"""CoM height: the centre of mass's height stays within ``RefineConfig.balance.com_box_m`` of a plan.

Used with a centroidal plan (``wbr.centroidal``), whose height path is part of what makes the
contact wrench feasible (the vertical acceleration is in the CoP and the friction rows); named in
``RefineConfig.terms.extra`` by the pipeline when it refines on such a plan. Rows, per free frame
with a planned height (``WindowProblem.com_height``, NaN: none), both sides of
``|c_z + J_z δ − z_plan| ≤ box`` (m).
"""

from __future__ import annotations

from typing import ClassVar

import numpy as np
from numpy.typing import NDArray

from wbr.refine.kinematics import Kinematics, RefinePoints
from wbr.refine.problem import WindowProblem
from wbr.refine.term import BaseTerm, Linearisation, Quantity, RowBlock, frame_block
from wbr.refine.terms.registry import register


@register
class ComHeight(BaseTerm):
    """The CoM's height within ``com_box_m`` of ``WindowProblem.com_height``."""

    name: ClassVar[str] = "com_height"
    needs: ClassVar[tuple[Quantity, ...]] = ("com", "com_jac")

    def _box(self) -> float:
        box = self.config.balance.com_box_m
        return 0.0 if box is None else float(box)

    @staticmethod
    def _frames(problem: WindowProblem) -> NDArray[np.int64]:
        plan = problem.com_height
        if not len(plan):
            return np.zeros(0, dtype=np.int64)
        return np.flatnonzero(np.isfinite(plan) & ~problem.fixed)

    def _slack(self, problem: WindowProblem, com: NDArray[np.float64], frames: NDArray[np.int64]) -> NDArray[np.float64]:
        """(2 M,) box − (c_z − z_plan), then box + (c_z − z_plan) (m)."""
        err = com[frames, 2] - problem.com_height[frames]
        return np.concatenate([self._box() - err, self._box() + err])

    def rows(self, lin: Linearisation) -> tuple[RowBlock, ...]:
        """One block; ids: (2 M, 2) (frame, side: 0 upper, 1 lower)."""
        frames = self._frames(lin.problem)
        if not len(frames) or not lin.has(self.needs):
            return ()
        assert lin.kin.com is not None and lin.jac.com_jac is not None
        jz = lin.jac.com_jac[frames, 2, :]
        ids = np.stack([np.concatenate([frames, frames]), np.repeat([0, 1], len(frames))], axis=1)
        return (frame_block(ids[:, 0], np.concatenate([jz, -jz]), self._slack(lin.problem, lin.kin.com, frames),
                            lin.problem.nv, ids),)

    def bounds(self, lin: Linearisation, blocks: tuple[RowBlock, ...]) -> tuple[NDArray[np.float64], ...]:
        """The same rows' slacks at ``lin`` (m)."""
        assert lin.kin.com is not None
        return tuple(self._slack(lin.problem, lin.kin.com, self._frames(lin.problem)) for _ in blocks)

    def slacks(
        self, problem: WindowProblem, pts: RefinePoints, qs: NDArray[np.float64], kin: Kinematics
    ) -> NDArray[np.float64] | None:
        """(2 M,) both sides' slacks (m)."""
        frames = self._frames(problem)
        if not len(frames) or kin.com is None:
            return None
        return self._slack(problem, kin.com, frames)
