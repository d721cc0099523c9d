"""The pipeline's fast paths give exactly the answers of the library calls they replace."""

from __future__ import annotations

import numpy as np
import pytest
from scipy.signal import find_peaks

from manhattan_mesh.core.pipeline import preprocess
from manhattan_mesh.core.pipeline.planes import local_maxima
from manhattan_mesh.core.pipeline.preprocess import cell_grid
from manhattan_mesh.core.pipeline.structure import Footprint


def test_local_maxima_is_find_peaks_with_a_height() -> None:
    rng = np.random.default_rng(3)
    for trial in range(3000):
        n = int(rng.integers(0, 40))
        # Small integers make plateaus, at the ends too; uniform values make none.
        values = rng.integers(0, 4, n).astype(np.float64) if trial % 2 else rng.random(n)
        height = float(rng.uniform(0.0, 3.0))
        expected = find_peaks(values, height=height)[0]
        np.testing.assert_array_equal(local_maxima(values, height), expected)


@pytest.mark.parametrize("n_edges", [6, 30, 200])
@pytest.mark.parametrize("margin", [0.0, 0.07])
def test_footprint_contains_matches_the_cell_lookup(n_edges: int, margin: float) -> None:
    rng = np.random.default_rng(n_edges)
    xs = np.sort(rng.uniform(-3.0, 3.0, n_edges))
    ys = np.sort(rng.uniform(-2.0, 2.0, n_edges))
    inside = rng.random((n_edges - 1, n_edges - 1)) < 0.5
    footprint = Footprint(((0.0, 0.0),), xs, ys, inside)
    xy = rng.uniform(-4.0, 4.0, (20_000, 2))
    xy[:50, 0] = np.resize(xs, 50)  # exactly on the edges, where a lookup can be off by one
    expected = np.zeros(len(xy), dtype=bool)
    for dx in (-margin, margin):
        for dy in (-margin, margin):
            i = np.searchsorted(xs, xy[:, 0] + dx) - 1
            j = np.searchsorted(ys, xy[:, 1] + dy) - 1
            ok = (i >= 0) & (i < inside.shape[0]) & (j >= 0) & (j < inside.shape[1])
            expected[ok] |= inside[i[ok], j[ok]]
    np.testing.assert_array_equal(footprint.contains(xy, margin=margin), expected)


@pytest.mark.parametrize("dense", [True, False])
@pytest.mark.parametrize("cell", [0.05, 0.5])
def test_cell_grid_dense_count_is_the_sorted_unique(cell: float, dense: bool,
                                                    monkeypatch: pytest.MonkeyPatch) -> None:
    if not dense:
        monkeypatch.setattr(preprocess, "MIN_DENSE_CELLS", 0)
        monkeypatch.setattr(preprocess, "DENSE_CELL_FACTOR", 0)
    rng = np.random.default_rng(1)
    points = rng.uniform(0.0, 1.0, (30_000, 3)) * np.array([6.0, 4.0, 2.5]) - 1.0
    means, cell_of_point, counts = cell_grid(points, cell)
    keys = np.floor((points - points.min(axis=0)) / cell).astype(np.int64)
    _, expected_cell, expected_counts = np.unique(keys, axis=0, return_inverse=True,
                                                  return_counts=True)
    np.testing.assert_array_equal(cell_of_point, expected_cell.reshape(-1))
    np.testing.assert_array_equal(counts, expected_counts)
    sums = np.zeros((len(counts), 3))
    np.add.at(sums, cell_of_point, points)
    np.testing.assert_allclose(means, sums / counts[:, None], rtol=0, atol=1e-12)
