"""``/v1/maps``: map sessions: open, append posed frames, read, export, list, delete.

HTTP only: each route reads its request, calls the map layer
(``service.maps.Maps``) and turns its answer, or its error, into a response.
An append is synchronous: the answer is the map after the frame is fused.
"""

from __future__ import annotations

from pathlib import Path
from typing import Annotated, Any

import anyio
from fastapi import APIRouter, Depends, Header, Query, Request, Response
from fastapi.responses import JSONResponse
from starlette.datastructures import UploadFile
from starlette.exceptions import HTTPException as StarletteHTTPException

from manhattan_mesh.core.errors import InvalidInput
from manhattan_mesh.service.errors import ApiProblem
from manhattan_mesh.service.forms import MAX_FIELD_BYTES, MAX_FIELDS, ExportQuery
from manhattan_mesh.service.jobs import Busy, Refused
from manhattan_mesh.service.maps import (
    MapBusy,
    MapEmpty,
    MapFrameLimit,
    MapLimit,
    MapNotFound,
    Maps,
    parse_map_request,
    server_timing,
)
from manhattan_mesh.service.openapi import MAP_FRAME_SCHEMA
from manhattan_mesh.service.routers.common import (
    EXPORT_RESPONSES,
    PROBLEMS,
    Caller,
    download,
    multipart_problem,
)
from manhattan_mesh.service.routers.reconstructions import MAX_CURSOR
from manhattan_mesh.service.schemas import Map, MapCreate, MapList
from manhattan_mesh.service.state import ServiceState, get_state
from manhattan_mesh.service.store import MapRecord

router = APIRouter(prefix="/v1/maps", tags=["maps"])
State = Annotated[ServiceState, Depends(get_state)]


def _maps(state: ServiceState) -> Maps:
    maps: Maps = state.maps
    return maps


def _map(state: ServiceState, record: MapRecord, scene: dict[str, Any] | None = None,
         warning: str | None = None) -> Map:
    maps = _maps(state)
    return Map.from_record(record, state.settings.public_url or "", state.jobs.formats(),
                           maps.expires_at(record), scene, warning)


def _problem(exc: Exception) -> ApiProblem:
    """The problem of one of the map layer's errors."""
    if isinstance(exc, MapNotFound):
        return ApiProblem(404, "map_not_found", "Map not found",
                          f"there is no map {exc.map_id!r} (for this API key); maps not "
                          "appended to or read for MANHATTAN_MESH_MAP_IDLE_LIFETIME seconds "
                          "are removed")
    if isinstance(exc, MapFrameLimit):
        return ApiProblem(409, "map_frame_limit", "Map frame limit reached",
                          f"map {exc.map_id} holds {exc.limit} frames, the most a map takes "
                          f"(MANHATTAN_MESH_MAP_MAX_FRAMES={exc.limit}); open a new map to "
                          "go on", limit=exc.limit)
    if isinstance(exc, MapLimit):
        return ApiProblem(409, "map_limit", "Too many maps",
                          f"this API key holds {exc.limit} maps, the most it may "
                          f"(MANHATTAN_MESH_MAX_MAPS={exc.limit}); delete one to open another",
                          limit=exc.limit)
    if isinstance(exc, MapEmpty):
        return ApiProblem(409, "map_empty", "Map has no structure yet",
                          f"map {exc.record.id} has {exc.record.frames} frame(s) and no room "
                          "structure found in them yet, so it has no exports; append more "
                          "frames (its revision turns 1 when structure is found)")
    if isinstance(exc, MapBusy):
        return ApiProblem(503, "map_busy", "Map busy",
                          f"another request kept map {exc.map_id} for {exc.seconds:g} s "
                          "(MANHATTAN_MESH_MAP_LOCK_TIMEOUT); retry in about 1 s",
                          headers={"Retry-After": "1"})
    if isinstance(exc, Busy):
        return ApiProblem(503, exc.code, exc.title, exc.detail,
                          headers={"Retry-After": str(exc.retry_after)})
    if isinstance(exc, Refused):
        return ApiProblem.from_document(exc.document)
    raise exc


_LAYER_ERRORS = (MapNotFound, MapFrameLimit, MapLimit, MapEmpty, MapBusy, Busy, Refused)

#: OpenAPI links from a map's answer to what can be done with it.
MAP_LINKS = {
    name: {"operationId": operation, "parameters": {"map_id": "$response.body#/id"},
           "description": description}
    for name, operation, description in (
        ("GetMap", "get_map", "The map's scene and counts."),
        ("AppendMapFrame", "append_map_frame", "Fuse another posed depth frame."),
        ("GetMapExport", "get_map_export", "An export of the map, once it has structure."),
        ("DeleteMap", "delete_map", "Delete the map and its files."),
    )
}


# --- routes -------------------------------------------------------------------------


@router.post(
    "", status_code=201, response_model=Map, summary="Open a map session",
    responses={201: {"description": "The map, empty; append frames to `links.frames`.",
                     "links": MAP_LINKS},
               **PROBLEMS((401, 409, 415, 422))},
)
def create_map(body: MapCreate, state: State, caller: Caller) -> JSONResponse:
    """Open a map for a camera: its intrinsics (or a camera preset), the encoding of its
    depth frames and core parameters, named as the upload form names them.

    Then `POST` posed depth frames to `/v1/maps/{map_id}/frames`. A caller may hold
    MANHATTAN_MESH_MAX_MAPS maps (one more is 409 `map_limit`); a map not used for
    MANHATTAN_MESH_MAP_IDLE_LIFETIME seconds is removed.
    """
    values = body.model_dump(exclude_unset=True, exclude_none=True)
    try:
        record = _maps(state).create(caller, parse_map_request(values))
    except _LAYER_ERRORS as exc:
        raise _problem(exc) from None
    headers = {"Location": f"{state.settings.public_url or ''}/v1/maps/{record.id}"}
    return JSONResponse(_map(state, record).model_dump(mode="json", by_alias=True),
                        status_code=201, headers=headers)


@router.get("", response_model=MapList, summary="The caller's maps",
            responses=PROBLEMS((401, 422)))
def list_maps(
    state: State, caller: Caller,
    limit: Annotated[int | None, Query(ge=1, le=1000, description="Maps per page.")] = None,
    cursor: Annotated[int, Query(ge=0, le=MAX_CURSOR,
                                 description="Opaque: from the `next` link.")] = 0,
) -> MapList:
    """A page of the caller's maps, oldest first, without their scenes; `next` links the
    following page. Listing does not count as using a map."""
    size = limit or state.settings.page_size
    page = _maps(state).page(caller, size, cursor)
    next_url = None
    if page.next_cursor is not None:
        base = state.settings.public_url or ""
        next_url = f"{base}/v1/maps?limit={size}&cursor={page.next_cursor}"
    return MapList(items=[_map(state, r) for r in page.records], total=page.total,
                   next=next_url)


@router.get("/{map_id}", response_model=Map, summary="A map's scene and counts",
            responses=PROBLEMS((401, 404)))
def get_map(map_id: str, state: State, caller: Caller) -> Map:
    """The current scene (the scene contract, in the world frame of the poses), its
    summary, frames and revision."""
    try:
        maps = _maps(state)
        record = maps.get(caller, map_id)
        return _map(state, record, maps.scene(record))
    except _LAYER_ERRORS as exc:
        raise _problem(exc) from None


@router.delete("/{map_id}", status_code=204, summary="Delete a map and its files",
               responses=PROBLEMS((401, 404, 503)))
def delete_map(map_id: str, state: State, caller: Caller) -> Response:
    """The map, its state and its exports are gone (an append in progress finishes first)."""
    try:
        _maps(state).delete(caller, map_id)
    except _LAYER_ERRORS as exc:
        raise _problem(exc) from None
    return Response(status_code=204)


FRAME_BODY = {
    "requestBody": {
        "required": True,
        "content": {"multipart/form-data": {
            "schema": {"$ref": f"#/components/schemas/{MAP_FRAME_SCHEMA}"},
            "encoding": {"file": {"contentType": "application/octet-stream"}},
        }},
    },
}


@router.post(
    "/{map_id}/frames", response_model=Map, summary="Append a posed depth frame",
    responses={200: {"description": "The map with the frame fused: its frames, revision "
                                    "and summary. `Server-Timing` says where the time went.",
                     "headers": {"Server-Timing": {"schema": {"type": "string"},
                                                   "description": "decode, wait, fuse, save, "
                                                                  "total (ms)."}},
                     "links": MAP_LINKS},
               **PROBLEMS((400, 401, 404, 408, 409, 413, 415, 422, 503))},
    openapi_extra=FRAME_BODY,
)
async def append_map_frame(map_id: str, request: Request, state: State,
                           caller: Caller) -> JSONResponse:
    """Fuse one depth frame, taken from `pose` (16 numbers, row-major: the 4x4
    camera-to-world transform, metres), into the map, and update its scene.

    The file is any depth format the readers take (png, pgm, tiff, an (H, W) npy), read
    with the map's intrinsics and encoding. The answer comes once the frame is fused:
    element ids stay as they were (a wall keeps its id as it grows; a new wall gets a
    new one). A malformed pose or frame is 422, naming the frame; an append past
    MANHATTAN_MESH_MAP_MAX_FRAMES is 409 `map_frame_limit`. Appends to one map are
    taken one at a time.
    """
    content_type = request.headers.get("content-type", "")
    if not content_type.startswith("multipart/form-data"):
        raise ApiProblem(415, "unsupported_media_type", "Unsupported media type",
                         "expected a multipart/form-data body with a 'file' part and a "
                         f"'pose' field, got {content_type or 'no Content-Type'}")
    try:
        form = await request.form(max_files=1, max_fields=MAX_FIELDS,
                                  max_part_size=MAX_FIELD_BYTES)
    except StarletteHTTPException as exc:  # Starlette answers every multipart error 400
        raise multipart_problem(str(exc.detail)) from None
    try:
        upload = form.get("file")
        if not isinstance(upload, UploadFile):
            got = "no 'file' part" if upload is None else "a plain field 'file'"
            raise InvalidInput(f"expected the depth frame as a file part named 'file', got {got}")
        pose = form.get("pose")
        if pose is not None and not isinstance(pose, str):
            raise InvalidInput("expected 'pose' as a plain field of 16 numbers, got a file")
        name = form.get("name")
        frame_name = (name if isinstance(name, str) and name.strip()
                      else Path(upload.filename or "frame").name)
        data = await upload.read()
        try:
            appended = await anyio.to_thread.run_sync(
                _maps(state).append, caller, map_id, data, frame_name, pose)
        except _LAYER_ERRORS as exc:
            raise _problem(exc) from None
    finally:
        await form.close()
    for stage, ms in appended.timings_ms.items():
        state.metrics.map_append_seconds.labels(stage.removesuffix("_ms")).observe(ms / 1000)
    headers = {"Server-Timing": server_timing(appended.timings_ms)}
    body = _map(state, appended.record, warning=appended.warning)
    return JSONResponse(body.model_dump(mode="json", by_alias=True), headers=headers)


@router.get("/{map_id}/exports/{format}", summary="Download an export of a map",
            response_class=Response, responses=EXPORT_RESPONSES)
def get_map_export(
    map_id: str, format: str, state: State, caller: Caller,
    query: Annotated[ExportQuery, Query()],
    if_none_match: Annotated[str | None, Header()] = None,
) -> Response:
    """The map as it stands, in `format` (every format of GET /v1/formats).

    Options as for a job's export (`frame`, `include`, `detail`, `mtl`,
    `wall_thickness`, ...); `frame` defaults to `world`, the poses' frame. The `ETag`
    is a hash of the bytes: it changes only when the export's content does.
    """
    try:
        # A map is a posed sequence: its input frame is the world of its poses.
        export = _maps(state).export(caller, map_id, format, query.options("world"))
    except _LAYER_ERRORS as exc:
        raise _problem(exc) from None
    state.metrics.exports.labels(format.strip().lower(), export.cache).inc()
    # no-cache: a map changes; the ETag revalidates it.
    return download(export.etag, export.download_name, "private, no-cache", if_none_match,
                    lambda headers: Response(export.content, media_type=export.media_type,
                                             headers=headers))
