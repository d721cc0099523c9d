"""The synthetic scene generator: geometry, self-consistent truth, determinism, ray-casting."""

from __future__ import annotations

import numpy as np
import pytest

from manhattan_mesh.core.camera import backproject
from manhattan_mesh.core.inputs import DepthFrame, PointCloud
from manhattan_mesh.core.scene import (
    LABEL_CEILING,
    LABEL_CLUTTER,
    LABEL_FLOOR,
    LABEL_OBJECT,
    LABEL_OUTLIER,
    LABEL_UNUSED,
    LABEL_WALL,
)
from manhattan_mesh.core.synthetic import (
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

    probe = ("import manhattan_mesh.core.synthetic, sys; print(' '.join(m.split('.')[0] for m "
             "in sys.modules), ' '.join(m for m in sys.modules if m.startswith('manhattan_mesh')))")
    loaded = set(subprocess.check_output([sys.executable, "-c", probe], text=True).split())
    assert not loaded & {"open3d", "bench", "matplotlib", "manhattan_mesh.service",
                         "manhattan_mesh.exporters"}


# --------------------------------------------------------------------------- the family

import hashlib  # noqa: E402

from manhattan_mesh.core.synthetic import (  # noqa: E402
    CAMERA_FAMILIES,
    FURNITURE_LEVELS,
    MULTI_ROOM_KINDS,
    ROOM_KINDS,
    Case,
    family_attributes,
    family_case,
    organised_cloud,
)

#: Recorded with the generator as it was before the family was added (seed 7,
#: ``make_room(kind, 7, windows=2, doors=1)``, a 20k-point cloud, a
#: half-resolution frame): the original kinds must keep their bytes.
PINNED = {
    "alcove": {"box0_hi": (-1.7739887005749464, -1.540951069161614, 0.7871272383040996),
               "cloud_ints": "75bd86e601cc478f",
               "cloud_p0": (0.5846218444270317, -3.676778227972779, 0.46652515393498684),
               "cloud_sum": -122233.5687264083, "depth_ints": "75b0997cac3cf882",
               "depth_sum": 119298.6, "footprint0": (1.9608703768398261, -2.045186363141468),
               "n_boxes": 9, "visible": (3, 4, 5)},
    "l_shaped": {"box0_hi": (-0.6164412001284401, -3.4559439348362426, 0.905430446590331),
                 "cloud_ints": "f4865b865df699fa",
                 "cloud_p0": (-5.847299555245786, -4.284411415974463, -1.9422290552515866),
                 "cloud_sum": -221016.19368822174, "depth_ints": "ae305f04038237ee",
                 "depth_sum": 170239.535, "footprint0": (-2.190536309114477, -3.866125952032341),
                 "n_boxes": 5, "visible": (0,)},
    "rectangular": {"box0_hi": (-2.6047348102296803, 0.527869708483893, 0.4514117646599514),
                    "cloud_ints": "7f9c7eaac57d1d6e",
                    "cloud_p0": (-4.64476772834735, -2.62003315603764, 0.41780677019872614),
                    "cloud_sum": -110801.81228683292, "depth_ints": "c39a7b1c1243557f",
                    "depth_sum": 124423.59899999999,
                    "footprint0": (2.044331446539351, 2.211571201131378), "n_boxes": 11,
                    "visible": (0, 1)},
}


def _int_hash(*arrays: np.ndarray) -> str:
    m = hashlib.sha256()
    for a in arrays:
        m.update(np.ascontiguousarray(a).tobytes())
    return m.hexdigest()[:16]


@pytest.mark.parametrize("kind", KINDS)
def test_original_kinds_keep_their_bytes(kind: str) -> None:
    pin = PINNED[kind]
    room = make_room(kind, 7, windows=2, doors=1)
    assert room.footprint[0] == pin["footprint0"] and len(room.boxes) == pin["n_boxes"]
    assert room.boxes[0].hi == pin["box0_hi"]
    assert not room.partitions and not room.oblique_walls and not room.rooms
    cloud, truth = sample_cloud(room, 7, n_points=20_000)
    assert _int_hash(truth.labels, truth.element_index) == pin["cloud_ints"]
    assert float(cloud.points_input.sum()) == pytest.approx(pin["cloud_sum"], rel=1e-12)
    np.testing.assert_allclose(cloud.points_input[0], pin["cloud_p0"], rtol=0, atol=1e-12)
    frame, u = render_depth(room, 7, intrinsics=QUICK_INTRINSICS)
    assert _int_hash(u.labels, u.element_index) == pin["depth_ints"]
    assert float(np.nansum(frame.depth_m)) == pytest.approx(pin["depth_sum"], rel=1e-12)
    assert u.visible_walls == pin["visible"]
    # the new truth fields say "nothing unusual" for them
    assert truth.rooms == (truth.footprint,) and truth.oblique_walls == ()
    assert truth.ceiling_observed_fraction == 1.0 and truth.floor_visible
    assert truth.visible_walls == tuple(range(len(truth.walls)))


def _area(poly: tuple[tuple[float, float], ...] | np.ndarray) -> float:
    return _signed_area(np.asarray(poly, dtype=np.float64))


@pytest.mark.parametrize("kind", ROOM_KINDS)
def test_every_kind_builds_with_consistent_rooms(kind: str) -> None:
    for seed in range(3):
        room = make_room(kind, seed, chamfer=seed == 1, inset=(None, "recess", "pillar")[seed],
                         furniture=FURNITURE_LEVELS[(seed + len(kind)) % len(FURNITURE_LEVELS)])
        assert _area(room.footprint) > 0
        assert (kind in MULTI_ROOM_KINDS) == bool(room.partitions)
        rooms = room.rooms or (room.footprint,)
        strips = sum((p.hi - p.lo) * (p.end - p.start) for p in room.partitions)
        total = sum(_area(r) for r in rooms)
        assert total == pytest.approx(_area(room.footprint) - strips, rel=0.01)
        # every partition face is a truth wall whose inward points away from its slab
        n_outer = room.n_outer_walls
        for k, part in enumerate(room.partitions):
            lo_face, hi_face = room.walls[n_outer + 2 * k], room.walls[n_outer + 2 * k + 1]
            assert (lo_face.offset, lo_face.inward) == (part.lo, -1)
            assert (hi_face.offset, hi_face.inward) == (part.hi, 1)
            assert 0.08 <= part.hi - part.lo <= 0.2
            # every room can be reached: a gap in each partition, or (corridor_rooms) a door
            # from each room onto the corridor in the first partition
            assert part.openings or (kind == "corridor_rooms" and k > 0)
            if kind == "corridor_rooms" and k == 0:
                assert len(part.openings) == len(rooms) - 1
            for o in part.openings:
                assert part.start < o.start < o.end < part.end
                assert o.top == room.height if o.kind == "passage" else o.top <= 2.1
        if seed == 1:
            assert len(room.oblique_walls) == 1
            ow = room.oblique_walls[0]
            d = np.subtract(ow.p1, ow.p0)
            assert abs(abs(d[0]) - abs(d[1])) < 1e-9 and 0.5 <= abs(d[0]) <= 1.5
            assert np.dot(ow.normal, d) == pytest.approx(0.0, abs=1e-12)
        for b in room.boxes:
            assert b.hi[2] < room.height


def test_corridor_and_hall_sizes() -> None:
    for seed in range(5):
        x, y = np.ptp(np.asarray(make_room("corridor", seed).footprint), axis=0)
        assert 1.2 <= min(x, y) <= 2.0 and 5.0 <= max(x, y) <= 12.0
        x, y = np.ptp(np.asarray(make_room("hall", seed).footprint), axis=0)
        assert 13 <= max(x, y) <= 17 and 8 <= min(x, y) <= 12
    x, y = np.ptp(np.asarray(make_room("hall", 0, width=20.0, depth=12.0).footprint), axis=0)
    assert sorted((x, y)) == pytest.approx([12.0, 20.0])


def test_heights_2_1_and_4_5_fit_doors_and_furniture() -> None:
    for h in (2.1, 4.5):
        for level in FURNITURE_LEVELS:
            room = make_room("two_rooms", 3, height=h, doors=1, furniture=level)
            assert room.height == h
            for o in room.openings:
                assert o.top <= h - 0.05
            for part in room.partitions:
                assert all(o.top <= h for o in part.openings)
            assert all(b.hi[2] <= h - 0.15 for b in room.boxes)


def test_furniture_levels() -> None:
    assert not make_room("rectangular", 1, furniture="none").boxes
    assert 1 <= len(make_room("rectangular", 1, furniture="sparse").boxes) <= 2
    crowded = make_room("hall", 1, furniture="crowded")
    assert 12 <= len(crowded.boxes) + len(crowded.cylinders) <= 25
    wardrobes = [b for b in make_room("rectangular", 2, furniture="wardrobes").boxes
                 if b.kind == "box" and b.hi[2] >= 1.9]
    assert 2 <= len(wardrobes) <= 4
    with pytest.raises(Exception, match="crowded"):
        make_room("rectangular", 0, furniture="lots")


def test_living_rooms_have_furniture_of_parts_and_chairs_under_tables() -> None:
    tucked = 0
    for seed in range(6):
        room = make_room("rectangular", seed, furniture="living")
        owner = room.box_objects
        assert len(room.objects) == len(set(owner)) + len(room.cylinders) + len(room.blobs)
        assert len(set(owner)) < len(room.boxes)  # tables, chairs, sofas are several boxes
        for b, k in zip(room.boxes, owner, strict=True):
            o = room.objects[k]
            lo = np.subtract(o.center, np.divide(o.size, 2))
            assert np.all(np.asarray(b.lo) >= lo - 1e-9)
            assert np.all(np.asarray(b.hi) <= lo + np.asarray(o.size) + 1e-9)
        # The table is the first object; a chair reaching under its top keeps
        # its seat below the top and its back outside the table's footprint.
        table = [b for b, k in zip(room.boxes, owner, strict=True) if k == 0]
        top = max(table, key=lambda b: (b.hi[0] - b.lo[0]) * (b.hi[1] - b.lo[1]))
        for k in set(owner) - {0}:
            parts = [b for b, j in zip(room.boxes, owner, strict=True) if j == k]
            lo = np.min([b.lo for b in parts], axis=0)
            hi = np.max([b.hi for b in parts], axis=0)
            overlap = np.minimum(hi[:2], top.hi[:2]) - np.maximum(lo[:2], top.lo[:2])
            if len(parts) == 6 and np.all(overlap > 0.1):  # a chair: seat, back, 4 legs
                tucked += 1
                seat, back = parts[0], parts[1]
                assert seat.hi[2] < top.lo[2] - 0.15
                back_over = (np.minimum(back.hi[:2], top.hi[:2])
                             - np.maximum(back.lo[:2], top.lo[:2]))
                assert np.any(back_over <= 0)
    assert tucked >= 3
    # Every sample of a part carries its object's element.
    room = make_room("rectangular", 1, furniture="living")
    _, truth = sample_cloud(room, 1, n_points=50_000)
    first = 2 + len(room.walls)
    objects = np.unique(truth.element_index[truth.element_index >= first]) - first
    assert objects.max() < len(room.objects)
    assert len(objects) >= len(set(room.box_objects)) - 2  # a leg may go unseen


def test_oblique_edges_need_allow_oblique() -> None:
    chamfered = ((0.0, 0.0), (3.0, 0.0), (4.0, 1.0), (4.0, 3.0), (0.0, 3.0))
    with pytest.raises(Exception, match="allow_oblique"):
        Room("rectangular", chamfered, 2.5)
    room = Room("rectangular", chamfered, 2.5, allow_oblique=True)
    assert len(room.walls) == 4 and len(room.oblique_walls) == 1
    ow = room.oblique_walls[0]
    np.testing.assert_allclose(ow.normal, np.array([-1.0, 1.0]) / np.sqrt(2))
    with pytest.raises(Exception, match="not axis-parallel"):
        Room("rectangular", ((0.0, 0.0), (3.0, 0.0), (4.0, 2.0), (0.0, 3.0)), 2.5,
             allow_oblique=True)


@pytest.fixture(scope="module")
def plan_cloud() -> tuple[Room, PointCloud, GroundTruth]:
    room = make_room("two_rooms", 4, chamfer=True, doors=1, windows=1)
    cloud, truth = sample_cloud(room, 4, n_points=40_000, noise=0.0, pose="upright",
                                adjacent=True)
    return room, cloud, truth


def test_partition_and_oblique_samples_lie_on_their_planes(
    plan_cloud: tuple[Room, PointCloud, GroundTruth],
) -> None:
    room, cloud, truth = plan_cloud
    p = cloud.points_input @ truth.aligned_from_input.T
    for i, w in enumerate(truth.walls):
        on = truth.element_index == 2 + i
        assert on.sum() > 30, f"wall {i} has no samples"
        assert np.all(truth.labels[on] == LABEL_WALL)
        assert np.abs(p[on, w.axis_index] - w.offset).max() < 1e-9
    (ow,) = truth.oblique_walls
    on = truth.element_index == -2
    assert on.sum() > 100 and np.all(truth.labels[on] == LABEL_WALL)
    assert np.abs(p[on, :2] @ np.asarray(ow.normal) - ow.offset).max() < 1e-9
    # jambs and end caps: walls of no element, inside the partition's slab extent
    jambs = (truth.element_index == -1) & (truth.labels == LABEL_WALL)
    fp = np.asarray(truth.footprint)
    inside = _inside_polygon(p[:, 0], p[:, 1], fp)
    assert (jambs & inside).sum() > 0
    # the adjacent space beyond the door: floor at floor height and walls, outside the room
    beyond = (truth.element_index == -1) & np.isin(truth.labels, (LABEL_FLOOR, LABEL_WALL)) \
        & ~inside
    assert beyond.sum() > 100
    floor_beyond = beyond & (truth.labels == LABEL_FLOOR)
    assert floor_beyond.any()
    np.testing.assert_allclose(p[floor_beyond, 2], truth.floor_height, atol=1e-9)
    assert len(truth.rooms) == 2 and truth.walls[-1].axis == room.partitions[0].axis


def test_scan_conditions() -> None:
    room = make_room("l_split", 5)
    _, whole = sample_cloud(room, 5, n_points=20_000, pose=False, uneven=False)
    _, missing = sample_cloud(room, 5, n_points=20_000, ceiling="missing", missing_walls=1,
                              scattered=0.05)
    assert not (missing.labels == LABEL_CEILING).any()
    assert missing.ceiling_observed_fraction == 0.0
    (gone,) = missing.missing_walls
    assert gone < room.n_outer_walls and gone not in missing.visible_walls
    assert not (missing.element_index == 2 + gone).any() and len(missing.walls) == len(room.walls)
    n_out = np.count_nonzero(missing.labels == LABEL_OUTLIER)
    assert 0.05 * 20_000 <= n_out <= 0.08 * 20_000
    _, partial = sample_cloud(room, 5, n_points=20_000, ceiling="partial", uneven=False)
    assert 0.01 <= partial.ceiling_observed_fraction <= 0.30

    def ceiling_per_floor(t: GroundTruth) -> float:
        return np.count_nonzero(t.labels == LABEL_CEILING) / np.count_nonzero(
            t.labels == LABEL_FLOOR)

    ratio = ceiling_per_floor(partial) / ceiling_per_floor(whole)
    assert ratio == pytest.approx(partial.ceiling_observed_fraction, rel=0.25)


def test_duplicates_keep_their_labels() -> None:
    room = make_room("rectangular", 6, windows=0)
    cloud, truth = sample_cloud(room, 6, n_points=30_000, noise=0.0, pose=False, uneven=False,
                                duplicates=True)
    assert cloud.n_samples == 30_000
    z = cloud.points_input[truth.labels == LABEL_FLOOR, 2]
    shifted = z[np.abs(z) > 1e-9]
    assert len(shifted) > 50  # copies of floor samples, still labelled floor
    assert np.ptp(shifted) < 1e-9 and 1e-3 < abs(shifted[0]) <= 0.3
    for i, w in enumerate(truth.walls):
        on = cloud.points_input[truth.element_index == 2 + i, w.axis_index]
        assert len(np.unique(np.round(on - w.offset, 9))) <= 2  # the wall and its copy


def test_bending_moves_floor_and_walls_along_their_normal() -> None:
    room = make_room("rectangular", 8, windows=0)
    cloud, truth = sample_cloud(room, 8, n_points=20_000, noise=0.0, pose=False, bend=0.03)
    z = cloud.points_input[truth.labels == LABEL_FLOOR, 2]
    assert 0.005 < np.abs(z).max() <= 0.03 + 1e-12
    w = truth.walls[0]
    on = truth.element_index == 2
    assert np.abs(cloud.points_input[on, w.axis_index] - w.offset).max() <= 0.03 + 1e-12


@pytest.mark.parametrize("pose", ["upright", "tilted", "permuted"])
def test_cloud_poses(pose: str) -> None:
    room = make_room("rectangular", 9)
    for seed in range(4):
        _, truth = sample_cloud(room, seed, n_points=2_000, pose=pose)
        _check_rotation(truth)
        up = truth.aligned_from_input[2]  # up in input coordinates
        if pose == "upright":
            np.testing.assert_array_equal(truth.aligned_from_input, np.eye(3))
        elif pose == "tilted":
            assert 1.0 - 1e-9 <= np.degrees(np.arccos(up[2])) <= 15.0 + 1e-9
        else:
            axis = int(np.argmax(np.abs(up)))
            assert np.degrees(np.arccos(abs(up[axis]))) <= 3.0 + 1e-9
            assert not (axis == 2 and up[2] > 0)


@pytest.fixture(scope="module")
def family_frames() -> dict[str, list[Case]]:
    by_camera: dict[str, list[Case]] = {c: [] for c in CAMERA_FAMILIES}
    for i in range(10):
        case = family_case(0, "depth", i, half_res=True)
        by_camera[case.family["camera"]].append(case)
    return by_camera


def test_no_floor_and_floor_only_frames(family_frames: dict[str, list[Case]]) -> None:
    for case in family_frames["no_floor"]:
        assert not (case.truth.labels == LABEL_FLOOR).any() and not case.truth.floor_visible
    for case in family_frames["floor_only"]:
        assert np.mean(case.truth.labels == LABEL_WALL) < 0.01
        assert case.truth.floor_visible and not case.truth.visible_walls


def test_through_door_frames_see_the_next_room(family_frames: dict[str, list[Case]]) -> None:
    for case in family_frames["through_door"]:
        assert case.room.partitions and case.truth.visible_walls
        assert len(case.truth.rooms) >= 2


def test_organised_delivery() -> None:
    frame, _ = render_depth(make_room("rectangular", 2), 2, intrinsics=QUICK_INTRINSICS)
    cloud = organised_cloud(frame)
    assert cloud.organised_shape == frame.shape and cloud.n_samples == frame.n_samples
    points = cloud.points_input.reshape(*frame.shape, 3)
    np.testing.assert_array_equal(np.isnan(points[..., 2]), np.isnan(frame.depth_m))
    np.testing.assert_allclose(points[..., 2], frame.depth_m)


def test_family_cases_are_deterministic_and_named() -> None:
    a = family_case(0, "cloud", 7, points_scale=0.05)
    b = family_case(0, "cloud", 7, points_scale=0.05)
    assert a.name == b.name and a.name.startswith("fc007-2rooms-permuted")
    assert a.family == family_attributes(0, "cloud", 7)
    assert a.data.points_input.tobytes() == b.data.points_input.tobytes()
    assert a.truth.labels.tobytes() == b.truth.labels.tobytes()
    assert family_case(1, "cloud", 7, points_scale=0.05).name != a.name or \
        family_case(1, "cloud", 7, points_scale=0.05).data.points_input.tobytes() != \
        a.data.points_input.tobytes()
    f1 = family_case(0, "depth", 3, half_res=True)
    f2 = family_case(0, "depth", 3, half_res=True)
    d1 = f1.data.depth_m if isinstance(f1.data, DepthFrame) else f1.data.points_input
    d2 = f2.data.depth_m if isinstance(f2.data, DepthFrame) else f2.data.points_input
    assert np.nan_to_num(d1).tobytes() == np.nan_to_num(d2).tobytes()
    assert f1.truth.labels.tobytes() == f2.truth.labels.tobytes()
