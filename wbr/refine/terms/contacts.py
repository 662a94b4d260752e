"""Contacts: a foot in contact (or held) stays at its contact pose.

Six equalities per (free frame, foot in ``WindowProblem.contact``): ``J_foot δ = r`` with ``r`` the
position error des − current (m) and the world rotation vector ``log(R_des Rᵀ)`` (rad)
(``foot_residuals``); ``J_foot`` (6, nv) the foot frame's Jacobian in the increments.
"""

from __future__ import annotations

from typing import ClassVar

import numpy as np
from numpy.typing import NDArray

from wbr.refine.problem import foot_residuals
from wbr.refine.term import BaseTerm, Linearisation, Quantity, RowBlock, Triplets
from wbr.refine.terms.registry import register


@register
class Contacts(BaseTerm):
    """Contact feet held at ``foot_pos_des``/``foot_rot_des`` (equalities)."""

    name: ClassVar[str] = "contacts"
    needs: ClassVar[tuple[Quantity, ...]] = ("foot_pos", "foot_rot", "foot_jac")

    def rows(self, lin: Linearisation) -> tuple[RowBlock, ...]:
        """One equality block, rows (frame, foot) × (position xyz, rotation xyz); ids: (M, 2)."""
        problem = lin.problem
        assert lin.jac.foot_jac is not None
        nv = problem.nv
        dp, dr = foot_residuals(problem, lin.kin)
        tc, fc = np.nonzero(problem.free_contact)
        if not len(tc):
            return ()
        jf = lin.jac.foot_jac[tc, fc]  # (M, 6, nv)
        r = np.repeat(np.arange(6 * len(tc)), nv)
        c_idx = np.repeat(tc[:, None] * nv + np.arange(nv)[None, :], 6, axis=0).ravel()
        b = np.concatenate([dp[tc, fc], dr[tc, fc]], axis=1).ravel()
        return (RowBlock(Triplets(r, c_idx, jf.ravel()), 6 * len(tc), b, "geometric", True,
                         np.stack([tc, fc], axis=1)),)

    def bounds(self, lin: Linearisation, blocks: tuple[RowBlock, ...]) -> tuple[NDArray[np.float64], ...]:
        """The contact errors of the same (frame, foot) rows at ``lin``."""
        dp, dr = foot_residuals(lin.problem, lin.kin)
        out = []
        for b in blocks:
            tc, fc = b.ids[:, 0], b.ids[:, 1]
            out.append(np.concatenate([dp[tc, fc], dr[tc, fc]], axis=1).ravel())
        return tuple(out)
