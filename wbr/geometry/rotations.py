"""Rotations: quaternion (x y z w) to matrix, frames from keypoints, yaw, and the so(3) maps.

Quaternions are x y z w at every boundary of wbr. Matrices are (..., 3, 3) and act on column
vectors (``p_world = R @ p_local``).
"""

from __future__ import annotations

import numpy as np
from numpy.typing import NDArray


def quat_xyzw_to_matrix(quat_xyzw: NDArray[np.float64]) -> NDArray[np.float64]:
    """(3, 3) rotation matrix of a unit quaternion (x, y, z, w) (no normalisation)."""
    x, y, z, w = quat_xyzw
    return np.array(
        [
            [1 - 2 * (y * y + z * z), 2 * (x * y - z * w), 2 * (x * z + y * w)],
            [2 * (x * y + z * w), 1 - 2 * (x * x + z * z), 2 * (y * z - x * w)],
            [2 * (x * z - y * w), 2 * (y * z + x * w), 1 - 2 * (x * x + y * y)],
        ]
    )


def frame_from_points(
    left: NDArray[np.float64], right: NDArray[np.float64], low: NDArray[np.float64], high: NDArray[np.float64]
) -> NDArray[np.float64]:
    """(3, 3) rotation with z along low->high, y along right->left (made orthogonal), x = y × z.

    Used for the pelvis (hips + spine) and torso (shoulders + neck) orientation targets; the robot's
    base and torso frames follow the same convention (x forward, y left, z up). Degenerate input
    (left = right up to z) takes y from the world's y axis.
    """
    # Called for every frame: plain dot products and the cross product written out (np.cross and
    # np.linalg.norm cost more in argument handling than in arithmetic on 3-vectors).
    z = np.asarray(high, dtype=float) - np.asarray(low, dtype=float)
    z /= max(float(np.sqrt(z @ z)), 1e-9)
    y = np.asarray(left, dtype=float) - np.asarray(right, dtype=float)
    y -= (y @ z) * z
    ny = float(np.sqrt(y @ y))
    if ny < 1e-9:
        y = np.array([0.0, 1.0, 0.0]) - z[1] * z
        ny = float(np.sqrt(y @ y))
    y /= ny
    out = np.empty((3, 3))
    out[0, 0] = y[1] * z[2] - y[2] * z[1]
    out[1, 0] = y[2] * z[0] - y[0] * z[2]
    out[2, 0] = y[0] * z[1] - y[1] * z[0]
    out[:, 1] = y
    out[:, 2] = z
    return out


def yaw_rotation(rot: NDArray[np.float64]) -> NDArray[np.float64]:
    """(3, 3) rotation about z with the yaw of ``rot``'s x axis (a flat foot keeps its heading)."""
    yaw = np.arctan2(rot[1, 0], rot[0, 0])
    c, s = np.cos(yaw), np.sin(yaw)
    return np.array([[c, -s, 0.0], [s, c, 0.0], [0.0, 0.0, 1.0]])


def skew(v: NDArray[np.float64]) -> NDArray[np.float64]:
    """(..., 3, 3) cross-product matrices ``[v]×`` of (..., 3) vectors (``[v]× w = v × w``)."""
    s = np.zeros(v.shape[:-1] + (3, 3))
    s[..., 0, 1], s[..., 0, 2] = -v[..., 2], v[..., 1]
    s[..., 1, 0], s[..., 1, 2] = v[..., 2], -v[..., 0]
    s[..., 2, 0], s[..., 2, 1] = -v[..., 1], v[..., 0]
    return s


def log3(r: NDArray[np.float64]) -> NDArray[np.float64]:
    """(..., 3) rotation vectors (rad) of (..., 3, 3) rotation matrices (scipy's, angle in [0, π])."""
    # Imported here: the per-frame solver imports this module and never needs scipy.spatial.
    from scipy.spatial.transform import Rotation

    shape = r.shape[:-2]
    return Rotation.from_matrix(r.reshape(-1, 3, 3)).as_rotvec().reshape(shape + (3,))


def rotation_jacobians(rot: NDArray[np.float64]) -> NDArray[np.float64]:
    """(..., 9, 3) d vec(R) / d δφ for R ← exp(δφ) R, vec row-major: columns vec([e_i]× R)."""
    out = np.empty(rot.shape[:-2] + (9, 3))
    for i in range(3):
        e = np.zeros(3)
        e[i] = 1.0
        sk = np.array([[0.0, -e[2], e[1]], [e[2], 0.0, -e[0]], [-e[1], e[0], 0.0]])
        out[..., i] = (sk @ rot).reshape(rot.shape[:-2] + (9,))
    return out
