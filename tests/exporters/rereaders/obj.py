"""OBJ (+ MTL in a zip), read back with trimesh: one object per element, a material per class."""

from __future__ import annotations

import io
import json
import re
import zipfile

import numpy as np
import trimesh

from manhattan_mesh.core.scene import Reconstruction
from manhattan_mesh.core.solids import Solids
from manhattan_mesh.exporters.base import ExportOptions, export_items
from tests.exporters.rereaders import Reread


def reread(
    data: bytes, result: Reconstruction, solids: Solids, options: ExportOptions
) -> dict[str, Reread]:
    if options.mtl:
        archive = zipfile.ZipFile(io.BytesIO(data))
        assert archive.namelist() == ["scene.obj", "scene.mtl"]
        text = archive.read("scene.obj").decode("utf-8")
        mtl = archive.read("scene.mtl").decode("utf-8")
        resolver = trimesh.resolvers.ZipResolver(trimesh.util.decompress(io.BytesIO(data), "zip"))
    else:
        assert not data.startswith(b"PK"), "mtl=false must give the OBJ alone"
        text, mtl, resolver = data.decode("utf-8"), "", None
        assert "mtllib" not in text and "usemtl" not in text
    names = re.findall(r"^o (\S+)$", text, flags=re.M)
    assert names == re.findall(r"^g (\S+)$", text, flags=re.M), "o and g must name one element"
    metadata = [json.loads(m) for m in re.findall(r"^#@ (\{.*\})$", text, flags=re.M)]
    header, per_element = metadata[0], metadata[1:]
    assert header["frame"] == options.frame and header["units"] == "m"
    assert [m["id"] for m in per_element] == names
    items = {item.id: item for item in export_items(result, solids, options)}
    if options.mtl:
        classes = {item.label for item in items.values()}
        assert set(re.findall(r"^newmtl (\S+)$", mtl, flags=re.M)) == classes
        assert re.findall(r"^usemtl (\S+)$", text, flags=re.M) == [m["class"] for m in per_element]
    scene = trimesh.load(
        file_obj=io.BytesIO(text.encode("utf-8")), file_type="obj", resolver=resolver,
        process=False, maintain_order=True, split_objects=True, group_material=False,
        force="scene",
    )
    found: dict[str, Reread] = {}
    for name, meta in zip(names, per_element, strict=True):
        mesh = scene.geometry[name].copy()
        mesh.remove_unreferenced_vertices()
        if options.mtl:
            assert mesh.visual.material.name == meta["class"], name
        found[name] = Reread(
            meta["class"], np.asarray(mesh.vertices), np.asarray(mesh.faces, dtype=np.int64),
            meta,
        )
    return found
