"""Speed benchmark (issue 11): how fast inputs are read and how fast the command starts.

One function per mode; a mode prints markdown tables to stdout. The code
measured is whatever ``import core`` finds first, so the same script times
another checkout with ``PYTHONPATH=/path/to/checkout``; the header says which.

Modes::

    python bench/speed.py --readers              # 1.5 M and 100 k point files, every format
    python bench/speed.py --readers --points 100000 --repeat 3 --no-open3d
    python bench/speed.py --startup              # manhattan-mesh --version, import service.cli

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
cumulative time in ``python -X importtime -c "import service.cli"``, and says
which heavy optional libraries a ``reconstruct`` of a depth frame (the default
``json`` export) imports.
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
    import core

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
    from core.readers import read_input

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
    return [sys.executable, found] if found else [sys.executable, "-m", "service.cli"]


def _run(argv: Sequence[str], check: bool = True) -> subprocess.CompletedProcess[str]:
    """Run from a neutral directory: ``python -c`` puts the working directory first on
    sys.path, which would pick this checkout over the one PYTHONPATH names."""
    return subprocess.run(argv, check=check, capture_output=True, text=True,
                          cwd=tempfile.gettempdir())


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
from service.cli import main
status = main({argv!r})
print(status, " ".join(sorted({{n.split(".")[0] for n in sys.modules}} & set({heavy!r}))))
"""


def _heavy_imports_of_reconstruct() -> str:
    from core.synthetic import benchmark_cases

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
        ('python -c "import service.cli"', [sys.executable, "-c", "import service.cli"]),
        ('python -c "pass"', [sys.executable, "-c", "pass"]),
    ]
    rows = [[f"`{label}`", f"{_process_s(argv, args.repeat):.3f}"] for label, argv in commands]
    where = _run([sys.executable, "-c", "import service.cli; print(service.cli.__file__)"])
    out = [_header("startup"), f"  console script: {' '.join(script)}",
           f"  service.cli from {where.stdout.strip()}", "",
           f"### Whole process, s (median of {args.repeat})", "",
           _markdown(["command", "s"], rows), ""]

    top = _import_times("import service.cli")[:10]
    out += ['### Top 10 imports of `import service.cli` by cumulative time', "",
            _markdown(["module", "cumulative ms", "self ms"],
                      [[f"`{name}`", f"{cum / 1000:.1f}", f"{own / 1000:.1f}"]
                       for name, own, cum in top]), ""]

    out += ["### Heavy libraries imported by `reconstruct` of a depth frame (json export)", "",
            _heavy_imports_of_reconstruct(), ""]
    return "\n".join(out)


# --- main --------------------------------------------------------------------------------

#: Mode flag -> function; each prints one markdown section. Add a mode here.
MODES: dict[str, Callable[[argparse.Namespace], str]] = {
    "readers": bench_readers,
    "startup": bench_startup,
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
    parser.add_argument("--seed", type=int, default=0, help="--readers: seed of the points")
    parser.add_argument("--no-open3d", action="store_true", help="--readers: skip Open3D")
    args = parser.parse_args(argv)
    chosen = [name for name in MODES if getattr(args, name)]
    if not chosen:
        parser.error(f"choose at least one mode: {', '.join('--' + m for m in MODES)}")
    for name in chosen:
        print(MODES[name](args))
    return 0


if __name__ == "__main__":
    sys.exit(main())
