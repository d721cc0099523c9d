"""Text point clouds: ``x y z`` per line (``.xyz``, ``.csv``, ``.txt``).

No formal spec; the common denominator of CloudCompare, MeshLab and
spreadsheet exports: whitespace- or comma-separated columns, the first three
being x, y, z in metres (input frame), extra columns (colours, normals,
intensities) ignored, ``#`` comments, and at most one header line of names
(``x,y,z,r,g,b``). ``nan`` marks a missing point. Text has no signature, so
this reader is chosen by suffix or by ``input_format``.
"""

from __future__ import annotations

import io
import re
from typing import ClassVar, NamedTuple

import numpy as np

from manhattan_mesh.core.errors import InvalidInput
from manhattan_mesh.core.inputs import PointCloud
from manhattan_mesh.core.readers._base import (
    DECODE_ERRORS,
    ReaderKind,
    ReadRequest,
    check_points,
    is_number,
)

#: A line that is neither blank nor a comment.
_CONTENT_LINE = re.compile(r"^[ \t]*[^\s#].*$", re.MULTILINE)
_CONTENT_LINE_BYTES = re.compile(rb"^[ \t]*[^\s#].*$", re.MULTILINE)
#: Where a content line starts (what is counted, without copying the lines).
_CONTENT_START_BYTES = re.compile(rb"^[ \t]*[^\s#]", re.MULTILINE)
_FIELD_SEPARATOR = re.compile(r"[,;\s]+")


class XyzReader:
    """Text point clouds, one ``x y z [...]`` row per line."""

    name: ClassVar[str] = "xyz"
    kind: ClassVar[ReaderKind] = "points"
    suffixes: ClassVar[tuple[str, ...]] = (".xyz", ".csv", ".txt")
    description: ClassVar[str] = (
        "text point cloud: x y z in metres per line, whitespace or comma separated, "
        "optional header line, extra columns ignored"
    )

    def accept(self, head: bytes) -> bool:
        return False  # text has no signature; chosen by suffix

    def read(self, data: bytes, request: ReadRequest) -> PointCloud:
        """Read the first three columns of a text table.

        Returns
        -------
        PointCloud
            ``points_input`` : (N, 3) float64, input frame, metres.
        """
        # ASCII is UTF-8 as it stands: no decoding, and loadtxt reads the bytes.
        text: str | bytes = data
        if not data.isascii():
            try:
                text = data.decode("utf-8-sig")
            except UnicodeDecodeError as exc:
                raise InvalidInput(
                    f"{request.source} is not a text point cloud: expected UTF-8 text with "
                    f"x y z columns, got undecodable bytes ({exc})"
                ) from exc

        first = _find_content_line(text)
        if first is None:
            raise InvalidInput(
                f"{request.source} holds no points: expected lines of x y z, found only "
                "blank or comment lines"
            )
        tokens = _FIELD_SEPARATOR.split(first.line.strip())
        has_header = not all(is_number(token) for token in tokens[:3])
        if has_header:
            body_start = first.end
            first_row = _find_content_line(text, body_start)
            if first_row is None:
                raise InvalidInput(
                    f"{request.source} holds no points: expected rows of x y z after the "
                    f"header line {first.line.strip()!r}, found none"
                )
        else:
            body_start = first.start
            first_row = first
        _check_rows(data, has_header, request)

        row = first_row.line
        delimiter = "," if "," in row else ";" if ";" in row else None
        stream: io.BytesIO | io.StringIO = (
            io.BytesIO(data) if isinstance(text, bytes) else io.StringIO(text)
        )
        stream.seek(body_start)  # the bytes (or text) are shared, not copied
        try:
            points = np.loadtxt(
                stream,
                dtype=np.float64,
                delimiter=delimiter,
                comments="#",
                usecols=(0, 1, 2),
                ndmin=2,
            )
        except DECODE_ERRORS as exc:
            raise InvalidInput(
                f"{request.source} is not a readable text point cloud (expected at least "
                "three numeric columns x y z on every line, separated by whitespace or "
                f"commas): {exc}"
            ) from exc
        return PointCloud(points, source=request.source)


class _Line(NamedTuple):
    start: int
    end: int
    line: str


def _find_content_line(text: str | bytes, start: int = 0) -> _Line | None:
    """The first line at or after ``start`` that is neither blank nor a comment."""
    if isinstance(text, bytes):  # ASCII
        found = _CONTENT_LINE_BYTES.search(text, start)
        return None if found is None else _Line(*found.span(), found.group().decode("ascii"))
    match = _CONTENT_LINE.search(text, start)
    return None if match is None else _Line(*match.span(), match.group())


def _check_rows(data: bytes, has_header: bool, request: ReadRequest) -> None:
    """Every content line is a point, but for the header: check the count against the limit.

    Lines are a bound (content lines are fewer); only a file whose lines exceed
    the limit has its content lines counted, exactly, for the check and the message.
    """
    limit = request.limits.max_points
    if limit is None or data.count(b"\n") + 1 - has_header <= limit:
        return
    check_points(len(_CONTENT_START_BYTES.findall(data)) - has_header, request)
