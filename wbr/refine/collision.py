"""Capsules around the robot's limbs for the refinement's linearised self-collision constraint.

One capsule per link of the problem file's collision groups, fitted (``wbr.geometry.capsules``) to
contain the link's convex collision hulls, so that capsules apart means hulls apart. The pairs are
the links of the group pairs the problem file lists. A capsule is fatter than its hulls (the two
feet's capsules overlap in the nominal stance, say), so the constraint is relative: a pair stays
at least the margin apart, or no closer than in the per-frame solution, whose solver checked the
hulls themselves where capsules overlap. Distances come from closest points between the segments.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np
from numpy.typing import NDArray

from wbr.geometry.capsules import fit_capsule, segment_closest_points
from wbr.geometry.shapes import body_points
from wbr.robot.model import RobotModel

#: Pairs closer than this at an iterate get a linearised row in the QP (m).
TRIGGER_M = 0.1


@dataclass(frozen=True)
class CapsuleSet:
    """Capsules in their parent joint frames, and the pairs to keep apart.

    Attributes:
        links: (C,) link name of each capsule.
        joint_ids: (C,) pinocchio joint each capsule moves with.
        a: (C, 3) segment start in the joint frame (m).
        b: (C, 3) segment end in the joint frame (m).
        radius: (C,) radii (m).
        pairs: (M, 2) capsule indices of the pairs.
    """

    links: tuple[str, ...]
    joint_ids: NDArray[np.int64]
    a: NDArray[np.float64]
    b: NDArray[np.float64]
    radius: NDArray[np.float64]
    pairs: NDArray[np.int64]


def closest_points(
    p1: NDArray[np.float64], q1: NDArray[np.float64], p2: NDArray[np.float64], q2: NDArray[np.float64]
) -> tuple[NDArray[np.float64], NDArray[np.float64]]:
    """Closest points of segments [p1, q1] and [p2, q2] (arrays (..., 3)); see
    ``wbr.geometry.capsules.segment_closest_points`` (a segment may be a point)."""
    return segment_closest_points(p1, q1, p2, q2)


def _norm(v: NDArray[np.float64]) -> NDArray[np.float64]:
    """Euclidean norms over the last axis of (..., 3) ``v`` (3x faster than ``np.linalg.norm`` here)."""
    return np.sqrt(np.einsum("...i,...i->...", v, v))


#: Pairs whose bounding estimate is further apart than this get that lower bound as their
#: distance (and their segment midpoints as witnesses) instead of an exact distance (m).
BROAD_PHASE_M = 0.5


def capsule_distances(
    caps: CapsuleSet,
    joint_rot: NDArray[np.float64],
    joint_pos: NDArray[np.float64],
    reach: float = BROAD_PHASE_M,
) -> tuple[NDArray[np.float64], NDArray[np.float64], NDArray[np.float64]]:
    """Surface distances (T, M) and witness points (T, M, 3) x2 of every pair.

    Distances above ``reach`` are lower bounds (midpoint distance less the half lengths and
    radii), with the segment midpoints as witness points.

    Args:
        caps: the capsules.
        joint_rot: (T, C, 3, 3) world rotation of each capsule's joint.
        joint_pos: (T, C, 3) world position of each capsule's joint.
        reach: distance up to which distances are exact (m; default ``BROAD_PHASE_M``).
    """
    wa = joint_pos + np.einsum("tcij,cj->tci", joint_rot, caps.a)
    wb = joint_pos + np.einsum("tcij,cj->tci", joint_rot, caps.b)
    i, j = caps.pairs[:, 0], caps.pairs[:, 1]
    mid = 0.5 * (wa + wb)
    half = 0.5 * np.linalg.norm(caps.b - caps.a, axis=-1)
    # ``take``: contiguous copies (written through flat views below), 2.5x faster than mid[:, i].
    c1, c2 = np.take(mid, i, axis=1), np.take(mid, j, axis=1)
    dist = _norm(c1 - c2) - (half + caps.radius)[i] - (half + caps.radius)[j]
    tn, mn = np.nonzero(dist <= reach)
    if len(tn):
        ii, jj = i[mn], j[mn]
        # Flat indices (one gather or scatter each: 2x faster than [tn, ii]).
        c_count, m_count = wa.shape[1], len(i)
        fi, fj, fm = tn * c_count + ii, tn * c_count + jj, tn * m_count + mn
        wa_f, wb_f = wa.reshape(-1, 3), wb.reshape(-1, 3)
        p1, p2 = closest_points(wa_f[fi], wb_f[fi], wa_f[fj], wb_f[fj])
        assert c1.flags.c_contiguous and c2.flags.c_contiguous and dist.flags.c_contiguous
        c1.reshape(-1, 3)[fm], c2.reshape(-1, 3)[fm] = p1, p2
        dist.reshape(-1)[fm] = _norm(p1 - p2) - caps.radius[ii] - caps.radius[jj]
    return dist, c1, c2


def capsule_distances_at(
    caps: CapsuleSet,
    joint_rot: NDArray[np.float64],
    joint_pos: NDArray[np.float64],
    frames: NDArray[np.int64],
    pairs: NDArray[np.int64],
    reach: float | None = None,
) -> tuple[NDArray[np.float64], NDArray[np.float64], NDArray[np.float64]]:
    """``capsule_distances`` of the (frame, pair) entries ``(frames[n], pairs[n])`` only: (N,), (N, 3) x2.

    ``reach``: entries whose bounding estimate (midpoint distance less the half lengths and radii)
    is at least this get that lower bound as their distance and the segment midpoints as witness
    points, as beyond ``BROAD_PHASE_M`` in ``capsule_distances``; None: every distance exact.
    """
    i, j = caps.pairs[pairs, 0], caps.pairs[pairs, 1]
    # Segment ends of every capsule at every frame, then those of the entries.
    wa = joint_pos + np.einsum("tcij,cj->tci", joint_rot, caps.a)
    wb = joint_pos + np.einsum("tcij,cj->tci", joint_rot, caps.b)
    # Gathers from the flattened (T C, 3) arrays with one index each (2x faster than [frames, i]).
    c_count = wa.shape[1]
    fi, fj = frames * c_count + i, frames * c_count + j
    wa, wb = wa.reshape(-1, 3), wb.reshape(-1, 3)
    a1, b1, a2, b2 = wa[fi], wb[fi], wa[fj], wb[fj]
    if reach is None:
        c1, c2 = closest_points(a1, b1, a2, b2)
        return _norm(c1 - c2) - caps.radius[i] - caps.radius[j], c1, c2
    half = 0.5 * np.linalg.norm(caps.b - caps.a, axis=-1) + caps.radius
    c1, c2 = 0.5 * (a1 + b1), 0.5 * (a2 + b2)
    dist = _norm(c1 - c2) - half[i] - half[j]
    n = np.flatnonzero(dist < reach)
    if len(n):
        p1, p2 = closest_points(a1[n], b1[n], a2[n], b2[n])
        c1[n], c2[n] = p1, p2
        dist[n] = _norm(p1 - p2) - caps.radius[i[n]] - caps.radius[j[n]]
    return dist, c1, c2


_CACHE: dict[int, CapsuleSet] = {}


def build_capsules(robot: RobotModel) -> CapsuleSet:
    """The capsule set of ``robot`` (cached per robot object)."""
    key = id(robot)
    if key in _CACHE:
        return _CACHE[key]
    model, coll = robot.model, robot.collision_model
    problem = robot.problem
    links: list[str] = []
    joints: list[int] = []
    ends_a, ends_b, radii = [], [], []
    group_of: dict[str, list[int]] = {}
    for group, members in problem.collision_groups.items():
        for link in members:
            if link not in links:
                objects = [go for go in coll.geometryObjects if str(model.frames[go.parentFrame].name) == link]
                if not objects:
                    continue
                cap = fit_capsule(body_points(objects))
                links.append(link)
                joints.append(int(objects[-1].parentJoint))
                ends_a.append(cap.a)
                ends_b.append(cap.b)
                radii.append(cap.radius)
            if link in links:
                group_of.setdefault(group, []).append(links.index(link))
    pairs = set()
    for g1, g2 in problem.collision_pairs:
        for i in group_of.get(g1, []):
            for k in group_of.get(g2, []):
                if i != k and joints[i] != joints[k]:
                    pairs.add((min(i, k), max(i, k)))
    caps = CapsuleSet(
        tuple(links), np.array(joints, dtype=np.int64), np.array(ends_a), np.array(ends_b), np.array(radii),
        np.array(sorted(pairs), dtype=np.int64).reshape(-1, 2),
    )
    _CACHE[key] = caps
    return caps
