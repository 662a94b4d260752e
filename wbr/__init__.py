"""wbr: whole-body retargeting of recorded human motion to humanoid robots.

Pipeline: human clip -> canonical skeleton -> prior (keypoint targets in the robot's
proportions) -> whole-body solver on the real robot model -> robot trajectory.
Importing ``wbr`` is cheap: no robot model, solver or torch is loaded here.
"""

from wbr.errors import WbrError

__version__ = "0.1.0"
__all__ = ["WbrError", "__version__"]
