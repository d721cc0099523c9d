"""The OpenAPI document as a product surface: valid 3.1, named schemas, and a real client.

Everything is checked on the document a live server serves (``/openapi.json``
of ``manhattan-mesh serve``), not on the app object: what a client generator
downloads is what is tested. The last test generates a Python client with
``openapi-python-client`` and reconstructs a real depth frame through it.
"""

from __future__ import annotations

import argparse
import importlib
import io
import json
import os
import subprocess
import sys
import time
import zipfile
from collections.abc import Iterator
from pathlib import Path
from typing import Any

import httpx
import pytest
from jsonschema import Draft202012Validator
from openapi_spec_validator import validate
from openapi_spec_validator.validation import OpenAPIV31SpecValidator
from referencing import Registry, Resource
from referencing.jsonschema import DRAFT202012

from manhattan_mesh.cli import build_parser
from manhattan_mesh.core.contract import load_schema, scene_to_dict
from manhattan_mesh.core.params import Parameters
from manhattan_mesh.exporters.base import ExportOptions, media_type
from manhattan_mesh.exporters.registry import available_names, get_exporter
from manhattan_mesh.service.forms import READ_FIELDS
from tests.conftest import (
    make_inferred_floor_scene,
    make_no_walls_scene,
    make_oblique_scene,
    make_two_room_scene,
)
from tests.service._live import (
    KITCHEN,
    KITCHEN_FIELDS,
    REAL,
    LiveServer,
    live_server,
    upload,
    wait_for_job,
)

pytestmark = pytest.mark.skipif(not REAL.is_dir(), reason=f"no real data at {REAL}")

#: Where the served document is registered for ``$ref`` resolution.
DOCUMENT_URI = "urn:manhattan-mesh:openapi"
SCHEMAS = "#/components/schemas/"
JSON_MEDIA_TYPES = ("application/json", "application/problem+json")
#: Components that need not carry examples of their own: the contract's parts
#: (the Scene is the contract, documented in its own schema) and the upload form.
WITHOUT_EXAMPLES_PREFIX = "Scene"
#: The package name of the generated client (its folder under a tmp dir).
CLIENT_PACKAGE = "manhattan_mesh_client"
#: The generator of the project's environment.
GENERATOR = Path(sys.executable).with_name("openapi-python-client")
MIN_EXPORT_BYTES = 1024


@pytest.fixture(scope="module")
def server(tmp_path_factory: pytest.TempPathFactory) -> Iterator[LiveServer]:
    with live_server(tmp_path_factory.mktemp("openapi") / "data", workers=1) as live:
        yield live


@pytest.fixture(scope="module")
def served(server: LiveServer) -> bytes:
    """The bytes of /openapi.json, as a generator downloads them."""
    with server.client() as client:
        response = client.get("/openapi.json")
    assert response.status_code == 200
    assert response.headers["content-type"] == "application/json"
    return response.content


@pytest.fixture(scope="module")
def document(served: bytes) -> dict[str, Any]:
    loaded: dict[str, Any] = json.loads(served)
    return loaded


@pytest.fixture(scope="module")
def schemas(document: dict[str, Any]) -> dict[str, Any]:
    found: dict[str, Any] = document["components"]["schemas"]
    return found


@pytest.fixture(scope="module")
def finished_job(server: LiveServer) -> dict[str, Any]:
    """A job of the real kitchen frame that has succeeded."""
    with server.client() as client:
        response = upload(client, KITCHEN, KITCHEN_FIELDS, headers={"Prefer": "wait=60"})
        assert response.status_code in (201, 202), response.text
        job = wait_for_job(client, response.json()["id"])
    assert job["status"] == "succeeded", job["error"]
    return job


def validator_for(document: dict[str, Any], component: str) -> Draft202012Validator:
    """A JSON Schema validator of one component, its ``#/components/...`` refs resolved."""
    registry: Registry[Any] = Registry().with_resource(
        DOCUMENT_URI, Resource.from_contents(document, default_specification=DRAFT202012))
    return Draft202012Validator({"$ref": f"{DOCUMENT_URI}{SCHEMAS}{component}"},
                                registry=registry)


def operations(document: dict[str, Any]) -> Iterator[tuple[str, str, dict[str, Any]]]:
    for path, items in document["paths"].items():
        for method, operation in items.items():
            yield path, method, operation


def operation(document: dict[str, Any], operation_id: str) -> dict[str, Any]:
    for _, _, found in operations(document):
        if found["operationId"] == operation_id:
            return found
    raise AssertionError(f"no operation {operation_id}")


def _is_download(schema: dict[str, Any]) -> bool:
    return schema == {"type": "string", "format": "binary"}


def _is_named(schema: dict[str, Any]) -> bool:
    """A ``$ref`` to a component, or an array of them."""
    if schema.get("type") == "array":
        return _is_named(schema.get("items", {}))
    return str(schema.get("$ref", "")).startswith(SCHEMAS)


# --- the document --------------------------------------------------------------------


def test_document_is_valid_openapi_3_1(document: dict[str, Any]) -> None:
    assert document["openapi"].startswith("3.1.")
    validate(document, cls=OpenAPIV31SpecValidator)
    for schema in document["components"]["schemas"].values():
        Draft202012Validator.check_schema(schema)


def test_operation_ids_are_the_route_names(document: dict[str, Any]) -> None:
    ids = sorted(op["operationId"] for _, _, op in operations(document))
    assert ids == sorted([
        "create_reconstruction", "list_reconstructions", "get_reconstruction",
        "delete_reconstruction", "get_export", "get_viewer", "get_formats", "get_cameras",
        "healthz", "readyz", "metrics",
        "create_map", "list_maps", "get_map", "delete_map", "append_map_frame",
        "get_map_export",
    ])


def test_every_json_body_has_a_named_schema(document: dict[str, Any]) -> None:
    schemas = document["components"]["schemas"]
    for path, method, op in operations(document):
        bodies = list(op.get("responses", {}).items())
        if "requestBody" in op:
            bodies.append(("request", op["requestBody"]))
        for status, body in bodies:
            for media, content in body.get("content", {}).items():
                if media not in JSON_MEDIA_TYPES or _is_download(content["schema"]):
                    continue  # the json export is a file (scene.json) like any other
                where = f"{method.upper()} {path} {status} {media}"
                assert _is_named(content["schema"]), where
                ref = content["schema"].get("$ref") or content["schema"]["items"]["$ref"]
                assert ref.removeprefix(SCHEMAS) in schemas, where
            if status not in ("request", "200", "201", "202", "204", "304"):
                assert "application/problem+json" in body.get("content", {}) or (
                    path == "/readyz" and status == "503"), f"{method} {path} {status}"
    assert "HTTPValidationError" not in schemas and "ValidationError" not in schemas


def test_upload_is_multipart_with_the_cli_options_and_every_parameter(
        document: dict[str, Any], schemas: dict[str, Any]) -> None:
    body = operation(document, "create_reconstruction")["requestBody"]
    assert body["required"] is True
    assert list(body["content"]) == ["multipart/form-data"]
    form = body["content"]["multipart/form-data"]
    assert form["schema"] == {"$ref": f"{SCHEMAS}ReconstructionUpload"}
    assert form["encoding"]["file"]["contentType"] == "application/octet-stream"

    upload_schema = schemas["ReconstructionUpload"]
    properties = upload_schema["properties"]
    assert upload_schema["required"] == ["file"]
    assert properties["file"] == {**properties["file"], "type": "string", "format": "binary"}
    # The reading options are named like the command line's options (their dests).
    cli = _subcommand(build_parser(), "reconstruct")
    cli_dests = {action.dest for action in cli._actions}
    for name in (*READ_FIELDS, "gravity"):
        assert name in cli_dests, name
        assert name in properties, name
    assert "params" in properties
    for name in Parameters.names():
        assert name in properties, name
        assert properties[name]["type"] in ("integer", "number")
        assert properties[name]["default"] == getattr(Parameters(), name)
        assert properties[name]["description"]
    assert set(properties) == {"file", *READ_FIELDS, "gravity", "params", *Parameters.names()}


def test_maps_are_documented(document: dict[str, Any], schemas: dict[str, Any]) -> None:
    """Open (JSON), append (multipart: the file and its pose), read, export, list, delete."""
    create = operation(document, "create_map")
    assert create["requestBody"]["content"]["application/json"]["schema"] == {
        "$ref": f"{SCHEMAS}MapCreate"}
    assert {"201", "401", "409", "415", "422"} <= set(create["responses"])
    assert set(create["responses"]["201"]["links"]) == {
        "GetMap", "AppendMapFrame", "GetMapExport", "DeleteMap"}
    properties = schemas["MapCreate"]["properties"]
    assert {*READ_FIELDS, "params", *Parameters.names()} == set(properties)
    assert schemas["MapCreate"]["additionalProperties"] is False

    append = operation(document, "append_map_frame")
    form = append["requestBody"]["content"]["multipart/form-data"]
    assert form["schema"] == {"$ref": f"{SCHEMAS}MapFrameUpload"}
    frame = schemas["MapFrameUpload"]
    assert frame["required"] == ["file", "pose"]
    assert frame["properties"]["file"]["format"] == "binary"
    assert "16 numbers, row-major" in frame["properties"]["pose"]["description"]
    assert {"200", "404", "409", "413", "415", "422", "503"} <= set(append["responses"])
    assert "Server-Timing" in append["responses"]["200"]["headers"]
    for operation_id in ("create_map", "list_maps", "get_map", "delete_map",
                         "append_map_frame", "get_map_export"):
        found = operation(document, operation_id)
        assert found["summary"] and found["description"] and found["tags"] == ["maps"]
        assert "404" in found["responses"] or operation_id in ("create_map", "list_maps")

    export, job_export = operation(document, "get_map_export"), operation(document, "get_export")
    assert export["responses"]["200"]["content"] == job_export["responses"]["200"]["content"]
    parameters = {p["name"]: p for p in export["parameters"]}
    assert {p["name"] for p in job_export["parameters"]} - {"job_id"} <= set(parameters)
    assert parameters["frame"] == next(p for p in job_export["parameters"]
                                       if p["name"] == "frame")  # world: a map's default
    assert "world" in json.dumps(parameters["frame"]["schema"])


def test_the_example_frame_is_a_frame_a_map_reads(schemas: dict[str, Any]) -> None:
    from manhattan_mesh.core.inputs import DepthFrame
    from manhattan_mesh.core.readers import read_input

    example = schemas["MapFrameUpload"]["examples"][0]
    camera = schemas["MapCreate"]["examples"][0]
    frame = read_input(example["file"].encode(), name="example.pgm",
                       intrinsics=camera["intrinsics"], depth_scale=camera["depth_scale"])
    assert isinstance(frame, DepthFrame) and frame.shape == (60, 80)
    frame.intrinsics.check_image(*frame.shape)


def _subcommand(parser: argparse.ArgumentParser, name: str) -> argparse.ArgumentParser:
    for action in parser._actions:
        if isinstance(action, argparse._SubParsersAction):
            found: argparse.ArgumentParser = action.choices[name]
            return found
    raise AssertionError(f"no subcommand {name}")


def test_export_declares_every_download_media_type(document: dict[str, Any],
                                                  server: LiveServer) -> None:
    export = operation(document, "get_export")
    content = export["responses"]["200"]["content"]
    # The server's exporters (this process has a test plugin too, the server has not).
    with server.client() as client:
        names = [f["name"] for f in client.get("/v1/formats").json()["exports"]]
    assert set(names) <= set(available_names())
    expected = {media_type(get_exporter(name), ExportOptions(mtl=mtl))
                for name in names for mtl in (True, False)}
    assert expected <= set(content)
    assert all(_is_download(c["schema"]) for c in content.values())
    # A generator reads the first media type it knows: octet-stream, so bytes stay bytes.
    assert next(iter(content)) == "application/octet-stream"
    assert {"ETag", "Content-Disposition"} <= set(export["responses"]["200"]["headers"])
    parameters = {p["name"] for p in export["parameters"]}
    assert {"job_id", "format", "frame", "include", "detail", "mtl", "wall_thickness"} <= parameters


def _refs_to_defs(node: Any, names: dict[str, str]) -> Any:
    if isinstance(node, dict):
        return {k: (f"#/$defs/{names[v.removeprefix(SCHEMAS)]}" if k == "$ref" else
                    _refs_to_defs(v, names)) for k, v in node.items()}
    if isinstance(node, list):
        return [_refs_to_defs(v, names) for v in node]
    return node


def test_scene_component_is_the_contract_schema(schemas: dict[str, Any]) -> None:
    contract = load_schema()
    definitions = contract["$defs"]
    names = {f"Scene{''.join(p.capitalize() for p in d.split('_'))}": d for d in definitions}
    assert set(names) <= set(schemas)
    scene = schemas["Scene"]
    assert _refs_to_defs(scene["properties"], names) == contract["properties"]
    assert scene["required"] == contract["required"]
    assert scene["additionalProperties"] == contract["additionalProperties"]
    assert scene["x-contract-title"] == contract["title"]
    for component, definition in names.items():
        body = _refs_to_defs(schemas[component], names)
        for key in ("title", "x-contract-title", "x-enum-varnames"):
            body.pop(key, None)
        expected = {k: v for k, v in definitions[definition].items() if k != "title"}
        assert body == expected, component


def test_a_real_scene_validates_against_the_scene_component(
        document: dict[str, Any], finished_job: dict[str, Any], server: LiveServer) -> None:
    scene_file = server.data_dir / "jobs" / finished_job["id"] / "scene.json"
    scene = json.loads(scene_file.read_text("utf-8"))
    assert scene == finished_job["scene"]
    validator_for(document, "Scene").validate(scene)
    validator_for(document, "Job").validate(finished_job)
    broken = {**scene, "walls": [{**scene["walls"][0], "axis": "q"}]}
    assert not validator_for(document, "Scene").is_valid(broken)


def test_responses_validate_against_their_components(
        document: dict[str, Any], server: LiveServer, finished_job: dict[str, Any]) -> None:
    with server.client() as client:
        checks = [
            ("Formats", client.get("/v1/formats").json()),
            ("JobList", client.get("/v1/reconstructions").json()),
            ("Health", client.get("/healthz").json()),
            ("Readiness", client.get("/readyz").json()),
            ("Problem", client.get("/v1/reconstructions/nope").json()),
            ("Problem", client.get(f"{finished_job['links']['self']}/exports/nope").json()),
        ]
        cameras = client.get("/v1/cameras").json()
        opened = client.post("/v1/maps", json={"camera": "7scenes"})
        assert opened.status_code == 201, opened.text
        map_id = opened.json()["id"]
        checks += [
            ("Map", opened.json()),
            ("Map", client.get(f"/v1/maps/{map_id}").json()),
            ("MapList", client.get("/v1/maps").json()),
            ("Problem", client.get("/v1/maps/nope").json()),
            ("Problem", client.get(f"/v1/maps/{map_id}/exports/glb").json()),
        ]
        assert client.delete(f"/v1/maps/{map_id}").status_code == 204
    for component, body in checks:
        validator_for(document, component).validate(body)
    for camera in cameras:
        validator_for(document, "CameraInfo").validate(camera)


def test_schemas_carry_valid_examples(document: dict[str, Any], schemas: dict[str, Any]) -> None:
    ours = [n for n in schemas if not n.startswith(WITHOUT_EXAMPLES_PREFIX)]
    assert {"Job", "JobList", "Problem", "FormatInfo", "CameraInfo", "Formats",
            "ReconstructionUpload", "Map", "MapList", "MapCreate", "MapFrameUpload"} <= set(ours)
    for name in ours:
        if name in ("ReconstructionUpload", "MapFrameUpload"):
            assert schemas[name].get("examples"), name
            continue
        examples = schemas[name].get("examples")
        assert examples, name
        for example in examples:
            validator_for(document, name).validate(example)
    for schema in schemas["ReconstructionUpload"]["properties"].values():
        for example in schema.get("examples", []):
            Draft202012Validator(schema).validate(example)


# --- a generated client ---------------------------------------------------------------


def _generate_client(served: bytes, folder: Path) -> Path:
    """``openapi-python-client generate`` on the served bytes; the package's parent folder."""
    spec = folder / "openapi.json"
    spec.write_bytes(served)
    # Its post-hooks run ruff, which lives next to the interpreter.
    env = {**os.environ, "PATH": f"{GENERATOR.parent}{os.pathsep}{os.environ.get('PATH', '')}"}
    result = subprocess.run(
        [str(GENERATOR), "generate", "--path", str(spec),
         "--output-path", str(folder / CLIENT_PACKAGE), "--meta", "none"],
        capture_output=True, text=True, env=env, cwd=folder, timeout=120, check=False,
    )
    output = result.stdout + result.stderr
    assert result.returncode == 0, output
    # A warning means part of the document was skipped: fix the document, not the test.
    assert "Warning(s) encountered" not in output and "Error(s) encountered" not in output, output
    return folder


@pytest.fixture
def client_package(served: bytes, tmp_path: Path) -> Iterator[Any]:
    root = _generate_client(served, tmp_path)
    sys.path.insert(0, str(root))
    try:
        yield importlib.import_module(CLIENT_PACKAGE)
    finally:
        sys.path.remove(str(root))
        for module in [m for m in sys.modules if m.split(".")[0] == CLIENT_PACKAGE]:
            del sys.modules[module]


def test_a_generated_client_reads_every_field_of_the_contract(
        client_package: Any, schemas: dict[str, Any]) -> None:
    """The fields added to version 1 come back typed, and the client writes back the same JSON."""
    models = importlib.import_module(f"{CLIENT_PACKAGE}.models")
    for make in (make_oblique_scene, make_two_room_scene, make_no_walls_scene,
                 make_inferred_floor_scene):
        document = scene_to_dict(make())
        scene = models.Scene.from_dict(document)
        assert scene.to_dict() == document, make.__name__
    oblique = models.Scene.from_dict(scene_to_dict(make_oblique_scene()))
    (wall,) = oblique.oblique_walls
    assert isinstance(wall, models.SceneObliqueWall) and wall.angle_deg == 45.0
    assert isinstance(oblique.rooms[0], models.SceneRoom) and oblique.rooms[0].area == 15.198
    assert isinstance(oblique.frame.up_runner_up, models.SceneUpCandidate)
    assert oblique.frame.up_confidence == 0.81 and oblique.ceiling.observed_fraction == 0.35
    inferred = models.Scene.from_dict(scene_to_dict(make_inferred_floor_scene()))
    assert inferred.floor.observed is False
    assert inferred.floor.inferred_from == models.SceneFloorInference.OBJECTS
    example = schemas["Job"]["examples"][0]
    job = models.Job.from_dict(example)
    assert job.warnings == example["warnings"] and example["warnings"]


def test_a_generated_client_reconstructs_a_real_frame(client_package: Any,
                                                      server: LiveServer) -> None:
    def load(name: str) -> Any:
        return importlib.import_module(f"{CLIENT_PACKAGE}.{name}")

    create = load("api.reconstructions.create_reconstruction")
    get = load("api.reconstructions.get_reconstruction")
    export = load("api.reconstructions.get_export")
    models, types = load("models"), load("types")

    started = time.perf_counter()
    with client_package.Client(base_url=server.base_url, raise_on_unexpected_status=True,
                               timeout=httpx.Timeout(60.0)) as client:
        with open(KITCHEN, "rb") as frame:
            body = models.ReconstructionUpload(
                file=types.File(payload=frame, file_name=KITCHEN.name, mime_type="image/png"),
                intrinsics=KITCHEN_FIELDS["intrinsics"],
                depth_scale=float(KITCHEN_FIELDS["depth_scale"]),
            )
            response = create.sync_detailed(client=client, body=body, prefer="wait=30")
        assert response.status_code in (201, 202), response.content
        job = response.parsed
        assert isinstance(job, models.Job)
        deadline = time.monotonic() + 60
        while job.status not in (models.JobStatus.SUCCEEDED, models.JobStatus.FAILED):
            assert time.monotonic() < deadline, job.status
            time.sleep(0.1)
            job = get.sync(job.id, client=client)
        print(f"\nLATENCY generated client: kitchen frame upload->succeeded "
              f"{1000 * (time.perf_counter() - started):.0f} ms")
        assert job.status == models.JobStatus.SUCCEEDED, job.error
        assert job.warnings == job.scene.warnings
        assert job.input_.kind == models.InputSummaryKind.DEPTH
        # The scene comes back typed, through the Scene component.
        assert isinstance(job.scene, models.Scene), type(job.scene)
        assert job.scene.walls and all(isinstance(w, models.SceneWall) for w in job.scene.walls)
        assert job.scene.input_.kind.value == "depth"

        missing = get.sync_detailed("0" * 32, client=client)
        assert missing.status_code == 404 and isinstance(missing.parsed, models.Problem)

        glb = export.sync_detailed(job.id, "glb", client=client)
        assert glb.status_code == 200
        assert glb.headers["content-type"] == "model/gltf-binary"
        assert isinstance(glb.parsed, types.File)
        glb_bytes = glb.parsed.payload.read()
        assert glb_bytes[:4] == b"glTF" and len(glb_bytes) > MIN_EXPORT_BYTES

        usdz = export.sync_detailed(job.id, "usdz", client=client)
        assert usdz.status_code == 200
        assert usdz.headers["content-type"] == "model/vnd.usdz+zip"
        usdz_bytes = usdz.parsed.payload.read()
        assert len(usdz_bytes) > MIN_EXPORT_BYTES
        with zipfile.ZipFile(io.BytesIO(usdz_bytes)) as archive:
            assert archive.testzip() is None
            assert archive.namelist()[0].endswith((".usdc", ".usda"))


KITCHEN_SEQ = REAL / "7scenes_redkitchen_seq"


def test_a_generated_client_streams_frames_into_a_map(client_package: Any,
                                                      server: LiveServer) -> None:
    if not KITCHEN_SEQ.is_dir():
        pytest.skip(f"no real sequence at {KITCHEN_SEQ}")

    def load(name: str) -> Any:
        return importlib.import_module(f"{CLIENT_PACKAGE}.{name}")

    create, append = load("api.maps.create_map"), load("api.maps.append_map_frame")
    get, export = load("api.maps.get_map"), load("api.maps.get_map_export")
    delete = load("api.maps.delete_map")
    models, types = load("models"), load("types")
    frames = sorted(KITCHEN_SEQ.glob("frame-*.depth.png"))[:3]
    with client_package.Client(base_url=server.base_url, raise_on_unexpected_status=True,
                               timeout=httpx.Timeout(60.0)) as client:
        opened = create.sync_detailed(client=client, body=models.MapCreate(
            intrinsics=KITCHEN_FIELDS["intrinsics"],
            depth_scale=float(KITCHEN_FIELDS["depth_scale"])))
        assert opened.status_code == 201, opened.content
        map_ = opened.parsed
        assert isinstance(map_, models.Map) and map_.frames == 0
        for n, depth in enumerate(frames, start=1):
            pose = depth.with_name(depth.name.replace(".depth.png", ".pose.txt")).read_text()
            with open(depth, "rb") as file:
                body = models.MapFrameUpload(
                    file=types.File(payload=file, file_name=depth.name, mime_type="image/png"),
                    pose=pose)
                answer = append.sync_detailed(map_.id, client=client, body=body)
            assert answer.status_code == 200, answer.content
            assert isinstance(answer.parsed, models.Map) and answer.parsed.frames == n
        got = get.sync(map_.id, client=client)
        assert isinstance(got, models.Map) and got.frames == len(frames)
        assert isinstance(got.summary, models.MapSummary) and got.summary.walls >= 1
        # The scene comes back typed, through the Scene component, as a job's does.
        assert isinstance(got.scene, models.Scene)
        assert [w.id for w in got.scene.walls] == got.summary.wall_ids[:len(got.scene.walls)]

        glb = export.sync_detailed(map_.id, "glb", client=client)
        assert glb.status_code == 200
        assert glb.parsed.payload.read()[:4] == b"glTF"
        bad = append.sync_detailed(map_.id, client=client, body=models.MapFrameUpload(
            file=types.File(payload=io.BytesIO(frames[0].read_bytes()),
                            file_name=frames[0].name), pose="1 2 3"))
        assert bad.status_code == 422 and isinstance(bad.parsed, models.Problem)
        assert f"frame {len(frames) + 1}" in bad.parsed.detail
        assert delete.sync_detailed(map_.id, client=client).status_code == 204
        missing = get.sync_detailed(map_.id, client=client)
        assert missing.status_code == 404 and isinstance(missing.parsed, models.Problem)
