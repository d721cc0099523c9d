"""The export options' vocabularies and bounds, in one place.

The command line (``--frame``, ``--include``, ``--detail``,
``--wall-thickness``), the service (the export's query parameters) and the
exporters (``ExportOptions``) all take their choices, defaults and bounds
from here. Nothing but the standard library is imported, so building the
command line's parser stays cheap.
"""

from __future__ import annotations

from typing import Literal, get_args

#: Frame of exported geometry: the input's own (overlays the input) or the Manhattan frame.
Frame = Literal["input", "aligned"]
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

__all__ = [
           "DEFAULT_THICKNESS",
           "DETAILS",
           "FRAMES",
           "INCLUDES",
           "MAX_THICKNESS",
           "MIN_THICKNESS",
           "Detail",
           "Frame",
           "Include",
]
