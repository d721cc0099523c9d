"""A third-party exporter, installed through the ``manhattan_mesh.exporters`` entry point.

The tests put this folder on ``sys.path`` (``tests/conftest.py``); its
``mm_stl_plugin-0.1.dist-info/entry_points.txt`` registers ``stl`` as a real
distribution's entry point, so the registry finds it as it would find an
installed package. Binary STL (one solid, every element's triangles).
"""

from __future__ import annotations

import struct
from typing import ClassVar

import numpy as np

from manhattan_mesh.core.scene import Reconstruction
from manhattan_mesh.core.solids import Solids
from manhattan_mesh.exporters.base import ExportOptions, export_items


class StlExporter:
    """Binary STL of the selected solids, in the frame the options name."""

    name: ClassVar[str] = "stl"
    media_type: ClassVar[str] = "model/stl"
    suffix: ClassVar[str] = ".stl"

    def export(self, result: Reconstruction, solids: Solids, options: ExportOptions) -> bytes:
        items = export_items(result, solids, options)
        triangles = [item.vertices[item.triangles] for item in items]
        tri = np.concatenate(triangles) if triangles else np.empty((0, 3, 3))
        normal = np.cross(tri[:, 1] - tri[:, 0], tri[:, 2] - tri[:, 0])
        normal /= np.maximum(np.linalg.norm(normal, axis=1, keepdims=True), 1e-30)
        record = np.zeros(len(tri), dtype=[("n", "<f4", 3), ("v", "<f4", (3, 3)), ("a", "<u2")])
        record["n"], record["v"] = normal, tri
        header = b"manhattan-mesh stl plugin".ljust(80, b" ")
        return header + struct.pack("<I", len(tri)) + record.tobytes()
