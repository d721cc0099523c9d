"""Per-sample labels (contract "Labels"): shape, codes, accuracy, element index."""

from __future__ import annotations

from typing import TYPE_CHECKING

import numpy as np
import pytest
from scipy.spatial import cKDTree

from bench.metrics import label_scores
from manhattan_mesh.core.inputs import PointCloud
from manhattan_mesh.core.pipeline import reconstruct
from manhattan_mesh.core.scene import (
    LABEL_CEILING,
    LABEL_CLUTTER,
    LABEL_FLOOR,
    LABEL_NAMES,
    LABEL_OBJECT,
    LABEL_OUTLIER,
    LABEL_UNUSED,
    LABEL_WALL,
    Ceiling,
    Cuboid,
    Floor,
    Reconstruction,
    Wall,
)

if TYPE_CHECKING:
    from tests.core.pipeline.conftest import Run, Runs

KINDS = ("rectangular", "l_shaped", "alcove")
#: Structure (floor, ceiling, walls) against the rest, F1 over valid samples.
MIN_STRUCTURE_F1 = 0.97


def _run(runs: Runs, which: str) -> Run:
    kind, name = which.split("-")
    return runs.cloud(name) if kind == "cloud" else runs.depth(name)


RUNS = [f"cloud-{k}" for k in KINDS] + [f"depth-{k}" for k in KINDS]
#: The L-shaped frame (seed 3) faces a wardrobe whose wall is hidden: see the reason.
_L_FRAME = pytest.param("depth-l_shaped", marks=pytest.mark.xfail(strict=True, reason=(
    "depth frame of the L room (seed 3): the front of a 1.85 m tall, 1.42 m wide wardrobe "
    "(truth-frame y = 1.147 m; its wall, y = 1.556 m, is hidden) is taken as a wall: "
    "19,693 object pixels labelled wall, spurious 1, structure F1 0.776, wall F1 0.737")))
F1_RUNS = [f"cloud-{k}" for k in KINDS] + ["depth-rectangular", _L_FRAME, "depth-alcove"]


def test_cloud_labels_have_one_uint8_code_per_point(runs: Runs) -> None:
    run = runs.cloud("rectangular")
    n = run.data.n_samples
    rec = run.rec
    assert rec.labels.shape == (n,) and rec.labels.dtype == np.uint8
    assert rec.element_index.shape == (n,) and rec.element_index.dtype == np.int32
    assert rec.points_input.shape == (n, 3)
    np.testing.assert_array_equal(rec.points_input, run.data.points_input)
    assert set(np.unique(rec.labels)) <= set(LABEL_NAMES)


def test_depth_labels_have_the_image_shape_and_zero_where_invalid(runs: Runs) -> None:
    run = runs.depth("rectangular")
    depth = run.data.depth_m
    rec = run.rec
    assert rec.labels.shape == depth.shape == (240, 320)
    assert rec.labels.dtype == np.uint8
    assert rec.element_index.shape == depth.shape and rec.points_input.shape == (240, 320, 3)
    invalid = ~np.isfinite(depth)
    assert invalid.sum() > 100  # dropouts and out-of-range pixels
    assert (rec.labels[invalid] == LABEL_UNUSED).all()
    assert (rec.element_index[invalid] == -1).all()
    assert np.isnan(rec.points_input[invalid]).all()
    assert set(np.unique(rec.labels)) <= set(LABEL_NAMES)
    # Most valid pixels are used (only the 8-neighbour filter drops a few).
    assert (rec.labels[~invalid] != LABEL_UNUSED).mean() > 0.95


def test_missing_points_of_a_cloud_get_label_zero(runs: Runs) -> None:
    run = runs.cloud("rectangular")
    points = np.array(run.data.points_input)
    missing = np.zeros(len(points), dtype=bool)
    missing[::50] = True
    points[missing] = np.nan  # an organised cloud keeps its holes in place

    rec = reconstruct(PointCloud(points))

    assert rec.labels.shape == (len(points),)
    assert (rec.labels[missing] == LABEL_UNUSED).all()
    assert (rec.element_index[missing] == -1).all()
    assert (rec.labels[~missing] != LABEL_UNUSED).all()
    truth = run.truth.labels.copy()
    truth[missing] = LABEL_UNUSED
    assert label_scores(rec.labels, truth)["f1_structure"] >= MIN_STRUCTURE_F1


@pytest.mark.parametrize("which", F1_RUNS)
def test_structure_labels_match_the_truth(runs: Runs, which: str) -> None:
    run = _run(runs, which)
    scores = label_scores(run.rec.labels, run.truth.labels)
    assert scores["f1_structure"] >= MIN_STRUCTURE_F1, scores
    assert scores["f1_floor"] >= 0.95, scores
    if which.startswith("cloud"):
        assert scores["f1_ceiling"] >= 0.95, scores


def _element_type(element: object) -> int:
    if isinstance(element, Floor):
        return LABEL_FLOOR
    if isinstance(element, Ceiling):
        return LABEL_CEILING
    if isinstance(element, Wall):
        return LABEL_WALL
    assert isinstance(element, Cuboid)
    return LABEL_OBJECT


def _plane_distance(rec: Reconstruction, element: object, aligned: np.ndarray) -> np.ndarray:
    if isinstance(element, Wall):
        return np.abs(aligned[:, element.axis_index] - element.offset)
    assert isinstance(element, Floor | Ceiling)
    return np.abs(aligned[:, 2] - element.height)


@pytest.mark.parametrize("which", RUNS)
def test_element_index_points_at_the_labelled_element(runs: Runs, which: str) -> None:
    rec = _run(runs, which).rec
    elements = rec.scene.elements
    labels = rec.labels.ravel()
    index = rec.element_index.ravel()
    assert index.min() >= -1 and index.max() < len(elements)

    # No element for unused samples and outliers; structure samples always have one.
    assert (index[np.isin(labels, (LABEL_UNUSED, LABEL_OUTLIER))] == -1).all()
    surfaces = np.isin(labels, (LABEL_FLOOR, LABEL_CEILING, LABEL_WALL, LABEL_OBJECT))
    assert (index[surfaces] >= 0).all()
    # Floor samples point at the floor, wall samples at walls, object samples at
    # cuboids (clutter may point at a "clutter" cuboid, as in the synthetic truth).
    has = index >= 0
    types = np.array([_element_type(e) for e in elements])
    expected = np.where(labels[has] == LABEL_CLUTTER, LABEL_OBJECT, labels[has])
    np.testing.assert_array_equal(types[index[has]], expected)

    # ... and lie on that element's plane.
    aligned = rec.points_input.reshape(-1, 3) @ rec.scene.frame.matrix.T
    limit = 0.01 if which.startswith("cloud") else 0.02
    for k, element in enumerate(elements):
        if isinstance(element, Cuboid):
            continue
        own = index == k
        if not own.any():
            continue
        assert np.median(_plane_distance(rec, element, aligned[own])) < limit, element.id
    assert (index == 0).sum() > 0.05 * has.sum()  # the floor, element 0, has samples


_INFERRED_CLAIMS = {
    "rectangular": "37 px (11 wall, 26 object) on inferred wall_3",
    "l_shaped": "40 px (36 wall, 4 floor) on inferred wall_1",
    "alcove": "13 floor px on inferred wall_5",
}


@pytest.mark.parametrize("kind", [
    pytest.param(kind, marks=pytest.mark.xfail(strict=True, reason=(
        "depth frames (seed 3) label samples as walls that carry observed_fraction 0 "
        f"(inferred, 'not observed'): {claim}")))
    for kind, claim in _INFERRED_CLAIMS.items()
])
def test_inferred_walls_claim_no_samples(runs: Runs, kind: str) -> None:
    """A wall with ``observed_fraction: 0`` was not observed (contract): no sample is it."""
    rec = runs.depth(kind).rec
    inferred = [k for k, e in enumerate(rec.scene.elements)
                if isinstance(e, Wall) and e.observed_fraction == 0]
    assert inferred  # a single frame always closes the room with inferred walls
    claims = {rec.scene.elements[k].id: int((rec.element_index == k).sum()) for k in inferred}
    assert sum(claims.values()) == 0, claims


def test_a_low_plate_on_the_floor_is_not_floor() -> None:
    """A chair's base 1.5 cm above a floor scanned to 3 mm is not floor (S3DIS's chairs)."""
    from manhattan_mesh.core.synthetic import make_room, sample_cloud

    room = make_room("rectangular", 5)
    cloud, truth = sample_cloud(room, 5, n_points=60_000, noise=0.003, outliers=False)
    rng = np.random.default_rng(5)
    # A 0.6 m disc 1.5 cm above the floor, where the floor is clear (farthest
    # from walls and things), about as dense as the floor.
    aligned = cloud.points_input @ truth.aligned_from_input.T
    on_floor = truth.labels == LABEL_FLOOR
    standing = ~np.isin(truth.labels, [LABEL_FLOOR, LABEL_CEILING])
    distance, _ = cKDTree(aligned[standing, :2]).query(aligned[on_floor, :2])
    middle = aligned[on_floor][int(np.argmax(distance)), :2]
    assert distance.max() > 0.4
    n = 1500
    radius = 0.3 * np.sqrt(rng.uniform(0.0, 1.0, n))
    angle = rng.uniform(0.0, 2 * np.pi, n)
    plate_aligned = np.c_[middle[0] + radius * np.cos(angle), middle[1] + radius * np.sin(angle),
                          np.full(n, truth.floor_height + 0.015) + rng.normal(0.0, 0.003, n)]
    # aligned = R @ input, R a rotation: input = R.T @ aligned.
    plate_input = plate_aligned @ truth.aligned_from_input
    rec = reconstruct(PointCloud(np.vstack([cloud.points_input, plate_input])))

    labels = rec.labels
    assert np.mean(labels[: len(on_floor)][on_floor] == LABEL_FLOOR) > 0.97
    assert np.mean(labels[len(on_floor):] == LABEL_FLOOR) < 0.1
