"""Every registered exporter, written and read back (issue 4, "Checks that must hold").

Parametrised over the registry (STYLE.md section 6): a new built-in is tested
as soon as it is registered, and must bring a re-reader in
``tests/exporters/rereaders``. Each re-reader parses the bytes with an
independent library; :func:`check_reread` then holds the elements read back
to the solids: same ids in scene order, same classes, geometry within 1 mm,
watertight.
"""

from __future__ import annotations

import io
import json
from collections.abc import Iterator
from typing import Any

import numpy as np
import pytest
from PIL import Image
from plyfile import PlyData

from manhattan_mesh.core.errors import InvalidInput
from manhattan_mesh.core.scene import LABEL_FLOOR, ObliqueWall, Reconstruction
from manhattan_mesh.core.solids import Solids
from manhattan_mesh.exporters import registry
from manhattan_mesh.exporters.base import ExportOptions, export_items, render
from tests.exporters.conftest import check_reread, contract_result
from tests.exporters.rereaders import MODULES, rereader

NAMES = registry.available_names()

OPTIONS = [
    ExportOptions(),
    ExportOptions(frame="aligned"),
    ExportOptions(include="structure"),
    ExportOptions(include="objects", detail="mesh"),
    ExportOptions(frame="aligned", detail="mesh", mtl=False),
]


#: Pictures: their bytes depend on include, detail and the thickness only (never on
#: frame or mtl), and each costs a render, so they are written under the options that
#: change them: everything, and objects alone as detail meshes.
PICTURES = {"floorplan_png", "preview"}
PICTURE_OPTIONS = [OPTIONS[0], OPTIONS[3]]
ROUND_TRIPS = [(name, options) for name in NAMES for options in OPTIONS
               if name not in PICTURES or options in PICTURE_OPTIONS]
CONTRACT_OPTIONS = [ExportOptions(), ExportOptions(frame="aligned", include="structure")]
CONTRACT_TRIPS = [(name, options) for name in NAMES for options in CONTRACT_OPTIONS
                  if name not in PICTURES or options == CONTRACT_OPTIONS[0]]


@pytest.fixture(autouse=True)
def _fresh_registry() -> Iterator[None]:
    registry.refresh()
    yield
    registry.refresh()


def _export(
    name: str, result: Reconstruction, solids: Solids | None, options: ExportOptions
) -> bytes | None:
    exporter = registry.get_exporter(name)
    if name == "labels_png" and result.labels.ndim != 2:
        # A point cloud has no image: a clear error, never a made-up picture.
        with pytest.raises(InvalidInput, match=r"labels_png needs the \(H, W\) labels"):
            render(exporter, result, options, solids)
        return None
    if name == "frame_labels" and result.frame_labels is None:
        # Only a posed sequence has labels per frame (tests/exporters/test_sequence_exports.py).
        with pytest.raises(InvalidInput, match="frame_labels needs the per-frame labels"):
            render(exporter, result, options, solids)
        return None
    return render(exporter, result, options, solids)


def test_every_builtin_has_a_rereader() -> None:
    assert set(registry.BUILTIN_EXPORTERS) == set(MODULES)


def _case(name: str, options: ExportOptions) -> Any:
    """``(name, options)`` as a test case; IFC with detail meshes is slow (IfcOpenShell writes
    and parses the room's 74,000 triangles as text in about 10 s), so it runs with -m slow
    (tests/exporters/test_ifc.py writes the depth frame's detail meshes in every run)."""
    slow = name == "ifc" and options.detail == "mesh"
    return pytest.param(name, options, id=f"{name}-{options!r}",
                        marks=[pytest.mark.slow] if slow else [])


@pytest.mark.parametrize(("name", "options"), [_case(n, o) for n, o in ROUND_TRIPS])
def test_round_trip(
    name: str, options: ExportOptions, pipeline_case: tuple[Reconstruction, Solids]
) -> None:
    result, solids = pipeline_case
    data = _export(name, result, solids, options)
    if data is None:
        return
    assert isinstance(data, bytes) and data, "an export must be non-empty bytes"
    assert _export(name, result, solids, options) == data, "bytes must be deterministic"
    if name not in MODULES:
        return  # a plugin: the project has no re-reader for its format
    found = rereader(name)(data, result, solids, options)
    if found:
        check_reread(found, result, solids, options)


@pytest.mark.parametrize("name", NAMES)
def test_hand_built_scenes_export(name: str, reconstruction: Reconstruction) -> None:
    """The small hand-made results of tests/conftest.py (a depth map and a cloud) export too."""
    data = _export(name, reconstruction, None, ExportOptions())
    assert data is None or data


@pytest.mark.parametrize("name", NAMES)
def test_export_does_not_change_the_input(
    name: str, pipeline_case: tuple[Reconstruction, Solids]
) -> None:
    result, solids = pipeline_case
    labels = result.labels.copy()
    _export(name, result, solids, ExportOptions())
    np.testing.assert_array_equal(result.labels, labels)


def test_floor_top_lies_on_the_floor_points(pipeline_case: tuple[Reconstruction, Solids]) -> None:
    """In the input frame the floor solid's top face overlays the floor samples."""
    result, solids = pipeline_case
    floor = next(i for i in export_items(result, solids, ExportOptions()) if i.id == "floor")
    up = result.scene.frame.up_input
    points = result.points_input.reshape(-1, 3)[result.labels.ravel() == LABEL_FLOOR]
    top = float((floor.vertices @ up).max())
    heights = points @ up
    assert np.median(np.abs(heights - top)) < 0.01
    # ... and that top face is flat and covers the footprint where the samples are.
    on_top = np.abs(floor.vertices @ up - top) < 1e-9
    assert on_top.sum() >= 4


# --- the contract's added fields: oblique walls, no walls, an inferred floor ------------------


@pytest.mark.parametrize(("name", "options"), CONTRACT_TRIPS,
                         ids=[f"{n}-{o!r}" for n, o in CONTRACT_TRIPS])
def test_contract_scenes_round_trip(
    name: str, options: ExportOptions, contract_case: tuple[Reconstruction, Solids]
) -> None:
    """A room with an oblique wall, a frame with no walls, an inferred floor: every format."""
    result, solids = contract_case
    data = _export(name, result, solids, options)
    if data is None:
        return  # frame_labels, refused as _export expects: these are no sequences
    assert data, "an export must be non-empty bytes"
    assert _export(name, result, solids, options) == data, "bytes must be deterministic"
    if name not in MODULES:
        return
    found = rereader(name)(data, result, solids, options)
    if not found:
        return
    check_reread(found, result, solids, options)
    for element in result.scene.oblique_walls:
        meta = found[element.id].metadata
        assert found[element.id].label == "wall" and meta["kind"] == "wall"
        np.testing.assert_allclose(meta["normal"], element.normal, atol=1e-9)
        assert meta["angle_deg"] == pytest.approx(element.angle_deg, abs=1e-6)
        assert meta["confidence"] == pytest.approx(element.observed_fraction, abs=1e-12)
        assert meta["observed"] is True and list(meta["inferred"]) == []
    if not result.scene.walls and options.include != "objects":
        assert [k for k in found if k.startswith("wall")] == []
        assert "floor" in found


def _floor_metadata(name: str, data: bytes, result: Reconstruction, solids: Solids,
                    options: ExportOptions) -> dict[str, Any] | None:
    """What format ``name`` says of the floor, read back; None for formats with no such place."""
    found = rereader(name)(data, result, solids, options)
    if found:
        return found["floor"].metadata
    if name == "json":
        floor: dict[str, Any] = json.loads(data)["floor"]
        return floor
    if name == "scenegraph":
        node: dict[str, Any] = next(n for n in json.loads(data)["nodes"] if n["id"] == "floor")
        return {**node, "inferred_from": node["attributes"]["inferred_from"]}
    if name == "ply":
        comments = PlyData.read(io.BytesIO(data)).comments
        assert "element 0 floor" in comments, "the legend names the floor"
    if name == "labels_png":
        legend = json.loads(Image.open(io.BytesIO(data)).info["manhattan-mesh:legend"])
        assert legend["elements"][0] == "floor"
    return None


@pytest.mark.parametrize("name", NAMES)
def test_an_inferred_floor_is_marked_inferred(name: str) -> None:
    """A floor whose height was inferred (from the objects) says so in every format's metadata."""
    result, solids = contract_result("inferred_floor")
    assert not result.scene.floor.observed and result.scene.floor.inferred_from == "objects"
    options = ExportOptions()
    data = _export(name, result, solids, options)
    if name == "frame_labels":
        return  # a sequence's per-frame labels: no floor metadata, and this is no sequence
    assert data
    if name not in MODULES:
        return  # a plugin: no re-reader
    floor = _floor_metadata(name, data, result, solids, options)
    if name in ("labels", "labels_png", "ply", "nav2", "floorplan", "floorplan_png", "preview"):
        assert floor is None  # per-sample formats, the 2-D map and pictures: no element metadata
        return
    assert floor is not None, f"{name} carries no metadata for the floor"
    assert floor["observed"] is False
    assert floor["inferred_from"] == "objects"
    if name != "json":
        assert list(floor["inferred"]) == ["all"]
        assert floor["confidence"] == pytest.approx(result.scene.floor.observed_fraction)


def test_an_observed_floor_is_marked_observed() -> None:
    """The counterpart: an observed floor is observed, nothing inferred, inferred_from null."""
    result, solids = contract_result("oblique")
    options = ExportOptions()
    for name in ("glb", "usda", "obj"):
        floor = rereader(name)(_export(name, result, solids, options), result, solids, options)
        meta = floor["floor"].metadata
        assert meta["observed"] is True and list(meta["inferred"]) == []
        # USD has no null, so customData leaves the key out.
        assert meta.get("inferred_from") is None
        assert ("inferred_from" in meta) is (name != "usda")


def test_oblique_walls_are_elements_between_walls_and_objects() -> None:
    result, solids = contract_result("oblique")
    ids = [item.id for item in export_items(result, solids, ExportOptions())]
    scene = result.scene
    assert ids == [e.id for e in scene.elements]
    k = ids.index("oblique_wall_0")
    assert ids[k - 1] == scene.walls[-1].id and ids[k + 1] == scene.objects[0].id
    assert isinstance(scene.elements[k], ObliqueWall)
    assert scene.first_object_index == k + 1
