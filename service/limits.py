"""Request bodies: a size limit and a read timeout that answer like every other error.

The ASGI middleware wraps ``receive``. A declared ``Content-Length`` over the
limit, or more bytes than the limit as they arrive (chunked uploads), raise
:class:`~core.errors.InputTooLarge` inside the handler that reads the body,
so the app's error handler turns it into a 413 problem document before a
byte is spooled to disk. A body that stops arriving (a ``Content-Length``
larger than what is sent, a client that stalls) raises :class:`BodyTimeout`
after ``timeout`` seconds without a chunk: a 408 problem, and the
connection is closed.
"""

from __future__ import annotations

import asyncio

from starlette.types import ASGIApp, Message, Receive, Scope, Send

from manhattan_mesh.core.errors import InputTooLarge

#: What a multipart body may hold besides the file: boundaries, part headers and
#: the form's other fields (a ``params`` JSON, numbers), bytes.
FORM_ALLOWANCE = 256 * 1024


class BodyTimeout(Exception):
    """The request body stopped arriving (408)."""

    def __init__(self, detail: str) -> None:
        super().__init__(detail)
        self.detail = detail


class BodyLimit:
    """Limit every request body to ``max_upload_bytes`` plus :data:`FORM_ALLOWANCE`."""

    def __init__(self, app: ASGIApp, max_upload_bytes: int, timeout: float) -> None:
        self.app = app
        self.max_upload_bytes = max_upload_bytes
        self.limit = max_upload_bytes + FORM_ALLOWANCE
        self.timeout = timeout

    def _too_large(self, what: str) -> InputTooLarge:
        return InputTooLarge(
            f"{what}; an upload may be at most {self.max_upload_bytes} bytes "
            f"(MANHATTAN_MESH_MAX_UPLOAD_BYTES), and its form at most {FORM_ALLOWANCE} "
            "bytes more"
        )

    async def __call__(self, scope: Scope, receive: Receive, send: Send) -> None:
        if scope["type"] != "http":
            await self.app(scope, receive, send)
            return
        declared_text = dict(scope.get("headers", [])).get(b"content-length", b"").strip()
        declared = int(declared_text) if declared_text.isdigit() else None
        seen = 0

        async def limited() -> Message:
            nonlocal seen
            if declared is not None and declared > self.limit:
                raise self._too_large(f"the request body declares {declared} bytes")
            try:
                message = await asyncio.wait_for(receive(), self.timeout)
            except TimeoutError:
                expected = f" of the {declared} declared" if declared is not None else ""
                raise BodyTimeout(
                    f"the request body stopped arriving: {seen} bytes{expected} came, then "
                    f"nothing for {self.timeout:g} s (MANHATTAN_MESH_BODY_TIMEOUT)"
                ) from None
            if message["type"] == "http.request":
                seen += len(message.get("body", b""))
                if seen > self.limit:
                    raise self._too_large(f"the request body holds more than {self.limit} bytes")
            return message

        await self.app(scope, limited, send)
