"""The contract of one refinement term: what it reads, and the rows or cost it adds to a window QP.

A window's QP (``wbr.refine.assemble``) is the sum of its terms, stacked in a fixed order. Its
variables are the increments ``x[t * nv + i]`` of every frame of the window (``dx_t = (δp, δφ, δθ)``,
see ``wbr.refine.kinematics``), N = T * nv of them. A term contributes any of

- ``cost``: a ``CostBlock``, its part of ``½ xᵀPx + qᵀx`` (Gauss-Newton Hessian and gradient);
- ``rows``: ``RowBlock`` s, linearised constraints ``J x ≤ h`` (inequalities, into ``G``/``h``) or
  ``J x = h`` (equalities, into ``A``/``b``);
- ``box``: a ``Box``, bounds on single variables (intersected with the trust region);

and, for the chord QP (``wbr.refine.assemble.chord_qp``, the same rows at a later iterate),
``bounds``: the right-hand sides of the rows it added earlier, recomputed at a new iterate.

Convention of the rows (what the finite-difference tests check): a row's right-hand side is a
function ``h(q)`` of the iterate (a slack: ``h ≥ 0`` holds the constraint, ``h = 0`` an equality)
and its Jacobian row is ``J = −∂h/∂dx``, so that ``J x ≤ h(q)`` is ``h(q ⊕ x) ≥ 0`` to first order
(``J x = h(q)`` is ``h(q ⊕ x) = 0``).

Terms are stateless objects; everything they read comes from the ``Linearisation`` (the window
problem, the iterate and its kinematics). The window problem itself never names a term.
"""

from __future__ import annotations

from collections.abc import Sequence
from dataclasses import dataclass, field
from typing import ClassVar, Literal, Protocol, runtime_checkable

import numpy as np
from numpy.typing import NDArray

from wbr.refine.config import RefineConfig
from wbr.refine.kinematics import Kinematics, RefinePoints
from wbr.refine.problem import WindowProblem

#: Kinematic quantities a term may read, by their ``Kinematics`` field names.
Quantity = Literal[
    "points", "point_jac", "foot_pos", "foot_rot", "foot_jac", "com", "com_jac",
    "coll_dist", "coll_near", "coll_jac", "hull_dist", "hull_jac", "low_z", "low_jac",
]

#: Activation band of a row block (``RefineQP.row_activation``): "linear" rows (velocity and
#: acceleration, divided by their bound: fractions of the limit) or "geometric" rows (m or rad).
RowKind = Literal["linear", "geometric"]


@dataclass(frozen=True)
class Linearisation:
    """Where a window QP is built: the problem, its iterate and the iterate's kinematics.

    Attributes:
        problem: the window problem.
        pts: the refinement points.
        qs: (T, nq) current iterate.
        kin: kinematics at ``qs`` (values; with Jacobians when ``jac`` is ``kin``).
        jac: the kinematics whose Jacobians the rows and the cost use: ``kin`` itself for a fresh
            linearisation, an earlier iterate's for a chord QP.
        theta: (T, n) joint angles of ``qs`` (rad).
        rot: (T, 3, 3) base rotations of ``qs``.
        brot: (T, 9, 3) ``rotation_jacobians(rot)``.
        hessian: build the cost's Hessian too (False for a chord QP: the gradient only).
    """

    problem: WindowProblem
    pts: RefinePoints
    qs: NDArray[np.float64]
    kin: Kinematics
    jac: Kinematics
    theta: NDArray[np.float64]
    rot: NDArray[np.float64]
    brot: NDArray[np.float64]
    hessian: bool = True

    @property
    def num_frames(self) -> int:
        """T, frames of the window."""
        return self.problem.num_frames

    @property
    def nv(self) -> int:
        """Increments per frame (6 + n)."""
        return self.problem.nv

    @property
    def size(self) -> int:
        """N = T * nv, variables of the QP."""
        return self.problem.num_frames * self.problem.nv

    @property
    def free(self) -> NDArray[np.bool_]:
        """(T,) frames that are not fixed history (the only ones that get geometric rows)."""
        return ~self.problem.fixed

    def has(self, needs: Sequence[Quantity]) -> bool:
        """Whether ``kin`` (values) and ``jac`` (Jacobians) carry every quantity of ``needs``."""
        for name in needs:
            source = self.jac if name.endswith("_jac") or name == "coll_near" else self.kin
            if getattr(source, name) is None:
                return False
        return True


@dataclass(frozen=True)
class Triplets:
    """Sparse entries as COO triplets (no (row, column) pair repeats within one block).

    Attributes:
        row: (nnz,) row indices.
        col: (nnz,) column indices.
        val: (nnz,) values.
    """

    row: NDArray[np.int64]
    col: NDArray[np.int64]
    val: NDArray[np.float64]


@dataclass(frozen=True)
class FrameEntries:
    """Entries added to every frame's (nv, nv) diagonal block of the cost Hessian.

    ``block[t, rows[j], cols[j]] += values[t, j]`` for every frame t, one block after the other in
    the terms' order (the sums happen in that order, so the Hessian is the same to the last bit
    whatever the terms' file layout).

    Attributes:
        rows: (m,) row in the frame block.
        cols: (m,) column in the frame block (no (row, column) pair repeats).
        values: (T, m) values (units of the cost per unit increment²).
    """

    rows: NDArray[np.int64]
    cols: NDArray[np.int64]
    values: NDArray[np.float64]


@dataclass(frozen=True)
class CostBlock:
    """A term's part of the QP cost ``½ xᵀPx + qᵀx`` (the cost averaged over the window's frames).

    Attributes:
        gradient: (T, nv) its gradient in the increments at the iterate (``q``).
        frame: entries of its Hessian inside each frame's diagonal block (applied in order; only
            the structural pattern ``hessian_pattern(pts)`` of the blocks is kept).
        coupled: entries of its Hessian over the whole (N, N) matrix, rows and columns in
            ``x``'s indexing (frame-to-frame coupling: smoothness).
    """

    gradient: NDArray[np.float64]
    frame: tuple[FrameEntries, ...] = ()
    coupled: tuple[Triplets, ...] = ()


@dataclass(frozen=True)
class RowBlock:
    """Linearised rows ``J x ≤ h`` (or ``J x = h`` when ``equality``) over the window's variables.

    Attributes:
        jac: the (count, N) Jacobian rows as triplets, rows numbered within the block (0..count-1),
            columns in ``x``'s indexing; units of ``h`` per unit increment.
        count: number of rows.
        bound: (count,) right-hand side ``h`` at the iterate (m or rad; fractions of the limit for
            "linear" rows); an inequality holds at x = 0 where ``h ≥ 0``.
        kind: activation band family (``RowKind``).
        equality: the rows are equalities (into ``A x = b``), else inequalities (``G x ≤ h``).
        ids: (count, k) which rows these are, in the term's own indexing (frame, point / edge /
            pair / foot, ...), for the chord QP's ``Term.bounds`` and for tests.
    """

    jac: Triplets
    count: int
    bound: NDArray[np.float64]
    kind: RowKind = "geometric"
    equality: bool = False
    ids: NDArray[np.int64] = field(default_factory=lambda: np.zeros((0, 2), dtype=np.int64))


@dataclass(frozen=True)
class Box:
    """Bounds on single increments: ``lower ≤ dx ≤ upper`` (T, nv) (rad or m; ±inf where none)."""

    lower: NDArray[np.float64]
    upper: NDArray[np.float64]


@dataclass(frozen=True)
class TermRows:
    """The rows each term added to a QP built by ``build_qp`` (what ``chord_qp`` recomputes).

    Attributes:
        terms: the terms stacked, in order.
        blocks: per term, the ``RowBlock`` s it added, in order.
        pts: the refinement points the QP was built with.
    """

    terms: tuple[Term, ...]
    blocks: tuple[tuple[RowBlock, ...], ...]
    pts: RefinePoints


@runtime_checkable
class Term(Protocol):
    """One term of the window QP (see the module docstring).

    Attributes:
        name: the term's registry name (``wbr.refine.terms.TERMS``).
        needs: the ``Kinematics`` quantities it reads; without them it adds nothing.
    """

    name: ClassVar[str]
    needs: ClassVar[tuple[Quantity, ...]]

    def cost(self, lin: Linearisation) -> CostBlock | None:
        """Its cost (``lin.hessian`` False: ``frame`` and ``coupled`` may be left empty), or None."""
        ...

    def rows(self, lin: Linearisation) -> tuple[RowBlock, ...]:
        """Its linearised rows at ``lin``, in a fixed order (empty: none)."""
        ...

    def bounds(self, lin: Linearisation, blocks: tuple[RowBlock, ...]) -> tuple[NDArray[np.float64], ...]:
        """The right-hand sides at ``lin``'s iterate of the rows ``blocks`` (which ``rows`` returned at
        an earlier iterate), one (count,) array per block; what the chord QP uses."""
        ...

    def box(self, lin: Linearisation) -> Box | None:
        """Its bounds on single increments, or None."""
        ...

    def slacks(
        self, problem: WindowProblem, pts: RefinePoints, qs: NDArray[np.float64], kin: Kinematics
    ) -> NDArray[np.float64] | None:
        """Its constraint's nonlinear slacks at ``qs`` (≥ 0: held; m or rad), for the SQP's merit and
        the tests; None: the term has no constraint, or ``wbr.refine.objective.slacks`` counts it
        (the default families)."""
        ...


class BaseTerm:
    """Defaults of the ``Term`` methods: no cost, no rows, no box (subclass and override)."""

    name: ClassVar[str] = ""
    needs: ClassVar[tuple[Quantity, ...]] = ()

    def __init__(self, config: RefineConfig | None = None) -> None:
        #: The refinement settings the term reads its own parameters from (the default families
        #: read everything from the ``WindowProblem``).
        self.config = config if config is not None else RefineConfig()

    def cost(self, lin: Linearisation) -> CostBlock | None:
        """No cost."""
        return None

    def rows(self, lin: Linearisation) -> tuple[RowBlock, ...]:
        """No rows."""
        return ()

    def bounds(self, lin: Linearisation, blocks: tuple[RowBlock, ...]) -> tuple[NDArray[np.float64], ...]:
        """No rows, no bounds."""
        return ()

    def box(self, lin: Linearisation) -> Box | None:
        """No box."""
        return None

    def slacks(
        self, problem: WindowProblem, pts: RefinePoints, qs: NDArray[np.float64], kin: Kinematics
    ) -> NDArray[np.float64] | None:
        """Counted elsewhere, or no constraint."""
        return None


def frame_block(
    frames: NDArray[np.int64],
    values: NDArray[np.float64],
    bound: NDArray[np.float64],
    nv: int,
    ids: NDArray[np.int64],
    kind: RowKind = "geometric",
) -> RowBlock:
    """One inequality row per entry: ``values`` (M, nv) on the columns of frame ``frames`` (M,).

    Args:
        frames: (M,) frame of each row in the window.
        values: (M, nv) Jacobian row on that frame's increments.
        bound: (M,) right-hand sides.
        nv: increments per frame.
        ids: (M, k) the rows' identities (``RowBlock.ids``).
        kind: activation band family.
    """
    r = np.repeat(np.arange(len(frames)), nv)
    c_idx = (frames[:, None] * nv + np.arange(nv)).ravel()
    return RowBlock(Triplets(r, c_idx, values.ravel()), len(frames), bound, kind, False, ids)
