"""Per-sample labels as a NumPy ``.npy`` file (contract, "Labels").

Format: NPY version 1.0 (https://numpy.org/doc/stable/reference/generated/numpy.lib.format.html),
no pickles. One ``uint8`` label code (0-6, ``core.scene.LABEL_NAMES``) per
input sample, in input order: shape ``(N,)`` for a point cloud, ``(H, W)`` for
a depth map. Labels belong to the input samples, so no frame conversion
applies and ``ExportOptions`` does not change the bytes.
"""

from __future__ import annotations

import io
from typing import ClassVar

import numpy as np

from core.scene import Reconstruction
from core.solids import Solids
from exporters.base import ExportOptions


class LabelsExporter:
    """``labels.npy``: read it back with ``numpy.load(path)``."""

    name: ClassVar[str] = "labels"
    media_type: ClassVar[str] = "application/octet-stream"
    uses_solids: ClassVar[bool] = False
    suffix: ClassVar[str] = ".npy"

    def export(self, result: Reconstruction, solids: Solids, options: ExportOptions) -> bytes:
        labels = np.ascontiguousarray(result.labels, dtype=np.uint8)
        buffer = io.BytesIO()
        np.save(buffer, labels, allow_pickle=False)
        return buffer.getvalue()
