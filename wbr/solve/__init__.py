"""Whole-body solver: the per-frame QP (placo on pinocchio) that makes prior targets feasible."""

from wbr.solve.config import SolverConfig

__all__ = ["SolverConfig"]
