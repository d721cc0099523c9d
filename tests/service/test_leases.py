"""Leases on running jobs: who may finish a job, when it runs again, when it stops trying.

The store alone (no app, no processes), so each rule is checked on its own
with a clock the test sets; on SQLite, and on PostgreSQL (``distributed``).
"""

from __future__ import annotations

import sqlite3
import time
from collections.abc import Callable
from pathlib import Path
from typing import Any

import pytest

from manhattan_mesh.service.store import JobRecord, JobStore, PostgresJobStore, SqlJobStore


@pytest.fixture
def make_store(store_kind: str, request: pytest.FixtureRequest
               ) -> Callable[[Path], SqlJobStore]:
    def make(tmp_path: Path) -> SqlJobStore:
        store: SqlJobStore
        if store_kind == "postgres":
            server = request.getfixturevalue("postgres")
            store = PostgresJobStore(server.database(), tmp_path)
        else:
            store = JobStore(tmp_path / "jobs.sqlite3", tmp_path)
        store.initialise()
        return store

    return make


def _queue(store: SqlJobStore, n: int = 1) -> list[str]:
    ids = []
    for i in range(n):
        record = JobRecord(
            id=store.new_id(), owner="-", status="queued", created_at=time.time(),
            input_name=f"room{i}.ply", input_format="ply", input_kind="points",
            input_bytes=10, request={"read": {}, "params": {}}, request_hash=str(i))
        store.create(record)
        ids.append(record.id)
    return ids


def test_only_the_lease_holder_finishes_a_job(
        tmp_path: Path, make_store: Any) -> None:
    store = make_store(tmp_path)
    (job_id,) = _queue(store)
    first = store.claim_next(lease=10.0)
    assert first is not None and first.lease_token is not None
    assert first.lease_expires == pytest.approx(time.time() + 10.0, abs=2.0)
    assert store.renew(job_id, first.lease_token, 10.0)
    assert not store.renew(job_id, "another-token", 10.0)
    assert not store.succeed(job_id, {}, token="another-token")
    assert not store.fail(job_id, {"detail": "x"}, token="another-token")
    assert store.get(job_id).status == "running"  # type: ignore[union-attr]
    assert store.succeed(job_id, {"total_ms": 1.0}, token=first.lease_token)
    done = store.get(job_id)
    assert done is not None and done.status == "succeeded" and done.lease_token is None


def test_a_live_lease_is_left_alone_and_an_expired_one_runs_again(
        tmp_path: Path, make_store: Any) -> None:
    store = make_store(tmp_path)
    (job_id,) = _queue(store)
    first = store.claim_next(lease=30.0)
    assert first is not None and first.lease_token is not None
    # Another process (a restarted service) sweeps while the worker still holds it.
    assert store.requeue_expired(max_attempts=3) == ([], [])
    assert store.get(job_id).status == "running"  # type: ignore[union-attr]
    # The worker died: nobody renews, the lease runs out.
    assert store.requeue_expired(max_attempts=3, now=time.time() + 31) == ([job_id], [])
    again = store.claim_next(lease=30.0)
    assert again is not None and again.id == job_id and again.attempts == 2
    # The first worker's token no longer finishes it: the job never counts twice.
    assert not store.succeed(job_id, {}, token=first.lease_token)
    assert store.succeed(job_id, {}, token=again.lease_token)


def test_a_job_whose_worker_keeps_dying_fails_with_retries_exhausted(
        tmp_path: Path, make_store: Any) -> None:
    store = make_store(tmp_path)
    (job_id,) = _queue(store)
    later = time.time()
    for attempt in (1, 2, 3):
        claimed = store.claim_next(lease=5.0)
        assert claimed is not None and claimed.attempts == attempt
        later += 10
        requeued, exhausted = store.requeue_expired(max_attempts=3, now=later)
        assert (requeued, exhausted) == (([job_id], []) if attempt < 3 else ([], [job_id]))
    record = store.get(job_id)
    assert record is not None and record.status == "failed"
    assert record.error is not None
    assert record.error["type"] == "urn:manhattan-mesh:problem:retries_exhausted"
    assert "3 times" in record.error["detail"]
    assert store.claim_next(lease=5.0) is None


def test_release_queues_only_running_jobs(
        tmp_path: Path, make_store: Any) -> None:
    store = make_store(tmp_path)
    running, done = _queue(store, 2)
    for _ in range(2):
        assert store.claim_next(lease=5.0) is not None
    store.succeed(done, {})
    assert store.release([running, done]) == [running]
    assert store.get(running).status == "queued"  # type: ignore[union-attr]
    assert store.get(done).status == "succeeded"  # type: ignore[union-attr]


def test_a_data_folder_from_before_leases_is_upgraded(tmp_path: Path) -> None:
    database = tmp_path / "jobs.sqlite3"
    with sqlite3.connect(database) as db:  # the table as the first release made it
        db.execute(
            "CREATE TABLE jobs (seq INTEGER PRIMARY KEY AUTOINCREMENT, id TEXT NOT NULL UNIQUE, "
            "owner TEXT NOT NULL, status TEXT NOT NULL, created_at REAL NOT NULL, "
            "started_at REAL, finished_at REAL, progress REAL NOT NULL DEFAULT 0, stage TEXT, "
            "attempts INTEGER NOT NULL DEFAULT 0, input_name TEXT NOT NULL, "
            "input_format TEXT NOT NULL, input_kind TEXT NOT NULL, input_bytes INTEGER NOT NULL, "
            "request_json TEXT NOT NULL, request_hash TEXT NOT NULL, idempotency_key TEXT, "
            "error_json TEXT, timings_json TEXT)")
        db.execute(
            "INSERT INTO jobs (id, owner, status, created_at, attempts, input_name, "
            "input_format, input_kind, input_bytes, request_json, request_hash) VALUES "
            "('old', '-', 'running', 0, 1, 'a.ply', 'ply', 'points', 1, '{}', 'h')")
    store = JobStore(database, tmp_path)
    store.initialise()
    # A job left running by the old version has no lease: it is expired at once.
    assert store.requeue_expired(max_attempts=3) == (["old"], [])
    assert store.get("old").status == "queued"  # type: ignore[union-attr]


def test_a_sweep_keeps_the_jobs_its_caller_runs(
        tmp_path: Path, make_store: Any) -> None:
    """A dispatcher's own job is never requeued under it, however late its renewal."""
    store = make_store(tmp_path)
    mine, lost = _queue(store, 2)
    for _ in range(2):
        assert store.claim_next(lease=1.0) is not None
    later = time.time() + 5
    assert store.requeue_expired(max_attempts=3, now=later, keep=[mine]) == ([lost], [])
    assert store.get(mine).status == "running"  # type: ignore[union-attr]
