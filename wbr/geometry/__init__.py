"""Geometry shared by the per-frame solver, the refinement and the metrics.

One home per concept, so that every stage measures the same polygon, capsule or rotation:

- ``polygon``: convex hulls, the point-in-polygon test, polygon separation, half-planes, sole rectangles.
- ``capsules``: capsules fitted around point sets, point/segment and segment/segment distances.
- ``rotations``: quaternion (x y z w) to matrix, frames from keypoints, yaw, log/skew maps.
- ``shapes``: vertex sets of coal collision geometries.

The modules are plain numpy (``shapes`` imports coal when called); importing them loads no robot.
"""
