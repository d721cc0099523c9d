"""Every script in ``examples/`` run against a live ``manhattan-mesh serve``.

One server for the module (a subprocess on 127.0.0.1, a free port and a
temporary data folder); each example runs as its own subprocess, the way a
reader would run it, on the real kitchen frame and the PCL room scan.
"""

from __future__ import annotations

import json
import os
import shutil
import subprocess
import sys
import zipfile
from collections.abc import Iterator
from pathlib import Path

import httpx
import pytest

from tests.service._live import live_server

ROOT = Path(__file__).resolve().parents[2]
EXAMPLES = ROOT / "examples"
REAL = ROOT.parent / "shared" / "data" / "real"
KITCHEN = REAL / "7scenes_redkitchen_frame-000008.depth.png"
KITCHEN_INTRINSICS = "585,585,320,240"  # 7-Scenes depth camera (MANIFEST.md), px
KITCHEN_DEPTH_SCALE = "1000"  # millimetre PNG
SCAN = REAL / "pcl_room_scan1.pcd"
#: Not a PLY file (nor any other format): the service must refuse it.
JUNK = b"\x00\xff\xfe not a point cloud \x07" * 64
#: Seconds a script may take to run.
SCRIPT_TIMEOUT_S = 120.0

pytestmark = pytest.mark.skipif(not (KITCHEN.exists() and SCAN.exists()),
                                reason=f"shared real data not available in {REAL}")


def _clean_env() -> dict[str, str]:
    """The environment without the service's settings or a client's API key."""
    return {k: v for k, v in os.environ.items()
            if not k.startswith("MANHATTAN_MESH_") and k != "API_KEY"}


@pytest.fixture(scope="module")
def server(tmp_path_factory: pytest.TempPathFactory) -> Iterator[str]:
    """The base URL of a ``manhattan-mesh serve`` started for this module."""
    with live_server(tmp_path_factory.mktemp("server") / "data", workers=1) as live:
        yield live.base_url


def _run(command: list[str], env: dict[str, str] | None = None,
         ) -> subprocess.CompletedProcess[str]:
    return subprocess.run(command, capture_output=True, text=True, timeout=SCRIPT_TIMEOUT_S,
                          check=False, env=env if env is not None else _clean_env())


def _assert_glb(path: Path) -> None:
    assert path.read_bytes()[:4] == b"glTF", f"{path} is not binary glTF"


def _assert_usdz(path: Path) -> None:
    assert zipfile.is_zipfile(path), f"{path} is not a zip (USDZ)"
    with zipfile.ZipFile(path) as archive:
        assert archive.namelist()[0].endswith((".usda", ".usdc")), archive.namelist()


def _job_total(url: str) -> int:
    return int(httpx.get(f"{url}/v1/reconstructions", params={"limit": 1}).json()["total"])


# --- httpx_client.py ----------------------------------------------------------------


def test_httpx_client_downloads_glb_and_usdz(server: str, tmp_path: Path) -> None:
    out = tmp_path / "out"
    done = _run([sys.executable, str(EXAMPLES / "httpx_client.py"), "--url", server,
                 str(KITCHEN), "--intrinsics", KITCHEN_INTRINSICS,
                 "--depth-scale", KITCHEN_DEPTH_SCALE, "--out", str(out)])
    assert done.returncode == 0, done.stderr
    _assert_glb(out / "scene.glb")
    _assert_usdz(out / "scene.usdz")
    assert "succeeded" in done.stdout
    for line in ("walls:", "objects:", "floor:", "scene.glb", "scene.usdz"):
        assert line in done.stdout, done.stdout


def test_httpx_client_prints_the_problem_and_exits_1(server: str, tmp_path: Path) -> None:
    junk = tmp_path / "bad.ply"
    junk.write_bytes(JUNK)
    done = _run([sys.executable, str(EXAMPLES / "httpx_client.py"), "--url", server,
                 str(junk), "--out", str(tmp_path / "out")])
    assert done.returncode == 1
    problem = json.loads(done.stderr[done.stderr.index("{"):])
    assert problem["status"] in (415, 422)
    assert problem["type"].startswith("urn:manhattan-mesh:problem:")


# --- curl_session.sh ----------------------------------------------------------------


@pytest.mark.skipif(shutil.which("curl") is None, reason="curl is not installed")
def test_curl_session(server: str, tmp_path: Path) -> None:
    out = tmp_path / "curl"
    env = {**_clean_env(), "BASE_URL": server, "INPUT": str(KITCHEN), "OUT": str(out),
           "INTRINSICS": KITCHEN_INTRINSICS, "DEPTH_SCALE": KITCHEN_DEPTH_SCALE}
    done = _run(["bash", str(EXAMPLES / "curl_session.sh")], env=env)
    assert done.returncode == 0, done.stdout + done.stderr
    _assert_glb(out / "scene.glb")
    _assert_usdz(out / "scene.usdz")
    assert "$ curl -sS -D - -o" in done.stdout  # the commands are echoed
    assert "HTTP/1.1 201 Created" in done.stdout  # Prefer: wait=60 returned the result
    assert "304 Not Modified" in done.stdout
    assert "HTTP 204" in done.stdout  # deleted ...
    assert "job_not_found" in done.stdout  # ... and gone


# --- map_server_watch.py --------------------------------------------------------------


def _watch(server: str, incoming: Path, maps: Path) -> subprocess.CompletedProcess[str]:
    return _run([sys.executable, str(EXAMPLES / "map_server_watch.py"), "--url", server,
                 "--incoming", str(incoming), "--maps", str(maps), "--once"])


def test_map_server_watch(server: str, tmp_path: Path) -> None:
    incoming, maps = tmp_path / "incoming", tmp_path / "maps"
    incoming.mkdir()
    shutil.copy(KITCHEN, incoming)
    sidecar = incoming / f"{KITCHEN.name}.json"
    sidecar.write_text(json.dumps({"intrinsics": KITCHEN_INTRINSICS,
                                   "depth_scale": int(KITCHEN_DEPTH_SCALE)}))
    shutil.copy(SCAN, incoming)
    (incoming / "bad.ply").write_bytes(JUNK)

    done = _watch(server, incoming, maps)
    assert done.returncode == 0, done.stderr

    stems = {KITCHEN.name: Path(KITCHEN.name).stem, SCAN.name: SCAN.stem}
    for stem in stems.values():
        folder = maps / stem
        _assert_glb(folder / "scene.glb")
        _assert_usdz(folder / "scene.usdz")
        assert json.loads((folder / "scene.json").read_text())["schema_version"] == "1"
        assert (folder / "labels.npy").read_bytes()[:6] == b"\x93NUMPY"
    index = {m["name"]: m for m in json.loads((maps / "index.json").read_text())["maps"]}
    assert set(index) == set(stems.values())
    for source, stem in stems.items():
        entry = index[stem]
        assert entry["source"] == source
        assert entry["walls"] >= 1 and isinstance(entry["floor_height"], float)
        assert entry["files"]["glb"] == f"{stem}/scene.glb"

    assert sorted(p.name for p in incoming.iterdir() if p.is_file()) == []
    assert (incoming / "done" / KITCHEN.name).exists()
    assert (incoming / "done" / sidecar.name).exists()
    assert (incoming / "done" / SCAN.name).exists()
    assert (incoming / "failed" / "bad.ply").exists()
    problem = json.loads((incoming / "failed" / "bad.ply.problem.json").read_text())
    assert problem["status"] in (415, 422), problem

    # The same frame dropped again: its Idempotency-Key gets the same job back.
    shutil.copy(KITCHEN, incoming)
    shutil.copy(incoming / "done" / sidecar.name, incoming)
    before = _job_total(server)
    again = _watch(server, incoming, maps)
    assert again.returncode == 0, again.stderr
    assert _job_total(server) == before
    kitchen_job = index[stems[KITCHEN.name]]["job_id"]
    assert f"submitted as job {kitchen_job}" in again.stderr
    index_after = {m["name"]: m for m in json.loads((maps / "index.json").read_text())["maps"]}
    assert index_after[stems[KITCHEN.name]]["job_id"] == kitchen_job
    assert (incoming / "done" / KITCHEN.name).exists() and not (incoming / KITCHEN.name).exists()


# --- stream_map.py ------------------------------------------------------------------

KITCHEN_SEQ = REAL / "7scenes_redkitchen_seq"
#: Frames the example streams in its test (of 49): enough for walls and objects.
STREAMED_FRAMES = 8


def _stream(server: str, folder: Path, out: Path, *extra: str
            ) -> subprocess.CompletedProcess[str]:
    return _run([sys.executable, str(EXAMPLES / "stream_map.py"), "--url", server,
                 str(folder), "--intrinsics", KITCHEN_INTRINSICS,
                 "--depth-scale", KITCHEN_DEPTH_SCALE, "--out", str(out), *extra])


@pytest.mark.skipif(not KITCHEN_SEQ.is_dir(), reason=f"no real sequence at {KITCHEN_SEQ}")
def test_stream_map_streams_the_kitchen_sequence(server: str, tmp_path: Path) -> None:
    done = _stream(server, KITCHEN_SEQ, tmp_path / "out", "--limit", str(STREAMED_FRAMES))
    assert done.returncode == 0, done.stderr
    lines = done.stdout.splitlines()
    map_id = lines[0].removeprefix("opened map ")
    appends = [line for line in lines if line.startswith("frame-")]
    assert [int(line.split()[2]) for line in appends] == list(range(1, STREAMED_FRAMES + 1))
    assert all(" ms " in line and "walls" in line and "objects" in line for line in appends)
    assert "+wall_0" in done.stdout  # ids as they come
    assert f"{STREAMED_FRAMES} appends: median" in done.stdout
    _assert_glb(tmp_path / "out" / "scene.glb")
    state = httpx.get(f"{server}/v1/maps/{map_id}").json()
    assert state["frames"] == STREAMED_FRAMES
    walls = next(line for line in lines if line.startswith("walls:"))
    assert walls == f"walls:   {', '.join(state['summary']['wall_ids'])}"


@pytest.mark.skipif(not KITCHEN_SEQ.is_dir(), reason=f"no real sequence at {KITCHEN_SEQ}")
def test_stream_map_stops_at_a_bad_pose_naming_the_frame(server: str, tmp_path: Path) -> None:
    folder = tmp_path / "frames"
    folder.mkdir()
    for depth in sorted(KITCHEN_SEQ.glob("frame-*.depth.png"))[:2]:
        shutil.copy(depth, folder)
        shutil.copy(depth.with_name(depth.name.replace(".depth.png", ".pose.txt")), folder)
    second = sorted(folder.glob("*.pose.txt"))[1]
    second.write_text("2 0 0 0\n0 2 0 0\n0 0 2 0\n0 0 0 1\n")  # scaled: no rigid motion
    done = _stream(server, folder, tmp_path / "out")
    assert done.returncode == 1
    assert "frames   1" in done.stdout
    name = second.name.removesuffix(".pose.txt")
    assert f"{name} was refused" in done.stderr
    assert f"pose of frame 2 ({name}.depth.png)" in done.stderr, done.stderr
