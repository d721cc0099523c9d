"""Importing this module builds the pipeline's per-process caches.

A forkserver that imports it (``service.runner.PRELOAD``) hands every job's
process the caches ready, instead of each job building them again.
"""

from __future__ import annotations

from manhattan_mesh.core.pipeline.directions import search_directions

search_directions()
