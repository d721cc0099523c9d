"""Per-sample labels: ``labels.npy`` (contract, "Labels"), and a PNG for depth maps.

``labels``: NPY version 1.0
(https://numpy.org/doc/stable/reference/generated/numpy.lib.format.html), no
pickles. One ``uint8`` label code (0-6, ``core.scene.LABEL_NAMES``) per input
sample, in input order: shape ``(N,)`` for a point cloud, ``(H, W)`` for a
depth map.

``labels_png``: the ``(H, W)`` codes of a depth map as an 8-bit palette PNG
(https://www.w3.org/TR/png-3/): each pixel's value *is* its code, and the
palette gives every class a colour, so the file reads back as codes
(``numpy.asarray(Image.open(f))``) and views as a picture. Its ``tEXt``
chunk ``manhattan-mesh:legend`` holds the legend as JSON: the code names and
the element ids by index (:meth:`Reconstruction.legend`).

``frame_labels``: the per-frame labels of a map fused from a posed
sequence (``Reconstruction.frame_labels``), as one ``labels.npz``: a zip of
NPY 1.0 arrays, no pickles, one per frame in the sequence's order, named by
the frame (``frame-000151.npy``, read back as ``numpy.load(f)["frame-000151"]``),
each the ``(H, W)`` uint8 codes of that frame's pixels. Its entries carry a
fixed date (1980-01-01), so the same labels give the same bytes. Only a
sequence's reconstruction has it; for one frame or one cloud it is an error
that points to ``labels``.

Labels belong to the input samples, so no frame conversion applies and
``ExportOptions`` do not change the bytes.
"""

from __future__ import annotations

import io
import json
import zipfile
from typing import ClassVar

import numpy as np
from PIL import Image, PngImagePlugin

from manhattan_mesh.core.errors import InvalidInput
from manhattan_mesh.core.meshes import Solids
from manhattan_mesh.core.scene import LABEL_NAMES, Reconstruction
from manhattan_mesh.exporters.base import ExportOptions, single_input

#: Palette colour of each label code, 8-bit sRGB (unused black, outliers magenta).
LABEL_COLORS: dict[int, tuple[int, int, int]] = {
    0: (0, 0, 0),
    1: (140, 115, 90),
    2: (220, 220, 210),
    3: (190, 190, 185),
    4: (50, 115, 205),
    5: (240, 170, 40),
    6: (230, 0, 200),
}
#: Key of the PNG text chunk holding the legend.
LEGEND_KEY = "manhattan-mesh:legend"
#: Date of every entry of ``labels.npz``: the zip format's earliest, so bytes never
#: depend on the clock (numpy.savez stamps the time of writing).
NPZ_DATE = (1980, 1, 1, 0, 0, 0)


class LabelsExporter:
    """``labels.npy``: read it back with ``numpy.load(path)``."""

    name: ClassVar[str] = "labels"
    media_type: ClassVar[str] = "application/octet-stream"
    suffix: ClassVar[str] = ".npy"
    stem: ClassVar[str] = "labels"
    uses_solids: ClassVar[bool] = False

    def export(self, result: Reconstruction, solids: Solids, options: ExportOptions) -> bytes:
        labels = np.ascontiguousarray(result.labels, dtype=np.uint8)
        buffer = io.BytesIO()
        np.save(buffer, labels, allow_pickle=False)
        return buffer.getvalue()


class LabelsPngExporter:
    """``labels.png``: a depth map's label codes as a palette PNG with its legend."""

    name: ClassVar[str] = "labels_png"
    media_type: ClassVar[str] = "image/png"
    suffix: ClassVar[str] = ".png"
    stem: ClassVar[str] = "labels"
    uses_solids: ClassVar[bool] = False

    def export(self, result: Reconstruction, solids: Solids, options: ExportOptions) -> bytes:
        labels = np.ascontiguousarray(result.labels, dtype=np.uint8)
        if labels.ndim != 2:
            raise InvalidInput(
                f"labels_png needs the (H, W) labels of a depth map, got shape {labels.shape} "
                "(a point cloud); export 'labels' (.npy) or 'ply' instead"
            )
        height, width = labels.shape
        image = Image.frombytes("P", (width, height), labels.tobytes())
        palette = [0] * 768
        for code, rgb in LABEL_COLORS.items():
            palette[3 * code : 3 * code + 3] = rgb
        image.putpalette(palette)
        info = PngImagePlugin.PngInfo()
        legend = result.legend()
        legend["colors"] = {str(k): list(v) for k, v in LABEL_COLORS.items() if k in LABEL_NAMES}
        info.add_text(LEGEND_KEY, json.dumps(legend, sort_keys=True))
        buffer = io.BytesIO()
        image.save(buffer, format="PNG", pnginfo=info, optimize=False, compress_level=6)
        return buffer.getvalue()


class FrameLabelsExporter:
    """``labels.npz``: a posed sequence's per-frame labels; ``numpy.load(path)[frame]``."""

    name: ClassVar[str] = "frame_labels"
    media_type: ClassVar[str] = "application/octet-stream"
    suffix: ClassVar[str] = ".npz"
    stem: ClassVar[str] = "labels"
    uses_solids: ClassVar[bool] = False

    def export(self, result: Reconstruction, solids: Solids, options: ExportOptions) -> bytes:
        frames = result.frame_labels
        if frames is None:
            raise InvalidInput(
                f"frame_labels needs the per-frame labels of a posed sequence, but this "
                f"reconstruction is of one {single_input(result)}; export 'labels' (.npy, one "
                "code per input sample) instead")
        buffer = io.BytesIO()
        with zipfile.ZipFile(buffer, "w", zipfile.ZIP_DEFLATED) as archive:
            for frame, codes in frames.items():
                array = io.BytesIO()
                np.save(array, np.ascontiguousarray(codes, dtype=np.uint8), allow_pickle=False)
                entry = zipfile.ZipInfo(f"{frame}.npy", date_time=NPZ_DATE)
                entry.compress_type = zipfile.ZIP_DEFLATED
                entry.external_attr = 0o644 << 16  # a plain file, as numpy.savez writes
                archive.writestr(entry, array.getvalue())
        return buffer.getvalue()
