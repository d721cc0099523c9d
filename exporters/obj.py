"""Wavefront OBJ with its MTL: one object per element, a material per class.

Formats: OBJ (https://paulbourke.net/dataformats/obj/) and MTL
(https://paulbourke.net/dataformats/mtl/). OBJ has no unit and no up axis;
vertices are written in metres in the frame ``ExportOptions.frame`` names
(the input frame by default, so the model overlays the input; the aligned
frame is z-up). The header comment states both.

Every element is an ``o`` and a ``g`` named by its element id, followed by
``usemtl <class>`` and a comment line ``#@ {json}`` with its metadata
(:func:`exporters.base.element_metadata`). Vertices are shared within an
element, so each element is a closed mesh; faces are counter-clockwise seen
from outside, 1-based.

With ``mtl=True`` (the default) the bytes are a zip holding ``scene.obj`` and
``scene.mtl`` (deflated, fixed timestamps, so the bytes are deterministic);
with ``mtl=False``, the OBJ alone, without ``mtllib``/``usemtl``.
"""

from __future__ import annotations

import io
import json
import zipfile
from typing import ClassVar

import numpy as np

from manhattan_mesh.core.meshes import Solids
from manhattan_mesh.core.scene import Reconstruction
from manhattan_mesh.exporters.base import (
    CLASS_COLORS,
    OTHER_COLOR,
    ExportItem,
    ExportOptions,
    export_items,
    scene_metadata,
)

OBJ_NAME = "scene.obj"
MTL_NAME = "scene.mtl"
#: Zip entries' timestamp: the zip epoch, so the bytes do not depend on the clock.
ZIP_EPOCH = (1980, 1, 1, 0, 0, 0)


def _materials(items: tuple[ExportItem, ...]) -> list[str]:
    return list(dict.fromkeys(item.label for item in items))


def _mtl(classes: list[str]) -> str:
    lines = ["# manhattan-mesh materials: one per class"]
    for name in classes:
        r, g, b = CLASS_COLORS.get(name, OTHER_COLOR)
        lines += [
            "",
            f"newmtl {name}",
            f"Kd {r:.4f} {g:.4f} {b:.4f}",
            f"Ka {r:.4f} {g:.4f} {b:.4f}",
            "Ks 0.0000 0.0000 0.0000",
            "d 1.0",
            "illum 1",
        ]
    return "\n".join(lines) + "\n"


def _obj(items: tuple[ExportItem, ...], header: dict[str, object], mtl: bool) -> str:
    out = io.StringIO()
    out.write(f"# manhattan-mesh scene, units m, frame {header['frame']}\n")
    out.write(f"#@ {json.dumps(header, sort_keys=True)}\n")
    if mtl:
        out.write(f"mtllib {MTL_NAME}\n")
    base = 1
    for item in items:
        out.write(f"\no {item.id}\ng {item.id}\n")
        out.write(f"#@ {json.dumps(item.metadata, sort_keys=True)}\n")
        if mtl:
            out.write(f"usemtl {item.label}\n")
        v = np.asarray(item.vertices, dtype=np.float64)
        f = np.asarray(item.triangles, dtype=np.int64) + base
        # One %-format over the whole array (formatted in C, as trimesh does).
        out.write(("v %.6f %.6f %.6f\n" * len(v)) % tuple(v.ravel().tolist()))
        out.write(("f %d %d %d\n" * len(f)) % tuple(f.ravel().tolist()))
        base += len(v)
    return out.getvalue()


class ObjExporter:
    """``scene.obj.zip`` (OBJ + MTL), or ``scene.obj`` alone with ``mtl=False``."""

    name: ClassVar[str] = "obj"
    media_type: ClassVar[str] = "application/zip"
    suffix: ClassVar[str] = ".obj.zip"

    def media_type_for(self, options: ExportOptions) -> str:
        return self.media_type if options.mtl else "model/obj"

    def suffix_for(self, options: ExportOptions) -> str:
        return self.suffix if options.mtl else ".obj"

    def export(self, result: Reconstruction, solids: Solids, options: ExportOptions) -> bytes:
        items = export_items(result, solids, options)
        header = scene_metadata(result, solids, options)
        text = _obj(items, header, options.mtl).encode("utf-8")
        if not options.mtl:
            return text
        buffer = io.BytesIO()
        with zipfile.ZipFile(buffer, "w", zipfile.ZIP_DEFLATED, compresslevel=6) as archive:
            for name, payload in ((OBJ_NAME, text), (MTL_NAME, _mtl(_materials(items)).encode())):
                entry = zipfile.ZipInfo(name, date_time=ZIP_EPOCH)
                entry.compress_type = zipfile.ZIP_DEFLATED
                entry.external_attr = 0o644 << 16
                archive.writestr(entry, payload)
        return buffer.getvalue()
