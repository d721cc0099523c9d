"""API keys: ``Authorization: Bearer <key>`` or ``X-API-Key: <key>``.

Keys are configured as plain text or ``sha256:<hex>`` and held only as
SHA-256 hashes (``service.settings``). A caller is known by its key's hash;
each caller sees only its own jobs. With no key configured every caller is
``anonymous`` and the service listens on 127.0.0.1 only.
"""

from __future__ import annotations

import hmac

from fastapi import Request

from manhattan_mesh.service.errors import ApiProblem
from manhattan_mesh.service.settings import Settings, hash_key

ANONYMOUS = "anonymous"


def presented_key(request: Request) -> str | None:
    """The key in the request's headers, if any."""
    header = request.headers.get("authorization", "")
    scheme, _, value = header.partition(" ")
    if scheme.lower() == "bearer" and value.strip():
        return value.strip()
    key = request.headers.get("x-api-key", "").strip()
    return key or None


def caller_of(request: Request, settings: Settings) -> str:
    """The caller's identity (its key's hash), or :class:`ApiProblem` 401."""
    if not settings.auth_required:
        return ANONYMOUS
    key = presented_key(request)
    challenge = {"WWW-Authenticate": 'Bearer realm="manhattan-mesh"'}
    if key is None:
        raise ApiProblem(
            401, "unauthorized", "Unauthorized",
            "an API key is required: send 'Authorization: Bearer <key>' or 'X-API-Key: <key>'",
            headers=challenge,
        )
    digest = hash_key(key)
    for known in settings.api_keys:
        if hmac.compare_digest(digest, known):
            return known
    raise ApiProblem(401, "unauthorized", "Unauthorized",
                     "the API key is not valid for this service", headers=challenge)
