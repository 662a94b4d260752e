"""Balance: the centre of mass's ground projection stays inside its support half-planes.

Row per used (frame, edge): ``a·(c + J_c[:2] δ) ≤ b`` (m), edges ``WindowProblem.poly_a``/``poly_b``
(+inf offsets: unused), on free frames.
"""

from __future__ import annotations

from typing import ClassVar

import numpy as np
from numpy.typing import NDArray

from wbr.refine.term import BaseTerm, Linearisation, Quantity, RowBlock, frame_block
from wbr.refine.terms.registry import register


@register
class Balance(BaseTerm):
    """The CoM over the support polygon (``support_halfplanes``) or a box (``com_box_m``)."""

    name: ClassVar[str] = "balance"
    needs: ClassVar[tuple[Quantity, ...]] = ("com", "com_jac")

    def rows(self, lin: Linearisation) -> tuple[RowBlock, ...]:
        """One block; ids: (M, 2) (frame, edge)."""
        if not lin.has(self.needs):
            return ()
        problem, kin = lin.problem, lin.kin
        assert kin.com is not None and lin.jac.com_jac is not None
        used = np.isfinite(problem.poly_b) & lin.free[:, None]
        tb, eb = np.nonzero(used)
        if not len(tb):
            return ()
        a = problem.poly_a[tb, eb]  # (M, 2)
        rows_b = np.einsum("mi,miv->mv", a, lin.jac.com_jac[tb, :2, :])
        bound = problem.poly_b[tb, eb] - np.einsum("mi,mi->m", a, kin.com[tb, :2])
        return (frame_block(tb, rows_b, bound, problem.nv, np.stack([tb, eb], axis=1)),)

    def bounds(self, lin: Linearisation, blocks: tuple[RowBlock, ...]) -> tuple[NDArray[np.float64], ...]:
        """``b − a·c`` of the same (frame, edge) rows at ``lin`` (m)."""
        out = []
        for b in blocks:
            assert lin.kin.com is not None
            tb, eb = b.ids[:, 0], b.ids[:, 1]
            a = lin.problem.poly_a[tb, eb]
            out.append(lin.problem.poly_b[tb, eb] - np.einsum("mi,mi->m", a, lin.kin.com[tb, :2]))
        return tuple(out)
