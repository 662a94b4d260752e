"""Soft tasks of the per-frame QP: keypoint tracking, body orientation, posture."""
