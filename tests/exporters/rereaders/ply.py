"""points.ply, read back with plyfile: the valid samples, their labels, ids and legend."""

from __future__ import annotations

import io

import numpy as np
from plyfile import PlyData

from manhattan_mesh.core.scene import Reconstruction
from manhattan_mesh.core.solids import Solids
from manhattan_mesh.exporters.base import ExportOptions
from manhattan_mesh.exporters.ply import INCLUDED_LABELS
from tests.exporters.rereaders import Reread


def reread(
    data: bytes, result: Reconstruction, solids: Solids, options: ExportOptions
) -> dict[str, Reread]:
    ply = PlyData.read(io.BytesIO(data))
    vertex = ply["vertex"].data
    legend = [c.split(" ", 2) for c in ply.comments if c.startswith("element ")]
    assert [name for _, _, name in legend] == [e.id for e in result.scene.elements]
    assert f"frame {options.frame}" in ply.comments
    labels = result.labels.ravel()
    valid = np.isfinite(result.points_input.reshape(-1, 3)).all(axis=1)
    if options.include in INCLUDED_LABELS:
        valid &= np.isin(labels, INCLUDED_LABELS[options.include])
    sample = np.asarray(vertex["sample"], dtype=np.int64)
    np.testing.assert_array_equal(sample, np.flatnonzero(valid))
    np.testing.assert_array_equal(vertex["label"], labels[sample])
    np.testing.assert_array_equal(vertex["element"], result.element_index.ravel()[sample])
    points = np.stack([vertex["x"], vertex["y"], vertex["z"]], axis=1)
    expected = result.points_input.reshape(-1, 3)[sample]
    if options.frame == "aligned":
        expected = expected @ result.scene.frame.matrix.T
    np.testing.assert_allclose(points, expected, atol=1e-9)
    return {}
