"""The export options' vocabularies and bounds, in one place.

The command line (``--frame``, ``--include``, ``--detail``,
``--wall-thickness``, ``--no-physics``, ``--map-resolution``,
``--robot-height``), the service (the export's query parameters) and the
exporters (``ExportOptions``) all take their choices, defaults and bounds
from here. Nothing but the standard library is imported, so building the
command line's parser stays cheap.
"""

from __future__ import annotations

from typing import Literal, get_args

#: Frame of exported geometry: the input's own (overlays the input), the Manhattan frame,
#: or the world frame of a posed sequence's poses (the same as its input frame: a
#: sequence is reconstructed in the world frame; only a sequence has one).
Frame = Literal["input", "aligned", "world"]
#: What an export holds: the room structure, the objects, or both.
Include = Literal["structure", "objects", "both"]
#: Objects as their cuboids, or as their detail meshes where they have one.
Detail = Literal["cuboids", "mesh"]

FRAMES: tuple[str, ...] = get_args(Frame)
INCLUDES: tuple[str, ...] = get_args(Include)
DETAILS: tuple[str, ...] = get_args(Detail)

#: Thickness of wall solids and floor and ceiling slabs, m: default and bounds.
DEFAULT_THICKNESS = 0.1
MIN_THICKNESS = 0.01
MAX_THICKNESS = 1.0

#: Cell size of 2-D occupancy maps (``nav2``, ``rosbag``), m: default (ROS 2
#: navigation's usual 5 cm) and bounds.
DEFAULT_MAP_RESOLUTION = 0.05
MIN_MAP_RESOLUTION = 0.005
MAX_MAP_RESOLUTION = 1.0

#: The robot's height band above the floor, m: what reaches into it is an obstacle in
#: an occupancy map. Defaults and the largest height allowed.
DEFAULT_ROBOT_MIN_HEIGHT = 0.05
DEFAULT_ROBOT_MAX_HEIGHT = 1.8
MAX_ROBOT_HEIGHT = 10.0

__all__ = [
           "DEFAULT_MAP_RESOLUTION",
           "DEFAULT_ROBOT_MAX_HEIGHT",
           "DEFAULT_ROBOT_MIN_HEIGHT",
           "DEFAULT_THICKNESS",
           "DETAILS",
           "FRAMES",
           "INCLUDES",
           "MAX_MAP_RESOLUTION",
           "MAX_ROBOT_HEIGHT",
           "MAX_THICKNESS",
           "MIN_MAP_RESOLUTION",
           "MIN_THICKNESS",
           "Detail",
           "Frame",
           "Include",
]
