"""``/v1/reconstructions``: upload, status, list, delete, and exports."""

from __future__ import annotations

import asyncio
import hashlib
import json
import math
import re
import shutil
import time
from pathlib import Path
from typing import Annotated, Any

import anyio
from fastapi import APIRouter, Depends, Header, Query, Request, Response
from fastapi.responses import FileResponse, JSONResponse
from starlette.datastructures import UploadFile
from starlette.exceptions import HTTPException as StarletteHTTPException

from core.camera import Intrinsics, get_camera_preset
from core.errors import InputTooLarge, InvalidInput
from core.inputs import parse_vector3, up_vector
from core.params import Parameters
from core.readers import SNIFF_BYTES, sniff_format
from exporters.base import ExportOptions, file_name, media_type
from exporters.registry import available_names, get_exporter
from service import worker
from service.errors import ApiProblem
from service.observability import request_id_var
from service.openapi import UPLOAD_SCHEMA
from service.routers.common import PROBLEMS, Caller
from service.runner import ChildFailed, DecodersBusy, SlotsBusy, job_limits
from service.schemas import Job, JobList
from service.state import ServiceState, get_state
from service.store import IdempotencyConflict, JobRecord

router = APIRouter(prefix="/v1/reconstructions", tags=["reconstructions"])
State = Annotated[ServiceState, Depends(get_state)]

#: Form fields that are reading options (the rest of the form is core parameters).
READ_FIELDS = ("input_format", "intrinsics", "camera", "depth_scale", "depth_encoding")
#: Largest non-file form part, bytes (a params JSON, a number).
MAX_FIELD_BYTES = 64 * 1024
#: Most non-file form parts.
MAX_FIELDS = 200
_COPY_CHUNK = 1 << 20
#: Longest an export waits for a free worker process (exports go ahead of queued jobs), s.
EXPORT_SLOT_WAIT = 30.0
#: Largest list cursor: a job's sequence number is a signed 64-bit SQLite integer.
MAX_CURSOR = 2**63 - 1


# --- helpers ------------------------------------------------------------------------


def _base(request: Request) -> str:
    """What links start with: the configured public URL, or nothing (relative links).

    Never the request's Host header, which the client chooses.
    """
    return get_state(request).settings.public_url or ""


def _job(state: ServiceState, request: Request, record: JobRecord) -> Job:
    path = state.store.job_dir(record.id) / worker.SCENE_FILE
    return Job.from_record(record, _base(request), list(available_names()), path)


def _not_found(job_id: str) -> ApiProblem:
    return ApiProblem(404, "job_not_found", "Job not found",
                      f"there is no reconstruction {job_id!r} (for this API key)")


def _vector3(text: str, what: str) -> list[float]:
    values = parse_vector3(text, what)  # the command line's parser, the same message
    up_vector(values, what)  # checked now, as the pipeline would: a 422, not a failed job
    return list(values)


def _text(value: Any) -> str:
    """A reading option as text; a JSON list (``[fx, fy, cx, cy]``) joined with commas."""
    if isinstance(value, list):
        return ",".join(str(v) for v in value)
    return str(value)


def parse_request(fields: dict[str, str]) -> dict[str, Any]:
    """Form fields (and the ``params`` JSON part) as a validated job request.

    Raises InvalidInput (422) with what was expected and what came.
    """
    merged: dict[str, Any] = {}
    if "params" in fields:
        try:
            document = json.loads(fields["params"])
        except json.JSONDecodeError as exc:
            raise InvalidInput(f"params must be a JSON object, got invalid JSON: {exc}") from exc
        except RecursionError:
            raise InvalidInput(
                "params must be a JSON object of parameter names and values, got JSON nested "
                "too deeply to read") from None
        if not isinstance(document, dict):
            raise InvalidInput(f"params must be a JSON object, got {type(document).__name__}")
        merged.update(document)
    merged.update({k: v for k, v in fields.items() if k != "params"})
    read: dict[str, Any] = {}
    for name in READ_FIELDS:
        if merged.get(name) not in (None, ""):
            read[name] = merged.pop(name)
        else:
            merged.pop(name, None)
    # A JSON ``params`` part may hold any JSON value: the readers take text.
    for name in ("input_format", "intrinsics", "camera", "depth_encoding"):
        if name in read:
            read[name] = _text(read[name])
    if "intrinsics" in read:
        Intrinsics.parse(read["intrinsics"])  # checked now: a 422, not a failed job
    if "camera" in read:
        read["camera"] = get_camera_preset(read["camera"]).name
    if "depth_scale" in read:
        try:
            if isinstance(read["depth_scale"], bool):
                raise TypeError("a boolean is not a depth scale")
            scale = float(read["depth_scale"])
        except (TypeError, ValueError) as exc:
            raise InvalidInput(
                f"depth_scale must be a positive number, got {read['depth_scale']!r}") from exc
        if not math.isfinite(scale) or scale <= 0:
            raise InvalidInput(f"depth_scale must be a positive number, got {scale!r}")
        read["depth_scale"] = scale
    gravity = merged.pop("gravity", None)
    if isinstance(gravity, list):
        gravity = ",".join(str(v) for v in gravity)
    request: dict[str, Any] = {"read": read}
    if gravity not in (None, ""):
        request["gravity"] = _vector3(str(gravity), "gravity")
    params = Parameters.from_mapping(merged)
    request["params"] = {k: v for k, v in params.to_dict().items()
                         if v != getattr(Parameters(), k) or k in merged}
    return request


def _prefer_wait(prefer: str | None, limit: float) -> float | None:
    """``Prefer: wait=N`` (RFC 7240), capped at ``limit`` seconds."""
    if not prefer:
        return None
    match = re.search(r"(?:^|[,;\s])wait\s*=\s*\"?(\d+(?:\.\d+)?)", prefer)
    return min(float(match.group(1)), limit) if match else None


def _save_upload(upload: UploadFile, target: Path, max_bytes: int) -> tuple[int, str]:
    """Copy the upload to ``target``; its size and SHA-256. 413 past ``max_bytes``."""
    digest = hashlib.sha256()
    size = 0
    upload.file.seek(0)
    with open(target, "wb") as out:
        while chunk := upload.file.read(_COPY_CHUNK):
            size += len(chunk)
            if size > max_bytes:
                raise InputTooLarge(
                    f"the uploaded file holds more than {max_bytes} bytes; the limit is "
                    f"{max_bytes} bytes (MANHATTAN_MESH_MAX_UPLOAD_BYTES)")
            digest.update(chunk)
            out.write(chunk)
    if size == 0:
        raise InvalidInput("the uploaded file is empty; expected a depth map or a point cloud")
    return size, digest.hexdigest()


def _multipart_problem(message: str) -> ApiProblem:
    """A multipart body Starlette cannot parse, as the problem it is (413, 422 or 400)."""
    if "exceeded maximum size" in message:
        return ApiProblem(413, "input_too_large", "Input too large",
                          f"a form field may hold at most {MAX_FIELD_BYTES} bytes (only the "
                          f"'file' part may be larger), got a larger one: {message}")
    if message.startswith(("Too many files", "Too many fields")):
        return ApiProblem(422, "invalid_input", "Invalid input",
                          f"expected one file part named 'file' and at most {MAX_FIELDS} "
                          f"fields, got more: {message}")
    return ApiProblem(400, "bad_request", "Bad request",
                      f"expected a multipart/form-data body, got one that cannot be parsed: "
                      f"{message}")


def _suffix(name: str) -> str:
    suffix = Path(name).suffix.lower()
    return suffix if re.fullmatch(r"\.[a-z0-9]{1,8}", suffix) else ""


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
    "", status_code=202, response_model=Job, summary="Upload a depth map or a point cloud",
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
    Reading options and core parameters are form fields named like the
    command line's options, or one JSON part `params`. The file is read (and
    so checked) before the job is accepted: a bad file is a 415 or 422 now,
    never a failed job later.
    """
    settings = state.settings
    content_type = request.headers.get("content-type", "")
    if not content_type.startswith("multipart/form-data"):
        raise ApiProblem(415, "unsupported_media_type", "Unsupported media type",
                         "expected a multipart/form-data body with a 'file' part, got "
                         f"{content_type or 'no Content-Type'}")
    counts = await anyio.to_thread.run_sync(state.store.counts)
    key = request.headers.get("idempotency-key")
    if counts["queued"] >= settings.queue_size:  # before reading the body
        replay = None
        if key:
            replay = await anyio.to_thread.run_sync(state.store.get_by_key, caller, key)
        if replay is None:
            raise _queue_full(counts["queued"], settings.queue_size, settings.workers)
    try:
        form = await request.form(max_files=1, max_fields=MAX_FIELDS,
                                  max_part_size=MAX_FIELD_BYTES)
    except StarletteHTTPException as exc:  # Starlette answers every multipart error 400
        raise _multipart_problem(str(exc.detail)) from None
    try:
        upload = form.get("file")
        if not isinstance(upload, UploadFile):
            got = "no 'file' part" if upload is None else "a plain field 'file'"
            raise InvalidInput(f"expected the upload as a file part named 'file', got {got}")
        fields = {k: v for k, v in form.multi_items() if isinstance(v, str)}
        job_request = parse_request(fields)
        name = Path(upload.filename or "upload").name
        job_request["input_name"] = name
        idempotency_key = request.headers.get("idempotency-key") or None
        if idempotency_key is not None and len(idempotency_key) > 255:
            raise InvalidInput("Idempotency-Key must be at most 255 characters")
        record, created = await anyio.to_thread.run_sync(
            _accept, state, caller, upload, name, job_request, idempotency_key)
    finally:
        await form.close()
    if created:
        state.dispatcher.notify()
    wait = _prefer_wait(request.headers.get("prefer"), settings.wait_max)
    headers = {"Location": f"{_base(request)}/v1/reconstructions/{record.id}"}
    if wait is not None:
        headers["Preference-Applied"] = f"wait={wait:g}"
        deadline = time.monotonic() + wait
        while not record.done and time.monotonic() < deadline:
            await asyncio.sleep(0.05)
            fresh = await anyio.to_thread.run_sync(state.store.get, record.id)
            if fresh is None:
                break
            record = fresh
    if not created:
        # An Idempotency-Key replay: the job an earlier upload made.
        headers["Idempotent-Replayed"] = "true"
    job = _job(state, request, record)
    status = 201 if record.done else 202
    return JSONResponse(job.model_dump(mode="json", by_alias=True), status_code=status,
                        headers=headers)


def _queue_full(queued: int, size: int, workers: int) -> ApiProblem:
    retry = max(1, math.ceil(queued / max(workers, 1)))
    return ApiProblem(503, "queue_full", "Queue full",
                      f"{queued} jobs are waiting (the limit is {size}); retry in about "
                      f"{retry} s", headers={"Retry-After": str(retry)})


def _accept(state: ServiceState, caller: str, upload: UploadFile, name: str,
            job_request: dict[str, Any], idempotency_key: str | None) -> tuple[JobRecord, bool]:
    """Save, read (to check) and queue the upload; the job, and whether it is new."""
    settings, store = state.settings, state.store
    job_id = store.new_id()
    job_dir = store.job_dir(job_id)
    job_dir.mkdir(parents=True)
    try:
        path = job_dir / f"input{_suffix(name)}"
        size, digest = _save_upload(upload, path, settings.max_upload_bytes)
        limits = job_limits(settings.max_upload_bytes, settings.max_points,
                            settings.max_pixels)
        # Decoded and checked in a child (time and memory limits): never in this process.
        try:
            kind = state.decoders.check(str(path), job_request, limits, name)
        except ChildFailed as exc:
            raise ApiProblem.from_document(exc.problem) from None
        except DecodersBusy as exc:
            raise ApiProblem(503, "decoders_busy", "Busy decoding",
                             f"{exc}; retry in about 1 s", headers={"Retry-After": "1"}) from None
        with open(path, "rb") as head:  # the signature only, not the whole upload again
            sniffed = sniff_format(head.read(SNIFF_BYTES), name)
        fmt = job_request["read"].get("input_format") or sniffed or "unknown"
        request_hash = hashlib.sha256(
            (digest + json.dumps(job_request, sort_keys=True)).encode()).hexdigest()
        # The upload's request id goes with the job, so the worker's log lines carry it
        # (after hashing: a retry has another request id but is the same request).
        job_request = {**job_request, "request_id": request_id_var.get()}
        record = JobRecord(
            id=job_id, owner=caller, status="queued", created_at=time.time(),
            input_name=name, input_format=str(fmt),
            input_kind=kind,
            input_bytes=size, request=job_request, request_hash=request_hash,
            idempotency_key=idempotency_key,
        )
        try:
            with state.accept_lock:
                # Checked again here, one upload at a time: the queue's bound is exact.
                queued = store.counts()["queued"]
                replay = idempotency_key is not None and store.get_by_key(
                    caller, idempotency_key) is not None
                if queued >= settings.queue_size and not replay:
                    raise _queue_full(queued, settings.queue_size, settings.workers)
                stored, created = store.create(record)
        except IdempotencyConflict as exc:
            raise ApiProblem(
                422, "idempotency_key_reused", "Idempotency-Key reused",
                f"Idempotency-Key {idempotency_key!r} was used for job {exc.existing.id} "
                "with a different file or parameters; use a new key for a new upload",
            ) from None
    except BaseException:
        shutil.rmtree(job_dir, ignore_errors=True)
        raise
    if not created:
        shutil.rmtree(job_dir, ignore_errors=True)
    return stored, created


@router.get("", response_model=JobList, summary="The caller's jobs",
            responses=PROBLEMS((401, 422)))
def list_reconstructions(
    request: Request, state: State, caller: Caller,
    limit: Annotated[int | None, Query(ge=1, le=1000, description="Jobs per page.")] = None,
    cursor: Annotated[int, Query(ge=0, le=MAX_CURSOR,
                                 description="Opaque: from the `next` link.")] = 0,
) -> JobList:
    """A page of the caller's jobs, oldest first; `next` links the following page."""
    size = limit or state.settings.page_size
    records = state.store.list(caller, size + 1, cursor)
    more = len(records) > size
    records = records[:size]
    next_url = None
    if more:
        next_url = f"{_base(request)}/v1/reconstructions?limit={size}&cursor={records[-1].seq}"
    return JobList(items=[_job(state, request, r) for r in records],
                   total=state.store.count(caller), next=next_url)


@router.get("/{job_id}", response_model=Job, summary="A job's status (and scene)",
            responses=PROBLEMS((401, 404)))
def get_reconstruction(job_id: str, request: Request, state: State, caller: Caller) -> Job:
    """Status, progress and timings; the scene once succeeded, the problem once failed."""
    record = state.store.get(job_id, caller)
    if record is None:
        raise _not_found(job_id)
    return _job(state, request, record)


@router.delete("/{job_id}", status_code=204, summary="Delete a job and its files",
               responses=PROBLEMS((401, 404)))
def delete_reconstruction(job_id: str, state: State, caller: Caller) -> Response:
    """The job, its upload and its exports are gone; a running one is stopped first."""
    record = state.store.get(job_id, caller)
    if record is None:
        raise _not_found(job_id)
    state.dispatcher.cancel(job_id)
    state.store.delete(job_id)
    return Response(status_code=204)


EXPORT_RESPONSES: dict[int | str, dict[str, Any]] = {
    200: {
        "description": "The file, with the format's media type (see GET /v1/formats).",
        # service.openapi lists every registered exporter's media type here.
        "content": {"application/octet-stream": {"schema": {"type": "string",
                                                            "format": "binary"}}},
        "headers": {
            "ETag": {"schema": {"type": "string"}, "description": "Strong validator."},
            "Content-Disposition": {"schema": {"type": "string"}},
        },
    },
    304: {"description": "Not modified (If-None-Match)."},
    **PROBLEMS((401, 404, 409, 422, 503, 504)),
}


@router.get("/{job_id}/exports/{format}", summary="Download an export",
            response_class=Response, responses=EXPORT_RESPONSES)
def get_export(
    job_id: str, format: str, request: Request, state: State, caller: Caller,
    frame: Annotated[str, Query(description="input (overlays the upload) or aligned (z up)",
                                pattern="^(input|aligned)$")] = "input",
    include: Annotated[str, Query(description="structure, objects or both",
                                  pattern="^(structure|objects|both)$")] = "both",
    detail: Annotated[str, Query(description="objects as cuboids or as detail meshes",
                                 pattern="^(cuboids|mesh)$")] = "cuboids",
    mtl: Annotated[bool, Query(description="obj: zip the OBJ with its MTL")] = True,
    wall_thickness: Annotated[float, Query(ge=0.01, le=1.0, allow_inf_nan=False,
                                           description="m")] = 0.1,
    if_none_match: Annotated[str | None, Header()] = None,
) -> Response:
    """The export in `format`, generated once per option set and cached.

    Options as query parameters: `frame`, `include`, `detail`, `mtl`,
    `wall_thickness` (see the command line's `--frame` etc.).
    """
    record = state.store.get(job_id, caller)
    if record is None:
        raise _not_found(job_id)
    exporter = get_exporter(format)  # UnknownExporter -> 404 listing the formats
    if record.status != "succeeded":
        if record.status == "failed":
            raise ApiProblem(409, "job_failed", "Job failed",
                             f"reconstruction {job_id} failed, so it has no exports: "
                             f"{(record.error or {}).get('detail', '')}")
        raise ApiProblem(409, "job_not_ready", "Job not ready",
                         f"reconstruction {job_id} is {record.status}; exports are ready once "
                         "it has succeeded", headers={"Retry-After": "1"})
    options = ExportOptions(frame=frame, include=include, detail=detail,  # type: ignore[arg-type]
                            mtl=mtl, wall_thickness=wall_thickness)
    key = json.dumps({"frame": frame, "include": include, "detail": detail, "mtl": mtl,
                      "wall_thickness": wall_thickness}, sort_keys=True)
    digest = hashlib.sha256(f"{exporter.name}{key}".encode()).hexdigest()[:16]
    job_dir = state.store.job_dir(job_id)
    exports = job_dir / worker.EXPORTS_DIR
    exports.mkdir(exist_ok=True)
    download = file_name(exporter, options)
    path = exports / f"{exporter.name}-{digest}{Path(download).suffix}"
    cache = "hit"
    with state.export_lock(str(path)):
        if not path.exists():
            cache = "miss"
            try:
                state.dispatcher.call(
                    worker.run_export, (str(job_dir), exporter.name, json.loads(key), str(path)),
                    state.settings.export_time_limit, f"the {exporter.name} export",
                    wait=EXPORT_SLOT_WAIT)
            except ChildFailed as exc:
                raise ApiProblem.from_document(exc.problem) from None
            except SlotsBusy as exc:
                raise ApiProblem(503, "workers_busy", "Workers busy",
                                 f"the export could not start: {exc}; retry in about 5 s",
                                 headers={"Retry-After": "5"}) from None
            path.with_suffix(path.suffix + ".etag").unlink(missing_ok=True)
        tag_file = path.with_suffix(path.suffix + ".etag")
        if not tag_file.exists():  # a new export, or a tag file lost
            tag_file.write_text(hashlib.sha256(path.read_bytes()).hexdigest()[:32])
    etag = '"' + tag_file.read_text().strip() + '"'
    state.metrics.exports.labels(exporter.name, cache).inc()
    cache_control = "private, max-age=3600"
    if if_none_match is not None and _etag_matches(etag, if_none_match):
        # RFC 9110 15.4.5: a 304 carries the validators and caching fields of the 200.
        return Response(status_code=304, headers={"ETag": etag, "Cache-Control": cache_control})
    return FileResponse(
        path, media_type=media_type(exporter, options),
        headers={"ETag": etag, "Cache-Control": cache_control,
                 "Content-Disposition": f'attachment; filename="{download}"'},
    )


def _etag_matches(etag: str, if_none_match: str) -> bool:
    """RFC 9110 13.1.2: ``*``, or any listed tag equal by the weak comparison."""
    tags = [t.strip() for t in if_none_match.split(",")]
    return "*" in tags or etag in [t.removeprefix("W/") for t in tags]


