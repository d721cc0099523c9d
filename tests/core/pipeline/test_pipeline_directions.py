"""Steps 4-5 and 7 (METHOD.md): features, major directions, the horizontal pair."""

from __future__ import annotations

import numpy as np
import pytest
from scipy.spatial.transform import Rotation

from bench.metrics import frame_errors
from manhattan_mesh.core.pipeline.directions import (
    azimuth_zenith,
    closest_rotation,
    direction_modes,
    horizontal_pair,
    kmeans_em_directions,
    seam_free_chart,
)


def _axial_cluster(axis: np.ndarray, n: int, spread_deg: float,
                   rng: np.random.Generator) -> np.ndarray:
    """``n`` unit normals around ``axis`` (either sign, as PCA gives them)."""
    v = axis + rng.normal(0.0, np.radians(spread_deg), (n, 3))
    v /= np.linalg.norm(v, axis=1, keepdims=True)
    return v * rng.choice([-1.0, 1.0], (n, 1))


def _uniform(n: int, rng: np.random.Generator) -> np.ndarray:
    v = rng.normal(size=(n, 3))
    return v / np.linalg.norm(v, axis=1, keepdims=True)


def _axial_deg(a: np.ndarray, b: np.ndarray) -> float:
    return float(np.degrees(np.arccos(min(1.0, abs(float(a @ b))))))


def _manhattan_normals(rotation: np.ndarray, rng: np.random.Generator,
                       sizes: tuple[int, int, int] = (3000, 2000, 1500),
                       clutter: int = 1500, spread_deg: float = 3.0) -> np.ndarray:
    """Normals of a Manhattan scene whose axes are the rows of ``rotation``."""
    parts = [_axial_cluster(rotation[k], n, spread_deg, rng) for k, n in enumerate(sizes)]
    return np.vstack([*parts, _uniform(clutter, rng)])


# --------------------------------------------------------------------------- closest_rotation


def test_closest_rotation_returns_a_proper_rotation() -> None:
    rng = np.random.default_rng(0)
    for _ in range(20):
        r = closest_rotation(rng.normal(size=(3, 3)))
        np.testing.assert_allclose(r @ r.T, np.eye(3), atol=1e-12)
        assert np.linalg.det(r) == pytest.approx(1.0, abs=1e-12)
    reflection = np.diag([1.0, 1.0, -1.0]) @ Rotation.random(random_state=1).as_matrix()
    assert np.linalg.det(closest_rotation(reflection)) == pytest.approx(1.0, abs=1e-12)


def test_closest_rotation_is_the_identity_on_rotations() -> None:
    for q in Rotation.random(10, random_state=2).as_matrix():
        np.testing.assert_allclose(closest_rotation(q), q, atol=1e-12)


def test_closest_rotation_undoes_a_small_perturbation() -> None:
    rng = np.random.default_rng(3)
    q = Rotation.random(random_state=3).as_matrix()
    r = closest_rotation(q + rng.normal(0.0, 1e-3, (3, 3)))
    assert frame_errors(r, q).frame_deg < 0.2


# --------------------------------------------------------------------------- direction_modes


@pytest.mark.parametrize("seed", [0, 1])
def test_direction_modes_recover_three_perpendicular_axes(seed: int) -> None:
    rng = np.random.default_rng(seed)
    q = Rotation.random(random_state=seed + 10).as_matrix()
    normals = _manhattan_normals(q, rng)

    modes, support = direction_modes(normals, np.ones(len(normals)))

    assert modes.shape[1] == 3 and len(modes) >= 3 and len(support) == len(modes)
    np.testing.assert_allclose(np.linalg.norm(modes, axis=1), 1.0, atol=1e-9)
    assert (np.diff(support) <= 0).all()  # strongest first
    # The three strongest modes are the three axes, biggest cluster first.
    for k in range(3):
        assert _axial_deg(modes[k], q[k]) < 1.0
    # Clutter makes no mode anywhere near as strong as the weakest axis.
    assert support[3:].max(initial=0.0) < 0.2 * support[2]


def test_direction_modes_follow_the_weights() -> None:
    rng = np.random.default_rng(4)
    q = Rotation.random(random_state=4).as_matrix()
    normals = _manhattan_normals(q, rng, sizes=(3000, 2000, 1500), clutter=0)
    weights = np.r_[np.full(3000, 0.1), np.full(2000, 0.1), np.full(1500, 1.0)]
    modes, _ = direction_modes(normals, weights)
    assert _axial_deg(modes[0], q[2]) < 1.0


# --------------------------------------------------------------------------- horizontal_pair


@pytest.mark.parametrize("seed", [0, 1, 2])
def test_horizontal_pair_recovers_the_wall_direction(seed: int) -> None:
    rng = np.random.default_rng(seed)
    q = Rotation.random(random_state=seed + 20).as_matrix()
    vertical, wall_a, wall_b = q[2], q[0], q[1]
    normals = np.vstack([
        _axial_cluster(vertical, 3000, 2.0, rng),  # floor and ceiling
        _axial_cluster(wall_a, 1500, 2.0, rng),
        _axial_cluster(wall_b, 600, 2.0, rng),
        _uniform(1000, rng),
    ])

    first, support = horizontal_pair(vertical, normals, np.ones(len(normals)))

    assert abs(float(first @ vertical)) < 1e-9
    assert np.linalg.norm(first) == pytest.approx(1.0)
    assert min(_axial_deg(first, wall_a), _axial_deg(first, wall_b)) < 1.0
    # Its support is the two wall clusters (not the floor, not all the clutter).
    assert 1500 + 600 <= support < 1500 + 600 + 400


# --------------------------------------------------------------------------- kmeans_em_directions


@pytest.mark.parametrize("seed", [0, 1, 2])
def test_kmeans_em_recovers_a_random_rotation(seed: int) -> None:
    rng = np.random.default_rng(seed)
    q = Rotation.random(random_state=seed + 30).as_matrix()
    normals = _manhattan_normals(q, rng)

    r = kmeans_em_directions(normals, np.ones(len(normals)), np.random.default_rng(0))

    np.testing.assert_allclose(r @ r.T, np.eye(3), atol=1e-9)
    assert np.linalg.det(r) == pytest.approx(1.0)
    # Up to a permutation and signs of the axes (the 24 rotations of the cube).
    assert frame_errors(r, q).axes_deg < 1.0


def test_kmeans_em_is_deterministic_for_a_seed() -> None:
    rng = np.random.default_rng(5)
    normals = _manhattan_normals(Rotation.random(random_state=5).as_matrix(), rng)
    w = np.ones(len(normals))
    a = kmeans_em_directions(normals, w, np.random.default_rng(7))
    b = kmeans_em_directions(normals, w, np.random.default_rng(7))
    np.testing.assert_array_equal(a, b)


# --------------------------------------------------------------------------- azimuth_zenith


SEAM_MARGIN_DEG = 10.0


@pytest.mark.parametrize("rotation_seed", [None, 40, 43, 47])
def test_azimuth_zenith_keeps_every_cluster_off_the_seams(rotation_seed: int | None) -> None:
    """Normals along the input axes put, in the naive chart, one cluster on the
    pole (z) and one on the azimuth seam (-x at +-pi): the chart must avoid both."""
    rng = np.random.default_rng(6)
    q = np.eye(3)
    if rotation_seed is not None:
        q = Rotation.random(random_state=rotation_seed).as_matrix()
    n = 1000
    normals = np.vstack([_axial_cluster(q[k], n, 2.0, rng) for k in range(3)])

    chart = seam_free_chart(normals)
    np.testing.assert_allclose(chart @ chart.T, np.eye(3), atol=1e-9)
    assert np.linalg.det(chart) == pytest.approx(1.0)
    for axis in q:
        c = chart @ axis
        c = c if c[2] >= 0 else -c
        azimuth = np.degrees(np.arctan2(c[1], c[0]))
        zenith = np.degrees(np.arccos(min(1.0, c[2])))
        assert 180.0 - abs(azimuth) > SEAM_MARGIN_DEG
        assert zenith > SEAM_MARGIN_DEG

    features = np.degrees(azimuth_zenith(normals))
    assert features.shape == (3 * n, 2)
    assert (features[:, 0] > -180.0).all() and (features[:, 0] <= 180.0).all()
    assert (features[:, 1] >= 0.0).all() and (features[:, 1] <= 90.0).all()
    for k in range(3):
        cluster = features[k * n : (k + 1) * n]
        # One compact blob (a 2-degree cluster spans ~15 degrees of azimuth at
        # zenith 55): not split across the seam (a span near 360 degrees) nor
        # mirrored by the hemisphere flip.
        assert (np.ptp(cluster, axis=0) < 30.0).all()
        assert (cluster[:, 1] > 0.5 * SEAM_MARGIN_DEG).all()
