"""Two API processes on one PostgreSQL database and one shared data folder.

Each process takes uploads and runs jobs in its own worker processes; the
jobs table is shared, so any process answers for any job, and a job whose
process died is run again by another once its lease has run out. Real
servers (``manhattan-mesh serve``), a real PostgreSQL (``_postgres``), the
real kitchen frame.
"""

from __future__ import annotations

import concurrent.futures
import signal
import time
from collections.abc import Iterator
from pathlib import Path

import pytest

from tests.service._live import (
    KITCHEN,
    KITCHEN_FIELDS,
    KITCHEN_MAP,
    KITCHEN_SEQ,
    LiveServer,
    append_frame,
    kitchen_sequence,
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


def test_a_map_is_shared_by_both_processes_and_survives_their_restart(
        postgres: PostgresServer, tmp_path: Path) -> None:
    """Appends on A and on B (at once, too: one at a time across processes), both
    restarted, the map still there and growing."""
    if not KITCHEN_SEQ.is_dir():
        pytest.skip(f"no real sequence at {KITCHEN_SEQ}")
    frames = kitchen_sequence(7)
    env = {"MANHATTAN_MESH_DATABASE_URL": postgres.database()}
    data = tmp_path / "shared-data"
    a, b = start_server(data, workers=1, env=env), start_server(data, workers=1, env=env)
    try:
        with a.client() as client_a, b.client() as client_b:
            opened = client_a.post("/v1/maps", json=KITCHEN_MAP)
            assert opened.status_code == 201, opened.text
            map_id = opened.json()["id"]
            for depth, pose in frames[:2]:
                assert append_frame(client_a, map_id, depth, pose).status_code == 200
            seen = client_b.get(f"/v1/maps/{map_id}").json()
            assert seen["frames"] == 2 and seen["scene"]["walls"], seen
            answer = append_frame(client_b, map_id, *frames[2])
            assert answer.status_code == 200, answer.text
            assert answer.json()["frames"] == 3
            assert client_a.get(f"/v1/maps/{map_id}").json()["frames"] == 3
            with concurrent.futures.ThreadPoolExecutor(2) as pool:
                both = list(pool.map(lambda c, f: append_frame(c, map_id, *f),
                                     (client_a, client_b), frames[3:5]))
            assert [r.status_code for r in both] == [200, 200], [r.text for r in both]
            assert sorted(r.json()["frames"] for r in both) == [4, 5]
            before = client_b.get(f"/v1/maps/{map_id}").json()
    finally:
        b.stop()
        a.stop()
    a, b = start_server(data, workers=1, env=env), start_server(data, workers=1, env=env)
    try:
        with a.client() as client_a, b.client() as client_b:
            after = client_a.get(f"/v1/maps/{map_id}").json()
            assert (after["frames"], after["revision"], after["scene"]) == (
                5, before["revision"], before["scene"])
            answer = append_frame(client_b, map_id, *frames[5])
            assert answer.status_code == 200, answer.text
            assert answer.json()["frames"] == 6
            glb = client_a.get(f"/v1/maps/{map_id}/exports/glb")
            assert glb.status_code == 200 and glb.content[:4] == b"glTF"
            assert client_b.get(f"/v1/maps/{map_id}/exports/glb").headers["etag"] == \
                glb.headers["etag"]
            assert client_b.delete(f"/v1/maps/{map_id}").status_code == 204
            assert client_a.get(f"/v1/maps/{map_id}").status_code == 404
            assert not (data / "maps" / map_id).exists()
    finally:
        b.stop()
        a.stop()
