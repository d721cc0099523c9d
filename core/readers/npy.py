"""NumPy ``.npy`` arrays: ``(N, 3)`` points, ``(H, W, 3)`` organised points or an
``(H, W)`` depth map.

Format: https://numpy.org/doc/stable/reference/generated/numpy.lib.format.html.
Read without pickles. The shape in the header decides: ``(N, 3)`` is a point
cloud (metres, input frame), ``(H, W, 3)`` an organised cloud (a camera's image
grid of points, in that camera's frame), any other 2-D shape a depth map
(float metres, or integer raw units with a depth scale). The header is checked against the
limits before the array is loaded.
"""

from __future__ import annotations

import io
from typing import ClassVar

import numpy as np

from manhattan_mesh.core.errors import InvalidInput
from manhattan_mesh.core.inputs import DepthFrame, PointCloud
from manhattan_mesh.core.readers._base import (
    DECODE_ERRORS,
    ReaderKind,
    ReadRequest,
    check_pixels,
    check_points,
)
from manhattan_mesh.core.readers._depth import depth_frame_from_raw

_MAGIC = b"\x93NUMPY"
#: Narrower arrays are tables, not images (DepthFrame's own minimum size).
_MIN_DEPTH_SIDE_PX = 8


class NpyReader:
    """NumPy arrays: (N, 3) or organised (H, W, 3) points in metres, or an (H, W) depth map."""

    name: ClassVar[str] = "npy"
    kind: ClassVar[ReaderKind] = "points"
    suffixes: ClassVar[tuple[str, ...]] = (".npy",)
    description: ClassVar[str] = (
        "NumPy .npy: (N, 3) points in metres, organised (H, W, 3) points, or an (H, W) "
        "depth map (float metres or integer raw units)"
    )

    def accept(self, head: bytes) -> bool:
        return head.startswith(_MAGIC)

    def read(self, data: bytes, request: ReadRequest) -> DepthFrame | PointCloud:
        """Read one array; its shape decides between points and depth.

        Returns
        -------
        PointCloud or DepthFrame
            ``points_input`` : (N, 3) float64, input frame, metres; or
            ``depth_m`` : (H, W) float64, metres, camera frame.
        """
        stream = io.BytesIO(data)
        try:
            version = np.lib.format.read_magic(stream)
            if version == (1, 0):
                shape, _, dtype = np.lib.format.read_array_header_1_0(stream)
            else:
                shape, _, dtype = np.lib.format.read_array_header_2_0(stream)
        except DECODE_ERRORS as exc:
            raise InvalidInput(
                f"{request.source} is not a readable .npy file (expected the NumPy "
                f"format's magic and header): {exc}"
            ) from exc

        if dtype.hasobject or dtype.names is not None or not (
            np.issubdtype(dtype, np.number) and not np.issubdtype(dtype, np.complexfloating)
        ):
            raise InvalidInput(
                f".npy file {request.source} holds dtype {dtype}; expected real numbers "
                "(float metres, or integer raw depth units)"
            )
        is_points = len(shape) == 2 and shape[1] == 3
        is_organised = len(shape) == 3 and shape[2] == 3 and min(shape[:2]) > 1
        if is_points:
            check_points(int(shape[0]), request)
        elif is_organised:
            check_points(int(shape[0]) * int(shape[1]), request)
        elif len(shape) == 2 and min(shape) >= _MIN_DEPTH_SIDE_PX:
            check_pixels(int(shape[0]), int(shape[1]), request)
        else:
            raise InvalidInput(
                f".npy file {request.source} has shape {shape}; expected (N, 3) points, "
                f"(H, W, 3) organised points or an (H, W) depth map of at least "
                f"{_MIN_DEPTH_SIDE_PX}x{_MIN_DEPTH_SIDE_PX} pixels"
            )

        stream.seek(0)
        try:
            array = np.load(stream, allow_pickle=False)
        except DECODE_ERRORS as exc:
            raise InvalidInput(
                f".npy file {request.source} is truncated or corrupt (expected a "
                f"{dtype} array of shape {shape}): {exc}"
            ) from exc
        if is_points:
            return PointCloud(array, source=request.source)
        if is_organised:
            height, width = int(shape[0]), int(shape[1])
            return PointCloud(array.reshape(height * width, 3), source=request.source,
                              organised_shape=(height, width))
        return depth_frame_from_raw(array, request)
