"""``/v1/reconstructions``: upload, status, list, delete, exports and the viewer page.

HTTP only: each route reads its request, calls the job layer
(``service.jobs.Jobs``) and turns its answer, or its error, into a response.
"""

from __future__ import annotations

import re
from pathlib import Path
from typing import Annotated, Any

import anyio
from fastapi import APIRouter, Depends, Header, Query, Request, Response
from fastapi.responses import FileResponse, HTMLResponse, JSONResponse
from starlette.datastructures import UploadFile
from starlette.exceptions import HTTPException as StarletteHTTPException

from manhattan_mesh.core.errors import InvalidInput
from manhattan_mesh.service.errors import ApiProblem
from manhattan_mesh.service.forms import (
    MAX_FIELD_BYTES,
    MAX_FIELDS,
    ExportQuery,
    parse_upload_form,
)
from manhattan_mesh.service.jobs import (
    Busy,
    JobNotFound,
    JobNotReady,
    KeyReused,
    Refused,
)
from manhattan_mesh.service.observability import request_id_var
from manhattan_mesh.service.openapi import UPLOAD_SCHEMA
from manhattan_mesh.service.routers.common import (
    EXPORT_RESPONSES,
    PROBLEMS,
    Caller,
    caller_or_none,
    download,
    multipart_problem,
)
from manhattan_mesh.service.schemas import Job, JobList
from manhattan_mesh.service.state import ServiceState, get_state
from manhattan_mesh.service.store import JobRecord
from manhattan_mesh.service.viewer import PAGE_HEADERS, render_page

router = APIRouter(prefix="/v1/reconstructions", tags=["reconstructions"])
State = Annotated[ServiceState, Depends(get_state)]

#: Largest list cursor: a job's sequence number is a signed 64-bit SQLite integer.
MAX_CURSOR = 2**63 - 1


# --- from the job layer's answers to HTTP -----------------------------------------------


def _base(state: ServiceState) -> str:
    """What links start with: the configured public URL, or nothing (relative links).

    Never the request's Host header, which the client chooses.
    """
    return state.settings.public_url or ""


def _job(state: ServiceState, record: JobRecord) -> Job:
    jobs = state.jobs
    return Job.from_record(record, _base(state), jobs.formats(), jobs.scene_path(record))


def _problem(exc: Exception) -> ApiProblem:
    """The problem of one of the job layer's errors."""
    if isinstance(exc, JobNotFound):
        return ApiProblem(404, "job_not_found", "Job not found",
                          f"there is no reconstruction {exc.job_id!r} (for this API key)")
    if isinstance(exc, JobNotReady):
        record = exc.record
        if record.status == "failed":
            return ApiProblem(409, "job_failed", "Job failed",
                              f"reconstruction {record.id} failed, so it has no exports: "
                              f"{(record.error or {}).get('detail', '')}")
        return ApiProblem(409, "job_not_ready", "Job not ready",
                          f"reconstruction {record.id} is {record.status}; exports are ready "
                          "once it has succeeded", headers={"Retry-After": "1"})
    if isinstance(exc, Busy):
        return ApiProblem(503, exc.code, exc.title, exc.detail,
                          headers={"Retry-After": str(exc.retry_after)})
    if isinstance(exc, KeyReused):
        return ApiProblem(422, "idempotency_key_reused", "Idempotency-Key reused",
                          f"Idempotency-Key {exc.key!r} was used for job {exc.existing} with a "
                          "different file or parameters; use a new key for a new upload")
    if isinstance(exc, Refused):
        return ApiProblem.from_document(exc.document)
    raise exc


def _prefer_wait(prefer: str | None, limit: float) -> float | None:
    """``Prefer: wait=N`` (RFC 7240), capped at ``limit`` seconds."""
    if not prefer:
        return None
    match = re.search(r"(?:^|[,;\s])wait\s*=\s*\"?(\d+(?:\.\d+)?)", prefer)
    return min(float(match.group(1)), limit) if match else None


_LAYER_ERRORS = (JobNotFound, JobNotReady, Busy, KeyReused, Refused)


# --- routes -------------------------------------------------------------------------


UPLOAD_BODY = {
    "requestBody": {
        "required": True,
        "content": {"multipart/form-data": {
            "schema": {"$ref": f"#/components/schemas/{UPLOAD_SCHEMA}"},
            "encoding": {"file": {"contentType": "application/octet-stream"}},
        }},
    },
    "parameters": [
        {"name": "Prefer", "in": "header", "required": False,
         "schema": {"type": "string", "examples": ["wait=10"]},
         "description": "RFC 7240 `wait=N`: wait up to N seconds and answer with the "
                        "finished job (201) when it is done in time."},
        {"name": "Idempotency-Key", "in": "header", "required": False,
         "schema": {"type": "string", "maxLength": 255},
         "description": "A retried upload with the same key returns the same job."},
    ],
}


@router.post(
    "", status_code=202, response_model=Job,
    summary="Upload a depth map, a point cloud or a posed depth sequence (a zip)",
    responses={
        201: {"model": Job, "description": "Done within `Prefer: wait` (or an earlier upload "
                                           "with this Idempotency-Key that is done)."},
        202: {"description": "Accepted: the job is queued; poll its Location."},
        **PROBLEMS((400, 401, 408, 413, 415, 422, 503)),
    },
    openapi_extra=UPLOAD_BODY,
)
async def create_reconstruction(request: Request, state: State, caller: Caller) -> JSONResponse:
    """Start a reconstruction of one uploaded file.

    The format comes from the file's bytes and name, or from `input_format`.
    A zip is a posed depth sequence, in the 7-Scenes layout
    (`frame-NNNNNN.depth.png` with `frame-NNNNNN.pose.txt`, a 4x4 camera-to-world
    matrix) or the TUM RGB-D one (`depth.txt`, `depth/`, `groundtruth.txt`; each
    frame takes the pose nearest in time, within 0.02 s), at its root or inside
    one top folder: its frames are fused into one map in the world frame of the
    poses, with the intrinsics and depth options of the form applied to every
    frame (TUM defaults to the `tum` preset). A zip with neither layout is a 415.
    Reading options and core parameters are form fields named like the
    command line's options, or one JSON part `params`. The file is decoded
    and checked before the job is accepted: a bad file is a 4xx now, never a
    failed job later.
    """
    jobs = state.jobs
    content_type = request.headers.get("content-type", "")
    if not content_type.startswith("multipart/form-data"):
        raise ApiProblem(415, "unsupported_media_type", "Unsupported media type",
                         "expected a multipart/form-data body with a 'file' part, got "
                         f"{content_type or 'no Content-Type'}")
    idempotency_key = request.headers.get("idempotency-key") or None
    try:
        # Before the body is read: a full queue refuses at once.
        await anyio.to_thread.run_sync(jobs.check_queue, caller, idempotency_key)
        try:
            form = await request.form(max_files=1, max_fields=MAX_FIELDS,
                                      max_part_size=MAX_FIELD_BYTES)
        except StarletteHTTPException as exc:  # Starlette answers every multipart error 400
            raise multipart_problem(str(exc.detail)) from None
        try:
            upload = form.get("file")
            if not isinstance(upload, UploadFile):
                got = "no 'file' part" if upload is None else "a plain field 'file'"
                raise InvalidInput(f"expected the upload as a file part named 'file', got {got}")
            job_request = parse_upload_form(
                {k: v for k, v in form.multi_items() if isinstance(v, str)})
            name = Path(upload.filename or "upload").name
            job_request["input_name"] = name
            record, created = await anyio.to_thread.run_sync(
                jobs.submit, caller, upload.file, name, job_request, idempotency_key,
                request_id_var.get())
        finally:
            await form.close()
    except _LAYER_ERRORS as exc:
        raise _problem(exc) from None
    wait = _prefer_wait(request.headers.get("prefer"), state.settings.wait_max)
    headers = {"Location": f"{_base(state)}/v1/reconstructions/{record.id}"}
    if wait is not None:
        headers["Preference-Applied"] = f"wait={wait:g}"
        record = await jobs.wait(record, wait)
    if not created:
        # An Idempotency-Key replay: the job an earlier upload made.
        headers["Idempotent-Replayed"] = "true"
    status = 201 if record.done else 202
    return JSONResponse(_job(state, record).model_dump(mode="json", by_alias=True),
                        status_code=status, headers=headers)


@router.get("", response_model=JobList, summary="The caller's jobs",
            responses=PROBLEMS((401, 422)))
def list_reconstructions(
    state: State, caller: Caller,
    limit: Annotated[int | None, Query(ge=1, le=1000, description="Jobs per page.")] = None,
    cursor: Annotated[int, Query(ge=0, le=MAX_CURSOR,
                                 description="Opaque: from the `next` link.")] = 0,
) -> JobList:
    """A page of the caller's jobs, oldest first; `next` links the following page."""
    size = limit or state.settings.page_size
    page = state.jobs.page(caller, size, cursor)
    next_url = None
    if page.next_cursor is not None:
        next_url = f"{_base(state)}/v1/reconstructions?limit={size}&cursor={page.next_cursor}"
    return JobList(items=[_job(state, r) for r in page.records], total=page.total,
                   next=next_url)


@router.get("/{job_id}", response_model=Job, summary="A job's status (and scene)",
            responses=PROBLEMS((401, 404)))
def get_reconstruction(job_id: str, state: State, caller: Caller) -> Job:
    """Status, progress and timings; the scene once succeeded, the problem once failed."""
    try:
        return _job(state, state.jobs.get(caller, job_id))
    except _LAYER_ERRORS as exc:
        raise _problem(exc) from None


@router.delete("/{job_id}", status_code=204, summary="Delete a job and its files",
               responses=PROBLEMS((401, 404)))
def delete_reconstruction(job_id: str, state: State, caller: Caller) -> Response:
    """The job, its upload and its exports are gone; a running one is stopped first."""
    try:
        state.jobs.delete(caller, job_id)
    except _LAYER_ERRORS as exc:
        raise _problem(exc) from None
    return Response(status_code=204)


@router.get("/{job_id}/exports/{format}", summary="Download an export",
            response_class=Response, responses=EXPORT_RESPONSES)
def get_export(
    job_id: str, format: str, state: State, caller: Caller,
    query: Annotated[ExportQuery, Query()],
    if_none_match: Annotated[str | None, Header()] = None,
) -> Response:
    """The export in `format`, generated once per option set and cached.

    Options as query parameters: `frame`, `include`, `detail`, `mtl`,
    `wall_thickness` (see the command line's `--frame` etc.). A posed sequence's
    exports are in the world frame of its poses unless `frame` says otherwise, and
    `frame_labels` gives its labels per frame (`labels.npz`); `frame=world` is a 422
    for any other job.
    """
    try:
        record = state.jobs.get(caller, job_id)
        sequence = record.input_kind == "sequence"
        export = state.jobs.export(caller, job_id, format,
                                   query.options("world" if sequence else "input"))
    except _LAYER_ERRORS as exc:
        raise _problem(exc) from None
    state.metrics.exports.labels(format.strip().lower(), export.cache).inc()
    return download(export.etag, export.download_name, "private, max-age=3600", if_none_match,
                    lambda headers: FileResponse(export.path, media_type=export.media_type,
                                                 headers=headers))


VIEWER_RESPONSES: dict[int | str, dict[str, Any]] = {
    200: {
        "description": "The page: the GLB in `<model-viewer>` beside the floor plan. It holds "
                       "no data of the job; it fetches the GLB and the floor plan itself.",
        "content": {"text/html": {"schema": {"type": "string"}}},
    },
    **PROBLEMS((401, 404, 409)),
}


@router.get("/{job_id}/viewer", summary="A page that shows the reconstruction",
            response_class=HTMLResponse, responses=VIEWER_RESPONSES)
def get_viewer(job_id: str, state: State,
               caller: Annotated[str | None, Depends(caller_or_none)]) -> HTMLResponse:
    """An HTML page for a browser: the room in 3-D (Google's `<model-viewer>`, served
    by this service) with its floor plan beside it. Clicking an element shows its id,
    class, dimensions and confidence; checkboxes hide the ceiling and the objects.

    With API keys, open it as `.../viewer#key=<key>`: the fragment never leaves the
    browser, and the page sends the key as a bearer token on its own requests. A
    request without a key then gets the page (the same for every job, holding nothing
    of it), which shows the service's answer to its requests; a request that carries
    a key is checked like any other (401, 404 another caller's job).
    """
    if caller is not None:
        try:
            record = state.jobs.get(caller, job_id)
            if record.status != "succeeded":
                raise JobNotReady(record)
        except _LAYER_ERRORS as exc:
            raise _problem(exc) from None
    return HTMLResponse(render_page(job_id), headers=PAGE_HEADERS)
