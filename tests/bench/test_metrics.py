"""Benchmark metrics on the perfect prediction (the truth itself) and on perturbed truth."""

from __future__ import annotations

import dataclasses
import math

import numpy as np
import pytest
from scipy.spatial.transform import Rotation

from bench.metrics import (
    CUBE_ROTATIONS,
    OBJECT_MIN_SAMPLES,
    REPORTED,
    TARGETS,
    Z_QUARTER_TURNS,
    PlainWall,
    box_iou_matrix,
    detection_scores,
    evaluate,
    face_offsets,
    failed_metrics,
    frame_errors,
    held_by_samples,
    held_by_volume,
    label_scores,
    match_walls,
    object_candidates,
    object_metrics,
    polygon_iou,
    reliability,
    reliability_table,
    statistic,
    summarise,
    truth_as_reconstruction,
    wall_in_truth_frame,
)
from manhattan_mesh.core.inputs import DepthFrame, PointCloud
from manhattan_mesh.core.scene import (
    LABEL_CLUTTER,
    LABEL_OBJECT,
    LABEL_WALL,
    Cuboid,
    Reconstruction,
    Wall,
)
from manhattan_mesh.core.synthetic import (
    QUICK_INTRINSICS,
    GroundTruth,
    _walls_from_footprint,
    make_room,
    render_depth,
    sample_cloud,
)


@pytest.fixture(scope="module")
def cloud_case() -> tuple[PointCloud, GroundTruth]:
    room = make_room("l_shaped", 21, windows=1)
    return sample_cloud(room, 21, n_points=20_000)


@pytest.fixture(scope="module")
def depth_case() -> tuple[DepthFrame, GroundTruth]:
    room = make_room("rectangular", 22)
    return render_depth(room, 22, intrinsics=QUICK_INTRINSICS)


def _replace_scene(rec: Reconstruction, **changes: object) -> Reconstruction:
    scene = dataclasses.replace(rec.scene, **changes)
    return Reconstruction(scene, rec.labels, rec.element_index, rec.points_input)


def _with_rotation(rec: Reconstruction, r: np.ndarray) -> Reconstruction:
    rows = tuple(tuple(float(v) for v in row) for row in r)
    frame = dataclasses.replace(rec.scene.frame, aligned_from_input=rows)
    return _replace_scene(rec, frame=frame)


def _walls(truth_walls: tuple, observed: float = 1.0) -> tuple[Wall, ...]:
    return tuple(Wall(f"wall_{i}", w.axis, w.offset, w.inward, w.start, w.end, observed)
                 for i, w in enumerate(truth_walls))


def test_groups_are_proper_rotations() -> None:
    assert len(Z_QUARTER_TURNS) == 4 and len(CUBE_ROTATIONS) == 24
    for g in CUBE_ROTATIONS:
        np.testing.assert_allclose(g @ g.T, np.eye(3))
        assert np.linalg.det(g) == pytest.approx(1.0)
    assert len({g.tobytes() for g in CUBE_ROTATIONS}) == 24


def test_frame_errors_respect_the_symmetries() -> None:
    r = Rotation.random(rng=np.random.default_rng(3)).as_matrix()
    for g in CUBE_ROTATIONS:
        fe = frame_errors(g @ r, r)
        assert fe.axes_deg == pytest.approx(0.0, abs=1e-9)
        in_z4 = any(np.array_equal(g, z) for z in Z_QUARTER_TURNS)
        assert (fe.frame_deg < 1e-9) == in_z4
        assert fe.up_correct == in_z4
    tilted = Rotation.from_rotvec([0.0, 0.0, np.radians(30.0)]).as_matrix() @ r
    fe = frame_errors(tilted, r)  # 30 deg about up: halfway is 45, so 30 stays 30
    assert fe.frame_deg == pytest.approx(30.0) and fe.up_deg == pytest.approx(0.0, abs=1e-9)
    fe = frame_errors(Rotation.from_rotvec([0.0, 0.0, np.radians(60.0)]).as_matrix() @ r, r)
    assert fe.frame_deg == pytest.approx(30.0)  # nearer the quarter turn


@pytest.mark.parametrize("which", ["cloud", "depth"])
def test_perfect_prediction_scores_perfectly(which: str, request: pytest.FixtureRequest) -> None:
    data, truth = request.getfixturevalue(f"{which}_case")
    m = evaluate(truth_as_reconstruction(truth, data), truth, which)
    for key in ("frame_deg", "axes_deg", "up_deg", "floor_cm", "ceiling_cm", "wall_cm"):
        assert m[key] == pytest.approx(0.0, abs=1e-6), key
    assert m["up_ok"] and m["wall_recall"] == 1.0 and m["spurious"] == 0
    assert m["f1_structure"] == 1.0 and m["f1_floor"] == 1.0 and m["f1_wall"] == 1.0
    if which == "cloud":
        assert m["fp_iou"] == pytest.approx(1.0)
        assert m["f1_ceiling"] == 1.0
        assert m["residual_cm"] < 0.6  # 5 mm noise: median |N(0, 5 mm)| = 3.4 mm
    else:
        assert math.isnan(m["fp_iou"])
        assert m["walls_true"] == len(truth.visible_walls)
    assert m["obj_iou"] == 1.0 and m["obj_recall50"] == 1.0 and m["obj_precision25"] == 1.0
    assert m["f1_object"] == 1.0
    for row in summarise([m], which):
        if row["metric"] != "residual_cm" and row["pass"] is not None:
            assert row["pass"], row


def test_small_rotations_are_measured(cloud_case: tuple[PointCloud, GroundTruth]) -> None:
    data, truth = cloud_case
    rec = truth_as_reconstruction(truth, data)
    r_gt = truth.aligned_from_input
    # 0.2 deg about aligned x tilts up by 0.2 deg; about up it leaves up alone
    for axis, up_expected in (("x", 0.2), ("z", 0.0)):
        tilt = Rotation.from_euler(axis, 0.2, degrees=True).as_matrix()
        m = evaluate(_with_rotation(rec, tilt @ r_gt), truth, "cloud")
        assert m["frame_deg"] == pytest.approx(0.2, abs=1e-6)
        assert m["axes_deg"] == pytest.approx(0.2, abs=1e-6)
        assert m["up_deg"] == pytest.approx(up_expected, abs=1e-6)
        assert m["wall_recall"] == 1.0


def test_quarter_turn_about_up_is_the_same_frame(
    cloud_case: tuple[PointCloud, GroundTruth],
) -> None:
    data, truth = cloud_case
    rec = truth_as_reconstruction(truth, data)
    for g in Z_QUARTER_TURNS[1:]:
        turned = np.asarray(truth.footprint) @ g[:2, :2].T
        footprint = tuple((float(x), float(y)) for x, y in turned)
        rotated = _replace_scene(
            _with_rotation(rec, g @ truth.aligned_from_input),
            footprint=footprint, walls=_walls(_walls_from_footprint(footprint)),
        )
        m = evaluate(rotated, truth, "cloud")
        assert m["frame_deg"] == pytest.approx(0.0, abs=1e-6)
        assert m["wall_recall"] == 1.0 and m["wall_cm"] == pytest.approx(0.0, abs=1e-6)
        assert m["spurious"] == 0
        assert m["fp_iou"] == pytest.approx(1.0)
        assert m["residual_cm"] == pytest.approx(evaluate(rec, truth, "cloud")["residual_cm"])


def test_upside_down_frame_is_a_wrong_up(cloud_case: tuple[PointCloud, GroundTruth]) -> None:
    data, truth = cloud_case
    flip = np.diag([1.0, -1.0, -1.0])
    m = evaluate(_with_rotation(truth_as_reconstruction(truth, data),
                                flip @ truth.aligned_from_input), truth, "cloud")
    assert m["frame_deg"] == pytest.approx(180.0) and m["up_deg"] == pytest.approx(180.0)
    assert m["axes_deg"] == pytest.approx(0.0, abs=1e-6)
    assert not m["up_ok"] and math.isnan(m["floor_cm"]) and m["wall_recall"] == 0.0
    assert statistic([m], "floor_cm", "median") == math.inf


def test_offsets_and_walls(cloud_case: tuple[PointCloud, GroundTruth]) -> None:
    data, truth = cloud_case
    rec = truth_as_reconstruction(truth, data)
    floor = dataclasses.replace(rec.scene.floor, height=truth.floor_height + 0.01)
    m = evaluate(_replace_scene(rec, floor=floor), truth, "cloud")
    assert m["floor_cm"] == pytest.approx(1.0)
    walls = list(rec.scene.walls)
    walls[0] = dataclasses.replace(walls[0], offset=walls[0].offset + 0.03)
    m = evaluate(_replace_scene(rec, walls=tuple(walls)), truth, "cloud")
    assert m["wall_recall"] == 1.0 and m["spurious"] == 0
    walls[0] = dataclasses.replace(walls[0], offset=walls[0].offset + 0.12)  # 15 cm off now
    m = evaluate(_replace_scene(rec, walls=tuple(walls)), truth, "cloud")
    assert m["walls_matched"] == len(truth.walls) - 1 and m["spurious"] == 1
    walls[0] = dataclasses.replace(walls[0], observed_fraction=0.0)  # inferred: not spurious
    m = evaluate(_replace_scene(rec, walls=tuple(walls)), truth, "cloud")
    assert m["spurious"] == 0


def test_wall_matching_rules() -> None:
    true = [PlainWall(0, 2.0, -1, 0.0, 3.0), PlainWall(1, 0.0, 1, 0.0, 2.0)]
    split = [PlainWall(0, 2.02, -1, 0.0, 1.4), PlainWall(0, 1.99, -1, 1.5, 3.0)]
    m = match_walls(split, true)
    assert m.recall == 0.5 and m.spurious == 0  # the second piece is not spurious
    assert m.offset_error_m == pytest.approx(0.01)
    coplanar = [PlainWall(1, 3.0, -1, 0.0, 1.0), PlainWall(1, 3.0, -1, 2.0, 3.0)]
    whole = [PlainWall(1, 3.05, -1, 0.0, 3.0)]  # one prediction across both pieces
    assert match_walls(whole, coplanar).recall == 1.0
    grazing = [PlainWall(1, 3.0, -1, 0.995, 1.9)]  # shares 5 mm of span: no match
    assert match_walls(grazing, coplanar).recall == 0.0
    assert match_walls(grazing, coplanar).spurious == 1
    far_span = [PlainWall(0, 2.0, -1, 5.0, 6.0)]
    assert match_walls(far_span, true).spurious == 1
    assert match_walls(far_span, true, candidates=[1]).recall == 0.0
    # a quarter turn maps x-walls to y-walls and flips spans where the axis flips
    g = Z_QUARTER_TURNS[1]  # p_est = g @ p_true: x_est = -y_true, y_est = x_true
    est = PlainWall(1, 2.0, -1, -1.0, 0.5)  # y_est = 2  <=>  x_true = 2
    mapped = wall_in_truth_frame(est, g)
    assert (mapped.axis, mapped.offset, mapped.inward) == (0, 2.0, -1)
    assert (mapped.start, mapped.end) == (-0.5, 1.0)  # x_est in [-1, 0.5] <=> y_true in [-0.5, 1]


def test_polygon_iou() -> None:
    a = [(0, 0), (1, 0), (1, 1), (0, 1)]
    b = [(0.5, 0), (1.5, 0), (1.5, 1), (0.5, 1)]
    assert polygon_iou(a, a) == pytest.approx(1.0)
    assert polygon_iou(a, b) == pytest.approx(1 / 3, abs=0.01)
    ell = [(0, 0), (2, 0), (2, 1), (1, 1), (1, 2), (0, 2)]
    square = [(0, 0), (2, 0), (2, 2), (0, 2)]
    assert polygon_iou(ell, square) == pytest.approx(0.75, abs=0.01)


def test_label_scores() -> None:
    truth = np.array([0, 1, 1, 2, 3, 3, 3, 3, 4, 5])
    assert label_scores(truth, truth)["f1_structure"] == 1.0
    pred = truth.copy()
    pred[4] = LABEL_CLUTTER  # one wall sample missed
    pred[8] = LABEL_WALL  # one object sample called wall
    scores = label_scores(pred, truth)
    assert scores["f1_structure"] == pytest.approx(2 * 6 / (2 * 6 + 2))
    assert scores["f1_wall"] == pytest.approx(2 * 3 / (2 * 3 + 2))
    assert scores["f1_floor"] == 1.0
    pred[0] = LABEL_WALL  # samples the truth marks invalid do not count
    assert label_scores(pred, truth) == scores


def test_summaries_count_failures(depth_case: tuple[DepthFrame, GroundTruth]) -> None:
    data, truth = depth_case
    good = evaluate(truth_as_reconstruction(truth, data), truth, "depth")
    bad = failed_metrics(truth, "depth", "ReconstructionFailed: no floor")
    assert statistic([good, good, bad], "frame_deg", "worst") == math.inf
    assert statistic([good, good, bad], "frame_deg", "median") == pytest.approx(0.0, abs=1e-9)
    assert statistic([good, bad], "up_ok", "all") == 0.0
    n = len(truth.visible_walls)
    assert statistic([good, bad], "wall_recall", "pooled") == pytest.approx(n / (2 * n))
    n_obj = len(object_candidates(truth, "depth")[0])
    assert n_obj > 0 and bad["obj_true"] == n_obj
    assert statistic([good, bad], "obj_iou", "pooled") == pytest.approx(0.5)
    assert statistic([good, bad], "obj_recall25", "pooled") == pytest.approx(0.5)
    assert statistic([good, bad], "obj_precision25", "pooled") == 1.0  # bad predicts nothing
    rows = summarise([good, bad], "depth")
    assert {r["metric"] for r in rows} == {t.metric for t in (*TARGETS, *REPORTED)
                                           if "depth" in t.kinds}
    assert not all(r["pass"] for r in rows)
    assert all(r["pass"] is None for r in rows if r["metric"] in {t.metric for t in REPORTED})


# --------------------------------------------------------------------------- objects


def _with_objects(rec: Reconstruction, cuboids: list[Cuboid]) -> Reconstruction:
    return _replace_scene(rec, objects=tuple(cuboids))


def _counted(truth: GroundTruth, kind: str) -> list[int]:
    return object_candidates(truth, kind)[0]


def test_box_iou_matrix() -> None:
    lo = np.array([[0.0, 0, 0], [0.5, 0, 0], [5.0, 5, 5]])
    hi = lo + 1.0
    iou = box_iou_matrix(lo, hi, lo[:1], hi[:1])
    np.testing.assert_allclose(iou[:, 0], [1.0, 1 / 3, 0.0])
    assert box_iou_matrix(np.zeros((0, 3)), np.zeros((0, 3)), lo, hi).shape == (0, 3)


def test_object_candidates(cloud_case: tuple[PointCloud, GroundTruth],
                           depth_case: tuple[DepthFrame, GroundTruth]) -> None:
    _, truth = cloud_case
    boxes, round_ = object_candidates(truth, "cloud")
    assert [truth.objects[k].kind for k in round_] == ["round"] * len(round_)
    assert len(boxes) + len(round_) == len(truth.objects) and boxes
    _, truth = depth_case
    boxes, round_ = object_candidates(truth, "depth")
    first = 2 + len(truth.walls)
    for k, o in enumerate(truth.objects):
        n = int(np.count_nonzero(truth.element_index == first + k))
        assert (k in boxes) == (n >= OBJECT_MIN_SAMPLES and o.kind != "round")
        if n:  # the numbering of core.synthetic: object k's samples carry its label
            expected = LABEL_CLUTTER if o.kind == "round" else LABEL_OBJECT
            assert np.all(truth.labels[truth.element_index == first + k] == expected)
    assert boxes  # the fixture's frame sees some furniture


@pytest.mark.parametrize("which", ["cloud", "depth"])
def test_objects_of_the_truth_score_perfectly(which: str,
                                              request: pytest.FixtureRequest) -> None:
    data, truth = request.getfixturevalue(f"{which}_case")
    rec = truth_as_reconstruction(truth, data)
    m = object_metrics(rec, truth, which, np.eye(3))
    n = len(_counted(truth, which))
    assert m["obj_true"] == n and m["obj_pred"] == len(truth.objects)
    assert m["obj_iou"] == pytest.approx(1.0) and m["obj_iou_sum"] == pytest.approx(n)
    assert m["obj_recall25"] == 1.0 and m["obj_recall50"] == 1.0
    assert m["obj_precision25"] == 1.0 and m["f1_object"] == 1.0
    assert m["round_matched"] == m["round_true"]
    if m["round_true"]:
        assert m["round_iou"] == pytest.approx(1.0)
    # nothing predicted: every counted object missed, precision undefined
    m = object_metrics(_with_objects(rec, []), truth, which, np.eye(3))
    assert m["obj_iou"] == 0.0 and m["obj_recall25"] == 0.0 and math.isnan(m["obj_precision25"])
    # frames not comparable: the same
    m = object_metrics(rec, truth, which, None)
    assert m["obj_iou"] == 0.0 and m["obj_precision25"] == 0.0


def test_half_shifted_boxes(cloud_case: tuple[PointCloud, GroundTruth]) -> None:
    data, truth = cloud_case
    rec = truth_as_reconstruction(truth, data)
    counted = _counted(truth, "cloud")
    moved = counted[::2]  # every other counted box moves by half its size along x
    cuboids = list(rec.scene.objects)
    for k in moved:
        shift = np.array([cuboids[k].size[0] / 2, 0.0, 0.0])
        center = tuple(float(v) for v in np.asarray(cuboids[k].center) + shift)
        cuboids[k] = dataclasses.replace(cuboids[k], center=center)
    m = object_metrics(_with_objects(rec, cuboids), truth, "cloud", np.eye(3))
    # overlap 1/2 of each volume: IoU = (1/2) / (1 + 1 - 1/2) = 1/3 exactly
    iou = np.ones(len(counted))
    iou[[counted.index(k) for k in moved]] = 1 / 3
    assert m["obj_iou"] == pytest.approx(float(iou.mean()), abs=1e-12)
    assert m["obj_hit25"] == len(counted)
    assert m["obj_hit50"] == len(counted) - len(moved)
    assert m["obj_precision25"] == 1.0


def test_spurious_and_missing_boxes(depth_case: tuple[DepthFrame, GroundTruth]) -> None:
    data, truth = depth_case
    rec = truth_as_reconstruction(truth, data)
    cuboids = list(rec.scene.objects)
    n_pred = len(cuboids)
    far = Cuboid(id="object_far", center=(50.0, 50.0, 50.0), size=(1.0, 1.0, 1.0))
    m = object_metrics(_with_objects(rec, [*cuboids, far]), truth, "depth", np.eye(3))
    assert m["obj_precision25"] == pytest.approx(n_pred / (n_pred + 1))
    assert m["obj_iou"] == pytest.approx(1.0) and m["obj_recall25"] == 1.0
    counted = _counted(truth, "depth")
    gone = counted[0]
    m = object_metrics(_with_objects(rec, cuboids[:gone] + cuboids[gone + 1:]), truth,
                       "depth", np.eye(3))
    n = len(counted)
    assert m["obj_recall25"] == pytest.approx((n - 1) / n)
    assert m["obj_recall50"] == pytest.approx((n - 1) / n)
    assert m["obj_iou"] == pytest.approx((n - 1) / n)
    assert m["obj_precision25"] == 1.0


def test_objects_survive_a_quarter_turn(cloud_case: tuple[PointCloud, GroundTruth]) -> None:
    data, truth = cloud_case
    rec = truth_as_reconstruction(truth, data)
    for g in Z_QUARTER_TURNS[1:]:
        # the estimate's frame turned by g: p_est = g @ p_true, sizes permuted
        cuboids = [dataclasses.replace(c, center=tuple(g @ np.asarray(c.center)),
                                       size=tuple(np.abs(g) @ np.asarray(c.size)))
                   for c in rec.scene.objects]
        turned = _with_objects(_with_rotation(rec, g @ truth.aligned_from_input), cuboids)
        m = evaluate(turned, truth, "cloud")
        assert m["obj_iou"] == pytest.approx(1.0) and m["obj_recall50"] == 1.0
        assert m["obj_precision25"] == 1.0
        # without mapping the frame back, the boxes do not line up
        assert object_metrics(turned, truth, "cloud", np.eye(3))["obj_iou"] < 0.5


def test_labels_give_the_object_f1(depth_case: tuple[DepthFrame, GroundTruth]) -> None:
    data, truth = depth_case
    rec = truth_as_reconstruction(truth, data)
    labels = np.array(truth.labels)
    on_object = np.flatnonzero(labels.ravel() == LABEL_OBJECT)
    labels.ravel()[on_object[: len(on_object) // 2]] = LABEL_CLUTTER  # half missed
    half = Reconstruction(rec.scene, labels, rec.element_index, rec.points_input)
    tp = len(on_object) - len(on_object) // 2
    expected = 2 * tp / (2 * tp + len(on_object) // 2)
    assert object_metrics(half, truth, "depth", np.eye(3))["f1_object"] == pytest.approx(expected)


def test_open3d_baseline_runs(cloud_case: tuple[PointCloud, GroundTruth],
                              depth_case: tuple[DepthFrame, GroundTruth]) -> None:
    pytest.importorskip("open3d")
    from bench.o3d_baseline import reconstruct_o3d

    for kind, (data, truth) in (("cloud", cloud_case), ("depth", depth_case)):
        rec = reconstruct_o3d(data, seed=0)
        assert rec.labels.shape == truth.labels.shape
        assert np.all(rec.labels[truth.labels == 0] == 0) if kind == "depth" else True
        m = evaluate(rec, truth, kind)
        assert m["axes_deg"] < 2.0  # RANSAC planes give the axes, if not always up
        again = reconstruct_o3d(data, seed=0)
        np.testing.assert_array_equal(again.labels, rec.labels)
        assert again.scene.objects == rec.scene.objects
        ids = [o.id for o in rec.scene.objects]
        assert ids == [f"object_{k}" for k in range(len(ids))]
        first = 1 + (rec.scene.ceiling is not None) + len(rec.scene.walls)
        on_objects = rec.element_index >= first
        assert np.all(rec.labels[on_objects] == LABEL_OBJECT)
        assert np.all(rec.element_index[rec.labels == LABEL_OBJECT] >= first)
        assert np.isfinite(m["obj_iou"]) and m["obj_pred"] == len(ids)


def _grid_box(lo: tuple[float, float, float], hi: tuple[float, float, float],
              n: int = 6) -> np.ndarray:
    axes = [np.linspace(a, b, n) for a, b in zip(lo, hi, strict=True)]
    return np.stack(np.meshgrid(*axes, indexing="ij"), axis=-1).reshape(-1, 3)


def test_detection_scores_name_each_failure() -> None:
    # Five true objects: a table found well, two chairs one box swallows,
    # a sofa cut in two, a bookcase nobody boxed. Plus a box on nothing.
    table = _grid_box((0, 0, 0), (1.2, 0.8, 0.75))
    chair_a = _grid_box((3, 0, 0), (3.5, 0.5, 0.9))
    chair_b = _grid_box((3.6, 0, 0), (4.1, 0.5, 0.9))
    sofa = _grid_box((0, 3, 0), (2, 3.9, 0.8))
    bookcase = _grid_box((5, 5, 0), (5.4, 6, 2))
    boxes = np.array([
        [[0, 0, 0], [1.2, 0.8, 0.75]],        # the table
        [[3, 0, 0], [4.1, 0.5, 0.9]],         # both chairs
        [[0, 3, 0], [0.95, 3.9, 0.8]],        # left half of the sofa
        [[1.05, 3, 0], [2, 3.9, 0.8]],        # right half
        [[8, 8, 0], [8.5, 8.5, 0.5]],         # nothing there
    ])
    objects = [table, chair_a, chair_b, sofa, bookcase]
    lo = [o.min(axis=0) for o in objects]
    hi = [o.max(axis=0) for o in objects]
    out = detection_scores(boxes[:, 0], boxes[:, 1], lo, hi,
                           held_by_samples(boxes[:, 0], boxes[:, 1], objects))
    # The boxes are the objects' bounds, so their volumes say the same.
    by_volume = detection_scores(boxes[:, 0], boxes[:, 1], lo, hi,
                                 held_by_volume(boxes[:, 0], boxes[:, 1], lo, hi))
    assert by_volume["true_modes"] == out["true_modes"]
    assert by_volume["pred_modes"] == out["pred_modes"]
    assert out["n_true"] == 5 and out["n_pred"] == 5
    # The merged box and a sofa half still reach IoU 0.25 with one object each
    # (the Hungarian assignment gives each true object at most one box): the
    # other chair is merged, the other sofa half a fragment.
    assert out["true_modes"] == {"matched": 3, "merged": 1, "split": 0, "poor_fit": 0,
                                 "missed": 1}
    assert out["pred_modes"] == {"matched": 3, "merged": 0, "fragment": 1, "false": 1}
    assert out["recall25"] == pytest.approx(3 / 5)
    assert out["precision25"] == pytest.approx(3 / 5)
    assert out["f1_25"] == pytest.approx(3 / 5)
    assert out["mean_best_iou"] < 0.8


def test_detection_scores_of_a_perfect_answer() -> None:
    objects = [_grid_box((0, 0, 0), (1, 1, 1)), _grid_box((2, 0, 0), (2.5, 1, 0.5))]
    lo = np.array([o.min(axis=0) for o in objects])
    hi = np.array([o.max(axis=0) for o in objects])
    out = detection_scores(lo, hi, lo, hi, held_by_samples(lo, hi, objects))
    assert out["f1_25"] == out["f1_50"] == out["mean_best_iou"] == pytest.approx(1.0)
    assert out["true_modes"] == {"matched": 2, "merged": 0, "split": 0, "poor_fit": 0,
                                 "missed": 0}
    none = np.zeros((0, 3))
    empty = detection_scores(none, none, lo, hi, held_by_samples(none, none, objects))
    assert empty["true_modes"]["missed"] == 2 and empty["f1_25"] == 0.0


def test_a_small_box_on_a_big_object_is_a_fragment_not_false() -> None:
    # A 0.3 m box on a 2 m sofa holds 2 % of it, but lies wholly inside it.
    sofa = _grid_box((0, 0, 0), (2, 0.9, 0.8), n=12)
    lo, hi = [sofa.min(axis=0)], [sofa.max(axis=0)]
    boxes = np.array([[[0.1, 0.1, 0.1], [0.4, 0.4, 0.4]]])
    out = detection_scores(boxes[:, 0], boxes[:, 1], lo, hi,
                           held_by_samples(boxes[:, 0], boxes[:, 1], [sofa]))
    assert out["pred_modes"] == {"matched": 0, "merged": 0, "fragment": 1, "false": 0}
    assert out["true_modes"]["poor_fit"] == 1


def test_reliability_bins_cuboids_by_confidence() -> None:
    confidence = [0.1, 0.15, 0.5, 0.55, 0.9, 0.95, 1.0, 0.3]
    iou = [0.0, 0.3, 0.6, 0.1, 0.8, 0.7, 0.26, 0.0]
    rows = reliability(confidence, iou)
    by_bin = {(r["lo"], r["hi"]): r for r in rows[:-1]}
    assert by_bin[(0.0, 0.2)]["n"] == 2 and by_bin[(0.0, 0.2)]["true_rate"] == 0.5
    assert by_bin[(0.4, 0.6)]["true_rate"] == 0.5
    assert by_bin[(0.8, 1.0)]["n"] == 3 and by_bin[(0.8, 1.0)]["true_rate"] == 1.0  # 1.0 is in
    assert math.isnan(by_bin[(0.6, 0.8)]["mean_confidence"])
    every = rows[-1]
    assert every["n"] == 8 and every["true_rate"] == pytest.approx(5 / 8)
    # |0.5 - 0.125| * 2 + |0 - 0.3| + |0.5 - 0.525| * 2 + |1 - 0.95| * 3, over 8
    assert every["ece"] == pytest.approx((0.75 + 0.3 + 0.05 + 0.15) / 8)
    assert "expected calibration error 0.156" in reliability_table("t", rows)


def test_detection_scores_give_each_cuboids_assigned_iou() -> None:
    objects = [_grid_box((0, 0, 0), (1, 1, 1))]
    lo = np.array([o.min(axis=0) for o in objects])
    hi = np.array([o.max(axis=0) for o in objects])
    boxes_lo = np.array([lo[0], [5.0, 5.0, 0.0]])
    boxes_hi = np.array([hi[0], [6.0, 6.0, 1.0]])
    out = detection_scores(boxes_lo, boxes_hi, lo, hi,
                           held_by_samples(boxes_lo, boxes_hi, objects))
    assert out["pred_iou"] == pytest.approx([1.0, 0.0])


def test_face_offsets_measure_faces_against_their_samples(
        cloud_case: tuple[PointCloud, GroundTruth]) -> None:
    data, truth = cloud_case
    rec = truth_as_reconstruction(truth, data)
    boxes = [dataclasses.replace(c, faces_observed=("x-", "x+", "z+"), observed_faces=3,
                                 faces_inferred=("y-", "y+", "z-"))
             for c in rec.scene.objects
             if c.label == "object"]
    offsets = face_offsets(_with_objects(rec, boxes))
    assert len(offsets) >= 3 * len(boxes) - 3  # an unseen box has no samples
    assert np.median(offsets) < 0.01
    # Moved 5 cm along x, the x faces are 5 cm off; the top is not.
    moved = [dataclasses.replace(c, center=(c.center[0] + 0.05, *c.center[1:])) for c in boxes]
    off = face_offsets(_with_objects(rec, moved)).reshape(-1, 3)
    np.testing.assert_allclose(np.median(off, axis=0), [0.05, 0.05, 0.0], atol=0.01)
