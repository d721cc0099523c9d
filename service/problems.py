"""RFC 9457 problem documents: one table from error class to HTTP status.

Pure (no web framework), so worker processes describe a failed job with the
same documents the HTTP layer sends. ``service/errors.py`` turns them into
``application/problem+json`` responses.
"""

from __future__ import annotations

from typing import Any

from manhattan_mesh.core.errors import (
    InputTooLarge,
    InvalidInput,
    ReconError,
    ReconstructionFailed,
    SolidFailed,
    UnknownExporter,
    UnsupportedFormat,
)

#: The media type of every error body.
PROBLEM_MEDIA_TYPE = "application/problem+json"
#: Problem types are URNs of this prefix plus a code (``...:invalid_input``).
TYPE_PREFIX = "urn:manhattan-mesh:problem:"

#: Error class -> (HTTP status, title). Looked up along the MRO, so subclasses inherit.
STATUS_OF: dict[type[BaseException], tuple[int, str]] = {
    InputTooLarge: (413, "Input too large"),
    UnsupportedFormat: (415, "Unsupported input format"),
    UnknownExporter: (404, "Unknown export format"),
    ReconstructionFailed: (422, "No room found in the input"),
    SolidFailed: (422, "Solids could not be built"),
    InvalidInput: (422, "Invalid input"),
    ReconError: (422, "Request could not be processed"),
}


def problem(status: int, code: str, title: str, detail: str, **extra: Any) -> dict[str, Any]:
    """A problem document (``type``, ``title``, ``status``, ``detail`` and extensions)."""
    return {"type": TYPE_PREFIX + code, "title": title, "status": status, "detail": detail,
            **extra}


def problem_of(exc: BaseException) -> dict[str, Any]:
    """The problem document of an error: ReconErrors by the table, anything else a 500."""
    for cls in type(exc).__mro__:
        if cls in STATUS_OF:
            status, title = STATUS_OF[cls]
            code = getattr(exc, "code", "recon_error")
            return problem(status, code, title, str(exc))
    return problem(
        500, "internal_error", "Internal error",
        f"an unexpected {type(exc).__name__} occurred; the job's log has the details",
    )
