"""Apps, clients and small inputs for the service's TestClient tests.

Every app is ``create_app(Settings(...))`` on its own temporary data folder,
used through ``TestClient`` as a context manager so its lifespan opens the
store and starts the dispatcher. The inputs are small enough to reconstruct
in well under a second: a synthetic 320x240 depth frame (16-bit PNG,
millimetres), a synthetic 30k-point cloud (binary PLY), and the real kitchen
frame from ``../shared/data/real/``.

Nothing here has side effects at import time: worker processes come from a
forkserver and must not see any.
"""

from __future__ import annotations

import contextlib
import io
import itertools
import json
import os
import time
from collections.abc import Callable, Iterator
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import numpy as np
import pytest
from fastapi import FastAPI
from fastapi.testclient import TestClient
from PIL import Image
from plyfile import PlyData, PlyElement
from prometheus_client.parser import text_string_to_metric_families

from manhattan_mesh.core.synthetic import QUICK_INTRINSICS, make_room, render_depth, sample_cloud
from manhattan_mesh.service.app import create_app
from manhattan_mesh.service.problems import PROBLEM_MEDIA_TYPE, TYPE_PREFIX
from manhattan_mesh.service.settings import Settings
from tests.service._live import start_worker
from tests.service._postgres import PostgresServer, postgres_server
from tests.service._redis import RedisServer, redis_server

REAL = Path(__file__).resolve().parents[2].parent / "shared" / "data" / "real"
KITCHEN = REAL / "7scenes_redkitchen_frame-000008.depth.png"
#: 7-Scenes intrinsics, px (MANIFEST.md), and its millimetre depth.
KITCHEN_INTRINSICS = "585,585,320,240"

#: Two API keys (at least 16 characters each), and one the service does not know.
KEY_A = "key-a-0123456789abcdef"
KEY_B = "key-b-fedcba9876543210"
KEY_UNKNOWN = "key-x-not-configured-here"

#: Longest a test waits for a job, s (a reconstruction here takes about 1 s).
JOB_TIMEOUT = 30.0


# --- inputs ---------------------------------------------------------------------------


@dataclass(frozen=True)
class Upload:
    """One file to upload, and the form fields it needs to be read."""

    name: str
    content: bytes
    fields: dict[str, str] = field(default_factory=dict)

    def files(self, name: str | None = None, content: bytes | None = None
              ) -> dict[str, tuple[str, bytes, str]]:
        return {"file": (name or self.name, self.content if content is None else content,
                         "application/octet-stream")}


def depth_png(depth_m: np.ndarray) -> bytes:
    """A depth map, metres (NaN invalid), as a 16-bit millimetre PNG (0 invalid)."""
    depth_mm = np.round(np.nan_to_num(depth_m, nan=0.0) * 1000).astype(np.uint16)
    buffer = io.BytesIO()
    Image.fromarray(depth_mm).save(buffer, format="PNG")
    return buffer.getvalue()


def ply_bytes(points: np.ndarray) -> bytes:
    """Points (N, 3), metres, as a binary little-endian PLY of float32 x, y, z."""
    vertex = np.empty(len(points), dtype=[("x", "<f4"), ("y", "<f4"), ("z", "<f4")])
    vertex["x"], vertex["y"], vertex["z"] = points.T
    buffer = io.BytesIO()
    PlyData([PlyElement.describe(vertex, "vertex")], byte_order="<").write(buffer)
    return buffer.getvalue()


def xyz_bytes(points: np.ndarray) -> bytes:
    """Points (N, 3) as ``x y z`` text lines."""
    buffer = io.StringIO()
    np.savetxt(buffer, points, fmt="%.5f")
    return buffer.getvalue().encode()


@pytest.fixture(scope="session")
def depth_upload() -> Upload:
    """A synthetic 320x240 depth frame of a furnished room, with its intrinsics."""
    room = make_room("rectangular", rng=2)
    frame, _ = render_depth(room, rng=2, intrinsics=QUICK_INTRINSICS)
    k = QUICK_INTRINSICS
    return Upload("frame.png", depth_png(frame.depth_m),
                  {"intrinsics": f"{k.fx},{k.fy},{k.cx},{k.cy}"})


@pytest.fixture(scope="session")
def cloud_upload() -> Upload:
    """A synthetic 30,000-point room cloud (arbitrary pose), as binary PLY."""
    cloud, _ = sample_cloud(make_room("rectangular", rng=1), rng=3, n_points=30_000)
    return Upload("room.ply", ply_bytes(cloud.points_input))


@pytest.fixture(scope="session")
def small_cloud_upload() -> Upload:
    """A synthetic 12,000-point room cloud as ``.xyz`` text (reconstructs in ~0.2 s)."""
    cloud, _ = sample_cloud(make_room("rectangular", rng=4), rng=4, n_points=12_000)
    return Upload("room.xyz", xyz_bytes(cloud.points_input))


@pytest.fixture(scope="session")
def ball_upload() -> Upload:
    """400 random points in a ball: a valid cloud that holds no room (the job fails)."""
    rng = np.random.default_rng(7)
    directions = rng.normal(size=(400, 3))
    directions /= np.linalg.norm(directions, axis=1, keepdims=True)
    points = directions * rng.uniform(0.0, 1.0, size=(400, 1)) ** (1 / 3)
    return Upload("ball.xyz", xyz_bytes(points))


@pytest.fixture(scope="session")
def tiny_upload() -> Upload:
    """300 points in a 2 m cube: as few as an upload may hold (the pipeline's minimum is
    200), read and accepted at once; for tests where nothing runs."""
    rng = np.random.default_rng(11)
    return Upload("tiny.xyz", xyz_bytes(rng.uniform(-1, 1, size=(300, 3))))


@pytest.fixture(scope="session")
def kitchen_upload() -> Upload:
    """The real 7-Scenes kitchen depth frame (640x480 millimetres)."""
    if not KITCHEN.is_file():
        pytest.skip(f"no real data at {KITCHEN}")
    return Upload(KITCHEN.name, KITCHEN.read_bytes(),
                  {"intrinsics": KITCHEN_INTRINSICS, "depth_scale": "1000"})


@dataclass(frozen=True)
class PosedUpload:
    """One depth frame of a map session and its pose (16 numbers, row-major, as text)."""

    name: str
    content: bytes
    pose: str

    def files(self) -> dict[str, tuple[str, bytes, str]]:
        return {"file": (self.name, self.content, "application/octet-stream")}


def pose_text(world_from_camera: np.ndarray) -> str:
    """A 4x4 pose as the ``pose`` field: 16 numbers, row-major."""
    return " ".join(f"{v:.9g}" for v in np.asarray(world_from_camera).ravel())


#: Yaws of the synthetic map session's camera, degrees: a turn on the spot.
SESSION_YAWS = (0.0, 40.0, 80.0, 120.0, 160.0, 200.0)


@pytest.fixture(scope="session")
def posed_frames() -> list[PosedUpload]:
    """A camera turning on the spot in a furnished synthetic room, 320x240 frames
    (millimetre PNGs) with their camera-to-world poses (the generator's world, z up)."""
    from manhattan_mesh.core.synthetic import CameraPose

    room = make_room("rectangular", rng=2)
    centre = np.mean(np.array(room.footprint), axis=0)
    frames = []
    for i, yaw in enumerate(SESSION_YAWS):
        camera = CameraPose((float(centre[0]), float(centre[1]), 1.3), yaw, -20.0)
        frame, _ = render_depth(room, rng=i, camera=camera, intrinsics=QUICK_INTRINSICS)
        pose = np.eye(4)
        pose[:3, :3] = camera.world_from_cam()
        pose[:3, 3] = camera.position
        frames.append(PosedUpload(f"frame-{i:06d}.png", depth_png(frame.depth_m),
                                  pose_text(pose)))
    return frames


#: The map-opening body of the synthetic session (its camera, millimetre PNGs).
SESSION_MAP = {"intrinsics": f"{QUICK_INTRINSICS.fx},{QUICK_INTRINSICS.fy},"
                             f"{QUICK_INTRINSICS.cx},{QUICK_INTRINSICS.cy}",
               "depth_scale": 1000}


# --- checks ---------------------------------------------------------------------------


def assert_problem(response: Any, status: int, code: str | None = None,
                   *fragments: str) -> dict[str, Any]:
    """The response is an RFC 9457 problem of ``status`` (and type ``...:code``).

    ``fragments`` must all appear in its ``detail`` (case-insensitive), which
    is how a test checks that the detail says what was expected and what came.
    """
    assert response.status_code == status, (response.status_code, response.text)
    assert response.headers["content-type"].split(";")[0] == PROBLEM_MEDIA_TYPE
    body = response.json()
    assert body["type"].startswith(TYPE_PREFIX), body
    assert body["type"].startswith("urn:"), body
    if code is not None:
        assert body["type"] == TYPE_PREFIX + code, body
    assert isinstance(body["title"], str) and body["title"], body
    assert body["status"] == status, body
    assert isinstance(body["detail"], str) and body["detail"], body
    for fragment in fragments:
        assert fragment.lower() in body["detail"].lower(), (fragment, body["detail"])
    assert "X-Request-ID" in response.headers
    return body


def metric_value(text: str, name: str, **labels: str) -> float:
    """The value of sample ``name{labels}`` in Prometheus text; 0 when absent."""
    for family in text_string_to_metric_families(text):
        for sample in family.samples:
            if sample.name == name and all(sample.labels.get(k) == v for k, v in labels.items()):
                return float(sample.value)
    return 0.0


# --- apps and clients -------------------------------------------------------------------


class Api:
    """A TestClient on one app, with the few calls every test makes."""

    def __init__(self, client: TestClient, app: FastAPI, settings: Settings,
                 headers: dict[str, str] | None = None) -> None:
        self.client = client
        self.app = app
        self.settings = settings
        self.headers = headers or {}

    @property
    def state(self) -> Any:
        return self.app.state.service

    def as_key(self, key: str | None) -> Api:
        """The same app, called with another API key (None: no key)."""
        headers = {} if key is None else {"Authorization": f"Bearer {key}"}
        return Api(self.client, self.app, self.settings, headers)

    def _headers(self, extra: dict[str, str] | None) -> dict[str, str]:
        return {**self.headers, **(extra or {})}

    def get(self, url: str, headers: dict[str, str] | None = None, **kw: Any) -> Any:
        return self.client.get(url, headers=self._headers(headers), **kw)

    def delete(self, url: str, headers: dict[str, str] | None = None) -> Any:
        return self.client.delete(url, headers=self._headers(headers))

    def post(self, url: str, headers: dict[str, str] | None = None, **kw: Any) -> Any:
        return self.client.post(url, headers=self._headers(headers), **kw)

    def submit(self, upload: Upload, headers: dict[str, str] | None = None, *,
               name: str | None = None, content: bytes | None = None,
               **fields: str) -> Any:
        """POST the upload with its own fields plus ``fields``."""
        return self.post("/v1/reconstructions", headers=headers,
                         files=upload.files(name, content), data={**upload.fields, **fields})

    def open_map(self, body: dict[str, Any] | None = None,
                 headers: dict[str, str] | None = None) -> dict[str, Any]:
        """POST /v1/maps (default: the synthetic session's camera); the new map."""
        response = self.post("/v1/maps", headers=headers,
                             json=SESSION_MAP if body is None else body)
        assert response.status_code == 201, response.text
        opened: dict[str, Any] = response.json()
        return opened

    def append(self, map_id: str, frame: PosedUpload, headers: dict[str, str] | None = None,
               **fields: str) -> Any:
        """POST one posed frame to the map."""
        return self.post(f"/v1/maps/{map_id}/frames", headers=headers, files=frame.files(),
                         data={"pose": frame.pose, **fields})

    def job(self, job_id: str) -> dict[str, Any]:
        response = self.get(f"/v1/reconstructions/{job_id}")
        assert response.status_code == 200, response.text
        return response.json()

    def wait(self, job_id: str, timeout: float = JOB_TIMEOUT) -> dict[str, Any]:
        """Poll until the job is done; its last state."""
        deadline = time.monotonic() + timeout
        while True:
            job = self.job(job_id)
            if job["status"] in ("succeeded", "failed"):
                return job
            assert time.monotonic() < deadline, f"job {job_id} still {job['status']}"
            time.sleep(0.05)

    def counted(self, name: str, minimum: float = 1, timeout: float = 5.0,
                **labels: str) -> float:
        """Metric ``name{labels}`` once it reaches ``minimum``: at once in the embedded
        mode; in the distributed mode the API process counts a job it accepted within
        half a second of a worker finishing it."""
        deadline = time.monotonic() + timeout
        while (value := metric_value(self.metrics(), name, **labels)) < minimum:
            assert time.monotonic() < deadline, (name, labels, value)
            time.sleep(0.1)
        return value

    def jobs_on_disk(self) -> set[str]:
        return {p.name for p in (self.settings.data_dir / "jobs").iterdir() if p.is_dir()}

    def metrics(self) -> str:
        response = self.client.get("/metrics")
        assert response.status_code == 200
        return response.text


@pytest.fixture(scope="session", autouse=True)
def _no_settings_from_the_environment() -> Iterator[None]:
    """A developer's ``MANHATTAN_MESH_*`` variables must not change what a test sees."""
    with pytest.MonkeyPatch.context() as patch:
        for name in [n for n in os.environ if n.upper().startswith("MANHATTAN_MESH_")]:
            patch.delenv(name)
        yield


#: The modes the API suite runs in: embedded on SQLite (the default run); embedded on
#: PostgreSQL, and distributed (Celery workers from Redis, PostgreSQL), both marked
#: ``distributed``: the second run of the test command.
STORES = ["sqlite", pytest.param("postgres", marks=pytest.mark.distributed),
          pytest.param("celery", marks=pytest.mark.distributed)]


@pytest.fixture(scope="session")
def postgres() -> Iterator[PostgresServer]:
    """A PostgreSQL server for the session (127.0.0.1, a free port)."""
    try:
        with postgres_server() as server:
            yield server
    except FileNotFoundError as exc:
        pytest.skip(str(exc))


@pytest.fixture(scope="session")
def redis() -> Iterator[RedisServer]:
    """A Redis server for the session (127.0.0.1, a free port, no persistence)."""
    try:
        with redis_server() as server:
            yield server
    except FileNotFoundError as exc:
        pytest.skip(str(exc))


def embedded_only(store_kind: str, why: str) -> None:
    """Skip a test of the embedded executor's own machinery in the distributed mode."""
    if store_kind == "celery":
        pytest.skip(f"embedded mode only: {why}")


def _setting_env(settings: Settings) -> dict[str, str]:
    """``settings`` as the ``MANHATTAN_MESH_*`` variables a worker reads them from."""
    env = {}
    for name, value in settings.model_dump(mode="json", exclude_defaults=True).items():
        text = (value if isinstance(value, str)
                else ",".join(value) if isinstance(value, list)  # comma-separated settings
                else json.dumps(value))
        env[f"MANHATTAN_MESH_{name.upper()}"] = text
    return env


@pytest.fixture(scope="session", params=STORES)
def store_kind(request: pytest.FixtureRequest) -> str:
    """Which job store the apps of a test use."""
    kind: str = request.param
    return kind


@pytest.fixture(scope="session")
def open_app(tmp_path_factory: pytest.TempPathFactory, store_kind: str,
             request: pytest.FixtureRequest) -> Callable[..., Any]:
    """``open_app(data_dir=None, **settings)``: a context manager giving an :class:`Api`.

    Defaults: one worker, a fresh data folder, and the session's mode: SQLite
    in the folder; or a PostgreSQL database of its own (the same one each time
    the same folder is opened again, as a restarted service would); or that
    and a Redis database of its own as the broker, with a Celery worker
    process (``manhattan-mesh worker``) on the same settings.
    ``dispatch=False`` stops the dispatcher once the app has started (in the
    distributed mode: starts no worker), so every accepted job stays queued.
    """
    counter = itertools.count()
    databases: dict[Path, str] = {}
    brokers: dict[Path, str] = {}

    @contextlib.contextmanager
    def open_(data_dir: Path | None = None, dispatch: bool = True,
              key: str | None = None, **overrides: Any) -> Iterator[Api]:
        folder = data_dir or tmp_path_factory.mktemp(f"service{next(counter)}")
        if store_kind in ("postgres", "celery") and "database_url" not in overrides:
            server: PostgresServer = request.getfixturevalue("postgres")
            if folder not in databases:
                databases[folder] = server.database()
            overrides["database_url"] = databases[folder]
        if store_kind == "celery" and "broker_url" not in overrides:
            broker: RedisServer = request.getfixturevalue("redis")
            brokers.setdefault(folder, broker.database(len(brokers) + 1))
            overrides["broker_url"] = brokers[folder]
        settings = Settings(**{"data_dir": folder, "workers": 1, **overrides})
        app = create_app(settings)
        with contextlib.ExitStack() as stack:
            client = stack.enter_context(TestClient(app))
            if settings.broker_url is None:
                if not dispatch:
                    app.state.service.dispatcher.stop()
            elif dispatch:
                worker = start_worker(_setting_env(settings),
                                      folder / f"worker-{next(counter)}.log")
                stack.callback(worker.stop)
            api = Api(client, app, settings)
            yield api.as_key(key) if key is not None else api

    return open_


@pytest.fixture(scope="session")
def api(open_app: Callable[..., Any]) -> Iterator[Api]:
    """The app most tests share: no API keys (every caller anonymous), one worker."""
    with open_app() as api:
        yield api


@pytest.fixture(scope="session")
def keyed_api(open_app: Callable[..., Any]) -> Iterator[Api]:
    """An app with two API keys; this client sends key A."""
    with open_app(api_keys=[KEY_A, KEY_B], key=KEY_A) as api:
        yield api


@pytest.fixture
def idle_api(open_app: Callable[..., Any]) -> Iterator[Api]:
    """A fresh app whose dispatcher is stopped: accepted jobs stay queued."""
    with open_app(dispatch=False) as api:
        yield api


# --- jobs on the shared app (each reconstructed once per session) -----------------------


@pytest.fixture(scope="session")
def depth_job(api: Api, depth_upload: Upload) -> tuple[Any, dict[str, Any]]:
    """The synthetic frame with CLI-named form fields and ``Prefer: wait=30``.

    Returns the POST's response and the job it answered with.
    """
    response = api.submit(depth_upload, headers={"Prefer": "wait=30"}, depth_scale="1000",
                          depth_encoding="uint16", gravity="0,-1,0", cell_size="0.07",
                          seed="3")
    assert response.status_code == 201, response.text
    return response, response.json()


@pytest.fixture(scope="session")
def params_job(api: Api, depth_upload: Upload) -> tuple[Any, dict[str, Any]]:
    """The same frame with its options as one JSON ``params`` part, not waited for.

    Returns the 202 response and the finished job.
    """
    params = {"intrinsics": depth_upload.fields["intrinsics"], "depth_scale": 1000,
              "gravity": [0, -1, 0], "cell_size": 0.08, "seed": 5, "camera": "kinect_v1"}
    response = api.post("/v1/reconstructions", files=depth_upload.files(),
                        data={"params": json.dumps(params)})
    assert response.status_code == 202, response.text
    return response, api.wait(response.json()["id"])


@pytest.fixture(scope="session")
def cloud_job(api: Api, cloud_upload: Upload) -> dict[str, Any]:
    response = api.submit(cloud_upload)
    assert response.status_code == 202, response.text
    return api.wait(response.json()["id"])


@pytest.fixture(scope="session")
def kitchen_job(api: Api, kitchen_upload: Upload) -> dict[str, Any]:
    response = api.submit(kitchen_upload)
    assert response.status_code == 202, response.text
    return api.wait(response.json()["id"])


@pytest.fixture(scope="session")
def failed_job(api: Api, ball_upload: Upload) -> dict[str, Any]:
    """The ball, uploaded as ``ball.dat`` with ``input_format=xyz``: read, then no room."""
    response = api.submit(ball_upload, name="ball.dat", input_format="xyz")
    assert response.status_code == 202, response.text
    return api.wait(response.json()["id"])
