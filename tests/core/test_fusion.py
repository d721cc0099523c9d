"""Posed frames fused into one map (core.fusion): walls once despite pose errors, the
world frame of the poses, labels per frame, map sessions whose ids stay put and whose
state survives a round trip, and the real 7-Scenes kitchen sequence."""

from __future__ import annotations

import glob
import itertools
import math
from dataclasses import replace
from functools import cache
from pathlib import Path

import numpy as np
import pytest
from PIL import Image
from scipy.spatial.transform import Rotation

from manhattan_mesh.core.camera import Intrinsics
from manhattan_mesh.core.contract import scene_to_dict, validate_scene_dict
from manhattan_mesh.core.errors import InvalidInput
from manhattan_mesh.core.fusion import MapState, VoxelMap, filtered_depth, reconstruct_sequence
from manhattan_mesh.core.inputs import DepthFrame
from manhattan_mesh.core.params import Parameters
from manhattan_mesh.core.pipeline.preprocess import axial_noise
from manhattan_mesh.core.scene import LABEL_FLOOR, LABEL_WALL, Scene
from manhattan_mesh.core.sequence import DepthSequence, PosedFrame, check_pose
from manhattan_mesh.core.synthetic import (
    QUICK_INTRINSICS,
    CameraPose,
    GroundTruth,
    Room,
    make_room,
    render_depth,
)

KITCHEN = Path(__file__).resolve().parents[2].parent / "shared" / "data" / "real" / (
    "7scenes_redkitchen_seq")
KITCHEN_K = Intrinsics(585.0, 585.0, 320.0, 240.0)

#: The issue's pose errors: 1-2 cm and a degree per frame.
POSE_SIGMA_M = 0.015
POSE_SIGMA_DEG = 1.0


def _world_from_room(seed: int) -> np.ndarray:
    """A rigid transform whose up is not +z: the poses' world is not the room's."""
    out = np.eye(4)
    out[:3, :3] = Rotation.from_euler("xyz", [70.0, -20.0, 35.0], degrees=True).as_matrix()
    out[:3, 3] = np.random.default_rng(seed).uniform(-3.0, 3.0, 3)
    return out


@cache
def _turn(seed: int, n_frames: int = 24, noisy: bool = True
          ) -> tuple[DepthSequence, tuple[GroundTruth, ...], np.ndarray, Room]:
    """A camera turning 360 degrees in the middle of a furnished room, poses in a tilted
    world with per-frame errors. Returns the sequence, each frame's truth, world_from_room
    and the room."""
    rng = np.random.default_rng(seed)
    room = make_room("rectangular", rng, width=4.5, depth=3.8, height=2.6)
    centre = np.mean(np.asarray(room.footprint), axis=0)
    world = _world_from_room(seed)
    frames, truths = [], []
    for k in range(n_frames):
        camera = CameraPose((float(centre[0]), float(centre[1]), 1.3), 360.0 * k / n_frames,
                            -20.0)
        depth, truth = render_depth(room, rng, camera=camera, intrinsics=QUICK_INTRINSICS)
        true = np.eye(4)
        true[:3, :3] = camera.world_from_cam()
        true[:3, 3] = camera.position
        error = np.eye(4)
        if noisy:
            axis = rng.normal(size=3)
            axis /= np.linalg.norm(axis)
            angle = math.radians(rng.normal(0.0, POSE_SIGMA_DEG))
            error[:3, :3] = Rotation.from_rotvec(axis * angle).as_matrix()
            error[:3, 3] = rng.normal(0.0, POSE_SIGMA_M, 3)
        # The error turns the camera about its own centre, then shifts it.
        given = true.copy()
        given[:3, :3] = error[:3, :3] @ true[:3, :3]
        given[:3, 3] = true[:3, 3] + error[:3, 3]
        frames.append(PosedFrame(f"frame-{k:06d}", depth, world @ given))
        truths.append(truth)
    return DepthSequence.of(frames, "synthetic turn"), tuple(truths), world, room


def _in_room(scene: Scene, world_from_room: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """room_from_aligned: (3, 3) rotation and (3,) shift taking scene positions to the room."""
    aligned_from_world = np.asarray(scene.frame.aligned_from_input)
    room_from_world = world_from_room[:3, :3].T
    rotation = room_from_world @ aligned_from_world.T
    shift = -room_from_world @ world_from_room[:3, 3]
    return rotation, shift


def _walls_in_room(scene: Scene, world_from_room: np.ndarray) -> list[tuple[int, float]]:
    """Each scene wall as (room axis, room offset), with enough observation to count."""
    rotation, shift = _in_room(scene, world_from_room)
    out = []
    for wall in scene.walls:
        if wall.observed_fraction < 0.05:
            continue
        normal = np.zeros(3)
        normal[wall.axis_index] = 1.0
        point = np.zeros(3)
        point[wall.axis_index] = wall.offset
        point[1 - wall.axis_index] = 0.5 * (wall.start + wall.end)
        n_room = rotation @ normal
        axis = int(np.argmax(np.abs(n_room[:2])))
        p_room = rotation @ point + shift
        out.append((axis, float(p_room[axis])))
    return out


def test_a_turn_with_pose_errors_finds_every_wall_once_in_the_world_frame() -> None:
    sequence, _, world, room = _turn(3)
    result = reconstruct_sequence(sequence)
    scene = result.scene
    # Up: the room's +z in the poses' world.
    up_world = world[:3, :3] @ np.array([0.0, 0.0, 1.0])
    angle = math.degrees(math.acos(min(1.0, float(
        np.asarray(scene.frame.aligned_from_input)[2] @ up_world))))
    assert angle < 0.5
    # The floor at the room's z = 0 under the room's centre, within 2 cm.
    rotation, shift = _in_room(scene, world)
    point = rotation @ np.array([0.0, 0.0, scene.floor.height]) + shift
    normal = rotation @ np.array([0.0, 0.0, 1.0])
    centre = np.mean(np.asarray(room.footprint), axis=0)
    height = point[2] - normal[:2] @ (centre - point[:2]) / normal[2]
    assert abs(height) < 0.02
    found = _walls_in_room(scene, world)
    for wall in room.walls:
        near = [offset for axis, offset in found
                if axis == wall.axis_index and abs(offset - wall.offset) < 0.15]
        assert len(near) == 1, f"wall {wall} found {len(near)} times: {found}"
        assert abs(near[0] - wall.offset) < 0.04
    assert scene.input.sequence is not None and scene.input.sequence.frames == len(sequence)
    validate_scene_dict(scene_to_dict(scene))


def test_labels_come_back_to_every_frame_and_match_its_truth() -> None:
    sequence, truths, _, _ = _turn(3)
    result = reconstruct_sequence(sequence)
    assert list(result.frame_labels) == [ref.name for ref in sequence.frames]
    agree = []
    for ref, truth in zip(sequence.frames, truths, strict=True):
        labels = result.frame_labels[ref.name]
        assert labels.shape == truth.labels.shape and labels.dtype == np.uint8
        structure = np.isin(truth.labels, (LABEL_FLOOR, LABEL_WALL))
        agree.append(float(np.mean(labels[structure] == truth.labels[structure])))
    assert np.median(agree) > 0.9, agree


def test_a_frame_is_smoothed_on_its_surfaces_not_across_their_edges() -> None:
    """Before fusion a frame's depth is averaged over its surface: a far plane's noise
    falls several times, the depth of a nearer surface beside it does not leak in, a
    flying pixel is dropped, and a stride samples the same filtered image."""
    params = Parameters()
    rng = np.random.default_rng(0)
    _, u = np.mgrid[0:120, 0:160]
    truth = 3.5 + 0.004 * (u - 80.0)  # a plane 3.5 m away, slanting
    truth[:, 100:] -= 1.0  # and a nearer one beside it, from column 100
    sigma = axial_noise(truth, params)
    depth = truth + rng.normal(size=truth.shape) * sigma
    depth[60, 50] = 2.0  # a flying pixel in front of the far plane
    smooth = filtered_depth(depth, 1, params)
    inner = np.s_[5:-5, 5:95]
    raw_error = float(np.std((depth - truth)[inner]))
    error = smooth[inner] - truth[inner]
    assert np.isfinite(error).mean() > 0.99
    assert np.nanstd(error) < raw_error / 3
    assert abs(float(np.nanmean(error))) < 0.002
    # Either side of the edge stays on its own surface, within its own noise.
    edge = np.s_[5:-5, 96:104]
    assert np.nanmax(np.abs(smooth[edge] - truth[edge]) / sigma[edge]) < 2.0
    assert np.isnan(smooth[60, 50])
    for stride in (2, 3):
        strided = filtered_depth(depth, stride, params)
        np.testing.assert_array_equal(strided, smooth[::stride, ::stride])


def test_without_registration_the_same_errors_blur_the_walls() -> None:
    """The registration is what keeps the walls: the same frames fused at their given
    poses spread each wall over a band several times thicker."""
    sequence, _, world, room = _turn(3)
    params = Parameters()
    spreads = {}
    for register in (True, False):
        voxels = VoxelMap(params.cell_size / 2)
        for frame in sequence:
            pose = frame.world_from_camera
            if register:
                voxels.add(frame.depth, pose, params)
            else:
                voxels.reg.register = lambda camera, given, frames: given  # type: ignore[method-assign]
                voxels.add(frame.depth, pose, params)
        points, _ = voxels.points()
        room_points = (points - world[:3, 3]) @ world[:3, :3]
        wall = max(room.walls, key=lambda w: w.end - w.start)
        t = room_points[:, 1 - wall.axis_index]
        near = ((np.abs(room_points[:, wall.axis_index] - wall.offset) < 0.2)
                & (t > wall.start + 0.3) & (t < wall.end - 0.3)
                & (room_points[:, 2] > 0.8) & (room_points[:, 2] < 1.5))
        d = room_points[near, wall.axis_index] - wall.offset
        spreads[register] = float(np.percentile(d, 90) - np.percentile(d, 10))
    assert spreads[True] < 0.04
    assert spreads[False] > 1.5 * spreads[True]


def _stream(state: MapState, sequence: DepthSequence) -> list[Scene]:
    scenes = []
    for frame in sequence:
        update = state.append(frame.depth, frame.world_from_camera, frame.name, update=True)
        assert update.updated
        if update.reconstruction is not None:
            scenes.append(update.reconstruction.scene)
    return scenes


def test_a_map_session_keeps_its_wall_ids_as_the_walls_grow() -> None:
    sequence, _, _, _ = _turn(3)
    state = MapState.create(QUICK_INTRINSICS)
    scenes = _stream(state, sequence)
    assert len(scenes) >= len(sequence) - 2
    renamed = 0
    for before, after in itertools.pairwise(scenes):
        for wall in after.walls:
            same_place = [w for w in before.walls if w.axis == wall.axis
                          and abs(w.offset - wall.offset) < 0.05
                          and min(w.end, wall.end) - max(w.start, wall.start) > 0.2]
            if same_place and wall.id not in {w.id for w in same_place}:
                renamed += 1
    assert renamed == 0
    # Ids are never reused for another element: a new wall takes a new number.
    final = {w.id for w in scenes[-1].walls}
    assert len(final) == len(scenes[-1].walls)


def test_a_map_state_survives_a_round_trip_with_its_ids_and_grows_on() -> None:
    sequence, _, _, _ = _turn(3)
    frames = list(sequence)
    state = MapState.create(QUICK_INTRINSICS)
    for frame in frames[:12]:
        state.append(frame.depth, frame.world_from_camera, frame.name)
    data = state.to_bytes()
    loaded = MapState.from_bytes(data)
    assert loaded.frames == state.frames == 12
    a, b = state.reconstruction(), loaded.reconstruction()
    assert a is not None and b is not None
    assert replace(a.scene, timings_ms=()) == replace(b.scene, timings_ms=())
    # Both go on alike.
    for frame in frames[12:16]:
        ua = state.append(frame.depth, frame.world_from_camera, frame.name, update=True)
        ub = loaded.append(frame.depth, frame.world_from_camera, frame.name, update=True)
        assert ua.reconstruction is not None and ub.reconstruction is not None
        assert ([w.id for w in ua.reconstruction.scene.walls]
                == [w.id for w in ub.reconstruction.scene.walls])
    with pytest.raises(InvalidInput, match="not a map state"):
        MapState.from_bytes(b"not an npz")


def test_a_map_does_not_grow_with_frames_of_what_it_holds() -> None:
    sequence, _, _, _ = _turn(3)
    frames = list(sequence)[:8]
    state = MapState.create(QUICK_INTRINSICS)
    sizes = []
    for _ in range(8):
        for frame in frames:
            state.append(frame.depth, frame.world_from_camera, frame.name, update=False)
        sizes.append(len(state.to_bytes()))
    assert state.frames == 64
    # Registration moves a frame seen again by a millimetre or two, which adds voxels at
    # the fringes of what it sees: a few per cent at first, then next to nothing.
    assert sizes[-1] < 1.25 * sizes[0], sizes
    assert sizes[-1] < 1.01 * sizes[-2], sizes


def test_appends_refuse_bad_poses_naming_the_frame() -> None:
    sequence, _, _, _ = _turn(3)
    frame = next(iter(sequence))
    state = MapState.create(QUICK_INTRINSICS)
    bad = np.eye(4)
    bad[:3, :3] *= 1.1
    for pose, message in ((bad, "not a rotation"), (np.full(16, np.nan), "NaN"),
                          (np.eye(3), "16 numbers")):
        with pytest.raises(InvalidInput, match=message) as info:
            state.append(frame.depth, pose, "frame-000042")
        assert "frame-000042" in str(info.value)
    assert state.frames == 0
    with pytest.raises(InvalidInput, match="last row"):
        check_pose(np.vstack([np.eye(4)[:3], [0.0, 0.0, 1.0, 1.0]]), "f")


# ---------------------------------------------------------------- the real kitchen


def _kitchen() -> DepthSequence:
    files = sorted(glob.glob(str(KITCHEN / "frame-*.depth.png")))
    if not files:
        pytest.skip(f"the real 7-Scenes kitchen sequence is not here ({KITCHEN}; it comes "
                    "with ../shared/data/real)")
    frames = []
    for path in files:
        name = Path(path).name.split(".")[0]
        depth = np.asarray(Image.open(path)).astype(np.float64) / 1000.0
        pose = np.loadtxt(path.replace(".depth.png", ".pose.txt"))
        frames.append(PosedFrame(name, DepthFrame(depth, KITCHEN_K, source=path), pose))
    return DepthSequence.of(frames, "7-Scenes kitchen")


@pytest.mark.slow
def test_the_real_kitchen_sequence_gives_one_floor_two_cabinet_walls_and_the_table() -> None:
    result = reconstruct_sequence(_kitchen())
    scene = result.scene
    rec = result.reconstruction
    assert scene.floor.observed and scene.floor.residual is not None
    assert scene.floor.residual <= 0.015
    # The poses' world is not gravity-aligned: its -y is about up (the cameras' up).
    assert np.asarray(scene.frame.aligned_from_input)[2] @ np.array([0.0, -1.0, 0.0]) > 0.8
    observed = [w for w in scene.walls if w.observed_fraction >= 0.1]
    assert {w.axis for w in observed} == {"x", "y"}, scene.walls
    # The table: one object standing free of the cabinets whose top is at table
    # height, and it holds the table top's samples.
    r = np.asarray(scene.frame.aligned_from_input)
    points = rec.points_input @ r.T
    z = points[:, 2] - scene.floor.height

    def off_walls(xy: np.ndarray, margin: float) -> np.ndarray:
        keep = np.ones(len(xy), dtype=bool)
        for wall in observed:
            keep &= np.abs(xy[:, wall.axis_index] - wall.offset) > margin
        return keep

    tables = [o for o in scene.objects
              if 0.65 <= o.hi[2] - scene.floor.height <= 0.95
              and off_walls(np.asarray([o.center[:2]]), 0.5 + 0.5 * max(o.size[:2]))[0]]
    assert len(tables) == 1, scene.objects
    # The samples at table height away from the cabinets that lie in an object all lie
    # in that one: the table is not cut into pieces (what is left is chairs' backs and
    # what the box does not reach, clutter).
    top = (z > 0.7) & (z < 0.85) & off_walls(points[:, :2], 1.0)
    element = rec.element_index[top]
    in_objects = element[element >= scene.first_object_index]
    assert len(in_objects) > 0.4 * top.sum()
    table_index = scene.elements.index(tables[0])
    assert np.mean(in_objects == table_index) > 0.95


def test_how_far_round_the_cameras_looked() -> None:
    """A turn looks all round the room; a few frames looking one way do not."""
    sequence, _, _, _ = _turn(3)
    params = Parameters()
    turn, glance = VoxelMap(params.cell_size / 2), VoxelMap(params.cell_size / 2)
    for k, frame in enumerate(sequence):
        turn.add(frame.depth, frame.world_from_camera, params)
        if k < 3:  # 30 degrees of the turn
            glance.add(frame.depth, frame.world_from_camera, params)
    assert turn.evidence().coverage > 0.9
    assert glance.evidence().coverage < 0.1
    # A state saved before the headings were kept counts as all round.
    arrays = {k: v for k, v in glance.arrays().items() if not k.startswith("forward_")}
    assert VoxelMap.from_arrays(glance.cell, glance.frames, arrays).evidence().coverage == 1.0


def test_a_map_of_a_few_real_frames_looking_one_way_stands_up_as_its_cameras() -> None:
    """The first frames of the kitchen see a cabinet against one wall and little floor:
    what touches the bounds of so partial a view says nothing of up, the cameras do."""
    frames = list(_kitchen())[:4]
    state = MapState.create(KITCHEN_K)
    for frame in frames:
        update = state.append(frame.depth, frame.world_from_camera, frame.name, update=True)
        assert update.reconstruction is not None
        up = np.asarray(update.reconstruction.scene.frame.aligned_from_input)[2]
        assert up @ np.array([0.0, -1.0, 0.0]) > 0.8, (frame.name, up)
