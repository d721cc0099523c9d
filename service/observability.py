"""Prometheus metrics, request ids and structured (JSON lines) logs.

Each app has its own :class:`Metrics` registry, so several apps in one
process (tests) do not collide. Every request gets an id (the client's
``X-Request-ID`` when it sends a sane one, else a new one), echoed in the
response and carried by every log line written while it is handled.
"""

from __future__ import annotations

import contextvars
import json
import logging
import re
import time
import uuid
from collections.abc import Awaitable, Callable
from typing import Any

from prometheus_client import (
    CollectorRegistry,
    Counter,
    Gauge,
    Histogram,
    generate_latest,
)
from starlette.requests import Request
from starlette.responses import JSONResponse, Response

REQUEST_ID_HEADER = "X-Request-ID"
_SANE_ID = re.compile(r"^[A-Za-z0-9._:-]{1,128}$")
request_id_var: contextvars.ContextVar[str] = contextvars.ContextVar("request_id", default="-")


class Metrics:
    """The service's metrics: requests, job durations and outcomes, queue depth."""

    def __init__(self) -> None:
        self.registry = CollectorRegistry()
        self.requests = Counter(
            "manhattan_mesh_http_requests_total", "HTTP requests answered.",
            ["method", "route", "status"], registry=self.registry,
        )
        self.request_seconds = Histogram(
            "manhattan_mesh_http_request_duration_seconds", "Time to answer a request.",
            ["method", "route"], registry=self.registry,
        )
        self.job_seconds = Histogram(
            "manhattan_mesh_job_duration_seconds", "Wall-clock time of finished jobs.",
            ["status"], registry=self.registry,
            buckets=(0.25, 0.5, 1, 2, 5, 10, 30, 60, 120, 300, 600),
        )
        self.jobs_finished = Counter(
            "manhattan_mesh_jobs_finished_total", "Jobs finished, by outcome.",
            ["status"], registry=self.registry,
        )
        self.job_failures = Counter(
            "manhattan_mesh_job_failures_total", "Failed jobs, by reason.",
            ["reason"], registry=self.registry,
        )
        self.queue_depth = Gauge(
            "manhattan_mesh_queue_depth", "Jobs waiting to run.", registry=self.registry,
        )
        self.running = Gauge(
            "manhattan_mesh_jobs_running", "Jobs running now.", registry=self.registry,
        )
        self.exports = Counter(
            "manhattan_mesh_exports_total", "Exports served, by format and cache use.",
            ["format", "cache"], registry=self.registry,
        )
        self.map_append_seconds = Histogram(
            "manhattan_mesh_map_append_seconds", "Appends to map sessions, by stage (decode, "
            "wait for the map, fuse, save, total).",
            ["stage"], registry=self.registry,
            buckets=(0.005, 0.01, 0.025, 0.05, 0.1, 0.15, 0.25, 0.5, 1, 2.5, 5),
        )

    def job_finished(self, status: str, reason: str, seconds: float) -> None:
        self.jobs_finished.labels(status).inc()
        self.job_seconds.labels(status).observe(seconds)
        if status == "failed":
            self.job_failures.labels(reason or "unknown").inc()

    def render(self) -> bytes:
        return generate_latest(self.registry)


class JsonFormatter(logging.Formatter):
    """One JSON object a line: time, level, logger, message, request id, extras."""

    def format(self, record: logging.LogRecord) -> str:
        entry: dict[str, Any] = {
            "ts": round(record.created, 3),
            "level": record.levelname.lower(),
            "logger": record.name,
            "msg": record.getMessage(),
            "request_id": getattr(record, "request_id", None) or request_id_var.get(),
        }
        for key in ("method", "path", "status", "ms", "client"):
            if hasattr(record, key):
                entry[key] = getattr(record, key)
        if record.exc_info:
            entry["exc"] = self.formatException(record.exc_info)
        return json.dumps(entry, sort_keys=True)


def configure_logging(level: str = "info") -> None:
    """JSON lines on stderr for the service's loggers (idempotent)."""
    handler = logging.StreamHandler()
    handler.setFormatter(JsonFormatter())
    root = logging.getLogger()
    root.handlers = [h for h in root.handlers if not isinstance(h.formatter, JsonFormatter)]
    root.addHandler(handler)
    root.setLevel(level.upper())
    for name in ("uvicorn", "uvicorn.error"):
        logging.getLogger(name).handlers = []
        logging.getLogger(name).propagate = True
    logging.getLogger("uvicorn.access").disabled = True  # our access log replaces it


access_logger = logging.getLogger("manhattan_mesh.service.access")


def request_middleware(metrics: Metrics) -> Callable[
    [Request, Callable[[Request], Awaitable[Response]]], Awaitable[Response]
]:
    """HTTP middleware: request id, metrics and one access-log line per request."""

    async def middleware(
        request: Request, call_next: Callable[[Request], Awaitable[Response]]
    ) -> Response:
        incoming = request.headers.get(REQUEST_ID_HEADER, "")
        rid = incoming if _SANE_ID.match(incoming) else uuid.uuid4().hex
        token = request_id_var.set(rid)
        started = time.perf_counter()
        try:
            response = await call_next(request)
        except Exception as exc:  # a bug: still a problem document, with the request's id
            logging.getLogger(__name__).exception(
                "unexpected error on %s %s", request.method, request.url.path)
            from manhattan_mesh.service.problems import PROBLEM_MEDIA_TYPE, problem_of

            body = {**problem_of(exc), "instance": request.url.path}
            response = JSONResponse(body, status_code=500, media_type=PROBLEM_MEDIA_TYPE)
        finally:
            request_id_var.reset(token)
        elapsed = time.perf_counter() - started
        route = request.scope.get("route")
        template = getattr(route, "path", "unmatched")
        metrics.requests.labels(request.method, template, str(response.status_code)).inc()
        metrics.request_seconds.labels(request.method, template).observe(elapsed)
        response.headers[REQUEST_ID_HEADER] = rid
        access_logger.info(
            "%s %s %d", request.method, request.url.path, response.status_code,
            extra={"request_id": rid, "method": request.method, "path": request.url.path,
                   "status": response.status_code, "ms": round(1000 * elapsed, 2),
                   "client": request.client.host if request.client else None},
        )
        return response

    return middleware
