"""Step 1-3 (METHOD.md): cleaning, density control and normals."""

from __future__ import annotations

import numpy as np
import pytest

from manhattan_mesh.core.camera import backproject
from manhattan_mesh.core.errors import InvalidInput
from manhattan_mesh.core.inputs import DepthFrame, PointCloud
from manhattan_mesh.core.params import Parameters
from manhattan_mesh.core.pipeline import reconstruct
from manhattan_mesh.core.pipeline.preprocess import (
    cell_grid,
    clean_depth,
    depth_normals,
    knn_normals,
    prepare_cloud,
)
from manhattan_mesh.core.synthetic import QUICK_INTRINSICS, make_room, sample_cloud


def _angles_deg(a: np.ndarray, b: np.ndarray) -> np.ndarray:
    """Angles between rows of ``a`` and the vector ``b``, degrees, sign kept."""
    return np.degrees(np.arccos(np.clip(a @ b, -1.0, 1.0)))


def _axial_angles_deg(a: np.ndarray, b: np.ndarray) -> np.ndarray:
    """Angles between rows of ``a`` and the axis ``b`` (sign ignored), degrees."""
    return np.degrees(np.arccos(np.clip(np.abs(a @ b), 0.0, 1.0)))


# --------------------------------------------------------------------------- clean_depth


def test_clean_depth_drops_out_of_range_flying_and_speckle_pixels() -> None:
    depth = np.full((40, 60), 1.0)
    depth[:, 31:] = 2.0  # a step edge from 1 m to 2 m ...
    depth[:, 30] = 1.5  # ... with a column of flying pixels half-way
    depth[10, 10] = 3.0  # an isolated speckle
    depth[25:28, 8:11] = 0.3  # consistent, but nearer than depth_min
    depth[25:28, 45:48] = 6.0  # consistent, but farther than depth_max
    depth[5:7, 45:47] = np.nan  # no return
    params = Parameters()
    assert params.depth_min > 0.3 and params.depth_max < 6.0

    valid = clean_depth(depth, params)

    expected = np.ones(depth.shape, dtype=bool)
    expected[:, 30] = False
    expected[10, 10] = False
    expected[25:28, 8:11] = False
    expected[25:28, 45:48] = False
    expected[5:7, 45:47] = False
    assert valid.shape == depth.shape and valid.dtype == np.bool_
    # The image border has fewer neighbours; judge the interior exactly.
    np.testing.assert_array_equal(valid[1:-1, 1:-1], expected[1:-1, 1:-1])


def test_clean_depth_keeps_a_noisy_tilted_surface() -> None:
    rng = np.random.default_rng(0)
    v = np.arange(60, dtype=np.float64)[:, None]
    depth = 1.5 + 0.01 * v + rng.normal(0.0, 0.002, (60, 80))
    valid = clean_depth(depth, Parameters())
    assert valid[1:-1, 1:-1].all()


# --------------------------------------------------------------------------- depth_normals


@pytest.mark.parametrize("step", [2, 3])
def test_depth_normals_of_a_tilted_plane_match_the_analytic_normal(step: int) -> None:
    intr = QUICK_INTRINSICS
    normal = np.array([0.2, -0.5, -0.84])
    normal /= np.linalg.norm(normal)  # faces the camera: normal . p < 0 on the plane
    u, v = np.meshgrid(np.arange(320.0), np.arange(240.0))
    rays = np.stack([(u - intr.cx) / intr.fx, (v - intr.cy) / intr.fy, np.ones_like(u)], -1)
    depth = -2.0 / (rays @ normal)  # the plane normal . p == -2 m
    assert (depth > 0.5).all() and (depth < 4.5).all()
    points = backproject(depth, intr)
    valid = np.ones(depth.shape, dtype=bool)

    normals = depth_normals(points, valid, step)

    assert normals.shape == points.shape
    has = np.isfinite(normals).all(axis=-1)
    assert has[2 * step : -2 * step, 2 * step : -2 * step].all()
    assert _angles_deg(normals[has], normal).max() < 1.0
    # Oriented toward the camera at the origin.
    assert (np.einsum("kc,kc->k", normals[has], points[has]) < 0).all()


def test_depth_normals_do_not_bridge_a_depth_edge() -> None:
    intr = QUICK_INTRINSICS
    depth = np.full((240, 320), 1.5)
    depth[:, 160:] = 3.0  # two fronto-parallel planes, one behind the other
    normals = depth_normals(backproject(depth, intr), np.ones(depth.shape, dtype=bool), 2)
    has = np.isfinite(normals).all(axis=-1)
    assert has.mean() > 0.8
    # Every normal that was computed is the planes' normal, -z (toward the camera).
    assert _angles_deg(normals[has], np.array([0.0, 0.0, -1.0])).max() < 1.0


# --------------------------------------------------------------------------- cell_grid


def test_cell_grid_keeps_one_point_per_occupied_cell() -> None:
    rng = np.random.default_rng(1)
    cell = 0.1
    # 300 spots on a 20 cm lattice, each scanned 1-30 times at the same place
    # (one spot 2000 times): whatever the grid's origin, each spot is one cell.
    lattice = np.stack(np.meshgrid(*[np.arange(10)] * 3, indexing="ij"), -1).reshape(-1, 3)
    spots = lattice[rng.choice(len(lattice), 300, replace=False)] * 0.2 + 0.013
    per_spot = rng.integers(1, 30, len(spots))
    per_spot[0] = 2000
    order = rng.permutation(int(per_spot.sum()))
    points = np.repeat(spots, per_spot, axis=0)[order]
    spot_of_point = np.repeat(np.arange(len(spots)), per_spot)[order]

    cell_points, cell_of_point, counts = cell_grid(points, cell)

    assert cell_points.shape == (300, 3)
    assert cell_of_point.shape == (len(points),) and counts.shape == (300,)
    assert counts.sum() == len(points)
    # One to one: every point maps to its spot's cell, which holds just that spot.
    pairs = np.unique(np.stack([cell_of_point, spot_of_point], 1), axis=0)
    assert len(pairs) == 300
    cell_of_spot = np.empty(300, dtype=np.int64)
    cell_of_spot[pairs[:, 1]] = pairs[:, 0]
    np.testing.assert_allclose(cell_points[cell_of_spot], spots, atol=1e-12)
    np.testing.assert_array_equal(counts[cell_of_spot], per_spot)


def test_cell_grid_averages_the_points_of_each_cell() -> None:
    rng = np.random.default_rng(2)
    cell = 0.1
    points = np.vstack([rng.uniform(0.0, 1.0, (3000, 3)),
                        rng.uniform(0.3, 0.34, (2000, 3))])  # a dense 4 cm spot

    cell_points, cell_of_point, counts = cell_grid(points, cell)

    assert counts.sum() == len(points)
    np.testing.assert_array_equal(np.bincount(cell_of_point, minlength=len(counts)), counts)
    for k in range(len(counts)):
        members = points[cell_of_point == k]
        np.testing.assert_allclose(cell_points[k], members.mean(axis=0), atol=1e-12)
        assert (np.ptp(members, axis=0) < cell).all()
    # A 1 m cube spans at most 11 cells per axis, and the dense spot's 2000
    # points collapse into the (at most 8) cells it straddles.
    assert len(counts) <= 11**3
    spot = np.unique(cell_of_point[3000:])
    assert len(spot) <= 8 and counts[spot].sum() >= 2000


# --------------------------------------------------------------------------- knn_normals


def test_knn_normals_of_a_noisy_plane_recover_its_normal() -> None:
    rng = np.random.default_rng(2)
    normal = np.array([0.48, -0.6, 0.64])
    normal /= np.linalg.norm(normal)
    e1 = np.cross(normal, [1.0, 0.0, 0.0])
    e1 /= np.linalg.norm(e1)
    e2 = np.cross(normal, e1)
    uv = rng.uniform(-1.0, 1.0, (2000, 2))
    points = (uv[:, :1] * e1 + uv[:, 1:] * e2 + 3.0 * normal
              + rng.normal(0.0, 0.001, (2000, 1)) * normal)

    normals, curvature = knn_normals(points, 16)

    assert normals.shape == (2000, 3) and curvature.shape == (2000,)
    np.testing.assert_allclose(np.linalg.norm(normals, axis=1), 1.0, atol=1e-9)
    assert _axial_angles_deg(normals, normal).max() < 2.0
    assert np.median(curvature) < 0.005 and curvature.max() < 0.01


def test_knn_curvature_is_high_on_isotropic_scatter() -> None:
    rng = np.random.default_rng(3)
    _, curvature = knn_normals(rng.normal(0.0, 1.0, (2000, 3)), 16)
    assert np.median(curvature) > 0.1


# --------------------------------------------------------------------------- prepare_cloud


@pytest.fixture(scope="module")
def small_room_points() -> np.ndarray:
    cloud, _ = sample_cloud(make_room("rectangular", 0), 0, n_points=5_000, pose=False)
    return np.asarray(cloud.points_input)


def test_prepare_cloud_rejects_a_cloud_in_millimetres(small_room_points: np.ndarray) -> None:
    cloud = PointCloud(small_room_points * 1000.0)
    with pytest.raises(InvalidInput, match="millimetres"):
        prepare_cloud(cloud, Parameters(), 0.05)
    with pytest.raises(InvalidInput, match="millimetres"):
        reconstruct(cloud)


def test_prepare_cloud_rejects_a_tiny_cloud(small_room_points: np.ndarray) -> None:
    with pytest.raises(InvalidInput, match="spans only"):
        prepare_cloud(PointCloud(small_room_points * 0.01), Parameters(), 0.05)
    with pytest.raises(InvalidInput, match="finite points"):
        prepare_cloud(PointCloud(small_room_points[:150]), Parameters(), 0.05)
    with pytest.raises(InvalidInput):
        reconstruct(PointCloud(small_room_points[:150]))


def test_reconstruct_rejects_a_depth_map_out_of_range() -> None:
    frame = DepthFrame(np.full((240, 320), 9.0), QUICK_INTRINSICS)  # beyond depth_max
    with pytest.raises(InvalidInput, match="valid"):
        reconstruct(frame)
