"""Synthetic posed sequences: rigid poses, pose noise of its sigmas, the world frame, a seed."""

from __future__ import annotations

import numpy as np
import pytest

from manhattan_mesh.core.camera import Intrinsics, backproject
from manhattan_mesh.core.errors import InvalidInput
from manhattan_mesh.core.scene import LABEL_FLOOR, LABEL_UNUSED, LABEL_WALL
from manhattan_mesh.core.sequence import DepthSequence, rotation_angle_deg
from manhattan_mesh.core.synthetic import (
    QUICK_INTRINSICS,
    SEQUENCE_HEIGHT_RANGE_M,
    SEQUENCE_PITCH_RANGE_DEG,
    WALK_DISTANCE_RANGE_M,
    make_room,
    posed_sequence,
)

#: A 16x12 camera with the Kinect's field of view: many frames, cheaply.
TINY = Intrinsics(13.125, 13.125, 7.5, 5.5, 16, 12)


@pytest.fixture(scope="module")
def room():
    return make_room("rectangular", 3, width=5.0, depth=4.0, furniture="sparse")


def _room_from_camera(truth, k):
    return np.linalg.inv(truth.world_from_room) @ truth.world_from_camera[k]


def test_turn_stands_still_and_turns_once_around(room) -> None:
    n = 12
    seq, truth = posed_sequence(room, "turn", n, rng=0, intrinsics=TINY)
    assert isinstance(seq, DepthSequence) and len(seq) == n
    assert truth.names == tuple(f"frame-{k:06d}" for k in range(n))
    assert [f.name for f in seq] == list(truth.names)
    poses = [_room_from_camera(truth, k) for k in range(n)]
    centres = np.array([p[:3, 3] for p in poses])
    assert np.ptp(centres, axis=0).max() < 1e-9  # one spot
    assert SEQUENCE_HEIGHT_RANGE_M[0] <= centres[0, 2] <= SEQUENCE_HEIGHT_RANGE_M[1]
    forward = np.array([p[:3, 2] for p in poses])
    pitch = np.degrees(np.arcsin(forward[:, 2]))
    assert np.all((pitch >= SEQUENCE_PITCH_RANGE_DEG[0] - 1e-6)
                  & (pitch <= SEQUENCE_PITCH_RANGE_DEG[1] + 1e-6))
    yaw = np.degrees(np.arctan2(forward[:, 1], forward[:, 0]))
    steps = (np.diff(np.concatenate([yaw, yaw[:1]])) + 180) % 360 - 180
    assert steps == pytest.approx(np.full(n, 360 / n))
    # the camera's x axis stays level: it turns about the vertical
    assert np.abs(np.array([p[2, 0] for p in poses])).max() < 1e-9


def test_walk_goes_round_the_room_near_the_walls(room) -> None:
    n = 20
    _, truth = posed_sequence(room, "walk", n, rng=1, intrinsics=TINY)
    fp = np.array(room.footprint)
    lo, hi = fp.min(axis=0), fp.max(axis=0)
    centres = np.array([_room_from_camera(truth, k)[:3, 3] for k in range(n)])
    to_wall = np.minimum(centres[:, :2] - lo, hi - centres[:, :2]).min(axis=1)
    assert np.all(to_wall >= WALK_DISTANCE_RANGE_M[0] - 1e-9)
    assert np.all(to_wall <= WALK_DISTANCE_RANGE_M[1] + 1e-9)
    # round the whole loop: the heading about the room's centre goes once around
    around = np.unwrap(np.arctan2(*(centres[:, :2] - (lo + hi) / 2).T[::-1]))
    assert abs(around[-1] - around[0]) == pytest.approx(2 * np.pi * (n - 1) / n, abs=0.35)
    # looking into the room: the optical axis points away from the nearest wall
    for k in range(n):
        pose = _room_from_camera(truth, k)
        ahead = centres[k, :2] + 0.5 * pose[:2, 2] / np.linalg.norm(pose[:2, 2])
        assert np.minimum(ahead - lo, hi - ahead).min() > to_wall[k] - 0.05


def test_poses_are_rigid_and_the_world_is_not_the_room(room) -> None:
    seq, truth = posed_sequence(room, "turn", 8, rng=2, intrinsics=TINY)
    world_from_room = truth.world_from_room
    r = world_from_room[:3, :3]
    assert r.T @ r == pytest.approx(np.eye(3), abs=1e-12)
    assert np.linalg.det(r) == pytest.approx(1.0)
    up_world = r[:, 2]
    assert abs(up_world[2]) < 0.999  # tilted: up is not +z
    assert np.abs(world_from_room[:3, 3]).max() > 0
    for frame, true_pose in zip(seq, truth.world_from_camera, strict=True):
        pose = frame.world_from_camera
        assert pose[:3, :3].T @ pose[:3, :3] == pytest.approx(np.eye(3), abs=1e-9)
        assert pose[3] == pytest.approx([0, 0, 0, 1])
        # the true pose is the room's camera carried by world_from_room
        room_pose = np.linalg.inv(world_from_room) @ true_pose
        assert abs(room_pose[2, 1]) > 0.9  # camera y (down) is the room's -z, roughly
        assert room_pose[2, 1] < 0


def test_world_truth_agrees_with_the_true_poses(room) -> None:
    """Back-projected through its true pose, a frame's floor lies on the truth's floor."""
    seq, truth = posed_sequence(room, "turn", 4, rng=3, intrinsics=QUICK_INTRINSICS,
                                noise=False, pose_noise=(0.0, 0.0))
    world = truth.in_world()
    room_from_world = world.aligned_from_input
    assert room_from_world @ truth.world_from_room[:3, :3] == pytest.approx(np.eye(3))
    for frame, labels in zip(seq, truth.frame_labels, strict=True):
        pose = frame.world_from_camera
        points = backproject(frame.depth.depth_m, frame.depth.intrinsics)[labels == LABEL_FLOOR]
        aligned = (points @ pose[:3, :3].T + pose[:3, 3]) @ room_from_world.T
        assert aligned[:, 2] == pytest.approx(world.floor_height, abs=1e-6)
    # walls and footprint moved together
    shift = np.asarray(world.footprint[0]) - np.asarray(truth.truth.footprint[0])
    wall = world.walls[0]
    assert wall.offset - truth.truth.walls[0].offset == pytest.approx(
        shift[wall.axis_index], abs=1e-9)
    assert truth.truth.floor_height == 0.0


def test_pose_noise_has_the_given_sigmas(room) -> None:
    sigma_t, sigma_r = 0.02, 1.5
    n = 400
    seq, truth = posed_sequence(room, "turn", n, rng=4, intrinsics=TINY, noise=False,
                                pose_noise=(sigma_t, sigma_r))
    dt, angles = [], []
    for frame, true_pose in zip(seq, truth.world_from_camera, strict=True):
        pose = frame.world_from_camera
        dt.append(pose[:3, 3] - true_pose[:3, 3])
        angles.append(rotation_angle_deg(pose[:3, :3] @ true_pose[:3, :3].T))
    dt_arr = np.array(dt)
    # independent N(0, sigma_t) per axis (in any frame: the noise is isotropic)
    assert dt_arr.mean(axis=0) == pytest.approx(np.zeros(3), abs=4 * sigma_t / np.sqrt(n))
    assert dt_arr.std(axis=0) == pytest.approx(np.full(3, sigma_t), rel=0.15)
    # |N(0, sigma_r)|: rms sigma_r
    assert np.sqrt(np.mean(np.square(angles))) == pytest.approx(sigma_r, rel=0.15)
    # independent per frame, not a drift
    assert abs(np.corrcoef(dt_arr[:-1, 0], dt_arr[1:, 0])[0, 1]) < 0.2


def test_no_pose_noise_gives_the_true_poses(room) -> None:
    seq, truth = posed_sequence(room, "walk", 6, rng=5, intrinsics=TINY, pose_noise=(0.0, 0.0))
    for frame, true_pose in zip(seq, truth.world_from_camera, strict=True):
        assert frame.world_from_camera == pytest.approx(true_pose, abs=1e-12)


def test_deterministic_for_a_seed(room) -> None:
    a_seq, a = posed_sequence(room, "walk", 5, rng=6, intrinsics=TINY)
    b_seq, b = posed_sequence(room, "walk", 5, rng=6, intrinsics=TINY)
    assert np.array_equal(a.world_from_room, b.world_from_room)
    for fa, fb in zip(a_seq, b_seq, strict=True):
        assert np.array_equal(fa.world_from_camera, fb.world_from_camera)
        assert np.array_equal(fa.depth.depth_m, fb.depth.depth_m, equal_nan=True)
    assert np.array_equal(a.truth.labels, b.truth.labels)
    _, c = posed_sequence(room, "walk", 5, rng=7, intrinsics=TINY)
    assert not np.array_equal(a.world_from_room, c.world_from_room)
    # the sensor noise has its own stream: without it, the path and poses stay
    d_seq, d = posed_sequence(room, "walk", 5, rng=6, intrinsics=TINY, noise=False)
    assert np.array_equal(a.world_from_room, d.world_from_room)
    assert all(np.array_equal(fa.world_from_camera, fd.world_from_camera)
               for fa, fd in zip(a_seq, d_seq, strict=True))


def test_frames_see_the_room(room) -> None:
    seq, truth = posed_sequence(room, "turn", 8, rng=8, intrinsics=QUICK_INTRINSICS)
    assert truth.truth.visible_walls == tuple(range(len(room.walls)))
    assert truth.truth.labels.size == 8 * 240 * 320
    for frame, own in zip(seq, truth.frames, strict=True):
        valid = np.isfinite(frame.depth.depth_m)
        assert valid.mean() > 0.8
        assert np.array_equal(valid, own.labels != LABEL_UNUSED)
        assert np.any(own.labels == LABEL_WALL) and np.any(own.labels == LABEL_FLOOR)
    per_frame = np.concatenate([f.labels.ravel() for f in truth.frames])
    assert np.array_equal(per_frame, truth.truth.labels)


def test_bad_requests_are_clear_errors(room) -> None:
    with pytest.raises(InvalidInput, match="unknown camera path"):
        posed_sequence(room, "fly", 3, rng=0)  # type: ignore[arg-type]
    with pytest.raises(InvalidInput, match="at least one frame"):
        posed_sequence(room, "turn", 0, rng=0)
    narrow = make_room("corridor", 0, width=6.0, depth=1.4, furniture="none")
    with pytest.raises(InvalidInput, match="no free walk"):
        posed_sequence(narrow, "walk", 3, rng=0, intrinsics=TINY)
