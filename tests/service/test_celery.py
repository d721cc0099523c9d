"""The distributed mode: two API processes, two Celery workers, Redis and PostgreSQL.

Real processes throughout (``manhattan-mesh serve`` and ``manhattan-mesh
worker``), a real Redis without persistence and a real PostgreSQL, the real
kitchen frame. What is checked is what an operator relies on: any API
process answers for any job, a worker killed mid-job costs nothing but time,
and a broker that loses its messages loses no job.
"""

from __future__ import annotations

import contextlib
import json
import signal
import time
from collections.abc import Iterator
from dataclasses import dataclass
from pathlib import Path

import pytest

from tests.service._live import (
    KITCHEN,
    KITCHEN_FIELDS,
    KITCHEN_MAP,
    KITCHEN_SEQ,
    LiveServer,
    Worker,
    append_frame,
    kitchen_sequence,
    start_server,
    start_worker,
    upload,
    wait_for_job,
)
from tests.service._postgres import PostgresServer
from tests.service._redis import RedisServer, redis_server

pytestmark = pytest.mark.distributed

#: A short lease and re-announcement, so recoveries take seconds.
LEASE_S = 2
REANNOUNCE_S = 2


@dataclass
class Cluster:
    apis: list[LiveServer]
    workers: list[Worker]
    redis: RedisServer
    env: dict[str, str]  # the MANHATTAN_MESH_* settings of every process


@pytest.fixture
def cluster(postgres: PostgresServer, tmp_path: Path) -> Iterator[Cluster]:
    if not KITCHEN.is_file():
        pytest.skip(f"no real data at {KITCHEN}")
    try:
        redis_context = redis_server()
        redis = redis_context.__enter__()
    except FileNotFoundError as exc:
        pytest.skip(str(exc))
    data = tmp_path / "shared-data"
    env = {"MANHATTAN_MESH_DATABASE_URL": postgres.database(),
           "MANHATTAN_MESH_BROKER_URL": redis.url,
           "MANHATTAN_MESH_JOB_LEASE": str(LEASE_S),
           "MANHATTAN_MESH_REANNOUNCE_AFTER": str(REANNOUNCE_S),
           "MANHATTAN_MESH_DATA_DIR": str(data)}
    apis: list[LiveServer] = []
    workers: list[Worker] = []
    try:
        for _ in range(2):
            apis.append(start_server(data, workers=1, env=env))
        for n in range(2):
            workers.append(start_worker(env, tmp_path / f"worker-{n}.log"))
        yield Cluster(apis, workers, redis, env)
    finally:
        for worker in workers:
            worker.stop()
        for api in apis:
            api.stop()
        redis_context.__exit__(None, None, None)


def _started(worker: Worker) -> list[str]:
    """Ids of the jobs a worker started (its log lines)."""
    ids = []
    for line in worker.log().splitlines():
        with contextlib.suppress(ValueError, KeyError, TypeError):
            message = json.loads(line)["msg"]
            if message.startswith("job ") and " started (attempt " in message:
                ids.append(message.split()[1])
    return ids


def test_jobs_run_on_the_workers_and_any_api_answers(cluster: Cluster) -> None:
    a, b = cluster.apis
    with a.client() as client_a, b.client() as client_b:
        ids = [upload(client_a, KITCHEN, KITCHEN_FIELDS).json()["id"] for _ in range(3)]
        for job_id in ids:
            job = wait_for_job(client_b, job_id)
            assert job["status"] == "succeeded", job["error"]
            assert job["attempts"] == 1 and job["scene"]["walls"]
        glb = client_b.get(f"/v1/reconstructions/{ids[0]}/exports/glb")
        assert glb.status_code == 200 and glb.content[:4] == b"glTF"
        assert client_a.get("/readyz").json()["checks"]["broker"] == "ok"
    ran = [_started(w) for w in cluster.workers]
    assert sorted(ran[0] + ran[1]) == sorted(ids)  # each job once, on the workers
    assert not any("started" in e["msg"] for api in cluster.apis for e in api.logs()
                   if e["msg"].startswith("job "))  # and never on an API process


def test_a_worker_killed_mid_job_leaves_it_to_the_other(cluster: Cluster) -> None:
    a, _ = cluster.apis
    first, second = cluster.workers
    with a.client() as client:
        ids = [upload(client, KITCHEN, KITCHEN_FIELDS).json()["id"] for _ in range(2)]
        deadline = time.monotonic() + 60
        while not _started(first) and not _started(second):
            assert time.monotonic() < deadline, "no worker started a job"
            time.sleep(0.05)
        victim, survivor = (first, second) if _started(first) else (second, first)
        (taken,) = _started(victim)[:1]
        victim.kill()
        jobs = {job_id: wait_for_job(client, job_id, timeout=180) for job_id in ids}
    assert all(job["status"] == "succeeded" for job in jobs.values()), jobs
    assert jobs[taken]["attempts"] == 2  # run again, once, after its lease ran out
    assert taken in _started(survivor)


def test_a_broker_that_loses_its_messages_loses_no_job(cluster: Cluster) -> None:
    a, b = cluster.apis
    for worker in cluster.workers:  # nothing takes the messages while the broker goes
        worker.stop()
    with a.client() as client:
        ids = [upload(client, KITCHEN, KITCHEN_FIELDS).json()["id"] for _ in range(2)]
        cluster.redis.stop()  # no persistence: the queued messages are gone
        cluster.redis.start()
    restarted = [start_worker(cluster.env, a.log_path.with_name(f"again-{n}.log"))
                 for n in range(2)]
    try:
        with b.client() as client:
            jobs = [wait_for_job(client, job_id, timeout=180) for job_id in ids]
        assert [job["status"] for job in jobs] == ["succeeded", "succeeded"]
    finally:
        for worker in restarted:
            worker.stop()


def test_a_killed_api_process_leaves_the_other_serving(cluster: Cluster) -> None:
    a, b = cluster.apis
    with a.client() as client_a:
        ids = [upload(client_a, KITCHEN, KITCHEN_FIELDS).json()["id"] for _ in range(2)]
    assert a.kill() == -signal.SIGKILL
    with b.client() as client_b:
        for job_id in ids:
            job = wait_for_job(client_b, job_id, timeout=180)
            assert job["status"] == "succeeded", job["error"]
        new = upload(client_b, KITCHEN, KITCHEN_FIELDS)
        assert new.status_code == 202
        assert wait_for_job(client_b, new.json()["id"])["status"] == "succeeded"
        assert client_b.get("/readyz").json()["status"] == "ready"


def test_a_database_restart_makes_the_service_unready_then_recover(
        cluster: Cluster, postgres: PostgresServer) -> None:
    _, b = cluster.apis
    with b.client() as client:
        postgres.restart_under(client)
        job = wait_for_job(client, upload(client, KITCHEN, KITCHEN_FIELDS).json()["id"])
        assert job["status"] == "succeeded", job["error"]


def test_a_map_is_served_by_either_api_and_survives_their_restart(cluster: Cluster) -> None:
    """Appends run on the API processes (no worker), exports too; the map is in PostgreSQL
    and the shared data folder, so both APIs restarted still serve it."""
    if not KITCHEN_SEQ.is_dir():
        pytest.skip(f"no real sequence at {KITCHEN_SEQ}")
    frames = kitchen_sequence(4)
    a, b = cluster.apis
    with a.client() as client_a, b.client() as client_b:
        opened = client_a.post("/v1/maps", json=KITCHEN_MAP)
        assert opened.status_code == 201, opened.text
        map_id = opened.json()["id"]
        assert append_frame(client_a, map_id, *frames[0]).status_code == 200
        answer = append_frame(client_b, map_id, *frames[1])
        assert answer.status_code == 200, answer.text
        assert answer.json()["frames"] == 2
        before = client_a.get(f"/v1/maps/{map_id}").json()
        assert before["frames"] == 2 and before["scene"]["walls"]
    for api in cluster.apis:
        api.stop()
    data = Path(cluster.env["MANHATTAN_MESH_DATA_DIR"])
    again = [start_server(data, workers=1, env=cluster.env) for _ in range(2)]
    cluster.apis += again  # stopped with the cluster
    with again[0].client() as client_a, again[1].client() as client_b:
        after = client_b.get(f"/v1/maps/{map_id}").json()
        assert (after["frames"], after["scene"]) == (2, before["scene"])
        answer = append_frame(client_a, map_id, *frames[2])
        assert answer.status_code == 200 and answer.json()["frames"] == 3, answer.text
        glb = client_b.get(f"/v1/maps/{map_id}/exports/glb")
        assert glb.status_code == 200 and glb.content[:4] == b"glTF"
    for worker in cluster.workers:  # maps never reach the workers
        assert map_id not in worker.log()
