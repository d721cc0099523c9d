"""The input samples with their labels and element ids, as PLY, for inspection.

Format: PLY (https://paulbourke.net/dataformats/ply/), binary little-endian,
written with plyfile. One vertex per *valid* input sample (invalid depth or
NaN rows are left out) with:

- ``x, y, z`` (double): the sample's position in metres, in the frame
  ``ExportOptions.frame`` names (input by default, so it overlays the input);
- ``red, green, blue`` (uchar): the colour of its label (``exporters.labels``);
- ``label`` (uchar): its contract label code (0-6);
- ``element`` (int): index into the scene's elements (``scene.json`` order),
  -1 for none;
- ``sample`` (uint): its index in the input (row-major ``v * W + u`` for a
  depth map), so the labels map back to the input.

``include`` selects samples by label: ``structure`` keeps floor, ceiling and
wall samples (codes 1-3), ``objects`` keeps object and clutter samples (4-5),
``both`` keeps every valid sample. The header's comments hold the legend
(``comment label <code> <name>``, ``comment element <index> <id>``) and the frame.
"""

from __future__ import annotations

import io
from typing import ClassVar

import numpy as np
from plyfile import PlyData, PlyElement

from manhattan_mesh.core.meshes import Solids
from manhattan_mesh.core.scene import (
    LABEL_CEILING,
    LABEL_CLUTTER,
    LABEL_FLOOR,
    LABEL_NAMES,
    LABEL_OBJECT,
    LABEL_WALL,
    Reconstruction,
)
from manhattan_mesh.exporters.base import ExportOptions
from manhattan_mesh.exporters.labels import LABEL_COLORS

#: Label codes each ``include`` keeps.
INCLUDED_LABELS: dict[str, tuple[int, ...]] = {
    "structure": (LABEL_FLOOR, LABEL_CEILING, LABEL_WALL),
    "objects": (LABEL_OBJECT, LABEL_CLUTTER),
}

VERTEX_DTYPE = np.dtype([
    ("x", "<f8"), ("y", "<f8"), ("z", "<f8"),
    ("red", "u1"), ("green", "u1"), ("blue", "u1"),
    ("label", "u1"), ("element", "<i4"), ("sample", "<u4"),
])


class PlyExporter:
    """``points.ply``: labelled input samples (open in MeshLab, CloudCompare, Open3D)."""

    name: ClassVar[str] = "ply"
    media_type: ClassVar[str] = "application/x-ply"
    suffix: ClassVar[str] = ".ply"
    stem: ClassVar[str] = "points"
    uses_solids: ClassVar[bool] = False

    def export(self, result: Reconstruction, solids: Solids, options: ExportOptions) -> bytes:
        points_input = result.points_input.reshape(-1, 3)
        labels = result.labels.ravel()
        keep = np.isfinite(points_input).all(axis=1)
        if options.include in INCLUDED_LABELS:
            keep &= np.isin(labels, INCLUDED_LABELS[options.include])
        index = np.flatnonzero(keep)
        points = points_input[index]
        if options.frame == "aligned":
            points = points @ result.scene.frame.matrix.T
        colors = np.array([LABEL_COLORS[k] for k in range(len(LABEL_COLORS))], dtype=np.uint8)
        vertex = np.empty(len(index), dtype=VERTEX_DTYPE)
        vertex["x"], vertex["y"], vertex["z"] = points.T
        vertex["red"], vertex["green"], vertex["blue"] = colors[labels[index]].T
        vertex["label"] = labels[index]
        vertex["element"] = result.element_index.ravel()[index]
        vertex["sample"] = index.astype(np.uint32)
        comments = [
            "manhattan-mesh labelled samples",
            f"frame {options.frame}",
            "units m",
            f"include {options.include}",
            *(f"label {code} {name}" for code, name in LABEL_NAMES.items()),
            *(f"element {k} {e.id}" for k, e in enumerate(result.scene.elements)),
        ]
        ply = PlyData([PlyElement.describe(vertex, "vertex")], text=False,
                      byte_order="<", comments=comments)
        buffer = io.BytesIO()
        ply.write(buffer)
        return buffer.getvalue()
