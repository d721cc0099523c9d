"""A robot map server's feeder: reconstruct every frame or scan dropped in a folder.

Watch ``--incoming`` (by polling; no extra dependency) for depth frames and
scans, submit each to the manhattan-mesh service, wait for the job and place
its exports where a map server serves them::

    <maps>/<stem>/scene.glb, scene.usdz, scene.json, labels.npy
    <maps>/index.json          every map: name, job id, source, floor, walls, objects, files

Every file is written atomically (a temporary file, then ``os.replace``), so a
map server never serves half a file. A processed input moves to
``<incoming>/done/``; one the service refuses, or whose job fails, moves to
``<incoming>/failed/`` with the problem document beside it
(``<name>.problem.json``). When the service cannot be reached the input stays
where it is and is tried again on the next scan.

Each upload carries an ``Idempotency-Key`` made from the file's name, its
content and its options: a watcher restarted halfway, or the same file
dropped again, gets the same job back instead of a second reconstruction.

Depth frames need their camera: ``--intrinsics``/``--depth-scale``/``--camera``
apply to every depth frame, and a sidecar ``<file>.json`` (for example
``frame.png.json`` holding ``{"intrinsics": "585,585,320,240", "depth_scale": 1000}``)
gives one file its own options, which win. Run::

    python examples/map_server_watch.py --incoming incoming/ --maps maps/ \\
        --camera 7scenes            # --once: process what is there, then exit

With ``--once`` the exit status is 0 when every input went to done/ or failed/,
1 when some are left for later (the service could not be reached).
"""

from __future__ import annotations

import argparse
import hashlib
import json
import logging
import os
import re
import signal
import sys
import time
from collections import Counter
from datetime import UTC, datetime
from pathlib import Path
from typing import Any

import httpx

log = logging.getLogger("map_server_watch")

#: Inputs the watcher picks up, by suffix.
INPUT_SUFFIXES = (".png", ".pgm", ".tif", ".tiff", ".npy", ".ply", ".pcd", ".xyz")
#: Of those, the ones that are (or may be) depth frames: they get the depth options.
DEPTH_SUFFIXES = (".png", ".pgm", ".tif", ".tiff", ".npy")
DEFAULT_FORMATS = "glb,usdz,json,labels"
#: Seconds the upload asks the service to wait for the result (Prefer: wait=N).
UPLOAD_WAIT_S = 30
#: Seconds between two polls of a job that is still running.
POLL_S = 0.5
#: Give up on a job (for now; it is retried on the next scan) after this long.
JOB_TIMEOUT_S = 600.0


class ServiceUnavailable(Exception):
    """The service could not be reached or had a transient error: retry later."""


class Refused(Exception):
    """The service refused the input or its job failed; ``problem`` says why."""

    def __init__(self, problem: dict[str, Any]) -> None:
        super().__init__(problem.get("detail", "no detail"))
        self.problem = problem


# --- files --------------------------------------------------------------------------


def write_atomically(path: Path, data: bytes) -> None:
    """Write ``data`` to ``path`` so that a reader sees the old file or the new one."""
    tmp = path.with_name(f".{path.name}.{os.getpid()}.tmp")
    tmp.write_bytes(data)
    os.replace(tmp, path)


def move_into(folder: Path, *paths: Path) -> None:
    folder.mkdir(exist_ok=True)
    for path in paths:
        if path.exists():
            os.replace(path, folder / path.name)


def map_name(path: Path) -> str:
    """The map's folder name: the file's stem, in characters safe in a URL."""
    return re.sub(r"[^A-Za-z0-9._-]+", "_", path.stem)


def inputs_in(incoming: Path) -> list[Path]:
    """The inputs waiting in ``incoming`` (not in done/ or failed/, no sidecars)."""
    return sorted(p for p in incoming.iterdir()
                  if p.is_file() and not p.name.startswith(".")
                  and p.suffix.lower() in INPUT_SUFFIXES)


def options_for(path: Path, defaults: dict[str, str]) -> dict[str, str]:
    """Form fields for ``path``: the depth defaults, overridden by ``<file>.json``."""
    options = dict(defaults) if path.suffix.lower() in DEPTH_SUFFIXES else {}
    sidecar = path.with_name(path.name + ".json")
    if sidecar.exists():
        try:
            document = json.loads(sidecar.read_text())
        except json.JSONDecodeError as exc:
            raise Refused({"title": "Invalid sidecar", "status": 422,
                           "detail": f"{sidecar.name} is not valid JSON: {exc}"}) from None
        if not isinstance(document, dict):
            raise Refused({"title": "Invalid sidecar", "status": 422,
                           "detail": f"{sidecar.name} must hold a JSON object of options, "
                                     f"got {type(document).__name__}"})
        options.update({k: str(v) for k, v in document.items()})
    return options


def idempotency_key(path: Path, options: dict[str, str]) -> str:
    """The same file with the same options always gets the same key (and so job)."""
    digest = hashlib.sha256(path.name.encode())
    with path.open("rb") as f:
        digest.update(hashlib.file_digest(f, "sha256").digest())
    digest.update(json.dumps(options, sort_keys=True).encode())
    return f"map-watch-{digest.hexdigest()[:40]}"


def update_index(maps: Path, entry: dict[str, Any]) -> None:
    """Add or replace one map in ``<maps>/index.json``."""
    index_path = maps / "index.json"
    index = json.loads(index_path.read_text()) if index_path.exists() else {"maps": []}
    others = [m for m in index["maps"] if m["name"] != entry["name"]]
    index["maps"] = sorted([*others, entry], key=lambda m: m["name"])
    index["updated"] = entry["updated"]
    write_atomically(index_path, json.dumps(index, indent=2).encode())


# --- the service ----------------------------------------------------------------------


def problem_of(response: httpx.Response) -> dict[str, Any]:
    try:
        return response.json()
    except ValueError:
        return {"status": response.status_code, "detail": response.text[:500]}


def check(response: httpx.Response) -> httpx.Response:
    """The response, or Refused (a 4xx: the input's fault) or ServiceUnavailable."""
    if response.status_code >= 500 or response.status_code in (401, 408, 429):
        problem = problem_of(response)
        raise ServiceUnavailable(f"{response.status_code}: {problem.get('detail', '')}")
    if response.is_error:
        raise Refused(problem_of(response))
    return response


def reconstruct(client: httpx.Client, path: Path, options: dict[str, str]) -> dict[str, Any]:
    """Upload ``path`` and wait for its job; the succeeded job."""
    headers = {"Idempotency-Key": idempotency_key(path, options),
               "Prefer": f"wait={UPLOAD_WAIT_S}"}
    with path.open("rb") as f:
        job = check(client.post("/v1/reconstructions", data=options, headers=headers,
                                files={"file": (path.name, f)},
                                timeout=UPLOAD_WAIT_S + 30)).json()
    log.info("%s: submitted as job %s (%s, created %s)", path.name, job["id"],
             job["status"], job["created_at"])
    deadline = time.monotonic() + JOB_TIMEOUT_S
    while job["status"] in ("queued", "running"):
        if time.monotonic() > deadline:
            raise ServiceUnavailable(f"job {job['id']} still {job['status']}")
        time.sleep(POLL_S)
        job = check(client.get(f"/v1/reconstructions/{job['id']}")).json()
    if job["status"] == "failed":
        raise Refused(job["error"])
    return job


def download(client: httpx.Client, job_id: str, fmt: str) -> tuple[str, bytes]:
    """One export: the file name the service offers (Content-Disposition), and the bytes."""
    response = check(client.get(f"/v1/reconstructions/{job_id}/exports/{fmt}"))
    match = re.search(r'filename="?([^";]+)"?', response.headers.get("content-disposition", ""))
    return (Path(match.group(1)).name if match else f"scene.{fmt}"), response.content


def check_service(client: httpx.Client, formats: list[str]) -> str | None:
    """What stops the watcher from starting (a refused key, an unknown format), or None.

    A service that cannot be reached yet is no reason: the inputs wait for it.
    """
    try:
        response = client.get("/v1/formats")
    except httpx.HTTPError as exc:
        log.warning("cannot reach the service yet (%s); inputs wait for it", exc)
        return None
    if response.status_code == 401:
        return f"the service wants an API key: {problem_of(response).get('detail', '')}"
    if response.is_error:
        log.warning("cannot list the service's formats (%s)", response.status_code)
        return None
    known = {f["name"] for f in response.json()["exports"]}
    unknown = [f for f in formats if f not in known]
    if unknown:
        return f"unknown export formats {', '.join(unknown)}; known: {', '.join(sorted(known))}"
    return None


# --- the watcher --------------------------------------------------------------------------


def process(client: httpx.Client, path: Path, args: argparse.Namespace,
            defaults: dict[str, str]) -> str:
    """Reconstruct one input and publish its map; move the input to done/ or failed/.

    Returns where the input went: ``"done"`` or ``"failed"``.
    """
    sidecar = path.with_name(path.name + ".json")
    try:
        options = options_for(path, defaults)
        job = reconstruct(client, path, options)
        name = map_name(path)
        folder = args.maps / name
        folder.mkdir(parents=True, exist_ok=True)
        files = {}
        for fmt in args.formats:
            file_name, data = download(client, job["id"], fmt)
            write_atomically(folder / file_name, data)
            files[fmt] = f"{name}/{file_name}"
    except Refused as exc:
        status = exc.problem.get("status", "?")
        log.error("%s: refused (%s): %s -> failed/", path.name, status, exc)
        failed = args.incoming / "failed"
        move_into(failed, path, sidecar)
        write_atomically(failed / f"{path.name}.problem.json",
                         json.dumps(exc.problem, indent=2).encode())
        return "failed"
    scene = job["scene"]
    entry = {
        "name": name, "job_id": job["id"], "source": path.name,
        "floor_height": scene["floor"]["height"], "walls": len(scene["walls"]),
        "objects": len(scene["objects"]), "files": files,
        "updated": datetime.now(UTC).isoformat(timespec="seconds"),
    }
    update_index(args.maps, entry)
    move_into(args.incoming / "done", path, sidecar)
    log.info("%s: published %s/ (%s): %d walls, %d objects, floor %+.3f m -> done/",
             path.name, folder, ", ".join(Path(f).name for f in files.values()),
             entry["walls"], entry["objects"], entry["floor_height"])
    return "done"


def scan(client: httpx.Client, args: argparse.Namespace, defaults: dict[str, str],
         seen: dict[Path, tuple[int, float]]) -> Counter[str]:
    """Process the inputs that are complete; how many went to done/, failed/, or wait."""
    outcomes: Counter[str] = Counter()
    for path in inputs_in(args.incoming):
        stat = path.stat()
        signature = (stat.st_size, stat.st_mtime)
        # A file still being copied in changes between two scans; wait until it holds
        # still (--once takes what is there).
        if not args.once and seen.get(path) != signature:
            seen[path] = signature
            outcomes["pending"] += 1
            continue
        seen.pop(path, None)
        try:
            outcomes[process(client, path, args, defaults)] += 1
        except (httpx.HTTPError, ServiceUnavailable) as exc:
            log.warning("%s: not now (%s); left for the next scan", path.name, exc)
            outcomes["pending"] += 1
    return outcomes


def _interrupt(signum: int, frame: object) -> None:
    raise KeyboardInterrupt


def main() -> int:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--url", default="http://127.0.0.1:8000", help="the service")
    parser.add_argument("--api-key", default=os.environ.get("MANHATTAN_MESH_API_KEY"),
                        help="API key (default: $MANHATTAN_MESH_API_KEY)")
    parser.add_argument("--incoming", type=Path, required=True, help="folder to watch")
    parser.add_argument("--maps", type=Path, required=True, help="folder the map server serves")
    parser.add_argument("--intrinsics", help="fx,fy,cx,cy in pixels, for depth frames")
    parser.add_argument("--depth-scale", help="raw depth units per metre, for depth frames")
    parser.add_argument("--camera", help="camera preset for depth frames (GET /v1/cameras)")
    parser.add_argument("--formats", default=DEFAULT_FORMATS,
                        help=f"exports to publish, comma-separated (default {DEFAULT_FORMATS})")
    parser.add_argument("--interval", type=float, default=2.0, help="seconds between scans")
    parser.add_argument("--once", action="store_true", help="process what is there and exit")
    args = parser.parse_args()
    args.formats = [f.strip() for f in args.formats.split(",") if f.strip()]
    logging.basicConfig(level=logging.INFO, format="%(asctime)s %(levelname)-7s %(message)s")
    logging.getLogger("httpx").setLevel(logging.WARNING)  # not a line per request

    defaults = {k: v for k, v in {"intrinsics": args.intrinsics,
                                  "depth_scale": args.depth_scale,
                                  "camera": args.camera}.items() if v is not None}
    headers = {"Authorization": f"Bearer {args.api_key}"} if args.api_key else {}
    args.incoming.mkdir(parents=True, exist_ok=True)
    args.maps.mkdir(parents=True, exist_ok=True)
    log.info("watching %s for %s; maps in %s; service %s", args.incoming,
             " ".join(INPUT_SUFFIXES), args.maps, args.url)
    # Stop on SIGTERM (systemd, docker stop) as on Ctrl-C. An input interrupted halfway
    # stays in incoming/; its Idempotency-Key gets the same job on the next start.
    signal.signal(signal.SIGTERM, _interrupt)
    seen: dict[Path, tuple[int, float]] = {}
    with httpx.Client(base_url=args.url, headers=headers, timeout=60.0) as client:
        problem = check_service(client, args.formats)
        if problem:
            log.error("%s", problem)
            return 2
        try:
            while True:
                outcomes = scan(client, args, defaults, seen)
                if args.once:
                    log.info("done: %d published, %d failed, %d left for later",
                             outcomes["done"], outcomes["failed"], outcomes["pending"])
                    return 1 if outcomes["pending"] else 0
                time.sleep(args.interval)
        except KeyboardInterrupt:
            log.info("stopped")
            return 0


if __name__ == "__main__":
    sys.exit(main())
