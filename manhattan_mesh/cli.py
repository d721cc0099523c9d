"""The ``manhattan-mesh`` command line: a thin layer over the core and the exporters.

Subcommands::

    manhattan-mesh reconstruct INPUT --out DIR [options]   depth map, cloud, sequence -> scene.json
    manhattan-mesh sample --out DIR                        the same, on a generated L-shaped room
    manhattan-mesh cameras                                 camera presets
    manhattan-mesh formats                                 input and export formats
    manhattan-mesh serve [--host H] [--port P] [--workers N] [--data-dir D]   the HTTP service

Every error raised on purpose (:class:`core.errors.ReconError`), every bad
option and an unreadable or missing file end in one line,
``manhattan-mesh: error: <message>``, and exit status 2; a traceback means a
bug. Progress and stage timings go to stderr through :mod:`logging`; stdout
carries only the tables of ``cameras`` and ``formats``.
"""

from __future__ import annotations

import argparse
import logging
import sys
import time
import warnings
from collections.abc import Callable, Iterator, Mapping, Sequence
from contextlib import contextmanager, nullcontext
from dataclasses import fields, is_dataclass, replace
from importlib import metadata
from pathlib import Path
from typing import TYPE_CHECKING, Any, NoReturn

from manhattan_mesh.core.errors import InvalidInput, ReconError
from manhattan_mesh.core.options import (
    DEFAULT_MAP_RESOLUTION,
    DEFAULT_ROBOT_MAX_HEIGHT,
    DEFAULT_ROBOT_MIN_HEIGHT,
    DEFAULT_THICKNESS,
    DETAILS,
    FRAMES,
    INCLUDES,
    MAX_MAP_RESOLUTION,
    MAX_THICKNESS,
    MIN_MAP_RESOLUTION,
    MIN_THICKNESS,
    Frame,
)
from manhattan_mesh.core.params import Parameters

# Everything else is imported by the command that needs it, so that --version and
# --help start without numpy, and reconstruct loads only the exporters it writes
# (the registry imports a format's module when it is asked for).
if TYPE_CHECKING:
    from manhattan_mesh.core.inputs import DepthFrame, PointCloud
    from manhattan_mesh.core.scene import Reconstruction, Scene
    from manhattan_mesh.core.sequence import DepthSequence
    from manhattan_mesh.exporters.base import Exporter, ExportOptions

PROG = "manhattan-mesh"

#: Exit status of a user mistake: bad options, bad input, no room found.
EXIT_USAGE = 2
#: Exit status of a broken installation (a core module missing).
EXIT_INSTALL = 1
#: Exit status after Ctrl-C (128 + SIGINT).
EXIT_INTERRUPTED = 130

#: The scene contract document, written by every reconstruction.
SCENE_FORMAT = "json"

#: The bundled sample: a generated room (core.synthetic), never a data file.
SAMPLE_ROOM = "l_shaped"
SAMPLE_POINTS = 150_000
SAMPLE_SEED = 0

logger = logging.getLogger(__name__)


class _CliFailure(Exception):
    """Leave with a one-line message and an exit status."""

    def __init__(self, message: str, status: int = EXIT_USAGE) -> None:
        super().__init__(message)
        self.status = status


class _Parser(argparse.ArgumentParser):
    """argparse, with usage errors in the same one-line form as every other error."""

    def error(self, message: str) -> NoReturn:
        self.exit(EXIT_USAGE, f"{PROG}: error: {message} (see '{self.prog} --help')\n")


def _version() -> str:
    try:
        return metadata.version("manhattan-mesh")
    except metadata.PackageNotFoundError:  # running from a source tree
        return "unknown"


def _depth_encodings() -> str:
    try:
        from manhattan_mesh.core.readers import DEPTH_ENCODINGS
    except ImportError:
        return "see the README"
    return ", ".join(DEPTH_ENCODINGS)


# --- parsing option values (InvalidInput, so they share the one-line error path) --------


def parse_params(pairs: Sequence[str]) -> Parameters:
    """``["name=value", ...]`` as validated :class:`Parameters` (a later pair wins)."""
    values: dict[str, str] = {}
    for pair in pairs:
        name, sep, value = pair.partition("=")
        if not sep or not name.strip() or not value.strip():
            raise InvalidInput(f"--param must be NAME=VALUE, got {pair!r}")
        values[name.strip()] = value.strip()
    return Parameters.from_mapping(values)


def parse_formats(names: Sequence[str]) -> list[Exporter]:
    """The exporters for ``--format`` values (repeatable, comma-separated), scene first."""
    from manhattan_mesh.exporters.registry import get_exporter

    wanted = [SCENE_FORMAT]
    for item in names:
        wanted += [n.strip().lower() for n in item.split(",") if n.strip()]
    unique = list(dict.fromkeys(wanted))
    return [get_exporter(name) for name in unique]  # UnknownExporter lists the choices


def check_out(out: Path) -> Path:
    """``--out``: a directory, or a path where one can be made."""
    if out.exists() and not out.is_dir():
        raise InvalidInput(f"--out {out} exists and is not a directory")
    return out


def output_name(exporter: Exporter, options: ExportOptions | None = None) -> str:
    """The file an export is written to inside ``--out``.

    The exporter's own file name (:func:`exporters.base.file_name`):
    ``scene.json``, ``scene.glb``, ``scene.obj.zip``, ``labels.npy``, ``points.ply``.
    """
    from manhattan_mesh.exporters.base import file_name

    return file_name(exporter, options)


def export_options(args: argparse.Namespace, sequence: bool = False) -> ExportOptions:
    """``--frame``, ``--include``, ``--detail``, ``--no-mtl``, ``--wall-thickness``,
    ``--no-physics``, ``--map-resolution`` and ``--robot-height``.

    Without ``--frame``, the frame is ``world`` for a posed sequence (the frame of its
    poses) and ``input`` otherwise; ``--frame world`` needs a sequence.
    """
    from manhattan_mesh.exporters.base import ExportOptions

    frame: Frame = args.frame or ("world" if sequence else "input")
    if frame == "world" and not sequence:
        raise InvalidInput(
            "--frame world needs a posed sequence (a folder or a zip of depth frames with "
            "their poses), whose poses give the world frame; this input has none: use "
            "--frame input or --frame aligned")
    return ExportOptions(
        frame=frame, include=args.include, detail=args.detail, mtl=not args.no_mtl,
        wall_thickness=args.wall_thickness, physics=not args.no_physics,
        map_resolution=args.map_resolution, robot_min_height=args.robot_height[0],
        robot_max_height=args.robot_height[1],
    )


# --- logging to stderr ------------------------------------------------------------------


class _StderrFormatter(logging.Formatter):
    def format(self, record: logging.LogRecord) -> str:
        message = record.getMessage()
        if record.levelno >= logging.WARNING:
            return f"{PROG}: {record.levelname.lower()}: {message}"
        return message


@contextmanager
def _logging_to_stderr(quiet: bool) -> Iterator[None]:
    """Route log records to stderr for one command; undone afterwards (in-process callers)."""
    from manhattan_mesh.exporters.registry import ExporterPluginWarning

    root = logging.getLogger()
    handler = logging.StreamHandler(sys.stderr)
    handler.setFormatter(_StderrFormatter())
    handler.setLevel(logging.WARNING if quiet else logging.INFO)
    level = root.level
    root.addHandler(handler)
    if level != logging.NOTSET and level > handler.level:
        root.setLevel(handler.level)
    try:
        with warnings.catch_warnings():
            # The registry logs skipped plugins itself; do not say it twice.
            warnings.simplefilter("ignore", ExporterPluginWarning)
            yield
    finally:
        root.removeHandler(handler)
        root.setLevel(level)


# --- commands ---------------------------------------------------------------------------


def _import_core(module: str) -> Any:
    import importlib

    try:
        return importlib.import_module(module)
    except ImportError as exc:
        raise _CliFailure(
            f"this installation has no working {module} ({exc}); reinstall manhattan-mesh",
            EXIT_INSTALL,
        ) from exc


def _progress(stage: str, fraction: float) -> None:
    logger.info("[%3.0f%%] %s", 100.0 * fraction, stage)


def _log_scene(scene: Scene) -> None:
    for name, ms in scene.timings_ms:
        logger.info("  %-16s %9.1f ms", name, ms)
    ceiling = "none" if scene.ceiling is None else f"z = {scene.ceiling.height:.3f} m"
    logger.info(
        "room: floor z = %.3f m, ceiling %s, %d walls, %d footprint corners, %d objects",
        scene.floor.height, ceiling, len(scene.walls), len(scene.footprint), len(scene.objects),
    )
    for warning in scene.warnings:
        logger.warning("%s", warning)


def _write(result: Reconstruction, out: Path, exporters: Sequence[Exporter],
           options: ExportOptions) -> None:
    from manhattan_mesh.exporters.base import render, solids_for, uses_solids

    out.mkdir(parents=True, exist_ok=True)
    solids = None
    if any(uses_solids(e) for e in exporters):  # built once for every format
        started = time.perf_counter()
        solids = solids_for(result, options)
        logger.info("  %-16s %9.1f ms", "solids", 1000 * (time.perf_counter() - started))
    for exporter in exporters:
        path = out / output_name(exporter, options)
        data_bytes = render(exporter, result, options, solids)
        path.write_bytes(data_bytes)
        logger.info("wrote %s (%d bytes)", path, len(data_bytes))


def _reconstruct_and_write(
    data: DepthFrame | PointCloud,
    out: Path,
    exporters: Sequence[Exporter],
    params: Parameters,
    gravity: tuple[float, float, float] | None,
    options: ExportOptions,
) -> Reconstruction:
    pipeline = _import_core("manhattan_mesh.core.pipeline")
    logger.info("reconstructing %s (%d samples)", data.source, data.n_samples)
    result: Reconstruction = pipeline.reconstruct(
        data, params=params, gravity=gravity, progress=_progress
    )
    _log_scene(result.scene)
    _write(result, out, exporters, options)
    return result


def sequence_formats(exporters: Sequence[Exporter]) -> list[Exporter]:
    """``--format``'s exporters for a posed sequence: ``labels`` is the labels of every
    frame's pixels there, ``labels.npz`` (``frame_labels``); the map's own samples are
    its fused voxels, whose labels ``points.ply`` carries."""
    from manhattan_mesh.exporters.registry import get_exporter

    names = [("frame_labels" if e.name == "labels" else e.name) for e in exporters]
    return [get_exporter(name) for name in dict.fromkeys(names)]


def _reconstruct_sequence_and_write(
    sequence: DepthSequence,
    out: Path,
    exporters: Sequence[Exporter],
    params: Parameters,
    gravity: tuple[float, float, float] | None,
    options: ExportOptions,
) -> Reconstruction:
    fusion = _import_core("manhattan_mesh.core.fusion")
    logger.info("reconstructing %s (%d frames, %s layout) in the world frame of its poses",
                sequence.source, len(sequence), sequence.layout)
    fused = fusion.reconstruct_sequence(sequence, params, gravity=gravity, progress=_progress)
    result: Reconstruction = replace(fused.reconstruction, frame_labels=fused.frame_labels)
    _log_scene(result.scene)
    _write(result, out, sequence_formats(exporters), options)
    return result


def _is_sequence_input(path: Path) -> bool:
    """Whether ``path`` is read as a posed sequence: a folder, or a zip."""
    if path.is_dir():
        return True
    from manhattan_mesh.core.readers.sequence import is_zip

    with open(path, "rb") as f:
        return is_zip(f.read(4))


def _cmd_reconstruct(args: argparse.Namespace) -> int:
    from manhattan_mesh.core.camera import Intrinsics, get_camera_preset
    from manhattan_mesh.core.inputs import parse_vector3

    # Everything that can be checked without reading the input is checked first.
    exporters = parse_formats(args.format)
    intrinsics = Intrinsics.parse(args.intrinsics) if args.intrinsics is not None else None
    camera = get_camera_preset(args.camera).name if args.camera is not None else None
    gravity = parse_vector3(args.gravity, "--gravity") if args.gravity is not None else None
    params = parse_params(args.param)
    out = check_out(args.out)
    path = Path(args.input)
    if not path.exists():
        raise InvalidInput(f"input file {path} does not exist")
    sequence = _is_sequence_input(path)
    options = export_options(args, sequence)

    readers = _import_core("manhattan_mesh.core.readers")
    if sequence:
        from manhattan_mesh.core.readers.sequence import LAYOUTS_EXPECTED

        if path.is_dir() and not readers.is_sequence(path):
            raise InvalidInput(f"{path} is a directory with no posed sequence in it; expected a "
                               f"depth map or point cloud file, or {LAYOUTS_EXPECTED}")
        if args.input_format is not None:
            raise InvalidInput(
                f"--input-format reads one file, but {path} is a posed sequence (a folder or a "
                "zip), read by its layout; leave --input-format out")
        frames = readers.read_sequence(
            path, intrinsics=intrinsics, camera=camera, depth_scale=args.depth_scale,
            depth_encoding=args.depth_encoding)
        _reconstruct_sequence_and_write(frames, out, exporters, params, gravity, options)
        return 0
    data = readers.read_input(
        path,
        input_format=args.input_format,
        intrinsics=intrinsics,
        camera=camera,
        depth_scale=args.depth_scale,
        depth_encoding=args.depth_encoding,
    )
    _reconstruct_and_write(data, out, exporters, params, gravity, options)
    return 0


def _cmd_sample(args: argparse.Namespace) -> int:
    from manhattan_mesh.core.inputs import PointCloud

    exporters = parse_formats(args.format)
    options = export_options(args)
    params = parse_params(args.param)
    out = check_out(args.out)
    synthetic = _import_core("manhattan_mesh.core.synthetic")
    logger.info(
        "generating the sample room (%s, %d points, seed %d)",
        SAMPLE_ROOM, SAMPLE_POINTS, SAMPLE_SEED,
    )
    room = synthetic.make_room(SAMPLE_ROOM, rng=SAMPLE_SEED)
    cloud, _truth = synthetic.sample_cloud(room, rng=SAMPLE_SEED, n_points=SAMPLE_POINTS)
    if not isinstance(cloud, PointCloud):
        cloud = PointCloud(cloud, source=f"sample:{SAMPLE_ROOM}")
    _reconstruct_and_write(cloud, out, exporters, params, None, options)
    return 0


def _cmd_serve(args: argparse.Namespace) -> int:
    import uvicorn

    from manhattan_mesh.service.observability import configure_logging

    settings = _service_settings({"host": args.host, "port": args.port,
                                  "workers": args.workers, "data_dir": args.data_dir})
    configure_logging(args.log_level)
    host = settings.host
    if not settings.auth_required and host not in ("127.0.0.1", "localhost", "::1"):
        logger.warning("no API keys configured (MANHATTAN_MESH_API_KEYS): binding to 127.0.0.1 "
                       "instead of %s", host)
        host = "127.0.0.1"
    logger.info("manhattan-mesh %s on http://%s:%d (data in %s)", _version(), host,
                settings.port, settings.data_dir)
    uvicorn.run("manhattan_mesh.service.app:create_app", factory=True, host=host,
                port=settings.port, log_config=None, access_log=False,
                timeout_graceful_shutdown=10)
    return 0


def _service_settings(overrides: Mapping[str, Any]) -> Any:
    """The service's settings, the command's options winning over the environment."""
    import os

    from manhattan_mesh.service.settings import Settings, get_settings

    for name, value in overrides.items():
        if value is not None:
            os.environ[f"MANHATTAN_MESH_{name.upper()}"] = str(value)
    get_settings.cache_clear()
    try:
        return Settings()
    except Exception as exc:  # pydantic's ValidationError: a bad setting
        raise InvalidInput(f"invalid service settings: {exc}") from exc


def _cmd_worker(args: argparse.Namespace) -> int:
    from manhattan_mesh.service.threads import limit_threads

    limit_threads()  # before numpy is imported: one job per process and core
    from manhattan_mesh.service.distributed import QUEUE, make_celery
    from manhattan_mesh.service.observability import configure_logging

    settings = _service_settings({"data_dir": args.data_dir})
    if settings.broker_url is None:
        raise InvalidInput("manhattan-mesh worker needs MANHATTAN_MESH_BROKER_URL (redis://...) "
                           "and MANHATTAN_MESH_DATABASE_URL (postgresql://...)")
    if args.concurrency is not None and args.concurrency < 1:
        raise InvalidInput(f"--concurrency must be at least 1, got {args.concurrency}")
    configure_logging(args.log_level)
    concurrency = args.concurrency or settings.workers
    logger.info("manhattan-mesh %s worker: %d process(es), broker %s, data in %s", _version(),
                concurrency, settings.broker_url.split("@")[-1], settings.data_dir)
    make_celery(settings).worker_main([
        "worker", "--pool", "prefork", "--concurrency", str(concurrency), "--queues", QUEUE,
        "--loglevel", args.log_level.upper(), "--without-gossip", "--without-mingle",
        "--without-heartbeat",
    ])
    return 0


def _table(headers: Sequence[str], rows: Sequence[Sequence[Any]]) -> str:
    """A plain-text table; the last column is not padded."""
    cells = [[str(h) for h in headers]] + [[str(c) for c in row] for row in rows]
    widths = [max(len(row[i]) for row in cells) for i in range(len(headers))]
    lines = []
    for row in [cells[0], ["-" * w for w in widths], *cells[1:]]:
        padded = [c.ljust(w) for c, w in zip(row[:-1], widths[:-1], strict=True)]
        lines.append("  ".join([*padded, row[-1]]).rstrip())
    return "\n".join(lines)


def _cmd_cameras(args: argparse.Namespace) -> int:
    from manhattan_mesh.core.camera import CAMERA_PRESETS

    rows = []
    for preset in sorted(CAMERA_PRESETS.values(), key=lambda p: p.name):
        k = preset.intrinsics
        size = f"{k.width}x{k.height}" if k.width and k.height else "-"
        rows.append(
            [preset.name, f"{k.fx:g}", f"{k.fy:g}", f"{k.cx:g}", f"{k.cy:g}", size,
             f"{preset.depth_scale:g}", preset.depth_encoding, preset.description]
        )
    headers = ["name", "fx", "fy", "cx", "cy", "size", "depth scale", "encoding", "description"]
    print(_table(headers, rows))
    return 0


def _as_row(item: Any) -> dict[str, Any]:
    """A reader description as a mapping, whatever shape ``list_formats`` gives."""
    if is_dataclass(item) and not isinstance(item, type):
        return {f.name: getattr(item, f.name) for f in fields(item)}
    if isinstance(item, Mapping):
        return dict(item)
    return {"name": str(item)}


def _cell(value: Any) -> str:
    if isinstance(value, list | tuple):
        return " ".join(str(v) for v in value)
    return str(value)


def _cmd_formats(args: argparse.Namespace) -> int:
    from manhattan_mesh.exporters.registry import get_exporter, list_exporters

    infos = list_exporters()
    print("Export formats (--format):")
    print(_table(
        ["name", "media type", "suffix", "file", "origin"],
        [[i.name, i.media_type, i.suffix, output_name(get_exporter(i.name)), i.origin]
         for i in infos],
    ))
    print()
    print("Input formats (--input-format):")
    try:
        from manhattan_mesh.core.readers import list_formats
    except ImportError:
        print("  (the input readers, core.readers, are not available in this installation)")
        return 0
    readers = list_formats()
    rows = [_as_row(r) for r in (readers.values() if isinstance(readers, Mapping) else readers)]
    headers = list(dict.fromkeys(key for row in rows for key in row))
    print(_table(headers, [[_cell(row.get(h, "")) for h in headers] for row in rows]))
    return 0


# --- the parser -------------------------------------------------------------------------


def _add_run_options(parser: argparse.ArgumentParser) -> None:
    parser.add_argument(
        "--out", required=True, metavar="DIR", type=Path,
        help="output directory (created if missing); scene.json is always written",
    )
    parser.add_argument(
        "--format", action="append", default=[], metavar="NAME",
        help="also export NAME (repeatable or comma-separated), e.g. labels -> "
        "DIR/labels.npy (DIR/labels.npz, per frame, for a sequence); 'manhattan-mesh "
        "formats' lists them with their file names",
    )
    parser.add_argument(
        "--frame", choices=FRAMES, default=None,
        help="frame of exported geometry: the input's own (default; overlays the input), "
        "the Manhattan frame (z up), or the world frame of a posed sequence's poses (a "
        "sequence's own frame, and its default)",
    )
    parser.add_argument(
        "--include", choices=INCLUDES, default="both",
        help="export the room structure, the objects, or both (default)",
    )
    parser.add_argument(
        "--detail", choices=DETAILS, default=DETAILS[0],
        help="objects as their cuboids (default) or as detail meshes clipped to them",
    )
    parser.add_argument(
        "--no-mtl", action="store_true",
        help="obj: write scene.obj alone instead of scene.obj.zip with its MTL",
    )
    parser.add_argument(
        "--wall-thickness", type=float, default=DEFAULT_THICKNESS, metavar="M",
        help=f"thickness of wall solids and floor/ceiling slabs, m ({MIN_THICKNESS}-"
        f"{MAX_THICKNESS}, default {DEFAULT_THICKNESS})",
    )
    parser.add_argument(
        "--no-physics", action="store_true",
        help="usda/usdc/usdz: leave out the collision shapes and the physics scene",
    )
    parser.add_argument(
        "--map-resolution", type=float, default=DEFAULT_MAP_RESOLUTION, metavar="M",
        help=f"nav2/rosbag: occupancy map cell size, m ({MIN_MAP_RESOLUTION}-"
        f"{MAX_MAP_RESOLUTION}, default {DEFAULT_MAP_RESOLUTION})",
    )
    parser.add_argument(
        "--robot-height", type=float, nargs=2, metavar=("MIN", "MAX"),
        default=(DEFAULT_ROBOT_MIN_HEIGHT, DEFAULT_ROBOT_MAX_HEIGHT),
        help="nav2/rosbag: the robot's height band above the floor, m; what reaches into "
        f"it is an obstacle (default {DEFAULT_ROBOT_MIN_HEIGHT} {DEFAULT_ROBOT_MAX_HEIGHT})",
    )
    parser.add_argument(
        "--param", action="append", default=[], metavar="NAME=VALUE",
        help="set a pipeline parameter (repeatable), e.g. --param cell_size=0.04; "
        f"known: {', '.join(Parameters.names())}",
    )
    parser.add_argument(
        "-q", "--quiet", action="store_true",
        help="no progress or timings on stderr, only warnings and errors",
    )


def build_parser() -> argparse.ArgumentParser:
    """The ``manhattan-mesh`` argument parser."""
    parser = _Parser(
        prog=PROG,
        description="Depth maps and point clouds of rooms to watertight, labelled 3-D "
        "models under the Manhattan assumption.",
    )
    parser.add_argument("--version", action="version", version=f"%(prog)s {_version()}")
    commands = parser.add_subparsers(dest="command", required=True, metavar="COMMAND")

    reconstruct = commands.add_parser(
        "reconstruct",
        help="reconstruct a room from a depth map, a point cloud or a posed depth sequence",
        description="Read INPUT, find the Manhattan frame, floor, ceiling, walls and "
        "footprint, and write DIR/scene.json (plus any --format). A folder or a zip is a "
        "posed depth sequence (the 7-Scenes layout, frame-NNNNNN.depth.png + .pose.txt, or "
        "TUM RGB-D's, depth.txt + depth/ + groundtruth.txt), fused into one map in the world "
        "frame of its poses.",
    )
    reconstruct.add_argument(
        "input", metavar="INPUT",
        help="depth map or point cloud file, or a posed sequence: a folder or a zip")
    reconstruct.add_argument(
        "--intrinsics", metavar="FX,FY,CX,CY",
        help="pinhole intrinsics of a depth map, pixels (win over --camera's)",
    )
    reconstruct.add_argument(
        "--camera", metavar="PRESET",
        help="a camera preset: intrinsics, depth scale and encoding "
        "(see 'manhattan-mesh cameras')",
    )
    reconstruct.add_argument(
        "--depth-scale", type=float, metavar="S",
        help="raw depth units per metre: 1000 for millimetre PNGs, 5000 for TUM "
        "(default: the preset's, else 1000)",
    )
    reconstruct.add_argument(
        "--depth-encoding", metavar="ENC",
        help=f"how raw depth values encode distance: {_depth_encodings()} "
        "(default: the preset's for integer images, metres for float ones)",
    )
    reconstruct.add_argument(
        "--input-format", metavar="F",
        help="read INPUT as format F instead of guessing from its bytes and suffix "
        "(see 'manhattan-mesh formats')",
    )
    reconstruct.add_argument(
        "--gravity", metavar="X,Y,Z",
        help="a vector pointing up (against gravity) in the input frame, e.g. from an IMU",
    )
    _add_run_options(reconstruct)
    reconstruct.set_defaults(handler=_cmd_reconstruct)

    sample = commands.add_parser(
        "sample", help="reconstruct the built-in sample room",
        description=f"Generate the sample (a synthetic {SAMPLE_ROOM} room, "
        f"{SAMPLE_POINTS} points, seed {SAMPLE_SEED}; deterministic) and reconstruct it "
        "like 'reconstruct'.",
    )
    _add_run_options(sample)
    sample.set_defaults(handler=_cmd_sample)

    cameras = commands.add_parser("cameras", help="list the camera presets")
    cameras.set_defaults(handler=_cmd_cameras)
    formats = commands.add_parser("formats", help="list the input and export formats")
    formats.set_defaults(handler=_cmd_formats)

    serve = commands.add_parser(
        "serve", help="run the HTTP service",
        description="Run the HTTP service (FastAPI on uvicorn). Options win over the "
        "MANHATTAN_MESH_* environment variables; without API keys it binds to 127.0.0.1.",
    )
    serve.add_argument("--host", help="address to bind (default 127.0.0.1)")
    serve.add_argument("--port", type=int, help="port (default 8000; 0 picks a free one)")
    serve.add_argument("--workers", type=int, help="reconstructions at once (default 2)")
    serve.add_argument("--data-dir", type=Path, help="jobs' database and files "
                       "(default ./manhattan-mesh-data)")
    serve.add_argument("--log-level", default="info",
                       choices=("debug", "info", "warning", "error"))
    serve.set_defaults(handler=_cmd_serve)

    worker = commands.add_parser(
        "worker", help="run a Celery worker of the distributed service",
        description="Run a Celery worker (prefork, late acks, prefetch 1, time limits) that "
        "takes jobs from MANHATTAN_MESH_BROKER_URL and keeps them in "
        "MANHATTAN_MESH_DATABASE_URL; MANHATTAN_MESH_DATA_DIR must be storage the API "
        "processes share.",
    )
    worker.add_argument("--concurrency", type=int, default=None, metavar="N",
                        help="jobs at once (worker processes; default: MANHATTAN_MESH_WORKERS)")
    worker.add_argument("--data-dir", type=Path, help="the shared data folder")
    worker.add_argument("--log-level", default="info",
                        choices=("debug", "info", "warning", "error"))
    worker.set_defaults(handler=_cmd_worker)
    return parser


def _one_line(message: str) -> str:
    return " ".join(part.strip() for part in message.splitlines() if part.strip())


def main(argv: Sequence[str] | None = None) -> int:
    """Run the command line; returns the exit status (0 success, 2 user error)."""
    parser = build_parser()
    try:
        args = parser.parse_args(argv)
    except SystemExit as exc:  # --help, --version and usage errors
        if exc.code is None or isinstance(exc.code, int):
            return exc.code or 0
        return EXIT_USAGE

    handler: Callable[[argparse.Namespace], int] = args.handler
    # The service logs JSON lines of its own (service.observability).
    logs = (nullcontext() if args.command == "serve"
            else _logging_to_stderr(getattr(args, "quiet", False)))
    with logs:
        try:
            return handler(args)
        except ReconError as exc:
            message, status = str(exc), EXIT_USAGE
        except _CliFailure as exc:
            message, status = str(exc), exc.status
        except OSError as exc:  # the output directory, mostly
            where = f": {exc.filename}" if exc.filename else ""
            message, status = f"{exc.strerror or exc}{where}", EXIT_USAGE
        except KeyboardInterrupt:
            message, status = "interrupted", EXIT_INTERRUPTED
    print(f"{PROG}: error: {_one_line(message)}", file=sys.stderr)
    return status


if __name__ == "__main__":
    sys.exit(main())
