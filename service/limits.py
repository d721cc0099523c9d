"""A request body limit that answers like every other error: 413 problem+json.

The ASGI middleware wraps ``receive``: a declared ``Content-Length`` over the
limit, or more bytes than the limit as they arrive (chunked uploads), raise
:class:`~core.errors.InputTooLarge` inside the handler that reads the body,
so the app's error handler turns it into a problem document, before the
body is spooled to disk.
"""

from __future__ import annotations

from starlette.types import ASGIApp, Message, Receive, Scope, Send

from core.errors import InputTooLarge


class BodyLimit:
    """Limit every request body to ``max_bytes``."""

    def __init__(self, app: ASGIApp, max_bytes: int) -> None:
        self.app = app
        self.max_bytes = max_bytes

    async def __call__(self, scope: Scope, receive: Receive, send: Send) -> None:
        if scope["type"] != "http":
            await self.app(scope, receive, send)
            return
        declared = dict(scope.get("headers", [])).get(b"content-length")
        limit = self.max_bytes
        seen = 0

        async def limited() -> Message:
            nonlocal seen
            if declared is not None and declared.isdigit() and int(declared) > limit:
                raise InputTooLarge(
                    f"the request body declares {int(declared)} bytes; the limit is {limit} "
                    "bytes (MANHATTAN_MESH_MAX_UPLOAD_BYTES)"
                )
            message = await receive()
            if message["type"] == "http.request":
                seen += len(message.get("body", b""))
                if seen > limit:
                    raise InputTooLarge(
                        f"the request body exceeds the limit of {limit} bytes "
                        "(MANHATTAN_MESH_MAX_UPLOAD_BYTES)"
                    )
            return message

        await self.app(scope, limited, send)
