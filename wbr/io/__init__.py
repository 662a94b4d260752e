"""Readers and writers for human clips and robot trajectories."""
