"""Posed depth sequences: the 7-Scenes and TUM RGB-D layouts, in folders and zips, every
malformed pose named by its frame, TUM's association tolerance, hostile zips, and the real
kitchen sequence."""

from __future__ import annotations

import io
import logging
import math
import zipfile
from pathlib import Path

import numpy as np
import pytest

from manhattan_mesh.core.errors import InputTooLarge, InvalidInput, UnsupportedFormat
from manhattan_mesh.core.readers import ReadLimits, is_sequence, read_sequence
from manhattan_mesh.core.readers.sequence import TUM_MAX_TIME_DIFFERENCE_S
from manhattan_mesh.core.sequence import DepthSequence
from tests import sequences as seq
from tests.sequences import INTRINSICS, pose, pose_text, write_seven_scenes, write_tum, zip_folder


def _depth_of(sequence: DepthSequence, index: int) -> np.ndarray:
    return sequence.frames[index].load().depth_m


# --- 7-Scenes ----------------------------------------------------------------------------


def test_seven_scenes_folder_is_read_in_frame_number_order(tmp_path: Path) -> None:
    folder = write_seven_scenes(tmp_path / "kitchen", numbers=(10, 2, 1))
    sequence = read_sequence(folder, intrinsics=INTRINSICS)
    assert sequence.layout == "7scenes" and sequence.source == str(folder)
    assert [f.name for f in sequence.frames] == ["frame-000001", "frame-000002", "frame-000010"]
    # Poses as written (within the 7 digits of the text), re-orthonormalised; the
    # writer gave frame 10 the first pose, frame 1 the third.
    for i, ref in zip((2, 1, 0), sequence.frames, strict=True):
        np.testing.assert_allclose(ref.world_from_camera, pose(10.0 * i, (0.1 * i, 0, 0)),
                                   atol=1e-6)
    frame = sequence.frames[2].load()
    # Millimetres to metres, as one frame is read; zero is no measurement.
    raw = seq.depth_raw(1.0 + 0.1 * 10)
    np.testing.assert_allclose(frame.depth_m[1:, 1:], raw[1:, 1:] / 1000.0)
    assert math.isnan(frame.depth_m[0, 0])
    assert (frame.intrinsics.fx, frame.intrinsics.cx) == (30.0, 20.0)
    posed = list(sequence)
    assert [p.name for p in posed] == [f.name for f in sequence.frames]


def test_frames_are_read_when_asked_for(tmp_path: Path) -> None:
    folder = write_seven_scenes(tmp_path / "s", numbers=(1, 2))
    sequence = read_sequence(folder, intrinsics=INTRINSICS)
    (folder / "frame-000002.depth.png").write_bytes(seq.png(seq.depth_raw(3.0)))
    assert _depth_of(sequence, 1)[5, 5] == pytest.approx(3.0 + 0.05 + 0.025)


def test_depth_options_apply_to_every_frame(tmp_path: Path) -> None:
    folder = write_seven_scenes(tmp_path / "s", numbers=(1, 2))
    halved = read_sequence(folder, intrinsics=INTRINSICS, depth_scale=2000)
    assert _depth_of(halved, 0)[5, 5] == pytest.approx(_depth_of(
        read_sequence(folder, intrinsics=INTRINSICS), 0)[5, 5] / 2)
    # A preset's intrinsics scale to the binned 40 x 30 image, as for one frame.
    binned = read_sequence(folder, camera="7scenes").frames[0].load()
    assert binned.intrinsics.fx == pytest.approx(585 / 16)


def test_seven_scenes_without_intrinsics_says_how_to_give_them(tmp_path: Path) -> None:
    folder = write_seven_scenes(tmp_path / "s")
    with pytest.raises(InvalidInput, match=r"intrinsics.*camera preset.*7scenes"):
        read_sequence(folder)


@pytest.mark.parametrize(("text", "message"), [
    (pose_text(pose()).replace("1.0000000e+00", "nan", 1), "NaN or infinite"),
    ("1 0 0 0\n0 1 0 0\n0 0 1 0\n", "expected a 4x4 matrix .16 numbers.*got 12"),
    (pose_text(np.diag([2.0, 2.0, 2.0, 1.0])), "not a rotation"),
    (pose_text(np.diag([1.0, 1.0, -1.0, 1.0])), "not a rotation"),
    ("", "got 0"),
    ("1 0 0 0 0 1 0 0 0 0 1 0 zero 0 0 1", "'zero' is not a number"),
    (pose_text(pose(shift=(2500.0, 0, 0))), "not a room's"),
])
def test_a_malformed_seven_scenes_pose_names_its_frame(tmp_path: Path, text: str,
                                                       message: str) -> None:
    folder = write_seven_scenes(tmp_path / "s", numbers=(1, 2, 3), poses={2: text})
    with pytest.raises(InvalidInput, match=message) as caught:
        read_sequence(folder, intrinsics=INTRINSICS)
    assert "pose of frame-000002" in str(caught.value)


def test_a_depth_without_its_pose_and_a_pose_without_its_depth_name_the_frame(
        tmp_path: Path) -> None:
    folder = write_seven_scenes(tmp_path / "a", numbers=(1, 2, 3))
    (folder / "frame-000002.pose.txt").unlink()
    with pytest.raises(InvalidInput, match=r"frame-000002 has a depth map but no pose"):
        read_sequence(folder, intrinsics=INTRINSICS)
    folder = write_seven_scenes(tmp_path / "b", numbers=(1, 2, 3))
    (folder / "frame-000003.depth.png").unlink()
    with pytest.raises(InvalidInput, match=r"frame-000003 has a pose but no depth map"):
        read_sequence(folder, intrinsics=INTRINSICS)


def test_a_pose_file_that_is_not_a_pose_is_refused_unread(tmp_path: Path) -> None:
    folder = write_seven_scenes(tmp_path / "s", numbers=(1, 2),
                                poses={1: "0 " * 10_000})
    with pytest.raises(InvalidInput, match=r"pose of frame-000001.*bytes, more than"):
        read_sequence(folder, intrinsics=INTRINSICS)


def test_a_broken_depth_map_is_an_error_naming_its_file(tmp_path: Path) -> None:
    folder = write_seven_scenes(tmp_path / "s", numbers=(1, 2))
    (folder / "frame-000002.depth.png").write_bytes(b"\x89PNG\r\n\x1a\nbroken")
    sequence = read_sequence(folder, intrinsics=INTRINSICS)
    with pytest.raises(InvalidInput, match=r"frame-000002\.depth\.png"):
        sequence.frames[1].load()


# --- TUM RGB-D ----------------------------------------------------------------------------


def test_tum_folder_takes_the_nearest_pose_and_the_tum_preset(tmp_path: Path) -> None:
    folder = write_tum(tmp_path / "tum", depth_times=(1.0, 1.1, 1.2),
                       pose_times=(0.99, 1.09, 1.21))
    sequence = read_sequence(folder)
    assert sequence.layout == "tum"
    assert [f.name for f in sequence.frames] == ["1.000000", "1.100000", "1.200000"]
    for k, ref in enumerate(sequence.frames):
        expected = pose(10.0 * k, (0.1 * k, 0.0, 0.0))
        np.testing.assert_allclose(ref.world_from_camera, expected, atol=2e-4)
    frame = sequence.frames[1].load()
    # x5000 and the tum preset (525 px at 640 x 480) scaled to the 40 x 30 image.
    assert frame.depth_m[5, 5] == pytest.approx(1.6 + 0.05 + 0.025, abs=1e-4)
    assert frame.intrinsics.fx == pytest.approx(525 / 16)


def test_tum_explicit_intrinsics_keep_the_tum_depth_scale(tmp_path: Path) -> None:
    folder = write_tum(tmp_path / "tum")
    frame = read_sequence(folder, intrinsics=INTRINSICS).frames[0].load()
    assert frame.intrinsics.fx == 30.0
    assert frame.depth_m[5, 5] == pytest.approx(1.5 + 0.05 + 0.025, abs=1e-4)
    # A camera the caller names wins over the layout's: its depth scale too.
    kinect = read_sequence(folder, camera="kinect_v1").frames[0].load()
    assert kinect.depth_m[5, 5] == pytest.approx(5 * (1.5 + 0.05 + 0.025), abs=1e-3)


def test_tum_association_tolerance_is_associate_py_default(tmp_path: Path) -> None:
    assert TUM_MAX_TIME_DIFFERENCE_S == 0.02
    inside = write_tum(tmp_path / "in", depth_times=(1.0, 1.5), pose_times=(1.019, 1.481))
    assert len(read_sequence(inside)) == 2
    outside = write_tum(tmp_path / "out", depth_times=(1.0, 1.5, 2.0),
                        pose_times=(1.0, 1.479, 2.0))
    with pytest.raises(InvalidInput, match=r"frame 1\.500000 .*0\.021 s away.*0\.02 s") as caught:
        read_sequence(outside)
    assert "groundtruth.txt line 4" in str(caught.value)


def test_tum_frames_outside_the_trajectory_are_skipped_and_counted(
        tmp_path: Path, caplog: pytest.LogCaptureFixture) -> None:
    folder = write_tum(tmp_path / "tum", depth_times=(0.5, 1.0, 1.1, 1.2, 3.0),
                       pose_times=(1.0, 1.1, 1.2))
    with caplog.at_level(logging.WARNING, logger="manhattan_mesh.core.readers.sequence"):
        sequence = read_sequence(folder)
    assert [f.name for f in sequence.frames] == ["1.000000", "1.100000", "1.200000"]
    assert "2 of 5 depth frames lie outside the trajectory's time span" in caplog.text
    none = write_tum(tmp_path / "none", depth_times=(5.0, 6.0), pose_times=(1.0, 1.1))
    with pytest.raises(InvalidInput, match="none of the 2 depth frames lies within"):
        read_sequence(none)


@pytest.mark.parametrize(("line", "message"), [
    ("0.1 0 0 0 0 0", r"pose of 1\.100000 \(groundtruth.txt line 4\): 7 fields; expected 8"),
    ("0.1 0 0 nan 0 0 1", r"pose of 1\.100000: has NaN"),
    ("nan 0 0 0 0 0 1", r"pose of 1\.100000: has NaN"),
    ("0.1 0 0 0 0 0 2", r"pose of 1\.100000 .*quaternion.*length 2"),
    ("0.1 0 0 0 0 0 0", r"pose of 1\.100000 .*quaternion.*length 0"),
    ("0.1 0 0 0 x 0 1", r"pose of 1\.100000 .*'x' is not a number"),
])
def test_a_malformed_tum_pose_names_its_frame(tmp_path: Path, line: str, message: str) -> None:
    folder = write_tum(tmp_path / "tum", truth_lines={1: line})
    with pytest.raises(InvalidInput, match=message):
        read_sequence(folder)


@pytest.mark.parametrize("missing", ["groundtruth.txt", "depth.txt"])
def test_a_tum_sequence_without_its_lists_says_which(tmp_path: Path, missing: str) -> None:
    folder = write_tum(tmp_path / "tum")
    (folder / missing).unlink()
    with pytest.raises(InvalidInput, match=f"TUM RGB-D sequence without {missing}"):
        read_sequence(folder)


def test_a_tum_frame_whose_depth_file_is_missing_or_outside_is_named(tmp_path: Path) -> None:
    folder = write_tum(tmp_path / "tum")
    (folder / "depth" / "1.100000.png").unlink()
    with pytest.raises(InvalidInput, match=r"frame 1\.100000: its depth map .* does not exist"):
        read_sequence(folder)
    climbing = write_tum(tmp_path / "up")
    text = (climbing / "depth.txt").read_text().replace("depth/1.100000.png", "../secret.png")
    (climbing / "depth.txt").write_text(text)
    with pytest.raises(InvalidInput, match=r"frame 1\.100000 .*not a relative path"):
        read_sequence(climbing)


# --- zips ---------------------------------------------------------------------------------


@pytest.mark.parametrize("top", [None, "kitchen"])
@pytest.mark.parametrize("layout", ["7scenes", "tum"])
def test_a_zip_reads_as_its_folder(tmp_path: Path, layout: str, top: str | None) -> None:
    folder = (write_seven_scenes if layout == "7scenes" else write_tum)(tmp_path / "s")
    data = zip_folder(folder, top)
    (tmp_path / "s.zip").write_bytes(data)
    expected = read_sequence(folder, intrinsics=INTRINSICS)
    for source in (data, tmp_path / "s.zip"):
        sequence = read_sequence(source, name="upload.zip", intrinsics=INTRINSICS)
        assert sequence.layout == layout
        assert [f.name for f in sequence.frames] == [f.name for f in expected.frames]
        for got, want in zip(sequence.frames, expected.frames, strict=True):
            np.testing.assert_array_equal(got.world_from_camera, want.world_from_camera)
            np.testing.assert_array_equal(got.load().depth_m, want.load().depth_m)
        assert is_sequence(source)
    assert sequence.source == ("upload.zip:kitchen" if top else "upload.zip")


def test_a_zip_ignores_macos_metadata(tmp_path: Path) -> None:
    folder = write_seven_scenes(tmp_path / "s", numbers=(1, 2))
    buffer = io.BytesIO(zip_folder(folder, "seq"))
    with zipfile.ZipFile(buffer, "a") as archive:
        archive.writestr("__MACOSX/seq/._frame-000001.depth.png", b"\0\5\26\7")
    assert len(read_sequence(buffer.getvalue(), intrinsics=INTRINSICS)) == 2


def _zip(members: dict[str, bytes], method: int = zipfile.ZIP_DEFLATED) -> bytes:
    buffer = io.BytesIO()
    with zipfile.ZipFile(buffer, "w", method) as archive:
        for name, data in members.items():
            archive.writestr(name, data)
    return buffer.getvalue()


def _seven_members(count: int = 2) -> dict[str, bytes]:
    members = {}
    for k in range(count):
        members[f"frame-{k:06d}.depth.png"] = seq.png(seq.depth_raw(1.0))
        members[f"frame-{k:06d}.pose.txt"] = pose_text(pose(5.0 * k)).encode()
    return members


def test_a_zip_without_a_sequence_is_unsupported_and_says_what_was_expected() -> None:
    for data in (_zip({"scan.ply": b"ply\n", "notes/readme.txt": b"hello"}),
                 b"PK\x03\x04" + b"\0" * 200):
        with pytest.raises(UnsupportedFormat, match=r"7-Scenes layout .* TUM RGB-D layout"):
            read_sequence(data)
        assert not is_sequence(data)
    with pytest.raises(UnsupportedFormat, match="neither a folder nor a zip archive"):
        read_sequence(b"ply\nformat ascii 1.0\n")


def test_a_zip_of_two_sequences_is_refused() -> None:
    members = {f"{top}/{name}": data for top in ("a", "b")
               for name, data in _seven_members().items()}
    with pytest.raises(InvalidInput, match=r"holds 2 sequences \(a/, b/\)"):
        read_sequence(_zip(members), intrinsics=INTRINSICS)


@pytest.mark.parametrize("name", ["../frame-000009.pose.txt", "/etc/passwd",
                                  "seq/../../x.png", "C:\\windows\\x.png"])
def test_a_zip_member_climbing_out_is_refused(name: str) -> None:
    data = _zip({**_seven_members(), name: b"1"})
    with pytest.raises(InvalidInput, match="not a relative path inside the archive"):
        read_sequence(data, intrinsics=INTRINSICS)


def test_a_zip_bomb_is_refused_from_its_directory_before_inflating() -> None:
    # 64 MB of zeros deflate to about 64 kB: the declared size gives it away.
    data = _zip({**_seven_members(), "padding.bin": bytes(64 * 1024**2)})
    assert len(data) < 200_000
    with pytest.raises(InputTooLarge, match=r"declare \d+ bytes uncompressed; at most 1000000"):
        read_sequence(data, intrinsics=INTRINSICS, limits=ReadLimits(max_unpacked_bytes=10**6))


def test_frame_pixel_and_byte_limits_are_checked_from_headers() -> None:
    data = _zip(_seven_members(3))
    with pytest.raises(InputTooLarge, match="holds 3 frames; at most 2"):
        read_sequence(data, intrinsics=INTRINSICS, limits=ReadLimits(max_frames=2))
    with pytest.raises(InputTooLarge, match=r"frame frame-000000: .* 40x30 image .* at most 1000"):
        read_sequence(data, intrinsics=INTRINSICS, limits=ReadLimits(max_pixels=1000))
    with pytest.raises(InputTooLarge, match=r"is \d+ bytes; at most 100 are accepted"):
        read_sequence(data, intrinsics=INTRINSICS, limits=ReadLimits(max_bytes=100))


def test_a_zip_declaring_more_members_than_frames_allow_is_refused_before_listing() -> None:
    members = {**_seven_members(), **{f"junk/{k}": b"" for k in range(300)}}
    with pytest.raises(InputTooLarge, match=r"zip of 304 members; at most \d+ are accepted"):
        read_sequence(_zip(members), intrinsics=INTRINSICS, limits=ReadLimits(max_frames=10))


def test_a_corrupt_member_is_an_error_when_its_frame_is_read() -> None:
    data = bytearray(_zip(_seven_members(), zipfile.ZIP_STORED))
    at = data.find(b"IDAT") + 8  # inside the first depth PNG's pixels
    data[at] ^= 0xFF
    sequence = read_sequence(bytes(data), intrinsics=INTRINSICS)
    with pytest.raises(InvalidInput, match=r"frame-000000\.depth\.png"):
        sequence.frames[0].load()


def test_is_sequence_tells_sequences_from_everything_else(tmp_path: Path) -> None:
    assert is_sequence(write_seven_scenes(tmp_path / "a"))
    assert is_sequence(write_tum(tmp_path / "b"))
    (tmp_path / "empty").mkdir()
    assert not is_sequence(tmp_path / "empty")
    assert not is_sequence(tmp_path / "missing")
    assert not is_sequence(tmp_path / "a" / "frame-000001.depth.png")
    assert not is_sequence(b"random bytes")
    assert not is_sequence(_zip({"a.txt": b"x"}))


# --- the real kitchen -----------------------------------------------------------------------


def test_the_real_kitchen_sequence_reads_in_place() -> None:
    folder = seq.require_kitchen()
    sequence = read_sequence(folder, camera="7scenes",
                             limits=ReadLimits(max_pixels=640 * 480, max_frames=49))
    assert len(sequence) == 49
    assert sequence.frames[0].name == "frame-000151" and sequence.frames[-1].name == "frame-000199"
    first = sequence.frames[0].read()
    assert first.depth.shape == (480, 640)
    assert first.depth.intrinsics.fx == 585.0
    # frame-000151.pose.txt's translation, metres.
    np.testing.assert_allclose(first.world_from_camera[:3, 3],
                               (-0.91144365, -0.34543303, 0.75946635))
    valid = np.isfinite(first.depth.depth_m)
    assert 0.5 < float(np.median(first.depth.depth_m[valid])) < 4.0


def test_the_real_kitchen_zipped_in_memory_reads_as_the_folder() -> None:
    data = seq.kitchen_zip(3, step=10, top="redkitchen")
    sequence = read_sequence(data, name="kitchen.zip", intrinsics=seq.KITCHEN_INTRINSICS)
    assert [f.name for f in sequence.frames] == ["frame-000151", "frame-000161", "frame-000171"]
    folder = read_sequence(seq.require_kitchen(), intrinsics=seq.KITCHEN_INTRINSICS)
    np.testing.assert_array_equal(sequence.frames[1].load().depth_m,
                                  folder.frames[10].load().depth_m)
