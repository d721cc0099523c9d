"""``scene.json``: the scene contract, version 1 (``shared/contract/scene-v1.md``).

Schema: ``core/schema/scene-v1.schema.json``. Every position in it is in the
aligned frame, metres, whatever ``ExportOptions.frame`` says: the contract
fixes the frame of ``scene.json``, and the document is always complete (the
options select geometry in mesh formats; they do not change the contract).
"""

from __future__ import annotations

from typing import ClassVar

from manhattan_mesh.core.contract import scene_to_json
from manhattan_mesh.core.meshes import Solids
from manhattan_mesh.core.scene import Reconstruction
from manhattan_mesh.exporters.base import ExportOptions


class JsonExporter:
    """The contract's ``scene.json`` (UTF-8, indent 2, deterministic bytes)."""

    name: ClassVar[str] = "json"
    media_type: ClassVar[str] = "application/json"
    uses_solids: ClassVar[bool] = False
    suffix: ClassVar[str] = ".json"

    def export(self, result: Reconstruction, solids: Solids, options: ExportOptions) -> bytes:
        return scene_to_json(result.scene)
