"""The window QP: the configured terms (``wbr.refine.terms``) stacked into one ``RefineQP``.

``build_qp`` linearises a ``WindowProblem`` at an iterate: every term adds its cost, rows and box
(``wbr.refine.term``), in the order of the terms given (``configured_terms``; by default
``DEFAULT_TERMS``). ``chord_qp`` re-uses an earlier QP's matrices with every term's right-hand sides
at a new iterate. Neither knows any term by name.

Assembly (the same floating-point operations for the same terms, so OSQP's iterates repeat to the
last bit): each frame's (nv, nv) cost block is the terms' ``FrameEntries`` added in order, kept on
``hessian_pattern``, followed by the terms' coupled triplets, summed into one CSC matrix whose
entries below 1e-13 are dropped (``_pruned``); the gradient is the terms' gradients summed in
order; ``G`` and ``A`` are the inequality and equality blocks stacked in order as COO triplets, one
CSC each without entries below 1e-13 (``_csc_from_parts``); the bounds are the trust region
intersected with every box, then fixed frames pinned to 0.
"""

from __future__ import annotations

import numpy as np
import scipy.sparse as sp
from numpy.typing import NDArray

from wbr.errors import SolverError
from wbr.geometry.rotations import rotation_jacobians
from wbr.refine.kinematics import Kinematics, RefinePoints, base_rotations
from wbr.refine.problem import RefineQP, WindowProblem
from wbr.refine.term import Linearisation, RowBlock, Term, TermRows, Triplets
from wbr.refine.terms import default_terms

#: COO part of a stacked matrix: (row within the part, column, value, rows of the part).
_Part = tuple[NDArray[np.int64], NDArray[np.int64], NDArray[np.float64], int]


def hessian_pattern(pts: RefinePoints) -> NDArray[np.bool_]:
    """(nv, nv) structural nonzeros of a frame's block of the cost Hessian."""
    m = pts.masks.astype(np.int64)
    pattern = (m.T @ m) > 0
    pattern[:6, :] = True
    pattern[:, :6] = True
    pattern |= np.eye(pts.nv, dtype=bool)
    return pattern


def linearisation(
    problem: WindowProblem,
    pts: RefinePoints,
    qs: NDArray[np.float64],
    kin: Kinematics,
    jac: Kinematics | None = None,
    hessian: bool = True,
) -> Linearisation:
    """The ``Linearisation`` the terms read at iterate ``qs`` (T, nq), kinematics ``kin`` (values),
    ``jac`` (Jacobians; default ``kin``)."""
    jac = kin if jac is None else jac
    rot = base_rotations(qs)
    return Linearisation(problem, pts, qs, kin, jac, qs[:, 7:], rot, rotation_jacobians(rot), hessian)


def _gradient(lin: Linearisation, terms: tuple[Term, ...]) -> NDArray[np.float64]:
    """(T, nv) the terms' gradients summed in order (zeros without a cost term)."""
    grad: NDArray[np.float64] | None = None
    for term in terms:
        block = term.cost(lin)
        if block is not None:
            grad = block.gradient.copy() if grad is None else grad + block.gradient
    return np.zeros((lin.num_frames, lin.nv)) if grad is None else grad


def _box(lin: Linearisation, terms: tuple[Term, ...], radius: float) -> tuple[NDArray[np.float64], NDArray[np.float64]]:
    """(T, nv) lower and upper bounds of the increments: trust region, the terms' boxes, fixed frames."""
    shape = (lin.num_frames, lin.nv)
    lb = np.full(shape, -radius)
    ub = np.full(shape, radius)
    for term in terms:
        box = term.box(lin)
        if box is not None:
            lb = np.maximum(lb, box.lower)
            ub = np.minimum(ub, box.upper)
    lb = np.minimum(lb, ub)
    lb[lin.problem.fixed] = 0.0
    ub[lin.problem.fixed] = 0.0
    return lb, ub


def build_qp(
    problem: WindowProblem,
    pts: RefinePoints,
    qs: NDArray[np.float64],
    kin: Kinematics,
    radius: float,
    pattern: NDArray[np.bool_] | None = None,
    bands: tuple[float, float] | None = None,
    terms: tuple[Term, ...] | None = None,
) -> RefineQP:
    """Linearise ``problem`` at configurations ``qs`` (T, nq) with kinematics ``kin`` (Jacobians needed).

    Args:
        problem: the window problem.
        pts: the refinement points.
        qs: (T, nq) current iterate.
        kin: ``evaluate(robot, pts, qs, jacobians=True)``.
        radius: trust-region half-width on every increment (rad or m).
        pattern: ``hessian_pattern(pts)`` (recomputed when None).
        bands: activation bands of ``RefineQP.row_activation``: ("linear" rows, as a fraction of
            each row's bound; "geometric" rows, m); None: no per-row bands.
        terms: the terms to stack, in order (default: ``default_terms()``).

    Returns:
        The QP in the increments.
    """
    if kin.point_jac is None or kin.foot_jac is None:
        raise SolverError("build_qp: kinematics without Jacobians (evaluate(..., jacobians=True))")
    terms = default_terms() if terms is None else terms
    t_count, nv = problem.num_frames, problem.nv
    if pattern is None:
        pattern = hessian_pattern(pts)
    lin = linearisation(problem, pts, qs, kin, kin, True)

    # Cost: frame blocks (entries added in the terms' order), then the coupled entries.
    blocks = np.zeros((t_count, nv, nv))
    coupled: list[Triplets] = []
    grad: NDArray[np.float64] | None = None
    for term in terms:
        cost = term.cost(lin)
        if cost is None:
            continue
        grad = cost.gradient.copy() if grad is None else grad + cost.gradient
        for entries in cost.frame:
            blocks[:, entries.rows, entries.cols] += entries.values
        coupled.extend(cost.coupled)
    if grad is None:
        grad = np.zeros((t_count, nv))
    bi, bj = np.nonzero(pattern)
    tt = np.arange(t_count)[:, None]
    rows = [(tt * nv + bi).ravel()] + [c.row for c in coupled]
    cols = [(tt * nv + bj).ravel()] + [c.col for c in coupled]
    vals = [blocks[:, bi, bj].ravel()] + [c.val for c in coupled]
    size = t_count * nv
    pmat = sp.csc_matrix(
        (np.concatenate(vals), (np.concatenate(rows), np.concatenate(cols))), shape=(size, size)
    )

    lb, ub = _box(lin, terms, radius)

    # Rows: inequalities into G (the "linear" ones first), equalities into A, in the terms' order.
    g_parts: list[_Part] = []
    h_parts: list[NDArray[np.float64]] = []
    act_parts: list[NDArray[np.float64]] = []
    a_parts: list[_Part] = []
    b_parts: list[NDArray[np.float64]] = []
    per_term: list[tuple[RowBlock, ...]] = []
    linear_rows = 0
    for term in terms:
        term_blocks = term.rows(lin)
        per_term.append(term_blocks)
        for blk in term_blocks:
            part = (blk.jac.row, blk.jac.col, blk.jac.val, blk.count)
            if blk.equality:
                a_parts.append(part)
                b_parts.append(blk.bound)
                continue
            if blk.kind == "linear":
                if linear_rows != sum(len(h) for h in h_parts):
                    raise SolverError(f"build_qp: term {term.name!r} adds linear rows after geometric ones")
                linear_rows += blk.count
            g_parts.append(part)
            h_parts.append(blk.bound)
            # Activation bands: +inf marks the linear rows, -inf the geometric ones.
            act_parts.append(np.full(blk.count, np.inf if blk.kind == "linear" else -np.inf))
    gmat = _csc_from_parts(g_parts, size)
    h = np.concatenate(h_parts) if h_parts else np.zeros(0)
    amat = _csc_from_parts(a_parts, size)
    b = np.concatenate(b_parts) if b_parts else np.zeros(0)
    kinds = np.concatenate(act_parts) if act_parts else np.zeros(0)
    row_act = np.zeros(0)
    if bands is not None:
        row_act = np.where(np.isposinf(kinds), bands[0], bands[1]) if kinds.size else np.zeros(0)
    # Explicit zeros (support masks, base columns of relative distances) would only enlarge
    # OSQP's KKT factorisation: a third of the stored entries (G and A are pruned as built).
    ids = TermRows(terms, tuple(per_term), pts)
    return RefineQP(
        _pruned(pmat), grad.ravel(), gmat, h, amat, b, lb.ravel(), ub.ravel(), nv,
        problem.start, radius, row_act, linear_rows, ids,
    )


def chord_qp(
    problem: WindowProblem, qs: NDArray[np.float64], kin: Kinematics, old: RefineQP, jac: Kinematics
) -> RefineQP:
    """The QP of a simplified-Newton (chord) step at ``qs``: ``old``'s matrices, vectors at ``qs``.

    ``old`` was built by ``build_qp`` at an earlier iterate with kinematics ``jac`` (with
    Jacobians); ``kin`` is ``evaluate`` at ``qs`` (no Jacobians needed, ``coll_active`` and the
    hull rows as for ``old``). The rows are ``old``'s (the same terms and row ids) with their
    right-hand sides at ``qs`` (``Term.bounds``): the constraint residuals are exact, their
    Jacobians and the cost's curvature those of the earlier iterate; the gradient uses the earlier
    Jacobians with the current errors. ``RefineQP.solve_chord`` then solves it without a new
    factorisation. A small step's linearisation hardly changes (the second-order terms that a
    Gauss-Newton step after it removes are those of a step ~50x shorter), so this step does what
    the fresh linearisation's would, to the merit's tolerance, at a fraction of the cost.
    """
    if not isinstance(old.rows, TermRows) or jac.point_jac is None:
        raise SolverError("chord_qp: the earlier QP must come from build_qp, with its Jacobians")
    terms = old.rows.terms
    lin = linearisation(problem, old.rows.pts, qs, kin, jac, False)
    grad = _gradient(lin, terms)
    h_parts: list[NDArray[np.float64]] = []
    b_parts: list[NDArray[np.float64]] = []
    for term, blocks in zip(terms, old.rows.blocks):
        if not blocks:
            continue
        for blk, bound in zip(blocks, term.bounds(lin, blocks), strict=True):
            (b_parts if blk.equality else h_parts).append(bound)
    h = np.concatenate(h_parts) if h_parts else np.zeros(0)
    if len(h) != old.G.shape[0]:
        raise SolverError(f"chord_qp: {len(h)} rows at the new iterate, the earlier QP has {old.G.shape[0]}")
    b = np.concatenate(b_parts) if b_parts else np.zeros(0)
    lb, ub = _box(lin, terms, old.radius)
    return RefineQP(old.P, grad.ravel(), old.G, h, old.A, b, lb.ravel(), ub.ravel(), old.nv, problem.start,
                    old.radius, old.row_activation, old.linear_rows, old.rows)


def _csc_from_parts(parts: list[_Part], n_cols: int, tol: float = 1e-13) -> sp.csc_matrix:
    """Rows stacked from COO parts ``(row within the part, column, value, rows of the part)``, as
    CSC without entries below ``tol`` in magnitude (no (row, column) may repeat)."""
    if not parts:
        return sp.csc_matrix((0, n_cols))
    offsets = np.cumsum([0] + [p[3] for p in parts])
    rows = np.concatenate([p[0] + o for p, o in zip(parts, offsets[:-1])])
    cols = np.concatenate([p[1] for p in parts])
    vals = np.concatenate([p[2] for p in parts])
    keep = np.abs(vals) >= tol
    return sp.csc_matrix((vals[keep], (rows[keep], cols[keep])), shape=(int(offsets[-1]), n_cols))


def _pruned(m: sp.spmatrix, tol: float = 1e-13) -> sp.csc_matrix:
    """``m`` as CSC without entries of magnitude below ``tol``."""
    out = sp.csc_matrix(m)
    out.data[np.abs(out.data) < tol] = 0.0
    out.eliminate_zeros()
    return out
