"""A real ``manhattan-mesh serve`` in a subprocess, for end-to-end tests.

:func:`live_server` starts the console script on 127.0.0.1 with ``--port 0``
(the kernel picks a free port; uvicorn logs the one it got), waits until
``/readyz`` answers 200, and yields a :class:`LiveServer`. Leaving the block
stops it the way an operator would: SIGTERM, then SIGKILL after a grace
period. The server's stderr (JSON lines, ``service.observability``) goes to
a file the test can read while the server runs (:meth:`LiveServer.logs`).

Only the settings given are set: every ``MANHATTAN_MESH_*`` variable of the
calling environment is dropped, so a developer's shell cannot change what a
test sees.

:func:`start_worker` starts a Celery worker (``manhattan-mesh worker``) the
same way, for the distributed mode.

The rest are what every end-to-end test does with a server: where the real
data is, upload a file, wait for its job.
"""

from __future__ import annotations

import contextlib
import json
import os
import re
import signal
import socket
import subprocess
import sys
import time
from collections.abc import Callable, Iterator, Mapping
from contextlib import contextmanager
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import httpx

#: The real data (``../shared/data/real/MANIFEST.md``), read in place, never copied.
REAL = Path(__file__).resolve().parents[2].parent / "shared" / "data" / "real"
#: A real Kinect v1 depth frame of a kitchen: 640x480 uint16 PNG, millimetres.
KITCHEN = REAL / "7scenes_redkitchen_frame-000008.depth.png"
#: Its reading options, as form fields: pinhole K (px) and raw units per metre.
KITCHEN_FIELDS = {"intrinsics": "585,585,320,240", "depth_scale": "1000"}
#: A real 360-degree robot scan of a room: PCD binary_compressed, 112,586 points.
ROOM_SCAN = REAL / "pcl_room_scan1.pcd"
#: Statuses a job ends in.
DONE = ("succeeded", "failed")

#: The console script of the project's environment (next to the interpreter).
SERVE = Path(sys.executable).with_name("manhattan-mesh")
#: Longest wait for a server to start: import, forkserver, database, s.
START_TIMEOUT_S = 60.0
#: How long SIGTERM may take before SIGKILL, s (uvicorn's graceful shutdown is 10 s).
STOP_TIMEOUT_S = 30.0
#: The line uvicorn logs once it listens; it names the port ``--port 0`` got.
_RUNNING = re.compile(r"Uvicorn running on http://(?P<host>[^:/\s]+):(?P<port>\d+)")

Predicate = Callable[[dict[str, Any]], bool]


@dataclass
class LiveServer:
    """A running (or stopped) server process and where to reach it."""

    process: subprocess.Popen[bytes]
    data_dir: Path
    log_path: Path
    argv: list[str]
    host: str = ""
    port: int = 0
    returncode: int | None = field(default=None)

    @property
    def base_url(self) -> str:
        return f"http://{self.host}:{self.port}"

    def client(self, **kwargs: Any) -> httpx.Client:
        """An httpx client on the server (timeouts generous: a CI box may be slow)."""
        kwargs.setdefault("timeout", httpx.Timeout(60.0, connect=10.0))
        return httpx.Client(base_url=self.base_url, **kwargs)

    def log_text(self) -> str:
        return self.log_path.read_text("utf-8", errors="replace")

    def logs(self) -> list[dict[str, Any]]:
        """The JSON log lines written so far (other lines are skipped)."""
        entries = []
        for line in self.log_text().splitlines():
            try:
                entry = json.loads(line)
            except ValueError:
                continue
            if isinstance(entry, dict):
                entries.append(entry)
        return entries

    def wait_for_log(self, predicate: Predicate, timeout: float = 10.0) -> dict[str, Any]:
        """The first log line ``predicate`` accepts, waiting up to ``timeout`` s for it."""
        deadline = time.monotonic() + timeout
        while True:
            for entry in self.logs():
                if predicate(entry):
                    return entry
            if time.monotonic() > deadline:
                raise AssertionError(f"no such log line within {timeout:g} s; the log:\n"
                                     + self.log_text()[-4000:])
            time.sleep(0.05)

    def descendants(self) -> list[int]:
        """Process ids of the server's children, their children, ... (Linux ``/proc``)."""
        parents: dict[int, list[int]] = {}
        for stat in Path("/proc").glob("[0-9]*/stat"):
            try:
                fields = stat.read_text().rsplit(")", 1)[1].split()
            except (OSError, IndexError):
                continue  # gone meanwhile
            parents.setdefault(int(fields[1]), []).append(int(stat.parent.name))
        found, todo = [], [self.process.pid]
        while todo:
            children = parents.get(todo.pop(), [])
            found += children
            todo += children
        return found

    def kill(self) -> int:
        """SIGKILL the server and every process under it, as a crash of the host would.

        No shutdown runs, so jobs stay ``running`` in the database. The worker
        processes are killed too: they are children of the forkserver and
        would otherwise finish their job after the server is gone.
        """
        if self.process.poll() is None:
            below = self.descendants()
            self.process.kill()
            self.process.wait(10)
            for pid in below:
                with contextlib.suppress(ProcessLookupError):
                    os.kill(pid, signal.SIGKILL)
        self.returncode = self.process.returncode
        return self.returncode

    def stop(self, timeout: float = STOP_TIMEOUT_S) -> int:
        """SIGTERM, then SIGKILL after ``timeout`` s; the exit status."""
        if self.process.poll() is None:
            self.process.send_signal(signal.SIGTERM)
            try:
                self.process.wait(timeout)
            except subprocess.TimeoutExpired:
                self.process.kill()
                self.process.wait(10)
        self.returncode = self.process.returncode
        return self.returncode


def _environment(env: Mapping[str, str] | None) -> dict[str, str]:
    base = {k: v for k, v in os.environ.items() if not k.startswith("MANHATTAN_MESH_")}
    base.update(env or {})
    return base


@dataclass
class Worker:
    process: subprocess.Popen[bytes]
    log_path: Path

    def log(self) -> str:
        return self.log_path.read_text("utf-8", errors="replace")

    def kill(self) -> None:
        """SIGKILL the worker's whole process group (its pool children with it)."""
        with contextlib.suppress(ProcessLookupError):
            os.killpg(self.process.pid, signal.SIGKILL)
        self.process.wait(10)

    def stop(self) -> None:
        if self.process.poll() is None:
            os.killpg(self.process.pid, signal.SIGTERM)
            try:
                self.process.wait(20)
            except subprocess.TimeoutExpired:
                self.kill()


def start_worker(env: Mapping[str, str], log_path: Path) -> Worker:
    """``manhattan-mesh worker --concurrency 1`` with the settings ``env`` (its output to
    ``log_path``), once Celery says it is ready."""
    with open(log_path, "wb") as log:
        process = subprocess.Popen([str(SERVE), "worker", "--concurrency", "1"],
                                   stdin=subprocess.DEVNULL, stdout=log,
                                   stderr=subprocess.STDOUT, env=_environment(env),
                                   cwd=log_path.parent, start_new_session=True)
    worker = Worker(process, log_path)
    deadline = time.monotonic() + 60
    while " ready" not in worker.log():
        if process.poll() is not None:
            raise RuntimeError(f"the worker exited:\n{worker.log()[-3000:]}")
        if time.monotonic() > deadline:
            worker.stop()
            raise TimeoutError(f"the worker did not start:\n{worker.log()[-3000:]}")
        time.sleep(0.1)
    return worker



def start_server(data_dir: Path, *, workers: int = 2, host: str | None = None,
                 env: Mapping[str, str] | None = None, log_path: Path | None = None,
                 timeout: float = START_TIMEOUT_S) -> LiveServer:
    """Start ``manhattan-mesh serve`` on data folder ``data_dir``; return once it is ready.

    ``env`` holds further settings (``MANHATTAN_MESH_API_KEYS``, ...). The log
    goes to ``log_path`` (default: next to ``data_dir``, one file per start).
    """
    data_dir = Path(data_dir)
    data_dir.parent.mkdir(parents=True, exist_ok=True)
    if log_path is None:
        n = len(list(data_dir.parent.glob(f"{data_dir.name}-server-*.log")))
        log_path = data_dir.parent / f"{data_dir.name}-server-{n}.log"
    argv = [str(SERVE), "serve", "--port", "0", "--data-dir", str(data_dir),
            "--workers", str(workers)]
    if host is not None:
        argv += ["--host", host]
    with open(log_path, "wb") as log:
        process = subprocess.Popen(
            argv, stdin=subprocess.DEVNULL, stdout=log, stderr=subprocess.STDOUT,
            env=_environment(env), cwd=data_dir.parent,
        )
    server = LiveServer(process, data_dir, log_path, argv)
    try:
        _wait_ready(server, timeout)
    except BaseException:
        server.stop()
        raise
    return server


def _wait_ready(server: LiveServer, timeout: float) -> None:
    deadline = time.monotonic() + timeout
    while not server.port:
        match = _RUNNING.search(server.log_text())
        if match:
            server.host, server.port = match["host"], int(match["port"])
            break
        _check_alive(server, deadline)
        time.sleep(0.05)
    with httpx.Client(base_url=server.base_url, timeout=5.0) as client:
        while True:
            try:
                if client.get("/readyz").status_code == 200:
                    return
            except httpx.TransportError:
                pass
            _check_alive(server, deadline)
            time.sleep(0.05)


def _check_alive(server: LiveServer, deadline: float) -> None:
    if server.process.poll() is not None:
        raise RuntimeError(f"the server exited with status {server.process.returncode}:\n"
                           + server.log_text()[-4000:])
    if time.monotonic() > deadline:
        raise TimeoutError("the server did not become ready in time:\n"
                           + server.log_text()[-4000:])


@contextmanager
def live_server(data_dir: Path, **kwargs: Any) -> Iterator[LiveServer]:
    """:func:`start_server` as a context manager: the server is stopped on leaving."""
    server = start_server(data_dir, **kwargs)
    try:
        yield server
    finally:
        server.stop()


def free_port() -> int:
    """A TCP port free on 127.0.0.1 now (for the servers the tests start themselves)."""
    with socket.socket() as sock:
        sock.bind(("127.0.0.1", 0))
        return int(sock.getsockname()[1])


# --- jobs --------------------------------------------------------------------------


def upload(client: httpx.Client, path: Path, fields: Mapping[str, str] | None = None,
           headers: Mapping[str, str] | None = None, name: str | None = None) -> httpx.Response:
    """POST ``path`` as the ``file`` part of a new reconstruction, with form ``fields``."""
    with open(path, "rb") as file:
        return client.post("/v1/reconstructions", files={"file": (name or path.name, file)},
                           data=dict(fields or {}), headers=dict(headers or {}))


def wait_for_job(client: httpx.Client, job_id: str, timeout: float = 120.0,
                 interval: float = 0.05) -> dict[str, Any]:
    """Poll the job until it has succeeded or failed; its last state."""
    deadline = time.monotonic() + timeout
    while True:
        response = client.get(f"/v1/reconstructions/{job_id}")
        assert response.status_code == 200, response.text
        job: dict[str, Any] = response.json()
        if job["status"] in DONE:
            return job
        if time.monotonic() > deadline:
            raise AssertionError(f"job {job_id} still {job['status']} after {timeout:g} s")
        time.sleep(interval)


# --- map sessions ----------------------------------------------------------------------

#: The real kitchen sequence: 49 frames, depth PNGs (mm) and 7-Scenes .pose.txt files.
KITCHEN_SEQ = REAL / "7scenes_redkitchen_seq"
#: The map-opening body of that sequence's camera.
KITCHEN_MAP = {"intrinsics": "585,585,320,240", "depth_scale": 1000}


def kitchen_sequence(n: int | None = None) -> list[tuple[Path, str]]:
    """The first ``n`` frames of the real sequence: (depth PNG, pose text)."""
    depths = sorted(KITCHEN_SEQ.glob("frame-*.depth.png"))[:n]
    return [(d, d.with_name(d.name.replace(".depth.png", ".pose.txt")).read_text())
            for d in depths]


def append_frame(client: httpx.Client, map_id: str, depth: Path, pose: str) -> httpx.Response:
    """POST one posed depth frame to a map."""
    with open(depth, "rb") as file:
        return client.post(f"/v1/maps/{map_id}/frames", files={"file": (depth.name, file)},
                           data={"pose": pose})
