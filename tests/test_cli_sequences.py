"""The command line on posed depth sequences: a folder or a zip in, the world frame out,
labels per frame in one labels.npz; and every sequence mistake as one line."""

from __future__ import annotations

import io
import json
import zipfile
from pathlib import Path

import numpy as np
import pytest

from manhattan_mesh.cli import main
from manhattan_mesh.core.contract import validate_scene_dict
from manhattan_mesh.core.scene import LABEL_NAMES
from tests import sequences as seq
from tests.sequences import INTRINSICS, pose_text, write_seven_scenes, write_tum


def _run(argv: list[str], capsys: pytest.CaptureFixture[str]) -> tuple[int, str, str]:
    status = main(argv)
    captured = capsys.readouterr()
    return status, captured.out, captured.err


def _one_line_error(status: int, err: str, *fragments: str) -> str:
    assert status == 2
    lines = err.strip().splitlines()
    assert len(lines) == 1 and lines[0].startswith("manhattan-mesh: error: "), err
    for fragment in fragments:
        assert fragment in lines[0], (fragment, lines[0])
    return lines[0]


@pytest.fixture(scope="module")
def kitchen_run(tmp_path_factory: pytest.TempPathFactory) -> tuple[Path, list[str]]:
    """Four frames of the real kitchen (linked, not copied), reconstructed once."""
    root = tmp_path_factory.mktemp("cli-seq")
    folder = seq.link_kitchen(root / "kitchen", 4, step=12)
    out = root / "out"
    status = main(["reconstruct", str(folder), "--camera", "7scenes", "--out", str(out),
                   "--format", "labels,glb,json", "--quiet"])
    assert status == 0
    return out, sorted(p.name.removesuffix(".depth.png") for p in folder.glob("*.depth.png"))


def test_a_sequence_folder_is_reconstructed_in_the_world_frame(
        kitchen_run: tuple[Path, list[str]]) -> None:
    out, names = kitchen_run
    assert names == ["frame-000151", "frame-000163", "frame-000175", "frame-000187"]
    assert sorted(p.name for p in out.iterdir()) == ["labels.npz", "scene.glb", "scene.json"]
    document = json.loads((out / "scene.json").read_text())
    validate_scene_dict(document)
    assert document["input"]["kind"] == "points"
    assert document["input"]["sequence"] == {"frames": 4, "layout": "7scenes", "names": names}
    assert document["frame"]["aligned_from_world"] == document["frame"]["rotation"]
    assert len(document["walls"]) >= 2
    # The GLB's root says the frame it was exported in: world, a sequence's default.
    glb = (out / "scene.glb").read_bytes()
    length = int.from_bytes(glb[12:16], "little")
    gltf = json.loads(glb[20 : 20 + length])
    root = next(n for n in gltf["nodes"] if n.get("extras", {}).get("frame"))
    assert root["extras"]["frame"] == "world"


def test_labels_of_a_sequence_are_one_npz_of_every_frame(
        kitchen_run: tuple[Path, list[str]]) -> None:
    out, names = kitchen_run
    with np.load(out / "labels.npz", allow_pickle=False) as frames:
        assert list(frames) == names
        for name in names:
            codes = frames[name]
            assert codes.shape == (480, 640) and codes.dtype == np.uint8
            assert set(np.unique(codes)) <= set(LABEL_NAMES)
        # Most of a kitchen frame's valid pixels are floor, wall or an object.
        codes = frames[names[0]]
        assert np.isin(codes, (1, 3, 4)).sum() > 0.5 * (codes > 0).sum()


def test_a_sequence_without_intrinsics_says_how_to_give_them(
        tmp_path: Path, capsys: pytest.CaptureFixture[str]) -> None:
    folder = write_seven_scenes(tmp_path / "s")
    status, _, err = _run(["reconstruct", str(folder), "--out", str(tmp_path / "o")], capsys)
    _one_line_error(status, err, "7-Scenes sequence", "--intrinsics / --camera")
    assert not (tmp_path / "o").exists()


def test_a_malformed_pose_is_one_line_naming_the_frame(
        tmp_path: Path, capsys: pytest.CaptureFixture[str]) -> None:
    folder = write_seven_scenes(tmp_path / "s", numbers=(1, 2), poses={2: pose_text(
        np.diag([1.0, 1.0, 1.0, 2.0]))})
    status, _, err = _run(["reconstruct", str(folder), "--intrinsics", INTRINSICS,
                           "--out", str(tmp_path / "o")], capsys)
    _one_line_error(status, err, "pose of frame-000002", "expected [0, 0, 0, 1]")


def test_a_zip_is_read_as_a_sequence(tmp_path: Path, capsys: pytest.CaptureFixture[str]) -> None:
    folder = write_tum(tmp_path / "tum", depth_times=(1.0, 1.5), pose_times=(1.0, 1.4, 1.6))
    archive = tmp_path / "tum.zip"
    archive.write_bytes(seq.zip_folder(folder, "rgbd_dataset_freiburg1_desk"))
    status, _, err = _run(["reconstruct", str(archive), "--out", str(tmp_path / "o")], capsys)
    _one_line_error(status, err, "frame 1.500000", "0.100 s away")


def test_a_zip_or_folder_without_a_sequence_says_what_was_expected(
        tmp_path: Path, capsys: pytest.CaptureFixture[str]) -> None:
    buffer = io.BytesIO()
    with zipfile.ZipFile(buffer, "w") as archive:
        archive.writestr("scan.ply", b"ply\n")
    (tmp_path / "a.zip").write_bytes(buffer.getvalue())
    status, _, err = _run(["reconstruct", str(tmp_path / "a.zip"), "--out",
                           str(tmp_path / "o")], capsys)
    _one_line_error(status, err, "holds no sequence", "7-Scenes layout", "TUM RGB-D layout")
    (tmp_path / "empty").mkdir()
    status, _, err = _run(["reconstruct", str(tmp_path / "empty"), "--out",
                           str(tmp_path / "o")], capsys)
    _one_line_error(status, err, "is a directory with no posed sequence")


def test_world_needs_a_sequence_and_input_format_needs_a_file(
        tmp_path: Path, capsys: pytest.CaptureFixture[str]) -> None:
    cloud = tmp_path / "room.xyz"
    cloud.write_text("0 0 0\n1 0 0\n0 1 0\n")
    status, _, err = _run(["reconstruct", str(cloud), "--frame", "world", "--out",
                           str(tmp_path / "o")], capsys)
    _one_line_error(status, err, "--frame world needs a posed sequence")
    status, _, err = _run(["sample", "--frame", "world", "--out", str(tmp_path / "o")], capsys)
    _one_line_error(status, err, "--frame world needs a posed sequence")
    folder = write_seven_scenes(tmp_path / "s")
    status, _, err = _run(["reconstruct", str(folder), "--intrinsics", INTRINSICS,
                           "--input-format", "png", "--out", str(tmp_path / "o")], capsys)
    _one_line_error(status, err, "--input-format reads one file")
    assert not (tmp_path / "o").exists()
