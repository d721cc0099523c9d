"""16-bit PGM depth maps (Netpbm P5 binary and P2 ascii).

Spec: https://netpbm.sourceforge.net/doc/pgm.html. The header is
``P5|P2 width height maxval`` with ``#`` comments; 16-bit P5 samples are
big-endian by the spec. Some writers ignore that: the NYU Depth v2 raw
frames shipped with Open3D store theirs little-endian. So both byte orders
are decoded and the one whose values are possible (at most ``maxval``) and
plausible (most pixels at indoor depths after the encoding) wins; a tie
keeps the spec's big-endian. 8-bit PGMs (maxval < 256) cannot hold depth and
are refused.
"""

from __future__ import annotations

import logging
import re
from typing import ClassVar

import numpy as np
from numpy.typing import NDArray

from manhattan_mesh.core.errors import InvalidInput
from manhattan_mesh.core.inputs import DepthFrame
from manhattan_mesh.core.readers._base import DECODE_ERRORS, ReaderKind, ReadRequest, check_pixels
from manhattan_mesh.core.readers._depth import (
    PLAUSIBLE_DEPTH_RANGE_M,
    DepthDecoding,
    build_depth_frame,
    decode_depth,
    resolve_decoding,
)

logger = logging.getLogger(__name__)

#: One header number, after whitespace and ``#`` comments (which run to the line end).
_HEADER_NUMBER = re.compile(rb"(?:\s|#[^\r\n]*)*?(\d+)")
_MAX_16BIT = 65535
_MAX_8BIT = 255


class PgmDepthReader:
    """16-bit PGM depth (P5 binary, either byte order; P2 ascii)."""

    name: ClassVar[str] = "pgm"
    kind: ClassVar[ReaderKind] = "depth"
    suffixes: ClassVar[tuple[str, ...]] = (".pgm",)
    description: ClassVar[str] = (
        "16-bit PGM depth (P5 or P2) in raw units, e.g. NYU Depth v2 raw disparity; "
        "byte order detected"
    )

    def accept(self, head: bytes) -> bool:
        return head[:2] in (b"P5", b"P2") and head[2:3].isspace()

    def read(self, data: bytes, request: ReadRequest) -> DepthFrame:
        """Read a PGM depth map.

        Returns
        -------
        DepthFrame
            ``depth_m`` : (H, W) float64, metres, camera frame, NaN where invalid.
        """
        magic = data[:2]
        if magic not in (b"P5", b"P2") or not data[2:3].isspace():
            raise InvalidInput(
                f"{request.source} is not a PGM file: expected 'P5' or 'P2' and a space, "
                f"got {data[:3]!r}"
            )
        width, height, maxval, offset = _parse_header(data, request)
        check_pixels(height, width, request)
        if maxval <= _MAX_8BIT:
            raise InvalidInput(
                f"PGM file {request.source} has maxval {maxval}, i.e. 8-bit samples, too "
                "few for depth; expected a 16-bit PGM (maxval 256..65535) of raw depth units"
            )
        n_pixels = width * height
        if magic == b"P2":
            raw = _read_ascii(data[offset:], n_pixels, request).reshape(height, width)
            return self._to_frame(raw, maxval, request)

        payload = data[offset : offset + 2 * n_pixels]
        if len(payload) < 2 * n_pixels:
            raise InvalidInput(
                f"PGM file {request.source} is truncated: a {width}x{height} 16-bit image "
                f"needs {2 * n_pixels} bytes of pixels, found {len(payload)}"
            )
        big = np.frombuffer(payload, dtype=">u2").reshape(height, width)
        little = np.frombuffer(payload, dtype="<u2").reshape(height, width)
        decoding = resolve_decoding(big, request)
        scores = [_plausibility(raw, maxval, decoding) for raw in (big, little)]
        if scores[1] > scores[0]:
            logger.debug("%s: 16-bit PGM read little-endian (against the spec)", request.source)
            return self._to_frame(little.astype(np.uint16), maxval, request)
        return self._to_frame(big.astype(np.uint16), maxval, request)

    @staticmethod
    def _to_frame(raw: NDArray[np.generic], maxval: int, request: ReadRequest) -> DepthFrame:
        if int(raw.max(initial=0)) > maxval:
            raise InvalidInput(
                f"PGM file {request.source} has samples up to {int(raw.max())}, above its "
                f"maxval {maxval}; the file is corrupt"
            )
        decoding = resolve_decoding(raw, request)
        return build_depth_frame(decode_depth(raw, decoding), request, decoding)


def _parse_header(data: bytes, request: ReadRequest) -> tuple[int, int, int, int]:
    """Width, height, maxval and the offset of the first sample."""
    numbers: list[int] = []
    position = 2
    for _ in range(3):  # width, height, maxval
        match = _HEADER_NUMBER.match(data, position)
        if match is None:
            raise InvalidInput(
                f"PGM file {request.source} has a broken header: expected "
                f"'{data[:2].decode()} width height maxval', got {data[:40]!r}"
            )
        numbers.append(int(match.group(1)))
        position = match.end()
    width, height, maxval = numbers
    # Exactly one whitespace byte separates maxval from the samples.
    if not data[position : position + 1].isspace():
        raise InvalidInput(
            f"PGM file {request.source} has a broken header: expected whitespace after "
            f"maxval {maxval}, got {data[position : position + 1]!r}"
        )
    if width < 1 or height < 1 or not 0 < maxval <= _MAX_16BIT:
        raise InvalidInput(
            f"PGM file {request.source} declares width {width}, height {height}, maxval "
            f"{maxval}; expected positive sizes and 0 < maxval <= {_MAX_16BIT}"
        )
    return width, height, maxval, position + 1


def _read_ascii(body: bytes, n_pixels: int, request: ReadRequest) -> NDArray[np.int64]:
    tokens = body.split()
    if len(tokens) < n_pixels:
        raise InvalidInput(
            f"PGM file {request.source} is truncated: expected {n_pixels} samples, "
            f"found {len(tokens)}"
        )
    try:
        return np.array(tokens[:n_pixels]).astype(np.int64)
    except DECODE_ERRORS as exc:
        raise InvalidInput(
            f"PGM file {request.source} has a sample that is not a whole number: {exc}"
        ) from exc


def _plausibility(raw: NDArray[np.generic], maxval: int, decoding: DepthDecoding) -> int:
    """How many pixels decode to an indoor depth; -1 when a sample exceeds maxval."""
    if int(raw.max(initial=0)) > maxval:
        return -1
    depth_m = decode_depth(raw, decoding)
    near, far = PLAUSIBLE_DEPTH_RANGE_M
    return int(np.count_nonzero((depth_m >= near) & (depth_m <= far)))
