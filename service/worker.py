"""What runs in the worker processes: a reconstruction, or an export.

These functions run in a child process (``service.runner``), never in the
server: a crash or a runaway input takes down only the child. Each one opens
its own database connection and writes its results as files in the job's
folder, replacing them atomically.

A child is a fresh process of the forkserver, with no logging set up: each
entry point first sends its log records, and Python's warnings, to stderr as
the server's JSON lines (:func:`configure_child_logging`), so nothing a
worker writes breaks the structured log.
"""

from __future__ import annotations

import contextlib
import ctypes
import functools
import json
import logging
import multiprocessing
import os
import resource
import signal
import threading
import time
from collections.abc import Iterator
from dataclasses import replace
from pathlib import Path
from typing import TYPE_CHECKING, Any

import numpy as np

from manhattan_mesh.core.contract import scene_from_dict, scene_to_json
from manhattan_mesh.core.errors import InputTooLarge, ReconError
from manhattan_mesh.core.readers import ReadLimits, read_input, read_sequence
from manhattan_mesh.core.readers.sequence import is_zip
from manhattan_mesh.core.scene import Reconstruction
from manhattan_mesh.service.observability import configure_logging, request_id_var
from manhattan_mesh.service.problems import problem, problem_of
from manhattan_mesh.service.store import SqlJobStore, open_store

if TYPE_CHECKING:
    from manhattan_mesh.core.inputs import DepthFrame, PointCloud
    from manhattan_mesh.core.sequence import DepthSequence

logger = logging.getLogger(__name__)

#: Least level a worker logs: its warnings and errors (the server logs each job's life).
CHILD_LOG_LEVEL = "warning"

SCENE_FILE = "scene.json"
RESULT_FILE = "result.npz"
#: A posed sequence's labels per frame: ``names`` (the frames in order) and ``frame_<k>``.
FRAME_LABELS_FILE = "frame_labels.npz"
EXPORTS_DIR = "exports"


def configure_child_logging() -> None:
    """JSON log lines on stderr in a worker process, warnings included.

    Called in the server's own process (a test calling a worker function),
    it leaves that process's logging alone.
    """
    if multiprocessing.parent_process() is None:
        return
    configure_logging(CHILD_LOG_LEVEL)
    logging.captureWarnings(True)


#: ``prctl`` option: a signal for this process when its parent dies (linux/prctl.h).
_PR_SET_PDEATHSIG = 1


def hold_on(line: Any) -> None:
    """In a child: die (SIGKILL) as soon as the server that started it is gone.

    Two ways, as either alone can miss: the kernel's parent-death signal (the
    parent is the forkserver, which exits when the server does), and a thread
    that waits for the lifeline's end of file.
    """
    if multiprocessing.parent_process() is None:
        return  # a test calling a child's function in its own process
    try:
        libc = ctypes.CDLL(None, use_errno=True)
        libc.prctl(_PR_SET_PDEATHSIG, signal.SIGKILL, 0, 0, 0)
    except (OSError, AttributeError):  # not Linux: the lifeline alone
        pass
    if line is None:
        return

    def watch() -> None:
        try:
            line.poll(None)  # returns at end of file: the server closed it by dying
        except (OSError, EOFError):
            pass
        os.kill(os.getpid(), signal.SIGKILL)

    threading.Thread(target=watch, name="lifeline", daemon=True).start()


def input_path(job_dir: Path) -> Path:
    """The upload of a job (``input`` plus the uploaded file's suffix)."""
    found = sorted(job_dir.glob("input*"))
    if not found:
        raise FileNotFoundError(f"the job's upload is missing from {job_dir}")
    return found[0]


def read_request(path: Path, request: dict[str, Any],
                 limits: ReadLimits) -> DepthFrame | PointCloud | DepthSequence:
    """The upload read as the request says (format, intrinsics, camera, depth options).

    A zip (without an ``input_format`` saying otherwise) is a posed depth sequence
    (``core.readers.read_sequence``): a 415 when it holds no sequence's layout.
    """
    read = request.get("read", {})
    name = request.get("input_name") or path.name
    if read.get("input_format") is None:
        with open(path, "rb") as head:
            zipped = is_zip(head.read(4))
        if zipped:
            return read_sequence(
                path, name=name, intrinsics=read.get("intrinsics"), camera=read.get("camera"),
                depth_scale=read.get("depth_scale"), depth_encoding=read.get("depth_encoding"),
                limits=limits)
    return read_input(
        path,
        name=name,
        input_format=read.get("input_format"),
        intrinsics=read.get("intrinsics"),
        camera=read.get("camera"),
        depth_scale=read.get("depth_scale"),
        depth_encoding=read.get("depth_encoding"),
        limits=limits,
    )


def limit_memory(extra_bytes: int) -> None:
    """Cap this process's address space at what it uses now plus ``extra_bytes``.

    A child of the forkserver starts with the preloaded libraries mapped, so
    the cap is relative to that; an allocation past it is a MemoryError.
    """
    with open("/proc/self/statm", encoding="ascii") as statm:
        used = int(statm.read().split()[0]) * resource.getpagesize()
    _, hard = resource.getrlimit(resource.RLIMIT_AS)
    cap = used + extra_bytes
    if hard != resource.RLIM_INFINITY:
        cap = min(cap, hard)
    resource.setrlimit(resource.RLIMIT_AS, (cap, hard))


def check_upload(path: str, request: dict[str, Any], limits: dict[str, int],
                 memory_bytes: int) -> str:
    """Decode an upload and make a reconstruction's first checks; ``"depth"``, ``"points"``
    or ``"sequence"``.

    Runs in a child process (``service.runner.Decoders``) with its memory
    capped at ``memory_bytes`` more than it starts with. Raises ReconError
    (a 4xx) for a file that cannot be reconstructed: unreadable, too large,
    too few valid samples, no extent, one constant depth. A posed sequence
    has its layout, every pose and every frame's header checked, and its
    first frame decoded (intrinsics, depth scale and encoding fit it).
    """
    from manhattan_mesh.core.inputs import DepthFrame
    from manhattan_mesh.core.params import Parameters
    from manhattan_mesh.core.pipeline.preprocess import check_input
    from manhattan_mesh.core.sequence import DepthSequence

    configure_child_logging()
    if multiprocessing.parent_process() is not None:
        limit_memory(memory_bytes)
    try:
        data = read_request(Path(path), request, ReadLimits(**limits))
        if isinstance(data, DepthSequence):
            data.frames[0].load()
            return "sequence"
        check_input(data, Parameters.from_mapping(request.get("params", {})))
    except MemoryError:
        raise InputTooLarge(
            f"decoding {request.get('input_name') or Path(path).name} needed more than "
            f"{memory_bytes} bytes of memory (MANHATTAN_MESH_DECODE_MEMORY_BYTES); expected "
            "a file whose declared sizes fit its bytes"
        ) from None
    return "depth" if isinstance(data, DepthFrame) else "points"


def _write_atomically(path: Path, data: bytes) -> None:
    tmp = path.with_name(f".{path.name}.{os.getpid()}.tmp")
    tmp.write_bytes(data)
    os.replace(tmp, path)


def save_result(job_dir: Path, result: Reconstruction) -> None:
    """``scene.json`` and ``result.npz`` of a finished reconstruction (and a sequence's
    ``frame_labels.npz``); the scene last, as it marks the result complete."""
    arrays = job_dir / RESULT_FILE
    tmp = job_dir / f".{RESULT_FILE}.{os.getpid()}.tmp.npz"
    np.savez(tmp, labels=result.labels, element_index=result.element_index,
             points_input=result.points_input)
    os.replace(tmp, arrays)
    if result.frame_labels is not None:
        frames = job_dir / FRAME_LABELS_FILE
        tmp = job_dir / f".{FRAME_LABELS_FILE}.{os.getpid()}.tmp.npz"
        # Frame names are data, not keywords: stored in order beside numbered arrays.
        stored: dict[str, Any] = {f"frame_{k}": codes
                                  for k, codes in enumerate(result.frame_labels.values())}
        np.savez_compressed(tmp, names=np.array(list(result.frame_labels), dtype=str), **stored)
        os.replace(tmp, frames)
    _write_atomically(job_dir / SCENE_FILE, scene_to_json(result.scene))


def load_result(job_dir: Path) -> Reconstruction:
    """The reconstruction saved by :func:`save_result` (the scene at contract precision)."""
    scene = scene_from_dict(json.loads((job_dir / SCENE_FILE).read_text("utf-8")))
    frame_labels = None
    if (job_dir / FRAME_LABELS_FILE).exists():
        with np.load(job_dir / FRAME_LABELS_FILE, allow_pickle=False) as frames:
            frame_labels = {str(name): frames[f"frame_{k}"]
                            for k, name in enumerate(frames["names"])}
    with np.load(job_dir / RESULT_FILE, allow_pickle=False) as arrays:
        return Reconstruction(scene, arrays["labels"], arrays["element_index"],
                              arrays["points_input"], frame_labels)


@functools.lru_cache(maxsize=4)
def process_store(database: str, data_dir: str) -> SqlJobStore:
    """This process's store at ``database`` (a Celery worker runs many jobs: its
    connections are kept between them)."""
    return open_store(database, Path(data_dir))


def run_job(database: str, data_dir: str, job_id: str, limits: dict[str, int],
            token: str | None = None, lifeline: Any = None,
            time_limit_s: float | None = None) -> None:
    """Reconstruct job ``job_id``: read its upload, run the pipeline, save, mark it done.

    ``token`` is the job's lease: the result is recorded only while the job is
    still under it. ``lifeline`` is the server's (``service.runner.hold_on``).
    With ``time_limit_s`` the work (read, reconstruct, save) is stopped at that
    limit and the job failed with ``time_limit`` (a Celery worker; the embedded
    dispatcher stops its child itself).
    """
    from manhattan_mesh.core.params import Parameters
    from manhattan_mesh.core.pipeline import reconstruct
    from manhattan_mesh.core.sequence import DepthSequence

    hold_on(lifeline)
    configure_child_logging()
    store = process_store(database, data_dir)
    record = store.get(job_id)
    if record is None:  # deleted meanwhile
        return
    request_id_var.set(str(record.request.get("request_id", "-")))
    job_dir = store.job_dir(job_id)
    timings: dict[str, float] = {}
    started = time.perf_counter()
    try:
        with time_limit(time_limit_s) if time_limit_s else contextlib.nullcontext():
            store.set_progress(job_id, "reading", 0.01)
            data = read_request(input_path(job_dir), record.request, ReadLimits(**limits))
            timings["read_ms"] = round(1000 * (time.perf_counter() - started), 2)
            params = Parameters.from_mapping(record.request.get("params", {}))
            gravity = record.request.get("gravity")

            def progress(stage: str, fraction: float) -> None:
                store.set_progress(job_id, stage, 0.05 + 0.9 * fraction)

            t0 = time.perf_counter()
            if isinstance(data, DepthSequence):
                # Fused in the world frame of its poses; gravity is a world vector.
                from manhattan_mesh.core.fusion import reconstruct_sequence

                fused = reconstruct_sequence(data, params, gravity=gravity, progress=progress)
                result = replace(fused.reconstruction, frame_labels=fused.frame_labels)
            else:
                result = reconstruct(data, params, gravity=gravity, progress=progress)
            timings["reconstruct_ms"] = round(1000 * (time.perf_counter() - t0), 2)
            store.set_progress(job_id, "saving", 0.97)
            t0 = time.perf_counter()
            save_result(job_dir, result)
            timings["save_ms"] = round(1000 * (time.perf_counter() - t0), 2)
            timings["total_ms"] = round(1000 * (time.perf_counter() - started), 2)
        if not store.succeed(job_id, timings, token):
            logger.warning("job %s was finished elsewhere or deleted; its result is dropped",
                           job_id)
    except Exception as exc:  # every failure is reported on the job, never lost
        if isinstance(exc, ReconError):  # the input's fault, said in the job's problem
            logger.warning("job %s failed: %s", job_id, exc)
        else:
            logger.exception("job %s failed", job_id)
        timings["total_ms"] = round(1000 * (time.perf_counter() - started), 2)
        document = problem_of(exc)
        if isinstance(exc, JobTimeLimit):
            document = problem(504, "time_limit", "Time limit exceeded",
                               f"the reconstruction took longer than {exc.seconds:g} s and was "
                               f"stopped after {timings['total_ms'] / 1000:.1f} s")
        elif type(exc).__name__ == "SoftTimeLimitExceeded":  # Celery's own (the backstop)
            document = problem(504, "time_limit", "Time limit exceeded",
                               f"the reconstruction took longer than its time limit and was "
                               f"stopped after {timings['total_ms'] / 1000:.0f} s")
        store.fail(job_id, document, timings, token)


class JobTimeLimit(Exception):
    """Raised in a job's thread when it runs past its time limit (:func:`time_limit`)."""

    def __init__(self, seconds: float) -> None:
        super().__init__(f"the job ran past its time limit of {seconds:g} s")
        self.seconds = seconds


@contextlib.contextmanager
def time_limit(seconds: float) -> Iterator[None]:
    """Raise :class:`JobTimeLimit` in this (the main) thread once ``seconds`` have passed.

    A real-time interval timer, so it is as exact as the interpreter allows (the
    exception comes at the next Python instruction after a long native call);
    Celery's own soft limit is timed by its pool's parent about once a second.
    """
    def fire(signum: int, frame: Any) -> None:
        raise JobTimeLimit(seconds)

    previous = signal.signal(signal.SIGALRM, fire)
    signal.setitimer(signal.ITIMER_REAL, seconds)
    try:
        yield
    finally:
        signal.setitimer(signal.ITIMER_REAL, 0)
        signal.signal(signal.SIGALRM, previous)


def run_export(job_dir: str, name: str, options: dict[str, Any], out_path: str) -> int:
    """Write export ``name`` of a finished job to ``out_path``; its size in bytes."""
    from manhattan_mesh.exporters.base import ExportOptions, render
    from manhattan_mesh.exporters.registry import get_exporter

    configure_child_logging()
    data = render(get_exporter(name), load_result(Path(job_dir)), ExportOptions(**options))
    _write_atomically(Path(out_path), data)
    return len(data)
