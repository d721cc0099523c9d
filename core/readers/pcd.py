"""PCD point clouds (Point Cloud Library).

Spec: https://pointclouds.org/documentation/tutorials/pcd_file_format.html.
Ascii, binary and binary_compressed (LZF) data; fields other than ``x``,
``y``, ``z`` are ignored. Organised clouds (HEIGHT > 1) keep their NaN
points, which the pipeline treats as missing, and their image grid
(``PointCloud.organised_shape``): such a cloud is in a camera's frame.
Coordinates are metres, input frame.

The header is parsed and checked here before any data is touched: FIELDS,
SIZE, TYPE and COUNT must agree (COUNT may be left out: 1 each, as the spec
says), WIDTH x HEIGHT must equal POINTS (PCL's ``PCDReader::readHeader``
refuses the same), and the bytes the declared points need must be present.
Then x, y, z are read in one step: ``np.frombuffer`` of the binary rows
(little-endian, as PCL writes them on every platform it runs on), of each
field's column after LZF decompression for binary_compressed (PCL's
``PCDWriter::writeBinaryCompressed`` stores the fields one after the other),
and ``np.loadtxt`` of ascii lines. Ascii lines that do not hold one value per
field are read with ``pypcd4``, as before, for its messages.
"""

from __future__ import annotations

import io
import re
import struct
import warnings
from dataclasses import dataclass
from typing import Any, ClassVar

import numpy as np
from numpy.typing import NDArray

from manhattan_mesh.core.errors import InvalidInput
from manhattan_mesh.core.inputs import PointCloud
from manhattan_mesh.core.readers._base import (
    DECODE_ERRORS,
    ReaderKind,
    ReadRequest,
    check_points,
    require,
)
from manhattan_mesh.core.readers._rows import xyz_from_rows

_DATA_LINE = re.compile(rb"^DATA[ \t]+(\S+)", re.MULTILINE)
_AXES = ("x", "y", "z")
#: TYPE and SIZE -> numpy code; the combinations PCL writes.
_TYPES: dict[tuple[str, int], str] = {
    ("F", 4): "f4", ("F", 8): "f8",
    ("I", 1): "i1", ("I", 2): "i2", ("I", 4): "i4", ("I", 8): "i8",
    ("U", 1): "u1", ("U", 2): "u2", ("U", 4): "u4", ("U", 8): "u8",
}
#: DATA values; "binaryscompressed" is what some old writers spell (pypcd4 accepts it too).
_ENCODINGS = {"ascii": "ascii", "binary": "binary", "binary_compressed": "binary_compressed",
              "binaryscompressed": "binary_compressed"}
#: Most output bytes one LZF input byte can give: a back reference of 3 bytes copies
#: at most 264 (liblzf, lzf_d.c). A larger declared size cannot be LZF data.
_LZF_MAX_RATIO = 88
#: Bytes before the compressed data: its compressed and uncompressed sizes (uint32).
_COMPRESSED_SIZES = struct.Struct("<II")


@dataclass(frozen=True, slots=True)
class _Field:
    name: str
    dtype: str  # numpy code, "f4"
    count: int

    @property
    def size(self) -> int:
        """Bytes of this field in one point."""
        return np.dtype(self.dtype).itemsize * self.count


@dataclass(frozen=True, slots=True)
class _Header:
    fields: tuple[_Field, ...]
    width: int
    height: int
    points: int
    encoding: str  # "ascii", "binary" or "binary_compressed"
    body_start: int  # offset of the first byte after the DATA line

    @property
    def point_size(self) -> int:
        return sum(f.size for f in self.fields)

    @property
    def n_values(self) -> int:
        """Numbers per point in ascii data."""
        return sum(f.count for f in self.fields)


def _not_pcd(source: str, detail: str) -> InvalidInput:
    return InvalidInput(
        f"{source} is not a readable PCD file (expected a PCD v0.7 header and the data it "
        f"declares): {detail}"
    )


def _whole_numbers(key: str, words: list[str], source: str) -> list[int]:
    try:
        return [int(w) for w in words]
    except ValueError:
        raise _not_pcd(source, f"{key} must be whole numbers, got {' '.join(words)!r}") from None


def _parse_header(data: bytes, request: ReadRequest) -> _Header:
    """The header up to its DATA line, checked; the declared size against the limits first."""
    source = request.source
    data_line = _DATA_LINE.search(data)
    if data_line is None:
        raise InvalidInput(
            f"{source} is not a readable PCD file: expected a header ending in "
            "a 'DATA ascii|binary|binary_compressed' line, found none"
        )
    line_end = data.find(b"\n", data_line.end())
    body_start = len(data) if line_end < 0 else line_end + 1
    try:
        text = data[: data_line.end()].decode("utf-8")
    except UnicodeDecodeError as exc:
        raise _not_pcd(source, f"the header is not text ({exc})") from exc

    entries: dict[str, list[str]] = {}
    for line in text.splitlines():
        words = line.split()
        if len(words) >= 2 and not words[0].startswith("#"):
            entries.setdefault(words[0].upper(), words[1:])  # the first of a repeated key

    numbers = {key: _whole_numbers(key, entries[key][:1], source)[0]
               for key in ("WIDTH", "HEIGHT", "POINTS") if key in entries}
    # The declared size, before anything is checked or allocated for it.
    declared = numbers.get("POINTS", numbers.get("WIDTH", 0) * numbers.get("HEIGHT", 1))
    check_points(declared, request)

    for key in ("FIELDS", "SIZE", "TYPE", "WIDTH", "POINTS"):
        if key not in entries:
            raise _not_pcd(source, f"the header has no {key} line")
    names = entries["FIELDS"]
    sizes = _whole_numbers("SIZE", entries["SIZE"], source)
    counts = _whole_numbers("COUNT", entries.get("COUNT", ["1"] * len(names)), source)
    types = [t.upper() for t in entries["TYPE"]]
    for key, values in (("SIZE", sizes), ("TYPE", types), ("COUNT", counts)):
        if len(values) != len(names):
            raise _not_pcd(
                source, f"FIELDS names {len(names)} fields ({' '.join(names)}) but {key} has "
                f"{len(values)} entries"
            )
    fields = []
    for name, pcd_type, size, count in zip(names, types, sizes, counts, strict=True):
        if (pcd_type, size) not in _TYPES:
            raise _not_pcd(
                source, f"field {name!r} has TYPE {pcd_type!r} and SIZE {size}; expected F with "
                "SIZE 4 or 8, or I or U with SIZE 1, 2, 4 or 8"
            )
        if count < 1:
            raise _not_pcd(source, f"field {name!r} has COUNT {count}; expected 1 or more")
        fields.append(_Field(name, _TYPES[pcd_type, size], count))

    width, points = numbers["WIDTH"], numbers["POINTS"]
    height = numbers.get("HEIGHT", 1)
    if min(width, height, points) < 0:
        raise _not_pcd(source, f"WIDTH {width}, HEIGHT {height} and POINTS {points} must not "
                       "be negative")
    if width * height != points:
        raise _not_pcd(
            source, f"WIDTH x HEIGHT is {width} x {height} = {width * height} points but "
            f"POINTS is {points}"
        )
    encoding = _ENCODINGS.get(data_line.group(1).decode("utf-8", "replace").lower())
    if encoding is None:
        raise _not_pcd(source, f"DATA {data_line.group(1).decode('utf-8', 'replace')!r}; "
                       "expected ascii, binary or binary_compressed")
    return _Header(tuple(fields), width, height, points, encoding, body_start)


def _check_axes(header: _Header, source: str) -> dict[str, int]:
    """Where x, y, z are among the fields (an index each); InvalidInput when one is missing."""
    names = [f.name for f in header.fields]
    missing = [axis for axis in _AXES if axis not in names]
    if missing:
        raise InvalidInput(
            f"PCD file {source} has no field {', '.join(missing)}; expected "
            f"fields x, y, z, found {names}"
        )
    for axis in _AXES:
        field = header.fields[names.index(axis)]
        if names.count(axis) > 1 or field.count != 1:
            raise InvalidInput(
                f"PCD file {source}: fields x, y, z must each appear once with COUNT 1; "
                f"field {axis!r} has COUNT {field.count} and appears {names.count(axis)} times"
            )
    return {axis: names.index(axis) for axis in _AXES}


def _check_size(header: _Header, data: bytes, source: str) -> None:
    """Raise ``InvalidInput`` when the data cannot hold the declared points.

    Compared before anything is allocated: binary rows are ``POINTS`` times the
    point size; an ascii number needs a character and a separator.
    """
    available = len(data) - header.body_start
    n = header.points
    if header.encoding == "binary":
        if n * header.point_size > available:
            raise InvalidInput(
                f"PCD file {source} is truncated: the header declares {n} points, the data "
                f"holds {available // header.point_size}"
            )
    elif header.encoding == "ascii":
        need = 2 * n * header.n_values - 1
        if need > available:
            raise InvalidInput(
                f"PCD file {source} is truncated: the header declares {n} points of "
                f"{header.n_values} values, which need at least {need} bytes of text; the "
                f"data has {available}"
            )


def _read_binary(data: bytes, header: _Header, at: dict[str, int]) -> NDArray[Any]:
    starts = np.cumsum([0] + [f.size for f in header.fields])
    columns = [(int(starts[at[a]]), "<" + header.fields[at[a]].dtype) for a in _AXES]
    return xyz_from_rows(data, header.body_start, header.points, header.point_size, columns)


def _read_compressed(
    data: bytes, header: _Header, at: dict[str, int], source: str
) -> NDArray[np.float64]:
    n = header.points
    points = np.empty((n, 3), dtype=np.float64)
    if n == 0:
        return points
    start = header.body_start + _COMPRESSED_SIZES.size
    if start > len(data):
        raise InvalidInput(
            f"PCD file {source} is truncated: binary_compressed data starts with its two "
            f"sizes (8 bytes), {len(data) - header.body_start} bytes are present"
        )
    compressed, uncompressed = _COMPRESSED_SIZES.unpack_from(data, header.body_start)
    expected = n * header.point_size
    if uncompressed != expected:
        raise InvalidInput(
            f"PCD file {source}: the binary_compressed data declares {uncompressed} bytes "
            f"uncompressed; {n} points of {header.point_size} bytes are {expected}"
        )
    if compressed > len(data) - start:
        raise InvalidInput(
            f"PCD file {source} is truncated: the header declares {n} points in {compressed} "
            f"compressed bytes, the data holds {len(data) - start}"
        )
    if uncompressed > _LZF_MAX_RATIO * compressed:
        raise InvalidInput(
            f"PCD file {source}: {compressed} bytes of LZF data cannot expand to the "
            f"{uncompressed} bytes {n} points need"
        )
    lzf = require("lzf", "python-neo-lzf", "reading binary_compressed PCD")
    try:
        raw = lzf.decompress(data[start : start + compressed], uncompressed)
    except ValueError as exc:
        raise InvalidInput(
            f"PCD file {source}: the binary_compressed data is not valid LZF: {exc}"
        ) from exc
    if raw is None or len(raw) != uncompressed:
        raise InvalidInput(
            f"PCD file {source}: the binary_compressed data decompresses to "
            f"{'more' if raw is None else len(raw)} bytes; expected {uncompressed}"
        )
    # One column per field, in field order: the column of field k starts after
    # n points' worth of every field before it.
    starts = np.cumsum([0] + [n * f.size for f in header.fields])
    for i, axis in enumerate(_AXES):
        field = header.fields[at[axis]]
        points[:, i] = np.frombuffer(raw, "<" + field.dtype, count=n, offset=int(starts[at[axis]]))
    return points


def _read_text(
    data: bytes, header: _Header, at: dict[str, int], source: str
) -> NDArray[np.float64] | None:
    """x, y, z with one ``np.loadtxt``; None when the lines do not hold the declared values.

    Each value is cast to its field's type before float64, as pypcd4 stores
    it; integer coordinates are left to pypcd4.
    """
    n = header.points
    if any(header.fields[at[a]].dtype[0] != "f" for a in _AXES):
        return None
    if n == 0:
        return np.empty((0, 3), dtype=np.float64)
    stream = io.BytesIO(data)  # shares the bytes; no copy
    stream.seek(header.body_start)
    try:
        with warnings.catch_warnings():
            warnings.simplefilter("ignore", UserWarning)  # blank lines and max_rows
            values = np.loadtxt(stream, dtype=np.float64, max_rows=n, ndmin=2)
    except ValueError:  # not numbers, or not as many on every line: pypcd4 says which
        return None
    if values.shape[1] != header.n_values:
        return None
    if values.shape[0] < n:
        raise InvalidInput(
            f"PCD file {source} is truncated: the header declares {n} points, the data "
            f"holds {values.shape[0]}"
        )
    columns = np.cumsum([0] + [f.count for f in header.fields])
    points = np.empty((n, 3), dtype=np.float64)
    for i, axis in enumerate(_AXES):
        field = header.fields[at[axis]]
        points[:, i] = values[:, columns[at[axis]]].astype(field.dtype)
    return points


def _read_with_pypcd4(data: bytes, request: ReadRequest) -> NDArray[np.float64]:
    """Ascii lines the fast path cannot read: pypcd4, for its messages."""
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
    return np.asarray(cloud.numpy(_AXES), dtype=np.float64)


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
        header = _parse_header(data, request)
        at = _check_axes(header, request.source)
        _check_size(header, data, request.source)
        if header.encoding == "binary":
            points = _read_binary(data, header, at)
        elif header.encoding == "binary_compressed":
            points = _read_compressed(data, header, at, request.source)
        else:
            fast = _read_text(data, header, at, request.source)
            points = fast if fast is not None else _read_with_pypcd4(data, request)
        # HEIGHT > 1: an organised cloud, a camera's image grid in its own frame.
        organised = (header.height, header.width) if header.height > 1 else None
        return PointCloud(points, source=request.source, organised_shape=organised)
