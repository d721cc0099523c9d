"""Exports of a posed sequence's map: ``frame=world`` (its input frame, the default for a
sequence, refused for anything else) and the per-frame labels, ``labels.npz``."""

from __future__ import annotations

import dataclasses
import io
import json
import zipfile

import numpy as np
import pytest
from plyfile import PlyData

from manhattan_mesh.core.errors import InvalidInput
from manhattan_mesh.core.scene import LABEL_FLOOR, LABEL_WALL, Reconstruction, SequenceInfo
from manhattan_mesh.core.solids import build_solids
from manhattan_mesh.exporters import registry
from manhattan_mesh.exporters.base import (
    ExportOptions,
    default_frame,
    export_items,
    render,
    scene_metadata,
)
from manhattan_mesh.exporters.labels import NPZ_DATE
from manhattan_mesh.exporters.scenegraph import validate_graph_dict
from tests.conftest import make_depth_reconstruction, make_point_reconstruction
from tests.exporters.rereaders import rereader

FRAMES = ("frame-000151", "frame-000152", "frame-000160")


def _frame_codes(k: int) -> np.ndarray:
    codes = np.full((6, 8), LABEL_WALL, dtype=np.uint8)
    codes[3 + k % 2 :, :] = LABEL_FLOOR
    codes[0, k] = 0
    return codes


def sequence_result(frames: tuple[str, ...] = FRAMES) -> Reconstruction:
    """The hand-built cloud result as the map of a posed sequence, labels per frame."""
    cloud = make_point_reconstruction()
    info = dataclasses.replace(cloud.scene.input, source="kitchen", sequence=SequenceInfo(
        frames=len(frames), layout="7scenes", names=frames))
    return dataclasses.replace(cloud, scene=dataclasses.replace(cloud.scene, input=info),
                               frame_labels={f: _frame_codes(k) for k, f in enumerate(frames)})


def test_world_is_the_default_frame_of_a_sequence_only() -> None:
    assert default_frame(sequence_result()) == "world"
    assert default_frame(make_point_reconstruction()) == "input"
    assert default_frame(make_depth_reconstruction()) == "input"


def test_world_gives_a_sequence_the_vertices_of_its_input_frame() -> None:
    result = sequence_result()
    solids = build_solids(result)
    world = export_items(result, solids, ExportOptions(frame="world"))
    given = export_items(result, solids, ExportOptions(frame="input"))
    assert [i.id for i in world] == [i.id for i in given]
    for a, b in zip(world, given, strict=True):
        np.testing.assert_array_equal(a.vertices, b.vertices)
    # The metadata names the frame; the up is R's row 2 there, as in the input frame.
    meta = scene_metadata(result, solids, ExportOptions(frame="world"))
    assert meta["frame"] == "world"
    assert meta["up"] == scene_metadata(result, solids, ExportOptions())["up"]


@pytest.mark.parametrize("name", ["glb", "obj", "usda", "ply", "scenegraph"])
def test_a_sequence_exports_in_world_as_in_input(name: str) -> None:
    result = sequence_result()
    solids = build_solids(result)
    exporter = registry.get_exporter(name)
    world = ExportOptions(frame="world")
    data = render(exporter, result, world, solids)
    found = rereader(name)(data, result, solids, world)
    expected = rereader(name)(render(exporter, result, ExportOptions(), solids), result,
                              solids, ExportOptions())
    assert set(found) == set(expected)
    for element, reread in found.items():
        np.testing.assert_allclose(reread.vertices, expected[element].vertices, atol=1e-9)
    if name == "scenegraph":
        graph = json.loads(data)
        validate_graph_dict(graph)
        assert graph["frame"]["name"] == "world"
    if name == "ply":
        assert "frame world" in PlyData.read(io.BytesIO(data)).comments


@pytest.mark.parametrize("make", [make_point_reconstruction, make_depth_reconstruction])
@pytest.mark.parametrize("name", ["glb", "json", "labels"])
def test_world_is_refused_without_a_sequence(make: object, name: str) -> None:
    result = make()  # type: ignore[operator]
    with pytest.raises(InvalidInput, match="frame=world needs a posed sequence"):
        render(registry.get_exporter(name), result, ExportOptions(frame="world"))
    with pytest.raises(InvalidInput, match="frame=world needs a posed sequence"):
        export_items(result, build_solids(result), ExportOptions(frame="world"))


def test_frame_labels_is_one_npz_of_every_frame_in_order() -> None:
    result = sequence_result()
    data = render(registry.get_exporter("frame_labels"), result, ExportOptions())
    with np.load(io.BytesIO(data), allow_pickle=False) as frames:
        assert list(frames) == list(FRAMES)
        for k, frame in enumerate(FRAMES):
            assert frames[frame].dtype == np.uint8 and frames[frame].shape == (6, 8)
            np.testing.assert_array_equal(frames[frame], _frame_codes(k))
    rereader("frame_labels")(data, result, build_solids(result), ExportOptions())
    # Deterministic: no clock in the entries, and the options change nothing.
    assert {i.date_time for i in zipfile.ZipFile(io.BytesIO(data)).infolist()} == {NPZ_DATE}
    assert render(registry.get_exporter("frame_labels"), result,
                  ExportOptions(frame="aligned", include="structure")) == data


def test_a_tum_timestamp_names_its_frame_in_the_npz() -> None:
    result = sequence_result(("1305031102.160407", "1305031102.194330"))
    data = render(registry.get_exporter("frame_labels"), result, ExportOptions())
    with np.load(io.BytesIO(data)) as frames:
        assert list(frames) == ["1305031102.160407", "1305031102.194330"]


def test_frame_labels_of_one_frame_or_one_cloud_points_to_labels() -> None:
    for result in (make_point_reconstruction(), make_depth_reconstruction()):
        with pytest.raises(InvalidInput, match=r"posed sequence.*export 'labels'"):
            render(registry.get_exporter("frame_labels"), result, ExportOptions())


def test_frame_labels_are_checked_and_frozen() -> None:
    result = sequence_result()
    assert result.frame_labels is not None
    with pytest.raises(TypeError):
        result.frame_labels["x"] = np.zeros((2, 2), np.uint8)  # type: ignore[index]
    with pytest.raises(ValueError, match="read-only"):
        result.frame_labels[FRAMES[0]][0, 0] = 1
    with pytest.raises(InvalidInput, match=r"frame_labels\['a'\] must be \(H, W\) uint8"):
        dataclasses.replace(result, frame_labels={"a": np.zeros((2, 2), np.int32)})
    with pytest.raises(InvalidInput, match=r"frame_labels\['a'\] must be \(H, W\) uint8"):
        dataclasses.replace(result, frame_labels={"a": np.zeros(4, np.uint8)})
