"""Pydantic models of the HTTP API: every request and response has a named schema.

``Job.from_record`` is the one crossing from the store to the API. The scene
of a finished job is the contract's ``scene.json`` (``core/schema``); it is
published in the OpenAPI document as the component ``Scene``
(``service.openapi``), so a generated client gets it typed.
"""

from __future__ import annotations

import json
from datetime import UTC, datetime
from pathlib import Path
from typing import Annotated, Any, Literal

from pydantic import BaseModel, ConfigDict, Field, WithJsonSchema, create_model

from manhattan_mesh.core.camera import CameraPreset
from manhattan_mesh.exporters.registry import ExporterInfo
from manhattan_mesh.service.store import JobRecord, MapRecord

SCENE_REF = {"$ref": "#/components/schemas/Scene"}
PROBLEM_REF = {"$ref": "#/components/schemas/Problem"}

#: An example job, as the OpenAPI document shows it.
EXAMPLE_ID = "0f8e3c1a9b2d4e6f8a0b1c2d3e4f5a6b"


def _iso(seconds: float | None) -> datetime | None:
    return None if seconds is None else datetime.fromtimestamp(seconds, UTC)


class Problem(BaseModel):
    """An error, as RFC 9457 ``application/problem+json``."""

    model_config = ConfigDict(
        extra="allow",
        json_schema_extra={"examples": [{
            "type": "urn:manhattan-mesh:problem:unsupported_format",
            "title": "Unsupported input format", "status": 415,
            "detail": "cannot tell the format of scan.bin: no known file signature and suffix "
                      "'.bin' is not registered; known formats: ply, pcd, ...",
            "instance": "/v1/reconstructions",
        }]},
    )

    type: str = Field(description="A URN naming the kind of problem.")
    title: str = Field(description="A short summary of the kind of problem.")
    status: int = Field(description="The HTTP status code.")
    detail: str = Field(description="What was expected, and what came.")
    instance: str | None = Field(None, description="The request path the problem happened on.")


class InputSummary(BaseModel):
    """The uploaded file."""

    model_config = ConfigDict(json_schema_extra={"examples": [
        {"name": "frame.png", "format": "png", "kind": "depth", "bytes": 183211}]})

    name: str = Field(description="The uploaded file's name.")
    format: str = Field(description="The reader that reads it (see GET /v1/formats).")
    kind: Literal["depth", "points", "sequence"] = Field(
        description="A depth map, a point cloud, or a posed depth sequence (a zip).")
    bytes: int = Field(description="Size of the upload, bytes.")


class JobLinks(BaseModel):
    """Where to go from a job."""

    model_config = ConfigDict(populate_by_name=True, json_schema_extra={"examples": [{
        "self": f"/v1/reconstructions/{EXAMPLE_ID}",
        "exports": {"glb": f"/v1/reconstructions/{EXAMPLE_ID}/exports/glb",
                    "usdz": f"/v1/reconstructions/{EXAMPLE_ID}/exports/usdz"}}]})

    self_: str = Field(alias="self", description="This job.")
    exports: dict[str, str] = Field(
        description="Format name -> URL of that export (ready once the job has succeeded)."
    )


class Job(BaseModel):
    """A reconstruction job: its state and, once it has succeeded, the scene."""

    model_config = ConfigDict(json_schema_extra={"examples": [{
        "id": EXAMPLE_ID, "status": "succeeded", "progress": 1.0, "stage": "done",
        "attempts": 1, "created_at": "2026-12-13T09:00:00Z",
        "started_at": "2026-12-13T09:00:00.05Z", "finished_at": "2026-12-13T09:00:00.9Z",
        "input": {"name": "frame.png", "format": "png", "kind": "depth", "bytes": 183211},
        "timings_ms": {"read_ms": 12.1, "reconstruct_ms": 611.0, "save_ms": 9.3,
                       "total_ms": 633.0},
        "warnings": ["the floor was not seen: its height is inferred from the objects"],
        "scene": None, "error": None,
        "links": {"self": f"/v1/reconstructions/{EXAMPLE_ID}",
                  "exports": {"glb": f"/v1/reconstructions/{EXAMPLE_ID}/exports/glb"}},
    }]})

    id: str = Field(description="The job's id.")
    status: Literal["queued", "running", "succeeded", "failed"]
    progress: float = Field(ge=0, le=1, description="Fraction done, 0-1.")
    stage: str | None = Field(description="The pipeline stage running now, or the last one.")
    attempts: int = Field(description="How many times the job was started (a restart runs it "
                                      "again).")
    created_at: datetime
    started_at: datetime | None
    finished_at: datetime | None
    input: InputSummary
    timings_ms: dict[str, float] = Field(description="Reading, reconstruction and saving, ms.")
    warnings: list[str] = Field(
        description="The scene's warnings once succeeded (weak evidence for up, an inferred "
                    "floor, ...), so a client sees them without opening the scene; [] otherwise.",
    )
    scene: Annotated[
        dict[str, Any] | None,
        WithJsonSchema({"anyOf": [SCENE_REF, {"type": "null"}],
                        "description": "The scene contract (scene.json), once succeeded."}),
    ] = None
    error: Annotated[
        dict[str, Any] | None,
        WithJsonSchema({"anyOf": [PROBLEM_REF, {"type": "null"}],
                        "description": "Why the job failed (RFC 9457), once failed."}),
    ] = None
    links: JobLinks

    @classmethod
    def from_record(cls, record: JobRecord, base: str, formats: list[str],
                    scene_path: Path | None) -> Job:
        """The API view of a stored job; ``scene_path`` is read when the job has succeeded."""
        url = f"{base}/v1/reconstructions/{record.id}"
        scene = None
        if record.status == "succeeded" and scene_path is not None and scene_path.exists():
            scene = json.loads(scene_path.read_text("utf-8"))
        warnings = [str(w) for w in scene.get("warnings", [])] if scene is not None else []
        return cls(
            id=record.id, status=record.status, progress=record.progress, stage=record.stage,
            attempts=record.attempts, created_at=_iso(record.created_at),
            started_at=_iso(record.started_at), finished_at=_iso(record.finished_at),
            input=InputSummary(name=record.input_name, format=record.input_format,
                               kind=record.input_kind,
                               bytes=record.input_bytes),
            timings_ms=record.timings, warnings=warnings, scene=scene, error=record.error,
            links=JobLinks(self_=url, exports={f: f"{url}/exports/{f}" for f in formats}),
        )


class JobList(BaseModel):
    """A page of the caller's jobs, oldest first."""

    model_config = ConfigDict(json_schema_extra={"examples": [{
        "items": [], "total": 120,
        "next": "/v1/reconstructions?limit=50&cursor=50"}]})

    items: list[Job]
    total: int = Field(description="How many jobs the caller has.")
    next: str | None = Field(description="URL of the next page, or null on the last one.")


class FormatInfo(BaseModel):
    """An export format of the registry."""

    model_config = ConfigDict(json_schema_extra={"examples": [{
        "name": "glb", "media_type": "model/gltf-binary", "suffix": ".glb",
        "file_name": "scene.glb", "origin": "builtin"}]})

    name: str
    media_type: str
    suffix: str
    file_name: str = Field(description="The file name a download is offered under.")
    origin: str = Field(description="'builtin', or 'plugin (<distribution> <version>)'.")

    @classmethod
    def from_info(cls, info: ExporterInfo, file_name: str) -> FormatInfo:
        return cls(name=info.name, media_type=info.media_type, suffix=info.suffix,
                   file_name=file_name, origin=info.origin)


class InputFormatInfo(BaseModel):
    """An input format the readers know."""

    model_config = ConfigDict(json_schema_extra={"examples": [{
        "name": "pcd", "kind": "points", "suffixes": [".pcd"],
        "description": "PCL point cloud (ascii, binary, binary_compressed)"}]})

    name: str
    kind: str = Field(description="depth, points, or both.")
    suffixes: list[str]
    description: str


class Formats(BaseModel):
    """What can be uploaded, and what can be downloaded."""

    model_config = ConfigDict(json_schema_extra={"examples": [{
        "exports": [{"name": "glb", "media_type": "model/gltf-binary", "suffix": ".glb",
                     "file_name": "scene.glb", "origin": "builtin"}],
        "inputs": [{"name": "png", "kind": "depth", "suffixes": [".png"],
                    "description": "16-bit depth PNG"}]}]})

    exports: list[FormatInfo]
    inputs: list[InputFormatInfo]


class CameraInfo(BaseModel):
    """A camera preset: intrinsics (px), depth scale (raw units per metre) and encoding."""

    model_config = ConfigDict(json_schema_extra={"examples": [{
        "name": "kinect_v1", "fx": 525.0, "fy": 525.0, "cx": 319.5, "cy": 239.5, "width": 640,
        "height": 480, "depth_scale": 1000.0, "depth_encoding": "uint16",
        "description": "Microsoft Kinect v1 (and PrimeSense)"}]})

    name: str
    fx: float
    fy: float
    cx: float
    cy: float
    width: int | None
    height: int | None
    depth_scale: float
    depth_encoding: str
    description: str

    @classmethod
    def from_preset(cls, preset: CameraPreset) -> CameraInfo:
        k = preset.intrinsics
        return cls(name=preset.name, fx=k.fx, fy=k.fy, cx=k.cx, cy=k.cy, width=k.width,
                   height=k.height, depth_scale=preset.depth_scale,
                   depth_encoding=preset.depth_encoding, description=preset.description)


class Health(BaseModel):
    """Liveness: the process answers."""

    model_config = ConfigDict(json_schema_extra={"examples": [{"status": "ok"}]})

    status: Literal["ok"] = "ok"


class Readiness(BaseModel):
    """Readiness: the database, the data folder and the dispatcher work."""

    model_config = ConfigDict(json_schema_extra={"examples": [{
        "status": "ready", "checks": {"database": "ok", "data_dir": "ok", "dispatcher": "ok"},
        "queued": 0, "running": 1}]})

    status: Literal["ready", "not ready"]
    checks: dict[str, str] = Field(description="Check name -> 'ok' or what is wrong.")
    queued: int
    running: int


# --- map sessions -----------------------------------------------------------------------

#: An example map, as the OpenAPI document shows it.
EXAMPLE_MAP_ID = "5c1d9e2f7a3b4c6d8e0f1a2b3c4d5e6f"
#: ``"fx,fy,cx,cy"``, pixels (the upload form's pattern).
INTRINSICS_PATTERN = r"^\s*[^,]+(,[^,]+){3}\s*$"


def _parameter_fields() -> dict[str, Any]:
    """Every core parameter as an optional model field (its default documented)."""
    from manhattan_mesh.core.params import Parameters

    docs, defaults = Parameters.docs(), Parameters()
    return {name: (kind, Field(getattr(defaults, name), description=docs.get(name, "")))
            for name, kind in Parameters.types().items()}


def _depth_readers() -> tuple[str, ...]:
    from manhattan_mesh.core.readers import list_formats

    # npy holds depth maps too ((H, W) arrays), though it is listed by its usual points.
    return tuple(sorted(i.name for i in list_formats() if i.kind == "depth" or i.name == "npy"))


def _camera_names() -> tuple[str, ...]:
    from manhattan_mesh.core.camera import CAMERA_PRESETS

    return tuple(sorted(CAMERA_PRESETS))


def _encodings() -> tuple[str, ...]:
    from manhattan_mesh.core.readers import DEPTH_ENCODINGS

    return DEPTH_ENCODINGS


def _one_of(values: tuple[str, ...]) -> Any:
    """``Literal[values]`` of values known only at run time (camera presets, readers)."""
    return Literal[values]


#: The core parameters of a map, as one JSON object (``params``).
MapParameters = create_model(
    "MapParameters",
    __config__=ConfigDict(strict=True, extra="forbid", json_schema_extra={"examples": [
        {"cell_size": 0.05, "seed": 1}]}),
    __doc__="Core parameters (named as the command line's --param), each optional.",
    **_parameter_fields(),
)

#: The body of ``POST /v1/maps``: the camera, how its depth is encoded, parameters.
MapCreate = create_model(
    "MapCreate",
    __config__=ConfigDict(strict=True, extra="forbid", json_schema_extra={"examples": [
        # The camera of the example frame (MapFrameUpload): 80 x 60 px.
        {"intrinsics": "73.125,73.125,40,30", "depth_scale": 1000},
        {"camera": "7scenes"},
        {"intrinsics": "585,585,320,240", "depth_scale": 1000, "params": {"cell_size": 0.05}},
    ]}),
    __doc__="A map's camera (intrinsics or a preset; one of them is needed), the encoding "
            "of its depth frames, and core parameters: top-level by name as the upload "
            "form takes them, or as one `params` object.",
    intrinsics=(Annotated[str, Field(pattern=INTRINSICS_PATTERN)]
                | Annotated[list[float], Field(min_length=4, max_length=4)] | None,
                Field(None, description="Pinhole intrinsics of the depth frames, fx,fy,cx,cy "
                      "in pixels (a string, or four numbers); they win over the preset's.",
                      examples=["585,585,320,240"])),
    camera=(_one_of(_camera_names()) | None,
            Field(None, description="A camera preset (GET /v1/cameras): intrinsics, depth "
                  "scale and encoding.")),
    depth_scale=(Annotated[float, Field(gt=0)] | None,
                 Field(None, description="Raw depth units per metre: 1000 for millimetre "
                       "PNGs, 5000 for TUM.")),
    depth_encoding=(_one_of(_encodings()) | None,
                    Field(None, description="How raw depth values encode distance.")),
    input_format=(_one_of(_depth_readers()) | None,
                  Field(None, description="Read every frame as this format instead of "
                        "guessing from its bytes and name.")),
    params=(MapParameters | None, Field(None, description="The core parameters as one "
                                        "object; a top-level field of the same name wins.")),
    **_parameter_fields(),
)


class MapReadOptions(BaseModel):
    """How a map's frames are read (what it was opened with)."""

    model_config = ConfigDict(json_schema_extra={"examples": [
        {"intrinsics": "585,585,320,240", "depth_scale": 1000.0}]})

    intrinsics: str | None = Field(None, description="fx,fy,cx,cy, pixels.")
    camera: str | None = Field(None, description="The camera preset.")
    depth_scale: float | None = Field(None, description="Raw depth units per metre.")
    depth_encoding: str | None = None
    input_format: str | None = None


class MapSummary(BaseModel):
    """The map's scene in a few numbers: what grew, and the ids that stay."""

    model_config = ConfigDict(json_schema_extra={"examples": [{
        "walls": 2, "objects": 3, "wall_ids": ["wall_0", "wall_1"],
        "object_ids": ["object_0", "object_1", "object_2"], "floor_height": -1.395,
        "ceiling_height": None, "warnings": []}]})

    walls: int = Field(description="Walls (axis-aligned and oblique).")
    objects: int = Field(description="Objects.")
    wall_ids: list[str] = Field(description="The walls' element ids; stable across appends.")
    object_ids: list[str] = Field(description="The objects' element ids; stable across appends.")
    floor_height: float = Field(description="Aligned z of the floor, m.")
    ceiling_height: float | None = Field(None, description="Aligned z of the ceiling, m; "
                                                           "null when none was found.")
    warnings: list[str] = Field(description="The scene's warnings.")


class MapLinks(BaseModel):
    """Where to go from a map."""

    model_config = ConfigDict(populate_by_name=True, json_schema_extra={"examples": [{
        "self": f"/v1/maps/{EXAMPLE_MAP_ID}", "frames": f"/v1/maps/{EXAMPLE_MAP_ID}/frames",
        "exports": {"glb": f"/v1/maps/{EXAMPLE_MAP_ID}/exports/glb"}}]})

    self_: str = Field(alias="self", description="This map.")
    frames: str = Field(description="POST a frame here.")
    exports: dict[str, str] = Field(
        description="Format name -> URL of that export (ready once structure is found).")


class Map(BaseModel):
    """A map session: frames fused so far, the scene's revision and summary, links."""

    model_config = ConfigDict(json_schema_extra={"examples": [{
        "id": EXAMPLE_MAP_ID, "frames": 12, "revision": 7,
        "created_at": "2026-12-13T09:00:00Z", "updated_at": "2026-12-13T09:00:04.2Z",
        "expires_at": "2026-12-14T09:00:04.2Z",
        "read": {"intrinsics": "585,585,320,240", "depth_scale": 1000.0},
        "params": {},
        "summary": {"walls": 2, "objects": 3, "wall_ids": ["wall_0", "wall_1"],
                    "object_ids": ["object_0", "object_1", "object_2"],
                    "floor_height": -1.395, "ceiling_height": None, "warnings": []},
        "scene": None, "warning": None,
        "links": {"self": f"/v1/maps/{EXAMPLE_MAP_ID}",
                  "frames": f"/v1/maps/{EXAMPLE_MAP_ID}/frames",
                  "exports": {"glb": f"/v1/maps/{EXAMPLE_MAP_ID}/exports/glb"}},
    }]})

    id: str = Field(description="The map's id.")
    frames: int = Field(ge=0, description="Frames fused so far.")
    revision: int = Field(ge=0, description="How many times the scene changed; 0 until "
                                            "structure is found.")
    created_at: datetime
    updated_at: datetime = Field(description="The last append.")
    expires_at: datetime = Field(description="When the map is removed unless appended to or "
                                             "read before (MANHATTAN_MESH_MAP_IDLE_LIFETIME).")
    read: MapReadOptions
    params: dict[str, float] = Field(description="The core parameters set (others default).")
    summary: MapSummary | None = Field(description="The scene in numbers; null until structure "
                                                   "is found.")
    scene: Annotated[
        dict[str, Any] | None,
        WithJsonSchema({"anyOf": [SCENE_REF, {"type": "null"}],
                        "description": "The scene contract (scene.json) in the world frame "
                                       "of the poses: in GET /v1/maps/{map_id}, once "
                                       "structure is found; null elsewhere."}),
    ] = None
    warning: str | None = Field(None, description="In an append's answer: why the scene "
                                "stayed as it was (no room found in the frames yet, say); "
                                "null otherwise.")
    links: MapLinks

    @classmethod
    def from_record(cls, record: MapRecord, base: str, formats: list[str], expires_at: float,
                    scene: dict[str, Any] | None = None, warning: str | None = None) -> Map:
        """The API view of a stored map (``scene`` given by GET only)."""
        url = f"{base}/v1/maps/{record.id}"
        created, updated, expires = (_iso(record.created_at), _iso(record.updated_at),
                                     _iso(expires_at))
        assert created is not None and updated is not None and expires is not None
        return cls(
            id=record.id, frames=record.frames, revision=record.revision,
            created_at=created, updated_at=updated, expires_at=expires,
            read=MapReadOptions(**record.request.get("read", {})),
            params=record.request.get("params", {}),
            summary=MapSummary(**record.summary) if record.summary else None,
            scene=scene, warning=warning,
            links=MapLinks(self_=url, frames=f"{url}/frames",
                           exports={f: f"{url}/exports/{f}" for f in formats}),
        )


class MapList(BaseModel):
    """A page of the caller's maps, oldest first (without their scenes)."""

    model_config = ConfigDict(json_schema_extra={"examples": [{
        "items": [], "total": 3, "next": "/v1/maps?limit=2&cursor=2"}]})

    items: list[Map]
    total: int = Field(description="How many maps the caller has.")
    next: str | None = Field(description="URL of the next page, or null on the last one.")
