"""The exporter registry, and the contract every registered exporter must keep.

The contract tests are parametrised over the registry (STYLE.md section 6), so
a new exporter is tested as soon as it is registered; it only needs a
re-reader in ``REREADERS``.
"""

from __future__ import annotations

import logging
import subprocess
import sys
import types
from collections.abc import Callable, Iterator
from importlib.metadata import EntryPoint
from typing import ClassVar

import pytest

from manhattan_mesh.core.errors import InvalidInput, UnknownExporter
from manhattan_mesh.core.scene import Reconstruction
from manhattan_mesh.core.solids import Solids
from manhattan_mesh.exporters import registry
from manhattan_mesh.exporters.base import ExportOptions, file_name, media_type
from manhattan_mesh.exporters.registry import ENTRY_POINT_GROUP, ExporterPluginWarning

NAMES = registry.available_names()

@pytest.fixture(autouse=True)
def _fresh_registry() -> Iterator[None]:
    registry.refresh()
    yield
    registry.refresh()


# --- the contract of every registered exporter ----------------------------------------


#: What each built-in says of itself (issue 4).
BUILTIN_TYPES = {
    "floorplan": ("image/svg+xml", ".svg"),
    "floorplan_png": ("image/png", ".png"),
    "frame_labels": ("application/octet-stream", ".npz"),
    "glb": ("model/gltf-binary", ".glb"),
    "gltf": ("model/gltf+json", ".gltf"),
    "ifc": ("application/x-step", ".ifc"),
    "json": ("application/json", ".json"),
    "labels": ("application/octet-stream", ".npy"),
    "labels_png": ("image/png", ".png"),
    "nav2": ("application/zip", ".nav2.zip"),
    "obj": ("application/zip", ".obj.zip"),
    "ply": ("application/x-ply", ".ply"),
    "rosbag": ("application/vnd.mcap", ".mcap"),
    "scenegraph": ("application/json", ".graph.json"),
    "preview": ("image/png", ".png"),
    "usda": ("model/vnd.usda", ".usda"),
    "usdc": ("model/vnd.usd", ".usdc"),
    "usdz": ("model/vnd.usdz+zip", ".usdz"),
}


def test_builtins_are_registered() -> None:
    infos = {info.name: info for info in registry.list_exporters()}
    assert set(BUILTIN_TYPES) == set(registry.BUILTIN_EXPORTERS) <= set(infos)
    for name, types_ in BUILTIN_TYPES.items():
        assert (infos[name].media_type, infos[name].suffix) == types_, name
        assert infos[name].origin == "builtin"


def test_installed_plugin_is_found_through_its_entry_point() -> None:
    """tests/plugins' dist-info is a real distribution: no monkeypatching here."""
    infos = {info.name: info for info in registry.list_exporters()}
    assert infos["stl"].origin == "plugin (mm-stl-plugin 0.1)"
    assert (infos["stl"].media_type, infos["stl"].suffix) == ("model/stl", ".stl")


def test_obj_without_mtl_is_a_plain_obj() -> None:
    obj = registry.get_exporter("obj")
    assert file_name(obj, ExportOptions(mtl=False)) == "scene.obj"
    assert media_type(obj, ExportOptions(mtl=False)) == "model/obj"
    assert file_name(obj) == "scene.obj.zip"
    assert file_name(registry.get_exporter("labels_png")) == "labels.png"
    assert file_name(registry.get_exporter("frame_labels")) == "labels.npz"
    assert file_name(registry.get_exporter("nav2")) == "map.nav2.zip"
    assert file_name(registry.get_exporter("rosbag")) == "scene.mcap"
    assert file_name(registry.get_exporter("scenegraph")) == "scene.graph.json"
    assert file_name(registry.get_exporter("ifc")) == "scene.ifc"
    assert file_name(registry.get_exporter("floorplan")) == "floorplan.svg"
    assert file_name(registry.get_exporter("floorplan_png")) == "floorplan.png"
    assert file_name(registry.get_exporter("preview")) == "preview.png"


@pytest.mark.parametrize("name", NAMES)
def test_exporter_describes_itself(name: str) -> None:
    exporter = registry.get_exporter(name)
    assert exporter.name == name == name.lower()
    assert exporter.suffix.startswith(".") and len(exporter.suffix) > 1
    assert "/" in exporter.media_type


# --- options and look-up --------------------------------------------------------------


@pytest.mark.parametrize(
    ("field", "value"),
    [("frame", "camera"), ("include", "all"), ("detail", "voxels"), ("mtl", "no"),
     ("wall_thickness", 0.0), ("wall_thickness", 2.0), ("wall_thickness", "0.1")],
)
def test_export_options_are_validated(field: str, value: object) -> None:
    with pytest.raises(InvalidInput, match=f"export option {field} must be"):
        ExportOptions(**{field: value})  # type: ignore[arg-type]


def test_unknown_exporter_lists_the_available_ones() -> None:
    expected = (
        "unknown export format 'step'; available: floorplan, floorplan_png, frame_labels, glb, "
        "gltf, ifc, json, labels, labels_png, nav2, obj, ply, preview, rosbag, scenegraph, stl, "
        "usda, usdc, usdz"
    )
    with pytest.raises(UnknownExporter, match=expected):
        registry.get_exporter("step")


def test_lookup_ignores_case() -> None:
    assert registry.get_exporter(" JSON ").name == "json"


def test_builtins_are_imported_lazily() -> None:
    probe = (
        "import sys, manhattan_mesh.exporters.registry as r; r.available_names(); "
        "print(' '.join(m for m in sys.modules if m.startswith('manhattan_mesh.exporters')))"
    )
    loaded = set(subprocess.check_output([sys.executable, "-c", probe], text=True).split())
    assert "manhattan_mesh.exporters.registry" in loaded
    assert not loaded & {"manhattan_mesh.exporters.json", "manhattan_mesh.exporters.labels"}


# --- plugins through entry points -----------------------------------------------------


class StlExporter:
    name: ClassVar[str] = "stl"
    media_type: ClassVar[str] = "model/stl"
    suffix: ClassVar[str] = ".stl"

    def export(
        self, result: Reconstruction, solids: Solids, options: ExportOptions
    ) -> bytes:
        return b"solid scene\nendsolid scene\n"


class ClashingJsonExporter(StlExporter):
    name: ClassVar[str] = "json"


class MisnamedExporter(StlExporter):
    name: ClassVar[str] = "something_else"


class NoMediaType:
    name: ClassVar[str] = "nomedia"
    suffix: ClassVar[str] = ".bin"

    def export(
        self, result: Reconstruction, solids: Solids, options: ExportOptions
    ) -> bytes:
        return b"x"


@pytest.fixture
def plugins(monkeypatch: pytest.MonkeyPatch) -> Callable[..., None]:
    """Install fake entry points: ``plugins(name="module_attr", ...)``."""
    module = types.ModuleType("fake_manhattan_plugin")
    for cls in (StlExporter, ClashingJsonExporter, MisnamedExporter, NoMediaType):
        setattr(module, cls.__name__, cls)
    monkeypatch.setitem(sys.modules, module.__name__, module)

    def install(*pairs: tuple[str, str]) -> None:
        points = [EntryPoint(name, value, ENTRY_POINT_GROUP) for name, value in pairs]
        monkeypatch.setattr(registry, "_entry_points", lambda: points)
        registry.refresh()

    return install


def test_plugin_is_registered(plugins: Callable[..., None]) -> None:
    plugins(("stl", "fake_manhattan_plugin:StlExporter"))
    assert registry.available_names() == tuple(sorted([*registry.BUILTIN_EXPORTERS, "stl"]))
    info = {i.name: i for i in registry.list_exporters()}["stl"]
    assert info.origin == "plugin (fake_manhattan_plugin:StlExporter)"
    assert (info.media_type, info.suffix) == ("model/stl", ".stl")
    assert isinstance(registry.get_exporter("stl"), StlExporter)


@pytest.mark.parametrize(
    ("name", "value", "why"),
    [
        ("broken", "no_such_module_for_manhattan:Exporter", "ModuleNotFoundError"),
        ("missing", "fake_manhattan_plugin:NotThere", "AttributeError"),
        ("nomedia", "fake_manhattan_plugin:NoMediaType", "no string attribute 'media_type'"),
        ("mesh", "fake_manhattan_plugin:MisnamedExporter", "not the entry point's name"),
    ],
)
def test_broken_plugin_is_logged_and_skipped(
    plugins: Callable[..., None],
    caplog: pytest.LogCaptureFixture,
    name: str,
    value: str,
    why: str,
) -> None:
    plugins((name, value), ("stl", "fake_manhattan_plugin:StlExporter"))
    with caplog.at_level(logging.WARNING, logger="manhattan_mesh.exporters.registry"):
        with pytest.warns(ExporterPluginWarning, match=why):
            names = registry.available_names()
    assert name not in names
    assert {"json", "labels", "stl"} <= set(names), "the others must still work"
    assert any(why in record.getMessage() for record in caplog.records)
    with pytest.raises(UnknownExporter):
        registry.get_exporter(name)


def test_clash_keeps_the_builtin(plugins: Callable[..., None]) -> None:
    plugins(("json", "fake_manhattan_plugin:ClashingJsonExporter"))
    with pytest.warns(ExporterPluginWarning, match="keeping the built-in"):
        info = {i.name: i for i in registry.list_exporters()}["json"]
    assert info.origin == "builtin"
    assert type(registry.get_exporter("json")).__name__ == "JsonExporter"


def test_duplicate_plugins_keep_the_first(plugins: Callable[..., None]) -> None:
    plugins(
        ("stl", "fake_manhattan_plugin:StlExporter"),
        ("stl", "fake_manhattan_plugin:ZzzLater"),
    )
    with pytest.warns(ExporterPluginWarning, match="keeping the first"):
        assert isinstance(registry.get_exporter("stl"), StlExporter)


def test_discovery_is_cached_until_refresh(monkeypatch: pytest.MonkeyPatch) -> None:
    calls: list[int] = []

    def counting() -> list[EntryPoint]:
        calls.append(1)
        return []

    monkeypatch.setattr(registry, "_entry_points", counting)
    registry.refresh()
    registry.available_names()
    registry.get_exporter("json")
    assert len(calls) == 1
    registry.refresh()
    registry.list_exporters()
    assert len(calls) == 2


def test_installed_plugin_writes_through_the_registry() -> None:
    """The plugin of tests/plugins exports a real scene: binary STL that trimesh reads."""
    import io

    import trimesh

    from manhattan_mesh.exporters.base import render
    from tests.conftest import make_point_reconstruction

    result = make_point_reconstruction()
    data = render(registry.get_exporter("stl"), result, ExportOptions(include="structure"))
    mesh = trimesh.load(io.BytesIO(data), file_type="stl")
    scene = result.scene
    assert len(mesh.faces) > 12 * (1 + len(scene.walls))
    bounds = mesh.bounds
    assert bounds[0][2] == pytest.approx(scene.floor.height - 0.1, abs=1e-5)
