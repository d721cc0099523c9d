"""16-bit depth PNGs, read with Pillow.

Spec: https://www.w3.org/TR/png/. A depth PNG is one 16-bit grey channel of
raw units (millimetres for Kinect-style sensors, x5000 for TUM, bit-rotated
millimetres for SUN RGB-D); :mod:`core.readers._depth` converts it to
metres. 8-bit and colour PNGs cannot hold depth and are refused. The image
size is checked against the limits from the header, before decoding.
"""

from __future__ import annotations

import io
import struct
from typing import ClassVar

import numpy as np

from manhattan_mesh.core.errors import InputTooLarge, InvalidInput
from manhattan_mesh.core.inputs import DepthFrame
from manhattan_mesh.core.readers._base import (
    DECODE_ERRORS,
    ReaderKind,
    ReadRequest,
    check_pixels,
    require,
)
from manhattan_mesh.core.readers._depth import depth_frame_from_raw

_SIGNATURE = b"\x89PNG\r\n\x1a\n"
#: Signature (8) + IHDR length and type (8) + width and height (2 x 4, big-endian).
_IHDR_SIZE_END = 24
#: Pillow modes of one 16-bit (or wider) grey channel.
_DEPTH_MODES = ("I;16", "I;16B", "I;16L", "I")


class PngDepthReader:
    """16-bit single-channel depth PNGs (raw units)."""

    name: ClassVar[str] = "png"
    kind: ClassVar[ReaderKind] = "depth"
    suffixes: ClassVar[tuple[str, ...]] = (".png",)
    description: ClassVar[str] = (
        "16-bit greyscale depth PNG in raw units (depth_scale per metre; SUN RGB-D encoding)"
    )

    def accept(self, head: bytes) -> bool:
        return head.startswith(_SIGNATURE)

    def read(self, data: bytes, request: ReadRequest) -> DepthFrame:
        """Read a depth PNG.

        Returns
        -------
        DepthFrame
            ``depth_m`` : (H, W) float64, metres, camera frame, NaN where invalid.
        """
        # The size from the IHDR chunk, which the spec puts first, before any
        # library allocates or inflates anything (Pillow's MAX_IMAGE_PIXELS idea).
        if data[12:16] == b"IHDR" and len(data) >= _IHDR_SIZE_END:
            width, height = struct.unpack(">II", data[16:_IHDR_SIZE_END])
            check_pixels(height, width, request)
        image_module = require("PIL.Image", "pillow", "reading PNG depth")
        try:
            with image_module.open(io.BytesIO(data), formats=["PNG"]) as image:
                # Pillow has read the header only; decoding waits for load().
                if image.mode not in _DEPTH_MODES:
                    raise InvalidInput(
                        f"{request.source} is a PNG with Pillow mode {image.mode!r} "
                        f"({_describe_mode(image.mode)}); a depth PNG must be a single "
                        "16-bit grey channel of raw depth units"
                    )
                image.load()
                raw = np.asarray(image)
        except image_module.DecompressionBombError as exc:
            raise InputTooLarge(f"{request.source}: {exc}") from exc
        except DECODE_ERRORS as exc:
            raise InvalidInput(
                f"{request.source} is not a readable PNG (expected a complete 16-bit "
                f"greyscale PNG): {exc}"
            ) from exc
        return depth_frame_from_raw(raw, request)


def _describe_mode(mode: str) -> str:
    if mode in ("1", "L", "P", "LA", "PA", "La"):
        return "8 bits per pixel, too few for depth"
    if mode in ("RGB", "RGBA", "RGBX", "CMYK"):
        return "colour, not depth"
    return "not a single 16-bit channel"
