"""Map sessions: the latency of an append and the memory of a long stream of them.

Two streams of posed depth frames, each appended to a fresh map:

- ``kitchen``: the real 7-Scenes kitchen sequence (49 frames, 640x480,
  ``../shared/data/real/7scenes_redkitchen_seq``), once, in order;
- ``long``: ``--appends`` (500) appends of that one room: the same frames
  cycled forth and back, as a robot going to and fro in one room would send
  them; or, with ``--long-source synthetic`` (and when the real data is
  absent), the frames of a synthetic 360-degree turn in a generated room
  (``core.synthetic.posed_sequence``, with its pose noise).

Each stream is run in-process (``MapState.append`` alone, the core's part,
on frames decoded beforehand) and through HTTP (``POST
/v1/maps/{id}/frames`` on a ``manhattan-mesh serve`` of its own: upload,
decode, fuse, save; the server's ``Server-Timing`` splits it). Prints the
median, p90 and max latency per stream and mode, and the resident memory
every ``--rss-every`` (50) appends of the long stream: of this process
in-process, of the server's process tree through HTTP.

Usage::

    python bench/map_session.py
    python bench/map_session.py --appends 500 --rss-every 50 --modes inprocess http
    python bench/map_session.py --long-source synthetic
"""

from __future__ import annotations

import argparse
import io
import statistics
import sys
import time
from collections.abc import Iterator
from dataclasses import dataclass, field
from pathlib import Path

import httpx
import numpy as np

REPO = Path(__file__).resolve().parents[1]
if str(REPO) not in sys.path:  # run as a script: bench.* from the checkout
    sys.path.insert(0, str(REPO))

from bench.service_latency import _percentile, _start, _stop, _tree_rss_mb  # noqa: E402

KITCHEN_SEQ = REPO.parent / "shared" / "data" / "real" / "7scenes_redkitchen_seq"
#: The 7-Scenes depth camera, px, and its millimetre PNGs.
KITCHEN_INTRINSICS = "585,585,320,240"
KITCHEN_DEPTH_SCALE = 1000.0
MODES = ("inprocess", "http")


@dataclass(frozen=True)
class Frame:
    """One posed frame as a robot sends it: the depth file's bytes and its pose."""

    name: str
    content: bytes
    pose: str  # 16 numbers, row-major


@dataclass
class Stream:
    """A named stream of frames and the camera they share."""

    label: str
    frames: list[Frame]
    intrinsics: str
    depth_scale: float


def _real_frames() -> list[Frame]:
    frames = []
    for depth in sorted(KITCHEN_SEQ.glob("frame-*.depth.png")):
        pose = depth.with_name(depth.name.replace(".depth.png", ".pose.txt")).read_text()
        frames.append(Frame(depth.name, depth.read_bytes(), " ".join(pose.split())))
    return frames


def _synthetic_frames(n: int = 36) -> list[Frame]:
    """A camera turning once on the spot in a generated room (``core.synthetic.
    posed_sequence``, its pose noise included): ``n`` 640x480 millimetre PNGs."""
    from PIL import Image

    from manhattan_mesh.core.synthetic import make_room, posed_sequence

    sequence, _ = posed_sequence(make_room("rectangular", rng=2), "turn", n, rng=0)
    frames = []
    for posed in sequence:
        depth_mm = np.round(np.nan_to_num(posed.depth.depth_m) * 1000).astype(np.uint16)
        buffer = io.BytesIO()
        Image.fromarray(depth_mm).save(buffer, format="PNG")
        frames.append(Frame(f"{posed.name}.png", buffer.getvalue(),
                            " ".join(f"{v:.9g}" for v in posed.world_from_camera.ravel())))
    return frames


def streams(appends: int, long_source: str = "real") -> list[Stream]:
    """The kitchen sequence and the long stream of one room (the kitchen's frames, or a
    synthetic turn's when asked or when the real data is absent)."""
    from manhattan_mesh.core.synthetic import KINECT_INTRINSICS as k

    found: list[Stream] = []
    real = KITCHEN_SEQ.is_dir()
    if real:
        kitchen = _real_frames()
        found.append(Stream(f"kitchen (real, {len(kitchen)} frames)", kitchen,
                            KITCHEN_INTRINSICS, KITCHEN_DEPTH_SCALE))
    else:
        print(f"no real sequence at {KITCHEN_SEQ}: the long stream is synthetic")
    if real and long_source == "real":
        source, what = kitchen, "kitchen frames"
        camera = (KITCHEN_INTRINSICS, KITCHEN_DEPTH_SCALE)
    else:
        source, what = _synthetic_frames(), "synthetic turn frames"
        camera = (f"{k.fx},{k.fy},{k.cx},{k.cy}", KITCHEN_DEPTH_SCALE)
    cycle = source + source[-2:0:-1]  # forth and back: no jump from the last to the first
    long = [cycle[i % len(cycle)] for i in range(appends)]
    found.append(Stream(f"long ({appends} appends, {len(source)} {what} cycled)", long,
                        *camera))
    return found


def _rss_mb() -> float:
    for line in Path("/proc/self/status").read_text().splitlines():
        if line.startswith("VmRSS:"):
            return int(line.split()[1]) / 1024
    return float("nan")


@dataclass
class Run:
    """One stream in one mode: latency per append (ms), memory every few appends (MB)."""

    latencies_ms: list[float] = field(default_factory=list)
    fuse_ms: list[float] = field(default_factory=list)  # the server's share (HTTP)
    rss_mb: list[tuple[int, float]] = field(default_factory=list)
    walls: int = 0
    objects: int = 0


def in_process(stream: Stream, rss_every: int) -> Run:
    """``MapState.append`` alone, on frames decoded beforehand."""
    from manhattan_mesh.core.camera import Intrinsics
    from manhattan_mesh.core.fusion import MapState
    from manhattan_mesh.core.inputs import DepthFrame
    from manhattan_mesh.core.readers import read_input
    from manhattan_mesh.core.sequence import check_pose

    decoded = {}
    for frame in stream.frames:
        if frame.name not in decoded:
            depth = read_input(frame.content, name=frame.name, intrinsics=stream.intrinsics,
                               depth_scale=stream.depth_scale)
            assert isinstance(depth, DepthFrame), frame.name
            decoded[frame.name] = (depth, check_pose([float(v) for v in frame.pose.split()],
                                                     frame.name))
    state = MapState.create(Intrinsics.parse(stream.intrinsics))
    run = Run(rss_mb=[(0, _rss_mb())])
    for n, frame in enumerate(stream.frames, start=1):
        depth, pose = decoded[frame.name]
        started = time.perf_counter()
        update = state.append(depth, pose, name=frame.name)
        run.latencies_ms.append(1000 * (time.perf_counter() - started))
        if n % rss_every == 0:
            run.rss_mb.append((n, _rss_mb()))
        if update.reconstruction is not None:
            scene = update.reconstruction.scene
            run.walls, run.objects = len(scene.walls), len(scene.objects)
    return run


def _server_timing(header: str) -> dict[str, float]:
    parts = (p.strip().split(";dur=") for p in header.split(",") if ";dur=" in p)
    return {name: float(value) for name, value in parts}


def through_http(stream: Stream, rss_every: int, base: str, server_pid: int) -> Run:
    """``POST /v1/maps/{id}/frames`` on a live server, one client, frames in memory."""
    with httpx.Client(base_url=base, timeout=120) as client:
        opened = client.post("/v1/maps", json={"intrinsics": stream.intrinsics,
                                               "depth_scale": stream.depth_scale})
        opened.raise_for_status()
        map_id = opened.json()["id"]
        run = Run(rss_mb=[(0, _tree_rss_mb(server_pid))])
        for n, frame in enumerate(stream.frames, start=1):
            started = time.perf_counter()
            response = client.post(f"/v1/maps/{map_id}/frames",
                                   files={"file": (frame.name, frame.content)},
                                   data={"pose": frame.pose})
            run.latencies_ms.append(1000 * (time.perf_counter() - started))
            if response.status_code != 200:
                raise SystemExit(f"append {n} ({frame.name}): {response.status_code} "
                                 f"{response.text}")
            run.fuse_ms.append(_server_timing(response.headers["server-timing"])["fuse"])
            if n % rss_every == 0:
                run.rss_mb.append((n, _tree_rss_mb(server_pid)))
            summary = response.json()["summary"] or {}
            run.walls, run.objects = summary.get("walls", 0), summary.get("objects", 0)
        client.delete(f"/v1/maps/{map_id}")
    return run


def _stats(values: list[float]) -> str:
    return (f"{statistics.median(values):.0f} | {_percentile(values, 90):.0f} | "
            f"{max(values):.0f}")


def tables(results: dict[tuple[str, str], Run], rss_every: int) -> Iterator[str]:
    yield "### Append latency, ms"
    yield ""
    yield "| stream | mode | appends | median | p90 | max | core (fuse) median | walls | objects |"
    yield "| --- | --- | --- | --- | --- | --- | --- | --- | --- |"
    for (label, mode), run in results.items():
        fuse = statistics.median(run.fuse_ms) if run.fuse_ms else statistics.median(
            run.latencies_ms)
        yield (f"| {label} | {mode} | {len(run.latencies_ms)} | {_stats(run.latencies_ms)} | "
               f"{fuse:.0f} | {run.walls} | {run.objects} |")
    longs = [(mode, run) for (label, mode), run in results.items() if label.startswith("long")]
    if not longs:
        return
    yield ""
    yield (f"### Resident memory every {rss_every} appends of the long stream, MB "
           "(in-process: this process; http: the server and its children)")
    yield ""
    yield "| appends | " + " | ".join(mode for mode, _ in longs) + " |"
    yield "| --- |" + " --- |" * len(longs)
    counts = sorted({n for _, run in longs for n, _ in run.rss_mb})
    for n in counts:
        cells = [next((f"{mb:.0f}" for m, mb in run.rss_mb if m == n), "-") for _, run in longs]
        yield f"| {n} | " + " | ".join(cells) + " |"
    for mode, run in longs:
        settled = [mb for n, mb in run.rss_mb if n >= 2 * rss_every]
        if len(settled) >= 2:
            yield ""
            yield (f"{mode}: {settled[-1] - settled[0]:+.0f} MB from append {2 * rss_every} "
                   f"to append {run.rss_mb[-1][0]}")


def main(argv: list[str] | None = None) -> int:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--appends", type=int, default=500, help="appends of the long stream")
    parser.add_argument("--rss-every", type=int, default=50, help="memory every N appends")
    parser.add_argument("--modes", nargs="+", choices=MODES, default=list(MODES))
    parser.add_argument("--long-source", choices=("real", "synthetic"), default="real",
                        help="the long stream's frames: the kitchen's, or a synthetic turn's")
    parser.add_argument("--kitchen-frames", type=int, default=None,
                        help="stream only the first N kitchen frames (tests)")
    args = parser.parse_args(argv)
    found = streams(args.appends, args.long_source)
    if args.kitchen_frames is not None:
        for stream in found:
            if stream.label.startswith("kitchen"):
                stream.frames = stream.frames[:args.kitchen_frames]
                stream.label = f"kitchen (real, first {args.kitchen_frames} frames)"
    results: dict[tuple[str, str], Run] = {}
    if "inprocess" in args.modes:
        for stream in found:
            results[(stream.label, "in-process")] = in_process(stream, args.rss_every)
    if "http" in args.modes:
        server, base, data_dir = _start(1)
        try:
            for stream in found:
                results[(stream.label, "http")] = through_http(stream, args.rss_every, base,
                                                               server.pid)
        finally:
            _stop(server, data_dir)
    print("\n".join(tables(results, args.rss_every)))
    return 0


if __name__ == "__main__":
    sys.exit(main())
