"""Stream a robot's posed depth frames into a manhattan-mesh map session, with httpx.

Reads a folder in the 7-Scenes layout (``frame-NNNNNN.depth.png`` beside
``frame-NNNNNN.pose.txt``, a 4x4 camera-to-world matrix in metres), opens a
map, appends the frames in order as a robot would while it moves, prints each
append's latency and how the walls and objects grow, then downloads an
export of the map::

    python examples/stream_map.py ../shared/data/real/7scenes_redkitchen_seq \\
        --intrinsics 585,585,320,240 --depth-scale 1000 --out out/

Element ids stay put across appends: a wall keeps its id as it grows, and a
new one gets a new id, so the lines show which walls and objects are new
(``+``) and which went (``-``).

Exit status: 0 when every frame is fused and the export downloaded; 1 when
the service refuses the map or a frame (its RFC 9457 problem document is
printed; the map is kept, ``--map`` goes on with it).
"""

from __future__ import annotations

import argparse
import os
import re
import statistics
import sys
import time
from pathlib import Path

import httpx

#: A frame's depth file; its pose is the same name with ``.pose.txt``.
DEPTH_NAME = re.compile(r"^frame-(\d+)\.depth\.png$")


def fail(what: str, response: httpx.Response) -> None:
    """Print what went wrong and the service's problem document; exit 1."""
    try:
        problem = response.json()
        detail = f"{problem.get('title')} ({response.status_code}): {problem.get('detail')}"
    except ValueError:
        detail = f"{response.status_code}: {response.text[:500]}"
    print(f"{what}: {detail}", file=sys.stderr)
    sys.exit(1)


def frames_in(folder: Path) -> list[tuple[Path, Path]]:
    """(depth, pose) files of the folder, in frame order."""
    found = sorted((int(m[1]), p) for p in folder.iterdir()
                   if (m := DEPTH_NAME.match(p.name)))
    return [(p, p.with_name(p.name.replace(".depth.png", ".pose.txt"))) for _, p in found]


def changes(before: list[str], after: list[str]) -> str:
    """``+wall_4 -wall_2`` for ids that came and went, or nothing."""
    came = [f"+{i}" for i in after if i not in before]
    went = [f"-{i}" for i in before if i not in after]
    return " ".join(came + went)


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("folder", type=Path, help="frames in the 7-Scenes layout")
    parser.add_argument("--url", default="http://127.0.0.1:8000", help="the service")
    parser.add_argument("--api-key", default=os.environ.get("MANHATTAN_MESH_API_KEY"),
                        help="API key (default: $MANHATTAN_MESH_API_KEY)")
    parser.add_argument("--intrinsics", help="fx,fy,cx,cy in pixels")
    parser.add_argument("--camera", help="a camera preset (GET /v1/cameras), e.g. 7scenes")
    parser.add_argument("--depth-scale", type=float, help="raw depth units per metre")
    parser.add_argument("--map", dest="map_id", help="append to this map instead of a new one")
    parser.add_argument("--limit", type=int, help="stream at most this many frames")
    parser.add_argument("--every", type=int, default=1, help="take every N-th frame")
    parser.add_argument("--format", default="glb", help="export to download (GET /v1/formats)")
    parser.add_argument("--out", type=Path, default=Path("."), help="download folder")
    args = parser.parse_args()

    frames = frames_in(args.folder)[::max(1, args.every)][:args.limit]
    if not frames:
        print(f"no frame-NNNNNN.depth.png in {args.folder}", file=sys.stderr)
        sys.exit(1)
    headers = {"Authorization": f"Bearer {args.api_key}"} if args.api_key else {}
    with httpx.Client(base_url=args.url, headers=headers, timeout=60.0) as client:
        if args.map_id is None:
            camera = {k: v for k, v in (("intrinsics", args.intrinsics),
                                        ("camera", args.camera),
                                        ("depth_scale", args.depth_scale)) if v is not None}
            opened = client.post("/v1/maps", json=camera)
            if opened.status_code != 201:
                fail("the map was refused", opened)
            map_id = opened.json()["id"]
            print(f"opened map {map_id}")
        else:
            map_id = args.map_id
        walls: list[str] = []
        objects: list[str] = []
        latencies = []
        for depth, pose in frames:
            name = depth.name.removesuffix(".depth.png")
            pose_text = pose.read_text() if pose.is_file() else ""  # the service names it
            started = time.perf_counter()
            with open(depth, "rb") as file:
                response = client.post(f"/v1/maps/{map_id}/frames",
                                       files={"file": (depth.name, file, "image/png")},
                                       data={"pose": pose_text})
            latency_ms = 1000 * (time.perf_counter() - started)
            if response.status_code != 200:
                fail(f"{name} was refused (map {map_id} is kept)", response)
            latencies.append(latency_ms)
            state = response.json()
            summary = state["summary"] or {"wall_ids": [], "object_ids": []}
            delta = changes(walls + objects, summary["wall_ids"] + summary["object_ids"])
            walls, objects = summary["wall_ids"], summary["object_ids"]
            note = state.get("warning") or delta
            print(f"{name}  frames {state['frames']:3d}  rev {state['revision']:3d}  "
                  f"{latency_ms:6.0f} ms  walls {len(walls):2d}  objects {len(objects):2d}"
                  f"  {note}".rstrip())
        p90 = statistics.quantiles(latencies, n=10)[-1] if len(latencies) > 1 else latencies[0]
        print(f"{len(latencies)} appends: median {statistics.median(latencies):.0f} ms, "
              f"p90 {p90:.0f} ms")
        print(f"walls:   {', '.join(walls) or 'none'}")
        print(f"objects: {', '.join(objects) or 'none'}")
        export = client.get(f"/v1/maps/{map_id}/exports/{args.format}")
        if export.status_code != 200:
            fail(f"the {args.format} export failed", export)
        disposition = export.headers.get("content-disposition", "")
        match = re.search(r'filename="([^"]+)"', disposition)
        args.out.mkdir(parents=True, exist_ok=True)
        target = args.out / (match[1] if match else f"map.{args.format}")
        target.write_bytes(export.content)
        print(f"{target}  {len(export.content):,} bytes (ETag {export.headers['etag']})")


if __name__ == "__main__":
    main()
