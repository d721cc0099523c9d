"""Output formats: a registry of pure exporters (a reconstruction and its solids in, bytes out).

Built-ins and third-party plugins (entry-point group
``manhattan_mesh.exporters``) are looked up by name through
:func:`exporters.registry.get_exporter`; :func:`render` writes one, building
the solids it needs. This package imports the core, never the service (a test
holds it to that).
"""

from manhattan_mesh.exporters.base import Exporter, ExportOptions, file_name, media_type, render
from manhattan_mesh.exporters.registry import ExporterInfo, get_exporter, list_exporters, refresh

__all__ = [
    "ExportOptions",
    "Exporter",
    "ExporterInfo",
    "file_name",
    "get_exporter",
    "list_exporters",
    "media_type",
    "refresh",
    "render",
]
