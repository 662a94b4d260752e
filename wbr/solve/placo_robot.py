"""Build the placo robot for the solver: the URDF plus fixed frames for keypoints and soles.

placo is given the URDF without its ``<visual>`` and ``<collision>`` elements: the solver never
uses placo's meshes (its collision model is wbr's own, ``wbr.solve.collision_model``, built from
``RobotModel.collision_model``), and loading them is most of the cost of building the wrapper.
Kinematics, inertias and limits come from the other elements, so the model is the same.
"""

from __future__ import annotations

import re
import xml.etree.ElementTree as ET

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


def without_geometry(urdf_text: str) -> str:
    """URDF text with every link's ``<visual>`` and ``<collision>`` elements removed."""
    root = ET.fromstring(urdf_text)
    for link in root.iter("link"):
        for child in [c for c in link if c.tag in ("visual", "collision")]:
            link.remove(child)
    return ET.tostring(root, encoding="unicode")


def make_placo_robot(robot: RobotModel, velocity_safety: float = 0.97) -> PlacoRobot:
    """A placo RobotWrapper of the augmented URDF (no meshes: ``without_geometry``), in the nominal
    configuration, its velocity limits ``velocity_safety`` times the URDF's
    (``SolverConfig.velocity_safety``: a little below, so that finite differences of the result
    stay under them). Its collision and visual models start empty."""
    import placo

    text = without_geometry(augmented_urdf(robot))
    wrapper: PlacoRobot = placo.RobotWrapper(str(robot.urdf_path.parent), placo.Flags.ignore_collisions, text)
    for name, v in zip(robot.joint_names, robot.velocity_limit):
        wrapper.set_velocity_limit(name, velocity_safety * float(v))
    wrapper.state.q = robot.q_nominal.copy()
    wrapper.update_kinematics()
    return wrapper
