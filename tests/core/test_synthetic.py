"""The synthetic scene generator: geometry, self-consistent truth, determinism, ray-casting."""

from __future__ import annotations

import numpy as np
import pytest

from core.camera import backproject
from core.inputs import DepthFrame, PointCloud
from core.scene import (
    LABEL_CEILING,
    LABEL_CLUTTER,
    LABEL_FLOOR,
    LABEL_OBJECT,
    LABEL_OUTLIER,
    LABEL_UNUSED,
    LABEL_WALL,
)
from core.synthetic import (
    KINECT_INTRINSICS,
    QUICK_INTRINSICS,
    Box,
    CameraPose,
    GroundTruth,
    Room,
    _inside_polygon,
    axial_noise_sigma,
    benchmark_cases,
    make_room,
    render_depth,
    sample_cloud,
)

KINDS = ("rectangular", "l_shaped", "alcove")
NOISE_M = 0.004


def _signed_area(poly: np.ndarray) -> float:
    x, y = poly[:, 0], poly[:, 1]
    return 0.5 * float(np.sum(x * np.roll(y, -1) - np.roll(x, -1) * y))


def _check_rotation(truth: GroundTruth) -> None:
    r = truth.aligned_from_input
    np.testing.assert_allclose(r @ r.T, np.eye(3), atol=1e-12)
    assert np.linalg.det(r) == pytest.approx(1.0, abs=1e-12)


@pytest.fixture(scope="module", params=KINDS)
def cloud_case(request: pytest.FixtureRequest) -> tuple[Room, PointCloud, GroundTruth]:
    room = make_room(request.param, 7, windows=2)
    cloud, truth = sample_cloud(room, 7, n_points=40_000, noise=NOISE_M)
    return room, cloud, truth


@pytest.fixture(scope="module", params=KINDS)
def depth_case(request: pytest.FixtureRequest) -> tuple[Room, DepthFrame, GroundTruth]:
    room = make_room(request.param, 11)
    frame, truth = render_depth(room, 11, intrinsics=QUICK_INTRINSICS)
    return room, frame, truth


@pytest.mark.parametrize("kind", KINDS)
def test_rooms_are_rectilinear_ccw_and_furnished(kind: str) -> None:
    corners = {"rectangular": 4, "l_shaped": 6, "alcove": 8}[kind]
    for seed in range(4):
        room = make_room(kind, seed)
        poly = np.asarray(room.footprint)
        assert len(poly) == corners == len(room.walls)
        assert _signed_area(poly) > 0
        assert 2.4 <= room.height <= 3.2
        for w in room.walls:
            assert w.axis in ("x", "y") and w.inward in (1, -1) and w.end > w.start
        assert any(b.kind == "box" for b in room.boxes)
        for b in room.boxes:
            assert 0.0 <= b.lo[2] and b.hi[2] < room.height
        assert room.cylinders and room.blobs
        for o in room.openings:
            wall = room.walls[o.wall]
            assert wall.start < o.start < o.end < wall.end
            assert 0.0 <= o.bottom < o.top < room.height


def test_items_rest_on_tables() -> None:
    rooms = [make_room(k, s, n_free=2) for k in KINDS for s in range(4)]
    items = [(room, b) for room in rooms for b in room.boxes if b.kind == "item"]
    assert items
    for room, item in items:
        below = [
            b for b in room.boxes
            if b.kind == "box" and b.hi[2] == item.lo[2]
            and b.lo[0] <= item.lo[0] and item.hi[0] <= b.hi[0]
            and b.lo[1] <= item.lo[1] and item.hi[1] <= b.hi[1]
        ]
        assert below, "an item must stand on a table top"


def test_unknown_kind_lists_the_choices() -> None:
    with pytest.raises(Exception, match="rectangular, l_shaped, alcove"):
        make_room("round")


def test_cloud_truth_is_self_consistent(cloud_case: tuple[Room, PointCloud, GroundTruth]) -> None:
    room, cloud, truth = cloud_case
    _check_rotation(truth)
    assert truth.labels.shape == (cloud.n_samples,) == truth.element_index.shape
    assert cloud.n_samples == 40_000
    p = cloud.points_input @ truth.aligned_from_input.T
    tol = 5 * NOISE_M
    floor = truth.labels == LABEL_FLOOR
    ceiling = truth.labels == LABEL_CEILING
    assert floor.sum() > 1000 and ceiling.sum() > 1000
    assert np.abs(p[floor, 2] - truth.floor_height).max() < tol
    assert np.abs(p[ceiling, 2] - truth.ceiling_height).max() < tol
    assert truth.ceiling_height - truth.floor_height == pytest.approx(room.height)
    for i, w in enumerate(truth.walls):
        on = truth.element_index == 2 + i
        assert np.all(truth.labels[on] == LABEL_WALL)
        assert on.sum() > 50, f"wall {i} has no samples"
        assert np.abs(p[on, w.axis_index] - w.offset).max() < tol
        along = p[on, 1 - w.axis_index]
        assert along.min() > w.start - tol and along.max() < w.end + tol
    # every object sample lies in its object's box
    n_walls = len(truth.walls)
    for j, obj in enumerate(truth.objects):
        on = truth.element_index == 2 + n_walls + j
        expected = LABEL_CLUTTER if obj.kind == "round" else LABEL_OBJECT
        assert np.all(truth.labels[on] == expected)
        offset = np.abs(p[on] - np.asarray(obj.center)) - np.asarray(obj.size) / 2
        assert offset.max(initial=-1.0) < tol
    # outliers lie outside the footprint, up to 3 m beyond a wall
    out = truth.labels == LABEL_OUTLIER
    assert out.sum() > 0
    assert set(np.unique(truth.element_index[out])) == {-1}
    fp = np.asarray(truth.footprint)
    assert not _inside_polygon(p[out, 0], p[out, 1], fp).any()
    assert _inside_polygon(p[floor, 0], p[floor, 1], fp).mean() > 0.99


def test_cloud_density_is_uneven_and_switchable() -> None:
    room = make_room("rectangular", 3, windows=0)
    for uneven, expect_ratio in ((True, 8.0), (False, 2.0)):
        cloud, truth = sample_cloud(room, 3, n_points=60_000, noise=0.0, uneven=uneven,
                                    outliers=False, pose=False)
        floor = cloud.points_input[truth.labels == LABEL_FLOOR]
        cells = np.floor(floor[:, :2] / 0.25).astype(int)
        _, counts = np.unique(cells, axis=0, return_counts=True)
        ratio = np.percentile(counts, 99.5) / np.median(counts)
        assert (ratio > expect_ratio) if uneven else (ratio < expect_ratio)
        assert not (truth.labels == LABEL_OUTLIER).any()
    np.testing.assert_array_equal(truth.aligned_from_input, np.eye(3))


def test_depth_round_trip_floor_and_walls(
    depth_case: tuple[Room, DepthFrame, GroundTruth],
) -> None:
    _, frame, truth = depth_case
    _check_rotation(truth)
    assert truth.labels.shape == frame.shape == truth.element_index.shape
    valid = np.isfinite(frame.depth_m)
    assert np.all((truth.labels == LABEL_UNUSED) == ~valid)
    depth = frame.depth_m[valid]
    assert depth.min() >= 0.5 and depth.max() <= 4.5
    np.testing.assert_allclose(depth * 1000, np.round(depth * 1000), atol=1e-6)  # whole mm
    points_cam = backproject(frame.depth_m, frame.intrinsics)
    aligned = points_cam @ truth.aligned_from_input.T
    floor = truth.labels == LABEL_FLOOR
    assert floor.sum() > 500
    # an axial error dz moves a point along its ray: |d height| <= dz * |ray| (ray has unit z)
    ray_len = np.linalg.norm(points_cam / points_cam[..., 2:3], axis=-1)
    bound = 5 * axial_noise_sigma(frame.depth_m) * ray_len + 1e-3
    assert np.all(np.abs(aligned[floor, 2] - truth.floor_height) < bound[floor])
    assert truth.visible_walls
    for i in truth.visible_walls:
        w = truth.walls[i]
        on = truth.element_index == 2 + i
        assert np.all(np.abs(aligned[on, w.axis_index] - w.offset) < bound[on])
    # the camera stands inside, above the floor at 0.8-1.6 m
    assert 0.8 <= -truth.floor_height <= 1.6


def test_cloud_and_depth_are_deterministic() -> None:
    room_a, room_b = make_room("alcove", 5), make_room("alcove", 5)
    assert room_a == room_b
    assert make_room("alcove", 6) != room_a
    c1, t1 = sample_cloud(room_a, 5, n_points=20_000)
    c2, t2 = sample_cloud(room_b, np.random.default_rng(5), n_points=20_000)
    assert c1.points_input.tobytes() == c2.points_input.tobytes()
    assert t1.labels.tobytes() == t2.labels.tobytes()
    assert t1.aligned_from_input.tobytes() == t2.aligned_from_input.tobytes()
    c3, _ = sample_cloud(room_a, 6, n_points=20_000)
    assert c3.points_input.tobytes() != c1.points_input.tobytes()
    d1, u1 = render_depth(room_a, 5, intrinsics=QUICK_INTRINSICS)
    d2, u2 = render_depth(room_b, 5, intrinsics=QUICK_INTRINSICS)
    assert np.nan_to_num(d1.depth_m).tobytes() == np.nan_to_num(d2.depth_m).tobytes()
    assert u1.labels.tobytes() == u2.labels.tobytes()
    assert u1.visible_walls == u2.visible_walls


def _empty_room() -> Room:
    return Room("rectangular", ((0.0, 0.0), (4.0, 0.0), (4.0, 3.0), (0.0, 3.0)), 2.5)


def test_raycast_matches_the_analytic_depths() -> None:
    camera = CameraPose((1.0, 1.5, 1.2), yaw_deg=0.0, pitch_deg=0.0, roll_deg=0.0)
    frame, truth = render_depth(_empty_room(), 0, camera=camera, noise=False)
    k = KINECT_INTRINSICS
    depth = frame.depth_m
    # facing the wall x = 4 squarely: every pixel on it reads 3 m, the centre ones too
    assert depth[239, 319] == pytest.approx(3.0, abs=1e-9)
    assert depth[240, 320] == pytest.approx(3.0, abs=1e-9)
    assert truth.labels[239, 319] == LABEL_WALL
    # the top row looks up at the ceiling, 1.3 m above the camera
    expected = 1.3 * k.fy / k.cy
    assert depth[0, 319] == pytest.approx(expected, rel=1e-9)
    assert truth.labels[0, 319] == LABEL_CEILING
    np.testing.assert_allclose(truth.aligned_from_input @ [0.0, 0.0, 1.0], [1.0, 0.0, 0.0],
                               atol=1e-12)
    assert truth.floor_height == pytest.approx(-1.2)
    assert truth.walls[1].offset == pytest.approx(3.0)  # x = 4 seen from x = 1
    assert 1 in truth.visible_walls


def test_raycast_sees_a_box_in_front_of_the_wall() -> None:
    room = Room(
        "rectangular", ((0.0, 0.0), (4.0, 0.0), (4.0, 3.0), (0.0, 3.0)), 2.5,
        boxes=(Box((2.5, 1.0, 0.0), (3.0, 2.0, 1.5)),),
    )
    camera = CameraPose((1.0, 1.5, 1.2), yaw_deg=0.0, pitch_deg=-10.0, roll_deg=0.0)
    frame, truth = render_depth(room, 0, camera=camera, noise=False)
    # the centre ray descends 10 deg: it meets the box face x = 2.5 at 1.5 m along x
    centre_depth = 1.5 / np.cos(np.radians(10.0))
    k = KINECT_INTRINSICS
    ray = np.array([(320 - k.cx) / k.fx, (240 - k.cy) / k.fy, 1.0])
    world = camera.world_from_cam() @ ray
    assert frame.depth_m[240, 320] == pytest.approx(1.5 / world[0], rel=1e-9)
    assert frame.depth_m[240, 320] == pytest.approx(centre_depth, rel=2e-3)
    assert truth.labels[240, 320] == LABEL_OBJECT


def test_benchmark_cases_quick() -> None:
    cases = benchmark_cases(seed=0, quick=True)
    assert [c.kind for c in cases] == ["cloud"] * 3 + ["depth"] * 3
    assert len({c.name for c in cases}) == 6
    assert {c.room.kind for c in cases if c.kind == "cloud"} == set(KINDS)
    for case in cases:
        assert case.truth.labels.size == case.data.n_samples
        if case.kind == "depth":
            assert isinstance(case.data, DepthFrame)
            assert case.truth.labels.shape == case.data.shape


def test_generator_needs_no_benchmark_dependencies() -> None:
    import subprocess
    import sys

    probe = "import core.synthetic, sys; print(' '.join(m.split('.')[0] for m in sys.modules))"
    loaded = set(subprocess.check_output([sys.executable, "-c", probe], text=True).split())
    assert not loaded & {"open3d", "bench", "matplotlib", "service", "exporters"}
