"""scene.json: schema-valid, and the same scene."""

from __future__ import annotations

import json

from manhattan_mesh.core.contract import scene_from_dict, scene_to_json, validate_scene_dict
from manhattan_mesh.core.scene import Reconstruction
from manhattan_mesh.core.solids import Solids
from manhattan_mesh.exporters.base import ExportOptions
from tests.exporters.rereaders import Reread


def reread(
    data: bytes, result: Reconstruction, solids: Solids, options: ExportOptions
) -> dict[str, Reread]:
    document = json.loads(data.decode("utf-8"))
    validate_scene_dict(document)
    scene = scene_from_dict(document)
    assert [e.id for e in scene.elements] == [e.id for e in result.scene.elements]
    # At the contract's precision the document is a fixed point of read and write.
    assert scene_to_json(scene) == data
    return {}
