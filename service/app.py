"""``create_app()``: the HTTP service, wired (STYLE.md section 5).

Nothing happens at import time; uvicorn runs ``create_app`` with
``--factory`` (``manhattan-mesh serve`` does). The app's lifespan opens the
job store and starts the dispatcher; reconstruction and exports run in
worker processes (``service.runner``), never on the event loop.
"""

from __future__ import annotations

import logging
from collections.abc import AsyncIterator, Awaitable, Callable
from contextlib import asynccontextmanager
from importlib import metadata
from typing import Any

from fastapi import FastAPI, Request, Response
from fastapi.middleware.cors import CORSMiddleware

from manhattan_mesh.service import errors
from manhattan_mesh.service.jobs import EmbeddedExecutor, Executor, Jobs, LocalArtifacts
from manhattan_mesh.service.limits import BodyLimit
from manhattan_mesh.service.maps import Maps
from manhattan_mesh.service.observability import Metrics, request_middleware
from manhattan_mesh.service.openapi import build_openapi
from manhattan_mesh.service.problems import problem
from manhattan_mesh.service.routers import assets, maps, meta, reconstructions
from manhattan_mesh.service.runner import Decoders, Dispatcher, job_limits
from manhattan_mesh.service.schemas import Problem
from manhattan_mesh.service.settings import Settings, get_settings
from manhattan_mesh.service.state import ServiceState
from manhattan_mesh.service.store import open_store

logger = logging.getLogger(__name__)

DESCRIPTION = """\
Upload a depth map or a point cloud of a room; get back its Manhattan frame,
floor, walls, ceiling and objects (the scene contract, `scene.json`) and
download them as watertight, labelled OBJ, glTF, USD or PLY. Or open a map
and stream posed depth frames into it: the scene grows as frames come, and
its element ids stay put.

Every error is RFC 9457 `application/problem+json`. When the service has API
keys, send one as `Authorization: Bearer <key>` or `X-API-Key: <key>`;
each key sees only its own jobs.
"""

TAGS = [
    {"name": "reconstructions", "description": "Jobs: upload, poll, download, delete."},
    {"name": "maps", "description": "Map sessions: open a map, append posed depth frames as "
                                    "a robot moves, read and download the growing scene."},
    {"name": "formats", "description": "What can be uploaded and downloaded."},
    {"name": "operations", "description": "Health, readiness and metrics (no key needed)."},
]


def _version() -> str:
    try:
        return metadata.version("manhattan-mesh")
    except metadata.PackageNotFoundError:
        return "0.0.0"


def host_allowed(host: str, allowed: list[str]) -> bool:
    """Whether a Host header (port dropped) is one of ``allowed`` (``*.x`` is x's subdomains)."""
    name = host.rsplit(":", 1)[0] if not host.endswith("]") else host
    name = name.lower()
    for pattern in allowed:
        pattern = pattern.lower()
        if name == pattern or (pattern.startswith("*.") and name.endswith(pattern[1:])):
            return True
    return False


def host_check(allowed: list[str]) -> Callable[
    [Request, Callable[[Request], Awaitable[Response]]], Awaitable[Response]
]:
    """HTTP middleware: a Host header not in ``allowed`` is a 400 problem."""

    async def middleware(request: Request,
                         call_next: Callable[[Request], Awaitable[Response]]) -> Response:
        host = request.headers.get("host", "")
        if not host_allowed(host, allowed):
            return errors.problem_response(problem(
                400, "invalid_host", "Invalid host",
                f"the Host header {host!r} is not one this service answers to; expected one "
                f"of {', '.join(allowed)} (MANHATTAN_MESH_ALLOWED_HOSTS)"), request)
        return await call_next(request)

    return middleware


def _both(first: Callable[..., None], second: Callable[..., None]) -> Callable[..., None]:
    def call(*args: Any) -> None:
        first(*args)
        second(*args)

    return call


def create_app(settings: Settings | None = None) -> FastAPI:
    """The service as an ASGI app; ``settings`` default to the environment's."""
    settings = settings if settings is not None else get_settings()
    store = open_store(settings.database_url or settings.database_path, settings.data_dir)
    metrics = Metrics()
    dispatcher = Dispatcher(
        store, settings.workers, settings.job_time_limit,
        job_limits(settings.max_upload_bytes, settings.max_points, settings.max_pixels,
                   settings.max_sequence_frames),
        on_finish=metrics.job_finished, lease=settings.job_lease,
        max_attempts=settings.max_attempts,
    )
    decoders = Decoders(settings.max_decodes, settings.decode_time_limit,
                        settings.decode_memory_bytes)
    executor: Executor
    celery = None
    if settings.broker_url is not None:
        from manhattan_mesh.service.distributed import CeleryExecutor

        executor = celery = CeleryExecutor(settings, store, decoders)
    else:
        executor = EmbeddedExecutor(dispatcher, decoders)
    jobs = Jobs(settings, store, LocalArtifacts(store.jobs_dir), executor)
    # A job finished here (or, distributed, a job accepted here finished on a worker):
    # its metrics, and the requests waiting for it look at once.
    dispatcher.on_finish = _both(metrics.job_finished, jobs.finish)
    if celery is not None:
        celery.on_finish = dispatcher.on_finish
    map_layer = Maps(settings, store, executor)
    state = ServiceState(settings, store, dispatcher, metrics, decoders, jobs, map_layer)

    @asynccontextmanager
    async def lifespan(app: FastAPI) -> AsyncIterator[None]:
        store.initialise()
        executor.start()
        map_layer.start()
        logger.info("serving jobs from %s (%d workers, queue %d)", settings.data_dir,
                    settings.workers, settings.queue_size)
        if not settings.auth_required:
            logger.warning("no API keys configured: every caller is anonymous; "
                           "the service binds to 127.0.0.1 only")
        try:
            yield
        finally:
            map_layer.stop()
            executor.stop()
            store.close()

    app = FastAPI(
        title="manhattan-mesh", version=_version(), description=DESCRIPTION,
        openapi_tags=TAGS, lifespan=lifespan,
        docs_url="/docs" if settings.docs else None,
        redoc_url="/redoc" if settings.docs else None,
    )
    app.state.service = state
    errors.install(app)
    # Bodies past the upload limit (plus room for the form's other fields) are
    # cut off as they arrive, before they are spooled to disk: a 413 problem; a
    # body that stalls is a 408.
    app.add_middleware(BodyLimit, max_upload_bytes=settings.max_upload_bytes,
                       timeout=settings.body_timeout)
    if settings.allowed_hosts:
        app.middleware("http")(host_check(settings.allowed_hosts))
    app.middleware("http")(request_middleware(metrics))
    if settings.cors_origins:
        app.add_middleware(
            CORSMiddleware, allow_origins=settings.cors_origins,
            allow_methods=["GET", "POST", "DELETE", "OPTIONS"],
            allow_headers=["Authorization", "X-API-Key", "Content-Type", "Prefer",
                           "Idempotency-Key", "If-None-Match", "X-Request-ID"],
            expose_headers=["Location", "ETag", "Content-Disposition", "X-Request-ID",
                            "Retry-After", "Preference-Applied", "Server-Timing"],
        )
    app.include_router(reconstructions.router)
    app.include_router(maps.router)
    app.include_router(meta.router)
    app.include_router(assets.router)

    def openapi() -> dict[str, Any]:
        document = build_openapi(app, settings.auth_required)
        schemas = document["components"]["schemas"]
        schemas.setdefault("Problem", Problem.model_json_schema(
            ref_template="#/components/schemas/{model}"))
        return document

    app.openapi = openapi  # type: ignore[method-assign]
    return app
