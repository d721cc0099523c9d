"""PLY point clouds (Stanford polygon format).

Spec: http://paulbourke.net/dataformats/ply/. Ascii and binary, either
endianness, any scalar type for the vertex ``x``, ``y``, ``z``. Only the
``vertex`` element's ``x``, ``y``, ``z`` are used; other properties (colours,
normals) and other elements (faces) are ignored. Coordinates are taken as
metres, input frame.

The header is parsed here: it declares every element's row count and row
layout, so the declared sizes are checked against the limits and against the
bytes present before anything is allocated. When every row up to the last
vertex has a fixed layout (no list property in the vertex element or in an
element before it), the vertices are read in one step: ``np.frombuffer`` of
the binary rows, ``np.loadtxt`` of the ascii lines. Anything else (a list
property there, ascii lines that do not hold the declared values, a header
this parser does not follow) is read with ``plyfile``, row by row as before,
so its messages stay.
"""

from __future__ import annotations

import io
import re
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

#: ``format`` keyword -> numpy byte order of the body ("=" for ascii: text has none).
_FORMATS: dict[str, str] = {
    "ascii": "=",
    "binary_little_endian": "<",
    "binary_big_endian": ">",
}
#: Scalar types: the spec's names and the sized aliases (plyfile's table) -> numpy codes.
_TYPES: dict[str, str] = {
    "char": "i1", "int8": "i1",
    "uchar": "u1", "uint8": "u1",
    "short": "i2", "int16": "i2",
    "ushort": "u2", "uint16": "u2",
    "int": "i4", "int32": "i4",
    "uint": "u4", "uint32": "u4",
    "float": "f4", "float32": "f4",
    "double": "f8", "float64": "f8",
}
_AXES = ("x", "y", "z")

# For headers this module's parser does not follow (plyfile then says what is wrong).
_HEADER_END = re.compile(rb"^end_header[ \t]*\r?$", re.MULTILINE)
_VERTEX_COUNT = re.compile(rb"^element[ \t]+vertex[ \t]+\+?(\d+)", re.MULTILINE)


@dataclass(frozen=True, slots=True)
class _Property:
    """One ``property`` line: a scalar, or a list (``length_type`` set)."""

    name: str
    value_type: str  # numpy code, "f4"
    length_type: str | None = None  # numpy code of a list's length; None for a scalar


@dataclass(frozen=True, slots=True)
class _Element:
    """One ``element`` line and its properties."""

    name: str
    count: int
    properties: tuple[_Property, ...]

    @property
    def fixed(self) -> bool:
        """Whether every row has the same layout (no list property)."""
        return all(p.length_type is None for p in self.properties)

    @property
    def min_row_bytes(self) -> int:
        """Bytes of one binary row: exact when ``fixed``; a list counts its length only."""
        return sum(np.dtype(p.length_type or p.value_type).itemsize for p in self.properties)


@dataclass(frozen=True, slots=True)
class _Header:
    text: bool
    byte_order: str  # "<", ">", or "=" for ascii
    elements: tuple[_Element, ...]
    body_start: int  # offset of the first byte after the end_header line


def _parse_header(data: bytes) -> _Header | None:
    """The header, or None when it is not one this parser follows (plyfile then reports).

    The grammar is plyfile's: a ``ply`` line whose ending (LF, CRLF or CR) all
    header lines share, ``format``, then ``element`` lines each followed by
    their ``property`` lines, ``comment`` and ``obj_info`` lines, blank lines
    skipped, up to a line ``end_header``. Counts are read as plyfile reads
    them (``int``), so a count it would allocate is a count checked here.
    """
    for newline in (b"\r\n", b"\n", b"\r"):
        if data.startswith(b"ply" + newline):
            break
    else:
        return None
    end = data.find(newline + b"end_header" + newline)
    if end < 0:
        return None
    try:
        lines = data[3 + len(newline) : end].decode("ascii").split(newline.decode("ascii"))
    except UnicodeDecodeError:
        return None

    file_format: str | None = None
    elements: list[tuple[str, int, list[_Property]]] = []
    allowed = {"format", "comment", "obj_info"}
    for line in lines:
        words = line.split()
        if not words:
            continue
        keyword, args = words[0], words[1:]
        if keyword not in allowed:
            return None
        if keyword == "format":
            if len(args) != 2 or args[0] not in _FORMATS or args[1] != "1.0":
                return None
            file_format = args[0]
            allowed = {"element", "comment", "obj_info"}
        elif keyword == "element":
            if len(args) != 2 or args[0] in {name for name, _, _ in elements}:
                return None
            try:
                count = int(args[1])
            except ValueError:
                return None
            elements.append((args[0], count, []))
            allowed = {"element", "property", "comment"}
        elif keyword == "property":
            properties = elements[-1][2]
            if args[:1] == ["list"]:
                if len(args) != 4 or args[1] not in _TYPES or args[2] not in _TYPES:
                    return None
                prop = _Property(args[3], _TYPES[args[2]], _TYPES[args[1]])
            else:
                if len(args) != 2 or args[0] not in _TYPES:
                    return None
                prop = _Property(args[1], _TYPES[args[0]])
            if prop.name in {p.name for p in properties}:
                return None
            properties.append(prop)
    if file_format is None:
        return None
    return _Header(
        text=file_format == "ascii",
        byte_order=_FORMATS[file_format],
        elements=tuple(_Element(name, count, tuple(props)) for name, count, props in elements),
        body_start=end + 2 * len(newline) + len(b"end_header"),
    )


def _truncated(source: str, declared: int, found: str) -> InvalidInput:
    return InvalidInput(
        f"{source} is not a readable PLY file (expected a PLY header and as many vertices "
        f"as it declares): the header declares {declared} vertices, the data holds {found}"
    )


def _check_sizes(header: _Header, vertex_at: int, data: bytes, source: str) -> None:
    """Raise ``InvalidInput`` when the declared rows cannot fit in the data present.

    A bound from the sizes alone, before anything is read or allocated: a
    binary row needs at least its scalars and its lists' lengths; an ascii row
    is a line, which needs at least its line break. It keeps a count such as
    ``element face 1099511627776`` from reaching an allocation in plyfile.
    """
    elements = header.elements
    vertex = elements[vertex_at]
    available = len(data) - header.body_start
    if header.text:
        available += 1  # the last line may lack its break
        per_row = [1] * len(elements)
    else:
        per_row = [e.min_row_bytes for e in elements]
    before = sum(e.count * n for e, n in zip(elements[:vertex_at], per_row, strict=False))
    need = before + vertex.count * per_row[vertex_at]
    if need > available:
        if header.text:
            found = f"fewer lines than that (its body is {available - 1} bytes)"
        else:
            n_found = max(available - before, 0) // per_row[vertex_at]
            exact = all(e.fixed for e in elements[: vertex_at + 1])
            found = f"{'' if exact else 'at most '}{n_found}"
        raise _truncated(source, vertex.count, found)
    left = available - need
    unit = "bytes of lines" if header.text else "bytes"
    for element, n in zip(elements[vertex_at + 1 :], per_row[vertex_at + 1 :], strict=True):
        if element.count * n > left:
            raise InvalidInput(
                f"PLY file {source} is truncated: the header declares {element.count} "
                f"{element.name!r} rows after the vertices, which need at least "
                f"{element.count * n} {unit}; {left} are left"
            )
        left -= element.count * n


def _read_binary(data: bytes, header: _Header, vertex_at: int) -> NDArray[Any] | None:
    """The vertices' x, y, z straight from the bytes; None unless every row before is fixed."""
    elements = header.elements[: vertex_at + 1]
    if not all(e.fixed for e in elements):
        return None
    vertex = elements[-1]
    columns: dict[str, tuple[int, str]] = {}
    at = 0
    for prop in vertex.properties:
        if prop.name in _AXES:
            columns[prop.name] = (at, header.byte_order + prop.value_type)
        at += np.dtype(prop.value_type).itemsize
    offset = header.body_start + sum(e.count * e.min_row_bytes for e in elements[:-1])
    return xyz_from_rows(data, offset, vertex.count, at, [columns[a] for a in _AXES])


def _read_text(
    data: bytes, header: _Header, vertex_at: int, source: str
) -> NDArray[np.float64] | None:
    """The vertices' x, y, z with one ``np.loadtxt`` of their lines; None if they do not fit.

    Each value is cast to its declared type before float64, as plyfile stores
    it, so a ``float`` x reads as the same float32 it does there. Integer
    coordinates, list properties in the vertex element and lines that do not
    hold one value per declared property are left to plyfile.
    """
    vertex = header.elements[vertex_at]
    types = {p.name: p.value_type for p in vertex.properties}
    if not vertex.fixed or any(types[a][0] != "f" for a in _AXES):
        return None
    if vertex.count == 0:
        return np.empty((0, 3), dtype=np.float64)
    stream = io.BytesIO(data)  # shares the bytes; no copy
    stream.seek(header.body_start)
    try:
        with warnings.catch_warnings():
            # numpy warns when a blank line does not count towards max_rows: it would
            # take the next element's first line for a vertex. plyfile refuses it.
            warnings.simplefilter("error", UserWarning)
            values = np.loadtxt(
                stream,
                dtype=np.float64,
                comments=None,
                skiprows=sum(e.count for e in header.elements[:vertex_at]),
                max_rows=vertex.count,
                ndmin=2,
            )
    except (ValueError, UserWarning):  # not numbers, not as many on every line, a blank line
        return None
    if values.shape[1] != len(vertex.properties):
        return None
    if values.shape[0] < vertex.count:
        raise _truncated(source, vertex.count, f"{values.shape[0]}")
    names = [p.name for p in vertex.properties]
    points = np.empty((vertex.count, 3), dtype=np.float64)
    for i, axis in enumerate(_AXES):
        points[:, i] = values[:, names.index(axis)].astype(types[axis])
    return points


def _read_with_plyfile(data: bytes, request: ReadRequest) -> NDArray[np.float64]:
    """Every other PLY: plyfile, row by row; its messages, wrapped."""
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
        raise _no_vertex(request.source, elements)
    vertex = ply["vertex"].data
    properties = vertex.dtype.names or ()
    _check_axes(properties, request.source)
    try:
        return np.column_stack([vertex[a] for a in _AXES]).astype(np.float64)
    except (TypeError, ValueError) as exc:  # list-typed x, say
        raise InvalidInput(
            f"PLY file {request.source}: vertex x, y, z must be scalar numbers: {exc}"
        ) from exc


def _no_vertex(source: str, elements: list[str]) -> InvalidInput:
    return InvalidInput(
        f"PLY file {source} has no 'vertex' element; expected vertices "
        f"with x, y, z, found elements {elements}"
    )


def _check_axes(properties: tuple[str, ...] | list[str], source: str) -> None:
    missing = [axis for axis in _AXES if axis not in properties]
    if missing:
        raise InvalidInput(
            f"PLY file {source} has vertices without {', '.join(missing)}; "
            f"expected properties x, y, z, found {list(properties)}"
        )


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
        header = _parse_header(data)
        if header is None:
            return PointCloud(self._read_unparsed(data, request), source=request.source)

        for element in header.elements:
            if element.count < 0:
                raise InvalidInput(
                    f"{request.source} is not a readable PLY file: element {element.name!r} "
                    f"declares {element.count} rows; expected a count of 0 or more"
                )
        names = [element.name for element in header.elements]
        if "vertex" not in names:
            raise _no_vertex(request.source, names)
        vertex_at = names.index("vertex")
        vertex = header.elements[vertex_at]
        check_points(vertex.count, request)
        _check_axes([p.name for p in vertex.properties], request.source)
        listed = [p.name for p in vertex.properties if p.name in _AXES and p.length_type]
        if listed:
            raise InvalidInput(
                f"PLY file {request.source}: vertex x, y, z must be scalar numbers, got "
                f"list properties {listed}"
            )
        _check_sizes(header, vertex_at, data, request.source)

        if header.text:
            points = _read_text(data, header, vertex_at, request.source)
        else:
            points = _read_binary(data, header, vertex_at)
        if points is None:
            # plyfile walks binary rows one by one, so rows of no bytes at all (an element
            # without properties) are the one count the size bound cannot cap.
            for element in header.elements:
                if not header.text and not element.properties and element.count > len(data):
                    raise InvalidInput(
                        f"PLY file {request.source} declares {element.count} rows of element "
                        f"{element.name!r}, which has no properties; more rows than the file "
                        "has bytes is not a file plyfile should walk"
                    )
            points = _read_with_plyfile(data, request)
        return PointCloud(points, source=request.source)

    @staticmethod
    def _read_unparsed(data: bytes, request: ReadRequest) -> NDArray[np.float64]:
        """A header ``_parse_header`` does not follow: plyfile, after what can be checked."""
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
        return _read_with_plyfile(data, request)
