"""The OpenAPI document: FastAPI's, plus the upload form and the scene contract.

- ``ReconstructionUpload`` is the multipart form of ``POST /v1/reconstructions``:
  the file, the reading options and every core parameter, named as on the
  command line (``service.cli``) and described from ``core.params``.
- ``Scene`` is the contract's JSON Schema (``core/schema/scene-v1.schema.json``),
  its ``$defs`` hoisted into components named ``Scene<Name>``, so the
  document has one source of truth for the scene.
"""

from __future__ import annotations

import copy
import json
import re
from typing import Any

from fastapi import FastAPI
from fastapi.openapi.utils import get_openapi

from core.camera import CAMERA_PRESETS
from core.contract import load_schema
from core.params import Parameters
from core.readers import DEPTH_ENCODINGS, list_formats

UPLOAD_SCHEMA = "ReconstructionUpload"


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
    return components


def upload_schema() -> dict[str, Any]:
    """The multipart form of an upload."""
    docs, defaults, types = Parameters.docs(), Parameters(), Parameters.types()
    readers = sorted(info.name for info in list_formats())
    properties: dict[str, Any] = {
        "file": {"type": "string", "format": "binary",
                 "description": "The depth map or point cloud (any format of GET /v1/formats)."},
        "input_format": {"type": "string", "enum": readers,
                         "description": "Read the file as this format instead of guessing "
                                        "from its bytes and name."},
        "intrinsics": {"type": "string", "pattern": r"^\s*[^,]+(,[^,]+){3}\s*$",
                       "examples": ["525,525,319.5,239.5"],
                       "description": "Pinhole intrinsics of a depth map, fx,fy,cx,cy in "
                                      "pixels; they win over the camera preset's."},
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
                                   "frame, x,y,z (e.g. from an IMU)."},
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
    }


def build_openapi(app: FastAPI) -> dict[str, Any]:
    """The document served at /openapi.json (cached on the app)."""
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
    for operations in document.get("paths", {}).values():
        for operation in operations.values():
            responses = operation.get("responses", {})
            if "422" in responses:
                responses["422"] = problem_422
    for name in ("HTTPValidationError", "ValidationError"):
        components.pop(name, None)
    components.update(scene_components())
    components[UPLOAD_SCHEMA] = upload_schema()
    schemes = document["components"].setdefault("securitySchemes", {})
    schemes["bearer"] = {"type": "http", "scheme": "bearer",
                         "description": "An API key as a bearer token."}
    schemes["apiKey"] = {"type": "apiKey", "in": "header", "name": "X-API-Key"}
    app.openapi_schema = json.loads(json.dumps(document))
    return app.openapi_schema
