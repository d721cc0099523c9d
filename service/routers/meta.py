"""Formats, cameras, health, readiness and metrics."""

from __future__ import annotations

from typing import Annotated

from fastapi import APIRouter, Depends, Request
from fastapi.responses import JSONResponse, Response
from prometheus_client import CONTENT_TYPE_LATEST

from manhattan_mesh.core.camera import CAMERA_PRESETS
from manhattan_mesh.core.readers import list_formats
from manhattan_mesh.exporters.base import file_name
from manhattan_mesh.exporters.registry import get_exporter, list_exporters
from manhattan_mesh.service.routers.common import PROBLEMS, Caller
from manhattan_mesh.service.schemas import (
    CameraInfo,
    FormatInfo,
    Formats,
    Health,
    InputFormatInfo,
    Readiness,
)
from manhattan_mesh.service.state import ServiceState, get_state

router = APIRouter()
State = Annotated[ServiceState, Depends(get_state)]


@router.get("/v1/formats", tags=["formats"], response_model=Formats,
            responses=PROBLEMS((401,)), summary="The export and input formats")
def get_formats(caller: Caller) -> Formats:
    """What can be downloaded (the exporter registry) and uploaded (the readers)."""
    exports = [FormatInfo.from_info(i, file_name(get_exporter(i.name))) for i in list_exporters()]
    inputs = [InputFormatInfo(name=i.name, kind=i.kind, suffixes=list(i.suffixes),
                              description=i.description) for i in list_formats()]
    return Formats(exports=exports, inputs=inputs)


@router.get("/v1/cameras", tags=["formats"], response_model=list[CameraInfo],
            responses=PROBLEMS((401,)), summary="The camera presets")
def get_cameras(caller: Caller) -> list[CameraInfo]:
    """Camera presets for depth maps: intrinsics (px), depth scale and encoding."""
    return [CameraInfo.from_preset(p) for p in sorted(CAMERA_PRESETS.values(),
                                                       key=lambda p: p.name)]


@router.get("/healthz", tags=["operations"], response_model=Health, summary="Liveness")
def healthz() -> Health:
    """The process answers (no key needed)."""
    return Health()


@router.get("/readyz", tags=["operations"], response_model=Readiness,
            responses={503: {"model": Readiness, "description": "Not ready"}},
            summary="Readiness")
def readyz(state: State) -> JSONResponse:
    """The database answers, the data folder is writable and jobs can run (the dispatcher;
    in the distributed mode the sweeper and the broker)."""
    checks: dict[str, str] = {}
    counts = {"queued": 0, "running": 0}
    for name, probe in (("database", state.store.ping_database),
                        ("data_dir", state.store.ping_data_dir)):
        try:
            probe()
            checks[name] = "ok"
        except Exception as exc:
            checks[name] = f"{type(exc).__name__}: {exc}"
    if checks["database"] == "ok":
        counts = state.store.counts()
    checks.update(state.jobs.executor.checks())
    ready = all(v == "ok" for v in checks.values())
    body = Readiness(status="ready" if ready else "not ready", checks=checks,
                     queued=counts["queued"], running=counts["running"])
    return JSONResponse(body.model_dump(), status_code=200 if ready else 503)


@router.get("/metrics", tags=["operations"], summary="Prometheus metrics",
            responses={200: {"content": {CONTENT_TYPE_LATEST: {"schema": {"type": "string"}}},
                             "description": "Metrics in the Prometheus text format."}},
            response_class=Response)
def metrics(request: Request, state: State) -> Response:
    """Requests, job durations and outcomes, failures by reason, queue depth (no key needed)."""
    counts = state.store.counts()
    state.metrics.queue_depth.set(counts["queued"])
    state.metrics.running.set(counts["running"])
    return Response(state.metrics.render(), media_type=CONTENT_TYPE_LATEST)
