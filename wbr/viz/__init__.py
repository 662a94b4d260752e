"""Browser viewer: a self-contained HTML page playing a robot trajectory beside the human skeleton."""

from wbr.viz.html import viewer_html, write_viewer
from wbr.viz.meshes import VisualMesh, decimate, robot_visual_meshes

__all__ = ["VisualMesh", "decimate", "robot_visual_meshes", "viewer_html", "write_viewer"]
