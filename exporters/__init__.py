"""Output formats: a registry of pure exporters (a reconstruction in, bytes out).

Built-ins and third-party plugins (entry-point group
``manhattan_mesh.exporters``) are looked up by name through
:func:`exporters.registry.get_exporter`. This package imports the core, never
the service (a test holds it to that).
"""

from exporters.base import Exporter, ExportOptions
from exporters.registry import ExporterInfo, get_exporter, list_exporters, refresh

__all__ = [
    "ExportOptions",
    "Exporter",
    "ExporterInfo",
    "get_exporter",
    "list_exporters",
    "refresh",
]
