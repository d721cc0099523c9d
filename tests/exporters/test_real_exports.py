"""Exports of real scenes (``../shared/data/real/``): every element in every format, on the data.

The kitchen frame (7-Scenes, a real Kinect v1) and the robot's 360-degree
room scan (PCL) are reconstructed once; then the mesh formats are written in
the input frame, read back with independent libraries, and held to the
input: the floor solid's top face lies on the floor samples, and the same
element ids are in scene.json, the glTF nodes, the USD prims, the OBJ
groups and the labels legends.
"""

from __future__ import annotations

import io
import json
import re
import zipfile
from pathlib import Path

import numpy as np
import pytest
from PIL import Image
from plyfile import PlyData

from manhattan_mesh.core.pipeline import reconstruct
from manhattan_mesh.core.readers import read_input
from manhattan_mesh.core.scene import LABEL_FLOOR, Reconstruction
from manhattan_mesh.core.solids import Solids, build_solids
from manhattan_mesh.exporters.base import ExportOptions, render
from manhattan_mesh.exporters.registry import get_exporter
from tests.exporters.conftest import check_reread
from tests.exporters.rereaders import rereader

REAL = Path(__file__).resolve().parents[2].parent / "shared" / "data" / "real"

pytestmark = pytest.mark.skipif(not REAL.is_dir(), reason=f"no real data at {REAL}")

MESH_FORMATS = ("glb", "gltf", "usda", "usdc", "usdz", "obj")


@pytest.fixture(scope="module", params=["kitchen", "scan"])
def real_case(request: pytest.FixtureRequest) -> tuple[Reconstruction, Solids]:
    if request.param == "kitchen":
        data = read_input(REAL / "7scenes_redkitchen_frame-000008.depth.png",
                          intrinsics="585,585,320,240", depth_scale=1000.0)
    else:
        data = read_input(REAL / "pcl_room_scan1.pcd")
    result = reconstruct(data)
    return result, build_solids(result, detail=True)


@pytest.mark.parametrize("detail", ["cuboids", "mesh"])
@pytest.mark.parametrize("name", MESH_FORMATS)
def test_real_scene_round_trips(
    name: str, detail: str, real_case: tuple[Reconstruction, Solids]
) -> None:
    result, solids = real_case
    options = ExportOptions(detail=detail)  # type: ignore[arg-type]
    data = render(get_exporter(name), result, options, solids)
    found = rereader(name)(data, result, solids, options)
    check_reread(found, result, solids, options)
    assert len(found) == len(result.scene.elements)


@pytest.mark.parametrize("name", ["glb", "usdz", "obj"])
def test_floor_read_back_lies_on_the_floor_samples(
    name: str, real_case: tuple[Reconstruction, Solids]
) -> None:
    """In the input frame, the top of the floor as read back is on the floor samples (< 1 cm)."""
    result, solids = real_case
    options = ExportOptions()
    floor = rereader(name)(render(get_exporter(name), result, options, solids),
                           result, solids, options)["floor"]
    up = result.scene.frame.up_input
    top = float((floor.vertices @ up).max())
    samples = result.points_input.reshape(-1, 3)[result.labels.ravel() == LABEL_FLOOR]
    assert len(samples) > 1000
    heights = samples @ up
    assert abs(float(np.median(heights)) - top) < 0.01
    assert float(np.percentile(np.abs(heights - top), 90)) < 0.03
    # The top face spans the floor samples' extent along both horizontal axes (within 5 cm).
    r = result.scene.frame.matrix
    floor_xy = (floor.vertices @ r.T)[:, :2]
    samples_xy = (samples @ r.T)[:, :2]
    assert (floor_xy.min(axis=0) <= np.percentile(samples_xy, 1, axis=0) + 0.05).all()
    assert (floor_xy.max(axis=0) >= np.percentile(samples_xy, 99, axis=0) - 0.05).all()


def _ids_in_every_format(result: Reconstruction, solids: Solids) -> dict[str, list[str]]:
    options = ExportOptions()

    def export(name: str) -> bytes:
        return render(get_exporter(name), result, options, solids)

    ids: dict[str, list[str]] = {}
    document = json.loads(export("json"))
    ids["scene.json"] = [document["floor"]["id"]] + (
        [document["ceiling"]["id"]] if document["ceiling"] else []
    ) + [w["id"] for w in document["walls"]] + [o["id"] for o in document["objects"]]
    ids["glTF nodes"] = list(rereader("glb")(export("glb"), result, solids, options))
    ids["USD prims"] = list(rereader("usdz")(export("usdz"), result, solids, options))
    obj = zipfile.ZipFile(io.BytesIO(export("obj"))).read("scene.obj").decode()
    ids["OBJ groups"] = re.findall(r"^g (\S+)$", obj, flags=re.M)
    ply = PlyData.read(io.BytesIO(export("ply")))
    ids["PLY legend"] = [c.split(" ", 2)[2] for c in ply.comments if c.startswith("element ")]
    if result.labels.ndim == 2:
        legend = Image.open(io.BytesIO(export("labels_png"))).info["manhattan-mesh:legend"]
        ids["PNG legend"] = json.loads(legend)["elements"]
    return ids


def test_one_id_per_element_in_every_format(real_case: tuple[Reconstruction, Solids]) -> None:
    result, solids = real_case
    expected = [e.id for e in result.scene.elements]
    for where, ids in _ids_in_every_format(result, solids).items():
        assert ids == expected, where
