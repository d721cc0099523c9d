"""labels.npy: one uint8 code per input sample, in input order."""

from __future__ import annotations

import io

import numpy as np

from core.scene import Reconstruction
from core.solids import Solids
from exporters.base import ExportOptions
from tests.exporters.rereaders import Reread


def reread(
    data: bytes, result: Reconstruction, solids: Solids, options: ExportOptions
) -> dict[str, Reread]:
    labels = np.load(io.BytesIO(data), allow_pickle=False)
    assert labels.dtype == np.uint8
    assert labels.shape == result.labels.shape
    np.testing.assert_array_equal(labels, result.labels)
    return {}
