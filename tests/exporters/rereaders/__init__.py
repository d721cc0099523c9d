"""Re-readers of every built-in export format, one module per format.

Each module has ``reread(data, result, solids, options)``: it parses the bytes
with an independent library (trimesh for OBJ and glTF, usd-core for USD,
plyfile for PLY, Pillow for PNG, NumPy for NPY and NPZ, jsonschema for JSON and the
scene graph, PyYAML and Pillow for the nav2 map, rosbags for the ROS 2 bag,
IfcOpenShell for IFC, xml.etree for SVG), checks what only that format carries,
and returns the mesh elements it found as ``{element_id: Reread}`` (empty for
formats without meshes), each with the metadata the format carries for it (glTF
``extras``, USD ``customData``, the OBJ ``#@`` comment, the IFC ``ManhattanMesh``
property set), as plain JSON-like values. The generic round-trip test
(``test_roundtrip.py``) compares those with the solids.
"""

from __future__ import annotations

import importlib
from collections.abc import Callable
from dataclasses import dataclass, field
from typing import Any

import numpy as np
from numpy.typing import NDArray

from manhattan_mesh.core.scene import Reconstruction
from manhattan_mesh.core.solids import Solids
from manhattan_mesh.exporters.base import ExportOptions


@dataclass(frozen=True)
class Reread:
    """One element as read back: its class, its mesh in the export's frame, its metadata."""

    label: str
    vertices: NDArray[np.float64]  # (V, 3), m, frame as options.frame
    triangles: NDArray[np.int64]  # (F, 3)
    metadata: dict[str, Any] = field(default_factory=dict)
    #: False for a format that stores the solid as a profile and a depth (IFC): a corner of
    #: the solid's mesh on a straight edge is then no vertex read back, only on its surface.
    vertices_exact: bool = True


RereadFn = Callable[[bytes, Reconstruction, Solids, ExportOptions], dict[str, Reread]]

#: Built-in exporter name -> module of tests/exporters/rereaders.
MODULES: dict[str, str] = {
    "floorplan": "floorplan",
    "floorplan_png": "floorplan",
    "frame_labels": "labels",
    "glb": "gltf",
    "gltf": "gltf",
    "ifc": "ifc",
    "json": "json_",
    "labels": "labels",
    "labels_png": "labels",
    "nav2": "nav2",
    "obj": "obj",
    "ply": "ply",
    "rosbag": "rosbag",
    "scenegraph": "scenegraph",
    "preview": "preview",
    "usda": "usd",
    "usdc": "usd",
    "usdz": "usd",
}


def rereader(name: str) -> RereadFn:
    """The re-reader of built-in format ``name``."""
    module = importlib.import_module(f"{__name__}.{MODULES[name]}")
    return module.reread  # type: ignore[no-any-return]
