"""Single-channel TIFF depth maps, read with ``tifffile``.

Spec: TIFF 6.0 (https://www.itu.int/itudoc/itu-t/com16/tiff-fx/docs/tiff6.pdf).
Float samples are metres; integer samples are raw units with a depth scale.
The first page is read; its size is checked against the limits before the
pixels are decoded.
"""

from __future__ import annotations

import io
from typing import ClassVar

from manhattan_mesh.core.errors import InvalidInput
from manhattan_mesh.core.inputs import DepthFrame
from manhattan_mesh.core.readers._base import (
    DECODE_ERRORS,
    ReaderKind,
    ReadRequest,
    check_pixels,
    require,
)
from manhattan_mesh.core.readers._depth import depth_frame_from_raw

#: Classic and BigTIFF byte-order marks with their magic numbers (42, 43).
_SIGNATURES = (b"II*\x00", b"MM\x00*", b"II+\x00", b"MM\x00+")


class TiffDepthReader:
    """Single-channel TIFF depth: float metres or integer raw units."""

    name: ClassVar[str] = "tiff"
    kind: ClassVar[ReaderKind] = "depth"
    suffixes: ClassVar[tuple[str, ...]] = (".tif", ".tiff")
    description: ClassVar[str] = (
        "single-channel TIFF depth map: float32/float64 metres, or integer raw units"
    )

    def accept(self, head: bytes) -> bool:
        return head.startswith(_SIGNATURES)

    def read(self, data: bytes, request: ReadRequest) -> DepthFrame:
        """Read the first page of a TIFF as a depth map.

        Returns
        -------
        DepthFrame
            ``depth_m`` : (H, W) float64, metres, camera frame, NaN where invalid.
        """
        tifffile = require("tifffile", "tifffile", "reading TIFF depth")
        try:
            with tifffile.TiffFile(io.BytesIO(data)) as tiff:
                if not tiff.pages:
                    raise InvalidInput(f"TIFF file {request.source} has no image")
                page = tiff.pages.first
                shape = tuple(int(n) for n in page.shape if n != 1)
                if len(shape) != 2:
                    raise InvalidInput(
                        f"TIFF file {request.source} has image shape {tuple(page.shape)}; "
                        "a depth map must be a single channel (H, W)"
                    )
                check_pixels(shape[0], shape[1], request)
                raw = page.asarray().reshape(shape)
        except DECODE_ERRORS as exc:
            raise InvalidInput(
                f"{request.source} is not a readable TIFF (expected a complete "
                f"single-channel TIFF): {exc}"
            ) from exc
        return depth_frame_from_raw(raw, request)
