"""Step 9 (METHOD.md): hypothesis planes by 1-D mean shift, robust to points beyond a wall."""

from __future__ import annotations

import numpy as np
import pytest

from manhattan_mesh.core.pipeline.planes import hypothesis_planes, offset_modes, refine_offset

#: Area one sample stands for, m^2 (a 5 cm cell).
CELL_AREA = 0.05 * 0.05
BANDWIDTH = 0.03


def _plane(offset: float, n: int, rng: np.random.Generator, noise: float = 0.003) -> np.ndarray:
    return rng.normal(offset, noise, n)


#: offset_modes reports its modes on a grid of bandwidth / 2 (merging
#: near-duplicates); refine_offset then places the plane precisely.
MODE_GRID_ERROR = BANDWIDTH / 4


def test_offset_modes_find_two_planes_a_metre_apart() -> None:
    rng = np.random.default_rng(0)
    offsets = np.r_[_plane(0.0, 2000, rng), _plane(1.0, 1500, rng)]
    modes = offset_modes(offsets, np.full(len(offsets), CELL_AREA), BANDWIDTH, 0.4)
    assert len(modes) == 2
    np.testing.assert_allclose(modes, [0.0, 1.0], atol=MODE_GRID_ERROR)


@pytest.mark.parametrize(
    ("spread", "smear"), [((0.02, 1.5), False), ((0.005, 0.15), True)], ids=["sparse", "smear"]
)
def test_offset_modes_ignore_points_spread_behind_a_wall(
    spread: tuple[float, float], smear: bool
) -> None:
    """Thesis 4.4: window reflections behind a wall dragged it outward."""
    rng = np.random.default_rng(1)
    wall = _plane(1.0, 1500, rng)
    behind = 1.0 + rng.uniform(*spread, 600)  # 40 % as many points as the wall, beyond it
    offsets = np.r_[_plane(0.0, 2000, rng), wall, behind]
    weights = np.full(len(offsets), CELL_AREA)
    if smear:  # the mean of what lies near the wall is badly biased
        assert offsets[np.abs(offsets - 1.0) < 3 * BANDWIDTH].mean() - 1.0 > 0.008

    modes = offset_modes(offsets, weights, BANDWIDTH, 0.4)

    assert len(modes) == 2, modes
    assert abs(modes[0]) < MODE_GRID_ERROR and abs(modes[1] - 1.0) < MODE_GRID_ERROR
    # What the pipeline does with a mode: the wall lands on its dense mode.
    offset, _ = refine_offset(offsets, float(modes[1]), tolerance=0.03)
    assert abs(offset - 1.0) < 0.002


@pytest.mark.xfail(strict=True, reason=(
    "offset_modes rounds its modes to multiples of bandwidth/2 (15 mm): a plane at "
    "1.012 m is reported at 1.020 m, 8 mm off (refine_offset fixes it downstream)"))
def test_offset_modes_are_within_5mm_of_an_off_grid_plane() -> None:
    rng = np.random.default_rng(0)
    offsets = np.r_[_plane(0.0, 2000, rng), _plane(1.012, 1500, rng)]
    modes = offset_modes(offsets, np.full(len(offsets), CELL_AREA), BANDWIDTH, 0.4)
    assert len(modes) == 2
    np.testing.assert_allclose(modes, [0.0, 1.012], atol=0.005)


def test_offset_modes_drop_planes_below_the_least_support() -> None:
    rng = np.random.default_rng(2)
    offsets = np.r_[_plane(0.0, 2000, rng), _plane(2.0, 40, rng)]  # 0.1 m^2 at 2 m
    modes = offset_modes(offsets, np.full(len(offsets), CELL_AREA), BANDWIDTH, 0.4)
    np.testing.assert_allclose(modes, [0.0], atol=MODE_GRID_ERROR)
    assert len(offset_modes(np.empty(0), np.empty(0), BANDWIDTH, 0.4)) == 0


def test_refine_offset_is_robust_to_outliers_beyond_the_plane() -> None:
    rng = np.random.default_rng(3)
    inliers = _plane(2.0, 800, rng)
    outliers = 2.0 + rng.uniform(0.005, 0.3, 200)  # 20 % beyond the plane
    offsets = np.r_[inliers, outliers]
    assert offsets.mean() - 2.0 > 0.02  # a plain mean is 3 cm off

    offset, mask = refine_offset(offsets, 2.01, tolerance=0.03)

    assert abs(offset - 2.0) < 0.002
    assert mask.shape == offsets.shape and mask.dtype == np.bool_
    assert mask[:800].mean() > 0.99  # the plane's samples are its inliers ...
    assert not mask[800:][outliers > 2.0 + 0.04].any()  # ... what lies well beyond is not


def test_hypothesis_planes_find_the_planes_of_an_axis_aligned_box() -> None:
    rng = np.random.default_rng(4)
    n = 3000
    # Floor z = 0, a wall x = 2 and a wall y = -1, 2 m x 2 m each, 3 mm noise.
    floor = np.c_[rng.uniform(0, 2, n), rng.uniform(-1, 1, n), rng.normal(0.0, 0.003, n)]
    wall_x = np.c_[rng.normal(2.0, 0.003, n), rng.uniform(-1, 1, n), rng.uniform(0, 2, n)]
    wall_y = np.c_[rng.uniform(0, 2, n), rng.normal(-1.0, 0.003, n), rng.uniform(0, 2, n)]
    points = np.vstack([floor, wall_x, wall_y])
    normals = np.repeat(np.eye(3)[[2, 0, 1]], n, axis=0)
    weights = np.full(len(points), 4.0 / n)  # each plane is 4 m^2

    planes = hypothesis_planes(points, normals, weights, inlier_angle_deg=15.0,
                               bandwidth=BANDWIDTH, tolerance=0.03, min_support=0.1)

    assert [len(p) for p in planes] == [1, 1, 1]
    for axis, expected in ((0, 2.0), (1, -1.0), (2, 0.0)):
        plane = planes[axis][0]
        assert plane.axis == axis
        assert plane.offset == pytest.approx(expected, abs=0.002)
        assert plane.support == pytest.approx(4.0, rel=0.02)
        assert plane.n_samples == pytest.approx(n, rel=0.02)
