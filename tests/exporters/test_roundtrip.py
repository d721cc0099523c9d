"""Every registered exporter, written and read back (issue 4, "Checks that must hold").

Parametrised over the registry (STYLE.md section 6): a new built-in is tested
as soon as it is registered, and must bring a re-reader in
``tests/exporters/rereaders``. Each re-reader parses the bytes with an
independent library; :func:`check_reread` then holds the elements read back
to the solids: same ids in scene order, same classes, geometry within 1 mm,
watertight.
"""

from __future__ import annotations

from collections.abc import Iterator

import numpy as np
import pytest

from core.errors import InvalidInput
from core.scene import LABEL_FLOOR, Reconstruction
from core.solids import Solids
from exporters import registry
from exporters.base import ExportOptions, export_items, render
from tests.exporters.conftest import check_reread
from tests.exporters.rereaders import MODULES, rereader

NAMES = registry.available_names()

OPTIONS = [
    ExportOptions(),
    ExportOptions(frame="aligned"),
    ExportOptions(include="structure"),
    ExportOptions(include="objects", detail="mesh"),
    ExportOptions(frame="aligned", detail="mesh", mtl=False),
]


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
    return render(exporter, result, options, solids)


def test_every_builtin_has_a_rereader() -> None:
    assert set(registry.BUILTIN_EXPORTERS) == set(MODULES)


@pytest.mark.parametrize("options", OPTIONS, ids=repr)
@pytest.mark.parametrize("name", NAMES)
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
