"""End to end: a real ``manhattan-mesh serve`` in a subprocess, driven with httpx.

Real data (``../shared/data/real/``) goes through the whole path: upload,
queue, worker process, scene, exports. The service is also stopped with
SIGTERM in the middle of a queue, and killed outright, and started again on
the same data folder; fed by several clients at once; given an input with no
room in it; and run with API keys. Latencies are printed (run with ``-s`` to
see them); they are figures, not asserts.
"""

from __future__ import annotations

import io
import signal
import socket
import threading
import time
import zipfile
from collections.abc import Iterator
from datetime import datetime
from pathlib import Path
from typing import Any

import httpx
import numpy as np
import pytest
from prometheus_client.parser import text_string_to_metric_families

from manhattan_mesh.core.synthetic import make_room, sample_cloud
from tests.service._live import (
    KITCHEN,
    KITCHEN_FIELDS,
    REAL,
    ROOM_SCAN,
    LiveServer,
    live_server,
    start_server,
    upload,
    wait_for_job,
)

pytestmark = pytest.mark.skipif(not REAL.is_dir(), reason=f"no real data at {REAL}")

#: Smallest plausible export of a real room, bytes.
MIN_EXPORT_BYTES = 1024
#: Points of a synthetic test cloud: a job of a few tenths of a second.
SYNTHETIC_POINTS = 20_000
#: Two API keys (the service wants at least 16 characters).
KEY_A = "e2e-key-alpha-0123456789"
KEY_B = "e2e-key-bravo-9876543210"


def _latency(kind: str, what: str, seconds: float) -> None:
    print(f"\nLATENCY {kind:<18} {what:<44} {1000 * seconds:8.0f} ms")


def _timestamp(iso: str | None) -> float:
    assert iso is not None
    return datetime.fromisoformat(iso.replace("Z", "+00:00")).timestamp()


@pytest.fixture(scope="module")
def clouds(tmp_path_factory: pytest.TempPathFactory) -> list[Path]:
    """Small synthetic room scans (``core.synthetic``) as ``.npy`` files, one seed each."""
    folder = tmp_path_factory.mktemp("clouds")
    paths = []
    for seed in range(8):
        cloud, _ = sample_cloud(make_room("rectangular", seed), seed, n_points=SYNTHETIC_POINTS)
        path = folder / f"room-{seed}.npy"
        np.save(path, cloud.points_input)
        paths.append(path)
    return paths


@pytest.fixture(scope="module")
def server(tmp_path_factory: pytest.TempPathFactory, clouds: list[Path]) -> Iterator[LiveServer]:
    """One server for the module's plain tests, warmed up by one small job."""
    with live_server(tmp_path_factory.mktemp("live") / "data", workers=2) as live:
        with live.client() as client:
            started = time.perf_counter()
            response = upload(client, clouds[0], headers={"Prefer": "wait=60"})
            assert response.status_code == 201, response.text
            assert response.json()["status"] == "succeeded"
            _latency("cold start", "first job (starts the forkserver)",
                     time.perf_counter() - started)
        yield live


# --- real data, end to end ----------------------------------------------------------


EXPORTS = {
    "glb": ("model/gltf-binary", "scene.glb"),
    "usdz": ("model/vnd.usdz+zip", "scene.usdz"),
}


def _check_export(name: str, response: httpx.Response) -> None:
    media_type, file_name = EXPORTS[name]
    assert response.status_code == 200, response.text
    assert response.headers["content-type"] == media_type
    assert response.headers["content-disposition"] == f'attachment; filename="{file_name}"'
    assert response.headers["etag"].startswith('"')
    body = response.content
    assert len(body) > MIN_EXPORT_BYTES
    if name == "glb":
        assert body[:4] == b"glTF"
        assert int.from_bytes(body[8:12], "little") == len(body)  # GLB header: total length
    else:
        with zipfile.ZipFile(io.BytesIO(body)) as archive:
            assert archive.testzip() is None
            members = archive.namelist()
        assert members and members[0].endswith((".usdc", ".usda"))  # USDZ: the layer first


@pytest.mark.parametrize(
    ("path", "fields", "kind"),
    [(KITCHEN, KITCHEN_FIELDS, "depth"), (ROOM_SCAN, {}, "points")],
    ids=["kitchen-depth-frame", "room-scan"],
)
def test_real_input_to_glb_and_usdz(server: LiveServer, path: Path, fields: dict[str, str],
                                    kind: str) -> None:
    with server.client() as client:
        started = time.perf_counter()
        response = upload(client, path, fields)
        assert response.status_code == 202, response.text
        accepted = response.json()
        assert accepted["status"] in ("queued", "running", "succeeded")
        assert response.headers["location"] == accepted["links"]["self"]
        job = wait_for_job(client, accepted["id"])
        _latency("upload->succeeded", path.name, time.perf_counter() - started)
        assert job["status"] == "succeeded", job["error"]
        queued_s = _timestamp(job["started_at"]) - _timestamp(job["created_at"])
        print(f"        queued {1000 * queued_s:.0f} ms, then in the worker {job['timings_ms']}")
        assert job["attempts"] == 1
        assert job["input"] == {"name": path.name, "format": path.suffix[1:], "kind": kind,
                                "bytes": path.stat().st_size}
        scene = job["scene"]
        assert scene["schema_version"] == "1"
        assert scene["input"]["kind"] == kind
        assert len(scene["walls"]) >= 2
        assert set(EXPORTS) <= set(job["links"]["exports"])

        for name in EXPORTS:
            url = job["links"]["exports"][name]
            started = time.perf_counter()
            first = client.get(url)
            _latency(f"export {name} (new)", path.name, time.perf_counter() - started)
            _check_export(name, first)
            started = time.perf_counter()
            again = client.get(url)
            _latency(f"export {name} (cached)", path.name, time.perf_counter() - started)
            _check_export(name, again)
            assert again.content == first.content
            assert again.headers["etag"] == first.headers["etag"]
            unchanged = client.get(url, headers={"If-None-Match": first.headers["etag"]})
            assert unchanged.status_code == 304


# --- restart in the middle of a queue -----------------------------------------------


def test_restart_in_the_middle_of_a_queue(tmp_path: Path, clouds: list[Path]) -> None:
    data = tmp_path / "data"
    first = start_server(data, workers=1)
    try:
        with first.client() as client:
            done = upload(client, clouds[1], headers={"Prefer": "wait=60"})
            assert done.status_code == 201, done.text
            done_id = done.json()["id"]
            glb = client.get(f"/v1/reconstructions/{done_id}/exports/glb")
            assert glb.status_code == 200
            # Three real frames of ~2 s each on one worker: a queue behind a running job.
            ids = []
            for _ in range(3):
                response = upload(client, KITCHEN, KITCHEN_FIELDS)
                assert response.status_code == 202, response.text
                ids.append(response.json()["id"])
            deadline = time.monotonic() + 30
            while client.get(f"/v1/reconstructions/{ids[0]}").json()["status"] == "queued":
                assert time.monotonic() < deadline, "the first job never started"
                time.sleep(0.02)
            before = {i: client.get(f"/v1/reconstructions/{i}").json()["status"] for i in ids}
        assert "queued" in before.values(), before
        stopped_at = time.time()
        # uvicorn shuts down gracefully, then re-raises SIGTERM: either status is a clean stop.
        assert first.stop() in (0, -signal.SIGTERM), first.log_text()[-2000:]
    finally:
        first.stop()
    first.wait_for_log(lambda e: e["msg"] == "Application shutdown complete.", timeout=0)

    with live_server(data, workers=1) as second, second.client() as client:
        jobs = {i: wait_for_job(client, i) for i in ids}
        for job_id, job in jobs.items():
            assert job["status"] == "succeeded", job["error"]
            assert job["attempts"] >= 1
            if before[job_id] == "running":
                # Stopped and run again, unless it finished just before the stop.
                assert job["attempts"] >= 2 or _timestamp(job["finished_at"]) <= stopped_at
        interrupted = [i for i, job in jobs.items() if job["attempts"] >= 2]
        print(f"\nRESTART before the stop: {list(before.values())}; attempts after: "
              f"{[job['attempts'] for job in jobs.values()]}")
        assert len(interrupted) <= 1  # one worker: at most one job was running
        if interrupted:
            second.wait_for_log(lambda e: e["msg"] == f"job {interrupted[0]} started (attempt 2)")
        # What was done before the restart is still there, exports included.
        kept = client.get(f"/v1/reconstructions/{done_id}").json()
        assert kept["status"] == "succeeded" and kept["attempts"] == 1
        assert kept["scene"]["walls"]
        cached = client.get(f"/v1/reconstructions/{done_id}/exports/glb")
        assert cached.status_code == 200
        assert cached.headers["etag"] == glb.headers["etag"]
        assert cached.content == glb.content
        listed = client.get("/v1/reconstructions").json()
        assert {j["id"] for j in listed["items"]} == {done_id, *ids}
        assert client.get("/readyz").json()["queued"] == 0


def _running(pid: int) -> bool:
    """Whether process ``pid`` exists and is not a zombie (Linux ``/proc``)."""
    try:
        state = Path(f"/proc/{pid}/stat").read_text().rsplit(")", 1)[1].split()[0]
    except (OSError, IndexError):
        return False
    return state != "Z"


@pytest.mark.skipif(not Path("/proc/self/stat").exists(), reason="needs Linux /proc")
def test_a_crashed_service_runs_its_unfinished_jobs_again(tmp_path: Path) -> None:
    data = tmp_path / "data"
    lease = {"MANHATTAN_MESH_JOB_LEASE": "2"}
    first = start_server(data, workers=1, env=lease)
    try:
        with first.client() as client:
            ids = [upload(client, KITCHEN, KITCHEN_FIELDS).json()["id"] for _ in range(2)]
            deadline = time.monotonic() + 30
            while client.get(f"/v1/reconstructions/{ids[0]}").json()["status"] == "queued":
                assert time.monotonic() < deadline, "the first job never started"
                time.sleep(0.02)
            before = {i: client.get(f"/v1/reconstructions/{i}").json()["status"] for i in ids}
            children = first.descendants()  # the forkserver and the running job's worker
        assert len(children) >= 2, children
        # The server's process alone, as the kernel's OOM killer would: its children
        # are left to die by themselves (a parent-death signal and the lifeline).
        first.process.kill()
        assert first.process.wait(10) == -signal.SIGKILL
        # No orphan goes on writing to the job.
        deadline = time.monotonic() + 10
        while alive := [pid for pid in children if _running(pid)]:
            assert time.monotonic() < deadline, f"orphans still alive: {alive}"
            time.sleep(0.05)
    finally:
        first.stop()
    assert not any(e["msg"] == "Application shutdown complete." for e in first.logs())

    with live_server(data, workers=1, env=lease) as second, second.client() as client:
        jobs = {i: wait_for_job(client, i) for i in ids}
        assert [job["status"] for job in jobs.values()] == ["succeeded", "succeeded"]
        # What the crash left running is queued again when the service starts.
        left_running = [i for i in ids if before[i] == "running"]
        assert left_running == [ids[0]], before
        line = second.wait_for_log(lambda e: e["msg"].startswith("requeued"), timeout=0)
        assert ids[0] in line["msg"]
        assert jobs[ids[0]]["attempts"] == 2 and jobs[ids[1]]["attempts"] == 1


# --- concurrent clients ---------------------------------------------------------------


N_CLIENTS = 4
UPLOADS_PER_CLIENT = 2


def test_concurrent_uploads_from_several_clients(server: LiveServer, clouds: list[Path]
                                                 ) -> None:
    barrier = threading.Barrier(N_CLIENTS)
    results: list[tuple[int, str]] = []
    errors: list[BaseException] = []
    lock = threading.Lock()

    def client_thread(index: int) -> None:
        try:
            with server.client() as client:
                barrier.wait(timeout=30)
                for n in range(UPLOADS_PER_CLIENT):
                    path = clouds[(index * UPLOADS_PER_CLIENT + n) % len(clouds)]
                    response = upload(client, path, headers={"X-Request-ID": f"c{index}-u{n}"})
                    with lock:
                        results.append((response.status_code, response.json().get("id", "")))
        except BaseException as exc:  # reported by the main thread
            with lock:
                errors.append(exc)

    started = time.perf_counter()
    threads = [threading.Thread(target=client_thread, args=(i,)) for i in range(N_CLIENTS)]
    for thread in threads:
        thread.start()
    for thread in threads:
        thread.join(timeout=120)
    assert not errors, errors
    assert len(results) == N_CLIENTS * UPLOADS_PER_CLIENT
    assert all(status in (201, 202) for status, _ in results), results
    ids = [job_id for _, job_id in results]
    assert len(set(ids)) == len(ids)
    with server.client() as client:
        jobs = [wait_for_job(client, job_id) for job_id in ids]
        _latency("8 uploads->all done", f"{N_CLIENTS} clients x {UPLOADS_PER_CLIENT}, 2 workers",
                 time.perf_counter() - started)
        assert [j["status"] for j in jobs] == ["succeeded"] * len(jobs), [j["error"] for j in jobs]
        assert client.get("/healthz").json() == {"status": "ok"}
        ready = client.get("/readyz")
        assert ready.status_code == 200
        assert ready.json()["queued"] == ready.json()["running"] == 0


# --- a job that fails ----------------------------------------------------------------


def test_a_failed_job_says_why_and_the_log_stays_structured(server: LiveServer,
                                                            tmp_path: Path) -> None:
    # Scattered points: readable, so accepted, but no surface in them.
    rng = np.random.default_rng(0)
    floor_only = tmp_path / "scattered.npy"
    np.save(floor_only, rng.uniform(-2.0, 2.0, (5000, 3)))
    with server.client() as client:
        response = upload(client, floor_only,
                          headers={"Prefer": "wait=60", "X-Request-ID": "robot-7-scan-42"})
        assert response.status_code == 201, response.text
        job = response.json()
        assert job["status"] == "failed" and job["scene"] is None
        error = job["error"]
        assert error["status"] == 422 and error["type"].endswith(":reconstruction_failed")
        assert "planar samples to find the Manhattan frame" in error["detail"]
        export = client.get(f"{job['links']['self']}/exports/glb")
        assert export.status_code == 409
        assert export.headers["content-type"] == "application/problem+json"
        assert export.json()["type"].endswith(":job_failed")
        assert client.get("/readyz").status_code == 200
        deadline = time.monotonic() + 10  # the dispatcher counts it once the child is reaped
        while not any(labels == {"reason": "reconstruction_failed"} and value >= 1
                      for labels, value in _samples(client.get("/metrics").text).get(
                          "manhattan_mesh_job_failures_total", [])):
            assert time.monotonic() < deadline, "the failure was not counted"
            time.sleep(0.05)
    # The worker's own lines (its warnings too) are JSON like the server's.
    line = server.wait_for_log(lambda e: e["logger"] == "manhattan_mesh.service.worker"
                               and job["id"] in e["msg"])
    assert line["level"] == "warning"
    assert "planar samples to find the Manhattan frame" in line["msg"]
    # ... and carry the id of the upload that made the job.
    assert line["request_id"] == "robot-7-scan-42"
    lines = [text for text in server.log_text().splitlines() if text.strip()]
    assert len(server.logs()) == len(lines), [t for t in lines if not t.startswith("{")]


# --- logs and request ids -------------------------------------------------------------


def test_log_lines_carry_the_request_id(server: LiveServer) -> None:
    with server.client() as client:
        chosen = client.get("/v1/formats", headers={"X-Request-ID": "e2e-request-0001"})
        assigned = client.get("/v1/cameras")
        insane = client.get("/healthz", headers={"X-Request-ID": "not a sane id"})
    assert chosen.headers["x-request-id"] == "e2e-request-0001"
    for response, path in ((chosen, "/v1/formats"), (assigned, "/v1/cameras"),
                           (insane, "/healthz")):
        rid: str = response.headers["x-request-id"]

        def carries(entry: dict[str, Any], rid: str = rid) -> bool:
            return entry.get("request_id") == rid

        line = server.wait_for_log(carries)
        assert line["logger"] == "manhattan_mesh.service.access"
        assert (line["method"], line["path"], line["status"]) == ("GET", path, 200)
        assert line["ms"] >= 0 and line["level"] == "info"
    assert insane.headers["x-request-id"] != "not a sane id"
    # Everything the server writes is a JSON line with a time, a level and a request id.
    lines = [line for line in server.log_text().splitlines() if line.strip()]
    assert len(server.logs()) == len(lines)
    assert all({"ts", "level", "logger", "msg", "request_id"} <= set(e) for e in server.logs())


def test_without_keys_the_log_says_it_serves_127_0_0_1(server: LiveServer) -> None:
    assert server.host == "127.0.0.1"
    warning = server.wait_for_log(lambda e: e["logger"] == "manhattan_mesh.service.app"
                                  and e["level"] == "warning")
    assert "no API keys configured" in warning["msg"] and "127.0.0.1" in warning["msg"]


def _non_loopback_address() -> str | None:
    """An address of this machine other than loopback, if it has one (nothing is sent)."""
    with socket.socket(socket.AF_INET, socket.SOCK_DGRAM) as probe:
        try:
            probe.connect(("192.0.2.1", 9))  # TEST-NET-1: a route lookup, no packet
        except OSError:
            return None
        address: str = probe.getsockname()[0]
    return None if address.startswith("127.") or address == "0.0.0.0" else address


def test_host_0_0_0_0_without_keys_binds_127_0_0_1(tmp_path: Path) -> None:
    with live_server(tmp_path / "data", workers=1, host="0.0.0.0") as live:
        warning = live.wait_for_log(lambda e: e["logger"] == "manhattan_mesh.cli"
                                    and e["level"] == "warning")
        assert "binding to 127.0.0.1 instead of 0.0.0.0" in warning["msg"]
        assert live.host == "127.0.0.1"
        with live.client() as client:
            assert client.get("/healthz").status_code == 200
        address = _non_loopback_address()
        if address is not None:
            with pytest.raises(OSError), socket.create_connection((address, live.port), 2):
                pass


# --- API keys -----------------------------------------------------------------------


def _bearer(key: str) -> dict[str, str]:
    return {"Authorization": f"Bearer {key}"}


def _assert_unauthorized(response: httpx.Response) -> None:
    assert response.status_code == 401, response.text
    assert response.headers["content-type"] == "application/problem+json"
    assert response.headers["www-authenticate"].startswith("Bearer")
    problem: dict[str, Any] = response.json()
    assert problem["status"] == 401 and problem["type"].endswith(":unauthorized")
    assert "API key" in problem["detail"]


def _assert_not_found(response: httpx.Response) -> None:
    assert response.status_code == 404, response.text
    assert response.headers["content-type"] == "application/problem+json"
    assert response.json()["type"].endswith(":job_not_found")


def test_api_keys_isolate_callers(tmp_path: Path, clouds: list[Path]) -> None:
    env = {"MANHATTAN_MESH_API_KEYS": f"{KEY_A},{KEY_B}"}
    with live_server(tmp_path / "data", workers=1, env=env) as live, live.client() as client:
        # No key, or a wrong one: 401 with a challenge; health and metrics need none.
        _assert_unauthorized(upload(client, clouds[2]))
        _assert_unauthorized(client.get("/v1/reconstructions"))
        _assert_unauthorized(client.get("/v1/formats", headers=_bearer("x" * 20)))
        for path in ("/healthz", "/readyz", "/metrics"):
            assert client.get(path).status_code == 200, path

        made = upload(client, clouds[2], headers={**_bearer(KEY_A), "Prefer": "wait=60"})
        assert made.status_code == 201, made.text
        job_id = made.json()["id"]
        url = f"/v1/reconstructions/{job_id}"
        a_key, b_key = {"X-API-Key": KEY_A}, {"X-API-Key": KEY_B}

        # Key B cannot see, download or delete key A's job: it does not exist for B.
        _assert_not_found(client.get(url, headers=b_key))
        _assert_not_found(client.get(f"{url}/exports/glb", headers=_bearer(KEY_B)))
        _assert_not_found(client.delete(url, headers=b_key))
        assert client.get("/v1/reconstructions", headers=b_key).json() == {
            "items": [], "total": 0, "next": None}

        # Key A sees it, with either header.
        assert client.get(url, headers=a_key).json()["status"] == "succeeded"
        assert client.get(f"{url}/exports/glb", headers=_bearer(KEY_A)).content[:4] == b"glTF"
        listed = client.get("/v1/reconstructions", headers=a_key).json()
        assert [j["id"] for j in listed["items"]] == [job_id]
        assert client.delete(url, headers=a_key).status_code == 204
        _assert_not_found(client.get(url, headers=a_key))

        # With keys there is no anonymous warning, and no key is written anywhere in clear.
        assert not any("no API keys" in e["msg"] for e in live.logs())
        for written in [live.log_path, *live.data_dir.rglob("*")]:
            if written.is_file():
                content = written.read_bytes()
                assert KEY_A.encode() not in content and KEY_B.encode() not in content, written


# --- metrics ------------------------------------------------------------------------


def _samples(text: str) -> dict[str, list[tuple[dict[str, str], float]]]:
    found: dict[str, list[tuple[dict[str, str], float]]] = {}
    for family in text_string_to_metric_families(text):
        for sample in family.samples:
            found.setdefault(sample.name, []).append((sample.labels, sample.value))
    return found


def test_metrics_count_requests_and_time_jobs(server: LiveServer, clouds: list[Path]) -> None:
    with server.client() as client:
        made = upload(client, clouds[3], headers={"Prefer": "wait=60"})
        assert made.status_code == 201
        assert client.get(f"{made.json()['links']['self']}/exports/glb").status_code == 200
        response = client.get("/metrics")
    assert response.status_code == 200
    assert response.headers["content-type"].startswith("text/plain")
    samples = _samples(response.text)
    requests = {(labels["method"], labels["route"], labels["status"]): value
                for labels, value in samples["manhattan_mesh_http_requests_total"]}
    assert requests[("POST", "/v1/reconstructions", "201")] >= 1
    assert requests[("GET", "/v1/reconstructions/{job_id}/exports/{format}", "200")] >= 1
    jobs = {labels["status"]: value
            for labels, value in samples["manhattan_mesh_job_duration_seconds_count"]}
    assert jobs["succeeded"] >= 2  # the warm-up job and this one
    total = {labels["status"]: value
             for labels, value in samples["manhattan_mesh_job_duration_seconds_sum"]}
    assert total["succeeded"] > 0
    assert samples["manhattan_mesh_queue_depth"][0][1] == 0
    exports = {(labels["format"], labels["cache"]): value
               for labels, value in samples["manhattan_mesh_exports_total"]}
    assert exports[("glb", "miss")] >= 1
