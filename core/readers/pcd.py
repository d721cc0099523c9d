"""PCD point clouds (Point Cloud Library), read with ``pypcd4``.

Spec: https://pointclouds.org/documentation/tutorials/pcd_file_format.html.
Ascii, binary and binary_compressed (LZF) data; fields other than ``x``,
``y``, ``z`` are ignored. Organised clouds (HEIGHT > 1) keep their NaN
points, which the pipeline treats as missing, and their image grid
(``PointCloud.organised_shape``): such a cloud is in a camera's frame. Coordinates are metres, input
frame.
"""

from __future__ import annotations

import io
import re
from typing import ClassVar

import numpy as np

from core.errors import InvalidInput
from core.inputs import PointCloud
from core.readers._base import DECODE_ERRORS, ReaderKind, ReadRequest, check_points, require

_DATA_LINE = re.compile(rb"^DATA[ \t]+(\S+)", re.MULTILINE)
_POINTS_LINE = re.compile(rb"^POINTS[ \t]+(\d+)", re.MULTILINE)
_SIZE_LINES = re.compile(rb"^(WIDTH|HEIGHT)[ \t]+(\d+)", re.MULTILINE)


class PcdReader:
    """PCL point clouds: ascii, binary, binary_compressed."""

    name: ClassVar[str] = "pcd"
    kind: ClassVar[ReaderKind] = "points"
    suffixes: ClassVar[tuple[str, ...]] = (".pcd",)
    description: ClassVar[str] = (
        "PCL point cloud (ascii, binary or binary_compressed); fields x, y, z in metres"
    )

    def accept(self, head: bytes) -> bool:
        return head.startswith((b"# .PCD", b"VERSION"))

    def read(self, data: bytes, request: ReadRequest) -> PointCloud:
        """Read the x, y, z fields of a PCD file.

        Returns
        -------
        PointCloud
            ``points_input`` : (N, 3) float64, input frame, metres.
        """
        data_line = _DATA_LINE.search(data)
        if data_line is None:
            raise InvalidInput(
                f"{request.source} is not a readable PCD file: expected a header ending in "
                "a 'DATA ascii|binary|binary_compressed' line, found none"
            )
        header = data[: data_line.start()]
        # The declared size, before pypcd4 allocates or decompresses anything.
        declared = _POINTS_LINE.search(header)
        if declared is not None:
            check_points(int(declared.group(1)), request)
        else:
            sizes = {key: int(value) for key, value in _SIZE_LINES.findall(header)}
            check_points(sizes.get(b"WIDTH", 0) * sizes.get(b"HEIGHT", 1), request)

        pypcd4 = require("pypcd4", "pypcd4", "reading PCD")
        try:
            cloud = pypcd4.PointCloud.from_fileobj(io.BufferedReader(io.BytesIO(data)))
        except DECODE_ERRORS as exc:
            raise InvalidInput(
                f"{request.source} is not a readable PCD file (expected a PCD v0.7 header "
                f"and the data it declares): {type(exc).__name__}: {exc}"
            ) from exc

        n_declared = int(cloud.metadata.points)
        n_read = len(cloud.pc_data)
        if n_read != n_declared:
            raise InvalidInput(
                f"PCD file {request.source} is truncated: the header declares {n_declared} "
                f"points, the data holds {n_read}"
            )
        fields = tuple(cloud.fields)
        missing = [axis for axis in ("x", "y", "z") if axis not in fields]
        if missing:
            raise InvalidInput(
                f"PCD file {request.source} has no field {', '.join(missing)}; expected "
                f"fields x, y, z, found {list(fields)}"
            )
        points = np.asarray(cloud.numpy(("x", "y", "z")), dtype=np.float64)
        width, height = int(cloud.metadata.width), int(cloud.metadata.height)
        # HEIGHT > 1: an organised cloud, a camera's image grid in its own frame.
        organised = (height, width) if height > 1 and width * height == len(points) else None
        return PointCloud(points, source=request.source, organised_shape=organised)
