"""Service settings: ``MANHATTAN_MESH_*`` environment variables (pydantic-settings).

Read once per app through :func:`get_settings` (``Depends(get_settings)``);
tests build their own :class:`Settings` and pass it to ``create_app``.
"""

from __future__ import annotations

import hashlib
from functools import lru_cache
from pathlib import Path
from typing import Annotated

from pydantic import Field, ValidationInfo, field_validator, model_validator
from pydantic_settings import BaseSettings, NoDecode, SettingsConfigDict

#: URL settings: the schemes each accepts, and what its error says is expected.
URL_SCHEMES: dict[str, tuple[tuple[str, ...], str]] = {
    "database_url": (("postgresql://", "postgres://"), "a postgresql:// URL"),
    "broker_url": (("redis://", "rediss://"), "a redis:// URL"),
    "public_url": (("http://", "https://"), "an http:// or https:// URL without a query"),
}

#: Prefix of a key given already hashed: ``sha256:<64 hex digits>``.
HASHED_PREFIX = "sha256:"


def hash_key(key: str) -> str:
    """The stored form of an API key: its SHA-256, hex."""
    return hashlib.sha256(key.encode("utf-8")).hexdigest()


def _split(value: object) -> object:
    """A comma-separated environment value as a list (``"a,b"`` -> ``["a", "b"]``)."""
    if isinstance(value, str):
        return [part.strip() for part in value.split(",") if part.strip()]
    return value


class Settings(BaseSettings):
    """How the service runs. Every field is ``MANHATTAN_MESH_<NAME>`` in the environment.

    Sizes are bytes, points and pixels; times are seconds.
    """

    model_config = SettingsConfigDict(env_prefix="MANHATTAN_MESH_", extra="ignore")

    data_dir: Path = Field(
        Path("manhattan-mesh-data"),
        description="Where jobs live: jobs.sqlite3 and one folder of files per job.",
    )
    database: Path | None = Field(
        None, description="The SQLite file of the jobs; default DATA_DIR/jobs.sqlite3."
    )
    database_url: str | None = Field(
        None, description="A PostgreSQL URL (postgresql://user@host:5432/db) for the jobs "
        "instead of SQLite: every API process given the same URL and a DATA_DIR on storage "
        "they all share serves and runs the same jobs.",
    )
    broker_url: str | None = Field(
        None, description="A Redis URL (redis://host:6379/0): jobs go to Celery workers "
        "(`manhattan-mesh worker`) through this broker instead of this process's own; needs "
        "DATABASE_URL and a DATA_DIR every host shares.",
    )
    worker_max_jobs: int = Field(
        50, ge=1, description="Jobs a Celery worker process runs before it is replaced.",
    )
    reannounce_after: float = Field(
        30.0, gt=0, description="Distributed mode: a job queued this long (s) is sent to the "
        "broker again (a message lost with a broker restart; duplicates are harmless).",
    )
    workers: int = Field(2, ge=1, le=64, description="Reconstructions run at once (processes).")
    queue_size: int = Field(
        32, ge=1, description="Most jobs waiting to run; one more is refused with 503."
    )
    job_time_limit: float = Field(
        300.0, gt=0, description="A job still running after this many seconds is failed."
    )
    export_time_limit: float = Field(
        300.0, gt=0, description="An export still being written after this many seconds fails."
    )
    max_upload_bytes: int = Field(256 * 1024 * 1024, ge=1, description="Largest upload, bytes.")
    max_points: int = Field(20_000_000, ge=1, description="Most points a point cloud may hold.")
    max_pixels: int = Field(16_000_000, ge=1, description="Most pixels a depth map may hold "
                            "(in a posed sequence, each frame).")
    max_sequence_frames: int = Field(
        2000, ge=1, description="Most frames an uploaded posed sequence (a zip) may hold.")
    api_keys: Annotated[list[str], NoDecode] = Field(
        default_factory=list,
        description="API keys, comma-separated; each plain or as sha256:<hex>. Stored hashed. "
        "When empty the service needs no key and binds to 127.0.0.1 only.",
    )
    cors_origins: Annotated[list[str], NoDecode] = Field(
        default_factory=list, description="Origins allowed by CORS, comma-separated."
    )
    host: str = Field("127.0.0.1", description="Address `manhattan-mesh serve` binds to.")
    port: int = Field(8000, ge=0, le=65535, description="Port `manhattan-mesh serve` binds to.")
    page_size: int = Field(50, ge=1, le=1000, description="Default page size of job lists.")
    wait_max: float = Field(
        60.0, ge=0, description="Longest `Prefer: wait=N` honoured, seconds."
    )

    body_timeout: float = Field(
        15.0, gt=0, description="A request body that sends nothing for this many seconds "
        "is answered 408 and its connection closed.",
    )
    decode_time_limit: float = Field(
        60.0, gt=0, description="An upload still being decoded (checked) after this many "
        "seconds is refused (422).",
    )
    decode_memory_bytes: int = Field(
        4 * 1024**3, ge=64 * 1024**2, description="Most memory an upload's decoding may "
        "take (its child process's address space beyond what it starts with), bytes.",
    )
    max_decodes: int = Field(
        2, ge=1, le=64, description="Uploads decoded at once (each in a child process); one "
        "more is refused with 503 and Retry-After.",
    )
    job_lease: float = Field(
        30.0, ge=1.0, description="A running job's lease, seconds: its worker renews it; a "
        "job whose lease ran out (its worker died) is run again.",
    )
    max_attempts: int = Field(
        3, ge=1, le=100, description="Runs a job may start; a job whose worker died this "
        "many times fails with retries_exhausted.",
    )
    public_url: str | None = Field(
        None, description="The service's public base URL (https://maps.example.com); links "
        "and Location headers are absolute under it. Unset: they are relative paths, never "
        "taken from the Host header.",
    )
    allowed_hosts: Annotated[list[str], NoDecode] = Field(
        default_factory=list, description="Host header values accepted, comma-separated "
        "(a leading *. matches subdomains); others get 400. Empty: any.",
    )
    map_max_frames: int = Field(
        10_000, ge=1, description="Most frames one map session takes; one more append is "
        "refused (409 map_frame_limit).",
    )
    map_idle_lifetime: float = Field(
        86_400.0, gt=0, description="A map not appended to or read for this many seconds "
        "is removed (its row and its files).",
    )
    max_maps: int = Field(
        100, ge=1, description="Most maps one caller (API key) may hold open; one more is "
        "refused (409 map_limit).",
    )
    map_cache: int = Field(
        8, ge=0, le=1024, description="Map states each API process keeps in memory between "
        "appends (the rest are read from DATA_DIR/maps when next appended to).",
    )
    map_lock_timeout: float = Field(
        30.0, gt=0, description="Longest an append or an export waits for another request "
        "on the same map to finish, s; then 503 map_busy.",
    )
    docs: bool = Field(True, description="Serve /docs and /redoc (the OpenAPI document "
                       "itself is always served).")

    @field_validator("api_keys", "cors_origins", "allowed_hosts", mode="before")
    @classmethod
    def _comma_separated(cls, value: object) -> object:
        return _split(value)

    @field_validator("api_keys")
    @classmethod
    def _hashed(cls, keys: list[str]) -> list[str]:
        """Keep only hashes: a plain key is hashed at once, ``sha256:<hex>`` kept as is."""
        hashed = []
        for key in keys:
            if key.startswith(HASHED_PREFIX):
                digest = key[len(HASHED_PREFIX):].lower()
                if len(digest) != 64 or any(c not in "0123456789abcdef" for c in digest):
                    raise ValueError("a hashed API key must be sha256: and 64 hex digits")
                hashed.append(digest)
            else:
                if len(key) < 16:
                    raise ValueError("an API key must be at least 16 characters")
                hashed.append(hash_key(key))
        return hashed

    @field_validator("database_url", "broker_url", "public_url")
    @classmethod
    def _url(cls, url: str | None, info: ValidationInfo) -> str | None:
        """Unset when empty; else a URL of the field's schemes (see :data:`URL_SCHEMES`)."""
        if url is None or not url.strip():
            return None
        url = url.strip()
        schemes, expected = URL_SCHEMES[str(info.field_name)]
        if not url.startswith(schemes):
            raise ValueError(f"{info.field_name} must be {expected}")
        if info.field_name == "public_url":
            if "?" in url or "#" in url:
                raise ValueError(f"public_url must be {expected}")
            url = url.rstrip("/")
        return url

    @model_validator(mode="after")
    def _broker_needs_database(self) -> Settings:
        if self.broker_url is not None and self.database_url is None:
            raise ValueError("broker_url needs database_url: the workers keep the jobs in "
                             "PostgreSQL")
        return self

    @property
    def database_path(self) -> Path:
        return self.database if self.database is not None else self.data_dir / "jobs.sqlite3"

    @property
    def auth_required(self) -> bool:
        return bool(self.api_keys)


@lru_cache(maxsize=1)
def get_settings() -> Settings:
    """The settings from the environment (cached; ``create_app`` may be given others)."""
    return Settings()
