"""Map sessions (issue 14): open a map, append posed depth frames, read, export, delete.

Through the API of an app of the session's mode (SQLite; with ``-m
distributed`` PostgreSQL, and Celery), on a synthetic camera turning on the
spot in a furnished room and, where the shared data is, the real 7-Scenes
kitchen sequence.
"""

from __future__ import annotations

import concurrent.futures
import fcntl
import itertools
import json
import os
import time
from collections.abc import Callable
from pathlib import Path
from typing import Any

import numpy as np
import pytest

from manhattan_mesh.core.contract import scene_from_dict
from manhattan_mesh.service.maps import LOCK_FILE, STATE_FILE
from tests.service.conftest import (
    KEY_B,
    REAL,
    SESSION_MAP,
    Api,
    PosedUpload,
    assert_problem,
    depth_png,
    ply_bytes,
)
from tests.service.hostile import _png_declaring, _png_zip_bomb

KITCHEN_SEQ = REAL / "7scenes_redkitchen_seq"
#: The 7-Scenes depth camera, px, and its millimetre depth.
KITCHEN_MAP = {"intrinsics": "585,585,320,240", "depth_scale": 1000}


@pytest.fixture(scope="module")
def kitchen_frames() -> list[PosedUpload]:
    """The real kitchen sequence's first frames (depth PNG and .pose.txt as they are)."""
    if not KITCHEN_SEQ.is_dir():
        pytest.skip(f"no real sequence at {KITCHEN_SEQ}")
    frames = []
    for depth in sorted(KITCHEN_SEQ.glob("frame-*.depth.png"))[:6]:
        pose = depth.with_name(depth.name.replace(".depth.png", ".pose.txt"))
        frames.append(PosedUpload(depth.name, depth.read_bytes(), pose.read_text()))
    return frames


def _map_dir(api: Api, map_id: str) -> Path:
    return api.settings.data_dir / "maps" / map_id


def _grown(api: Api, frames: list[PosedUpload], body: dict[str, Any] | None = None
           ) -> tuple[dict[str, Any], list[dict[str, Any]]]:
    """A map with ``frames`` appended: the map as opened, and each append's answer."""
    opened = api.open_map(body)
    answers = []
    for frame in frames:
        response = api.append(opened["id"], frame)
        assert response.status_code == 200, response.text
        answers.append(response.json())
    return opened, answers


# --- a session -----------------------------------------------------------------------


def test_a_map_opens_empty(api: Api) -> None:
    response = api.post("/v1/maps", json={**SESSION_MAP, "cell_size": 0.06,
                                          "params": {"seed": 3}})
    assert response.status_code == 201, response.text
    body = response.json()
    assert response.headers["Location"] == f"/v1/maps/{body['id']}"
    assert body["frames"] == 0 and body["revision"] == 0
    assert body["summary"] is None and body["scene"] is None
    assert body["read"]["intrinsics"] == SESSION_MAP["intrinsics"]
    assert body["read"]["depth_scale"] == 1000
    assert body["params"] == {"cell_size": 0.06, "seed": 3}
    assert body["links"] == {
        "self": f"/v1/maps/{body['id']}", "frames": f"/v1/maps/{body['id']}/frames",
        "exports": {f: f"/v1/maps/{body['id']}/exports/{f}" for f in api.state.jobs.formats()},
    }
    assert body["created_at"] == body["updated_at"] < body["expires_at"]
    folder = _map_dir(api, body["id"])
    assert (folder / STATE_FILE).is_file() and (folder / LOCK_FILE).is_file()
    # No structure yet: nothing to export.
    assert_problem(api.get(f"/v1/maps/{body['id']}/exports/glb"), 409, "map_empty",
                   "0 frame(s)")


def test_appends_grow_the_scene(api: Api, posed_frames: list[PosedUpload]) -> None:
    opened, answers = _grown(api, posed_frames[:3])
    assert [a["frames"] for a in answers] == [1, 2, 3]
    last = answers[-1]
    assert last["revision"] >= 1, last
    summary = last["summary"]
    assert summary["walls"] == len(summary["wall_ids"]) >= 1
    assert summary["objects"] == len(summary["object_ids"])
    assert last["scene"] is None  # the append answers with the summary; GET has the scene
    assert last["updated_at"] > opened["updated_at"]
    got = api.get(f"/v1/maps/{opened['id']}")
    assert got.status_code == 200
    body = got.json()
    assert (body["frames"], body["revision"], body["summary"]) == (
        3, last["revision"], summary)
    scene = scene_from_dict(body["scene"])  # the contract, as a job's scene
    assert [w.id for w in scene.walls] + [w.id for w in scene.oblique_walls] == \
        summary["wall_ids"]
    assert scene.input.kind == "points"  # the fused map, in the world frame of the poses
    assert body["scene"] == json.loads((_map_dir(api, opened["id"]) / "scene.json")
                                       .read_text())


def test_an_append_says_where_its_time_went(api: Api, posed_frames: list[PosedUpload]) -> None:
    opened = api.open_map()
    response = api.append(opened["id"], posed_frames[0])
    assert response.status_code == 200, response.text
    parts = dict(part.strip().split(";dur=") for part in
                 response.headers["Server-Timing"].split(","))
    assert set(parts) == {"decode", "wait", "fuse", "save", "total"}
    assert float(parts["total"]) >= float(parts["fuse"]) > 0
    for stage in parts:  # and in the metrics, by stage
        assert api.counted("manhattan_mesh_map_append_seconds_count", stage=stage) >= 1


def test_an_export_is_cached_and_its_etag_follows_its_bytes(
        api: Api, posed_frames: list[PosedUpload]) -> None:
    opened, _ = _grown(api, posed_frames[:2])
    url = f"/v1/maps/{opened['id']}/exports/glb"
    first = api.get(url)
    assert first.status_code == 200, first.text
    assert first.content[:4] == b"glTF"
    assert first.headers["content-type"] == "model/gltf-binary"
    assert first.headers["Content-Disposition"] == 'attachment; filename="scene.glb"'
    again = api.get(url)
    assert again.headers["ETag"] == first.headers["ETag"] and again.content == first.content
    assert api.get(url, headers={"If-None-Match": first.headers["ETag"]}).status_code == 304
    # A map's default frame is the world of its poses.
    assert api.get(url, params={"frame": "world"}).content == first.content
    assert api.get(url, params={"frame": "input"}).status_code == 200
    aligned = api.get(url, params={"frame": "aligned"})
    assert aligned.status_code == 200
    assert api.append(opened["id"], posed_frames[2]).status_code == 200
    grown = api.get(url)
    assert grown.status_code == 200
    # The tag is a hash of the bytes: it changes exactly when they do.
    assert (grown.headers["ETag"] == first.headers["ETag"]) == (grown.content == first.content)
    stale = api.get(url, headers={"If-None-Match": first.headers["ETag"]})
    assert stale.status_code == (304 if grown.content == first.content else 200)
    assert_problem(api.get(f"/v1/maps/{opened['id']}/exports/nope"), 404, "unknown_exporter")
    # Only the newest snapshot stays on disk.
    views = [p.name for p in (_map_dir(api, opened["id"]) / "views").iterdir()]
    assert views == ["3"], views


def test_every_format_exports(api: Api, posed_frames: list[PosedUpload]) -> None:
    opened, _ = _grown(api, posed_frames[:2])
    names = [f["name"] for f in api.get("/v1/formats").json()["exports"]]
    for name in names:
        response = api.get(f"/v1/maps/{opened['id']}/exports/{name}")
        if name in ("labels_png", "frame_labels"):  # per pixel: a fused map has no pixels
            assert_problem(response, 422, "invalid_input", "labels")
            continue
        assert response.status_code == 200, (name, response.text)
        assert len(response.content) > 0, name


# --- element ids ------------------------------------------------------------------------


def _elements(scene: dict[str, Any]) -> dict[str, tuple[str, np.ndarray, np.ndarray]]:
    """id -> (kind, lower, upper): a wall's axis and offset (10 cm either side), an object's
    box, aligned frame, m."""
    found = {w["id"]: ("wall " + w["axis"], np.array([w["offset"] - 0.1]),
                       np.array([w["offset"] + 0.1])) for w in scene["walls"]}
    for o in scene["objects"]:
        centre, half = np.array(o["center"]), np.array(o["size"]) / 2
        found[o["id"]] = ("object", centre - half, centre + half)
    return found


def test_element_ids_stay_across_appends(api: Api, kitchen_frames: list[PosedUpload]) -> None:
    opened = api.open_map(KITCHEN_MAP)
    walls: list[set[str]] = []
    seen: dict[str, tuple[str, np.ndarray, np.ndarray]] = {}
    for frame in kitchen_frames:
        answer = api.append(opened["id"], frame)
        assert answer.status_code == 200, answer.text
        summary = answer.json()["summary"]
        scene = api.get(f"/v1/maps/{opened['id']}").json()["scene"]
        assert set(summary["wall_ids"] if summary else ()) == {
            w["id"] for w in (scene or {"walls": []})["walls"]}
        # The walls something was seen of: a wall that only closes the footprint
        # may go when a later frame sees the floor run on past it.
        walls.append({w["id"] for w in (scene or {"walls": []})["walls"]
                      if w["observed_fraction"] > 0})
        for element_id, (kind, lo, hi) in _elements(scene or {"walls": [], "objects": []}
                                                    ).items():
            if element_id in seen:  # an id seen before names the same element still:
                before_kind, before_lo, before_hi = seen[element_id]  # it grew, or moved a bit
                assert kind == before_kind, (element_id, kind, before_kind)
                assert (np.minimum(hi, before_hi) >= np.maximum(lo, before_lo)).all(), (
                    element_id, (lo, hi), (before_lo, before_hi))
            seen[element_id] = (kind, lo, hi)
    assert walls[-1]
    for before, after in itertools.pairwise(walls):
        # A wall seen after frame k is still there after frame k + 1 (it may grow).
        assert before <= after, (before, after)


# --- refusals -----------------------------------------------------------------------------


@pytest.mark.parametrize(("pose", "fragment"), [
    ("1 0 0 0 0 1 0 0 0 0 1 0 0 0 0", "got 15"),
    ("1 0 0 0 0 1 0 0 0 0 1 0 0 0 nan 1", "NaN"),
    ("2 0 0 0 0 2 0 0 0 0 2 0 0 0 0 1", "not a rotation"),
    ("1 0 0 0 0 1 0 0 0 0 1 0 0 0 1 0", "last row"),
    ("one two", "expected 16 numbers"),
    ("", "missing"),
])
def test_a_malformed_pose_is_422_naming_the_frame(
        api: Api, posed_frames: list[PosedUpload], pose: str, fragment: str) -> None:
    opened = api.open_map()
    response = api.post(f"/v1/maps/{opened['id']}/frames", files=posed_frames[0].files(),
                        data={"pose": pose})
    assert_problem(response, 422, "invalid_input", "pose of frame 1 (frame-000000.png)",
                   fragment)
    assert api.get(f"/v1/maps/{opened['id']}").json()["frames"] == 0


def test_a_pose_may_be_json_or_a_pose_file(api: Api, posed_frames: list[PosedUpload]) -> None:
    opened = api.open_map()
    values = [float(v) for v in posed_frames[0].pose.split()]
    rows = json.dumps(np.reshape(values, (4, 4)).tolist())
    response = api.post(f"/v1/maps/{opened['id']}/frames", files=posed_frames[0].files(),
                        data={"pose": rows, "name": "first"})
    assert response.status_code == 200, response.text
    text = "\n".join("\t".join(f"{v:.7e}" for v in values[r * 4:r * 4 + 4]) for r in range(4))
    response = api.post(f"/v1/maps/{opened['id']}/frames", files=posed_frames[1].files(),
                        data={"pose": text + "\n"})
    assert response.status_code == 200, response.text
    bad = api.post(f"/v1/maps/{opened['id']}/frames", files=posed_frames[1].files(),
                   data={"pose": "[1, 2]", "name": "third"})
    assert_problem(bad, 422, "invalid_input", "pose of frame 3 (third)")


def test_a_frame_that_is_no_depth_map_is_refused(api: Api,
                                                 posed_frames: list[PosedUpload]) -> None:
    opened = api.open_map()
    url = f"/v1/maps/{opened['id']}/frames"
    pose = {"pose": posed_frames[0].pose}
    cloud = ply_bytes(np.random.default_rng(0).uniform(-1, 1, (300, 3)))
    assert_problem(api.post(url, files={"file": ("cloud.ply", cloud)}, data=pose), 422,
                   "invalid_input", "depth maps", "point cloud")
    assert_problem(api.post(url, files={"file": ("junk.bin", b"\x00junk" * 50)}, data=pose),
                   415, "unsupported_format")
    only_pose = {"pose": (None, posed_frames[0].pose)}  # multipart, with no file part
    assert_problem(api.post(url, files=only_pose), 422, "invalid_input", "'file'")
    assert_problem(api.post(url, data=pose), 415, "unsupported_media_type")
    assert_problem(api.post(url, json={"pose": "1"}), 415, "unsupported_media_type")
    assert api.get(f"/v1/maps/{opened['id']}").json()["frames"] == 0


def test_a_frame_is_checked_before_it_is_decoded(open_app: Callable[..., Any],
                                                posed_frames: list[PosedUpload]) -> None:
    """Frames are decoded in the API process: the readers' header checks come first."""
    with open_app(max_pixels=1_000_000) as api:
        opened = api.open_map()
        url = f"/v1/maps/{opened['id']}/frames"
        pose = {"pose": posed_frames[0].pose}
        declared = _png_declaring(100_000, 100_000)  # 10^10 pixels in a few bytes
        assert_problem(api.post(url, files={"file": ("huge.png", declared)}, data=pose),
                       413, "input_too_large")
        bomb = _png_zip_bomb()  # 16 M zero pixels in ~30 kB: over the limit, never decoded
        assert_problem(api.post(url, files={"file": ("bomb.png", bomb)}, data=pose),
                       413, "input_too_large")
        small = depth_png(np.full((16, 16), 2.0))  # readable, but not this camera's image
        assert_problem(api.post(url, files={"file": ("small.png", small)}, data=pose),
                       422, "invalid_input", "principal point")
        assert api.append(opened["id"], posed_frames[0]).status_code == 200


@pytest.mark.parametrize(("body", "status", "code", "fragment"), [
    ({}, 422, "invalid_input", "needs its camera"),
    ({"depth_scale": 1000}, 422, "invalid_input", "intrinsics"),
    ({"intrinsics": "1,2,3"}, 422, "invalid_request", "intrinsics"),
    ({"camera": "nope"}, 422, "invalid_request", "camera"),
    ({"camera": "7scenes", "gravity": "0,0,1"}, 422, "invalid_request", "gravity"),
    ({"camera": "7scenes", "params": {"gravity": [0, 0, 1]}}, 422, "invalid_request",
     "gravity"),
    ({"camera": "7scenes", "cell_size": "0.05"}, 422, "invalid_request", "cell_size"),
    ({"camera": "7scenes", "cell_size": -1}, 422, "invalid_input", "cell_size"),
    ({"camera": "7scenes", "bogus": 1}, 422, "invalid_request", "bogus"),
])
def test_a_map_needs_a_camera_and_valid_parameters(
        api: Api, body: dict[str, Any], status: int, code: str, fragment: str) -> None:
    assert_problem(api.post("/v1/maps", json=body), status, code, fragment)


def test_an_unknown_map_is_404(api: Api, keyed_api: Api,
                               posed_frames: list[PosedUpload]) -> None:
    for url in ("/v1/maps/nope", "/v1/maps/nope/exports/glb"):
        assert_problem(api.get(url), 404, "map_not_found", "'nope'")
    assert_problem(api.append("nope", posed_frames[0]), 404, "map_not_found")
    assert_problem(api.delete("/v1/maps/nope"), 404, "map_not_found")
    # Another key's map is not there for this one.
    mine = keyed_api.open_map()
    other = keyed_api.as_key(KEY_B)
    assert_problem(other.get(f"/v1/maps/{mine['id']}"), 404, "map_not_found")
    assert_problem(other.append(mine["id"], posed_frames[0]), 404, "map_not_found")
    assert_problem(other.delete(f"/v1/maps/{mine['id']}"), 404, "map_not_found")
    assert mine["id"] not in {m["id"] for m in other.get("/v1/maps").json()["items"]}
    assert keyed_api.get(f"/v1/maps/{mine['id']}").status_code == 200
    assert_problem(keyed_api.as_key(None).get("/v1/maps"), 401, "unauthorized")


def test_delete_removes_the_map_and_its_files(api: Api, posed_frames: list[PosedUpload]) -> None:
    opened, _ = _grown(api, posed_frames[:1])
    assert _map_dir(api, opened["id"]).is_dir()
    assert api.delete(f"/v1/maps/{opened['id']}").status_code == 204
    assert not _map_dir(api, opened["id"]).exists()
    assert_problem(api.get(f"/v1/maps/{opened['id']}"), 404, "map_not_found")


def test_maps_are_listed_in_pages(open_app: Callable[..., Any]) -> None:
    with open_app() as api:
        ids = [api.open_map()["id"] for _ in range(3)]
        first = api.get("/v1/maps", params={"limit": 2}).json()
        assert [m["id"] for m in first["items"]] == ids[:2] and first["total"] == 3
        assert all(m["scene"] is None for m in first["items"])
        second = api.get(first["next"]).json()
        assert [m["id"] for m in second["items"]] == ids[2:] and second["next"] is None


# --- limits -------------------------------------------------------------------------------


def test_an_append_past_the_frame_limit_is_409(open_app: Callable[..., Any],
                                               posed_frames: list[PosedUpload]) -> None:
    with open_app(map_max_frames=2) as api:
        opened, _ = _grown(api, posed_frames[:2])
        body = assert_problem(api.append(opened["id"], posed_frames[2]), 409,
                              "map_frame_limit", "holds 2 frames",
                              "MANHATTAN_MESH_MAP_MAX_FRAMES=2")
        assert body["limit"] == 2
        assert api.get(f"/v1/maps/{opened['id']}").json()["frames"] == 2


def test_a_caller_holds_at_most_max_maps(open_app: Callable[..., Any]) -> None:
    with open_app(max_maps=2) as api:
        first = api.open_map()
        api.open_map()
        assert_problem(api.post("/v1/maps", json=SESSION_MAP), 409, "map_limit",
                       "MANHATTAN_MESH_MAX_MAPS=2")
        assert api.delete(f"/v1/maps/{first['id']}").status_code == 204
        api.open_map()
        assert len(list((api.settings.data_dir / "maps").iterdir())) == 2


def test_an_idle_map_is_removed(open_app: Callable[..., Any],
                                posed_frames: list[PosedUpload]) -> None:
    with open_app(map_idle_lifetime=1.0) as api:
        idle = api.open_map()
        used = api.open_map()
        deadline = time.monotonic() + 2.5
        while time.monotonic() < deadline:  # reading a map keeps it
            assert api.get(f"/v1/maps/{used['id']}").status_code == 200
            time.sleep(0.2)
        assert_problem(api.get(f"/v1/maps/{idle['id']}"), 404, "map_not_found")
        assert_problem(api.append(idle["id"], posed_frames[0]), 404, "map_not_found")
        assert not _map_dir(api, idle["id"]).exists()
        assert api.get(f"/v1/maps/{used['id']}").status_code == 200


# --- one at a time, and a restart ---------------------------------------------------------


def test_concurrent_appends_to_one_map_are_taken_one_at_a_time(
        api: Api, posed_frames: list[PosedUpload]) -> None:
    opened = api.open_map()
    frames = posed_frames[:4]
    with concurrent.futures.ThreadPoolExecutor(len(frames)) as pool:
        answers = list(pool.map(lambda f: api.append(opened["id"], f), frames))
    assert all(a.status_code == 200 for a in answers), [a.text for a in answers]
    assert sorted(a.json()["frames"] for a in answers) == [1, 2, 3, 4]
    assert api.get(f"/v1/maps/{opened['id']}").json()["frames"] == 4


def test_an_append_waits_for_the_lock_another_process_holds(
        open_app: Callable[..., Any], posed_frames: list[PosedUpload]) -> None:
    """The lock is an flock of the map's lock file, which another process (another API
    process on the shared data folder) holds just as this test's open file does."""
    with open_app(map_lock_timeout=0.5) as api:
        opened = api.open_map()
        fd = os.open(_map_dir(api, opened["id"]) / LOCK_FILE, os.O_RDWR)
        try:
            fcntl.flock(fd, fcntl.LOCK_EX)
            assert_problem(api.append(opened["id"], posed_frames[0]), 503, "map_busy",
                           "MANHATTAN_MESH_MAP_LOCK_TIMEOUT")
        finally:
            os.close(fd)
        assert api.append(opened["id"], posed_frames[0]).status_code == 200


def test_a_map_survives_a_restart(open_app: Callable[..., Any], tmp_path: Path,
                                  posed_frames: list[PosedUpload]) -> None:
    folder = tmp_path / "data"
    with open_app(data_dir=folder) as api:
        opened, answers = _grown(api, posed_frames[:2])
        scene = api.get(f"/v1/maps/{opened['id']}").json()["scene"]
    with open_app(data_dir=folder) as api:
        again = api.get(f"/v1/maps/{opened['id']}").json()
        assert again["frames"] == 2 and again["revision"] == answers[-1]["revision"]
        assert again["scene"] == scene
        response = api.append(opened["id"], posed_frames[2])
        assert response.status_code == 200, response.text
        assert response.json()["frames"] == 3
        assert api.get(f"/v1/maps/{opened['id']}/exports/glb").status_code == 200


def test_a_state_appended_elsewhere_is_read_again(open_app: Callable[..., Any],
                                                  posed_frames: list[PosedUpload]) -> None:
    """Two apps on one data folder (as two API processes): each appends after the other."""
    with open_app() as a:
        opened = a.open_map()
        with open_app(data_dir=a.settings.data_dir, **_same_database(a)) as b:
            for i, frame in enumerate(posed_frames[:4]):
                side = (a, b)[i % 2]
                response = side.append(opened["id"], frame)
                assert response.status_code == 200, response.text
                assert response.json()["frames"] == i + 1
            seen = [side.get(f"/v1/maps/{opened['id']}").json() for side in (a, b)]
            keys = ("frames", "revision", "summary", "scene")
            assert [{k: m[k] for k in keys} for m in seen[:1]] * 2 == \
                [{k: m[k] for k in keys} for m in seen]
            assert seen[0]["frames"] == 4


def _same_database(api: Api) -> dict[str, Any]:
    settings = api.settings
    return {k: v for k, v in (("database_url", settings.database_url),
                              ("broker_url", settings.broker_url)) if v is not None}


def test_a_restart_keeps_element_ids(open_app: Callable[..., Any], tmp_path: Path,
                                     kitchen_frames: list[PosedUpload]) -> None:
    """The same frames give the same ids whether or not the service restarts between them."""
    folder = tmp_path / "data"
    with open_app(data_dir=folder) as api:
        _, answers = _grown(api, kitchen_frames, KITCHEN_MAP)
        restarted, _ = _grown(api, kitchen_frames[:-1], KITCHEN_MAP)
    with open_app(data_dir=folder) as api:
        response = api.append(restarted["id"], kitchen_frames[-1])
        assert response.status_code == 200, response.text
    after, expected = response.json()["summary"], answers[-1]["summary"]
    assert (after["wall_ids"], after["object_ids"]) == (expected["wall_ids"],
                                                        expected["object_ids"])
