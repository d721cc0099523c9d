"""The one place that knows both worlds: errors -> ``application/problem+json`` responses.

The table is :data:`service.problems.STATUS_OF` (walked along the MRO);
FastAPI's own errors (validation, 404 routes, 405) get the same shape.
"""

from __future__ import annotations

import logging
import re
from typing import Any

from fastapi import FastAPI, Request
from fastapi.exceptions import RequestValidationError
from fastapi.responses import JSONResponse
from starlette.exceptions import HTTPException as StarletteHTTPException

from manhattan_mesh.core.errors import ReconError
from manhattan_mesh.service.limits import BodyTimeout
from manhattan_mesh.service.problems import PROBLEM_MEDIA_TYPE, problem, problem_of
from manhattan_mesh.service.store import StoreUnavailable

logger = logging.getLogger(__name__)


class ApiProblem(Exception):
    """Raise to answer with a problem document (and optional headers)."""

    def __init__(self, status: int, code: str, title: str, detail: str,
                 headers: dict[str, str] | None = None, **extra: Any) -> None:
        super().__init__(detail)
        self.document = problem(status, code, title, detail, **extra)
        self.headers = headers or {}

    @classmethod
    def from_document(cls, document: dict[str, Any]) -> ApiProblem:
        """Answer with a problem document made elsewhere (a worker process's)."""
        core = ("type", "title", "status", "detail")
        return cls(int(document["status"]), document["type"].rsplit(":", 1)[-1],
                   document["title"], document["detail"],
                   **{k: v for k, v in document.items() if k not in core})


def problem_response(document: dict[str, Any], request: Request | None = None,
                     headers: dict[str, str] | None = None) -> JSONResponse:
    body = dict(document)
    if request is not None:
        body.setdefault("instance", request.url.path)
    return JSONResponse(body, status_code=int(body["status"]), headers=headers,
                        media_type=PROBLEM_MEDIA_TYPE)


_HTTP_CODES = {
    400: ("bad_request", "Bad request"),
    401: ("unauthorized", "Unauthorized"),
    404: ("not_found", "Not found"),
    405: ("method_not_allowed", "Method not allowed"),
    408: ("request_timeout", "Request timeout"),
    406: ("not_acceptable", "Not acceptable"),
    413: ("input_too_large", "Input too large"),
}


_HTTP_METHODS = ("get", "put", "post", "delete", "options", "head", "patch", "trace")


def allowed_methods(app: Any, path: str) -> list[str]:
    """Every method ``app`` answers on ``path``, sorted: its OpenAPI document's, and the
    methods of its own top-level routes (``/docs``, ``/openapi.json``)."""
    methods: set[str] = set()
    for template, operations in app.openapi().get("paths", {}).items():
        pattern = "".join("[^/]+" if part.startswith("{") else re.escape(part)
                          for part in re.split(r"(\{[^/}]+\})", template))
        if re.fullmatch(pattern, path):
            methods |= {m.upper() for m in operations if m in _HTTP_METHODS}
    for route in app.routes:
        regex, route_methods = getattr(route, "path_regex", None), getattr(route, "methods", None)
        if regex is not None and route_methods and regex.match(path):
            methods |= set(route_methods)
    return sorted(methods)


def install(app: FastAPI) -> None:
    """Register the handlers on ``app``."""

    @app.exception_handler(ApiProblem)
    async def _api_problem(request: Request, exc: ApiProblem) -> JSONResponse:
        return problem_response(exc.document, request, exc.headers)

    @app.exception_handler(ReconError)
    async def _recon_error(request: Request, exc: ReconError) -> JSONResponse:
        return problem_response(problem_of(exc), request)

    @app.exception_handler(RequestValidationError)
    async def _validation(request: Request, exc: RequestValidationError) -> JSONResponse:
        errors = [
            {"loc": [str(p) for p in e.get("loc", ())], "msg": e.get("msg", ""),
             "type": e.get("type", "")}
            for e in exc.errors()
        ]
        detail = "; ".join(f"{'.'.join(e['loc'])}: {e['msg']}" for e in errors)
        return problem_response(
            problem(422, "invalid_request", "Invalid request", detail, errors=errors), request
        )

    @app.exception_handler(StarletteHTTPException)
    async def _http(request: Request, exc: StarletteHTTPException) -> JSONResponse:
        code, title = _HTTP_CODES.get(exc.status_code, ("http_error", "HTTP error"))
        detail = exc.detail if isinstance(exc.detail, str) else str(exc.detail)
        if exc.status_code == 404 and detail == "Not Found":
            detail = f"there is no resource at {request.url.path}"
        headers = dict(getattr(exc, "headers", None) or {})
        if exc.status_code == 405:
            allowed = allowed_methods(request.app, request.url.path)
            # Starlette names only the first route of the path; RFC 9110 15.5.6 wants all.
            headers["Allow"] = ", ".join(allowed)
            detail = (f"{request.method} is not allowed on {request.url.path}; it allows "
                      f"{', '.join(allowed)}")
        return problem_response(problem(exc.status_code, code, title, detail), request,
                                headers or None)

    @app.exception_handler(StoreUnavailable)
    async def _store_unavailable(request: Request, exc: StoreUnavailable) -> JSONResponse:
        logger.warning("%s", exc)
        return problem_response(
            problem(503, "database_unavailable", "Database unavailable",
                    "the job database does not answer; retry in about 5 s"), request,
            {"Retry-After": "5"})

    @app.exception_handler(BodyTimeout)
    async def _body_timeout(request: Request, exc: BodyTimeout) -> JSONResponse:
        return problem_response(
            problem(408, "request_timeout", "Request timeout", exc.detail), request,
            {"Connection": "close"})

    @app.exception_handler(Exception)
    async def _unexpected(request: Request, exc: Exception) -> JSONResponse:
        logger.exception("unexpected error on %s %s", request.method, request.url.path)
        return problem_response(problem_of(exc), request)
