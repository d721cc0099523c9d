"""Hostile input: every bad file, parameter and request gets its own 4xx, nothing more.

The corpus (``tests/service/hostile.py``) is sent to one app: each case must
get its status and problem type, as problem+json, and no job may be left
behind. Then what the corpus cannot show with one request at a time:
decoding happens in children with a time limit, a memory limit and a bound
(``/healthz`` stays fast meanwhile), a stalled body is cut off, links never
come from the Host header, and 405s list every method.
"""

from __future__ import annotations

import io
import socket
import statistics
import threading
import time
from pathlib import Path
from typing import Any

import numpy as np
import pytest

from manhattan_mesh.service.problems import PROBLEM_MEDIA_TYPE
from tests.service import hostile
from tests.service._live import live_server
from tests.service.conftest import Upload, assert_problem, ply_bytes

CASES = hostile.cases()


def test_the_corpus_covers_every_kind_of_attack() -> None:
    assert len(CASES) >= 60
    assert len({case.name for case in CASES}) == len(CASES)
    kinds = {case.file_name.rsplit(".", 1)[-1] for case in CASES if case.get is None}
    assert {"ply", "pcd", "npy", "png", "xyz", "bin", "zip"} <= kinds
    assert {case.status for case in CASES} == {404, 413, 415, 422}


@pytest.fixture(scope="module")
def hostile_api(open_app: Any) -> Any:
    with open_app(dispatch=False, max_decodes=4) as api:
        yield api


@pytest.mark.parametrize("case", CASES, ids=[case.name for case in CASES])
def test_a_hostile_request_gets_its_own_4xx(hostile_api: Any, case: hostile.Case) -> None:
    started = time.monotonic()
    if case.get is not None:
        response = hostile_api.get(case.get)
    else:
        response = hostile_api.post(
            "/v1/reconstructions", data=case.fields,
            files={"file": (case.file_name, case.content, "application/octet-stream")})
    assert time.monotonic() - started < 20, "no answer in time"
    assert_problem(response, case.status, case.code)
    # Refused means refused: no job, no folder left behind.
    assert hostile_api.state.store.counts()["queued"] == 0
    assert hostile_api.jobs_on_disk() == set()


def test_healthz_answers_at_once_while_decoder_bombs_are_refused(open_app: Any) -> None:
    bombs = [case for case in CASES if case.name in (
        "png 16-bit zip bomb of zeros", "pcd COUNT of 10 million for z",
        "ply vertex count larger than the body")]
    with open_app(dispatch=False, max_decodes=2) as api:
        api.get("/healthz")
        stop = threading.Event()
        answers: list[int] = []

        def attack(case: hostile.Case) -> None:
            while not stop.is_set():
                response = api.post("/v1/reconstructions", data=case.fields, files={
                    "file": (case.file_name, case.content, "application/octet-stream")})
                answers.append(response.status_code)

        attackers = [threading.Thread(target=attack, args=(case,)) for case in bombs * 2]
        for thread in attackers:
            thread.start()
        latencies = []
        try:
            time.sleep(0.5)
            for _ in range(30):
                started = time.perf_counter()
                assert api.get("/healthz").status_code == 200
                latencies.append(time.perf_counter() - started)
                time.sleep(0.05)
        finally:
            stop.set()
            for thread in attackers:
                thread.join(timeout=60)
        print(f"\nhealthz under attack: median {1000 * statistics.median(latencies):.1f} ms, "
              f"max {1000 * max(latencies):.1f} ms; {len(answers)} bombs answered "
              f"{sorted(set(answers))}")
        assert answers and set(answers) <= {413, 422, 503}
        assert statistics.median(latencies) < 0.1
        assert sorted(latencies)[int(0.9 * len(latencies))] < 0.1


def test_a_decoder_that_crashes_costs_only_its_child(open_app: Any,
                                                     small_cloud_upload: Upload) -> None:
    with open_app(dispatch=False) as api:
        api.state.decoders.decode = hostile.crash
        body = assert_problem(api.submit(small_cloud_upload), 422, "decoder_crashed",
                              "room.xyz", "SIGSEGV")
        assert "crashed" in body["detail"]
        assert api.get("/healthz").status_code == 200
        assert api.jobs_on_disk() == set()


def test_decoding_past_its_time_limit_is_refused(open_app: Any) -> None:
    bomb = next(case for case in CASES if case.name == "png 16-bit zip bomb of zeros")
    with open_app(dispatch=False, decode_time_limit=0.3) as api:
        response = api.post("/v1/reconstructions", data=bomb.fields,
                            files={"file": (bomb.file_name, bomb.content, "image/png")})
        assert_problem(response, 422, "decode_time_limit", "0.3 s", "a.png")


def test_decoding_past_its_memory_limit_is_refused(open_app: Any) -> None:
    # 3M float32 points: 36 MB of file, 72 MB as the float64 cloud, past 64 MiB.
    points = np.random.default_rng(0).uniform(0, 4, size=(3_000_000, 3))
    with open_app(dispatch=False, decode_memory_bytes=64 * 1024**2) as api:
        response = api.post("/v1/reconstructions",
                            files={"file": ("big.ply", ply_bytes(points), "application/ply")})
        assert_problem(response, 413, "input_too_large", "big.ply", str(64 * 1024**2),
                       "MANHATTAN_MESH_DECODE_MEMORY_BYTES")
        assert api.jobs_on_disk() == set()


def test_a_full_set_of_decoders_is_a_503_with_retry_after(open_app: Any,
                                                         small_cloud_upload: Upload) -> None:
    with open_app(dispatch=False, max_decodes=1) as api:
        decoders = api.state.decoders
        decoders.wait = 0.05
        assert decoders._slots.acquire(blocking=False)  # another upload is being decoded
        try:
            response = api.submit(small_cloud_upload)
        finally:
            decoders._slots.release()
        assert_problem(response, 503, "decoders_busy", "MANHATTAN_MESH_MAX_DECODES")
        assert response.headers["Retry-After"] == "1"
        assert api.submit(small_cloud_upload).status_code == 202


def test_an_up_vector_too_long_to_measure_is_still_an_up(api: Any,
                                                         small_cloud_upload: Upload) -> None:
    response = api.submit(small_cloud_upload, gravity="1e308,1e308,1e308")
    assert response.status_code == 202, response.text
    job = api.wait(response.json()["id"])
    assert job["status"] == "succeeded", job["error"]
    assert job["scene"]["gravity_hint"] == [1e308, 1e308, 1e308]


# --- HTTP --------------------------------------------------------------------------------


def test_an_oversized_body_is_refused_from_its_content_length(open_app: Any) -> None:
    with open_app(dispatch=False, max_upload_bytes=100_000) as api:
        response = api.post("/v1/reconstructions",
                            files={"file": ("big.xyz", b"1 2 3\n" * 100_000, "text/plain")})
        body = assert_problem(response, 413, "input_too_large", "declares", "100000 bytes",
                              "MANHATTAN_MESH_MAX_UPLOAD_BYTES")
        assert "1148576" not in body["detail"]  # the limit itself, not the limit plus slack
        assert api.jobs_on_disk() == set()


@pytest.mark.parametrize("body, content_type, status, code", [
    (b"{}", "application/json", 415, "unsupported_media_type"),
    (b"--x\r\nContent-Disposition: form-data; name=\"a\"\r\n\r\n1\r\n--x--\r\n",
     "multipart/form-data; boundary=x", 422, "invalid_input"),
    (b"--x\r\nContent-Disposition: form-data; name=\"file\"\r\n\r\n1\r\n--x--\r\n",
     "multipart/form-data; boundary=x", 422, "invalid_input"),
    (b"this is not multipart", "multipart/form-data; boundary=x", 400, "bad_request"),
    (b"--x\r\nContent-Disposition: form-data; name=\"file\"; filename=\"a.xyz\"\r\n\r\n"
     b"1 2 3\r\n--x\r\nContent-Disposition: form-data; name=\"file\"; filename=\"b.xyz\"\r\n"
     b"\r\n1 2 3\r\n--x--\r\n", "multipart/form-data; boundary=x", 422, "invalid_input"),
], ids=["json", "no file part", "file as a plain field", "garbled multipart", "two files"])
def test_a_body_that_is_not_one_upload_form(idle_api: Any, body: bytes, content_type: str,
                                            status: int, code: str) -> None:
    response = idle_api.post("/v1/reconstructions", content=body,
                             headers={"Content-Type": content_type})
    assert_problem(response, status, code)
    # Every status the app sends is in its OpenAPI document.
    documented = idle_api.get("/openapi.json").json()["paths"]["/v1/reconstructions"]["post"]
    assert str(status) in documented["responses"]


def test_links_never_come_from_the_host_header(api: Any, tiny_upload: Upload) -> None:
    response = api.submit(tiny_upload, headers={"Host": "evil.example"})
    assert response.status_code == 202, response.text
    assert "evil" not in response.text and "evil" not in response.headers["Location"]
    assert response.headers["Location"].startswith("/v1/reconstructions/")
    listed = api.get("/v1/reconstructions?limit=1", headers={"Host": "evil.example"})
    assert "evil" not in listed.text


def test_links_are_absolute_under_the_public_url(open_app: Any, tiny_upload: Upload) -> None:
    with open_app(dispatch=False, public_url="https://maps.example.com/mesh/") as api:
        response = api.submit(tiny_upload, headers={"Host": "evil.example"})
        job = response.json()
        url = f"https://maps.example.com/mesh/v1/reconstructions/{job['id']}"
        assert response.headers["Location"] == url
        assert job["links"]["self"] == url
        assert job["links"]["exports"]["glb"] == f"{url}/exports/glb"


def test_a_host_not_allowed_is_a_400(open_app: Any) -> None:
    with open_app(dispatch=False, allowed_hosts=["maps.example.com", "*.robots.example"]) as api:
        for host in ("maps.example.com", "maps.example.com:8443", "r2.robots.example"):
            assert api.get("/healthz", headers={"Host": host}).status_code == 200, host
        for host in ("evil.example", "robots.example.evil", "maps.example.com.evil"):
            response = api.get("/healthz", headers={"Host": host})
            assert_problem(response, 400, "invalid_host", host, "MANHATTAN_MESH_ALLOWED_HOSTS")


@pytest.mark.parametrize("method, path, allowed", [
    ("OPTIONS", "/v1/reconstructions", "GET, POST"),
    ("PUT", "/v1/reconstructions", "GET, POST"),
    ("PUT", "/v1/reconstructions/abc", "DELETE, GET"),
    ("OPTIONS", "/v1/reconstructions/abc", "DELETE, GET"),
    ("POST", "/v1/reconstructions/abc/exports/glb", "GET"),
    ("POST", "/healthz", "GET"),
])
def test_a_405_lists_every_method_of_its_path(api: Any, method: str, path: str,
                                              allowed: str) -> None:
    response = api.client.request(method, path)
    assert_problem(response, 405, "method_not_allowed", allowed)
    assert response.headers["Allow"] == allowed


def test_the_docs_pages_can_be_switched_off(open_app: Any) -> None:
    with open_app(dispatch=False, docs=False) as api:
        assert api.get("/docs").status_code == 404
        assert api.get("/redoc").status_code == 404
        assert api.get("/openapi.json").status_code == 200
    with open_app(dispatch=False) as api:
        assert api.get("/docs").status_code == 200


def _raw_request(port: int, head: bytes, body: bytes, timeout: float) -> bytes:
    """Send ``head`` and ``body`` on one connection and read until it closes."""
    with socket.create_connection(("127.0.0.1", port), timeout=timeout) as sock:
        sock.sendall(head + body)
        chunks = []
        while chunk := sock.recv(65536):
            chunks.append(chunk)
    return b"".join(chunks)


def test_a_body_that_stops_arriving_gets_a_408(tmp_path: Path) -> None:
    body = (b"--x\r\nContent-Disposition: form-data; name=\"file\"; filename=\"a.xyz\"\r\n\r\n"
            b"1 2 3\r\n")
    head = (f"POST /v1/reconstructions HTTP/1.1\r\nHost: 127.0.0.1\r\n"
            f"Content-Type: multipart/form-data; boundary=x\r\n"
            f"Content-Length: {len(body) + 500}\r\n\r\n").encode()
    with live_server(tmp_path / "data", workers=1,
                     env={"MANHATTAN_MESH_BODY_TIMEOUT": "1"}) as server:
        started = time.monotonic()
        answer = _raw_request(server.port, head, body, timeout=30)
        elapsed = time.monotonic() - started
        status_line, _, rest = answer.partition(b"\r\n")
        assert status_line.startswith(b"HTTP/1.1 408"), answer[:300]
        assert PROBLEM_MEDIA_TYPE.encode() in rest
        assert b"stopped arriving" in rest and b"MANHATTAN_MESH_BODY_TIMEOUT" in rest
        assert 0.9 < elapsed < 10, elapsed
        with server.client() as client:
            assert client.get("/healthz").status_code == 200


def test_a_slow_but_steady_body_is_not_cut_off(tmp_path: Path) -> None:
    """The timeout is between chunks: a slow client that keeps sending gets through."""
    points = np.random.default_rng(3).uniform((0, 0, 0), (4, 3, 2.5), size=(2000, 3))
    text = io.StringIO()
    np.savetxt(text, points, fmt="%.4f")
    body = (b"--x\r\nContent-Disposition: form-data; name=\"file\"; filename=\"a.xyz\"\r\n\r\n"
            + text.getvalue().encode() + b"\r\n--x--\r\n")
    head = (f"POST /v1/reconstructions HTTP/1.1\r\nHost: 127.0.0.1\r\nConnection: close\r\n"
            f"Content-Type: multipart/form-data; boundary=x\r\n"
            f"Content-Length: {len(body)}\r\n\r\n").encode()
    with live_server(tmp_path / "data", workers=1,
                     env={"MANHATTAN_MESH_BODY_TIMEOUT": "1"}) as server:
        with socket.create_connection(("127.0.0.1", server.port), timeout=30) as sock:
            sock.sendall(head)
            step = len(body) // 4 + 1
            for start in range(0, len(body), step):  # 4 chunks, 0.6 s apart: 1.8 s in all
                sock.sendall(body[start:start + step])
                time.sleep(0.6)
            answer = b""
            while chunk := sock.recv(65536):
                answer += chunk
        assert answer.startswith(b"HTTP/1.1 202"), answer[:300]


def test_the_openapi_upload_example_is_accepted(idle_api: Any) -> None:
    document = idle_api.get("/openapi.json").json()
    (example,) = document["components"]["schemas"]["ReconstructionUpload"]["examples"]
    fields = {k: str(v) for k, v in example.items() if k != "file"}
    response = idle_api.post("/v1/reconstructions", data=fields, files={
        "file": ("file", example["file"].encode(), "application/octet-stream")})
    assert response.status_code == 202, response.text
    assert response.json()["input"]["format"] == "xyz"
