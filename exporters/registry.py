"""The exporter registry: ``manhattan_mesh.core.plugins.Registry`` for exporters.

Built-ins are :data:`BUILTIN_EXPORTERS` (import paths, imported when asked
for); third parties register under the entry-point group
``manhattan_mesh.exporters`` (``name = "package.module:ExporterClass"``, the
class's ``name`` equal to the entry point's). The rules for broken and
clashing plugins are the registry's, the same as for readers: skipped with a
:class:`~manhattan_mesh.core.plugins.PluginWarning`, a built-in always wins.
"""

from __future__ import annotations

import logging
from collections.abc import Iterable
from dataclasses import dataclass
from importlib.metadata import EntryPoint, entry_points
from typing import TYPE_CHECKING, Any

from manhattan_mesh.core.errors import UnknownExporter
from manhattan_mesh.core.plugins import BUILTIN_ORIGIN, PluginWarning, Registry

if TYPE_CHECKING:
    from manhattan_mesh.exporters.base import Exporter

logger = logging.getLogger(__name__)

#: Entry-point group third-party exporters register under.
ENTRY_POINT_GROUP = "manhattan_mesh.exporters"

#: Built-in exporters: registry name -> ``"module:Class"``, imported lazily.
BUILTIN_EXPORTERS: dict[str, str] = {
    "floorplan": "manhattan_mesh.exporters.floorplan:FloorplanExporter",
    "floorplan_png": "manhattan_mesh.exporters.floorplan_png:FloorplanPngExporter",
    "frame_labels": "manhattan_mesh.exporters.labels:FrameLabelsExporter",
    "glb": "manhattan_mesh.exporters.gltf:GlbExporter",
    "gltf": "manhattan_mesh.exporters.gltf:GltfExporter",
    "ifc": "manhattan_mesh.exporters.ifc:IfcExporter",
    "json": "manhattan_mesh.exporters.json:JsonExporter",
    "labels": "manhattan_mesh.exporters.labels:LabelsExporter",
    "labels_png": "manhattan_mesh.exporters.labels:LabelsPngExporter",
    "nav2": "manhattan_mesh.exporters.nav2:Nav2Exporter",
    "obj": "manhattan_mesh.exporters.obj:ObjExporter",
    "ply": "manhattan_mesh.exporters.ply:PlyExporter",
    "rosbag": "manhattan_mesh.exporters.rosbag:RosbagExporter",
    "scenegraph": "manhattan_mesh.exporters.scenegraph:SceneGraphExporter",
    "preview": "manhattan_mesh.exporters.preview:PreviewExporter",
    "usda": "manhattan_mesh.exporters.usd:UsdaExporter",
    "usdc": "manhattan_mesh.exporters.usd:UsdcExporter",
    "usdz": "manhattan_mesh.exporters.usd:UsdzExporter",
}

#: The warning of a skipped exporter plugin (the registry's, shared with readers).
ExporterPluginWarning = PluginWarning


@dataclass(frozen=True, slots=True)
class ExporterInfo:
    """What the registry knows about one exporter.

    ``origin`` is ``"builtin"`` or ``"plugin (<distribution> <version>)"``.
    """

    name: str
    media_type: str
    suffix: str
    origin: str


def _entry_points() -> Iterable[EntryPoint]:
    """The installed entry points of :data:`ENTRY_POINT_GROUP` (tests replace this)."""
    return entry_points(group=ENTRY_POINT_GROUP)


def _check(obj: Any) -> None:
    """Raise ``TypeError`` unless ``obj`` (a class or instance) is an exporter."""
    for attribute in ("name", "media_type", "suffix"):
        if not isinstance(getattr(obj, attribute, None), str):
            raise TypeError(f"it has no string attribute {attribute!r}")
    if not callable(getattr(obj, "export", None)):
        raise TypeError("it has no export() method")
    if not obj.suffix.startswith("."):
        raise TypeError(f"its suffix {obj.suffix!r} does not start with a dot")


REGISTRY: Registry[Exporter] = Registry(
    "exporter", ENTRY_POINT_GROUP, BUILTIN_EXPORTERS, _check,
    entry_points=lambda: _entry_points(),
)


def refresh() -> None:
    """Forget the cached discovery; the next look-up scans the entry points again."""
    REGISTRY.refresh()


def available_names() -> tuple[str, ...]:
    """Registered exporter names, sorted (unavailable built-ins included)."""
    return tuple(sorted(REGISTRY.names()))


def _unknown(name: str) -> UnknownExporter:
    return UnknownExporter(
        f"unknown export format {name!r}; available: {', '.join(available_names())}"
    )


def _load(name: str) -> Exporter:
    try:
        return REGISTRY.load(name)
    except ImportError as exc:  # a built-in whose optional dependency is missing
        raise UnknownExporter(
            f"export format {name!r} is not available here: {exc} "
            "(install the package it needs)"
        ) from exc


def get_exporter(name: str) -> Exporter:
    """The exporter registered as ``name`` (case-insensitive), ready to use.

    Raises
    ------
    UnknownExporter
        When no exporter has that name (the message lists the available
        ones), or a built-in's optional dependency is missing.
    """
    key = name.strip().lower()
    if REGISTRY.get(key) is None:
        raise _unknown(name)
    return _load(key)


def list_exporters() -> tuple[ExporterInfo, ...]:
    """Every usable exporter, sorted by name; unavailable built-ins are logged and left out."""
    infos = []
    for name, entry in sorted(REGISTRY.entries().items()):
        try:
            exporter = _load(name)
        except UnknownExporter as exc:
            logger.warning("%s", exc)
            continue
        infos.append(ExporterInfo(name, exporter.media_type, exporter.suffix, entry.origin))
    return tuple(infos)


__all__ = [
    "BUILTIN_EXPORTERS",
    "BUILTIN_ORIGIN",
    "ENTRY_POINT_GROUP",
    "REGISTRY",
    "ExporterInfo",
    "ExporterPluginWarning",
    "available_names",
    "get_exporter",
    "list_exporters",
    "refresh",
]
