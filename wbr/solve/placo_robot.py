"""Build the placo robot for the solver: the URDF plus fixed frames for keypoints and soles."""

from __future__ import annotations

import re

from wbr.errors import RobotModelError
from wbr.robot.model import RobotModel, resolved_urdf_text
from wbr.solve.placo_types import PlacoRobot

KEYPOINT_PREFIX = "wbr_kp_"
SOLE_FRAMES = ("wbr_sole_left", "wbr_sole_right")


def keypoint_frame(name: str) -> str:
    """Name of the fixed frame added for canonical keypoint ``name``."""
    return KEYPOINT_PREFIX + name


def _fixed_link(parent: str, child: str, xyz: tuple[float, float, float]) -> str:
    x, y, z = xyz
    return (
        f'<link name="{child}"/>'
        f'<joint name="{child}_fixed" type="fixed"><parent link="{parent}"/><child link="{child}"/>'
        f'<origin xyz="{x:.9g} {y:.9g} {z:.9g}" rpy="0 0 0"/></joint>'
    )


def augmented_urdf(robot: RobotModel) -> str:
    """URDF text with ``package://`` resolved and one fixed link per keypoint and per sole."""
    text = resolved_urdf_text(robot.urdf_path)
    links = set(re.findall(r'<link\s+name="([^"]+)"', text))
    extra = []
    for kp in robot.problem.keypoints:
        if kp.frame not in links:
            raise RobotModelError(f"{robot.problem.path} [keypoints.{kp.name}]: '{kp.frame}' is not a URDF link")
        extra.append(_fixed_link(kp.frame, keypoint_frame(kp.name), kp.offset))
    for foot, name in zip(robot.problem.feet, SOLE_FRAMES):
        if foot.frame not in links:
            raise RobotModelError(f"{robot.problem.path} [feet]: '{foot.frame}' is not a URDF link")
        extra.append(_fixed_link(foot.frame, name, foot.sole_offset))
    end = text.rfind("</robot>")
    return text[:end] + "\n".join(extra) + "\n" + text[end:]


def make_placo_robot(robot: RobotModel, velocity_safety: float = 0.97) -> PlacoRobot:
    """A placo RobotWrapper of the augmented URDF, in the nominal configuration, its velocity
    limits ``velocity_safety`` times the URDF's (``SolverConfig.velocity_safety``: a little below,
    so that finite differences of the result stay under them)."""
    import placo

    wrapper: PlacoRobot = placo.RobotWrapper(str(robot.urdf_path.parent), placo.Flags.ignore_collisions, augmented_urdf(robot))
    for name, v in zip(robot.joint_names, robot.velocity_limit):
        wrapper.set_velocity_limit(name, velocity_safety * float(v))
    wrapper.state.q = robot.q_nominal.copy()
    wrapper.update_kinematics()
    return wrapper
