"""The reader registry: ``manhattan_mesh.core.plugins.Registry`` for readers.

Built-ins live in one table, :data:`BUILTIN_READERS`; adding a format is one
module plus one line here. Third-party readers register under the
``manhattan_mesh.readers`` entry-point group (as xarray's backends do). The
rules for broken and clashing plugins are the registry's, the same as for
exporters: skipped with a :class:`~manhattan_mesh.core.plugins.PluginWarning`,
and a built-in always wins, so installing a package can never change how a
built-in format is read. Discovery runs once and is cached;
:func:`refresh_readers` forgets it (tests, or after installing a plugin at
run time).
"""

from __future__ import annotations

import logging
from dataclasses import dataclass
from pathlib import PurePath
from typing import Any, get_args

from manhattan_mesh.core.errors import UnsupportedFormat
from manhattan_mesh.core.plugins import Registry
from manhattan_mesh.core.readers._base import Reader, ReaderKind

logger = logging.getLogger(__name__)

ENTRY_POINT_GROUP = "manhattan_mesh.readers"

#: Built-in readers: registry name -> "module:Class". Sniffing tries them in
#: this order, before any plugin.
BUILTIN_READERS: dict[str, str] = {
    "ply": "manhattan_mesh.core.readers.ply:PlyReader",
    "pcd": "manhattan_mesh.core.readers.pcd:PcdReader",
    "npy": "manhattan_mesh.core.readers.npy:NpyReader",
    "png": "manhattan_mesh.core.readers.png:PngDepthReader",
    "pgm": "manhattan_mesh.core.readers.pgm:PgmDepthReader",
    "tiff": "manhattan_mesh.core.readers.tiff:TiffDepthReader",
    "xyz": "manhattan_mesh.core.readers.xyz:XyzReader",
}

#: Bytes handed to ``Reader.accept``; every built-in signature fits in 8.
SNIFF_BYTES = 512


@dataclass(frozen=True, slots=True)
class ReaderInfo:
    """What ``list_formats`` reports about one reader.

    Parameters
    ----------
    name : str
        Registry key, also accepted as ``input_format``.
    kind : {"depth", "points"}
        What the format usually holds (``npy`` holds either; see its description).
    suffixes : tuple of str
        File suffixes, lower case, with the dot.
    description : str
    origin : str
        ``"builtin"``, or ``"plugin (<distribution> <version>)"``.
    """

    name: str
    kind: str
    suffixes: tuple[str, ...]
    description: str
    origin: str


@dataclass(frozen=True, slots=True)
class _Entry:
    reader: Reader
    origin: str


def _check(reader: Any) -> None:
    """Raise TypeError unless ``reader`` (a class or an instance) is a reader."""
    name = getattr(reader, "name", None)
    if not isinstance(name, str) or not name or name != name.lower():
        raise TypeError(f"a reader needs a lower-case str 'name', got {name!r}")
    kind = getattr(reader, "kind", None)
    if kind not in get_args(ReaderKind):
        raise TypeError(f"reader {name!r}: 'kind' must be 'depth' or 'points', got {kind!r}")
    suffixes = getattr(reader, "suffixes", None)
    if not isinstance(suffixes, tuple) or not all(
        isinstance(s, str) and s.startswith(".") and s == s.lower() for s in suffixes
    ):
        raise TypeError(
            f"reader {name!r}: 'suffixes' must be a tuple of lower-case '.ext' strings, "
            f"got {suffixes!r}"
        )
    if not isinstance(getattr(reader, "description", None), str):
        raise TypeError(f"reader {name!r}: 'description' must be a str")
    for method in ("accept", "read"):
        if not callable(getattr(reader, method, None)):
            raise TypeError(f"reader {name!r} has no callable {method!r}")


REGISTRY: Registry[Reader] = Registry("reader", ENTRY_POINT_GROUP, BUILTIN_READERS, _check)


def available_readers() -> dict[str, _Entry]:
    """Every usable reader by name: built-ins first, then plugins.

    Sniffing tries every reader, so all are loaded (once: the registry keeps them).
    """
    return {name: _Entry(REGISTRY.load(name), entry.origin)
            for name, entry in REGISTRY.entries().items()}


def refresh_readers() -> None:
    """Forget the discovered readers; the next use discovers them again."""
    REGISTRY.refresh()


def list_formats() -> list[ReaderInfo]:
    """Describe every registered reader, built-ins first.

    Returns
    -------
    list of ReaderInfo
    """
    return [
        ReaderInfo(
            name=e.reader.name,
            kind=e.reader.kind,
            suffixes=tuple(e.reader.suffixes),
            description=e.reader.description,
            origin=e.origin,
        )
        for e in available_readers().values()
    ]


def describe_formats() -> str:
    """``"ply (.ply), pcd (.pcd), ..."``, for error messages."""
    return ", ".join(
        f"{info.name} ({' '.join(info.suffixes)})" if info.suffixes else info.name
        for info in list_formats()
    )


def find_reader(input_format: str) -> Reader:
    """The reader registered as ``input_format`` (a name, or a suffix like ``"tif"``).

    Raises
    ------
    UnsupportedFormat
        When no reader has that name or suffix; the message lists the known ones.
    """
    key = input_format.strip().lower()
    readers = available_readers()
    if key in readers:
        return readers[key].reader
    suffix = "." + key.lstrip(".")
    for entry in readers.values():
        if suffix in entry.reader.suffixes:
            return entry.reader
    raise UnsupportedFormat(
        f"unknown input format {input_format!r}; known formats: {describe_formats()}"
    )


def sniff_format(head: bytes, name: str | None) -> str | None:
    """Guess the format: file signature first, then the suffix of ``name``.

    A signature beats the suffix, so a PLY uploaded as ``scan.pcd`` is still
    read as PLY. Text formats have no signature and go by suffix only.

    Parameters
    ----------
    head : bytes
        The first bytes of the input (``SNIFF_BYTES`` are plenty).
    name : str or None
        File name or path, for the suffix.

    Returns
    -------
    str or None
        A registry name, or ``None`` when nothing matches.
    """
    head = bytes(head[:SNIFF_BYTES])
    readers = available_readers()
    for entry in readers.values():
        try:
            if entry.reader.accept(head):
                return entry.reader.name
        except Exception:  # a plugin's broken accept() must not stop sniffing
            if entry.origin == "builtin":
                raise
            logger.warning(
                "reader plugin %r failed to sniff; ignoring it", entry.reader.name, exc_info=True
            )
    if name:
        suffix = PurePath(name).suffix.lower()
        if suffix:
            for entry in readers.values():
                if suffix in entry.reader.suffixes:
                    return entry.reader.name
    return None
