"""wbr.geometry on hand-computed cases: hulls, inside tests, separation, capsules, rotations, shapes."""

from __future__ import annotations

import numpy as np
import pytest
from scipy.spatial.transform import Rotation

from wbr.geometry.capsules import Capsule, fit_capsule, segment_distance, segment_segment_distance
from wbr.geometry.polygon import (
    CLOCKWISE_CORNERS,
    COUNTERCLOCKWISE_CORNERS,
    convex_hull_ccw,
    convex_polygon_clockwise,
    halfplanes,
    point_in_convex_polygon,
    point_in_hull,
    separation,
    sole_corners,
    sole_rectangle,
)
from wbr.geometry.rotations import (
    frame_from_points,
    log3,
    quat_xyzw_to_matrix,
    rotation_jacobians,
    skew,
    yaw_rotation,
)
from wbr.geometry.shapes import geometry_points

SQUARE = np.array([[0, 0], [1, 0], [1, 1], [0, 1]], dtype=float)


def _area2(poly: np.ndarray) -> float:
    """Twice the signed area (positive counter-clockwise)."""
    x, y = poly[:, 0], poly[:, 1]
    return float(np.sum(x * np.roll(y, -1) - np.roll(x, -1) * y))


# --- polygons -------------------------------------------------------------------------------------


def test_hull_is_counter_clockwise_from_the_lowest_vertex() -> None:
    pts = np.array([[1, 1], [0, 1], [0.5, 0.5], [1, 0], [0, 0]], dtype=float)
    hull = convex_hull_ccw(pts)
    np.testing.assert_array_equal(hull, [[0, 0], [1, 0], [1, 1], [0, 1]])
    assert _area2(hull) == 2.0


def test_hull_of_fewer_than_three_points_is_them_sorted() -> None:
    np.testing.assert_array_equal(convex_hull_ccw(np.array([[2.0, 0.0], [1.0, 0.0], [2.0, 0.0]])), [[1, 0], [2, 0]])
    assert convex_hull_ccw(np.zeros((0, 2))).shape == (0,)
    # Collinear points: the two ends.
    np.testing.assert_array_equal(convex_hull_ccw(np.array([[0.0, 0.0], [1.0, 1.0], [2.0, 2.0]])), [[0, 0], [2, 2]])


def test_hull_rounding_merges_near_copies_only_when_asked() -> None:
    pts = np.array([[0, 0], [1, 0], [1, 1], [0, 1], [1e-13, 0]], dtype=float)
    assert len(convex_hull_ccw(pts)) == 4
    # Unrounded, (1e-13, 0) lies on the bottom edge (collinear): dropped all the same.
    assert len(convex_hull_ccw(pts, decimals=None)) == 4
    tilted = np.array([[0, 0], [1, 0], [1, 1], [0, 1], [0.5, -1e-13]], dtype=float)
    assert len(convex_hull_ccw(tilted)) == 4
    assert len(convex_hull_ccw(tilted, decimals=None)) == 5


def test_polygon_is_clockwise_and_contains_centre() -> None:
    square = np.array([[0, 0], [1, 0], [1, 1], [0, 1], [0.5, 0.5]], dtype=float)
    poly = convex_polygon_clockwise(square)
    assert len(poly) == 4
    assert _area2(np.array(poly)) < 0  # clockwise
    assert [tuple(v) for v in poly] == [(0.0, 1.0), (1.0, 1.0), (1.0, 0.0), (0.0, 0.0)]  # the ccw hull reversed


def test_polygon_drops_duplicate_collinear_and_inner_points() -> None:
    # Two feet's corners: a shared corner (twice), a point on an edge, one inside, a 1e-13 copy.
    pts = np.array([[0, 0], [2, 0], [2, 1], [0, 1], [2, 0], [1, 0], [1, 0.5], [1e-13, 0]], dtype=float)
    poly = convex_polygon_clockwise(pts)
    assert {tuple(v) for v in poly} == {(0.0, 0.0), (2.0, 0.0), (2.0, 1.0), (0.0, 1.0)}
    assert len(poly) == 4
    assert _area2(np.array(poly)) == -4.0  # clockwise, twice the area
    assert [tuple(v) for v in convex_polygon_clockwise(pts[[1, 4]])] == [(2.0, 0.0)]  # fewer than 3: as they are


def test_point_in_convex_polygon_margin_and_boundary() -> None:
    assert point_in_convex_polygon(np.array([0.5, 0.5]), SQUARE, margin=0.4)
    assert not point_in_convex_polygon(np.array([0.5, 0.5]), SQUARE, margin=0.6)
    assert not point_in_convex_polygon(np.array([0.5, 0.5]), SQUARE[:2])  # degenerate: contains nothing
    assert point_in_convex_polygon(np.array([1.0, 0.5]), SQUARE)  # the boundary is inside
    assert not point_in_convex_polygon(np.array([1.5, 0.5]), SQUARE)
    # Margins are distances: on a square of side 2, margin 0.9 holds at the centre, 1.1 does not.
    assert point_in_convex_polygon(np.array([1.0, 1.0]), 2 * SQUARE, margin=0.9)
    assert not point_in_convex_polygon(np.array([1.0, 1.0]), 2 * SQUARE, margin=1.1)


def test_point_in_hull_hand_computed() -> None:
    square = np.array([[0, 0], [1, 0], [1, 1], [0, 1], [0.5, 0.5]], float)
    assert point_in_hull(np.array([0.5, 0.5]), square)
    assert point_in_hull(np.array([1.0, 0.5]), square)  # boundary
    assert point_in_hull(np.array([0.0, 0.0]), square)  # corner
    assert not point_in_hull(np.array([1.01, 0.5]), square)
    assert not point_in_hull(np.array([0.5, 0.0]), square[:2])  # a segment contains nothing


def test_halfplanes_of_the_unit_square() -> None:
    normals, offsets = halfplanes(convex_hull_ccw(SQUARE))
    np.testing.assert_allclose(normals, [[0, -1], [1, 0], [0, 1], [-1, 0]], atol=0.0)
    np.testing.assert_allclose(offsets, [0, 1, 1, 0], atol=0.0)
    rng = np.random.default_rng(0)
    for p in rng.uniform(-0.5, 1.5, size=(200, 2)):
        assert bool(np.all(normals @ p <= offsets)) == point_in_hull(p, SQUARE)


def test_separation_of_polygons_by_hand() -> None:
    gap, axis = separation(SQUARE + [1.5, 0.0], SQUARE)
    assert gap == pytest.approx(0.5) and np.allclose(axis, [1.0, 0.0])
    gap, axis = separation(SQUARE + [0.8, 0.1], SQUARE)  # overlap: depth along x is the smallest
    assert gap == pytest.approx(-0.2) and np.allclose(axis, [1.0, 0.0])
    gap, axis = separation(SQUARE - [0.0, 3.0], SQUARE)  # below: the axis points from fixed to moving
    assert gap == pytest.approx(2.0) and np.allclose(axis, [0.0, -1.0])
    gap, _ = separation(SQUARE + [2.0, 2.0], SQUARE)  # corner to corner: a lower bound of sqrt(2)
    assert 0.99 < gap <= np.sqrt(2.0)


def test_sole_rectangle_and_corners() -> None:
    rect = sole_rectangle(0.1, 0.05)
    np.testing.assert_array_equal(rect, [[0.1, 0.05, 0], [0.1, -0.05, 0], [-0.1, -0.05, 0], [-0.1, 0.05, 0]])
    assert _area2(rect[:, :2]) < 0  # clockwise, as the name says
    assert _area2(sole_rectangle(0.1, 0.05, order=COUNTERCLOCKWISE_CORNERS)[:, :2]) > 0
    assert set(CLOCKWISE_CORNERS) == set(COUNTERCLOCKWISE_CORNERS) and len(CLOCKWISE_CORNERS) == 4
    np.testing.assert_array_equal(sole_rectangle(1.0, 2.0, order=((-1, 1),)), [[-1.0, 2.0, 0.0]])
    pose = np.eye(4)
    pose[:3, :3] = Rotation.from_euler("z", 90, degrees=True).as_matrix()
    pose[:3, 3] = [1.0, 2.0, 0.3]
    # Rotated a quarter turn: the front-left corner (+0.1, +0.05) goes to (1 - 0.05, 2 + 0.1).
    np.testing.assert_allclose(sole_corners(pose, 0.1, 0.05)[0], [0.95, 2.1], atol=1e-15)
    assert sole_corners(pose, 0.1, 0.05).shape == (4, 2)


# --- capsules -------------------------------------------------------------------------------------


def test_capsule_contains_points() -> None:
    rng = np.random.default_rng(0)
    pts = rng.normal(size=(200, 3)) * [0.2, 0.05, 0.03]
    cap = fit_capsule(pts)
    assert cap.contains(pts)
    assert cap.radius < 0.2  # the axis follows the long direction


def test_capsule_of_a_box_hand_computed() -> None:
    # The 8 corners of a 2 x 0.2 x 0.2 box: axis x, radius the corner's radial distance.
    pts = np.array([[x, y, z] for x in (-1, 1) for y in (-0.1, 0.1) for z in (-0.1, 0.1)])
    cap = fit_capsule(pts)
    assert cap.contains(pts)
    radial = np.hypot(0.1, 0.1)
    r = radial + 1e-6  # the fit's radius: the largest radial distance, plus 1 µm
    assert cap.radius == pytest.approx(r, abs=1e-12)
    # Each end pulled in until the corners (radial distance ``radial``) touch the end caps.
    end = 1.0 - np.sqrt(r * r - radial * radial)
    np.testing.assert_allclose(sorted([cap.a[0], cap.b[0]]), [-end, end], atol=1e-9)
    np.testing.assert_allclose([cap.a[1:], cap.b[1:]], 0.0, atol=1e-12)


def test_point_segment_distance_hand_computed() -> None:
    a, b = np.zeros(3), np.array([2.0, 0.0, 0.0])
    pts = np.array([[1.0, 1.0, 0.0], [-1.0, 0.0, 0.0], [3.0, 0.0, 4.0], [0.5, 0.0, 0.0]])
    np.testing.assert_allclose(segment_distance(pts, a, b), [1.0, 1.0, np.hypot(1.0, 4.0), 0.0])
    np.testing.assert_allclose(segment_distance(pts, a, a), np.linalg.norm(pts, axis=1))  # a point
    assert not Capsule(a, b, 0.99).contains(pts[:1]) and Capsule(a, b, 1.0).contains(pts[:1])


def test_segment_distance_by_hand_and_by_sampling() -> None:
    o = np.zeros((1, 3))
    x, y, z = (np.eye(3)[i : i + 1] for i in range(3))
    assert segment_segment_distance(o, x, o + z, x + z) == pytest.approx(1.0)  # parallel
    assert segment_segment_distance(o, x, 2 * x + y, 3 * x + y) == pytest.approx(np.sqrt(2.0))  # end to end
    assert segment_segment_distance(-x, x, -y + z, y + z) == pytest.approx(1.0)  # crossing, one above
    assert segment_segment_distance(o, o, 2 * y - x, 2 * y + x) == pytest.approx(2.0)  # a point
    assert segment_segment_distance(o, o, 3 * z, 3 * z) == pytest.approx(3.0)  # two points
    rng = np.random.default_rng(1)
    p1, q1, p2, q2 = (rng.normal(size=(300, 3)) for _ in range(4))
    q2[:50] = p2[:50] + 0.3 * (q1[:50] - p1[:50])  # parallel pairs
    d = segment_segment_distance(p1, q1, p2, q2)
    s = np.linspace(0.0, 1.0, 201)
    a = p1[:, None, :] + s[None, :, None] * (q1 - p1)[:, None, :]
    b = p2[:, None, :] + s[None, :, None] * (q2 - p2)[:, None, :]
    sampled = np.linalg.norm(a[:, :, None, :] - b[:, None, :, :], axis=-1).min(axis=(1, 2))
    assert np.all(d <= sampled + 1e-12) and np.all(sampled - d < 0.01)  # exact: at most the sampling error


# --- rotations ------------------------------------------------------------------------------------


def test_quaternion_matrix_matches_scipy_and_hand_cases() -> None:
    np.testing.assert_array_equal(quat_xyzw_to_matrix(np.array([0.0, 0.0, 0.0, 1.0])), np.eye(3))
    s = np.sqrt(0.5)  # a quarter turn about z: x -> y
    np.testing.assert_allclose(quat_xyzw_to_matrix(np.array([0.0, 0.0, s, s])) @ [1, 0, 0], [0, 1, 0], atol=1e-15)
    for q in Rotation.random(20, random_state=2).as_quat():
        np.testing.assert_allclose(quat_xyzw_to_matrix(q), Rotation.from_quat(q).as_matrix(), atol=1e-14)


def test_frame_from_points_axes() -> None:
    left, right = np.array([0.0, 0.1, 1.0]), np.array([0.0, -0.1, 1.0])
    low, high = np.array([0.0, 0.0, 0.9]), np.array([0.0, 0.0, 1.4])
    np.testing.assert_allclose(frame_from_points(left, right, low, high), np.eye(3), atol=1e-15)
    # Turned a quarter about z: x forward becomes +y.
    rot = frame_from_points(np.array([-0.1, 0.0, 1.0]), np.array([0.1, 0.0, 1.0]), low, high)
    np.testing.assert_allclose(rot, Rotation.from_euler("z", 90, degrees=True).as_matrix(), atol=1e-15)
    # left = right: y from the world's y axis, still a rotation.
    rot = frame_from_points(left, left, low, high)
    np.testing.assert_allclose(rot @ rot.T, np.eye(3), atol=1e-15)


def test_yaw_rotation_keeps_heading_only() -> None:
    rot = Rotation.from_euler("zyx", [0.7, 0.3, -0.2]).as_matrix()
    yaw = yaw_rotation(rot)
    np.testing.assert_allclose(yaw, Rotation.from_euler("z", np.arctan2(rot[1, 0], rot[0, 0])).as_matrix(), atol=1e-15)
    assert yaw[2, 2] == 1.0


def test_skew_log3_and_rotation_jacobians() -> None:
    rng = np.random.default_rng(4)
    v, w = rng.normal(size=(5, 3)), rng.normal(size=(5, 3))
    np.testing.assert_allclose(np.einsum("tij,tj->ti", skew(v), w), np.cross(v, w), atol=1e-15)
    rotvec = rng.normal(size=(5, 3)) * 0.5
    np.testing.assert_allclose(log3(Rotation.from_rotvec(rotvec).as_matrix()), rotvec, atol=1e-12)
    assert log3(np.eye(3)[None, None]).shape == (1, 1, 3)
    rot = Rotation.from_rotvec(rotvec).as_matrix()
    jac = rotation_jacobians(rot)  # (5, 9, 3)
    eps = 1e-7
    for i in range(3):
        d = np.zeros(3)
        d[i] = eps
        fd = ((Rotation.from_rotvec(d).as_matrix() @ rot) - (Rotation.from_rotvec(-d).as_matrix() @ rot)) / (2 * eps)
        np.testing.assert_allclose(jac[..., i], fd.reshape(5, 9), atol=1e-7)


# --- shapes ---------------------------------------------------------------------------------------


def test_geometry_points_of_coal_shapes() -> None:
    coal = pytest.importorskip("coal")
    box = geometry_points(coal.Box(0.2, 0.4, 0.6))
    np.testing.assert_allclose(np.abs(box), np.tile([0.1, 0.2, 0.3], (8, 1)))
    cap = geometry_points(coal.Capsule(0.1, 0.4))  # radius, full segment length
    assert cap[:, 2].max() == pytest.approx(0.3) and cap[:, 2].min() == pytest.approx(-0.3)
    assert np.hypot(cap[:, 0], cap[:, 1]).max() == pytest.approx(0.1)
    sphere = geometry_points(coal.Sphere(0.5))
    np.testing.assert_allclose(np.linalg.norm(sphere, axis=1), 0.5)
    with pytest.raises(TypeError, match="unsupported collision geometry"):
        geometry_points(coal.Halfspace(np.array([0.0, 0.0, 1.0]), 0.0))
