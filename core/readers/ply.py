"""PLY point clouds (Stanford polygon format), read with ``plyfile``.

Spec: http://paulbourke.net/dataformats/ply/. Ascii and binary, either
endianness, float or double coordinates. Only the ``vertex`` element's
``x``, ``y``, ``z`` are used; other properties (colours, normals) and other
elements (faces) are ignored. Coordinates are taken as metres, input frame.
"""

from __future__ import annotations

import io
import re
from typing import ClassVar

import numpy as np

from core.errors import InvalidInput
from core.inputs import PointCloud
from core.readers._base import DECODE_ERRORS, ReaderKind, ReadRequest, check_points, require

_HEADER_END = re.compile(rb"^end_header[ \t]*\r?$", re.MULTILINE)
_VERTEX_COUNT = re.compile(rb"^element[ \t]+vertex[ \t]+(\d+)", re.MULTILINE)


class PlyReader:
    """PLY point clouds, ascii or binary."""

    name: ClassVar[str] = "ply"
    kind: ClassVar[ReaderKind] = "points"
    suffixes: ClassVar[tuple[str, ...]] = (".ply",)
    description: ClassVar[str] = (
        "PLY point cloud (ascii or binary, float or double); vertex x, y, z in metres"
    )

    def accept(self, head: bytes) -> bool:
        return head.startswith((b"ply\n", b"ply\r\n"))

    def read(self, data: bytes, request: ReadRequest) -> PointCloud:
        """Read the vertices of a PLY file.

        Returns
        -------
        PointCloud
            ``points_input`` : (N, 3) float64, input frame, metres.
        """
        header_end = _HEADER_END.search(data)
        if header_end is None:
            raise InvalidInput(
                f"{request.source} is not a readable PLY file: expected a header ending "
                "in an 'end_header' line, found none"
            )
        # The declared count, before plyfile allocates anything for it.
        declared = _VERTEX_COUNT.search(data, 0, header_end.start())
        if declared is not None:
            check_points(int(declared.group(1)), request)

        plyfile = require("plyfile", "plyfile", "reading PLY")
        try:
            ply = plyfile.PlyData.read(io.BytesIO(data))
        except (plyfile.PlyParseError, *DECODE_ERRORS) as exc:
            raise InvalidInput(
                f"{request.source} is not a readable PLY file (expected a PLY header and "
                f"as many vertices as it declares): {exc}"
            ) from exc

        elements = [element.name for element in ply.elements]
        if "vertex" not in elements:
            raise InvalidInput(
                f"PLY file {request.source} has no 'vertex' element; expected vertices "
                f"with x, y, z, found elements {elements}"
            )
        vertex = ply["vertex"].data
        properties = vertex.dtype.names or ()
        missing = [axis for axis in ("x", "y", "z") if axis not in properties]
        if missing:
            raise InvalidInput(
                f"PLY file {request.source} has vertices without {', '.join(missing)}; "
                f"expected properties x, y, z, found {list(properties)}"
            )
        try:
            points = np.column_stack([vertex["x"], vertex["y"], vertex["z"]]).astype(np.float64)
        except (TypeError, ValueError) as exc:  # list-typed x, say
            raise InvalidInput(
                f"PLY file {request.source}: vertex x, y, z must be scalar numbers: {exc}"
            ) from exc
        return PointCloud(points, source=request.source)
