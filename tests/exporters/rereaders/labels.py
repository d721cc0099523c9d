"""labels.npy and labels.png: one uint8 code per input sample, in input order; labels.npz:
a posed sequence's (H, W) codes per frame, named by the frame, in the sequence's order."""

from __future__ import annotations

import io
import json
import zipfile

import numpy as np
from PIL import Image

from manhattan_mesh.core.scene import Reconstruction
from manhattan_mesh.core.solids import Solids
from manhattan_mesh.exporters.base import ExportOptions
from tests.exporters.rereaders import Reread


def reread(
    data: bytes, result: Reconstruction, solids: Solids, options: ExportOptions
) -> dict[str, Reread]:
    if data.startswith(b"PK"):
        assert result.frame_labels is not None
        names = zipfile.ZipFile(io.BytesIO(data)).namelist()
        assert names == [f"{frame}.npy" for frame in result.frame_labels]
        with np.load(io.BytesIO(data), allow_pickle=False) as frames:
            assert list(frames) == list(result.frame_labels)
            for frame, codes in result.frame_labels.items():
                assert frames[frame].dtype == np.uint8
                np.testing.assert_array_equal(frames[frame], codes)
        return {}
    if data.startswith(b"\x89PNG"):
        image = Image.open(io.BytesIO(data))
        assert image.mode == "P"
        labels = np.asarray(image)
        legend = json.loads(image.info["manhattan-mesh:legend"])
        assert legend["elements"] == [e.id for e in result.scene.elements]
        assert legend["labels"]["3"] == "wall"
    else:
        labels = np.load(io.BytesIO(data), allow_pickle=False)
    assert labels.dtype == np.uint8
    assert labels.shape == result.labels.shape
    np.testing.assert_array_equal(labels, result.labels)
    return {}
