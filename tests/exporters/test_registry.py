"""The exporter registry, and the contract every registered exporter must keep.

The contract tests are parametrised over the registry (STYLE.md section 6), so
a new exporter is tested as soon as it is registered; it only needs a
re-reader in ``REREADERS``.
"""

from __future__ import annotations

import io
import json
import logging
import subprocess
import sys
import types
from collections.abc import Callable, Iterator
from importlib.metadata import EntryPoint
from typing import ClassVar

import numpy as np
import pytest

from core.contract import scene_from_dict, validate_scene_dict
from core.errors import InvalidInput, UnknownExporter
from core.scene import Reconstruction
from exporters import registry
from exporters.base import ExportOptions
from exporters.registry import ENTRY_POINT_GROUP, ExporterPluginWarning


def _reread_json(data: bytes, result: Reconstruction) -> None:
    document = json.loads(data.decode("utf-8"))
    validate_scene_dict(document)
    assert scene_from_dict(document) == result.scene


def _reread_npy(data: bytes, result: Reconstruction) -> None:
    labels = np.load(io.BytesIO(data), allow_pickle=False)
    assert labels.dtype == np.uint8
    assert labels.shape == result.labels.shape
    np.testing.assert_array_equal(labels, result.labels)


#: How to read each format back, by suffix: parse the bytes, compare with the input.
REREADERS: dict[str, Callable[[bytes, Reconstruction], None]] = {
    ".json": _reread_json,
    ".npy": _reread_npy,
}

NAMES = registry.available_names()

OPTIONS = [
    ExportOptions(),
    ExportOptions(frame="aligned"),
    ExportOptions(include="structure"),
    ExportOptions(include="objects", detail="mesh"),
]


@pytest.fixture(autouse=True)
def _fresh_registry() -> Iterator[None]:
    registry.refresh()
    yield
    registry.refresh()


# --- the contract of every registered exporter ----------------------------------------


def test_builtins_are_registered() -> None:
    infos = {info.name: info for info in registry.list_exporters()}
    assert {"json", "labels"} <= set(infos)
    assert infos["json"].origin == infos["labels"].origin == "builtin"
    assert infos["labels"].suffix == ".npy"
    assert infos["json"].media_type == "application/json"


@pytest.mark.parametrize("name", NAMES)
def test_exporter_describes_itself(name: str) -> None:
    exporter = registry.get_exporter(name)
    assert exporter.name == name == name.lower()
    assert exporter.suffix.startswith(".") and len(exporter.suffix) > 1
    assert "/" in exporter.media_type


@pytest.mark.parametrize("options", OPTIONS, ids=repr)
@pytest.mark.parametrize("name", NAMES)
def test_exporter_contract(
    name: str, options: ExportOptions, reconstruction: Reconstruction
) -> None:
    exporter = registry.get_exporter(name)
    data = exporter.export(reconstruction, options)
    assert isinstance(data, bytes) and data, "an export must be non-empty bytes"
    assert exporter.export(reconstruction, options) == data, "bytes must be deterministic"
    assert registry.get_exporter(name).export(reconstruction, options) == data
    reread = REREADERS.get(exporter.suffix)
    assert reread is not None, f"add a re-reader for {exporter.suffix} to REREADERS"
    reread(data, reconstruction)


@pytest.mark.parametrize("name", NAMES)
def test_export_does_not_change_the_input(name: str, reconstruction: Reconstruction) -> None:
    labels = reconstruction.labels.copy()
    registry.get_exporter(name).export(reconstruction, ExportOptions())
    np.testing.assert_array_equal(reconstruction.labels, labels)


# --- options and look-up --------------------------------------------------------------


@pytest.mark.parametrize(
    ("field", "value"), [("frame", "camera"), ("include", "all"), ("detail", "voxels")]
)
def test_export_options_are_validated(field: str, value: str) -> None:
    with pytest.raises(InvalidInput, match=f"export option {field} must be one of"):
        ExportOptions(**{field: value})  # type: ignore[arg-type]


def test_unknown_exporter_lists_the_available_ones() -> None:
    expected = "unknown export format 'stl'; available: json, labels"
    with pytest.raises(UnknownExporter, match=expected):
        registry.get_exporter("stl")


def test_lookup_ignores_case() -> None:
    assert registry.get_exporter(" JSON ").name == "json"


def test_builtins_are_imported_lazily() -> None:
    probe = (
        "import sys, exporters.registry as r; r.available_names(); "
        "print(' '.join(m for m in sys.modules if m.startswith('exporters')))"
    )
    loaded = set(subprocess.check_output([sys.executable, "-c", probe], text=True).split())
    assert "exporters.registry" in loaded
    assert not loaded & {"exporters.json", "exporters.labels"}


# --- plugins through entry points -----------------------------------------------------


class PlyExporter:
    name: ClassVar[str] = "ply"
    media_type: ClassVar[str] = "application/x-ply"
    suffix: ClassVar[str] = ".ply"

    def export(self, result: Reconstruction, options: ExportOptions) -> bytes:
        return b"ply\nformat ascii 1.0\nend_header\n"


class ClashingJsonExporter(PlyExporter):
    name: ClassVar[str] = "json"


class MisnamedExporter(PlyExporter):
    name: ClassVar[str] = "something_else"


class NoMediaType:
    name: ClassVar[str] = "nomedia"
    suffix: ClassVar[str] = ".bin"

    def export(self, result: Reconstruction, options: ExportOptions) -> bytes:
        return b"x"


@pytest.fixture
def plugins(monkeypatch: pytest.MonkeyPatch) -> Callable[..., None]:
    """Install fake entry points: ``plugins(name="module_attr", ...)``."""
    module = types.ModuleType("fake_manhattan_plugin")
    for cls in (PlyExporter, ClashingJsonExporter, MisnamedExporter, NoMediaType):
        setattr(module, cls.__name__, cls)
    monkeypatch.setitem(sys.modules, module.__name__, module)

    def install(*pairs: tuple[str, str]) -> None:
        points = [EntryPoint(name, value, ENTRY_POINT_GROUP) for name, value in pairs]
        monkeypatch.setattr(registry, "_entry_points", lambda: points)
        registry.refresh()

    return install


def test_plugin_is_registered(plugins: Callable[..., None]) -> None:
    plugins(("ply", "fake_manhattan_plugin:PlyExporter"))
    assert registry.available_names() == ("json", "labels", "ply")
    info = {i.name: i for i in registry.list_exporters()}["ply"]
    assert info.origin == "plugin (fake_manhattan_plugin:PlyExporter)"
    assert (info.media_type, info.suffix) == ("application/x-ply", ".ply")
    assert isinstance(registry.get_exporter("ply"), PlyExporter)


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
    plugins((name, value), ("ply", "fake_manhattan_plugin:PlyExporter"))
    with caplog.at_level(logging.WARNING, logger="exporters.registry"):
        with pytest.warns(ExporterPluginWarning, match=why):
            names = registry.available_names()
    assert name not in names
    assert {"json", "labels", "ply"} <= set(names), "the others must still work"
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
        ("ply", "fake_manhattan_plugin:PlyExporter"),
        ("ply", "fake_manhattan_plugin:ZzzLater"),
    )
    with pytest.warns(ExporterPluginWarning, match="keeping the first"):
        assert isinstance(registry.get_exporter("ply"), PlyExporter)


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
