"""What the routers share: the caller dependency and the problem responses."""

from __future__ import annotations

from collections.abc import Callable, Iterable
from typing import Annotated, Any

from fastapi import Depends, Request, Response

from manhattan_mesh.service.auth import caller_of, presented_key
from manhattan_mesh.service.errors import ApiProblem
from manhattan_mesh.service.forms import MAX_FIELD_BYTES, MAX_FIELDS
from manhattan_mesh.service.jobs import etag_matches
from manhattan_mesh.service.problems import PROBLEM_MEDIA_TYPE
from manhattan_mesh.service.state import get_state

_DESCRIPTIONS = {
    400: "A Host header the service does not answer to (MANHATTAN_MESH_ALLOWED_HOSTS), or a "
         "body that is not the multipart form it claims to be.",
    401: "No API key, or an unknown one.",
    404: "No such job or map (or another caller's), or no such export format.",
    409: "The job has not succeeded (yet); or a map's limit (frames, maps per key) is "
         "reached, or the map has no structure to export yet.",
    408: "The request body stopped arriving before it was complete.",
    413: "The upload exceeds a size limit (bytes, points or pixels).",
    415: "The upload is in no format the readers know, or not multipart/form-data.",
    422: "Invalid parameters or data.",
    500: "An unexpected error (a bug in the service), as a problem document.",
    503: "The queue is full, every decoder or worker is busy, a map is kept by another "
         "request, or the job database does not answer; retry after the Retry-After "
         "header's seconds.",
    504: "The export took longer than its time limit.",
}


def PROBLEMS(statuses: Iterable[int]) -> dict[int | str, dict[str, Any]]:
    """OpenAPI ``responses`` entries for these error statuses (problem+json bodies)."""
    return {
        status: {
            "description": _DESCRIPTIONS[status],
            "content": {PROBLEM_MEDIA_TYPE: {"schema": {"$ref": "#/components/schemas/Problem"}}},
        }
        for status in statuses
    }


def _caller(request: Request) -> str:
    return caller_of(request, get_state(request).settings)


Caller = Annotated[str, Depends(_caller)]


def caller_or_none(request: Request) -> str | None:
    """The caller, or None when the service has keys and the request brings none.

    For the viewer page, which a browser opens without headers: it then gets the
    page, and the page's own requests carry the key (``service/static/viewer.js``).
    A key that is presented is checked as everywhere (401 when unknown).
    """
    settings = get_state(request).settings
    if settings.auth_required and presented_key(request) is None:
        return None
    return caller_of(request, settings)


def multipart_problem(message: str) -> ApiProblem:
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


#: The request headers an export's response depends on: the API key's two.
EXPORT_VARY = "Authorization, X-API-Key"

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


def download(etag: str, filename: str, cache_control: str, if_none_match: str | None,
             send: Callable[[dict[str, str]], Response]) -> Response:
    """An export's answer: 304 when ``If-None-Match`` holds its ETag, else ``send`` with
    the validator, caching and ``Content-Disposition`` headers."""
    # Vary: a browser's cache must not answer a request without the key (another page,
    # a closed tab's) with what it kept of one with the key (RFC 9111 4.1).
    caching = {"ETag": etag, "Cache-Control": cache_control, "Vary": EXPORT_VARY}
    if if_none_match is not None and etag_matches(etag, if_none_match):
        # RFC 9110 15.4.5: a 304 carries the validators and caching fields of the 200.
        return Response(status_code=304, headers=caching)
    return send({**caching, "Content-Disposition": f'attachment; filename="{filename}"'})
