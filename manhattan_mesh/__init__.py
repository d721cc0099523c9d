"""manhattan-mesh: depth frames and scans to clean, watertight, labelled 3-D rooms.

One import name for the whole distribution: ``manhattan_mesh.core`` (the
Manhattan pipeline, readers, solids), ``manhattan_mesh.exporters`` (output
formats), ``manhattan_mesh.service`` (the HTTP service) and
``manhattan_mesh.cli`` (the ``manhattan-mesh`` command). In the source tree
the first three are the top-level folders ``core/``, ``exporters/`` and
``service/``; this package holds links to them, so nothing installs a
top-level ``core`` that could shadow, or be shadowed by, a user's own.
"""
