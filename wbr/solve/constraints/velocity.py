"""Hard joint velocity limits at the clip's frame rate (placo's, from the URDF limits)."""

from __future__ import annotations

from wbr.solve.component import ComponentBase
from wbr.solve.placo_types import KinematicsSolver, PlacoRobot


class VelocityLimits(ComponentBase):
    """placo's joint velocity limits, on when ``enabled``; never relaxed (with the configuration
    clamped into its limits, standing still always meets them and the joint limits, so a frame
    whose other constraints are all relaxed is never infeasible).

    While the solver converges onto the first frame they are on regardless: with a short ``dt``
    they make each iteration a trust region.
    """

    name = "velocity_limits"

    def __init__(self, enabled: bool) -> None:
        self._enabled = enabled
        self._solver: KinematicsSolver | None = None

    def attach(self, solver: KinematicsSolver, robot: PlacoRobot) -> None:
        self._solver = solver
        solver.enable_velocity_limits(self._enabled)

    def set_first_frame(self, on: bool) -> None:
        assert self._solver is not None  # attached
        self._solver.enable_velocity_limits(True if on else self._enabled)
