"""``POST /v1/reconstructions`` with a zip of a posed depth sequence: fused in the world
frame of its poses, exported there by default, with its labels per frame; ``frame=world``
and ``frame_labels`` refused for every other job."""

from __future__ import annotations

import io
import json
from pathlib import Path
from typing import Any

import numpy as np
import pytest

from manhattan_mesh.core.contract import validate_scene_dict
from tests import sequences as seq
from tests.service.conftest import Api, Upload, assert_problem

#: Four kitchen frames, 12 apart: about a second to fuse.
FRAMES = ["frame-000151", "frame-000163", "frame-000175", "frame-000187"]


@pytest.fixture(scope="session")
def kitchen_seq_upload() -> Upload:
    """Four real kitchen frames zipped in memory under one top folder."""
    return Upload("redkitchen.zip", seq.kitchen_zip(4, step=12, top="redkitchen"),
                  {"camera": "7scenes"})


@pytest.fixture(scope="session")
def sequence_job(api: Api, kitchen_seq_upload: Upload) -> dict[str, Any]:
    response = api.submit(kitchen_seq_upload, headers={"Prefer": "wait=60"})
    assert response.status_code in (201, 202), response.text
    job = api.wait(response.json()["id"], timeout=60)
    assert job["status"] == "succeeded", job
    return job


def _glb_root_extras(data: bytes) -> dict[str, Any]:
    length = int.from_bytes(data[12:16], "little")
    gltf = json.loads(data[20 : 20 + length])
    return next(n["extras"] for n in gltf["nodes"] if "frame" in n.get("extras", {}))


def test_a_zipped_sequence_is_fused_into_one_scene(sequence_job: dict[str, Any]) -> None:
    assert sequence_job["input"]["kind"] == "sequence"
    assert sequence_job["input"]["format"] == "zip"
    scene = sequence_job["scene"]
    validate_scene_dict(scene)
    assert scene["input"]["sequence"] == {"frames": 4, "layout": "7scenes", "names": FRAMES}
    assert scene["frame"]["aligned_from_world"] == scene["frame"]["rotation"]
    assert len(scene["walls"]) >= 2
    assert "frame_labels" in sequence_job["links"]["exports"]


def test_a_sequence_exports_in_the_world_frame_by_default(
        api: Api, sequence_job: dict[str, Any]) -> None:
    base = f"/v1/reconstructions/{sequence_job['id']}/exports/glb"
    default, world, given = (api.get(base), api.get(f"{base}?frame=world"),
                             api.get(f"{base}?frame=input"))
    for response in (default, world, given):
        assert response.status_code == 200, response.text
    assert default.headers["ETag"] == world.headers["ETag"]  # one export, cached once
    assert _glb_root_extras(default.content)["frame"] == "world"
    # The world is the sequence's input frame: the same turn on the root, the same up.
    extras = _glb_root_extras(given.content)
    assert extras["frame"] == "input"
    assert extras["up"] == _glb_root_extras(default.content)["up"]


def test_frame_labels_of_a_sequence_job_are_its_frames(
        api: Api, sequence_job: dict[str, Any]) -> None:
    response = api.get(f"/v1/reconstructions/{sequence_job['id']}/exports/frame_labels")
    assert response.status_code == 200, response.text
    assert response.headers["content-type"] == "application/octet-stream"
    assert response.headers["Content-Disposition"] == 'attachment; filename="labels.npz"'
    with np.load(io.BytesIO(response.content), allow_pickle=False) as frames:
        assert list(frames) == FRAMES
        assert all(frames[f].shape == (480, 640) and frames[f].dtype == np.uint8
                   for f in FRAMES)
    # labels: the fused map's own samples, one code per point (as points.ply has them).
    labels = np.load(io.BytesIO(api.get(
        f"/v1/reconstructions/{sequence_job['id']}/exports/labels").content))
    assert labels.ndim == 1 and labels.dtype == np.uint8


def test_world_and_frame_labels_are_refused_for_one_frame(
        api: Api, depth_job: tuple[Any, dict[str, Any]]) -> None:
    job_id = depth_job[1]["id"]
    response = api.get(f"/v1/reconstructions/{job_id}/exports/glb?frame=world")
    assert_problem(response, 422, "invalid_input", "frame=world needs a posed sequence")
    response = api.get(f"/v1/reconstructions/{job_id}/exports/frame_labels")
    assert_problem(response, 422, "invalid_input", "frame_labels needs", "export 'labels'")


def test_a_sequence_zip_with_a_malformed_pose_is_refused_naming_the_frame(
        api: Api, kitchen_seq_upload: Upload) -> None:
    import zipfile

    source = zipfile.ZipFile(io.BytesIO(kitchen_seq_upload.content))
    buffer = io.BytesIO()
    with zipfile.ZipFile(buffer, "w") as archive:
        for info in source.infolist():
            data = source.read(info)
            if info.filename.endswith("frame-000163.pose.txt"):
                data = b"1 0 0 0\n0 1 0 0\n0 0 1 0\n"
            archive.writestr(info.filename, data)
    response = api.submit(kitchen_seq_upload, content=buffer.getvalue())
    assert_problem(response, 422, "invalid_input", "pose of frame-000163", "16 numbers")
    response = api.submit(kitchen_seq_upload, camera="")
    assert_problem(response, 422, "invalid_input", "7-Scenes sequence", "intrinsics")


def test_the_openapi_document_describes_sequence_uploads(api: Api) -> None:
    document = api.get("/openapi.json").json()
    schemas = document["components"]["schemas"]
    upload = schemas["ReconstructionUpload"]["properties"]["file"]["description"]
    assert "zip of a posed depth sequence" in upload and "TUM RGB-D" in upload
    assert "sequence" in schemas["InputSummary"]["properties"]["kind"]["enum"]
    assert "posed depth sequence" in document["paths"]["/v1/reconstructions"]["post"]["summary"]
    parameters = document["paths"]["/v1/reconstructions/{job_id}/exports/{format}"]["get"][
        "parameters"]
    frame = next(p for p in parameters if p["name"] == "frame")
    assert "world" in json.dumps(frame["schema"])
    assert "SceneSequence" in schemas


def test_a_tum_zip_is_accepted_with_the_tum_preset(idle_api: Api, tmp_path: Path) -> None:
    folder = seq.write_tum(tmp_path / "rgbd_dataset_freiburg1_xyz")
    response = idle_api.post("/v1/reconstructions", files={
        "file": ("fr1_xyz.zip", seq.zip_folder(folder, "rgbd_dataset_freiburg1_xyz"),
                 "application/zip")})
    assert response.status_code == 202, response.text
    summary = response.json()["input"]
    assert (summary["name"], summary["format"], summary["kind"]) == (
        "fr1_xyz.zip", "zip", "sequence")
    # A frame without a pose near it in time is refused at once, naming the frame.
    late = seq.write_tum(tmp_path / "late", depth_times=(1.0, 1.5), pose_times=(1.0, 1.4, 1.6))
    response = idle_api.post("/v1/reconstructions", files={
        "file": ("late.zip", seq.zip_folder(late), "application/zip")})
    assert_problem(response, 422, "invalid_input", "frame 1.500000", "0.02 s")
    assert idle_api.state.store.counts()["queued"] == 1
