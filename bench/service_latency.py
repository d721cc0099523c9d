"""Service latency: a real depth frame and a real point cloud through a live server.

Starts ``manhattan-mesh serve`` on 127.0.0.1 (a fresh data dir), then for
each input uploads it ``--repeat`` times with ``Prefer: wait=120`` and times:
the upload until the finished job is back (end to end), the job's own
timings (read, reconstruct, save), and the first (generated) and second
(cached) download of GLB and USDZ. Prints medians, milliseconds.

Usage::

    python bench/service_latency.py --repeat 5
"""

from __future__ import annotations

import argparse
import os
import shutil
import signal
import socket
import statistics
import subprocess
import sys
import tempfile
import time
from pathlib import Path
from typing import Any

import httpx

REPO = Path(__file__).resolve().parents[1]
REAL = REPO.parent / "shared" / "data" / "real"
INPUTS: dict[str, tuple[str, dict[str, str]]] = {
    "depth frame (kitchen, 640x480)": (
        "7scenes_redkitchen_frame-000008.depth.png",
        {"intrinsics": "585,585,320,240", "depth_scale": "1000"},
    ),
    "point cloud (room scan, 112,586 points)": ("pcl_room_scan1.pcd", {}),
}


def _free_port() -> int:
    with socket.socket() as sock:
        sock.bind(("127.0.0.1", 0))
        return int(sock.getsockname()[1])


def _median(values: list[float]) -> str:
    return f"{statistics.median(values):8.1f}" if values else "       -"


def run(repeat: int) -> list[str]:
    data_dir = Path(tempfile.mkdtemp(prefix="mm-latency-"))
    port = _free_port()
    server = subprocess.Popen(
        [str(Path(sys.executable).parent / "manhattan-mesh"), "serve", "--port", str(port),
         "--data-dir", str(data_dir), "--workers", "1"],
        stdout=subprocess.DEVNULL, stderr=subprocess.DEVNULL, env=dict(os.environ),
    )
    base = f"http://127.0.0.1:{port}"
    lines = []
    try:
        with httpx.Client(base_url=base, timeout=180) as client:
            for _ in range(200):
                try:
                    if client.get("/readyz").status_code == 200:
                        break
                except httpx.TransportError:
                    pass
                time.sleep(0.1)
            header = (f"{'input':<40} {'end-to-end':>10} {'read':>8} {'recon':>8} {'save':>8} "
                      f"{'glb new':>8} {'glb hit':>8} {'usdz new':>8} {'usdz hit':>8}")
            lines += [f"Service latency, medians of {repeat} runs, ms ({base})", header]
            for label, (name, fields) in INPUTS.items():
                cols: dict[str, list[float]] = {}
                payload = (REAL / name).read_bytes()
                for _ in range(repeat):
                    started = time.perf_counter()
                    response = client.post(
                        "/v1/reconstructions", files={"file": (name, payload)}, data=fields,
                        headers={"Prefer": "wait=120"},
                    )
                    job: dict[str, Any] = response.json()
                    cols.setdefault("end", []).append(1000 * (time.perf_counter() - started))
                    if job["status"] != "succeeded":
                        raise SystemExit(f"{name}: job {job['status']}: {job.get('error')}")
                    for key in ("read_ms", "reconstruct_ms", "save_ms"):
                        cols.setdefault(key, []).append(job["timings_ms"][key])
                    for fmt in ("glb", "usdz"):
                        for kind in ("new", "hit"):
                            t0 = time.perf_counter()
                            got = client.get(f"/v1/reconstructions/{job['id']}/exports/{fmt}")
                            got.raise_for_status()
                            cols.setdefault(f"{fmt} {kind}", []).append(
                                1000 * (time.perf_counter() - t0))
                order = ["end", "read_ms", "reconstruct_ms", "save_ms", "glb new", "glb hit",
                         "usdz new", "usdz hit"]
                lines.append(f"{label:<40} " + " ".join(
                    _median(cols[k]).rjust(10 if k == "end" else 8) for k in order))
    finally:
        server.send_signal(signal.SIGTERM)
        try:
            server.wait(timeout=20)
        except subprocess.TimeoutExpired:
            server.kill()
        shutil.rmtree(data_dir, ignore_errors=True)
    return lines


def main(argv: list[str] | None = None) -> int:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--repeat", type=int, default=5)
    args = parser.parse_args(argv)
    print("\n".join(run(args.repeat)))
    return 0


if __name__ == "__main__":
    sys.exit(main())
