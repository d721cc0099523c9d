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

import json
import logging
import multiprocessing
import os
import time
from pathlib import Path
from typing import Any

import numpy as np

from core.contract import scene_from_dict, scene_to_json
from core.errors import ReconError
from core.readers import ReadLimits, read_input
from core.scene import Reconstruction
from service.observability import configure_logging, request_id_var
from service.problems import problem_of
from service.store import JobStore

logger = logging.getLogger(__name__)

#: Least level a worker logs: its warnings and errors (the server logs each job's life).
CHILD_LOG_LEVEL = "warning"

SCENE_FILE = "scene.json"
RESULT_FILE = "result.npz"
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


def input_path(job_dir: Path) -> Path:
    """The upload of a job (``input`` plus the uploaded file's suffix)."""
    found = sorted(job_dir.glob("input*"))
    if not found:
        raise FileNotFoundError(f"the job's upload is missing from {job_dir}")
    return found[0]


def read_request(path: Path, request: dict[str, Any], limits: ReadLimits) -> Any:
    """The upload read as the request says (format, intrinsics, camera, depth options)."""
    read = request.get("read", {})
    return read_input(
        path,
        name=request.get("input_name") or path.name,
        input_format=read.get("input_format"),
        intrinsics=read.get("intrinsics"),
        camera=read.get("camera"),
        depth_scale=read.get("depth_scale"),
        depth_encoding=read.get("depth_encoding"),
        limits=limits,
    )


def _write_atomically(path: Path, data: bytes) -> None:
    tmp = path.with_name(f".{path.name}.{os.getpid()}.tmp")
    tmp.write_bytes(data)
    os.replace(tmp, path)


def save_result(job_dir: Path, result: Reconstruction) -> None:
    """``scene.json`` and ``result.npz`` of a finished reconstruction."""
    arrays = job_dir / RESULT_FILE
    tmp = job_dir / f".{RESULT_FILE}.{os.getpid()}.tmp.npz"
    np.savez(tmp, labels=result.labels, element_index=result.element_index,
             points_input=result.points_input)
    os.replace(tmp, arrays)
    _write_atomically(job_dir / SCENE_FILE, scene_to_json(result.scene))


def load_result(job_dir: Path) -> Reconstruction:
    """The reconstruction saved by :func:`save_result` (the scene at contract precision)."""
    scene = scene_from_dict(json.loads((job_dir / SCENE_FILE).read_text("utf-8")))
    with np.load(job_dir / RESULT_FILE, allow_pickle=False) as arrays:
        return Reconstruction(scene, arrays["labels"], arrays["element_index"],
                              arrays["points_input"])


def run_job(database: str, data_dir: str, job_id: str, limits: dict[str, int]) -> None:
    """Reconstruct job ``job_id``: read its upload, run the pipeline, save, mark it done."""
    from core.params import Parameters
    from core.pipeline import reconstruct

    configure_child_logging()
    store = JobStore(Path(database), Path(data_dir))
    record = store.get(job_id)
    if record is None:  # deleted meanwhile
        return
    request_id_var.set(str(record.request.get("request_id", "-")))
    job_dir = store.job_dir(job_id)
    timings: dict[str, float] = {}
    started = time.perf_counter()
    try:
        store.set_progress(job_id, "reading", 0.01)
        data = read_request(input_path(job_dir), record.request, ReadLimits(**limits))
        timings["read_ms"] = round(1000 * (time.perf_counter() - started), 2)
        params = Parameters.from_mapping(record.request.get("params", {}))
        gravity = record.request.get("gravity")

        def progress(stage: str, fraction: float) -> None:
            store.set_progress(job_id, stage, 0.05 + 0.9 * fraction)

        t0 = time.perf_counter()
        result = reconstruct(data, params, gravity=gravity, progress=progress)
        timings["reconstruct_ms"] = round(1000 * (time.perf_counter() - t0), 2)
        store.set_progress(job_id, "saving", 0.97)
        t0 = time.perf_counter()
        save_result(job_dir, result)
        timings["save_ms"] = round(1000 * (time.perf_counter() - t0), 2)
        timings["total_ms"] = round(1000 * (time.perf_counter() - started), 2)
        store.succeed(job_id, timings)
    except Exception as exc:  # every failure is reported on the job, never lost
        if isinstance(exc, ReconError):  # the input's fault, said in the job's problem
            logger.warning("job %s failed: %s", job_id, exc)
        else:
            logger.exception("job %s failed", job_id)
        timings["total_ms"] = round(1000 * (time.perf_counter() - started), 2)
        store.fail(job_id, problem_of(exc), timings)


def run_export(job_dir: str, name: str, options: dict[str, Any], out_path: str) -> int:
    """Write export ``name`` of a finished job to ``out_path``; its size in bytes."""
    from exporters.base import ExportOptions, render
    from exporters.registry import get_exporter

    configure_child_logging()
    data = render(get_exporter(name), load_result(Path(job_dir)), ExportOptions(**options))
    _write_atomically(Path(out_path), data)
    return len(data)
