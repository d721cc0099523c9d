"""Speed benchmark: reconstruction time per stage, readers, start-up, beside the Open3D baseline.

One function per mode; a mode prints markdown tables to stdout. The code
measured is whatever ``import core`` finds first, so the same script times
another checkout with ``PYTHONPATH=/path/to/checkout``; the header says which.

Modes::

    python bench/speed.py --readers              # 1.5 M and 100 k point files, every format
    python bench/speed.py --readers --points 100000 --repeat 3 --no-open3d
    python bench/speed.py --startup              # --version, import manhattan_mesh.cli
    python bench/speed.py --frame                # 640x480 depth frame per stage, + GLB, Open3D
    python bench/speed.py --clouds               # rooms of 100k-10M points, peak RSS, Open3D
    python bench/speed.py --cli                  # whole-process reconstruct of a frame, Open3D

``--readers`` writes random room-sized clouds (metres) in a temporary
directory as binary PLY (float32 with colours, float64), binary and
binary_compressed PCD (x y z rgb), ascii PLY, ascii PCD and xyz text, then
times ``core.readers.read_input(path)`` on each (the file read included)
beside Open3D's ``open3d.io.read_point_cloud`` (the ``bench`` extra; the
column says so when it is missing). Times are seconds of wall clock (and, for
``read_input``, of this process's CPU), the median of ``--repeat`` runs; a case
stops repeating once it has used ``--budget`` seconds, and the table says how
many runs it got.

``--startup`` runs each command ``--repeat`` times in a fresh interpreter
(whole process, wall clock, median), lists the ten modules with the largest
cumulative time in ``python -X importtime -c "import manhattan_mesh.cli"``, and says
which heavy optional libraries a ``reconstruct`` of a depth frame (the default
``json`` export) imports.

``--frame`` times ``reconstruct`` on ``--frames`` depth frames of the
benchmark family (seed ``--seed``), ``--repeat`` times each, after a warm-up
run: the median per stage (``Scene.timings_ms``), the total, the total with a
GLB export (solids and file bytes), and the Open3D baseline
(``bench/o3d_baseline.py``) on the same frames in the same run.

``--clouds`` generates one L-shaped living room per ``--cloud-points`` count
(the project's generator, seed ``--seed``), saves it, and runs ``reconstruct``
in a fresh interpreter per size, so that each size's peak RSS is its own;
Open3D runs the same file the same way (up to ``--o3d-max-points``). The
``s per M pts`` column shows how time grows with size.

``--cli`` times the whole ``manhattan-mesh reconstruct`` process on a family
depth frame saved as ``.npy`` (scene.json, and with ``--format glb``) beside a
whole-process Open3D script that loads the same file and writes its scene.
"""

from __future__ import annotations

import argparse
import os
import platform
import shutil
import statistics
import subprocess
import sys
import tempfile
import time
from collections.abc import Callable, Sequence
from dataclasses import dataclass
from pathlib import Path
from typing import Any

REPO = Path(__file__).resolve().parents[1]
if str(REPO) not in sys.path:  # last, so that PYTHONPATH picks the code measured
    sys.path.append(str(REPO))

import numpy as np  # noqa: E402

#: Point counts written by ``--readers`` unless ``--points`` says otherwise.
DEFAULT_POINTS = (1_500_000, 100_000)
#: Room-sized box the random points are drawn from, metres.
ROOM_LO_M = (-3.0, -2.0, -1.3)
ROOM_HI_M = (3.0, 2.0, 1.7)
#: Libraries a depth-frame ``reconstruct`` with the default export should not import.
HEAVY_MODULES = ("pxr", "pymeshlab", "manifold3d", "fastapi", "starlette", "uvicorn",
                 "pydantic", "pydantic_settings", "pypcd4", "plyfile", "open3d")


# --- shared helpers ----------------------------------------------------------------------


def _median_s(
    fn: Callable[[], Any], repeat: int, budget_s: float
) -> tuple[float, float, int, Any]:
    """Median wall and CPU time of ``fn`` over ``repeat`` runs (fewer once ``budget_s`` is spent).

    CPU time is this process's (all its threads): on a shared machine it is what
    the code costs, while the wall clock also holds the waits for a free core.
    """
    walls: list[float] = []
    cpus: list[float] = []
    value: Any = None
    for _ in range(repeat):
        started, started_cpu = time.perf_counter(), time.process_time()
        value = fn()
        walls.append(time.perf_counter() - started)
        cpus.append(time.process_time() - started_cpu)
        if sum(walls) > budget_s:
            break
    return statistics.median(walls), statistics.median(cpus), len(walls), value


def _markdown(headers: Sequence[str], rows: Sequence[Sequence[Any]]) -> str:
    lines = ["| " + " | ".join(headers) + " |", "|" + "|".join(" --- " for _ in headers) + "|"]
    lines += ["| " + " | ".join(str(c) for c in row) + " |" for row in rows]
    return "\n".join(lines)


def _header(mode: str) -> str:
    import manhattan_mesh.core as core

    return (f"manhattan-mesh speed benchmark, {mode}: core from {Path(core.__file__).parent}, "
            f"python {platform.python_version()}, numpy {np.__version__}, "
            f"{os.cpu_count()} cores, load average {os.getloadavg()[0]:.2f}")


# --- --readers ---------------------------------------------------------------------------


@dataclass(frozen=True)
class _Case:
    """One file to read: a label, the file name and how to write it."""

    label: str
    name: str
    write: Callable[[Path, np.ndarray], None]


def _write_ply_binary(path: Path, points: np.ndarray, dtype: str, colours: bool) -> None:
    fields = [("x", dtype), ("y", dtype), ("z", dtype)]
    if colours:
        fields += [("red", "u1"), ("green", "u1"), ("blue", "u1")]
    vertex = np.zeros(len(points), dtype=np.dtype(fields).newbyteorder("<"))
    vertex["x"], vertex["y"], vertex["z"] = points.T
    ply_type = {"f4": "float", "f8": "double", "u1": "uchar"}
    properties = "".join(f"property {ply_type[t]} {n}\n" for n, t in fields)
    header = (f"ply\nformat binary_little_endian 1.0\ncomment bench/speed.py\n"
              f"element vertex {len(points)}\n{properties}end_header\n")
    path.write_bytes(header.encode("ascii") + vertex.tobytes())


def _write_ply_ascii(path: Path, points: np.ndarray) -> None:
    header = (f"ply\nformat ascii 1.0\nelement vertex {len(points)}\n"
              "property float x\nproperty float y\nproperty float z\nend_header\n")
    with path.open("w") as stream:
        stream.write(header)
        np.savetxt(stream, points.astype(np.float32), fmt="%.6f")


def _pcd_header(n_points: int, data: str) -> str:
    return ("# .PCD v0.7 - Point Cloud Data file format\nVERSION 0.7\nFIELDS x y z rgb\n"
            "SIZE 4 4 4 4\nTYPE F F F U\nCOUNT 1 1 1 1\n"
            f"WIDTH {n_points}\nHEIGHT 1\nVIEWPOINT 0 0 0 1 0 0 0\nPOINTS {n_points}\n"
            f"DATA {data}\n")


def _pcd_columns(points: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    xyz = points.astype("<f4")
    rgb = np.full(len(points), 0x808080, dtype="<u4")
    return xyz, rgb


def _write_pcd_binary(path: Path, points: np.ndarray) -> None:
    xyz, rgb = _pcd_columns(points)
    rows = np.zeros(len(points), dtype=[("xyz", "<f4", (3,)), ("rgb", "<u4")])
    rows["xyz"], rows["rgb"] = xyz, rgb
    path.write_bytes(_pcd_header(len(points), "binary").encode("ascii") + rows.tobytes())


def _write_pcd_compressed(path: Path, points: np.ndarray) -> None:
    import lzf  # python-neo-lzf, which pypcd4 depends on

    xyz, rgb = _pcd_columns(points)
    # binary_compressed: one column per field (PCL's PCDWriter::writeBinaryCompressed).
    raw = b"".join([np.ascontiguousarray(xyz[:, i]).tobytes() for i in range(3)]
                   + [rgb.tobytes()])
    packed = lzf.compress(raw, 2 * len(raw) + 64)  # room to grow: random data hardly shrinks
    sizes = np.array([len(packed), len(raw)], dtype="<u4").tobytes()
    path.write_bytes(_pcd_header(len(points), "binary_compressed").encode("ascii")
                     + sizes + packed)


def _write_pcd_ascii(path: Path, points: np.ndarray) -> None:
    with path.open("w") as stream:
        stream.write(_pcd_header(len(points), "ascii"))
        xyz, rgb = _pcd_columns(points)
        np.savetxt(stream, np.column_stack([xyz, rgb]), fmt="%.6f %.6f %.6f %d")


def _write_xyz(path: Path, points: np.ndarray) -> None:
    np.savetxt(path, points, fmt="%.6f", header="x y z", comments="")


READER_CASES: tuple[_Case, ...] = (
    _Case("PLY binary float32 + rgb", "f32.ply",
          lambda p, x: _write_ply_binary(p, x, "f4", colours=True)),
    _Case("PLY binary float64", "f64.ply",
          lambda p, x: _write_ply_binary(p, x, "f8", colours=False)),
    _Case("PCD binary", "binary.pcd", _write_pcd_binary),
    _Case("PCD binary_compressed", "compressed.pcd", _write_pcd_compressed),
    _Case("PLY ascii", "ascii.ply", _write_ply_ascii),
    _Case("PCD ascii", "ascii.pcd", _write_pcd_ascii),
    _Case("xyz text", "cloud.xyz", _write_xyz),
)


def _load_open3d() -> tuple[Any, str]:
    try:
        import open3d
    except Exception as exc:  # not installed, or its system libraries are missing
        return None, f"Open3D not importable ({type(exc).__name__}: {exc})"
    open3d.utility.set_verbosity_level(open3d.utility.VerbosityLevel.Error)
    return open3d, f"Open3D {open3d.__version__}"


def bench_readers(args: argparse.Namespace) -> str:
    """Time ``read_input`` (and Open3D) on every point-cloud format at each point count."""
    from manhattan_mesh.core.readers import read_input

    open3d, o3d_note = (None, "Open3D skipped (--no-open3d)") if args.no_open3d \
        else _load_open3d()
    out = [_header("readers"), f"  {o3d_note}", ""]
    headers = ["file", "MB", "ours s", "ours CPU s", "ours M pts/s", "Open3D s",
               "Open3D M pts/s", "runs"]
    rng = np.random.default_rng(args.seed)
    with tempfile.TemporaryDirectory(prefix="mm-speed-") as tmp:
        # Warm up: the first read of a format imports its decoder; keep that out of the times.
        for case in READER_CASES:
            path = Path(tmp) / case.name
            case.write(path, rng.uniform(ROOM_LO_M, ROOM_HI_M, size=(100, 3)))
            read_input(path)
            if open3d is not None:
                open3d.io.read_point_cloud(str(path))
        for n_points in args.points:
            points = rng.uniform(ROOM_LO_M, ROOM_HI_M, size=(n_points, 3))
            rows = []
            for case in READER_CASES:
                path = Path(tmp) / case.name
                case.write(path, points)
                ours_s, ours_cpu_s, runs, cloud = _median_s(
                    lambda p=path: read_input(p), args.repeat, args.budget)
                if cloud.n_samples != n_points:
                    raise RuntimeError(f"{case.label}: read {cloud.n_samples} of {n_points}")
                o3d_cells = ["-", "-"]
                if open3d is not None:
                    o3d_s, _, o3d_runs, o3d_cloud = _median_s(
                        lambda p=path: open3d.io.read_point_cloud(str(p)),
                        args.repeat, args.budget)
                    runs = min(runs, o3d_runs)
                    n_o3d = len(o3d_cloud.points)
                    rate = (f"{n_points / o3d_s / 1e6:.2f}" if n_o3d == n_points
                            else f"read {n_o3d} points")
                    o3d_cells = [f"{o3d_s:.4f}", rate]
                rows.append([case.label, f"{path.stat().st_size / 1e6:.1f}", f"{ours_s:.4f}",
                             f"{ours_cpu_s:.4f}", f"{n_points / ours_s / 1e6:.2f}", *o3d_cells,
                             runs])
                path.unlink()
            out += [f"### {n_points:,} points (median of up to {args.repeat} runs, "
                    f"{args.budget:g} s budget per case)", "", _markdown(headers, rows), ""]
    return "\n".join(out)


# --- --startup ---------------------------------------------------------------------------


def _console_script() -> list[str]:
    """``manhattan-mesh`` next to this interpreter, run by it (so PYTHONPATH holds)."""
    script = Path(sys.executable).parent / "manhattan-mesh"
    if script.is_file():
        return [sys.executable, str(script)]
    found = shutil.which("manhattan-mesh")
    return [sys.executable, found] if found else [sys.executable, "-m", "manhattan_mesh.cli"]


def _run(argv: Sequence[str], check: bool = True) -> subprocess.CompletedProcess[str]:
    """Run from a neutral directory: ``python -c`` puts the working directory first on
    sys.path, which would pick this checkout over the one PYTHONPATH names. This
    checkout goes last on the child's PYTHONPATH, for ``bench`` (the baseline)."""
    env = {**os.environ, "PYTHONPATH": os.pathsep.join(
        p for p in (os.environ.get("PYTHONPATH"), str(REPO)) if p)}
    return subprocess.run(argv, check=check, capture_output=True, text=True,
                          cwd=tempfile.gettempdir(), env=env)


def _process_s(argv: Sequence[str], repeat: int) -> float:
    times = []
    for _ in range(repeat):
        started = time.perf_counter()
        _run(argv)
        times.append(time.perf_counter() - started)
    return statistics.median(times)


def _import_times(statement: str) -> list[tuple[str, int, int]]:
    """``(module, self us, cumulative us)`` from ``-X importtime``, largest cumulative first."""
    done = _run([sys.executable, "-X", "importtime", "-c", statement])
    rows = []
    for line in done.stderr.splitlines():
        if not line.startswith("import time:") or "self [us]" in line:
            continue
        self_us, cumulative_us, name = line.removeprefix("import time:").split("|")
        if name.strip() == "site":  # the interpreter's own start-up ends here
            rows.clear()
            continue
        rows.append((name.strip(), int(self_us), int(cumulative_us)))
    # A module shows once per import statement that reached it; keep its largest line.
    largest: dict[str, tuple[str, int, int]] = {}
    for row in rows:
        if row[0] not in largest or row[2] > largest[row[0]][2]:
            largest[row[0]] = row
    return sorted(largest.values(), key=lambda row: -row[2])


#: Run in a fresh interpreter: the CLI's ``reconstruct`` of a depth frame (default export,
#: json); prints the exit status and the heavy libraries it imported.
_RECONSTRUCT_PROBE = """
import sys
from manhattan_mesh.cli import main
status = main({argv!r})
print(status, " ".join(sorted({{n.split(".")[0] for n in sys.modules}} & set({heavy!r}))))
"""


def _heavy_imports_of_reconstruct() -> str:
    from manhattan_mesh.core.synthetic import benchmark_cases

    case = next(c for c in benchmark_cases(seed=0, quick=True, limit=1) if c.kind == "depth")
    k = case.data.intrinsics
    with tempfile.TemporaryDirectory(prefix="mm-speed-") as tmp:
        frame = Path(tmp) / "frame.npy"
        np.save(frame, case.data.depth_m)
        argv = ["reconstruct", str(frame), "--intrinsics", f"{k.fx},{k.fy},{k.cx},{k.cy}",
                "--out", str(Path(tmp) / "out"), "--quiet"]
        probe = _RECONSTRUCT_PROBE.format(argv=argv, heavy=HEAVY_MODULES)
        done = _run([sys.executable, "-c", probe], check=False)
    if done.returncode != 0 or not done.stdout.strip():
        return f"probe failed: {(done.stderr.strip().splitlines() or ['?'])[-1]}"
    status, _, loaded = done.stdout.strip().splitlines()[-1].partition(" ")
    return f"exit status {status}; imported: {loaded or 'none'} (of {', '.join(HEAVY_MODULES)})"


def bench_startup(args: argparse.Namespace) -> str:
    """Whole-process start-up times, the slowest imports, the heavy libraries reconstruct loads."""
    script = _console_script()
    commands = [
        ("manhattan-mesh --version", [*script, "--version"]),
        ('python -c "import manhattan_mesh.cli"',
         [sys.executable, "-c", "import manhattan_mesh.cli"]),
        ('python -c "pass"', [sys.executable, "-c", "pass"]),
    ]
    rows = [[f"`{label}`", f"{_process_s(argv, args.repeat):.3f}"] for label, argv in commands]
    where = _run([sys.executable, "-c", "import manhattan_mesh.cli as c; print(c.__file__)"])
    out = [_header("startup"), f"  console script: {' '.join(script)}",
           f"  manhattan_mesh.cli from {where.stdout.strip()}", "",
           f"### Whole process, s (median of {args.repeat})", "",
           _markdown(["command", "s"], rows), ""]

    top = _import_times("import manhattan_mesh.cli")[:10]
    out += ['### Top 10 imports of `import manhattan_mesh.cli` by cumulative time', "",
            _markdown(["module", "cumulative ms", "self ms"],
                      [[f"`{name}`", f"{cum / 1000:.1f}", f"{own / 1000:.1f}"]
                       for name, own, cum in top]), ""]

    out += ["### Heavy libraries imported by `reconstruct` of a depth frame (json export)", "",
            _heavy_imports_of_reconstruct(), ""]
    return "\n".join(out)


# --- --frame ------------------------------------------------------------------------------

#: Stages of ``reconstruct`` as ``Scene.timings_ms`` names them, in pipeline order.
STAGES = ("prepare", "frame", "structure", "labels", "objects")


def _family_frames(n: int, seed: int) -> list[Any]:
    """The first ``n`` 640x480 depth frames (not organised clouds) of the family of ``seed``."""
    from manhattan_mesh.core.inputs import DepthFrame
    from manhattan_mesh.core.synthetic import family_case

    frames: list[Any] = []
    index = 0
    while len(frames) < n:
        case = family_case(seed, "depth", index)
        if isinstance(case.data, DepthFrame):
            frames.append(case.data)
        index += 1
    return frames


def _glb_bytes(result: Any) -> bytes:
    from manhattan_mesh.exporters.base import ExportOptions, render, solids_for
    from manhattan_mesh.exporters.registry import get_exporter

    options = ExportOptions()
    return render(get_exporter("glb"), result, options, solids_for(result, options))


def _ratio(theirs: float | None, ours: float) -> str:
    return f"{theirs / ours:.1f}x" if theirs is not None and ours > 0 else "-"


def bench_frame(args: argparse.Namespace) -> str:
    """In-process time per stage of a 640x480 depth frame, and with a GLB, beside Open3D."""
    import resource

    from manhattan_mesh.core.pipeline.reconstruct import reconstruct

    frames = _family_frames(args.frames, args.seed)
    open3d, o3d_note = (None, "Open3D skipped (--no-open3d)") if args.no_open3d \
        else _load_open3d()
    reconstruct(frames[0])  # warm: first calls build caches
    _glb_bytes(reconstruct(frames[0]))
    stages: dict[str, list[float]] = {name: [] for name in STAGES}
    totals: list[float] = []
    with_glb: list[float] = []
    theirs: list[float] = []
    for _ in range(args.repeat):
        for frame in frames:
            started = time.perf_counter()
            result = reconstruct(frame)
            totals.append(time.perf_counter() - started)
            _glb_bytes(result)
            with_glb.append(time.perf_counter() - started)
            for name, ms in result.scene.timings_ms:
                stages.setdefault(name, []).append(ms / 1000.0)
            if open3d is not None:
                from bench.o3d_baseline import reconstruct_o3d

                started = time.perf_counter()
                reconstruct_o3d(frame)
                theirs.append(time.perf_counter() - started)
    o3d_s = statistics.median(theirs) if theirs else None
    rows = [[f"`{name}`", f"{1000 * statistics.median(v):.1f}"] for name, v in stages.items()
            if v]
    ours = statistics.median(totals)
    rows += [["**scene (total)**", f"**{1000 * ours:.1f}**"],
             ["scene + GLB", f"{1000 * statistics.median(with_glb):.1f}"],
             ["Open3D baseline", f"{1000 * o3d_s:.1f}" if o3d_s is not None else "-"],
             ["Open3D / ours", _ratio(o3d_s, ours)]]
    peak_mb = resource.getrusage(resource.RUSAGE_SELF).ru_maxrss / 1024
    return "\n".join([
        _header("frame"), f"  {o3d_note}", "",
        f"### 640x480 depth frame, in-process (median ms over {len(frames)} family frames x "
        f"{args.repeat} runs; peak RSS of this process {peak_mb:.0f} MB)", "",
        _markdown(["stage", "median ms"], rows), ""])


# --- --clouds -----------------------------------------------------------------------------

#: Point counts of ``--clouds`` unless ``--cloud-points`` says otherwise.
DEFAULT_CLOUD_POINTS = (100_000, 300_000, 1_000_000, 3_000_000, 10_000_000)
#: Run in a fresh interpreter on a saved cloud: ``reconstruct`` (or the Open3D
#: baseline) ``repeat`` times; prints one JSON line with the times, the stage
#: times of the last run and the process's peak RSS.
_CLOUD_CHILD = """
import json, resource, sys, time
import numpy as np
from manhattan_mesh.core.inputs import PointCloud
points = np.load({path!r})
cloud = PointCloud(points, source="bench")
if {baseline!r}:
    from bench.o3d_baseline import reconstruct_o3d as run
else:
    from manhattan_mesh.core.pipeline.reconstruct import reconstruct as run
# Warm up on an even tenth-of-a-percent subset: first calls import and build caches.
run(PointCloud(points[:: max(1, len(points) // 30000)], source="warm-up"))
times, stages = [], []
for _ in range({repeat}):
    started = time.perf_counter()
    result = run(cloud)
    times.append(time.perf_counter() - started)
    stages = list(result.scene.timings_ms)
    if sum(times) > {budget}:
        break
print(json.dumps({{"times": times, "stages": stages, "objects": len(result.scene.objects),
                  "peak_mb": resource.getrusage(resource.RUSAGE_SELF).ru_maxrss / 1024}}))
"""


def _cloud_run(path: Path, baseline: bool, args: argparse.Namespace) -> dict[str, Any]:
    import json

    code = _CLOUD_CHILD.format(path=str(path), baseline=baseline, repeat=args.repeat,
                               budget=args.budget)
    done = _run([sys.executable, "-c", code], check=False)
    if done.returncode != 0:
        raise RuntimeError(f"cloud run failed: {done.stderr.strip().splitlines()[-1:]}")
    result: dict[str, Any] = json.loads(done.stdout.strip().splitlines()[-1])
    return result


def bench_clouds(args: argparse.Namespace) -> str:
    """In-process time per stage and peak RSS of rooms of 100k to 10M points, beside Open3D."""
    from manhattan_mesh.core.synthetic import make_room, sample_cloud

    open3d, o3d_note = (None, "Open3D skipped (--no-open3d)") if args.no_open3d \
        else _load_open3d()
    headers = ["points", *STAGES, "total s", "s per M pts", "peak RSS MB", "objects",
               "Open3D s", "Open3D / ours", "runs"]
    rows = []
    base: tuple[int, float] | None = None
    with tempfile.TemporaryDirectory(prefix="mm-speed-") as tmp:
        for n_points in args.cloud_points:
            gen = np.random.default_rng(args.seed)
            room = make_room("l_shaped", gen, furniture="living")
            cloud, _ = sample_cloud(room, gen, n_points=n_points)
            path = Path(tmp) / "cloud.npy"
            np.save(path, cloud.points_input)
            del cloud
            ours = _cloud_run(path, False, args)
            ours_s = statistics.median(ours["times"])
            stage_s = dict(ours["stages"])
            theirs = "-"
            ratio = "-"
            if open3d is not None and n_points <= args.o3d_max_points:
                o3d = _cloud_run(path, True, args)
                o3d_s = statistics.median(o3d["times"])
                theirs, ratio = f"{o3d_s:.2f}", _ratio(o3d_s, ours_s)
            # n log n from the smallest size: the time this size would take at that rate.
            if base is None:
                base = (n_points, ours_s)
            rows.append([f"{n_points:,}", *(f"{stage_s.get(name, 0.0) / 1000:.2f}"
                                           for name in STAGES),
                         f"**{ours_s:.2f}**", f"{ours_s / (n_points / 1e6):.2f}",
                         f"{ours['peak_mb']:.0f}", ours["objects"], theirs, ratio,
                         len(ours["times"])])
            path.unlink()
    return "\n".join([
        _header("clouds"), f"  {o3d_note}", "",
        f"### Generated L-shaped living room, in-process `reconstruct` (fresh process per size; "
        f"median of up to {args.repeat} runs, {args.budget:g} s budget; stage seconds of the "
        f"last run; Open3D up to {args.o3d_max_points:,} points)", "",
        _markdown(headers, rows), ""])


# --- --cli --------------------------------------------------------------------------------

#: The Open3D baseline as a user's script would run it, whole process: load the
#: frame, reconstruct, write the scene's JSON.
_O3D_SCRIPT = """
import json, sys
import numpy as np
from manhattan_mesh.core.camera import Intrinsics
from manhattan_mesh.core.inputs import DepthFrame
from bench.o3d_baseline import reconstruct_o3d
from manhattan_mesh.core.contract import scene_to_dict
frame = DepthFrame(np.load(sys.argv[1]), Intrinsics({fx}, {fy}, {cx}, {cy}), source=sys.argv[1])
result = reconstruct_o3d(frame)
open(sys.argv[2], "w").write(json.dumps(scene_to_dict(result.scene)))
"""


def bench_cli(args: argparse.Namespace) -> str:
    """Whole-process ``manhattan-mesh reconstruct`` of a depth frame, beside Open3D."""
    frame = _family_frames(1, args.seed)[0]
    k = frame.intrinsics
    script = _console_script()
    with tempfile.TemporaryDirectory(prefix="mm-speed-") as tmp:
        path = Path(tmp) / "frame.npy"
        np.save(path, frame.depth_m)
        ours = [*script, "reconstruct", str(path), "--intrinsics",
                f"{k.fx},{k.fy},{k.cx},{k.cy}", "--out", str(Path(tmp) / "out"), "--quiet"]
        commands = [("`manhattan-mesh reconstruct frame.npy` (scene.json)", ours),
                    ("the same with `--format glb`", [*ours, "--format", "glb"])]
        rows = []
        ours_s = None
        for label, argv in commands:
            seconds = _process_s(argv, args.repeat)
            ours_s = seconds if ours_s is None else ours_s
            rows.append([label, f"{seconds:.3f}", "-"])
        if not args.no_open3d:
            code = _O3D_SCRIPT.format(fx=k.fx, fy=k.fy, cx=k.cx, cy=k.cy)
            argv = [sys.executable, "-c", code, str(path), str(Path(tmp) / "o3d.json")]
            o3d_s = _process_s(argv, args.repeat)
            rows.append(["Open3D baseline script (load, reconstruct, write JSON)",
                         f"{o3d_s:.3f}", _ratio(o3d_s, ours_s or 0.0)])
    return "\n".join([
        _header("cli"), "",
        f"### Whole process on a 640x480 depth frame (wall clock, median of {args.repeat})", "",
        _markdown(["command", "s", "Open3D / ours"], rows), ""])


# --- main --------------------------------------------------------------------------------

#: Mode flag -> function; each prints one markdown section. Add a mode here.
MODES: dict[str, Callable[[argparse.Namespace], str]] = {
    "readers": bench_readers,
    "startup": bench_startup,
    "frame": bench_frame,
    "clouds": bench_clouds,
    "cli": bench_cli,
}


def main(argv: Sequence[str] | None = None) -> int:
    parser = argparse.ArgumentParser(description=(__doc__ or "").split("\n\n")[0])
    for name, function in MODES.items():
        parser.add_argument(f"--{name}", action="store_true",
                            help=(function.__doc__ or "").split("\n")[0])
    parser.add_argument("--points", type=int, nargs="+", default=list(DEFAULT_POINTS),
                        metavar="N", help="--readers: point counts (default 1500000 100000)")
    parser.add_argument("--repeat", type=int, default=5, metavar="R",
                        help="runs per measurement (median; default 5)")
    parser.add_argument("--budget", type=float, default=30.0, metavar="S",
                        help="--readers: stop repeating a case after S seconds (default 30)")
    parser.add_argument("--seed", type=int, default=0, help="seed of the generated inputs")
    parser.add_argument("--no-open3d", action="store_true", help="skip Open3D")
    parser.add_argument("--frames", type=int, default=6, metavar="N",
                        help="--frame: family depth frames timed (default 6)")
    parser.add_argument("--cloud-points", type=int, nargs="+",
                        default=list(DEFAULT_CLOUD_POINTS), metavar="N",
                        help="--clouds: point counts (default 100k 300k 1M 3M 10M)")
    parser.add_argument("--o3d-max-points", type=int, default=3_000_000, metavar="N",
                        help="--clouds: run Open3D up to N points (default 3M)")
    args = parser.parse_args(argv)
    chosen = [name for name in MODES if getattr(args, name)]
    if not chosen:
        parser.error(f"choose at least one mode: {', '.join('--' + m for m in MODES)}")
    for name in chosen:
        print(MODES[name](args))
    return 0


if __name__ == "__main__":
    sys.exit(main())
