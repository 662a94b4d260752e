"""A whole-clip centre-of-mass plan whose zero-moment point stays over the planned support.

The ``zmp`` balance mode. Bounding the ZMP frame by frame (greedily) lets the CoM run away like
an inverted pendulum: each frame can only keep its own ZMP inside the support, by accelerating
further. Planned over the whole clip at once the problem is a small convex QP (the cart-table
model: ZMP p = c − (h/g)·c̈ is linear in the CoM path c for known heights h):

    minimise   Σ_t |c_t − r_t|²  +  w Σ_t |τ² c̈_t|²
    subject to p_t inside the support polygon of frame t, shrunk by a margin (a foot in contact),
               c̈_t = 0 (no foot in contact: in flight the CoM moves ballistically),
               c_0 = the robot's CoM at the first frame,

with r the CoM the robot would have at the prior's targets (``target_com``) and τ a time scale
(``PlanConfig.smoothing_s``) that makes the weight independent of the frame rate. The support
polygons are those of the contact plan: each contact's sole rectangle at its planned landing pose.
A frame with no foot in contact but a body target (a hand, a knee) near the ground is no flight:
it gets no row (``grounded``). The per-frame solver then keeps the robot's CoM within
``PlanConfig.box_m`` of the plan (hard),
which is what carries the human's weight shifts onto the robot without lurching over the feet.
The box is 10 µm: the ZMP is the CoM less (h/g)·c̈, and at 30 fps a CoM wandering by 0.1 mm from
one frame to the next already moves it by centimetres (h/g·fps² ≈ 80). Where the robot cannot
follow, ``ComPlanner.replan`` plans the next seconds again from where it is.
"""

from __future__ import annotations

import logging
from dataclasses import dataclass

import numpy as np
import scipy.sparse as sp
from numpy.typing import NDArray

from wbr.qp import new_osqp
from wbr.robot.model import RobotModel
from wbr.robot.typing import PinModel
from wbr.skeleton import JOINT_INDEX

log = logging.getLogger(__name__)

GRAVITY = 9.81


@dataclass(frozen=True)
class PlanConfig:
    """Options of the CoM plan.

    Attributes:
        margin_m: the ZMP keeps this far inside each support polygon (m).
        smoothing_s: time scale τ of the acceleration penalty (s); larger is smoother.
        smoothing_weight: weight w of the acceleration penalty against tracking the reference.
        box_m: half-size of the square around the planned CoM that the per-frame solver keeps
            the robot's CoM in (m).
        max_iter: OSQP iteration limit.
    """

    margin_m: float = 0.01
    smoothing_s: float = 0.1
    smoothing_weight: float = 0.1
    box_m: float = 1e-5
    max_iter: int = 20000


def com_weights(robot: RobotModel) -> tuple[NDArray[np.float64], NDArray[np.float64]]:
    """The robot's mass lumped onto its 18 keypoints, and what that leaves out.

    Each body's mass goes to the keypoint nearest to its centre of mass in the nominal pose.

    Returns:
        (18,) weights summing to 1, and (3,) the CoM minus the weighted keypoints in the nominal
        pose, expressed in the pelvis heading frame (x forward, z up; metres).
    """
    import pinocchio as pin

    from wbr.robot.kinematics import rest_keypoints

    model: PinModel = robot.model
    data = model.createData()
    q = robot.q_nominal
    pin.forwardKinematics(model, data, q)
    com = np.asarray(pin.centerOfMass(model, data, q))
    kp = rest_keypoints(robot)
    weights = np.zeros(len(kp))
    for j in range(1, model.njoints):
        inertia = model.inertias[j]
        if inertia.mass <= 0:
            continue
        c = np.asarray(data.oMi[j].act(inertia.lever))
        weights[int(np.argmin(np.linalg.norm(kp - c, axis=1)))] += inertia.mass
    weights /= weights.sum()
    heading = _heading(kp[None])[0]
    residual = heading.T @ (com - weights @ kp)
    return weights, residual


def _heading(kps: NDArray[np.float64]) -> NDArray[np.float64]:
    """(T, 3, 3) yaw rotations of the pelvis (x forward: left hip to right hip turned by 90°)."""
    j = JOINT_INDEX
    lateral = kps[:, j["left_hip"], :2] - kps[:, j["right_hip"], :2]
    yaw = np.arctan2(lateral[:, 1], lateral[:, 0]) - np.pi / 2.0
    c, s = np.cos(yaw), np.sin(yaw)
    out = np.zeros((len(kps), 3, 3))
    out[:, 0, 0], out[:, 0, 1], out[:, 1, 0], out[:, 1, 1], out[:, 2, 2] = c, -s, s, c, 1.0
    return out


def target_com(robot: RobotModel, targets: NDArray[np.float64]) -> NDArray[np.float64]:
    """(T, 3) the robot's CoM were it at the keypoint targets (T, 18, 3), estimated (m)."""
    weights, residual = com_weights(robot)
    return np.einsum("k,tkd->td", weights, targets) + _heading(targets) @ residual


#: A frame with no foot in contact is a flight only if every target keypoint but the feet's is
#: this high (m).
FLIGHT_CLEARANCE_M = 0.15

#: The feet's keypoints (a swing foot skims the ground in a run's flight).
_FEET = [JOINT_INDEX[n] for n in ("left_ankle", "left_toe", "right_ankle", "right_toe")]


def grounded(targets: NDArray[np.float64]) -> NDArray[np.bool_]:
    """(T,) bool: a keypoint target (T, 18, 3) other than the feet's is within
    ``FLIGHT_CLEARANCE_M`` of the ground (hands, knees: with no foot in contact, the frame is
    not a flight)."""
    body = np.delete(targets[:, :, 2], _FEET, axis=1)
    return np.min(body, axis=1) < FLIGHT_CLEARANCE_M


def _inward_edges(polygon: NDArray[np.float64]) -> tuple[NDArray[np.float64], NDArray[np.float64]]:
    """(E, 2) inward unit normals and (E,) offsets of a convex polygon (any winding): n·p ≥ d inside."""
    pts = np.asarray(polygon, dtype=float)
    centre = pts.mean(axis=0)
    edge = np.roll(pts, -1, axis=0) - pts
    normal = np.stack([-edge[:, 1], edge[:, 0]], axis=1)
    length = np.linalg.norm(normal, axis=1)
    keep = length > 1e-9
    normal, pts = normal[keep] / length[keep, None], pts[keep]
    flip = np.einsum("ij,ij->i", normal, centre - pts) < 0
    normal[flip] *= -1.0
    return normal, np.einsum("ij,ij->i", normal, pts)


def plan_com(
    reference: NDArray[np.float64],
    supports: list[NDArray[np.float64] | None],
    fps: float,
    start: NDArray[np.float64],
    config: PlanConfig | None = None,
    end: NDArray[np.float64] | None = None,
    free: NDArray[np.bool_] | None = None,
) -> NDArray[np.float64] | None:
    """The CoM path (T, 2) of the module docstring's QP, or None if OSQP finds none.

    Args:
        reference: (T, 3) the reference CoM r (its heights are the cart-table heights h; m).
        supports: per frame, the (N, 2) support polygon of the feet in contact, or None in flight.
        fps: frame rate (frames per second).
        start: (2,) the CoM at frame 0, or (h, 2) at frames 0..h-1 (m; two frames fix the
            velocity too: a re-plan from where the robot is).
        config: plan options.
        end: (m, 2) the CoM at the last m frames (m; a re-plan joining the plan it replaces), or None.
        free: (T,) bool, frames with no foot in contact that are not flights either (a hand or a
            knee on the ground carries the body): no row at all there. None: every frame with
            no support is a flight.
    """
    cfg = config or PlanConfig()
    n = len(reference)
    head = np.atleast_2d(np.asarray(start, dtype=float))[:, :2]
    tail = np.zeros((0, 2)) if end is None else np.atleast_2d(np.asarray(end, dtype=float))[:, :2]
    if n < 3 or len(head) + len(tail) >= n:
        out = np.repeat(head[-1:], n, axis=0)
        out[: min(n, len(head))] = head[:n]
        return out
    # Variables: x = (c_0x, c_0y, c_1x, c_1y, ...).
    d2 = sp.diags([np.ones(n - 2), -2.0 * np.ones(n - 2), np.ones(n - 2)], [0, 1, 2], shape=(n - 2, n)) * fps**2
    acc = sp.kron(d2, sp.eye(2), format="csc")  # (2(n-2), 2n): c̈ at frames 1..n-2
    w_acc = cfg.smoothing_weight * cfg.smoothing_s**4
    p_mat = sp.eye(2 * n, format="csc") + w_acc * (acc.T @ acc)
    q = -reference[:, :2].reshape(-1)
    rows, lower, upper = [], [], []
    # The first (and last) frames fixed.
    fixed = list(range(len(head))) + list(range(n - len(tail), n))
    values = np.concatenate([head, tail]).reshape(-1)
    cols = np.array([[2 * f, 2 * f + 1] for f in fixed]).reshape(-1)
    rows.append(sp.csr_matrix((np.ones(len(cols)), (np.arange(len(cols)), cols)), shape=(len(cols), 2 * n)))
    lower.append(values)
    upper.append(values)
    k = np.clip(reference[:, 2], 0.1, None) / GRAVITY
    zmp_rows, zmp_low = [], []
    edges: dict[bytes, tuple[NDArray[np.float64], NDArray[np.float64]]] = {}
    flight = []
    for t in range(1, n - 1):
        poly = supports[t]
        if poly is None:
            if free is None or not free[t]:
                flight.append(t - 1)
            continue
        key = np.asarray(poly).tobytes()  # a contact run repeats its polygon
        if key not in edges:
            edges[key] = _inward_edges(poly)
        normal, offset = edges[key]
        for nv, dv in zip(normal, offset):
            # n·(c_t − k_t c̈_t) ≥ d + margin
            row = np.zeros(6)
            cols = np.array([2 * (t - 1), 2 * (t - 1) + 1, 2 * t, 2 * t + 1, 2 * (t + 1), 2 * (t + 1) + 1])
            a = -k[t] * fps**2
            row[:] = [a * nv[0], a * nv[1], (1.0 - 2.0 * a) * nv[0], (1.0 - 2.0 * a) * nv[1], a * nv[0], a * nv[1]]
            zmp_rows.append((cols, row))
            zmp_low.append(dv + cfg.margin_m)
    if zmp_rows:
        r_idx = np.repeat(np.arange(len(zmp_rows)), 6)
        c_idx = np.concatenate([c for c, _ in zmp_rows])
        vals = np.concatenate([v for _, v in zmp_rows])
        rows.append(sp.csr_matrix((vals, (r_idx, c_idx)), shape=(len(zmp_rows), 2 * n)))
        lower.append(np.asarray(zmp_low))
        upper.append(np.full(len(zmp_rows), np.inf))
    if flight:
        sel = np.concatenate([[2 * f, 2 * f + 1] for f in flight])
        rows.append(acc[sel] / fps**2)
        lower.append(np.zeros(len(sel)))
        upper.append(np.zeros(len(sel)))
    a_mat = sp.vstack(rows, format="csc")
    solver = new_osqp()
    solver.setup(
        sp.triu(p_mat, format="csc"), q, a_mat, np.concatenate(lower), np.concatenate(upper),
        verbose=False, max_iter=cfg.max_iter, eps_abs=1e-5, eps_rel=1e-5, polish=True,
    )
    res = solver.solve()
    status = str(getattr(res.info, "status", "")).lower()
    if res.x is None or status not in ("solved", "solved inaccurate") or not np.all(np.isfinite(res.x)):
        log.debug("CoM plan over %d frames: OSQP returned %r", n, status)
        return None
    return np.asarray(res.x, dtype=float).reshape(n, 2)


class ComPlanner:
    """The zmp mode's plan for one clip, and its re-plans from where the robot is.

    Args:
        robot: the robot model.
        targets: (T, 18, 3) the prior's keypoint targets (m).
        supports: per frame, the planned support polygon (N, 2), None with no foot in contact.
        contacts: (T, 2) bool, the planned contacts.
        fps: frame rate (frames per second).
        config: plan options.
    """

    #: A re-plan covers this many seconds after the frame that left the plan.
    replan_s = 3.0

    def __init__(
        self,
        robot: RobotModel,
        targets: NDArray[np.float64],
        supports: list[NDArray[np.float64] | None],
        contacts: NDArray[np.bool_],
        fps: float,
        config: PlanConfig,
    ) -> None:
        self.config = config
        self._fps = fps
        self._reference = target_com(robot, targets)
        self._supports = supports
        self._contacts = np.asarray(contacts, dtype=bool)
        self._free = grounded(targets)

    def plan(self, start: NDArray[np.float64]) -> NDArray[np.float64] | None:
        """The whole clip's plan (T, 2) from the CoM ``start`` (2,) at frame 0, or None."""
        return plan_com(self._reference, self._supports, self._fps, start, self.config, free=self._free)

    def replan(
        self, plan: NDArray[np.float64], t: int, start: NDArray[np.float64], actual: NDArray[np.float64] | None
    ) -> NDArray[np.float64] | None:
        """``plan`` (T, 2) re-planned from the robot's CoM ``start`` (2,) at frame ``t``, or None.

        A robot that cannot follow (an ankle at its limit, the CoM bound relaxed) would otherwise
        fall further and further behind a plan that moves on. The next ``replan_s`` seconds are planned again, on ``actual`` (N, 2), the planted
        feet's support polygon, while the current contacts last, joining the old plan at the
        window's end (position and velocity). The start fixes the position only: the robot's
        velocity, off the plan, can make the ZMP rows infeasible.
        """
        n = len(plan)
        lo, hi = t, min(n, t + 1 + round(self.replan_s * self._fps))
        if hi - lo < 6:
            return None
        supports = list(self._supports[lo:hi])
        if actual is not None and len(actual) >= 3:
            for k in range(1, hi - lo):  # the current contacts' frames: their actual poses
                if not np.array_equal(self._contacts[lo + k], self._contacts[t]):
                    break
                supports[k] = np.asarray(actual)
        tail = plan[hi - 2 : hi] if hi < n else None
        new = plan_com(self._reference[lo:hi], supports, self._fps, start, self.config, end=tail, free=self._free[lo:hi])
        if new is None:
            return None
        out = plan.copy()
        out[lo:hi] = new
        return out
