"""Two API processes on one PostgreSQL database and one shared data folder.

Each process takes uploads and runs jobs in its own worker processes; the
jobs table is shared, so any process answers for any job, and a job whose
process died is run again by another once its lease has run out. Real
servers (``manhattan-mesh serve``), a real PostgreSQL (``_postgres``), the
real kitchen frame.
"""

from __future__ import annotations

import signal
import time
from collections.abc import Iterator
from pathlib import Path

import pytest

from tests.service._live import (
    KITCHEN,
    KITCHEN_FIELDS,
    LiveServer,
    start_server,
    upload,
    wait_for_job,
)
from tests.service._postgres import PostgresServer

pytestmark = pytest.mark.distributed

#: A short lease, so a dead process's job runs again within seconds.
LEASE_S = 2


@pytest.fixture
def pair(postgres: PostgresServer, tmp_path: Path) -> Iterator[tuple[LiveServer, LiveServer]]:
    """API processes A and B, one worker each, on one database and one data folder."""
    if not KITCHEN.is_file():
        pytest.skip(f"no real data at {KITCHEN}")
    env = {"MANHATTAN_MESH_DATABASE_URL": postgres.database(),
           "MANHATTAN_MESH_JOB_LEASE": str(LEASE_S)}
    data = tmp_path / "shared-data"
    a = start_server(data, workers=1, env=env)
    try:
        b = start_server(data, workers=1, env=env)
        try:
            yield a, b
        finally:
            b.stop()
    finally:
        a.stop()


def test_an_upload_to_one_process_is_served_by_the_other(
        pair: tuple[LiveServer, LiveServer]) -> None:
    a, b = pair
    with a.client() as client_a, b.client() as client_b:
        accepted = upload(client_a, KITCHEN, KITCHEN_FIELDS)
        assert accepted.status_code == 202, accepted.text
        job_id = accepted.json()["id"]
        job = wait_for_job(client_b, job_id)
        assert job["status"] == "succeeded", job["error"]
        assert job["scene"]["walls"] and job["attempts"] == 1
        glb = client_b.get(f"/v1/reconstructions/{job_id}/exports/glb")
        assert glb.status_code == 200 and glb.content[:4] == b"glTF"
        again = client_a.get(f"/v1/reconstructions/{job_id}/exports/glb")
        assert again.headers["etag"] == glb.headers["etag"]
        listed = client_b.get("/v1/reconstructions").json()
        assert [j["id"] for j in listed["items"]] == [job_id]
        assert client_a.delete(f"/v1/reconstructions/{job_id}").status_code == 204
        assert client_b.get(f"/v1/reconstructions/{job_id}").status_code == 404


def test_a_killed_process_leaves_its_jobs_to_the_other(
        pair: tuple[LiveServer, LiveServer]) -> None:
    a, b = pair
    with a.client() as client_a:
        # Several frames, so that A's worker holds one when A dies.
        ids = [upload(client_a, KITCHEN, KITCHEN_FIELDS).json()["id"] for _ in range(4)]
        deadline = time.monotonic() + 60
        running_on_a = None
        while running_on_a is None:
            assert time.monotonic() < deadline, "no job ever ran on A"
            for job_id in ids:
                job = client_a.get(f"/v1/reconstructions/{job_id}").json()
                if job["status"] == "running" and any(
                        e["msg"] == f"job {job_id} started (attempt 1)" for e in a.logs()):
                    running_on_a = job_id
                    break
            time.sleep(0.05)
    assert a.kill() == -signal.SIGKILL
    with b.client() as client_b:
        jobs = {job_id: wait_for_job(client_b, job_id, timeout=180) for job_id in ids}
        assert all(job["status"] == "succeeded" for job in jobs.values()), jobs
        # A's running job was run again, once, by B after its lease ran out.
        assert jobs[running_on_a]["attempts"] == 2
        b.wait_for_log(lambda e: e["msg"] == f"job {running_on_a} started (attempt 2)",
                       timeout=0)
        assert client_b.get("/readyz").json()["status"] == "ready"


def test_a_database_restart_is_survived(pair: tuple[LiveServer, LiveServer],
                                        postgres: PostgresServer) -> None:
    a, b = pair
    with b.client() as client:
        assert client.get("/readyz").status_code == 200

        def refused() -> None:
            response = upload(client, KITCHEN, KITCHEN_FIELDS)
            assert response.status_code == 503, response.text
            assert response.json()["type"].endswith(":database_unavailable")
            assert "Retry-After" in response.headers

        postgres.restart_under(client, refused)
        job = wait_for_job(client, upload(client, KITCHEN, KITCHEN_FIELDS).json()["id"])
        assert job["status"] == "succeeded", job["error"]
    with a.client() as client_a:
        assert client_a.get("/readyz").status_code == 200


def test_processes_share_the_queue(pair: tuple[LiveServer, LiveServer]) -> None:
    """Jobs uploaded to A run on both processes' workers."""
    a, b = pair
    with a.client() as client:
        ids = [upload(client, KITCHEN, KITCHEN_FIELDS).json()["id"] for _ in range(4)]
        for job_id in ids:
            assert wait_for_job(client, job_id)["status"] == "succeeded"
    ran_on = {name: {e["msg"].split()[1] for e in server.logs()
                     if e["msg"].startswith("job ") and "started" in e["msg"]}
              for name, server in (("a", a), ("b", b))}
    assert set(ids) == ran_on["a"] | ran_on["b"]
    assert ran_on["a"] and ran_on["b"], ran_on
