"""Joint torques: the joints that carry no foot keep ``|τ_j| ≤ (1 − margin) effort_j``.

Off by default; on with ``RefineConfig(terms=TermsConfig(extra=("joint_torque",)))``, its
parameters in ``RefineConfig.terms.torque``. The torque is the dynamics check's
(``wbr.metrics.dynamics``): ``τ = RNEA(q_t, v_t, a_t)`` with ``v_t = difference(q_{t−1}, q_{t+1})·f/2``
and ``a_t = (difference(q_t, q_{t+1}) + difference(q_t, q_{t−1}))·f²``, on the frames with both
neighbours in the window. The joints are those whose subtree holds no foot frame (arms, torso,
head): no contact force acts below them, so their torque is RNEA's row alone, whatever the contact
split (a leg's torque is mostly the ground wrench's moment, which the CoM plan fixes).

Rows, per free frame t and joint j with ``|τ_j| / effort_j ≥ active_ratio`` at the iterate (two,
one per sign): ``h = 1 − margin ∓ τ_j / effort_j`` (a fraction of the limit) and ``J = −∂h/∂dx``
on the increments of frames t − 1, t, t + 1, from pinocchio's ``computeRNEADerivatives``:

    ∂τ_t = ∂τ/∂q·u_t + ∂τ/∂v·(u_{t+1} − u_{t−1})·f/2 + M·(u_{t+1} − 2 u_t + u_{t−1})·f²,

``u_s = T_s dx_s`` the increment in pinocchio's tangent at q_s (``T = diag(Rᵀ, Rᵀ, I)``: the
refinement's base increments are world-frame). The differences' Jacobians are taken as the
identity, which neglects terms of the order of the rotation between neighbouring frames (a few
hundredths at 30 fps): the right-hand sides are exact, and the next linearisation corrects the rest.
"""

from __future__ import annotations

from typing import Any, ClassVar

import numpy as np
from numpy.typing import NDArray

from wbr.refine.kinematics import Kinematics, RefinePoints
from wbr.refine.problem import WindowProblem
from wbr.refine.term import BaseTerm, Linearisation, Quantity, RowBlock, Triplets
from wbr.refine.terms.registry import register
from wbr.robot.model import RobotModel

_JOINTS: dict[int, tuple[RobotModel, NDArray[np.int64], NDArray[np.float64]]] = {}


def upper_joints(robot: RobotModel) -> tuple[NDArray[np.int64], NDArray[np.float64]]:
    """(J,) velocity indices (6 + joint) of the actuated joints whose subtree holds no foot frame
    and that have an effort limit > 0, and (J,) those limits (N m); cached per robot."""
    hit = _JOINTS.get(id(robot))
    if hit is not None and hit[0] is robot:
        return hit[1], hit[2]
    model: Any = robot.model
    feet = {int(model.frames[model.getFrameId(f.frame)].parentJoint) for f in robot.problem.feet}
    carrying: set[int] = set()
    for j in feet:  # every joint on the path from the root to a foot carries it
        k = j
        while k > 0:
            carrying.add(k)
            k = int(model.parents[k])
    effort = np.asarray(model.effortLimit, dtype=np.float64)
    idx = [int(model.joints[j].idx_v) for j in range(2, model.njoints)
           if j not in carrying and model.joints[j].nv == 1 and effort[model.joints[j].idx_v] > 0.0]
    out = (np.array(idx, dtype=np.int64), effort[idx])
    _JOINTS[id(robot)] = (robot, *out)
    return out


def _tangent_maps(qs: NDArray[np.float64], nv: int) -> NDArray[np.float64]:
    """(T, nv, nv) T_s: the refinement's increment (world-frame base) to pinocchio's tangent at q_s."""
    from scipy.spatial.transform import Rotation

    out = np.broadcast_to(np.eye(nv), (len(qs), nv, nv)).copy()
    rt = Rotation.from_quat(qs[:, 3:7]).as_matrix().transpose(0, 2, 1)
    out[:, 0:3, 0:3] = rt
    out[:, 3:6, 3:6] = rt
    return out


def frame_torques(
    robot: RobotModel, qs: NDArray[np.float64], fps: float, frames: NDArray[np.int64]
) -> tuple[NDArray[np.float64], NDArray[np.float64], NDArray[np.float64]]:
    """The check's v, a (len(frames), nv) and τ = RNEA(q, v, a) (len(frames), nv) at ``frames``
    (each with both neighbours in ``qs``, (T, nq), at ``fps``)."""
    import pinocchio as pin

    model: Any = robot.model
    data = model.createData()
    n = len(frames)
    vel, acc, tau = np.zeros((n, model.nv)), np.zeros((n, model.nv)), np.zeros((n, model.nv))
    for i, t in enumerate(frames.tolist()):
        vel[i] = pin.difference(model, qs[t - 1], qs[t + 1]) * (fps / 2.0)
        acc[i] = (pin.difference(model, qs[t], qs[t + 1]) + pin.difference(model, qs[t], qs[t - 1])) * fps**2
        tau[i] = pin.rnea(model, data, qs[t], vel[i], acc[i])
    return vel, acc, tau


@register
class JointTorque(BaseTerm):
    """``|τ_j| ≤ (1 − margin) effort_j`` at the joints that carry no foot (``RefineConfig.terms.torque``)."""

    name: ClassVar[str] = "joint_torque"
    needs: ClassVar[tuple[Quantity, ...]] = ()

    def _ratios(
        self, robot: RobotModel, problem: WindowProblem, qs: NDArray[np.float64]
    ) -> tuple[NDArray[np.int64], NDArray[np.float64], tuple[NDArray[np.float64], ...]]:
        """(M,) the free frames with both neighbours, (M, J) τ_j / effort_j there, and (v, a) there."""
        t_count = problem.num_frames
        frames = np.arange(1, max(t_count - 1, 1))
        frames = frames[~problem.fixed[frames]] if t_count >= 3 else frames[:0]
        cols, effort = upper_joints(robot)
        if not len(frames) or not len(cols):
            return frames, np.zeros((len(frames), len(cols))), ()
        vel, acc, tau = frame_torques(robot, qs, problem.fps, frames)
        return frames, tau[:, cols] / effort, (vel, acc)

    def rows(self, lin: Linearisation) -> tuple[RowBlock, ...]:
        """One block, the + rows then the − rows; ids: (M, 3) (frame, column in ``upper_joints``,
        sign: 0 for τ ≤ limit, 1 for −τ ≤ limit)."""
        import pinocchio as pin

        robot = lin.pts.robot
        if robot is None:
            return ()
        cfg = self.config.terms.torque
        problem = lin.problem
        nv = problem.nv
        frames, ratio, va = self._ratios(robot, problem, lin.qs)
        hot = np.abs(ratio) >= cfg.active_ratio
        if not hot.any():
            return ()
        cols, effort = upper_joints(robot)
        model: Any = robot.model
        data = model.createData()
        maps = _tangent_maps(lin.qs, nv)
        f = problem.fps
        r_all, c_all, v_all, ids, bound = [], [], [], [], []
        count = 0
        for i in np.flatnonzero(hot.any(axis=1)).tolist():
            t = int(frames[i])
            dq, dv, da = pin.computeRNEADerivatives(model, data, lin.qs[t], va[0][i], va[1][i])
            js = np.flatnonzero(hot[i])
            sel = cols[js]
            # Rows of ∂τ_j/∂u on frames t − 1, t, t + 1, then onto the increments (T_s).
            coef = [(-0.5 * f * dv[sel] + f**2 * da[sel]) @ maps[t - 1],
                    (dq[sel] - 2.0 * f**2 * da[sel]) @ maps[t],
                    (0.5 * f * dv[sel] + f**2 * da[sel]) @ maps[t + 1]]
            block = np.concatenate(coef, axis=1) / effort[js, None]  # (k, 3 nv), per unit of the limit
            k = len(js)
            frame_cols = ((t - 1) * nv + np.arange(3 * nv))
            for sign in (0, 1):
                s = 1.0 if sign == 0 else -1.0
                r_all.append(np.repeat(np.arange(count, count + k), 3 * nv))
                c_all.append(np.tile(frame_cols, k))
                v_all.append((s * block).ravel())  # J = −∂h/∂dx, h = 1 − margin − s τ/effort
                bound.append(1.0 - cfg.margin - s * ratio[i, js])
                ids.append(np.stack([np.full(k, t), js, np.full(k, sign)], axis=1))
                count += k
        jac = Triplets(np.concatenate(r_all), np.concatenate(c_all), np.concatenate(v_all))
        return (RowBlock(jac, count, np.concatenate(bound), "geometric", False, np.concatenate(ids)),)

    def bounds(self, lin: Linearisation, blocks: tuple[RowBlock, ...]) -> tuple[NDArray[np.float64], ...]:
        """``1 − margin ∓ τ_j / effort_j`` of the same rows at ``lin``'s iterate."""
        robot = lin.pts.robot
        out = []
        for b in blocks:
            assert robot is not None
            cols, effort = upper_joints(robot)
            t, js, sign = b.ids[:, 0], b.ids[:, 1], b.ids[:, 2]
            uniq, inv = np.unique(t, return_inverse=True)
            _, _, tau = frame_torques(robot, lin.qs, lin.problem.fps, uniq)
            ratio = tau[inv, cols[js]] / effort[js]
            out.append(1.0 - self.config.terms.torque.margin - np.where(sign == 0, 1.0, -1.0) * ratio)
        return tuple(out)

    def slacks(
        self, problem: WindowProblem, pts: RefinePoints, qs: NDArray[np.float64], kin: Kinematics
    ) -> NDArray[np.float64] | None:
        """(M J,) ``(1 − margin − |τ_j| / effort_j)·slack_scale`` on every free frame with both
        neighbours (the merit's units, ``TorqueConfig.slack_scale``)."""
        if pts.robot is None:
            return None
        cfg = self.config.terms.torque
        _, ratio, _ = self._ratios(pts.robot, problem, qs)
        return np.asarray((1.0 - cfg.margin - np.abs(ratio)).ravel() * cfg.slack_scale, dtype=np.float64)
