"""The job store: one SQLite table of jobs, and one folder of files per job.

Every process of the service opens its own connections (the server, each
worker), so the store holds only paths; SQLite's WAL journal lets workers
write progress while the server reads. A job is a row; its files are
``<data_dir>/jobs/<id>/``: the upload, ``scene.json``, ``result.npz`` (labels,
element index and sample positions) and ``exports/``.

Statuses go ``queued -> running -> succeeded | failed``. A job that was
running when the service stopped is queued again when it starts
(:meth:`JobStore.requeue_running`), so an accepted job is always finished or
reported failed.
"""

from __future__ import annotations

import json
import shutil
import sqlite3
import time
import uuid
from collections.abc import Iterator
from contextlib import contextmanager
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any, Literal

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
    timings_json TEXT
);
CREATE UNIQUE INDEX IF NOT EXISTS jobs_idempotency ON jobs (owner, idempotency_key)
    WHERE idempotency_key IS NOT NULL;
CREATE INDEX IF NOT EXISTS jobs_owner ON jobs (owner, seq);
CREATE INDEX IF NOT EXISTS jobs_status ON jobs (status, seq);
"""

#: Every column but seq, in table order.
COLUMNS = (
    "id", "owner", "status", "created_at", "started_at", "finished_at", "progress", "stage",
    "attempts", "input_name", "input_format", "input_kind", "input_bytes", "request_json",
    "request_hash", "idempotency_key", "error_json", "timings_json",
)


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

    @property
    def done(self) -> bool:
        return self.status in ("succeeded", "failed")


def _record(row: sqlite3.Row) -> JobRecord:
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
        seq=row["seq"],
    )


class IdempotencyConflict(Exception):
    """An ``Idempotency-Key`` was used before with a different upload or parameters."""

    def __init__(self, existing: JobRecord) -> None:
        super().__init__(existing.id)
        self.existing = existing


class JobStore:
    """Jobs in SQLite at ``database``, their files under ``data_dir/jobs``."""

    def __init__(self, database: Path, data_dir: Path) -> None:
        self.database = Path(database)
        self.data_dir = Path(data_dir)
        self.jobs_dir = self.data_dir / "jobs"

    # --- connections -----------------------------------------------------------------

    @contextmanager
    def _connect(self) -> Iterator[sqlite3.Connection]:
        connection = sqlite3.connect(self.database, timeout=30.0, isolation_level=None)
        connection.row_factory = sqlite3.Row
        try:
            connection.execute("PRAGMA busy_timeout = 30000")
            yield connection
        finally:
            connection.close()

    def initialise(self) -> None:
        """Create the folders, the table and WAL mode (idempotent)."""
        self.jobs_dir.mkdir(parents=True, exist_ok=True)
        self.database.parent.mkdir(parents=True, exist_ok=True)
        with self._connect() as db:
            db.execute("PRAGMA journal_mode = WAL")
            db.executescript(SCHEMA)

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
            "error_json": None, "timings_json": None,
        }
        with self._connect() as db:
            try:
                db.execute(
                    f"INSERT INTO jobs ({', '.join(COLUMNS)}) "
                    f"VALUES ({', '.join(':' + c for c in COLUMNS)})",
                    values,
                )
            except sqlite3.IntegrityError:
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

    def claim_next(self) -> JobRecord | None:
        """The oldest queued job, now marked running (atomically), or None."""
        now = time.time()
        with self._connect() as db:
            row = db.execute(
                "UPDATE jobs SET status = 'running', started_at = ?, progress = 0, "
                "stage = 'starting', attempts = attempts + 1 "
                "WHERE seq = (SELECT seq FROM jobs WHERE status = 'queued' ORDER BY seq LIMIT 1) "
                "AND status = 'queued' RETURNING *",
                (now,),
            ).fetchone()
        return _record(row) if row is not None else None

    def set_progress(self, job_id: str, stage: str, fraction: float) -> None:
        with self._connect() as db:
            db.execute(
                "UPDATE jobs SET stage = ?, progress = ? WHERE id = ? AND status = 'running'",
                (stage, max(0.0, min(1.0, float(fraction))), job_id),
            )

    def succeed(self, job_id: str, timings: dict[str, float]) -> bool:
        """Mark a running job succeeded; False when it is no longer running (deleted, failed)."""
        with self._connect() as db:
            cursor = db.execute(
                "UPDATE jobs SET status = 'succeeded', finished_at = ?, progress = 1, "
                "stage = 'done', timings_json = ? WHERE id = ? AND status = 'running'",
                (time.time(), json.dumps(timings, sort_keys=True), job_id),
            )
            return cursor.rowcount == 1

    def fail(self, job_id: str, problem: dict[str, Any], timings: dict[str, float] | None = None
             ) -> bool:
        """Mark a queued or running job failed with a problem document.

        ``stage`` keeps the stage it failed in.
        """
        with self._connect() as db:
            cursor = db.execute(
                "UPDATE jobs SET status = 'failed', finished_at = ?, "
                "error_json = ?, timings_json = ? WHERE id = ? AND status IN ('queued', 'running')",
                (time.time(), json.dumps(problem, sort_keys=True),
                 json.dumps(timings or {}, sort_keys=True), job_id),
            )
            return cursor.rowcount == 1

    def requeue_running(self) -> list[str]:
        """Jobs left running by a stopped service go back to the queue; their ids."""
        with self._connect() as db:
            rows = db.execute(
                "UPDATE jobs SET status = 'queued', progress = 0, stage = 'requeued', "
                "started_at = NULL WHERE status = 'running' RETURNING id"
            ).fetchall()
        return [row["id"] for row in rows]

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
            return int(db.execute("SELECT COUNT(*) FROM jobs WHERE owner = ?", (owner,))
                       .fetchone()[0])

    def counts(self) -> dict[str, int]:
        """Jobs per status."""
        with self._connect() as db:
            rows = db.execute("SELECT status, COUNT(*) AS n FROM jobs GROUP BY status").fetchall()
        found = {row["status"]: int(row["n"]) for row in rows}
        return {s: found.get(s, 0) for s in ("queued", "running", "succeeded", "failed")}
