"""The job store: one SQLite table of jobs, and one folder of files per job.

Every process of the service opens its own connections (the server, each
worker), so the store holds only paths; SQLite's WAL journal lets workers
write progress while the server reads. A job is a row; its files are
``<data_dir>/jobs/<id>/``: the upload, ``scene.json``, ``result.npz`` (labels,
element index and sample positions) and ``exports/``.

Statuses go ``queued -> running -> succeeded | failed``. A running job holds
a lease (a token and an expiry) that whoever runs it renews
(:meth:`JobStore.renew`); only the holder of the token may finish it. A job
whose lease ran out (its worker or its whole service died) is queued again
(:meth:`JobStore.requeue_expired`), at most ``max_attempts`` starts in all,
then failed with ``retries_exhausted``: an accepted job is always finished or
reported failed, and never runs twice at once.
"""

from __future__ import annotations

import builtins
import json
import os
import re
import shutil
import sqlite3
import threading
import time
import uuid
from collections.abc import Iterable, Iterator
from contextlib import AbstractContextManager, contextmanager
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any, Literal

from manhattan_mesh.service.problems import problem

Status = Literal["queued", "running", "succeeded", "failed"]

SCHEMA = """
CREATE TABLE IF NOT EXISTS jobs (
    seq INTEGER PRIMARY KEY AUTOINCREMENT,
    id TEXT NOT NULL UNIQUE,
    owner TEXT NOT NULL,
    status TEXT NOT NULL,
    created_at REAL NOT NULL,
    started_at REAL,
    finished_at REAL,
    progress REAL NOT NULL DEFAULT 0,
    stage TEXT,
    attempts INTEGER NOT NULL DEFAULT 0,
    input_name TEXT NOT NULL,
    input_format TEXT NOT NULL,
    input_kind TEXT NOT NULL,
    input_bytes INTEGER NOT NULL,
    request_json TEXT NOT NULL,
    request_hash TEXT NOT NULL,
    idempotency_key TEXT,
    error_json TEXT,
    timings_json TEXT,
    lease_token TEXT,
    lease_expires REAL
);
CREATE UNIQUE INDEX IF NOT EXISTS jobs_idempotency ON jobs (owner, idempotency_key)
    WHERE idempotency_key IS NOT NULL;
CREATE INDEX IF NOT EXISTS jobs_owner ON jobs (owner, seq);
CREATE INDEX IF NOT EXISTS jobs_status ON jobs (status, seq);
CREATE TABLE IF NOT EXISTS maps (
    seq INTEGER PRIMARY KEY AUTOINCREMENT,
    id TEXT NOT NULL UNIQUE,
    owner TEXT NOT NULL,
    created_at REAL NOT NULL,
    updated_at REAL NOT NULL,
    used_at REAL NOT NULL,
    frames INTEGER NOT NULL DEFAULT 0,
    revision INTEGER NOT NULL DEFAULT 0,
    request_json TEXT NOT NULL,
    summary_json TEXT
);
CREATE INDEX IF NOT EXISTS maps_owner ON maps (owner, seq);
CREATE INDEX IF NOT EXISTS maps_used ON maps (used_at);
"""

#: Every column but seq, in table order.
COLUMNS = (
    "id", "owner", "status", "created_at", "started_at", "finished_at", "progress", "stage",
    "attempts", "input_name", "input_format", "input_kind", "input_bytes", "request_json",
    "request_hash", "idempotency_key", "error_json", "timings_json", "lease_token",
    "lease_expires",
)
#: Columns added after the first release: (name, SQL type), added to older tables.
ADDED_COLUMNS = (("lease_token", "TEXT"), ("lease_expires", "REAL"))


@dataclass(frozen=True, slots=True)
class JobRecord:
    """One row of the jobs table; ``request`` is what the worker needs to read and run."""

    id: str
    owner: str
    status: Status
    created_at: float
    input_name: str
    input_format: str
    input_kind: str
    input_bytes: int
    request: dict[str, Any]
    request_hash: str
    started_at: float | None = None
    finished_at: float | None = None
    progress: float = 0.0
    stage: str | None = None
    attempts: int = 0
    idempotency_key: str | None = None
    error: dict[str, Any] | None = None
    timings: dict[str, float] = field(default_factory=dict)
    seq: int = 0
    lease_token: str | None = None
    lease_expires: float | None = None

    @property
    def done(self) -> bool:
        return self.status in ("succeeded", "failed")


def _record(row: Any) -> JobRecord:
    return JobRecord(
        id=row["id"], owner=row["owner"], status=row["status"], created_at=row["created_at"],
        input_name=row["input_name"], input_format=row["input_format"],
        input_kind=row["input_kind"], input_bytes=row["input_bytes"],
        request=json.loads(row["request_json"]), request_hash=row["request_hash"],
        started_at=row["started_at"], finished_at=row["finished_at"],
        progress=row["progress"], stage=row["stage"], attempts=row["attempts"],
        idempotency_key=row["idempotency_key"],
        error=json.loads(row["error_json"]) if row["error_json"] else None,
        timings=json.loads(row["timings_json"]) if row["timings_json"] else {},
        seq=row["seq"], lease_token=row["lease_token"], lease_expires=row["lease_expires"],
    )


@dataclass(frozen=True, slots=True)
class MapRecord:
    """One row of the maps table (a map session; its state is a file, ``maps/<id>/``).

    ``frames`` counts the frames fused; ``revision`` counts the times the scene
    changed (0: no structure found yet); ``used_at`` is the last append or read,
    from which the idle lifetime runs. ``request`` holds the reading options
    and parameters the map was opened with (``service.forms``); ``summary``
    the scene's counts and ids after the last change.
    """

    id: str
    owner: str
    created_at: float
    updated_at: float
    used_at: float
    request: dict[str, Any]
    frames: int = 0
    revision: int = 0
    summary: dict[str, Any] | None = None
    seq: int = 0


def _map_record(row: Any) -> MapRecord:
    return MapRecord(
        id=row["id"], owner=row["owner"], created_at=row["created_at"],
        updated_at=row["updated_at"], used_at=row["used_at"],
        request=json.loads(row["request_json"]), frames=row["frames"],
        revision=row["revision"],
        summary=json.loads(row["summary_json"]) if row["summary_json"] else None,
        seq=row["seq"],
    )


def _retries_exhausted(max_attempts: int) -> dict[str, Any]:
    """The problem of a job whose worker stopped ``max_attempts`` times."""
    return problem(
        500, "retries_exhausted", "Retries exhausted",
        f"the job was started {max_attempts} times and its worker stopped each time before "
        "finishing (a crash of the service or of its host); it is not run again",
    )


class StoreUnavailable(Exception):
    """The job database does not answer (503 with Retry-After; readiness fails)."""


class IdempotencyConflict(Exception):
    """An ``Idempotency-Key`` was used before with a different upload or parameters."""

    def __init__(self, existing: JobRecord) -> None:
        super().__init__(existing.id)
        self.existing = existing


class SqlJobStore:
    """Jobs in an SQL database, their files under ``data_dir/jobs``.

    The statements are written once, with ``?`` placeholders; a subclass
    gives the connection and the few words its dialect spells differently.
    ``locator`` is what a worker process opens the same store with
    (:func:`open_store`).
    """

    #: Starts a transaction that takes the write lock at once.
    BEGIN = "BEGIN"
    #: The larger of two values.
    GREATEST = "GREATEST"
    #: Appended to the claim's sub-select: other claimers skip the row it locks.
    CLAIM_LOCK = ""
    #: Errors a unique index raises.
    INTEGRITY_ERRORS: tuple[type[BaseException], ...] = ()
    #: Statements around a commit that need not wait for the disk (:meth:`update_map`).
    RELAXED_BEGIN: tuple[str, ...] = ()
    RELAXED_END: tuple[str, ...] = ()

    def __init__(self, locator: str, data_dir: Path) -> None:
        self.locator = locator
        self.data_dir = Path(data_dir)
        self.jobs_dir = self.data_dir / "jobs"
        self.maps_dir = self.data_dir / "maps"

    def _connect(self) -> AbstractContextManager[Any]:
        raise NotImplementedError

    def _create_schema(self, db: Any) -> None:
        raise NotImplementedError

    def close(self) -> None:
        """Release the connections the store keeps between statements (if any)."""

    def initialise(self) -> None:
        """Create the folders and the table (idempotent)."""
        self.jobs_dir.mkdir(parents=True, exist_ok=True)
        self.maps_dir.mkdir(parents=True, exist_ok=True)
        with self._connect() as db:
            self._create_schema(db)

    def ping_database(self) -> None:
        """Raise unless the database answers."""
        with self._connect() as db:
            db.execute("SELECT 1 FROM jobs LIMIT 1").fetchall()

    def ping_data_dir(self) -> None:
        """Raise unless the data folder is writable."""
        probe = self.jobs_dir / f".ready-{uuid.uuid4().hex}"
        probe.write_bytes(b"")
        probe.unlink()

    # --- files -----------------------------------------------------------------------

    def job_dir(self, job_id: str) -> Path:
        return self.jobs_dir / job_id

    @staticmethod
    def new_id() -> str:
        return uuid.uuid4().hex

    # --- writes ----------------------------------------------------------------------

    def create(self, record: JobRecord) -> tuple[JobRecord, bool]:
        """Insert ``record``; with an idempotency key already used, the job it made.

        Returns the job and whether it was created now. Raises
        :class:`IdempotencyConflict` when the key was used for another request.
        """
        values = {
            "id": record.id, "owner": record.owner, "status": record.status,
            "created_at": record.created_at, "started_at": None, "finished_at": None,
            "progress": 0.0, "stage": None, "attempts": 0, "input_name": record.input_name,
            "input_format": record.input_format, "input_kind": record.input_kind,
            "input_bytes": record.input_bytes,
            "request_json": json.dumps(record.request, sort_keys=True),
            "request_hash": record.request_hash, "idempotency_key": record.idempotency_key,
            "error_json": None, "timings_json": None, "lease_token": None,
            "lease_expires": None,
        }
        with self._connect() as db:
            try:
                db.execute(
                    f"INSERT INTO jobs ({', '.join(COLUMNS)}) "
                    f"VALUES ({', '.join(':' + c for c in COLUMNS)})",
                    values,
                )
            except self.INTEGRITY_ERRORS:
                if record.idempotency_key is None:
                    raise
                existing = self.get_by_key(record.owner, record.idempotency_key)
                assert existing is not None  # the unique index said it is there
                if existing.request_hash != record.request_hash:
                    raise IdempotencyConflict(existing) from None
                return existing, False
        created = self.get(record.id)
        assert created is not None
        return created, True

    def claim_next(self, lease: float) -> JobRecord | None:
        """The oldest queued job, now running under a new lease of ``lease`` s, or None."""
        now = time.time()
        with self._connect() as db:
            row = db.execute(
                "UPDATE jobs SET status = 'running', started_at = ?, progress = 0, "
                "stage = 'starting', attempts = attempts + 1, lease_token = ?, "
                "lease_expires = ? "
                f"WHERE seq = (SELECT seq FROM jobs WHERE status = 'queued' ORDER BY seq LIMIT 1"
                f"{self.CLAIM_LOCK}) "
                "AND status = 'queued' RETURNING *",
                (now, uuid.uuid4().hex, now + lease),
            ).fetchone()
        return _record(row) if row is not None else None

    def claim(self, job_id: str, lease: float) -> JobRecord | None:
        """Job ``job_id`` if it is queued, now running under a new lease; else None
        (taken by another worker, done, or deleted)."""
        now = time.time()
        with self._connect() as db:
            row = db.execute(
                "UPDATE jobs SET status = 'running', started_at = ?, progress = 0, "
                "stage = 'starting', attempts = attempts + 1, lease_token = ?, "
                "lease_expires = ? WHERE id = ? AND status = 'queued' RETURNING *",
                (now, uuid.uuid4().hex, now + lease, job_id),
            ).fetchone()
        return _record(row) if row is not None else None

    def queued_jobs(self, limit: int = 100_000) -> list[tuple[str, float]]:
        """(id, created_at) of the queued jobs, oldest first."""
        with self._connect() as db:
            rows = db.execute(
                "SELECT id, created_at FROM jobs WHERE status = 'queued' ORDER BY seq LIMIT ?",
                (limit,),
            ).fetchall()
        return [(row["id"], row["created_at"]) for row in rows]

    def renew(self, job_id: str, token: str, lease: float) -> bool:
        """Extend the lease ``token`` holds by ``lease`` s from now; False if it holds none."""
        with self._connect() as db:
            cursor = db.execute(
                "UPDATE jobs SET lease_expires = ? "
                "WHERE id = ? AND lease_token = ? AND status = 'running'",
                (time.time() + lease, job_id, token),
            )
            return cursor.rowcount == 1

    def set_progress(self, job_id: str, stage: str, fraction: float) -> None:
        with self._connect() as db:
            db.execute(
                "UPDATE jobs SET stage = ?, progress = ? WHERE id = ? AND status = 'running'",
                (stage, max(0.0, min(1.0, float(fraction))), job_id),
            )

    def succeed(self, job_id: str, timings: dict[str, float], token: str | None = None) -> bool:
        """Mark a running job succeeded; False when it is no longer running (deleted,
        failed) or, with ``token``, no longer under that lease."""
        with self._connect() as db:
            cursor = db.execute(
                "UPDATE jobs SET status = 'succeeded', finished_at = ?, progress = 1, "
                "stage = 'done', timings_json = ?, lease_token = NULL, lease_expires = NULL "
                "WHERE id = ? AND status = 'running' "
                "AND (CAST(? AS TEXT) IS NULL OR lease_token = ?)",
                (time.time(), json.dumps(timings, sort_keys=True), job_id, token, token),
            )
            return cursor.rowcount == 1

    def fail(self, job_id: str, problem: dict[str, Any], timings: dict[str, float] | None = None,
             token: str | None = None) -> bool:
        """Mark a queued or running job failed with a problem document.

        ``stage`` keeps the stage it failed in. With ``token``, only while the
        job runs under that lease.
        """
        with self._connect() as db:
            cursor = db.execute(
                "UPDATE jobs SET status = 'failed', finished_at = ?, "
                "error_json = ?, timings_json = ?, lease_token = NULL, lease_expires = NULL "
                "WHERE id = ? AND status IN ('queued', 'running') "
                "AND (CAST(? AS TEXT) IS NULL OR lease_token = ?)",
                (time.time(), json.dumps(problem, sort_keys=True),
                 json.dumps(timings or {}, sort_keys=True), job_id, token, token),
            )
            return cursor.rowcount == 1

    def requeue_expired(self, max_attempts: int, now: float | None = None,
                        keep: Iterable[str] = ()) -> tuple[list[str], list[str]]:
        """Running jobs whose lease ran out: queued again, or failed after ``max_attempts``.

        ``keep`` are jobs the caller itself runs (its renewals may lag behind a
        slow process start). Returns the ids queued again and the ids failed
        with ``retries_exhausted``.
        """
        now = time.time() if now is None else now
        with self._connect() as db:
            db.execute(self.BEGIN)
            for job_id in keep:  # renewed first, so what follows leaves them alone
                db.execute(f"UPDATE jobs SET lease_expires = {self.GREATEST}("
                           "COALESCE(lease_expires, 0), ?) "
                           "WHERE id = ? AND status = 'running'", (now + 1.0, job_id))
            exhausted = db.execute(
                "UPDATE jobs SET status = 'failed', finished_at = ?, error_json = ?, "
                "timings_json = '{}', lease_token = NULL, lease_expires = NULL "
                "WHERE status = 'running' AND (lease_expires IS NULL OR lease_expires < ?) "
                "AND attempts >= ? RETURNING id",
                (now, json.dumps(_retries_exhausted(max_attempts), sort_keys=True), now,
                 max_attempts),
            ).fetchall()
            requeued = db.execute(
                "UPDATE jobs SET status = 'queued', progress = 0, stage = 'requeued', "
                "started_at = NULL, lease_token = NULL, lease_expires = NULL "
                "WHERE status = 'running' AND (lease_expires IS NULL OR lease_expires < ?) "
                "RETURNING id",
                (now,),
            ).fetchall()
            db.execute("COMMIT")
        return [row["id"] for row in requeued], [row["id"] for row in exhausted]

    def release(self, job_ids: list[str]) -> list[str]:
        """Running jobs given up on purpose (a service stopping) go back to the queue."""
        released = []
        with self._connect() as db:
            for job_id in job_ids:
                row = db.execute(
                    "UPDATE jobs SET status = 'queued', progress = 0, stage = 'requeued', "
                    "started_at = NULL, lease_token = NULL, lease_expires = NULL "
                    "WHERE id = ? AND status = 'running' RETURNING id", (job_id,),
                ).fetchone()
                if row is not None:
                    released.append(row["id"])
        return released

    def delete(self, job_id: str) -> None:
        with self._connect() as db:
            db.execute("DELETE FROM jobs WHERE id = ?", (job_id,))
        shutil.rmtree(self.job_dir(job_id), ignore_errors=True)

    # --- reads -----------------------------------------------------------------------

    def get(self, job_id: str, owner: str | None = None) -> JobRecord | None:
        """The job, or None (also when it belongs to another owner)."""
        with self._connect() as db:
            row = db.execute("SELECT * FROM jobs WHERE id = ?", (job_id,)).fetchone()
        if row is None or (owner is not None and row["owner"] != owner):
            return None
        return _record(row)

    def get_many(self, job_ids: Iterable[str]) -> list[JobRecord]:
        """The jobs of ``job_ids`` that exist (any owner), in no particular order."""
        ids = list(job_ids)
        records: list[JobRecord] = []
        for start in range(0, len(ids), 500):  # bounded statements
            chunk = ids[start:start + 500]
            with self._connect() as db:
                rows = db.execute(f"SELECT * FROM jobs WHERE id IN ({', '.join('?' * len(chunk))})",
                                  tuple(chunk)).fetchall()
            records += [_record(row) for row in rows]
        return records

    def get_by_key(self, owner: str, idempotency_key: str) -> JobRecord | None:
        """The owner's job made with this Idempotency-Key, or None."""
        with self._connect() as db:
            row = db.execute(
                "SELECT * FROM jobs WHERE owner = ? AND idempotency_key = ?",
                (owner, idempotency_key),
            ).fetchone()
        return _record(row) if row is not None else None

    def list(self, owner: str, limit: int, after: int = 0) -> list[JobRecord]:
        """The owner's jobs, oldest first, after sequence number ``after``."""
        with self._connect() as db:
            rows = db.execute(
                "SELECT * FROM jobs WHERE owner = ? AND seq > ? ORDER BY seq LIMIT ?",
                (owner, after, limit),
            ).fetchall()
        return [_record(row) for row in rows]

    def count(self, owner: str) -> int:
        with self._connect() as db:
            return int(db.execute("SELECT COUNT(*) AS n FROM jobs WHERE owner = ?", (owner,))
                       .fetchone()["n"])

    def counts(self) -> dict[str, int]:
        """Jobs per status."""
        with self._connect() as db:
            rows = db.execute("SELECT status, COUNT(*) AS n FROM jobs GROUP BY status").fetchall()
        found = {row["status"]: int(row["n"]) for row in rows}
        return {s: found.get(s, 0) for s in ("queued", "running", "succeeded", "failed")}


    # --- maps ------------------------------------------------------------------------

    def create_map(self, record: MapRecord, max_maps: int) -> MapRecord | None:
        """Insert a map unless its owner holds ``max_maps`` already (then None)."""
        values = (record.id, record.owner, record.created_at, record.updated_at,
                  record.used_at, json.dumps(record.request, sort_keys=True), record.owner,
                  max_maps)
        with self._connect() as db:
            # One statement: the count and the insert see the same table.
            row = db.execute(
                "INSERT INTO maps (id, owner, created_at, updated_at, used_at, frames, "
                "revision, request_json) SELECT ?, ?, ?, ?, ?, 0, 0, ? "
                "WHERE (SELECT COUNT(*) FROM maps WHERE owner = ?) < ? RETURNING *",
                values,
            ).fetchone()
        return _map_record(row) if row is not None else None

    def get_map(self, map_id: str, owner: str | None = None,
                touch: float | None = None) -> MapRecord | None:
        """The map, or None (also another owner's); with ``touch``, ``used_at`` set to it
        (committed without waiting for the disk, as :meth:`update_map`'s)."""
        with self._connect() as db:
            if touch is None:
                row = db.execute("SELECT * FROM maps WHERE id = ?", (map_id,)).fetchone()
            else:
                for statement in self.RELAXED_BEGIN:
                    db.execute(statement)
                row = db.execute("UPDATE maps SET used_at = ? WHERE id = ? AND owner = ? "
                                 "RETURNING *", (touch, map_id, owner)).fetchone()
                for statement in self.RELAXED_END:
                    db.execute(statement)
        if row is None or (owner is not None and row["owner"] != owner):
            return None
        return _map_record(row)

    def update_map(self, map_id: str, frames: int, revision: int,
                   summary: dict[str, Any] | None, now: float) -> MapRecord | None:
        """Record an append; None when the map is gone (deleted meanwhile).

        The commit does not wait for the disk (SQLite ``synchronous = NORMAL``
        in WAL mode, PostgreSQL ``synchronous_commit = off``): waiting was 24 ms
        of an append's median and 400 ms at worst. A power cut may lose the
        last appends' rows, never the database; the map's state file, which
        holds its frame count too, is then ahead, and the next append records
        the state's count.
        """
        with self._connect() as db:
            for statement in self.RELAXED_BEGIN:
                db.execute(statement)
            row = db.execute(
                "UPDATE maps SET frames = ?, revision = ?, summary_json = ?, updated_at = ?, "
                "used_at = ? WHERE id = ? RETURNING *",
                (frames, revision, json.dumps(summary, sort_keys=True) if summary else None,
                 now, now, map_id),
            ).fetchone()
            for statement in self.RELAXED_END:
                db.execute(statement)
        return _map_record(row) if row is not None else None

    def list_maps(self, owner: str, limit: int, after: int = 0) -> builtins.list[MapRecord]:
        """The owner's maps, oldest first, after sequence number ``after``."""
        with self._connect() as db:
            rows = db.execute(
                "SELECT * FROM maps WHERE owner = ? AND seq > ? ORDER BY seq LIMIT ?",
                (owner, after, limit),
            ).fetchall()
        return [_map_record(row) for row in rows]

    def count_maps(self, owner: str) -> int:
        with self._connect() as db:
            return int(db.execute("SELECT COUNT(*) AS n FROM maps WHERE owner = ?", (owner,))
                       .fetchone()["n"])

    def delete_map(self, map_id: str, owner: str | None = None) -> bool:
        """Delete the map's row (only the owner's, with ``owner``); whether there was one.

        Its files are the caller's to remove (under the map's lock).
        """
        with self._connect() as db:
            cursor = db.execute(
                "DELETE FROM maps WHERE id = ? AND (CAST(? AS TEXT) IS NULL OR owner = ?)",
                (map_id, owner, owner))
            return cursor.rowcount == 1

    def expire_maps(self, used_before: float) -> builtins.list[str]:
        """Delete the maps last used before ``used_before``; their ids."""
        with self._connect() as db:
            rows = db.execute("DELETE FROM maps WHERE used_at < ? RETURNING id",
                              (used_before,)).fetchall()
        return [row["id"] for row in rows]

    def map_ids(self, map_ids: Iterable[str]) -> set[str]:
        """Which of ``map_ids`` have a row."""
        ids, found = list(map_ids), set()
        for start in range(0, len(ids), 500):
            chunk = ids[start:start + 500]
            with self._connect() as db:
                rows = db.execute(
                    f"SELECT id FROM maps WHERE id IN ({', '.join('?' * len(chunk))})",
                    tuple(chunk)).fetchall()
            found |= {row["id"] for row in rows}
        return found


class JobStore(SqlJobStore):
    """Jobs in SQLite at ``database`` (WAL journal: workers write while the server reads)."""

    BEGIN = "BEGIN IMMEDIATE"
    GREATEST = "MAX"
    INTEGRITY_ERRORS = (sqlite3.IntegrityError,)
    # For this connection only (each statement opens its own).
    RELAXED_BEGIN = ("PRAGMA synchronous = NORMAL",)

    def __init__(self, database: Path, data_dir: Path) -> None:
        super().__init__(str(database), data_dir)
        self.database = Path(database)
        self._keeper: sqlite3.Connection | None = None

    def initialise(self) -> None:
        super().initialise()
        # One connection held open while the store is: each statement's own connection
        # is then never the last to close, and closing the last one checkpoints the WAL
        # and waits for the disk (20 ms a statement here; 0.2 ms with this one open).
        if self._keeper is None:
            self._keeper = sqlite3.connect(self.database, check_same_thread=False)
            self._keeper.execute("SELECT 1 FROM jobs LIMIT 1").fetchall()  # opens the WAL

    def close(self) -> None:
        if self._keeper is not None:
            self._keeper.close()
            self._keeper = None

    @contextmanager
    def _connect(self) -> Iterator[sqlite3.Connection]:
        connection = sqlite3.connect(self.database, timeout=30.0, isolation_level=None)
        connection.row_factory = sqlite3.Row
        try:
            connection.execute("PRAGMA busy_timeout = 30000")
            yield connection
        finally:
            connection.close()

    def _create_schema(self, db: Any) -> None:
        self.database.parent.mkdir(parents=True, exist_ok=True)
        db.execute("PRAGMA journal_mode = WAL")
        db.executescript(SCHEMA)
        present = {row["name"] for row in db.execute("PRAGMA table_info(jobs)")}
        for name, sql_type in ADDED_COLUMNS:
            if name not in present:  # a data folder from an earlier version
                db.execute(f"ALTER TABLE jobs ADD COLUMN {name} {sql_type}")


#: Connections a forked child inherited from its parent's store: kept referenced so
#: that they are never finalised (which would end the parent's session) in the child.
_INHERITED: list[Any] = []

#: The jobs table in PostgreSQL: SCHEMA's columns, with PostgreSQL's types.
POSTGRES_SCHEMA = (
    SCHEMA.replace("seq INTEGER PRIMARY KEY AUTOINCREMENT",
                   "seq BIGINT GENERATED ALWAYS AS IDENTITY PRIMARY KEY")
    .replace(" REAL", " DOUBLE PRECISION").replace(" INTEGER", " BIGINT")
)


class _Postgres:
    """A psycopg connection that takes the statements' ``?`` placeholders."""

    def __init__(self, connection: Any) -> None:
        self.connection = connection

    def execute(self, sql: str, params: tuple[Any, ...] | dict[str, Any] = ()) -> Any:
        if isinstance(params, dict):
            sql = re.sub(r":(\w+)", r"%(\1)s", sql)
        else:
            sql = sql.replace("?", "%s")
        return self.connection.execute(sql, params)


class PostgresJobStore(SqlJobStore):
    """Jobs in PostgreSQL at ``url`` (``postgresql://user@host:port/db``), psycopg 3.

    Every API process and worker of a distributed service opens the same
    database; claims lock the row they take and skip rows others lock, so no
    two processes claim one job.
    """

    CLAIM_LOCK = " FOR UPDATE SKIP LOCKED"
    # SET LOCAL: for this transaction only, not the pooled connection's next ones.
    RELAXED_BEGIN = ("BEGIN", "SET LOCAL synchronous_commit = off")
    RELAXED_END = ("COMMIT",)
    #: Idle connections kept for the next statement. Opening one costs the server a
    #: new backend process (~10 ms of its CPU): a new connection per statement was
    #: a third of a job's CPU in the distributed mode.
    IDLE_CONNECTIONS = 4

    def __init__(self, url: str, data_dir: Path, connect_timeout: float = 5.0) -> None:
        import psycopg

        super().__init__(url, data_dir)
        self.url = url
        self.connect_timeout = connect_timeout
        self.INTEGRITY_ERRORS = (psycopg.IntegrityError,)
        self._idle: list[Any] = []
        self._idle_lock = threading.Lock()
        self._pid = os.getpid()

    def _take(self) -> Any:
        """An idle connection that answers, or a new one (fails fast when the server is
        down, unlike a pool that waits for one)."""
        import psycopg
        from psycopg.rows import dict_row

        while True:
            with self._idle_lock:
                if self._pid != os.getpid():
                    # A forked child: the parent's connections share its sockets. Closing
                    # one here would end the parent's session, so they are only forgotten.
                    _INHERITED.extend(self._idle)
                    self._idle, self._pid = [], os.getpid()
                connection = self._idle.pop() if self._idle else None
            if connection is None:
                break
            try:
                connection.execute("")  # one round trip: alive after a server restart?
                return connection
            except psycopg.Error:
                connection.close()
        try:
            return psycopg.connect(self.url, autocommit=True, row_factory=dict_row,
                                   connect_timeout=max(1, round(self.connect_timeout)))
        except psycopg.OperationalError as exc:
            raise StoreUnavailable(f"the job database does not answer: {exc}") from exc

    def _give_back(self, connection: Any) -> None:
        from psycopg.pq import TransactionStatus

        if (not connection.closed and not connection.broken
                and connection.info.transaction_status == TransactionStatus.IDLE
                and self._pid == os.getpid()):
            with self._idle_lock:
                if len(self._idle) < self.IDLE_CONNECTIONS:
                    self._idle.append(connection)
                    return
        connection.close()

    def close(self) -> None:
        """Close the idle connections (the store still works after: it opens new ones)."""
        with self._idle_lock:
            idle, self._idle = (self._idle, []) if self._pid == os.getpid() else ([], [])
        for connection in idle:
            connection.close()

    @contextmanager
    def _connect(self) -> Iterator[_Postgres]:
        import psycopg

        connection = self._take()
        try:
            yield _Postgres(connection)
        except psycopg.OperationalError as exc:  # the connection was lost meanwhile
            connection.close()
            self.close()  # the server went away: the idle ones are gone too
            raise StoreUnavailable(f"the job database stopped answering: {exc}") from exc
        finally:  # kept only if idle (not inside a transaction a failure left open)
            if not connection.closed:
                self._give_back(connection)

    def _create_schema(self, db: Any) -> None:
        # One process creates the table at a time (API processes may start together).
        db.execute("SELECT pg_advisory_lock(7263001)")
        try:
            for statement in POSTGRES_SCHEMA.split(";"):
                if statement.strip():
                    db.execute(statement)
        finally:
            db.execute("SELECT pg_advisory_unlock(7263001)")


def open_store(locator: str | Path, data_dir: Path) -> SqlJobStore:
    """The job store at ``locator``: a ``postgresql://`` URL, or an SQLite file's path."""
    text = str(locator)
    if text.startswith(("postgresql://", "postgres://")):
        return PostgresJobStore(text, data_dir)
    return JobStore(Path(text), data_dir)
