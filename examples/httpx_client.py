"""Reconstruct one depth frame or scan through the manhattan-mesh service, with httpx.

Upload the file, poll the job until it has succeeded or failed, download the
exports and print a summary of the room::

    python examples/httpx_client.py frame.depth.png --intrinsics 585,585,320,240 \\
        --depth-scale 1000 --out out/

Exit status: 0 when the exports are downloaded, 1 when the service refuses the
upload or the job fails (the RFC 9457 problem document is printed).
"""

from __future__ import annotations

import argparse
import json
import os
import re
import sys
import time
from pathlib import Path

import httpx

#: Seconds between two polls of a running job.
POLL_INTERVAL_S = 0.5
#: Give up on a job that has not finished after this many seconds.
TIMEOUT_S = 600.0


def fail(what: str, problem: dict) -> None:
    """Print what went wrong and its RFC 9457 problem document; exit 1."""
    print(f"{what}:\n{json.dumps(problem, indent=2)}", file=sys.stderr)
    sys.exit(1)


def problem_of(response: httpx.Response) -> dict:
    """The problem document of an error response (or what came instead of one)."""
    try:
        return response.json()
    except ValueError:
        return {"status": response.status_code, "detail": response.text}


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("input", type=Path, help="a depth map or a point cloud")
    parser.add_argument("--url", default="http://127.0.0.1:8000", help="the service")
    parser.add_argument("--api-key", default=os.environ.get("MANHATTAN_MESH_API_KEY"),
                        help="API key (default: $MANHATTAN_MESH_API_KEY)")
    parser.add_argument("--intrinsics", help="fx,fy,cx,cy in pixels (depth maps)")
    parser.add_argument("--depth-scale", help="raw depth units per metre (depth maps)")
    parser.add_argument("--camera", help="a camera preset (GET /v1/cameras)")
    parser.add_argument("--format", action="append", dest="formats",
                        help="export to download, repeatable (default: glb and usdz)")
    parser.add_argument("--out", type=Path, default=Path("."), help="download folder")
    args = parser.parse_args()
    formats = args.formats or ["glb", "usdz"]

    headers = {"Authorization": f"Bearer {args.api_key}"} if args.api_key else {}
    options = {"intrinsics": args.intrinsics, "depth_scale": args.depth_scale,
               "camera": args.camera}
    form = {name: value for name, value in options.items() if value is not None}

    with httpx.Client(base_url=args.url, headers=headers, timeout=60.0) as client:
        # 1. Upload: one multipart part "file", the options as form fields.
        with args.input.open("rb") as f:
            response = client.post("/v1/reconstructions", data=form,
                                   files={"file": (args.input.name, f)})
        if response.is_error:
            fail(f"upload refused ({response.status_code})", problem_of(response))
        job, job_url = response.json(), response.headers["location"]
        print(f"uploaded {args.input.name}: job {job['id']} ({response.status_code})")

        # 2. Poll the job at its Location until it is done.
        deadline = time.monotonic() + TIMEOUT_S
        last = None
        while job["status"] not in ("succeeded", "failed"):
            if time.monotonic() > deadline:
                sys.exit(f"job {job['id']} did not finish within {TIMEOUT_S:.0f} s")
            time.sleep(POLL_INTERVAL_S)
            job = client.get(job_url).raise_for_status().json()
            state = (job["status"], job["stage"], job["progress"])
            if state != last:
                print(f"  {job['status']:<9} {job['progress']:4.0%}  {job['stage'] or ''}")
                last = state
        if job["status"] == "failed":
            fail(f"job {job['id']} failed", job["error"])

        # 3. Download each export under the name the service offers.
        args.out.mkdir(parents=True, exist_ok=True)
        saved = []
        for fmt in formats:
            response = client.get(f"{job_url}/exports/{fmt}")
            if response.is_error:
                fail(f"{fmt} export failed ({response.status_code})", problem_of(response))
            disposition = response.headers.get("content-disposition", "")
            match = re.search(r'filename="?([^";]+)"?', disposition)
            name = Path(match.group(1)).name if match else f"scene.{fmt}"
            path = args.out / name
            path.write_bytes(response.content)
            saved.append(path)

    # 4. Summary: the scene is the contract's scene.json (aligned frame, metres).
    scene = job["scene"]
    ceiling = "none found" if scene["ceiling"] is None else f"{scene['ceiling']['height']:+.3f} m"
    print(f"job {job['id']} succeeded in {job['timings_ms'].get('total_ms', 0):.0f} ms")
    print(f"  walls:   {len(scene['walls'])} "
          f"({sum(w['observed_fraction'] > 0 for w in scene['walls'])} observed)")
    print(f"  objects: {len(scene['objects'])}")
    print(f"  floor:   {scene['floor']['height']:+.3f} m")
    print(f"  ceiling: {ceiling}")
    for path in saved:
        print(f"  {path}  {path.stat().st_size:,} bytes")


if __name__ == "__main__":
    main()
