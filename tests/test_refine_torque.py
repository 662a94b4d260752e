"""The joint-torque refinement term (``wbr.refine.terms.torque``) on TALOS: its rows against finite
differences of their right-hand sides, the check's torques, rows holding after an OSQP solve, and a
whole refinement bringing an over-limit arm under its limit."""

from __future__ import annotations

from typing import Any

import numpy as np
import pytest
import scipy.sparse as sp
from test_refine_terms import COST_TERMS, Window, make_window

from wbr.refine.assemble import build_qp, linearisation
from wbr.refine.config import RefineConfig, TermsConfig, TorqueConfig
from wbr.refine.kinematics import retract
from wbr.refine.term import RowBlock
from wbr.refine.terms import TERMS
from wbr.refine.terms.torque import JointTorque, frame_torques, upper_joints
from wbr.robot.model import RobotModel


@pytest.fixture(scope="module")
def window(talos: RobotModel) -> Window:
    return make_window(talos)


def _term(**torque: float) -> JointTorque:
    term = TERMS["joint_torque"](RefineConfig(terms=TermsConfig(extra=("joint_torque",), torque=TorqueConfig(**torque))))
    assert isinstance(term, JointTorque)
    return term


def _jacobian(block: RowBlock, size: int) -> sp.csr_matrix:
    return sp.csr_matrix((block.jac.val, (block.jac.row, block.jac.col)), shape=(block.count, size))


def test_the_joints_are_those_that_carry_no_foot(talos: RobotModel) -> None:
    cols, effort = upper_joints(talos)
    names = [talos.joint_names[c - 6] for c in cols]
    assert "torso_2_joint" in names and "arm_left_2_joint" in names and "head_1_joint" in names
    assert not any(n.startswith("leg_") for n in names)
    model: Any = talos.model
    np.testing.assert_array_equal(effort, np.asarray(model.effortLimit)[cols])


def test_torques_are_the_dynamics_checks(talos: RobotModel) -> None:
    """On a trajectory without contact on the upper body, the term's τ at the upper joints is the
    dynamics check's (``analyse_dynamics``: RNEA minus the feet's contact forces, which act below)."""
    from wbr.metrics import analyse
    from wbr.refine.synthetic import synthetic_clip
    from wbr.robot.kinematics import trajectory_configurations

    traj, _, _ = synthetic_clip(talos, seconds=1.0, fps=30.0, noise_rad=0.01, seed=5)
    qs = trajectory_configurations(talos, traj)
    dyn = analyse(traj, talos).dynamics
    assert dyn is not None
    frames = np.flatnonzero(dyn.evaluated)
    _, _, tau = frame_torques(talos, qs, traj.fps, frames)
    cols, _ = upper_joints(talos)
    np.testing.assert_allclose(tau[:, cols], dyn.torque_nm[frames][:, cols - 6], rtol=1e-9, atol=1e-9)


def _turning(window: Window) -> np.ndarray:
    """The window's iterate with its base wandering (random walks of 1 cm and 0.01 rad per frame)."""
    rng = np.random.default_rng(2)
    dx = np.zeros((window.problem.num_frames, window.problem.nv))
    dx[:, 0:6] = np.cumsum(0.01 * rng.standard_normal((window.problem.num_frames, 6)), axis=0)
    return retract(window.qs, dx)


def test_rows_match_finite_differences_of_their_right_hand_sides(window: Window) -> None:
    """``J = −∂h/∂dx`` along a random increment, up to the differences' Jacobians taken as the
    identity: with the base turning 0.01 rad per frame the rows are within 2 % of the central
    difference (0.8 % measured; exact, to 1e-10, with a base that does not turn)."""
    term = _term(active_ratio=0.0)
    qs = _turning(window)
    lin = window.lin(qs)
    blocks = term.rows(lin)
    assert blocks and blocks[0].count > 0
    np.testing.assert_array_equal(term.bounds(lin, blocks)[0], blocks[0].bound)
    rng = np.random.default_rng(7)
    d = rng.uniform(-1.0, 1.0, size=(window.problem.num_frames, window.problem.nv))
    eps = 1e-6
    sides = []
    for sign in (1.0, -1.0):
        q = retract(qs, sign * eps * d)
        sides.append(term.bounds(linearisation(window.problem, window.pts, q, window.kin(q)), blocks)[0])
    fd = (sides[0] - sides[1]) / (2.0 * eps)
    predicted = -(_jacobian(blocks[0], lin.size) @ d.ravel())
    np.testing.assert_allclose(fd, predicted, atol=0.02 * float(np.max(np.abs(fd))))


def test_rows_hold_after_solving(window: Window) -> None:
    """A window QP of the cost terms and this term: the window's iterate (its joints jittering by
    0.01 rad from frame to frame) needs up to 5 times a shoulder's effort limit (arm_*_2); the
    linearised rows hold at OSQP's solution, and after the step the torques' excess over their
    bound is under a tenth of what it was."""
    lin = window.lin(window.qs)
    term = _term(active_ratio=0.0)
    terms = tuple(TERMS[n](RefineConfig()) for n in COST_TERMS) + (term,)
    qp = build_qp(window.problem, window.pts, window.qs, lin.kin, 0.2, terms=terms)
    assert qp.rows is not None
    block = qp.rows.blocks[-1][0]
    assert np.min(block.bound) < 0.0
    x = qp.solve(eps=1e-7, polish=False)
    assert x is not None
    assert np.all(_jacobian(block, lin.size) @ x <= block.bound + 1e-6)
    q1 = retract(window.qs, x.reshape(window.problem.num_frames, window.problem.nv))
    after = term.bounds(linearisation(window.problem, window.pts, q1, window.kin(q1)), (block,))[0]
    assert np.sum(np.maximum(-after, 0.0)) < 0.1 * np.sum(np.maximum(-block.bound, 0.0))


def test_refining_with_the_term_brings_the_arms_under_their_limits(talos: RobotModel) -> None:
    """The synthetic TALOS clip (joints jittering by 0.01 rad) refined without the term needs more
    than its effort limit at the upper joints on some frames (the check's torques); with the term,
    the largest ratio there is at most 1 (measured: 3.6 before refining, 1.89 refined without the
    term, 0.95 with it, its bound)."""
    from wbr.metrics import analyse
    from wbr.refine import refine
    from wbr.refine.synthetic import synthetic_clip

    traj, targets, contacts = synthetic_clip(talos, seconds=1.0, fps=30.0, noise_rad=0.01, seed=5)
    cols, _ = upper_joints(talos)
    worst = {}
    for extra in ((), ("joint_torque",)):
        out = refine(traj, talos, targets, contacts, method="sqp", config=RefineConfig(terms=TermsConfig(extra=extra)))
        dyn = analyse(out, talos).dynamics
        assert dyn is not None
        worst[extra] = float(np.nanmax(dyn.torque_ratio[dyn.evaluated][:, cols - 6]))
    assert worst[()] > 1.0
    assert worst[("joint_torque",)] <= 1.0 < worst[()]


@pytest.mark.parametrize(("field", "value"), [("margin", 1.0), ("margin", -0.1), ("active_ratio", -1.0), ("slack_scale", 0.0)])
def test_config_validation_names_the_field(field: str, value: float) -> None:
    from wbr.errors import SolverError

    with pytest.raises(SolverError, match=rf"RefineConfig\.terms\.torque\.{field}"):
        TorqueConfig(**{field: value})
    over = RefineConfig().with_overrides({"terms.torque.margin": 0.1, "terms.extra": ["joint_torque"]})
    assert over.terms.torque.margin == 0.1 and over.terms.extra == ("joint_torque",)
