"""A dense cloud is worked on as the means of small cells, and labelled as every point would be."""

from __future__ import annotations

import numpy as np
import pytest

from manhattan_mesh.core.inputs import PointCloud
from manhattan_mesh.core.params import Parameters
from manhattan_mesh.core.pipeline import reconstruct
from manhattan_mesh.core.scene import LABEL_UNUSED, Reconstruction
from manhattan_mesh.core.synthetic import make_room, sample_cloud

Runs = tuple[np.ndarray, Reconstruction, Reconstruction]


@pytest.fixture(scope="module")
def runs() -> Runs:
    gen = np.random.default_rng(11)
    room = make_room("rectangular", gen, furniture="living")
    cloud, _ = sample_cloud(room, gen, n_points=400_000, pose="upright")
    points = cloud.points_input.copy()
    points[:7] = np.nan  # missing points stay unlabelled
    cloud = PointCloud(points, source="dense")
    every_point = reconstruct(cloud, Parameters(dense_cloud_points=0))
    by_cells = reconstruct(cloud, Parameters(dense_cloud_points=200_000))
    return points, every_point, by_cells


def test_a_dense_cloud_gives_the_structure_of_its_every_point(runs: Runs) -> None:
    _, every_point, by_cells = runs
    a, b = every_point.scene, by_cells.scene
    assert abs(a.floor.height - b.floor.height) < 0.005
    assert len(a.walls) == len(b.walls)
    for wa, wb in zip(a.walls, b.walls, strict=True):
        assert wa.axis == wb.axis
        assert abs(wa.offset - wb.offset) < 0.01
    assert (a.ceiling is None) == (b.ceiling is None)
    assert abs(len(a.objects) - len(b.objects)) <= 1


def test_each_point_of_a_dense_cloud_has_its_cells_label(runs: Runs) -> None:
    points, every_point, by_cells = runs
    labels = by_cells.labels
    assert labels.shape == (len(points),)
    assert (labels[:7] == LABEL_UNUSED).all()
    finite = np.isfinite(points).all(axis=1)
    keys = np.floor((points[finite] - points[finite].min(axis=0)) / 0.02).astype(np.int64)
    _, cell = np.unique(keys, axis=0, return_inverse=True)
    cell = cell.reshape(-1)
    per_cell = np.zeros(cell.max() + 1, dtype=np.int64)
    per_cell[cell] = labels[finite]
    assert np.array_equal(per_cell[cell], labels[finite])  # one label per cell
    agree = float(np.mean(labels[finite] == every_point.labels[finite]))
    assert agree >= 0.95, f"only {agree:.3f} of the points keep the label they get alone"
    # The reconstruction still holds the input's own points.
    np.testing.assert_array_equal(by_cells.points_input[finite], points[finite])
