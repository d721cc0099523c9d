"""Step 10 (METHOD.md): floor, ceiling, walls and the rectilinear footprint."""

from __future__ import annotations

from collections.abc import Iterable
from typing import TYPE_CHECKING

import numpy as np
import pytest

from bench.metrics import (
    evaluate,
    frame_errors,
    inside_polygon,
    match_walls,
    plain_wall,
    wall_in_truth_frame,
)
from manhattan_mesh.core.inputs import PointCloud
from manhattan_mesh.core.pipeline import reconstruct
from manhattan_mesh.core.scene import LABEL_OUTLIER, Reconstruction
from manhattan_mesh.core.synthetic import GroundTruth, Room

if TYPE_CHECKING:
    from tests.core.pipeline.conftest import Runs

#: Walls, floor and ceiling are placed to within a centimetre.
PLANE_TOLERANCE_M = 0.01
KINDS = ("rectangular", "l_shaped", "alcove")


def _wall_errors_m(rec: Reconstruction, truth: GroundTruth,
                   candidates: Iterable[int] | None = None) -> dict[int, float]:
    """Offset error of every matched true wall, m, keyed by the true wall's index."""
    snap = frame_errors(rec.scene.frame.matrix, truth.aligned_from_input).snap
    predicted = [wall_in_truth_frame(plain_wall(w), snap) for w in rec.scene.walls]
    match = match_walls(predicted, [plain_wall(w) for w in truth.walls], candidates)
    return {i: err for i, _, err in match.pairs}


def _signed_area(polygon: np.ndarray) -> float:
    x, y = polygon[:, 0], polygon[:, 1]
    return 0.5 * float(x @ np.roll(y, -1) - y @ np.roll(x, -1))


@pytest.mark.parametrize("kind", KINDS)
def test_cloud_footprint_is_the_rooms_rectilinear_polygon(runs: Runs, kind: str) -> None:
    run = runs.cloud(kind)
    scene = run.rec.scene
    footprint = np.asarray(scene.footprint)
    n_corners = len(run.truth.footprint)  # 4, 6 (L) or 8 (alcove)

    assert footprint.shape == (n_corners, 2)
    assert _signed_area(footprint) > 0  # counter-clockwise
    edges = np.roll(footprint, -1, axis=0) - footprint
    assert (np.min(np.abs(edges), axis=1) == 0).all()  # every edge parallel to an axis
    metrics = evaluate(run.rec, run.truth, "cloud")
    assert metrics["fp_iou"] > 0.97
    assert metrics["wall_recall"] == 1.0 and metrics["spurious"] == 0
    assert len(scene.walls) == n_corners
    errors = _wall_errors_m(run.rec, run.truth)
    assert max(errors.values()) < PLANE_TOLERANCE_M
    assert metrics["floor_cm"] < 100 * PLANE_TOLERANCE_M
    assert metrics["ceiling_cm"] < 100 * PLANE_TOLERANCE_M


@pytest.mark.parametrize("kind", KINDS)
def test_walls_lie_on_the_footprint_and_face_the_room(runs: Runs, kind: str) -> None:
    scene = runs.cloud(kind).rec.scene
    footprint = np.asarray(scene.footprint)
    for a, b in zip(footprint, np.roll(footprint, -1, axis=0), strict=True):
        axis = 0 if a[0] == b[0] else 1  # the edge lies on aligned[axis] == offset
        lo, hi = sorted((a[1 - axis], b[1 - axis]))
        assert any(
            w.axis_index == axis and w.offset == pytest.approx(a[axis], abs=1e-9)
            and w.start <= lo + 1e-9 and w.end >= hi - 1e-9
            for w in scene.walls
        ), f"no wall along footprint edge {a} -> {b}"
    for wall in scene.walls:
        probe = np.zeros(2)
        probe[wall.axis_index] = wall.offset + 0.05 * wall.inward
        probe[1 - wall.axis_index] = 0.5 * (wall.start + wall.end)
        assert inside_polygon(probe[:1], probe[1:], footprint)[0], wall


def _outliers_behind_windows(room: Room, truth: GroundTruth, rng: np.random.Generator,
                             per_window: int = 1500) -> tuple[np.ndarray, np.ndarray]:
    """Extra points 3 cm to 1.5 m beyond each window (reflections, the view outside).

    Returns input-frame points and their distance beyond the wall, m.
    """
    # The truth's aligned frame is the room's world frame shifted by the pose.
    shift = np.r_[np.subtract(truth.footprint[0], room.footprint[0]), truth.floor_height]
    points, beyond = [], []
    for opening in room.openings:
        if opening.kind != "window":
            continue
        wall = truth.walls[opening.wall]
        a = wall.axis_index
        depth = rng.uniform(0.03, 1.5, per_window)
        p = np.zeros((per_window, 3))
        p[:, a] = wall.offset - wall.inward * depth
        p[:, 1 - a] = rng.uniform(opening.start, opening.end, per_window) + shift[1 - a]
        p[:, 2] = rng.uniform(opening.bottom, opening.top, per_window) + shift[2]
        points.append(p)
        beyond.append(depth)
    aligned = np.vstack(points)
    return aligned @ truth.aligned_from_input, np.concatenate(beyond)  # p_input = R.T p


def test_outliers_behind_windows_do_not_move_the_walls(runs: Runs) -> None:
    """Thesis 4.4: walls were dragged outward by what was seen through windows."""
    run = runs.cloud("rectangular")
    windows = [o.wall for o in run.room.openings if o.kind == "window"]
    assert len(windows) == 2 and (run.truth.labels == LABEL_OUTLIER).sum() > 100
    extra, beyond = _outliers_behind_windows(run.room, run.truth, np.random.default_rng(0))
    n = run.data.n_samples
    cloud = PointCloud(np.vstack([run.data.points_input, extra]))

    rec = reconstruct(cloud)

    errors = _wall_errors_m(rec, run.truth)
    assert sorted(errors) == [0, 1, 2, 3]
    assert max(errors.values()) < PLANE_TOLERANCE_M
    assert max(errors[i] for i in windows) < PLANE_TOLERANCE_M
    labels = rec.labels
    # The generator's own outliers and the added ones are labelled outliers ...
    assert (labels[:n][run.truth.labels == LABEL_OUTLIER] == LABEL_OUTLIER).mean() > 0.98
    assert (labels[n:][beyond > 0.15] == LABEL_OUTLIER).mean() > 0.98
    # ... and almost nothing else is.
    assert (labels[:n][run.truth.labels != LABEL_OUTLIER] == LABEL_OUTLIER).mean() < 0.005


@pytest.mark.parametrize(
    "seed",
    [
        1,
        2,
        3,
        4,
    ],
)
def test_depth_frame_finds_the_visible_walls_and_the_floor(runs: Runs, seed: int) -> None:
    run = runs.depth("rectangular", seed)
    metrics = evaluate(run.rec, run.truth, "depth")
    assert metrics["up_ok"]
    assert metrics["floor_cm"] < 100 * PLANE_TOLERANCE_M
    errors = _wall_errors_m(run.rec, run.truth, run.truth.visible_walls)
    assert metrics["spurious"] == 0
    assert sorted(errors) == sorted(run.truth.visible_walls)
    assert max(errors.values()) < PLANE_TOLERANCE_M
