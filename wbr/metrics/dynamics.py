"""Dynamic consistency and joint torques of a trajectory (definitions: docs/design.md, "Metrics").

A kinematically feasible motion can still be one no robot can perform: the centroidal wrench it
needs (the rate of change of its linear and angular momentum, plus gravity) must come from contact
forces, pushing on the ground inside the friction cone. This module measures, per frame:

- the *dynamic residual* r: how far (in body weights) the wrench the motion needs is from the set
  of wrenches the ground can produce at the touching bodies' support points;
- the *joint torques* inverse dynamics needs once the least-norm contact forces producing that
  wrench are applied, against the URDF effort limits;
- the floating base's horizontal speed and the CoM's acceleration.

The check, exactly (``DynamicsConfig`` holds every threshold):

1. Stride the trajectory to about 30 fps: every k-th frame, k = max(1, round(fps / 30)), halves
   rounded up; f = fps / k is the strided rate. Frames below are strided frames.
2. Per frame t = 2 .. T' - 3 (the first and last two have no central difference of L):
   c = pinocchio's centre of mass, v[t] = difference(q[t-1], q[t+1])·f/2, L[t] = the angular part of
   ``computeCentroidalMomentum(model, data, q[t], v[t])`` (about the CoM, world axes),
   c̈ = (c[t+1] - 2 c[t] + c[t-1])·f², F = m (c̈ + g e_z), τ = (L[t+1] - L[t-1])·f/2.
3. Contact points: every body (pinocchio joint carrying collision geometry) whose lowest collision
   point (the ground metric's, ``lowest_points``) is at most 1 cm above z = 0 touches; its support
   points (the same points as the ground metric: every geometry's hull vertices, box corners, sphere
   centres, capsule and cylinder end centres, plus a cylinder's lowest rim point) are taken at that
   height: each point's (x, y) at the body's lowest-point height z, so a body's points lie in one
   horizontal plane (a tilted foot pushes on its footprint, not at its ankle).
4. Each point gets a force in the pyramid spanned by e1..e4 = (±μ, 0, 1), (0, ±μ, 1). A has one
   column per (point p, edge e): (e, (p - c) × e / h), h = max(c_z, 0.3 m); b = (F, τ / h).
   r = min over λ ≥ 0 of ‖A λ - b‖ / (m g); no point: r = ‖b‖ / (m g). The frame is dynamically
   consistent when r ≤ 0.1. The edges' length does not change r (λ absorbs it).
5. Cause of an inconsistent frame (``CAUSES``), the first of: *airborne*, nothing touches (the CoM
   is not in free fall); *force*, the force F alone is outside the friction cone (the ground would
   have to pull, or grip harder than μ): r computed on the force rows only (every point at the CoM)
   is over 0.1; *support*, F's line of action misses the support: r with τ = 0 is over 0.1, the
   CoM's acceleration alone needs a centre of pressure outside the touching points; *momentum*,
   otherwise: only the angular momentum rate τ = L̇ (the limbs' swing, the base's pitching) makes a
   moment the support cannot carry.

Cost. The non-negative least squares is Lawson and Hanson's (``scipy.optimize.nnls``'s algorithm) on
the implicit A: 6 rows, 4 columns per point (a G1 foot mesh has 1,235 hull vertices), at most about
6 active, so each step is one product A^T ρ and a least-squares solve on the few active columns,
warm-started from the previous frame's; tests check r against ``scipy.optimize.nnls`` on
the explicit A to 1e-9. Reducing each body's points to the vertices of their (x, y) convex hull would
give the same r exactly: for a fixed edge the column is affine in p, so the column of a convex
combination of points is that combination of their columns and the cone they span (whose distance
to b is r) is spanned by the extreme points' columns; with the implicit gradient it saves nothing,
so the metric keeps every point (and scipy's import, a quarter of a second, out of ``wbr solve``).

Joint torques: RNEA(q[t], v[t], a[t]) with v[t] as above and a[t] = (difference(q[t], q[t+1]) +
difference(q[t], q[t-1]))·f² (the second difference, both tangents at q[t]), minus J_c^T f_c, where
f_c are the least-norm 3-D forces at the contact points whose sum is F and whose moment about the CoM
is τ (not bounded by the friction cone, so that the torque check stays independent of the residual;
least squares where the points cannot make the moment, e.g. a single point). Ratios |τ_j| / effort_j
over the joints with a URDF effort limit (> 0).
"""

from __future__ import annotations

import math
from dataclasses import dataclass
from typing import Any

import numpy as np
from numpy.typing import NDArray

from wbr.metrics.geometry import LowestPoints, RobotGeometry
from wbr.metrics.kinematics import TrajectoryKinematics
from wbr.metrics.spec import TOUCH_HEIGHT_M
from wbr.robot.model import RobotModel

__all__ = [
    "CAUSES",
    "CAUSE_LABELS",
    "CAUSE_METRICS",
    "DEFAULT_DYNAMICS",
    "BodyPoints",
    "DynamicsAnalysis",
    "DynamicsConfig",
    "JointOverLimit",
    "analyse_dynamics",
    "angular_momentum_rate",
    "body_points",
    "centroidal_residual",
    "centroidal_velocities",
    "contact_points",
    "dynamics_metrics",
    "frame_cause",
    "friction_edges",
    "stride",
    "touching_bodies",
    "wrench_columns",
]


@dataclass(frozen=True)
class DynamicsConfig:
    """Every threshold of the dynamic-consistency and torque checks (one home; docs/design.md).

    Attributes:
        target_fps: the check runs at about this rate (frames per second): every k-th frame,
            k = max(1, round(fps / target_fps)), so a clip is judged on the same time step whatever
            its rate (a second difference at 120 fps amplifies frame-to-frame noise 16-fold).
        touch_height_m: a body touches when its lowest collision point is at most this high (m);
            the same 1 cm as the ground and contact metrics.
        friction: Coulomb coefficient μ of the linearised (4-edge pyramid) friction cone.
        min_com_height_m: moment rows are divided by h = max(c_z, this) (m), putting moments in
            force units (a moment over the CoM height is the horizontal force that makes it); the floor
            keeps a crouching or lying robot's moments from dominating the residual.
        consistent_residual: a frame is dynamically consistent when r is at most this (body weights).
        gravity_m_s2: g (m/s²).
    """

    target_fps: float = 30.0
    touch_height_m: float = TOUCH_HEIGHT_M
    friction: float = 0.7
    min_com_height_m: float = 0.3
    consistent_residual: float = 0.1
    gravity_m_s2: float = 9.81


DEFAULT_DYNAMICS = DynamicsConfig()

#: Why an inconsistent frame is (``DynamicsAnalysis.cause`` indexes this; step 5 of the module
#: docstring): nothing touches; the force is outside the friction cone; the force misses the
#: support; only the angular momentum rate does not fit.
CAUSES = ("airborne", "force", "support", "momentum")

#: The metric of each cause: the fraction of evaluated frames inconsistent for it.
CAUSE_METRICS = tuple(f"dyn_{c}_frac" for c in CAUSES)

#: Each cause in a few words, for the `wbr solve` summary.
CAUSE_LABELS = {"airborne": "nothing touching", "force": "force outside the friction cone",
                "support": "CoP outside the support", "momentum": "angular momentum rate"}


def stride(fps: float, target_fps: float = DEFAULT_DYNAMICS.target_fps) -> int:
    """k = max(1, round(fps / target_fps)), halves rounded up (45 fps -> 2, 120 fps -> 4)."""
    return max(1, math.floor(fps / target_fps + 0.5))


def friction_edges(mu: float) -> NDArray[np.float64]:
    """(4, 3) edges (μ, 0, 1), (-μ, 0, 1), (0, μ, 1), (0, -μ, 1) of the linearised friction cone."""
    return np.array([[mu, 0.0, 1.0], [-mu, 0.0, 1.0], [0.0, mu, 1.0], [0.0, -mu, 1.0]])


def _cross(a: NDArray[np.float64], b: NDArray[np.float64]) -> NDArray[np.float64]:
    """a × b over the last axis, broadcast (``np.cross`` costs tens of microseconds per call)."""
    a0, a1, a2 = a[..., 0], a[..., 1], a[..., 2]
    b0, b1, b2 = b[..., 0], b[..., 1], b[..., 2]
    return np.stack([a1 * b2 - a2 * b1, a2 * b0 - a0 * b2, a0 * b1 - a1 * b0], axis=-1)


def wrench_columns(
    points: NDArray[np.float64], com: NDArray[np.float64], h: float, mu: float
) -> NDArray[np.float64]:
    """(6, 4 n) matrix A: per contact point and cone edge e, (e, (p - c) × e / h).

    Args:
        points: (n, 3) contact points (m, world).
        com: (3,) centre of mass (m).
        h: moment scale (m), max(c_z, min_com_height_m).
        mu: friction coefficient.
    """
    edges = friction_edges(mu)
    arm = np.asarray(points, dtype=np.float64) - com  # (n, 3)
    moments = _cross(arm[:, None, :], edges[None, :, :]) / h  # (n, 4, 3)
    forces = np.broadcast_to(edges, moments.shape)
    return np.concatenate([forces, moments], axis=2).reshape(-1, 6).T


def centroidal_residual(
    points: NDArray[np.float64],
    com: NDArray[np.float64],
    force: NDArray[np.float64],
    torque: NDArray[np.float64],
    mass: float,
    config: DynamicsConfig = DEFAULT_DYNAMICS,
) -> float:
    """The dynamic residual r of one frame.

    Args:
        points: (n, 3) contact points (m, world; n may be 0).
        com: (3,) centre of mass (m).
        force: (3,) F = m (c̈ + g e_z), the force the contacts must provide (N).
        torque: (3,) τ = L̇, the moment about the CoM they must provide (N m).
        mass: m (kg).
        config: thresholds.

    Returns:
        min over λ ≥ 0 of ‖A λ - b‖ / (m g), b = (F, τ / h); ‖b‖ / (m g) without contact points.
    """
    return _residual(points, com, force, torque, mass, config)[0]


def _residual(
    points: NDArray[np.float64],
    com: NDArray[np.float64],
    force: NDArray[np.float64],
    torque: NDArray[np.float64],
    mass: float,
    config: DynamicsConfig,
    start: tuple[int, ...] = (),
) -> tuple[float, tuple[int, ...]]:
    """``centroidal_residual`` and the active columns at its optimum (``_nnls_residual``'s ``start``)."""
    h = max(float(com[2]), config.min_com_height_m)
    weight = mass * config.gravity_m_s2
    b = np.concatenate([force, np.asarray(torque) / h]) / weight  # body weights
    pts = np.asarray(points, dtype=np.float64)
    if len(pts) == 0:
        return float(np.linalg.norm(b)), ()
    rho, active = _nnls_residual(pts - com, b, h, config.friction, start)
    return float(np.linalg.norm(rho)), active


def frame_cause(
    points: NDArray[np.float64],
    com: NDArray[np.float64],
    force: NDArray[np.float64],
    mass: float,
    config: DynamicsConfig = DEFAULT_DYNAMICS,
) -> int:
    """The index in ``CAUSES`` of an inconsistent frame's cause (step 5 of the module docstring).

    Args:
        points: (n, 3) contact points (m, world; n may be 0).
        com: (3,) centre of mass (m).
        force: (3,) F = m (c̈ + g e_z) (N).
        mass: m (kg).
        config: thresholds.
    """
    pts = np.asarray(points, dtype=np.float64)
    if len(pts) == 0:
        return CAUSES.index("airborne")
    zero = np.zeros(3)
    # Every point at the CoM: no column has a moment, so this is F's distance from the friction cone.
    if _residual(np.asarray(com, dtype=np.float64)[None, :], com, force, zero, mass, config)[0] > config.consistent_residual:
        return CAUSES.index("force")
    if _residual(pts, com, force, zero, mass, config)[0] > config.consistent_residual:
        return CAUSES.index("support")
    return CAUSES.index("momentum")


def _nnls_residual(
    arm: NDArray[np.float64],
    b: NDArray[np.float64],
    h: float,
    mu: float,
    start: tuple[int, ...] = (),
    tol: float = 1e-14,
) -> tuple[NDArray[np.float64], tuple[int, ...]]:
    """ρ = b - A λ* (6,) at the optimum of min over λ ≥ 0 of ‖A λ - b‖, A = ``wrench_columns``, and the
    active columns of λ*.

    Lawson and Hanson's active-set algorithm (the one ``scipy.optimize.nnls`` implements), written
    for this shape: 6 rows and thousands of columns (4 per point; a G1 foot has 1,235 hull vertices)
    of which at most about 6 (the rank) are ever active, so each step costs one gradient A^T ρ and a
    least-squares solve on the active columns, never a factorisation of A. It stops when no column
    has a·ρ > tol, the optimality (KKT) condition of the whole problem, or when the entering column's
    weight comes out non-positive (its gradient is rounding error; adding it again would cycle).
    The tolerance is near rounding because a foot mesh's neighbouring vertices give nearly parallel
    columns: a gradient g on a column only ε outside the active span still lowers ‖ρ‖² by g²/ε².

    Args:
        arm: (n, 3) contact points relative to the CoM (m).
        b: (6,) the wrench to produce, (F, τ / h), in body weights.
        h: moment scale (m).
        mu: friction coefficient.
        start: active columns to start from (the previous frame's), less those whose least-squares
            weight is not positive; the search ends only at the optimum whatever the start, so it
            changes the number of steps, not the result.
        tol: optimality tolerance on a·ρ (body weights).
    """
    edges = friction_edges(mu)
    # Every column of A as a row, (4 n, 6): the edge and its moment about the CoM over h.
    moments = _cross(arm[:, None, :], edges[None, :, :]).reshape(-1, 3) / h
    rows = np.concatenate([np.tile(edges, (len(arm), 1)), moments], axis=1)
    passive: list[int] = []  # column index = point * 4 + edge
    x: NDArray[np.float64] = np.zeros(0)
    rho = b.copy()

    def fit(idx: list[int], exact: bool = False) -> NDArray[np.float64]:
        """Least squares of b on the columns ``idx`` (independent: Lawson-Hanson only adds a column
        with a positive gradient, which the previous fit's residual makes independent of the others);
        normal equations, or an SVD where ``exact`` or they are singular."""
        a = rows[idx]
        if len(idx) <= len(b) and not exact:
            try:
                return np.asarray(np.linalg.solve(a @ a.T, a @ b), dtype=np.float64)
            except np.linalg.LinAlgError:
                pass
        return np.asarray(np.linalg.lstsq(a.T, b, rcond=None)[0], dtype=np.float64)

    # Any set whose least-squares fit is strictly positive is a valid start: shrink ``start`` to one.
    trial = [c for c in start if c < len(rows)]
    while trial:
        z = fit(trial)
        if np.all(z > 0.0):
            passive, x = trial, z
            rho = b - x @ rows[passive]
            break
        del trial[int(np.argmin(z))]

    polished = False
    for _ in range(3 * len(rows) + 30):  # a bound Lawson-Hanson never reaches short of cycling
        flat = rows @ rho  # a·ρ of every column, (4 n,)
        if passive:
            flat[passive] = -np.inf
        j = int(np.argmax(flat))
        if flat[j] <= tol:
            if polished or not passive:
                break
            # Optimal by the normal equations' fit: refit with the SVD and check once more.
            polished = True
            z = fit(passive, exact=True)
            if np.all(z > 0.0):
                x = z
                rho = b - x @ rows[passive]
            continue
        polished = False
        passive.append(j)
        x = np.append(x, 0.0)
        z = fit(passive)
        if z[-1] <= 0.0:
            z = fit(passive, exact=True)
        if z[-1] <= 0.0:
            # In exact arithmetic the entering column's weight is positive; here its gradient is
            # rounding error, so the fit is already optimal (re-adding it would cycle).
            passive.pop()
            x = x[:-1]
            break
        while True:
            if np.all(z > 0.0):
                x = z
                break
            # Step from x towards z until the first passive variable reaches zero, and drop it.
            neg = z <= 0.0
            ratio = np.full(len(x), np.inf)
            ratio[neg] = np.divide(x[neg], x[neg] - z[neg], out=np.zeros(int(neg.sum())), where=x[neg] > z[neg])
            k = int(np.argmin(ratio))
            x = x + ratio[k] * (z - x)
            x[k] = 0.0
            keep = x > 0.0
            passive = [c for c, kept in zip(passive, keep) if kept]
            x = x[keep]
            if not passive:
                break
            z = fit(passive)
        rho = b - (x @ rows[passive] if passive else 0.0)
    return np.asarray(rho, dtype=np.float64), tuple(passive)


@dataclass(frozen=True)
class BodyPoints:
    """The support points of every body that carries collision geometry (built once per robot).

    Attributes:
        joints: (B,) pinocchio joint index of each body.
        names: (B,) a name per body: its link names joined by "+" (usually one link).
        shapes: per body, the indices of its geometries in ``RobotGeometry.shapes``.
        points: per body, (n_b, 3) body-fixed support points in the joint frame (m): its geometries'
            hull vertices, box corners, sphere centres and capsule and cylinder end centres.
        per_frame: per body, the indices of its cylinders, whose lowest point (on a rim, not at a
            fixed body point) is added on every frame from ``LowestPoints``.
    """

    joints: tuple[int, ...]
    names: tuple[str, ...]
    shapes: tuple[tuple[int, ...], ...]
    points: tuple[NDArray[np.float64], ...]
    per_frame: tuple[tuple[int, ...], ...]


def _shape_points(shape: Any) -> NDArray[np.float64]:
    """Body-fixed support points of one ``Shape``, in its joint frame (m).

    A sphere's or capsule's lowest point lies below its centre or on the segment between its end
    centres, so in the ground plane it is one of these points or a convex combination of them.
    """
    if shape.kind == "convex":
        local = shape.vertices
    elif shape.kind == "box":
        signs = np.array([[sx, sy, sz] for sx in (-1, 1) for sy in (-1, 1) for sz in (-1, 1)], dtype=float)
        local = signs * shape.half_sides
    elif shape.kind == "sphere":
        local = np.zeros((1, 3))
    else:  # capsule, cylinder
        local = np.array([[0.0, 0.0, shape.half_length], [0.0, 0.0, -shape.half_length]])
    return np.asarray(shape.to_joint(local), dtype=np.float64)


_BODY_CACHE: dict[int, tuple[RobotGeometry, BodyPoints]] = {}


def body_points(geom: RobotGeometry) -> BodyPoints:
    """The ``BodyPoints`` of a robot's geometry, built once per geometry object and cached."""
    hit = _BODY_CACHE.get(id(geom))
    if hit is not None and hit[0] is geom:
        return hit[1]
    by_joint: dict[int, list[int]] = {}
    for i, s in enumerate(geom.shapes):
        by_joint.setdefault(s.joint, []).append(i)
    joints = tuple(sorted(by_joint))
    names, shapes, points, per_frame = [], [], [], []
    for j in joints:
        members = tuple(by_joint[j])
        links = list(dict.fromkeys(geom.shapes[i].link for i in members))
        names.append("+".join(links))
        shapes.append(members)
        points.append(np.concatenate([_shape_points(geom.shapes[i]) for i in members]))
        per_frame.append(tuple(i for i in members if geom.shapes[i].kind == "cylinder"))
    out = BodyPoints(joints, tuple(names), tuple(shapes), tuple(points), tuple(per_frame))
    _BODY_CACHE[id(geom)] = (geom, out)
    return out


@dataclass(frozen=True)
class JointOverLimit:
    """A joint whose torque exceeds its URDF effort limit on some evaluated frame.

    Attributes:
        joint: joint name.
        max_ratio: largest |τ| / effort over the evaluated frames.
        frames: original-trajectory indices of the frames where |τ| > effort.
    """

    joint: str
    max_ratio: float
    frames: tuple[int, ...]


@dataclass(frozen=True)
class DynamicsAnalysis:
    """Per-frame dynamics of a trajectory on its strided (about 30 fps) frames.

    Attributes:
        frames: (T',) index of each strided frame in the original trajectory.
        fps: the strided frame rate f (frames per second).
        evaluated: (T',) bool, frames with every central difference (all but the first and last two).
        residual: (T',) dynamic residual r (body weights; NaN where not evaluated).
        root_speed_m_s: (T',) horizontal floating-base speed, central difference (m/s; NaN where not
            evaluated).
        com_acc_g: (T',) ‖c̈‖ / g (NaN where not evaluated).
        touching: (T', B) bool, body b's lowest point is at most ``touch_height_m`` high.
        body_names: (B,) the bodies of ``touching`` (``BodyPoints.names``).
        torque_nm: (T', n) joint torques (N m, or N for prismatic joints) inverse dynamics needs with
            the least-norm contact forces (NaN where not evaluated).
        torque_ratio: (T', n) |τ_j| / effort_j per actuated joint (NaN where not evaluated or the joint
            has no effort limit).
        joint_names: (n,) actuated joint names, columns of ``torque_ratio``.
        config: the thresholds used.
        base_residual: (T', 6) what the contact forces leave of the floating base's generalised force
            (base frame; N, N m): zero up to the difference between the centroidal finite
            differences and RNEA's, a consistency check of the two (NaN where not evaluated).
        cause: (T',) int8, the index in ``CAUSES`` of an inconsistent frame's cause; -1 on
            consistent and unevaluated frames.
    """

    frames: NDArray[np.int64]
    fps: float
    evaluated: NDArray[np.bool_]
    residual: NDArray[np.float64]
    root_speed_m_s: NDArray[np.float64]
    com_acc_g: NDArray[np.float64]
    touching: NDArray[np.bool_]
    body_names: tuple[str, ...]
    torque_nm: NDArray[np.float64]
    torque_ratio: NDArray[np.float64]
    joint_names: tuple[str, ...]
    config: DynamicsConfig
    base_residual: NDArray[np.float64]
    cause: NDArray[np.int8]

    @property
    def consistent(self) -> NDArray[np.bool_]:
        """(T',) bool, evaluated frames with r ≤ ``consistent_residual``."""
        return self.evaluated & (np.nan_to_num(self.residual, nan=np.inf) <= self.config.consistent_residual)

    @property
    def frame_torque_ratio(self) -> NDArray[np.float64]:
        """(T',) largest torque ratio over the joints (NaN where not evaluated or no joint has a limit)."""
        out = np.full(len(self.frames), np.nan)
        rows = self.torque_ratio[self.evaluated]
        finite = np.isfinite(rows)
        best = np.where(finite, rows, -np.inf).max(axis=1, initial=-np.inf)
        out[self.evaluated] = np.where(finite.any(axis=1), best, np.nan)
        return out

    def max_ratio_per_joint(self) -> dict[str, float]:
        """Joint name -> largest |τ| / effort over the evaluated frames (NaN: no limit or no frame)."""
        rows = self.torque_ratio[self.evaluated]
        out = {}
        for j, name in enumerate(self.joint_names):
            col = rows[:, j]
            col = col[np.isfinite(col)]
            out[name] = float(col.max()) if col.size else float("nan")
        return out

    def joints_over_limit(self) -> tuple[JointOverLimit, ...]:
        """The joints whose torque exceeds the URDF effort limit, worst first."""
        ratio = np.nan_to_num(self.torque_ratio, nan=0.0)
        out = []
        for j, name in enumerate(self.joint_names):
            over = np.flatnonzero(ratio[:, j] > 1.0)
            if over.size:
                out.append(JointOverLimit(name, float(ratio[:, j].max()), tuple(int(self.frames[k]) for k in over)))
        return tuple(sorted(out, key=lambda o: -o.max_ratio))


def touching_bodies(
    bodies: BodyPoints, low: LowestPoints, frames: NDArray[np.int64], height: float
) -> tuple[NDArray[np.bool_], NDArray[np.float64]]:
    """Which bodies touch on the given frames.

    Args:
        bodies: the robot's bodies (``body_points``).
        low: lowest point of every geometry on every frame.
        frames: (T',) frame indices.
        height: touch height (m).

    Returns:
        (T', B) bool, the body's lowest point is at most ``height`` high, and (T', B) that lowest
        point's height (m).
    """
    zf = low.z[frames]
    z = np.stack([zf[:, list(s)].min(axis=1) for s in bodies.shapes], axis=1)
    return z <= height, z


def contact_points(
    bodies: BodyPoints,
    kin: TrajectoryKinematics,
    low: LowestPoints,
    frame: int,
    touching: NDArray[np.bool_],
    heights: NDArray[np.float64],
) -> tuple[NDArray[np.float64], NDArray[np.int64]]:
    """The contact points of one frame (an index into the trajectory) and the body of each.

    Args:
        bodies: the robot's bodies.
        kin: forward kinematics of the trajectory.
        low: lowest points (cylinders' rim points).
        frame: trajectory frame index.
        touching: (B,) which bodies touch (``touching_bodies``).
        heights: (B,) each body's lowest-point height (m).

    Returns:
        (k, 3) points (each touching body's support points: their (x, y), at its lowest-point
        height; m) and (k,) the index into ``bodies`` of each point's body.
    """
    pts, owner = [], []
    for b in np.flatnonzero(touching):
        j = bodies.joints[b]
        rot, pos = kin.joint_rot[frame, j], kin.joint_pos[frame, j]
        local = bodies.points[b]
        if bodies.per_frame[b]:
            local = np.concatenate([local, low.local[frame, list(bodies.per_frame[b])]])
        world = local @ rot.T + pos
        world[:, 2] = heights[b]
        pts.append(world)
        owner.append(np.full(len(world), b))
    if not pts:
        return np.zeros((0, 3)), np.zeros(0, dtype=np.int64)
    return np.concatenate(pts), np.concatenate(owner)


def _least_norm_forces(
    points: NDArray[np.float64], com: NDArray[np.float64], force: NDArray[np.float64], torque: NDArray[np.float64]
) -> NDArray[np.float64]:
    """(k, 3) the least-norm point forces (N) whose sum is ``force`` and moment about ``com`` is ``torque``.

    With G the (6, 3k) map from point forces to (sum, moment), f = G^T (G G^T)^+ w: the least-norm
    least-squares solution (exact where G has rank 6, i.e. three points not on one line). Row block i
    of G^T y is y_F + y_M × a_i (a_i = p_i - c), so neither G nor its pseudo-inverse is formed.
    """
    arm = points - com  # (k, 3)
    k = len(arm)
    s = arm.sum(axis=0)
    # G G^T = [[k I, -[s]x], [[s]x, sum_i [a_i]x [a_i]x^T]], [a]x [a]x^T = |a|^2 I - a a^T.
    gg = np.zeros((6, 6))
    gg[:3, :3] = k * np.eye(3)
    sx = np.array([[0.0, -s[2], s[1]], [s[2], 0.0, -s[0]], [-s[1], s[0], 0.0]])
    gg[:3, 3:] = -sx
    gg[3:, :3] = sx
    gg[3:, 3:] = np.sum(arm * arm) * np.eye(3) - arm.T @ arm
    w, vec = np.linalg.eigh(gg)
    keep = w > 1e-10 * max(float(w[-1]), 1e-300)
    y = vec[:, keep] @ ((vec[:, keep].T @ np.concatenate([force, torque])) / w[keep])
    return np.asarray(y[:3] + _cross(y[3:], arm), dtype=np.float64)


def centroidal_velocities(
    robot: RobotModel, qs: NDArray[np.float64], fps: float
) -> tuple[NDArray[np.float64], NDArray[np.float64]]:
    """Step 2's v[t] = difference(q[t-1], q[t+1])·f/2 (T, nv) and L[t] (T, 3), the angular part of
    pinocchio's centroidal momentum about the CoM (N m s), on frames 1 .. T-2 (zeros at the ends).

    Args:
        robot: the robot.
        qs: (T, nq) configurations at ``fps`` frames per second.
    """
    import pinocchio as pin

    model: Any = robot.model
    data = model.createData()
    n = len(qs)
    vel = np.zeros((n, model.nv))
    ang = np.zeros((n, 3))
    for t in range(1, n - 1):
        vel[t] = pin.difference(model, qs[t - 1], qs[t + 1]) * (fps / 2.0)
        ang[t] = np.asarray(pin.computeCentroidalMomentum(model, data, qs[t], vel[t]).angular)
    return vel, ang


def angular_momentum_rate(ang: NDArray[np.float64], fps: float) -> NDArray[np.float64]:
    """τ = L̇[t] = (L[t+1] − L[t-1])·f/2 (T, 3) (N m) from ``centroidal_velocities``' L, on frames
    2 .. T-3 (zeros elsewhere: their L has no neighbour on one side)."""
    out = np.zeros_like(ang)
    if len(ang) >= 5:
        out[2:-2] = (ang[3:-1] - ang[1:-3]) * (fps / 2.0)
    return out


def analyse_dynamics(
    robot: RobotModel,
    geom: RobotGeometry,
    kin: TrajectoryKinematics,
    low: LowestPoints,
    config: DynamicsConfig = DEFAULT_DYNAMICS,
) -> DynamicsAnalysis:
    """Dynamic residual, torque ratios, root speed and CoM acceleration on the strided frames.

    Args:
        robot: the robot (pinocchio model, effort limits).
        geom: its collision geometry (``robot_geometry``).
        kin: forward kinematics of the whole trajectory (reused: CoM, joint placements).
        low: lowest point of every geometry on every frame (reused: which bodies touch).
        config: thresholds.
    """
    import pinocchio as pin

    model: Any = robot.model
    data = model.createData()
    bodies = body_points(geom)
    k = stride(kin.fps, config.target_fps)
    frames = np.arange(0, kin.num_frames, k, dtype=np.int64)
    n = len(frames)
    f = kin.fps / k
    g = config.gravity_m_s2
    mass = float(pin.computeTotalMass(model))
    qs, com = kin.qs[frames], kin.com[frames]
    touching, heights = touching_bodies(bodies, low, frames, config.touch_height_m)
    effort = np.asarray(model.effortLimit[6:], dtype=np.float64)
    nj = len(effort)

    evaluated = np.zeros(n, dtype=bool)
    evaluated[2:n - 2] = True
    residual = np.full(n, np.nan)
    root_speed = np.full(n, np.nan)
    com_acc = np.full(n, np.nan)
    ratio = np.full((n, nj), np.nan)
    torque = np.full((n, nj), np.nan)
    base = np.full((n, 6), np.nan)
    cause = np.full(n, -1, dtype=np.int8)
    if n < 5:
        return DynamicsAnalysis(frames, f, evaluated, residual, root_speed, com_acc, touching, bodies.names,
                                torque, ratio, robot.joint_names, config, base, cause)

    # v and L on frames 1 .. n-2; a on the same frames (the torque check uses 2 .. n-3).
    vel, ang = centroidal_velocities(robot, qs, f)
    acc = np.zeros((n, model.nv))
    for t in range(1, n - 1):
        # Both tangents at q[t], so the floating base's second difference is taken in one frame.
        acc[t] = (pin.difference(model, qs[t], qs[t + 1]) + pin.difference(model, qs[t], qs[t - 1])) * f**2

    inner = np.arange(2, n - 2)
    cdd = (com[inner + 1] - 2.0 * com[inner] + com[inner - 1]) * f**2
    tau_c = angular_momentum_rate(ang, f)[inner]
    force = mass * (cdd + np.array([0.0, 0.0, g]))
    com_acc[inner] = np.linalg.norm(cdd, axis=1) / g
    root_speed[inner] = np.linalg.norm(qs[inner + 1, :2] - qs[inner - 1, :2], axis=1) * (f / 2.0)
    limited = effort > 0
    active: tuple[int, ...] = ()
    for i, t in enumerate(inner.tolist()):
        pts, owner = contact_points(bodies, kin, low, int(frames[t]), touching[t], heights[t])
        same_contacts = bool(np.array_equal(touching[t], touching[t - 1]))
        residual[t], active = _residual(pts, com[t], force[i], tau_c[i], mass, config,
                                        active if same_contacts else ())
        if residual[t] > config.consistent_residual:
            cause[t] = frame_cause(pts, com[t], force[i], mass, config)
        tau = np.array(pin.rnea(model, data, qs[t], vel[t], acc[t]), dtype=np.float64)
        if len(pts):
            fc = _least_norm_forces(pts, com[t], force[i], tau_c[i])
            pin.computeJointJacobians(model, data, qs[t])
            for b in np.unique(owner):
                mine = owner == b
                j = bodies.joints[b]
                origin = kin.joint_pos[frames[t], j]
                wrench = np.concatenate([fc[mine].sum(axis=0), _cross(pts[mine] - origin, fc[mine]).sum(axis=0)])
                jac = pin.getJointJacobian(model, data, j, pin.ReferenceFrame.LOCAL_WORLD_ALIGNED)
                tau -= jac.T @ wrench
        torque[t] = tau[6:]
        base[t] = tau[:6]
        ratio[t, limited] = np.abs(tau[6:][limited]) / effort[limited]
    return DynamicsAnalysis(frames, f, evaluated, residual, root_speed, com_acc, touching, bodies.names,
                            torque, ratio, robot.joint_names, config, base, cause)


def dynamics_metrics(an: DynamicsAnalysis) -> dict[str, float]:
    """The dynamics metrics of ``wbr.metrics.spec`` over the evaluated frames (NaN when there are none).

    Returns:
        ``dyn_consistent_frac`` (fraction with r ≤ 0.1), the fraction inconsistent for each cause
        (``CAUSE_METRICS``: ``dyn_airborne_frac`` ...), ``dyn_residual_median``, ``dyn_residual_p95``
        (body weights), ``root_speed_max_m_s``, ``com_acc_max_g``, ``torque_max_ratio`` (largest
        |τ| / effort over frames and joints) and ``torque_over_frac`` (fraction of frames with any
        ratio > 1).
    """
    keys = ("dyn_consistent_frac", *CAUSE_METRICS, "dyn_residual_median", "dyn_residual_p95", "root_speed_max_m_s",
            "com_acc_max_g", "torque_max_ratio", "torque_over_frac")
    ev = an.evaluated
    if not ev.any():
        return {key: float("nan") for key in keys}
    r = an.residual[ev]
    per_frame = an.frame_torque_ratio[ev]
    per_frame = per_frame[np.isfinite(per_frame)]  # empty when the URDF gives no effort limit
    return {
        "dyn_consistent_frac": float(np.mean(an.consistent[ev])),
        **{key: float(np.mean(an.cause[ev] == c)) for c, key in enumerate(CAUSE_METRICS)},
        "dyn_residual_median": float(np.median(r)),
        "dyn_residual_p95": float(np.percentile(r, 95)),
        "root_speed_max_m_s": float(np.max(an.root_speed_m_s[ev])),
        "com_acc_max_g": float(np.max(an.com_acc_g[ev])),
        "torque_max_ratio": float(np.max(per_frame)) if per_frame.size else float("nan"),
        "torque_over_frac": float(np.mean(per_frame > 1.0)) if per_frame.size else float("nan"),
    }
