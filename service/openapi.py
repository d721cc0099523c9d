"""The OpenAPI document: FastAPI's, plus the upload form and the scene contract.

- ``ReconstructionUpload`` is the multipart form of ``POST /v1/reconstructions``:
  the file, the reading options and every core parameter, named as on the
  command line (``manhattan_mesh.cli``) and described from ``core.params``.
- ``MapFrameUpload`` is the multipart form of ``POST /v1/maps/{map_id}/frames``:
  the depth file and its ``pose`` (16 numbers, row-major); its example is a
  real frame (an ascii PGM) that a map of ``MapCreate``'s first example reads.
- ``Scene`` is the contract's JSON Schema (``core/schema/scene-v1.schema.json``),
  its ``$defs`` hoisted into components named ``Scene<Name>``, so the
  document has one source of truth for the scene. Each component's ``title``
  is its component name (the contract's title moves to ``x-contract-title``):
  client generators name classes after titles, so a generated client has
  ``Scene`` and ``SceneWall``, not ``ManhattanMeshSceneVersion1`` and ``Wall``.
- Every ``operationId`` is the Python name of its route (``create_reconstruction``,
  ``get_export``), not FastAPI's path-derived default, so generated clients
  have functions of those names.
- A string enum with values that are not identifiers (the cuboid faces
  ``x-``, ``x+``) carries ``x-enum-varnames`` (``X_MINUS``, ``X_PLUS``):
  without them openapi-python-client names both members ``X`` and drops one.
- A binary download lists ``application/octet-stream`` first among its
  media types: a client generator takes the first media type it knows, and
  ``model/gltf+json`` or ``application/json`` first makes it decode the bytes
  as JSON.
"""

from __future__ import annotations

import copy
import json
import re
from typing import Any

from fastapi import FastAPI
from fastapi.openapi.utils import get_openapi

from manhattan_mesh.core.camera import CAMERA_PRESETS
from manhattan_mesh.core.contract import load_schema
from manhattan_mesh.core.params import Parameters
from manhattan_mesh.core.readers import DEPTH_ENCODINGS, list_formats
from manhattan_mesh.service.routers.common import PROBLEMS

UPLOAD_SCHEMA = "ReconstructionUpload"
MAP_FRAME_SCHEMA = "MapFrameUpload"
#: The operations that download an export (their 200 lists every exporter's media type).
EXPORT_OPERATIONS = ("get_export", "get_map_export")
#: The media type of any bytes: first in the content of a binary download.
BINARY_MEDIA_TYPE = "application/octet-stream"


#: OpenAPI links from an upload's answer to what can be done with its job.
JOB_LINKS = {
    name: {"operationId": operation, "parameters": {"job_id": "$response.body#/id"},
           "description": description}
    for name, operation, description in (
        ("GetReconstruction", "get_reconstruction", "The job's status and scene."),
        ("GetExport", "get_export", "An export of the job, once it has succeeded."),
        ("GetViewer", "get_viewer", "The job's viewer page (HTML), once it has succeeded."),
        ("DeleteReconstruction", "delete_reconstruction", "Delete the job and its files."),
    )
}


def _camel(name: str) -> str:
    return "".join(part.capitalize() for part in re.split(r"[_\W]+", name) if part)


def scene_components() -> dict[str, Any]:
    """The contract schema as OpenAPI components: ``Scene`` and ``Scene<Def>``."""
    schema = copy.deepcopy(load_schema())
    definitions = schema.pop("$defs", {})
    for key in ("$schema", "$id"):
        schema.pop(key, None)
    names = {name: f"Scene{_camel(name)}" for name in definitions}

    def rewrite(node: Any) -> Any:
        if isinstance(node, dict):
            out = {}
            for key, value in node.items():
                if key == "$ref" and isinstance(value, str) and value.startswith("#/$defs/"):
                    out[key] = f"#/components/schemas/{names[value.split('/')[-1]]}"
                else:
                    out[key] = rewrite(value)
            return out
        if isinstance(node, list):
            return [rewrite(v) for v in node]
        return node

    components = {names[name]: rewrite(body) for name, body in definitions.items()}
    components["Scene"] = rewrite(schema)
    for name, body in components.items():
        if "title" in body and body["title"] != name:
            body["x-contract-title"] = body["title"]
        body["title"] = name
    return components


def upload_schema() -> dict[str, Any]:
    """The multipart form of an upload."""
    docs, defaults, types = Parameters.docs(), Parameters(), Parameters.types()
    readers = sorted(info.name for info in list_formats())
    properties: dict[str, Any] = {
        "file": {"type": "string", "format": "binary",
                 "description": "The depth map or point cloud (any format of GET /v1/formats), "
                                "or a zip of a posed depth sequence: the 7-Scenes layout "
                                "(frame-NNNNNN.depth.png and frame-NNNNNN.pose.txt, a 4x4 "
                                "camera-to-world matrix in metres) or the TUM RGB-D layout "
                                "(depth.txt, depth/, groundtruth.txt), at the zip's root or "
                                "inside one top folder; its frames are fused in the world "
                                "frame of the poses."},
        "input_format": {"type": "string", "enum": readers,
                         "description": "Read the file as this format instead of guessing "
                                        "from its bytes and name."},
        "intrinsics": {"type": "string", "pattern": r"^\s*[^,]+(,[^,]+){3}\s*$",
                       "examples": ["525,525,319.5,239.5"],
                       "description": "Pinhole intrinsics of a depth map (every frame of a "
                                      "sequence), fx,fy,cx,cy in pixels; they win over the "
                                      "camera preset's."},
        "camera": {"type": "string", "enum": sorted(CAMERA_PRESETS),
                   "description": "A camera preset (GET /v1/cameras): intrinsics, depth scale "
                                  "and encoding."},
        "depth_scale": {"type": "number", "exclusiveMinimum": 0,
                        "description": "Raw depth units per metre: 1000 for millimetre PNGs, "
                                       "5000 for TUM."},
        "depth_encoding": {"type": "string", "enum": list(DEPTH_ENCODINGS),
                           "description": "How raw depth values encode distance."},
        "gravity": {"type": "string", "examples": ["0,-1,0"],
                    "description": "A vector pointing up (against gravity) in the input "
                                   "frame (a sequence's: the world frame of its poses), x,y,z "
                                   "(e.g. from an IMU)."},
        "params": {"type": "string", "contentMediaType": "application/json",
                   "examples": ['{"cell_size": 0.04, "seed": 1}'],
                   "description": "The options above and the core parameters as one JSON "
                                  "object; a form field of the same name wins."},
    }
    for name, kind in types.items():
        properties[name] = {
            "type": "integer" if kind is int else "number",
            "default": getattr(defaults, name),
            "description": docs.get(name, ""),
        }
    return {
        "type": "object",
        "title": UPLOAD_SCHEMA,
        "description": "One file, with reading options and pipeline parameters as form fields "
                       "named like the command line's.",
        "required": ["file"],
        "properties": properties,
        # A real upload, so that the example is one the service accepts (a test sends it).
        "examples": [{"file": example_cloud(), "input_format": "xyz", "cell_size": 0.1}],
    }


def map_frame_schema() -> dict[str, Any]:
    """The multipart form of an append to a map: the depth file and its pose."""
    return {
        "type": "object",
        "title": MAP_FRAME_SCHEMA,
        "description": "One depth frame and where the camera was when it was taken.",
        "required": ["file", "pose"],
        "properties": {
            "file": {"type": "string", "format": "binary",
                     "description": "The depth frame: any depth format of GET /v1/formats "
                                    "(png, pgm, tiff, an (H, W) npy), read with the map's "
                                    "intrinsics and encoding."},
            "pose": {"type": "string",
                     "examples": ["1 0 0 0  0 1 0 0  0 0 1 0  0 0 0 1"],
                     "description": "The camera-to-world transform as 16 numbers, row-major "
                                    "(separated by spaces or commas, or a JSON array), "
                                    "metres: p_world = R p_camera + t, the camera frame x "
                                    "right, y down, z forward. A 7-Scenes .pose.txt as it "
                                    "is."},
            "name": {"type": "string", "maxLength": 255,
                     "description": "The frame's name in messages (default: the file's)."},
        },
        # A real frame, so that the example is one a map accepts (MapCreate's first example).
        "examples": [{"file": example_frame(), "pose": "1 0 0 0 0 1 0 0 0 0 1 0 0 0 0 1"}],
    }


#: The example frame's size, px: 1/8 of the 7scenes camera's 640x480.
EXAMPLE_FRAME_SIZE = (80, 60)
#: Its intrinsics, px (MapCreate's first example): 585 / 8, and the centre.
EXAMPLE_FRAME_K = (73.125, 40.0, 30.0)


def example_frame() -> str:
    """The append of the OpenAPI example: a depth frame as a 16-bit ascii PGM (P2), mm.

    A camera 1.2 m above a floor, facing a wall 3 m away (camera frame: y down),
    80 x 60 px: text, so it fits a JSON example, and a frame a map reads.
    """
    width, height = EXAMPLE_FRAME_SIZE
    f, _, cy = EXAMPLE_FRAME_K  # a frontal wall and a level floor: depth varies with v only
    rows = []
    for v in range(height):
        dy = (v - cy) / f
        depth_m = min(3.0, 1.2 / dy) if dy > 0 else 3.0
        rows.append(" ".join([str(round(depth_m * 1000))] * width))
    return f"P2\n{width} {height}\n65535\n" + "\n".join(rows) + "\n"


def example_cloud() -> str:
    """The upload of the OpenAPI example: a room's corner as ``x y z`` lines, metres.

    A floor of 4 x 3 m and the two walls along it, 2.5 m high, sampled every
    0.25 m (511 points, 8 kB): small, and a cloud the service reads and accepts.
    """
    steps = [i * 0.25 for i in range(17)]
    floor = [(x, y, 0.0) for x in steps for y in steps[:13]]
    wall_x = [(0.0, y, z) for y in steps[:13] for z in steps[1:11]]
    wall_y = [(x, 0.0, z) for x in steps[1:] for z in steps[1:11]]
    return "".join(f"{x:.2f} {y:.2f} {z:.2f}\n" for x, y, z in floor + wall_x + wall_y)


#: How a sign reads in an enum member's name.
_SIGN_NAMES = {"+": "_plus", "-": "_minus"}


def _enum_varname(value: str) -> str:
    """A member name for an enum value: ``x+`` -> ``X_PLUS``, ``7scenes`` -> ``VALUE_7SCENES``."""
    spelled = "".join(_SIGN_NAMES.get(c, c if c.isalnum() else "_") for c in value)
    name = re.sub(r"_+", "_", spelled).strip("_").upper()
    return name if name[:1].isalpha() else f"VALUE_{name}"


def _name_enums(node: Any) -> None:
    """Add ``x-enum-varnames`` to string enums whose values are not identifiers (in place)."""
    if isinstance(node, dict):
        values = node.get("enum")
        if (isinstance(values, list) and values and all(isinstance(v, str) for v in values)
                and not all(v.isidentifier() for v in values)
                and "x-enum-varnames" not in node):
            names = [_enum_varname(v) for v in values]
            if len(set(names)) == len(names):
                node["x-enum-varnames"] = names
        for value in node.values():
            _name_enums(value)
    elif isinstance(node, list):
        for value in node:
            _name_enums(value)


def _is_binary(media: dict[str, Any]) -> bool:
    schema = media.get("schema", {})
    return schema.get("type") == "string" and schema.get("format") == "binary"


def _binary_first(content: dict[str, Any]) -> dict[str, Any]:
    """``content`` of a download with ``application/octet-stream`` first (see the module doc)."""
    if BINARY_MEDIA_TYPE not in content or not all(_is_binary(m) for m in content.values()):
        return content
    return {BINARY_MEDIA_TYPE: content[BINARY_MEDIA_TYPE],
            **{k: v for k, v in content.items() if k != BINARY_MEDIA_TYPE}}


def _route_name(operation_id: str, path: str, method: str) -> str:
    """The route's Python name from FastAPI's default ``operationId``.

    FastAPI's default is ``<name><path>_<method>`` with every non-word
    character replaced by ``_`` (``fastapi.utils.generate_unique_id``); an id
    of another shape is kept as it is.
    """
    suffix = re.sub(r"\W", "_", path) + f"_{method}"
    if operation_id.endswith(suffix) and len(operation_id) > len(suffix):
        return operation_id[: -len(suffix)]
    return operation_id


def export_media_types() -> list[str]:
    """Every media type an export can have: each registered exporter's, for every OBJ variant."""
    from manhattan_mesh.exporters.base import ExportOptions, media_type
    from manhattan_mesh.exporters.registry import get_exporter, list_exporters

    found = [BINARY_MEDIA_TYPE]
    for info in list_exporters():
        exporter = get_exporter(info.name)
        for options in (ExportOptions(), ExportOptions(mtl=False)):
            found.append(media_type(exporter, options))
    return list(dict.fromkeys(found))


#: Operations anyone may call, with or without an API key.
OPEN_OPERATIONS = ("healthz", "readyz", "metrics")
#: Operations a key is optional for: the viewer page, which a browser opens without
#: headers (its own requests then carry the key; see ``get_viewer``).
KEY_OPTIONAL_OPERATIONS = ("get_viewer",)


def build_openapi(app: FastAPI, auth_required: bool = False) -> dict[str, Any]:
    """The document served at /openapi.json (cached on the app).

    With API keys configured, every operation but health, readiness and
    metrics declares the bearer and X-API-Key schemes (the viewer page also
    the empty requirement: a key is optional there).
    """
    if app.openapi_schema:
        return app.openapi_schema
    document = get_openapi(
        title=app.title, version=app.version, description=app.description,
        routes=app.routes, tags=getattr(app, "openapi_tags", None),
    )
    components = document.setdefault("components", {}).setdefault("schemas", {})
    # FastAPI documents its own 422 body; ours is problem+json like every error.
    problem_422 = {
        "description": "Invalid parameters or data.",
        "content": {"application/problem+json": {
            "schema": {"$ref": "#/components/schemas/Problem"}}},
    }
    for path, operations in document.get("paths", {}).items():
        for method, operation in operations.items():
            if "operationId" in operation:
                operation["operationId"] = _route_name(operation["operationId"], path, method)
            responses = operation.setdefault("responses", {})
            # What any request can get: a Host not allowed (400), a bug (500), the job
            # database down (503); and a body that stops arriving (408) where there is one.
            everywhere = ((400, 408, 500, 503) if method in ("post", "put", "patch")
                          else (400, 500, 503))
            for status, entry in PROBLEMS(everywhere).items():
                responses.setdefault(str(status), entry)
            if "422" in responses:
                responses["422"] = problem_422
            if operation.get("operationId") in EXPORT_OPERATIONS and "200" in responses:
                # The registry is the one list of formats: plugins' media types included.
                responses["200"]["content"] = {
                    t: {"schema": {"type": "string", "format": "binary"}}
                    for t in export_media_types()
                }
            if operation.get("operationId") == "create_reconstruction":
                for status in ("201", "202"):
                    if status in responses:
                        responses[status]["links"] = JOB_LINKS
            if auth_required and operation.get("operationId") not in OPEN_OPERATIONS:
                operation["security"] = [{"bearer": []}, {"apiKey": []}]
                if operation.get("operationId") in KEY_OPTIONAL_OPERATIONS:
                    operation["security"].append({})  # an empty requirement: no key, too
            for response in responses.values():
                if "content" in response:
                    response["content"] = _binary_first(response["content"])
    ids = [op.get("operationId") for ops in document.get("paths", {}).values()
           for op in ops.values()]
    clashes = sorted({i for i in ids if i is not None and ids.count(i) > 1})
    if clashes:
        raise ValueError(f"two routes share a name, so their operationIds clash: {clashes}")
    for name in ("HTTPValidationError", "ValidationError"):
        components.pop(name, None)
    components.update(scene_components())
    components[UPLOAD_SCHEMA] = upload_schema()
    components[MAP_FRAME_SCHEMA] = map_frame_schema()
    _name_enums(components)
    schemes = document["components"].setdefault("securitySchemes", {})
    schemes["bearer"] = {"type": "http", "scheme": "bearer",
                         "description": "An API key as a bearer token."}
    schemes["apiKey"] = {"type": "apiKey", "in": "header", "name": "X-API-Key"}
    app.openapi_schema = json.loads(json.dumps(document))
    return app.openapi_schema
