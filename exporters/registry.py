"""The exporter registry: built-ins by lazy import path, plugins by entry point.

Modelled on xarray's ``backends/plugins.py``:

- Built-ins live in one table of import paths, :data:`BUILTIN_EXPORTERS`; a
  module is imported only when its exporter is asked for, so a format with a
  heavy or optional dependency costs nothing until used.
- Third parties register under the entry-point group
  ``manhattan_mesh.exporters`` (``name = "package.module:ExporterClass"``,
  where the class's ``name`` equals the entry point's name).
- A plugin that fails to load or is not an exporter is logged, warned about
  (:class:`ExporterPluginWarning`) and skipped; a plugin whose name clashes
  with a built-in is skipped, so the built-in wins.
- Discovery is cached; :func:`refresh` clears the cache (tests, or after
  installing a plugin in a running process).

Nothing is registered as an import side effect: the table and the installed
entry points are the only sources of truth.
"""

from __future__ import annotations

import importlib
import logging
import warnings
from collections.abc import Iterable
from dataclasses import dataclass
from functools import lru_cache
from importlib.metadata import EntryPoint, entry_points
from typing import TYPE_CHECKING, Any, cast

from manhattan_mesh.core.errors import UnknownExporter

if TYPE_CHECKING:
    from manhattan_mesh.exporters.base import Exporter

logger = logging.getLogger(__name__)

#: Entry-point group third-party exporters register under.
ENTRY_POINT_GROUP = "manhattan_mesh.exporters"

#: Built-in exporters: registry name -> ``"module:Class"``, imported lazily.
BUILTIN_EXPORTERS: dict[str, str] = {
    "glb": "manhattan_mesh.exporters.gltf:GlbExporter",
    "gltf": "manhattan_mesh.exporters.gltf:GltfExporter",
    "json": "manhattan_mesh.exporters.json:JsonExporter",
    "labels": "manhattan_mesh.exporters.labels:LabelsExporter",
    "labels_png": "manhattan_mesh.exporters.labels:LabelsPngExporter",
    "obj": "manhattan_mesh.exporters.obj:ObjExporter",
    "ply": "manhattan_mesh.exporters.ply:PlyExporter",
    "usda": "manhattan_mesh.exporters.usd:UsdaExporter",
    "usdc": "manhattan_mesh.exporters.usd:UsdcExporter",
    "usdz": "manhattan_mesh.exporters.usd:UsdzExporter",
}

BUILTIN_ORIGIN = "builtin"


class ExporterPluginWarning(RuntimeWarning):
    """A third-party exporter was skipped (it failed to load, or clashes)."""


@dataclass(frozen=True, slots=True)
class ExporterInfo:
    """What the registry knows about one exporter.

    ``origin`` is ``"builtin"`` or ``"plugin (<distribution> <version>)"``.
    """

    name: str
    media_type: str
    suffix: str
    origin: str


@dataclass(frozen=True, slots=True)
class _Entry:
    """A registered exporter: a built-in's import path, or a loaded plugin's instance."""

    origin: str
    path: str | None = None
    plugin: Any = None

    def load(self) -> Any:
        return _import_path(self.path) if self.path is not None else self.plugin


def _import_path(path: str) -> Any:
    """The object named by ``"package.module:attribute"``."""
    module_name, _, attribute = path.partition(":")
    return getattr(importlib.import_module(module_name), attribute)


def _entry_points() -> Iterable[EntryPoint]:
    """The installed entry points of :data:`ENTRY_POINT_GROUP` (tests replace this)."""
    return entry_points(group=ENTRY_POINT_GROUP)


def _origin(entry_point: EntryPoint) -> str:
    dist = getattr(entry_point, "dist", None)
    if dist is not None:
        return f"plugin ({dist.name} {dist.version})"
    return f"plugin ({entry_point.value})"


def _check(name: str, obj: Any) -> None:
    """Raise ``TypeError`` unless ``obj`` (a class or instance) is an exporter named ``name``."""
    for attribute in ("name", "media_type", "suffix"):
        if not isinstance(getattr(obj, attribute, None), str):
            raise TypeError(f"it has no string attribute {attribute!r}")
    if not callable(getattr(obj, "export", None)):
        raise TypeError("it has no export() method")
    if obj.name != name:
        raise TypeError(f"its name is {obj.name!r}, not the entry point's name {name!r}")
    if not obj.suffix.startswith("."):
        raise TypeError(f"its suffix {obj.suffix!r} does not start with a dot")


def _skip(message: str) -> None:
    logger.warning(message)
    warnings.warn(message, ExporterPluginWarning, stacklevel=3)


def _load_plugin(entry_point: EntryPoint) -> Any:
    """The plugin's exporter instance (a class is instantiated once, here)."""
    obj = entry_point.load()
    _check(entry_point.name, obj)
    return obj() if isinstance(obj, type) else obj


@lru_cache(maxsize=1)
def _discover() -> dict[str, _Entry]:
    """Every exporter by name: built-ins first, then the plugins that load."""
    found: dict[str, _Entry] = {
        name: _Entry(BUILTIN_ORIGIN, path=path)
        for name, path in BUILTIN_EXPORTERS.items()
    }
    for entry_point in sorted(_entry_points(), key=lambda ep: (ep.name, ep.value)):
        name, origin = entry_point.name, _origin(entry_point)
        if name in BUILTIN_EXPORTERS:
            _skip(
                f"exporter plugin {name!r} from {origin} clashes with the built-in "
                f"exporter of that name; keeping the built-in"
            )
            continue
        if name in found:
            _skip(
                f"exporter plugin {name!r} from {origin} clashes with the one from "
                f"{found[name].origin}; keeping the first"
            )
            continue
        try:
            obj = _load_plugin(entry_point)
        except Exception as exc:  # a broken plugin must not break the registry
            _skip(
                f"exporter plugin {name!r} ({entry_point.value}) from {origin} is skipped: "
                f"{type(exc).__name__}: {exc}"
            )
            continue
        found[name] = _Entry(origin, plugin=obj)
    return found


def refresh() -> None:
    """Forget the cached discovery; the next look-up scans the entry points again."""
    _discover.cache_clear()


def available_names() -> tuple[str, ...]:
    """Registered exporter names, sorted (unavailable built-ins included)."""
    return tuple(sorted(_discover()))


def _unknown(name: str) -> UnknownExporter:
    return UnknownExporter(
        f"unknown export format {name!r}; available: {', '.join(available_names())}"
    )


def _load(name: str, entry: _Entry) -> Exporter:
    try:
        obj = entry.load()
    except ImportError as exc:  # a built-in whose optional dependency is missing
        raise UnknownExporter(
            f"export format {name!r} is not available here: {exc} "
            "(install the package it needs)"
        ) from exc
    exporter = obj() if isinstance(obj, type) else obj
    return cast("Exporter", exporter)


def get_exporter(name: str) -> Exporter:
    """The exporter registered as ``name`` (case-insensitive), ready to use.

    Raises
    ------
    UnknownExporter
        When no exporter has that name (the message lists the available
        ones), or a built-in's optional dependency is missing.
    """
    key = name.strip().lower()
    entry = _discover().get(key)
    if entry is None:
        raise _unknown(name)
    return _load(key, entry)


def list_exporters() -> tuple[ExporterInfo, ...]:
    """Every usable exporter, sorted by name; unavailable built-ins are logged and left out."""
    infos = []
    for name, entry in sorted(_discover().items()):
        try:
            exporter = _load(name, entry)
        except UnknownExporter as exc:
            logger.warning("%s", exc)
            continue
        infos.append(ExporterInfo(name, exporter.media_type, exporter.suffix, entry.origin))
    return tuple(infos)


__all__ = [
    "BUILTIN_EXPORTERS",
    "ENTRY_POINT_GROUP",
    "ExporterInfo",
    "ExporterPluginWarning",
    "available_names",
    "get_exporter",
    "list_exporters",
    "refresh",
]
