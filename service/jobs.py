"""The job layer: submit, get, list, delete and export, with no HTTP in it.

:class:`Jobs` is what the routers call; they only translate requests into
these calls and the errors below into problem documents. It works through
three small interfaces, so another deployment can swap any of them:

- a job store (:class:`JobStorage`: rows, the queue, leases;
  ``service.store.JobStore`` is SQLite),
- an artifact store (:class:`ArtifactStore`: a job's files;
  :class:`LocalArtifacts` keeps them under ``<data_dir>/jobs/<id>/``),
- an executor (:class:`Executor`: where uploads are decoded and jobs and
  exports run; :class:`EmbeddedExecutor` is this server's worker processes).
"""

from __future__ import annotations

import asyncio
import contextlib
import dataclasses
import hashlib
import json
import math
import re
import shutil
import threading
import time
from collections import defaultdict
from dataclasses import dataclass
from pathlib import Path
from typing import Any, BinaryIO, Protocol

import anyio

from manhattan_mesh.core.errors import InputTooLarge, InvalidInput
from manhattan_mesh.core.readers import SNIFF_BYTES, sniff_format
from manhattan_mesh.exporters.base import ExportOptions, file_name, media_type
from manhattan_mesh.exporters.registry import available_names, get_exporter
from manhattan_mesh.service import worker
from manhattan_mesh.service.runner import (
    ChildFailed,
    Decoders,
    DecodersBusy,
    Dispatcher,
    SlotsBusy,
    job_limits,
)
from manhattan_mesh.service.settings import Settings
from manhattan_mesh.service.store import IdempotencyConflict, JobRecord

#: How often a request waiting for its job (``Prefer: wait``) looks at it, s, when no
#: finish of this process wakes it first.
WAIT_POLL_S = 0.5
#: Longest an export waits for a free worker process (exports go ahead of queued jobs), s.
EXPORT_SLOT_WAIT = 30.0
_COPY_CHUNK = 1 << 20


# --- what can go wrong (the routers give each its status) -------------------------------


class JobNotFound(Exception):
    """No such job for this caller (404)."""

    def __init__(self, job_id: str) -> None:
        super().__init__(job_id)
        self.job_id = job_id


class JobNotReady(Exception):
    """An export of a job that has not succeeded (409); ``record`` says how it stands."""

    def __init__(self, record: JobRecord) -> None:
        super().__init__(record.id)
        self.record = record


class Busy(Exception):
    """The service cannot take this now (503); retry after ``retry_after`` s."""

    def __init__(self, code: str, title: str, detail: str, retry_after: int) -> None:
        super().__init__(detail)
        self.code, self.title, self.detail, self.retry_after = code, title, detail, retry_after


class KeyReused(Exception):
    """An Idempotency-Key sent again with another upload or other parameters (422)."""

    def __init__(self, key: str, existing: str) -> None:
        super().__init__(key)
        self.key, self.existing = key, existing


class Refused(Exception):
    """An upload a child refused: its problem document (4xx) as the child made it."""

    def __init__(self, document: dict[str, Any]) -> None:
        super().__init__(document.get("detail", ""))
        self.document = document


# --- the three interfaces ----------------------------------------------------------------


class JobStorage(Protocol):
    """Rows of jobs (``service.store.JobStore``)."""

    def create(self, record: JobRecord) -> tuple[JobRecord, bool]: ...
    def get(self, job_id: str, owner: str | None = None) -> JobRecord | None: ...
    def get_by_key(self, owner: str, idempotency_key: str) -> JobRecord | None: ...
    def list(self, owner: str, limit: int, after: int = 0) -> list[JobRecord]: ...
    def count(self, owner: str) -> int: ...
    def counts(self) -> dict[str, int]: ...
    def delete(self, job_id: str) -> None: ...
    @staticmethod
    def new_id() -> str: ...


class ArtifactStore(Protocol):
    """The files of jobs: an upload, the result, the exports."""

    def job_dir(self, job_id: str) -> Path: ...
    def create(self, job_id: str) -> Path: ...
    def remove(self, job_id: str) -> None: ...
    def save_upload(self, job_id: str, source: BinaryIO, name: str, max_bytes: int
                    ) -> tuple[Path, int, str]: ...
    def scene_path(self, job_id: str) -> Path: ...
    def export_path(self, job_id: str, stem: str, suffix: str) -> Path: ...


class Executor(Protocol):
    """Where uploads are decoded and jobs and exports run."""

    def start(self) -> None: ...
    def stop(self) -> None: ...
    @property
    def alive(self) -> bool: ...
    def checks(self) -> dict[str, str]: ...
    def decode(self, path: Path, request: dict[str, Any], limits: dict[str, int],
               name: str) -> str: ...
    def queued(self, job_id: str) -> None: ...
    def cancel(self, job_id: str) -> None: ...
    def export(self, job_dir: Path, exporter: str, options: dict[str, Any], out: Path,
               time_limit: float) -> None: ...


# --- the embedded implementations ----------------------------------------------------------


def _suffix(name: str) -> str:
    suffix = Path(name).suffix.lower()
    return suffix if re.fullmatch(r"\.[a-z0-9]{1,8}", suffix) else ""


class LocalArtifacts:
    """A folder per job under ``<data_dir>/jobs``: ``input<suffix>``, the result, ``exports/``."""

    def __init__(self, jobs_dir: Path) -> None:
        self.jobs_dir = Path(jobs_dir)

    def job_dir(self, job_id: str) -> Path:
        return self.jobs_dir / job_id

    def create(self, job_id: str) -> Path:
        folder = self.job_dir(job_id)
        folder.mkdir(parents=True)
        return folder

    def remove(self, job_id: str) -> None:
        shutil.rmtree(self.job_dir(job_id), ignore_errors=True)

    def save_upload(self, job_id: str, source: BinaryIO, name: str, max_bytes: int
                    ) -> tuple[Path, int, str]:
        """Copy the upload into the job's folder: its path, size and SHA-256 (hex).

        Raises InputTooLarge past ``max_bytes`` and InvalidInput for an empty file.
        """
        target = self.job_dir(job_id) / f"input{_suffix(name)}"
        digest = hashlib.sha256()
        size = 0
        source.seek(0)
        with open(target, "wb") as out:
            while chunk := source.read(_COPY_CHUNK):
                size += len(chunk)
                if size > max_bytes:
                    raise InputTooLarge(
                        f"the uploaded file holds more than {max_bytes} bytes; the limit is "
                        f"{max_bytes} bytes (MANHATTAN_MESH_MAX_UPLOAD_BYTES)")
                digest.update(chunk)
                out.write(chunk)
        if size == 0:
            raise InvalidInput("the uploaded file is empty; expected a depth map or a point cloud")
        return target, size, digest.hexdigest()

    def scene_path(self, job_id: str) -> Path:
        return self.job_dir(job_id) / worker.SCENE_FILE

    def export_path(self, job_id: str, stem: str, suffix: str) -> Path:
        folder = self.job_dir(job_id) / worker.EXPORTS_DIR
        folder.mkdir(exist_ok=True)
        return folder / f"{stem}{suffix}"


class LocalWork:
    """What every executor does on its own host: decode uploads, make exports.

    ``decoders`` bound the decoding children; ``slots`` (a dispatcher) the
    export children, which go ahead of its queued jobs.
    """

    def __init__(self, decoders: Decoders, slots: Dispatcher) -> None:
        self.decoders = decoders
        self.slots = slots

    def decode(self, path: Path, request: dict[str, Any], limits: dict[str, int],
               name: str) -> str:
        try:
            return self.decoders.check(str(path), request, limits, name)
        except ChildFailed as exc:
            raise Refused(exc.problem) from None
        except DecodersBusy as exc:
            raise Busy("decoders_busy", "Busy decoding", f"{exc}; retry in about 1 s",
                       1) from None

    def export(self, job_dir: Path, exporter: str, options: dict[str, Any], out: Path,
               time_limit: float) -> None:
        try:
            self.slots.call(worker.run_export, (str(job_dir), exporter, options, str(out)),
                            time_limit, f"the {exporter} export", wait=EXPORT_SLOT_WAIT)
        except ChildFailed as exc:
            raise Refused(exc.problem) from None
        except SlotsBusy as exc:
            raise Busy("workers_busy", "Workers busy",
                       f"the export could not start: {exc}; retry in about 5 s", 5) from None


class EmbeddedExecutor(LocalWork):
    """This server's worker processes: the dispatcher runs jobs and exports in its slots."""

    def __init__(self, dispatcher: Dispatcher, decoders: Decoders) -> None:
        super().__init__(decoders, dispatcher)
        self.dispatcher = dispatcher

    def start(self) -> None:
        self.dispatcher.start()

    def stop(self) -> None:
        self.dispatcher.stop()

    @property
    def alive(self) -> bool:
        return self.dispatcher.alive

    def checks(self) -> dict[str, str]:
        """Readiness: the dispatcher runs."""
        return {"dispatcher": "ok" if self.alive else "not running"}

    def queued(self, job_id: str) -> None:
        self.dispatcher.notify()

    def cancel(self, job_id: str) -> None:
        self.dispatcher.cancel(job_id)


# --- the layer -------------------------------------------------------------------------------


@dataclass(frozen=True, slots=True)
class ExportFile:
    """An export on disk, ready to send."""

    path: Path
    etag: str  # quoted, strong
    media_type: str
    download_name: str
    cache: str  # "hit" or "miss"


@dataclass(frozen=True, slots=True)
class Page:
    """A page of a caller's jobs; ``next_cursor`` is None on the last."""

    records: list[JobRecord]
    total: int
    next_cursor: int | None


class Jobs:
    """Submit, get, list, delete and export jobs."""

    def __init__(self, settings: Settings, store: JobStorage, artifacts: ArtifactStore,
                 executor: Executor) -> None:
        self.settings = settings
        self.store = store
        self.artifacts = artifacts
        self.executor = executor
        #: Uploads are queued one at a time, so the queue's bound holds exactly.
        self._accept_lock = threading.Lock()
        #: Requests waiting for a job to finish (``Prefer: wait``): woken by finish().
        self._waiters: set[tuple[asyncio.AbstractEventLoop, asyncio.Event]] = set()
        self._export_locks: defaultdict[str, threading.Lock] = defaultdict(threading.Lock)
        self._locks_guard = threading.Lock()

    # --- submit ------------------------------------------------------------------------

    def check_queue(self, caller: str, idempotency_key: str | None) -> None:
        """Busy when the queue is full (before an upload's body is read), unless the
        upload replays an earlier one."""
        queued = self.store.counts()["queued"]
        if queued < self.settings.queue_size:
            return
        if idempotency_key and self.store.get_by_key(caller, idempotency_key) is not None:
            return
        raise self._queue_full(queued)

    def _queue_full(self, queued: int) -> Busy:
        size, workers = self.settings.queue_size, self.settings.workers
        retry = max(1, math.ceil(queued / max(workers, 1)))
        return Busy("queue_full", "Queue full",
                    f"{queued} jobs are waiting (the limit is {size}); retry in about {retry} s",
                    retry)

    def submit(self, caller: str, source: BinaryIO, name: str, job_request: dict[str, Any],
               idempotency_key: str | None, request_id: str) -> tuple[JobRecord, bool]:
        """Save, decode (to check) and queue an upload: the job, and whether it is new.

        ``job_request`` is the parsed form (``service.forms``). Raises Refused
        (the file's 4xx), Busy, KeyReused, or the ReconError of a bad upload.
        """
        if idempotency_key is not None and len(idempotency_key) > 255:
            raise InvalidInput("Idempotency-Key must be at most 255 characters")
        settings = self.settings
        job_id = self.store.new_id()
        self.artifacts.create(job_id)
        try:
            path, size, digest = self.artifacts.save_upload(job_id, source, name,
                                                            settings.max_upload_bytes)
            limits = job_limits(settings.max_upload_bytes, settings.max_points,
                                settings.max_pixels, settings.max_sequence_frames)
            # Decoded and checked by the executor (a child process): never in this one.
            kind = self.executor.decode(path, job_request, limits, name)
            with open(path, "rb") as head:  # the signature only, not the whole upload again
                sniffed = sniff_format(head.read(SNIFF_BYTES), name)
            fmt = (job_request["read"].get("input_format")
                   or ("zip" if kind == "sequence" else sniffed) or "unknown")
            request_hash = hashlib.sha256(
                (digest + json.dumps(job_request, sort_keys=True)).encode()).hexdigest()
            # The request id goes with the job, so the worker's log lines carry it (after
            # hashing: a retry has another request id but is the same request).
            record = JobRecord(
                id=job_id, owner=caller, status="queued", created_at=time.time(),
                input_name=name, input_format=str(fmt), input_kind=kind, input_bytes=size,
                request={**job_request, "request_id": request_id}, request_hash=request_hash,
                idempotency_key=idempotency_key,
            )
            with self._accept_lock:
                # Checked again here, one upload at a time: the queue's bound is exact.
                queued = self.store.counts()["queued"]
                replay = idempotency_key is not None and self.store.get_by_key(
                    caller, idempotency_key) is not None
                if queued >= settings.queue_size and not replay:
                    raise self._queue_full(queued)
                try:
                    stored, created = self.store.create(record)
                except IdempotencyConflict as exc:
                    raise KeyReused(str(idempotency_key), exc.existing.id) from None
        except BaseException:
            self.artifacts.remove(job_id)
            raise
        if created:
            self.executor.queued(stored.id)
        else:
            self.artifacts.remove(job_id)
        return stored, created

    # --- read, list, delete ------------------------------------------------------------

    def get(self, caller: str, job_id: str) -> JobRecord:
        record = self.store.get(job_id, caller)
        if record is None:
            raise JobNotFound(job_id)
        return record

    def find(self, job_id: str) -> JobRecord | None:
        """The job whoever owns it (the upload's own wait loop)."""
        return self.store.get(job_id)

    async def wait(self, record: JobRecord, seconds: float) -> JobRecord:
        """The job once done, or as it stands after ``seconds``.

        Woken when a job of this process finishes (:meth:`finish`), and looks
        every :data:`WAIT_POLL_S` s for jobs that finish elsewhere (another
        API process's worker, a Celery worker), instead of asking the
        database many times a second for every waiting request.
        """
        loop = asyncio.get_running_loop()
        woken = asyncio.Event()
        entry = (loop, woken)
        deadline = time.monotonic() + seconds
        with self._locks_guard:
            self._waiters.add(entry)
        try:
            while not record.done and (left := deadline - time.monotonic()) > 0:
                woken.clear()
                with contextlib.suppress(TimeoutError):
                    await asyncio.wait_for(woken.wait(), min(WAIT_POLL_S, left))
                fresh = await anyio.to_thread.run_sync(self.find, record.id)
                if fresh is None:  # deleted meanwhile
                    break
                record = fresh
            return record
        finally:
            with self._locks_guard:
                self._waiters.discard(entry)

    def finish(self, *_: Any) -> None:
        """A job of this process finished: the waiting requests look again."""
        with self._locks_guard:
            waiters = list(self._waiters)
        for loop, woken in waiters:
            with contextlib.suppress(RuntimeError):  # a loop closed meanwhile
                loop.call_soon_threadsafe(woken.set)

    def page(self, caller: str, limit: int, cursor: int) -> Page:
        records = self.store.list(caller, limit + 1, cursor)
        more = len(records) > limit
        records = records[:limit]
        return Page(records, self.store.count(caller), records[-1].seq if more else None)

    def delete(self, caller: str, job_id: str) -> None:
        """The job, its upload and its exports are gone; a running one is stopped first."""
        self.get(caller, job_id)
        self.executor.cancel(job_id)
        self.store.delete(job_id)
        self.artifacts.remove(job_id)

    def scene_path(self, record: JobRecord) -> Path:
        return self.artifacts.scene_path(record.id)

    @staticmethod
    def formats() -> list[str]:
        return list(available_names())

    # --- export ------------------------------------------------------------------------

    def export(self, caller: str, job_id: str, format: str, options: ExportOptions
               ) -> ExportFile:
        """The export in ``format`` with ``options``, made once per option set and kept.

        Raises JobNotFound, UnknownExporter (404 listing the formats),
        JobNotReady, Busy or Refused (the export's own problem).
        """
        record = self.get(caller, job_id)
        exporter = get_exporter(format)
        if record.status != "succeeded":
            raise JobNotReady(record)
        key = json.dumps(dataclasses.asdict(options), sort_keys=True)
        digest = hashlib.sha256(f"{exporter.name}{key}".encode()).hexdigest()[:16]
        download = file_name(exporter, options)
        path = self.artifacts.export_path(job_id, f"{exporter.name}-{digest}",
                                          Path(download).suffix)
        tag_file = path.with_suffix(path.suffix + ".etag")
        cache = "hit"
        with self._export_lock(str(path)):
            if not path.exists():
                cache = "miss"
                self.executor.export(self.artifacts.job_dir(job_id), exporter.name,
                                     json.loads(key), path, self.settings.export_time_limit)
                tag_file.unlink(missing_ok=True)
            if not tag_file.exists():  # a new export, or a tag file lost
                tag_file.write_text(hashlib.sha256(path.read_bytes()).hexdigest()[:32])
        return ExportFile(path, '"' + tag_file.read_text().strip() + '"',
                          media_type(exporter, options), download, cache)

    def _export_lock(self, key: str) -> threading.Lock:
        with self._locks_guard:
            return self._export_locks[key]


def etag_matches(etag: str, if_none_match: str) -> bool:
    """RFC 9110 13.1.2: ``*``, or any listed tag equal by the weak comparison."""
    tags = [t.strip() for t in if_none_match.split(",")]
    return "*" in tags or etag in [t.removeprefix("W/") for t in tags]
