"""The 3D browser viewer of recorded runs (`stridelab view`), built on viser: the robot from
the URDF every engine loads, replayed with its support polygon, ZMP and ZMP_d, ground forces,
footprints at impacts and the feet midpoints' path; served live or exported to one HTML file."""

from .app import export_html, serve
from .scene import RobotScene, RunData, load_run

__all__ = ["RobotScene", "RunData", "export_html", "load_run", "serve"]
