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

from pydantic import BaseModel, ConfigDict, Field, WithJsonSchema

from manhattan_mesh.core.camera import CameraPreset
from manhattan_mesh.exporters.registry import ExporterInfo
from manhattan_mesh.service.store import JobRecord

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
