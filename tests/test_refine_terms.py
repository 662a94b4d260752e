"""Each refinement term on its own (TALOS): Jacobian rows against finite differences of their
right-hand sides, rows holding after an OSQP solve, gradients against the nonlinear cost; the
swing clearance term on the shipped walk."""

from __future__ import annotations

import dataclasses
from dataclasses import dataclass
from pathlib import Path

import numpy as np
import pytest
import scipy.sparse as sp

from wbr.errors import SolverError
from wbr.metrics.geometry import robot_geometry
from wbr.refine.assemble import build_qp, linearisation
from wbr.refine.config import ClearanceConfig, RefineConfig, TermsConfig
from wbr.refine.kinematics import Kinematics, RefinePoints, evaluate, refine_points, retract
from wbr.refine.objective import cost_terms
from wbr.refine.problem import WindowProblem
from wbr.refine.repair import GroundRows, HullRows
from wbr.refine.synthetic import synthetic_clip
from wbr.refine.term import BaseTerm, Linearisation, RowBlock, Term
from wbr.refine.terms import DEFAULT_TERMS, TERMS, configured_terms, register
from wbr.refine.terms.clearance import SwingClearance
from wbr.refine.windows import clip_data, window_problem
from wbr.robot.kinematics import trajectory_configurations
from wbr.robot.model import RobotModel

#: The terms with rows, and those with a cost.
ROW_TERMS = ("limits", "ground", "balance", "self_collision", "hull_repair", "ground_repair", "contacts",
             "swing_clearance", "com_height")
COST_TERMS = ("tracking", "proximity", "smoothness")

#: Clearance of the tests' swing clearance term (m): above the synthetic clip's mid-swing soles.
CLEARANCE_M = 0.15


@dataclass(frozen=True)
class Window:
    """A small TALOS window (31 frames at 30 fps, the left foot swinging in the middle third) with
    hull and ground repair rows, and an iterate near its per-frame solution."""

    robot: RobotModel
    pts: RefinePoints
    problem: WindowProblem
    qs: np.ndarray

    def kin(self, qs: np.ndarray, jacobians: bool = False) -> Kinematics:
        """``evaluate`` as the SQP calls it for this window."""
        p = self.problem
        return evaluate(self.robot, self.pts, qs, jacobians=jacobians, hull=p.hull,
                        coll_active=np.isfinite(p.coll_min), low=p.low)

    def lin(self, qs: np.ndarray) -> Linearisation:
        """The linearisation at ``qs``, with Jacobians."""
        return linearisation(self.problem, self.pts, qs, self.kin(qs, jacobians=True))


def _make_term(name: str) -> BaseTerm:
    return TERMS[name](RefineConfig(terms=TermsConfig(clearance=ClearanceConfig(clearance_m=CLEARANCE_M))))


@pytest.fixture(scope="module")
def window(talos: RobotModel) -> Window:
    return make_window(talos)


def make_window(talos: RobotModel) -> Window:
    """The tests' ``Window``."""
    traj, targets, contacts = synthetic_clip(talos, seconds=1.0, fps=30.0, noise_rad=0.01, seed=5)
    cfg = RefineConfig()
    pts = refine_points(talos)
    q = trajectory_configurations(talos, traj)
    data = clip_data(talos, pts, q, targets.positions, targets.weights, contacts.as_array(), traj.fps, cfg)
    geom = robot_geometry(talos)
    frames = np.array([10, 15, 20])
    pairs = geom.pair_index[[0, 50, 200]]
    hull = HullRows(np.repeat(frames, len(pairs)), np.tile(pairs, len(frames)), np.full(9, -1.0))
    shapes = np.array(list(geom.feet[0])[:2], dtype=np.int64)  # the swinging left foot's
    ground = GroundRows(np.repeat(frames, len(shapes)), np.tile(shapes, len(frames)),
                        np.full(len(frames) * len(shapes), -1.0))
    problem = window_problem(talos, pts, data, data.q_ref, 0, traj.num_frames, 0, cfg, hull, 0, ground)
    # A CoM height plan (the com_height term's rows): the per-frame solution's heights.
    problem = dataclasses.replace(problem, com_height=data.com_ref[:, 2].copy())
    # An iterate off the per-frame solution (base turned, joints moved: no support point tie with
    # the ground, no contact error of exactly zero).
    rng = np.random.default_rng(1)
    dx = np.zeros((problem.num_frames, problem.nv))
    dx[:, 3:6] = 0.02 * rng.standard_normal(3)
    dx[:, 6:] = 0.01 * rng.standard_normal((problem.num_frames, problem.nv - 6))
    qs = retract(problem.q_init, dx)
    qs[:, 7:] = np.clip(qs[:, 7:], problem.lower, problem.upper)
    return Window(talos, pts, problem, qs)


def _jacobian(block: RowBlock, size: int) -> sp.csr_matrix:
    return sp.csr_matrix((block.jac.val, (block.jac.row, block.jac.col)), shape=(block.count, size))


def test_registry_holds_every_family_in_the_default_order() -> None:
    assert set(DEFAULT_TERMS) <= set(TERMS) and "swing_clearance" in TERMS
    assert [t.name for t in configured_terms(RefineConfig())] == list(DEFAULT_TERMS)
    extra = RefineConfig(terms=TermsConfig(extra=("swing_clearance",)))
    assert [t.name for t in configured_terms(extra)][-1] == "swing_clearance"
    with pytest.raises(SolverError, match="unknown refinement term 'nope'"):
        configured_terms(RefineConfig(terms=TermsConfig(extra=("nope",))))
    with pytest.raises(SolverError, match="already"):
        register(type("Other", (BaseTerm,), {"name": "ground"}))
    for name in TERMS:
        assert isinstance(_make_term(name), Term)


@pytest.mark.parametrize("name", ROW_TERMS)
def test_rows_match_finite_differences_of_their_right_hand_sides(window: Window, name: str) -> None:
    """``J = −∂h/∂dx``: along a random increment, ``−J d`` is the central difference of the rows'
    right-hand sides (the same rows, recomputed with ``Term.bounds``)."""
    term = _make_term(name)
    # The contact rotation residual's Jacobian is exact where the foot is on its pose.
    qs = window.problem.q_init if name == "contacts" else window.qs
    lin = window.lin(qs)
    blocks = term.rows(lin)
    assert blocks and sum(b.count for b in blocks) > 0, f"{name}: no rows on the test window"
    rng = np.random.default_rng(7)
    d = rng.uniform(-1.0, 1.0, size=(window.problem.num_frames, window.problem.nv))
    eps = 1e-5
    sides = []
    for sign in (1.0, -1.0):
        q = retract(qs, sign * eps * d)
        sides.append(term.bounds(linearisation(window.problem, window.pts, q, window.kin(q)), blocks))
    for block, hi, lo in zip(blocks, *sides, strict=True):
        fd = (hi - lo) / (2.0 * eps)
        predicted = -(_jacobian(block, lin.size) @ d.ravel())
        # coal's hull distances are exact to ~1e-5 of their derivative's scale.
        tol = 3e-4 if name == "hull_repair" else 2e-5
        np.testing.assert_allclose(fd, predicted, atol=tol * max(1.0, float(np.max(np.abs(fd)))))
        np.testing.assert_array_equal(term.bounds(lin, (block,))[0], block.bound)


@pytest.mark.parametrize("name", COST_TERMS)
def test_cost_gradients_match_finite_differences(window: Window, name: str) -> None:
    """A cost term's gradient is the derivative of its part of ``cost_terms`` in the increments."""
    term = _make_term(name)
    lin = window.lin(window.qs)
    block = term.cost(lin)
    assert block is not None
    part = {"tracking": "tracking", "proximity": "proximity", "smoothness": "smoothness"}[name]
    rng = np.random.default_rng(3)
    d = rng.uniform(-1.0, 1.0, size=block.gradient.shape)
    eps = 1e-6
    value = []
    for sign in (1.0, -1.0):
        q = retract(window.qs, sign * eps * d)
        value.append(getattr(cost_terms(window.problem, q, window.kin(q)), part))
    fd = (value[0] - value[1]) / (2.0 * eps)
    assert fd == pytest.approx(float(np.sum(block.gradient * d)), rel=1e-5, abs=1e-9)
    # Without the Hessian (a chord QP), the same gradient.
    again = term.cost(dataclasses.replace(lin, hessian=False))
    assert again is not None and not again.frame and not again.coupled
    np.testing.assert_array_equal(again.gradient, block.gradient)


def _tightened(window: Window, name: str) -> WindowProblem:
    """The window's problem with the term's constraint pushed past the iterate, so that its rows bind."""
    p, kin = window.problem, window.kin(window.qs)
    if name == "limits":
        return dataclasses.replace(p, vel_max=0.8 * p.vel_max)
    if name == "ground":
        floor = p.ground_floor().copy()
        floor[12:18] = np.maximum(floor[12:18], kin.points[12:18, :, 2] + 0.005)
        return dataclasses.replace(p, ground_min=floor)
    if name == "balance":
        # At every frame, the edge the CoM is closest to moved 5 mm past it.
        assert kin.com is not None
        inside = p.poly_b - np.einsum("tei,ti->te", p.poly_a, kin.com[:, :2])
        poly_b = p.poly_b.copy()
        for t in np.flatnonzero(np.isfinite(inside).any(axis=1)):
            e = int(np.argmin(inside[t]))
            poly_b[t, e] -= inside[t, e] + 0.005
        return dataclasses.replace(p, poly_b=poly_b)
    if name == "self_collision":
        # The 20 closest separated pairs pushed 3 mm further apart.
        assert kin.coll_dist is not None
        dist = np.where(np.isfinite(p.coll_min), kin.coll_dist, np.inf)
        closest = np.argsort(dist, axis=None)[:20]
        coll_min = np.full_like(p.coll_min, -np.inf)
        coll_min.flat[closest] = dist.flat[closest] + 0.003
        return dataclasses.replace(p, coll_min=coll_min)
    if name == "hull_repair":
        assert kin.hull_dist is not None
        return dataclasses.replace(p, hull_min=kin.hull_dist + 0.003)
    if name == "ground_repair":
        assert kin.low_z is not None
        return dataclasses.replace(p, low_min=kin.low_z + 0.003)
    if name == "contacts":
        return dataclasses.replace(p, foot_pos_des=p.foot_pos_des + np.array([0.003, -0.002, 0.001]))
    if name == "com_height":
        # The planned height 3 mm above the iterate's, the box 0 (the tests' config).
        assert kin.com is not None
        return dataclasses.replace(p, com_height=kin.com[:, 2] + 0.003)
    return p  # swing_clearance: CLEARANCE_M is above the mid-swing soles already


@pytest.mark.parametrize("name", ROW_TERMS)
def test_rows_hold_after_solving(window: Window, name: str) -> None:
    """A window QP of the cost terms and this one term, solved by OSQP: the term's linearised rows
    hold at the solution (to OSQP's tolerance) and, after the step, its nonlinear rows are held or
    closer to it than before."""
    problem = _tightened(window, name)
    w = dataclasses.replace(window, problem=problem)
    term = _make_term(name)
    terms = tuple(_make_term(n) for n in COST_TERMS) + (term,)
    lin = w.lin(w.qs)
    qp = build_qp(problem, w.pts, w.qs, lin.kin, 0.2, terms=terms)
    assert qp.rows is not None
    blocks = qp.rows.blocks[-1]
    before = np.concatenate([b.bound for b in blocks])
    assert before.size and np.min(before if not blocks[0].equality else -np.abs(before)) < 0.0, name
    x = qp.solve(eps=1e-7, polish=False)
    assert x is not None
    for block in blocks:
        jx = _jacobian(block, lin.size) @ x
        if block.equality:
            np.testing.assert_allclose(jx, block.bound, atol=1e-6)
        else:
            assert np.all(jx <= block.bound + 1e-6)
    q1 = retract(w.qs, x.reshape(problem.num_frames, problem.nv))
    after = np.concatenate(term.bounds(linearisation(problem, w.pts, q1, w.kin(q1)), blocks))
    if blocks[0].equality:
        assert np.max(np.abs(after)) < 0.1 * np.max(np.abs(before))
    else:
        # Hull distances and lowest support points switch faces: their linearisation is rougher.
        ratio = 0.5 if name in ("hull_repair", "ground_repair") else 0.1
        assert np.sum(np.maximum(-after, 0.0)) < ratio * np.sum(np.maximum(-before, 0.0))


def test_swing_clearance_holds_after_refining_the_shipped_walk(talos: RobotModel) -> None:
    """On: every mid-swing sole corner of the refined walk (where the refinement kept its result)
    is at least ``clearance_m`` high; off (the default), the walk has mid-swing frames lower."""
    from wbr.io.load import load_clip
    from wbr.pipeline import prepare, solve_clip
    from wbr.refine import RELEASING, _enforced_contacts, refine
    from wbr.refine.kinematics import foot_heights

    clip = load_clip(str(Path(__file__).resolve().parent.parent / "examples" / "clips" / "walk.npz"))
    _, contacts, targets = prepare(clip, talos)
    per_frame = solve_clip(clip, "talos", refine="none")
    clearance = CLEARANCE_WALK_M
    on_cfg = RefineConfig(terms=TermsConfig(extra=("swing_clearance",), clearance=ClearanceConfig(clearance_m=clearance)))
    # The contacts the refinement holds (labelled, less released, plus held touching feet), as
    # ``refine`` computes them.
    q_ref = trajectory_configurations(talos, per_frame)
    released = np.zeros(len(q_ref), dtype=bool)
    released[[r.frame for r in per_frame.relaxations if r.constraint in RELEASING]] = True
    pts = refine_points(talos, self_collision=False)
    data = clip_data(talos, pts, q_ref, targets.positions, targets.weights, _enforced_contacts(per_frame, contacts),
                     per_frame.fps, on_cfg, released, foot_heights(talos, q_ref))
    bare = window_problem_like(q_ref, data.contact, per_frame.fps)
    mid = SwingClearance(on_cfg).mid_swing(bare)
    k = pts.num_keypoints

    def lowest(cfg: RefineConfig) -> np.ndarray:
        traj = refine(per_frame, talos, targets, contacts, "sqp", cfg)
        kin = evaluate(talos, pts, trajectory_configurations(talos, traj))
        kept = np.ones(len(q_ref), dtype=bool)
        kept[[r.frame for r in traj.relaxations if r.constraint == "refinement"]] = False
        return np.concatenate([kin.points[mid[:, i] & kept, k + 4 * i : k + 4 * i + 4, 2].min(axis=1) for i in range(2)])

    on = lowest(on_cfg)
    assert on.size > 10 and np.min(on) >= clearance - 1e-3
    off = lowest(RefineConfig())
    assert np.min(off) < clearance - 5e-3


#: Clearance asked of the shipped walk's swing feet (m).
CLEARANCE_WALK_M = 0.05


def window_problem_like(q: np.ndarray, contacts: np.ndarray, fps: float) -> WindowProblem:
    """A bare ``WindowProblem`` with only the fields ``SwingClearance.mid_swing`` reads."""
    t, n = len(q), q.shape[1] - 7
    return WindowProblem(
        start=0, fps=fps, q_ref=q, q_init=q, fixed=np.zeros(t, dtype=bool), targets=np.zeros((t, 0, 3)),
        kp_weights=np.zeros(0), contact=np.asarray(contacts, dtype=bool), foot_pos_des=np.zeros((t, 2, 3)),
        foot_rot_des=np.zeros((t, 2, 3, 3)), point_foot=np.zeros(0, dtype=np.int64),
        poly_a=np.zeros((t, 0, 2)), poly_b=np.zeros((t, 0)), coll_min=np.zeros((t, 0)),
        lower=np.zeros(n), upper=np.zeros(n), vel_max=np.zeros(n), acc_max=np.zeros(n),
        w_track=1.0, w_prox=1.0, w_acc=0.0, w_jerk=0.0, ground_margin_m=0.0, ground_check_height_m=0.15,
    )


def test_config_groups_validate_and_take_overrides() -> None:
    """Nested groups: defaults as before, overrides by nested tables or dotted keys, errors that
    name the field."""
    from wbr.refine.config import BalanceConfig, RepairsConfig, SqpConfig, WindowsConfig

    cfg = RefineConfig().with_overrides({"balance.com_box_m": 0.01, "sqp": {"max_iterations": 4},
                                         "repairs": {"blend_frames": [2, 5]}})
    assert cfg.balance == BalanceConfig(com_box_m=0.01) and cfg.sqp == SqpConfig(max_iterations=4)
    assert cfg.repairs.blend_frames == (2, 5) and cfg.windows == WindowsConfig()
    for bad, message in [
        ({"nope": 1}, r"RefineConfig\.nope: unknown setting"),
        ({"sqp.nope": 1}, r"RefineConfig\.sqp\.nope: unknown setting"),
        ({"sqp": 3}, r"RefineConfig\.sqp: expected a table"),
        ({"windows.frames": 3}, r"RefineConfig\.windows\.frames: expected an integer >= 8"),
        ({"cost.w_jerk": -1.0}, r"RefineConfig\.cost\.w_jerk: expected a finite value >= 0"),
        ({"repairs.blend_frames": [5, 2]}, r"RefineConfig\.repairs\.blend_frames"),
        ({"terms.clearance.clearance_m": float("nan")}, r"RefineConfig\.terms\.clearance\.clearance_m"),
    ]:
        with pytest.raises(SolverError, match=message):
            RefineConfig().with_overrides(bad)
    with pytest.raises(SolverError, match=r"RefineConfig\.repairs: expected a RepairsConfig"):
        RefineConfig(repairs=SqpConfig())  # type: ignore[arg-type]  # the wrong group on purpose
    assert RepairsConfig().rounds == 2


def test_the_window_qp_keeps_linear_rows_first_and_the_nlp_refuses_extra_terms(window: Window) -> None:
    """``build_qp`` stacks whatever terms it is given, but the linear (limit) rows must come first
    (``RefineQP.linear_rows``); the nlp method writes the default families only."""
    from wbr.refine.nlp import solve_window_nlp

    lin = window.lin(window.qs)
    cost = tuple(_make_term(n) for n in COST_TERMS)
    qp = build_qp(window.problem, window.pts, window.qs, lin.kin, 0.1, terms=cost + (_make_term("limits"),))
    assert qp.linear_rows == qp.G.shape[0] > 0 and qp.A.shape[0] == 0
    with pytest.raises(SolverError, match="linear rows after geometric"):
        build_qp(window.problem, window.pts, window.qs, lin.kin, 0.1,
                 terms=cost + (_make_term("ground"), _make_term("limits")))
    extra = RefineConfig(terms=TermsConfig(extra=("swing_clearance",)))
    with pytest.raises(SolverError, match=r"RefineConfig\.terms\.extra: the nlp method"):
        solve_window_nlp(window.robot, window.pts, window.problem, extra)
