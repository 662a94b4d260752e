"""True (nonlinear) cost and constraint slacks of a ``WindowProblem`` at given configurations.

The SQP's merit, the NLP's comparison and the tests all use these, so every method is judged on
the same definitions.
"""

from __future__ import annotations

from collections.abc import Sequence
from dataclasses import dataclass, field
from typing import TYPE_CHECKING

import numpy as np
from numpy.typing import NDArray

from wbr.refine.kinematics import Kinematics, RefinePoints, base_rotations
from wbr.refine.problem import WindowProblem, foot_residuals, smoothing_matrix

if TYPE_CHECKING:
    from wbr.refine.term import Term


@dataclass(frozen=True)
class CostTerms:
    """The refinement cost (per frame, averaged over the window) and its parts."""

    tracking: float
    proximity: float
    smoothness: float

    @property
    def total(self) -> float:
        """Sum of the parts."""
        return self.tracking + self.proximity + self.smoothness


@dataclass(frozen=True)
class Slacks:
    """Constraint slacks (≥ 0 when satisfied; units of each constraint) of a window.

    Attributes:
        lower: (T, n) θ − lower (rad).
        upper: (T, n) upper − θ (rad).
        velocity: (T-1, n) v_max − |Δθ|·fps (rad/s).
        acceleration: (T-2, n) a_max − |Δ²θ|·fps² at the middle frame (rad/s²).
        ground: (T, P) height above the ground margin of each constrained point (m); +inf where
            the point is not constrained (rigidly on a foot in contact); then one column per
            ground repair row (its lowest point's height above its bound, +inf on other frames).
        balance: (T, E) b − a·c of each support-polygon edge (m): the CoM's ground projection's
            distance inside each edge (loosened to the per-frame solution); +inf where unused.
        self_collision: (T, M) capsule-pair distance above its allowed minimum (m).
        contact_pos: (T, 2) contact position error (m), 0 where not in contact.
        contact_rot: (T, 2) contact orientation error (rad), 0 where not in contact.
        free: (T,) frames that are not fixed history.
        fps: frame rate (velocity and acceleration violations are weighed per frame: /fps, /fps²).
        extra: the slacks of the configured terms beyond the default families (``Term.slacks``:
            free frames only, m or rad), one array per term that has any.
    """

    lower: NDArray[np.float64]
    upper: NDArray[np.float64]
    velocity: NDArray[np.float64]
    acceleration: NDArray[np.float64]
    ground: NDArray[np.float64]
    balance: NDArray[np.float64]
    self_collision: NDArray[np.float64]
    contact_pos: NDArray[np.float64]
    contact_rot: NDArray[np.float64]
    free: NDArray[np.bool_]
    fps: float
    extra: tuple[NDArray[np.float64], ...] = field(default_factory=tuple)

    def violation(self) -> float:
        """Sum of all violations over free frames (m or rad; velocity and acceleration scaled per frame)."""
        f = self.free
        neg = lambda a: float(np.sum(np.maximum(-a, 0.0)))
        total = (
            neg(self.lower[f])
            + neg(self.upper[f])
            + neg(self.velocity) / self.fps
            + neg(self.acceleration) / self.fps**2
            + neg(np.where(np.isfinite(self.ground), self.ground, 0.0)[f])
            + neg(np.where(np.isfinite(self.balance), self.balance, 0.0)[f])
            + neg(np.where(np.isfinite(self.self_collision), self.self_collision, 0.0)[f])
            + float(np.sum(self.contact_pos) + np.sum(self.contact_rot))
        )
        for values in self.extra:
            total += neg(values)
        return total

    def max_violation(self) -> dict[str, float]:
        """Largest violation of each constraint family (0 when all satisfied)."""
        f = self.free
        worst = lambda a: float(max(0.0, -np.min(a))) if a.size else 0.0
        return {
            "joint_position_rad": max(worst(self.lower[f]), worst(self.upper[f])),
            "velocity_rad_s": worst(self.velocity),
            "acceleration_rad_s2": worst(self.acceleration),
            "ground_m": worst(np.where(np.isfinite(self.ground), self.ground, 0.0)[f]),
            "balance_m": worst(np.where(np.isfinite(self.balance), self.balance, 0.0)[f]),
            "self_collision_m": worst(
                np.where(np.isfinite(self.self_collision), self.self_collision, 0.0)[f]
            ),
            "contact_pos_m": float(np.max(self.contact_pos, initial=0.0)),
            "contact_rot_rad": float(np.max(self.contact_rot, initial=0.0)),
            "terms": max((worst(values) for values in self.extra), default=0.0),
        }


def cost_terms(problem: WindowProblem, qs: NDArray[np.float64], kin: Kinematics) -> CostTerms:
    """The cost of ``RefineConfig`` at configurations ``qs`` (T, nq) with their kinematics."""
    t_count = problem.num_frames
    k_count = problem.targets.shape[1]
    inv_t = 1.0 / t_count
    err = kin.points[:, :k_count] - problem.targets
    tracking = problem.w_track * inv_t * float(np.einsum("tka,k,tka->", err, problem.kp_weights, err))
    rot, ref_rot = base_rotations(qs), base_rotations(problem.q_ref)
    prox = problem.w_prox * inv_t * float(
        np.sum((qs[:, 7:] - problem.q_ref[:, 7:]) ** 2)
        + np.sum((qs[:, 0:3] - problem.q_ref[:, 0:3]) ** 2)
        + 0.5 * np.sum((rot - ref_rot) ** 2)
    )
    sb = np.sqrt(float(problem.base_smoothing))
    g = np.concatenate([sb * qs[:, 0:3], qs[:, 7:], sb * rot.reshape(t_count, 9) / np.sqrt(2.0)], axis=1)
    lmat = smoothing_matrix(t_count, problem.smoothing_rate, problem.w_acc, problem.w_jerk, problem.step_weight)
    smooth = inv_t * float(np.sum(g * (lmat @ g)))
    return CostTerms(tracking, prox, smooth)


def slacks(
    problem: WindowProblem,
    qs: NDArray[np.float64],
    kin: Kinematics,
    terms: Sequence[Term] = (),
    pts: RefinePoints | None = None,
) -> Slacks:
    """Constraint slacks of configurations ``qs`` (T, nq) (``kin`` without Jacobians is enough).

    ``terms``, ``pts``: the window's terms and refinement points; the slacks of those beyond the
    default families (``Term.slacks`` not None) are ``Slacks.extra``.
    """
    term_slacks: list[NDArray[np.float64]] = []
    if pts is not None:
        for term in terms:
            values = term.slacks(problem, pts, qs, kin)
            if values is not None and values.size:
                term_slacks.append(values)
    theta = qs[:, 7:]
    fps = problem.fps
    free = ~problem.fixed
    pair = free[1:] | free[:-1]
    triple = free[2:] | free[1:-1] | free[:-2]
    vel = problem.vel_max - np.abs(np.diff(theta, axis=0)) * fps
    acc = problem.acc_limits()[1:-1] - np.abs(theta[2:] - 2.0 * theta[1:-1] + theta[:-2]) * fps**2
    ground = kin.points[..., 2] - problem.ground_floor()
    for i in range(2):
        cols = problem.point_foot == i
        ground[:, cols] = np.where(problem.contact[:, i : i + 1], np.inf, ground[:, cols])
    if kin.low_z is not None and len(problem.low_frames):
        # Ground repair rows count as ground columns (one per row, +inf on the other frames).
        low = np.full((problem.num_frames, len(problem.low_frames)), np.inf)
        low[problem.low_frames, np.arange(len(problem.low_frames))] = kin.low_z - problem.low_min
        ground = np.concatenate([ground, low], axis=1)
    dp, dr = foot_residuals(problem, kin)
    if kin.com is None:
        balance = np.full(problem.poly_b.shape, np.inf)
    else:
        balance = problem.poly_b - np.einsum("tei,ti->te", problem.poly_a, kin.com[:, :2])
    if kin.coll_dist is None or problem.coll_min.shape[1] == 0:
        self_coll = np.zeros((problem.num_frames, 0))
    else:
        self_coll = kin.coll_dist - problem.coll_min
    if kin.hull_dist is not None and len(problem.hull_frames):
        # Repair rows count as self-collision columns (one per row, +inf on the other frames).
        hull = np.full((problem.num_frames, len(problem.hull_frames)), np.inf)
        hull[problem.hull_frames, np.arange(len(problem.hull_frames))] = kin.hull_dist - problem.hull_min
        self_coll = np.concatenate([self_coll, hull], axis=1)
    return Slacks(
        lower=theta - problem.lower,
        upper=problem.upper - theta,
        velocity=vel[pair],
        acceleration=acc[triple],
        ground=ground,
        balance=balance,
        self_collision=self_coll,
        contact_pos=np.linalg.norm(dp, axis=-1),
        contact_rot=np.linalg.norm(dr, axis=-1),
        free=free,
        fps=fps,
        extra=tuple(term_slacks),
    )
