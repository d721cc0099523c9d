"""Worker processes: the job dispatcher, and one-off calls (exports) in a child.

Processes come from a ``forkserver`` that has imported the core once, so a
child starts in tens of milliseconds, with no threads inherited from the
server. A child that crashes (a segfault in a native library) or outlives
its time limit is killed; its job is failed with a problem document and the
server goes on.

:class:`Dispatcher` is a thread in the server: it claims queued jobs from
the store while a process slot is free, starts :func:`service.worker.run_job`
for each, renews their leases while they live, and watches them. Exports
take the same slots (:meth:`Dispatcher.call`), ahead of queued jobs.

Every child holds the read end of a pipe whose write end only the server
holds (the lifeline), and asks the kernel to kill it when its parent dies:
when the server dies, however it dies, its children die with it, and their
jobs' leases run out, so a restarted service runs them again, once.
"""

from __future__ import annotations

import logging
import multiprocessing
import multiprocessing.connection
import signal
import threading
import time
from collections.abc import Callable
from dataclasses import dataclass
from multiprocessing.context import BaseContext
from multiprocessing.process import BaseProcess
from typing import Any

from manhattan_mesh.service import worker
from manhattan_mesh.service.problems import problem, problem_of
from manhattan_mesh.service.store import SqlJobStore, StoreUnavailable
from manhattan_mesh.service.threads import limit_threads

logger = logging.getLogger(__name__)

#: Modules the forkserver imports once, so every child starts warm.
PRELOAD = [
    "numpy", "scipy.spatial", "scipy.ndimage",
    *(f"manhattan_mesh.core.{m}" for m in ("pipeline", "pipeline.warm", "readers", "solids")),
    *(f"manhattan_mesh.exporters.{m}"
      for m in ("registry", "gltf", "usd", "obj", "ply", "labels", "json", "floorplan",
                "floorplan_png", "preview")),
    "manhattan_mesh.service.worker",
]

_CONTEXT: BaseContext | None = None
_CONTEXT_LOCK = threading.Lock()


def context() -> BaseContext:
    """The multiprocessing context of every worker (forkserver, preloaded)."""
    global _CONTEXT
    with _CONTEXT_LOCK:
        if _CONTEXT is None:
            limit_threads()  # before the forkserver (and its numpy) starts
            ctx = multiprocessing.get_context("forkserver")
            ctx.set_forkserver_preload(PRELOAD)
            _CONTEXT = ctx
        return _CONTEXT


def warm_up() -> None:
    """Start the forkserver and let it import :data:`PRELOAD` (a first child waits for it)."""
    import multiprocessing.forkserver

    context()
    try:
        multiprocessing.forkserver.ensure_running()
        # A first child makes the server finish its imports before any job waits on them.
        process = context().Process(  # type: ignore[attr-defined]
            target=_noop, args=(lifeline(),), daemon=True)
        process.start()
        process.join(timeout=60)
    except Exception:  # a later job will try again and report what fails
        logger.exception("could not start the worker forkserver")


def _noop(lifeline: multiprocessing.connection.Connection | None = None) -> None:
    """A child that does nothing (warm-up)."""


_LIFELINE: tuple[multiprocessing.connection.Connection,
                 multiprocessing.connection.Connection] | None = None


def lifeline() -> multiprocessing.connection.Connection:
    """The read end of this process's lifeline, to hand to a child (:func:`hold_on`)."""
    global _LIFELINE
    with _CONTEXT_LOCK:
        if _LIFELINE is None:
            _LIFELINE = multiprocessing.Pipe(duplex=False)
        return _LIFELINE[0]


class ChildFailed(Exception):
    """A child process crashed or ran out of time; ``problem`` says which."""

    def __init__(self, document: dict[str, Any]) -> None:
        super().__init__(document["detail"])
        self.problem = document


def _describe_exit(code: int | None) -> str:
    if code is not None and code < 0:
        try:
            return f"was killed by signal {signal.Signals(-code).name}"
        except ValueError:
            return f"was killed by signal {-code}"
    return f"exited with status {code}"


def _call(conn: multiprocessing.connection.Connection,
          line: multiprocessing.connection.Connection, fn: Callable[..., Any],
          args: tuple[Any, ...]) -> None:
    worker.hold_on(line)
    try:
        conn.send(("ok", fn(*args)))
    except Exception as exc:
        conn.send(("error", problem_of(exc)))
    finally:
        conn.close()


def call_in_process(fn: Callable[..., Any], args: tuple[Any, ...], timeout: float,
                    what: str) -> Any:
    """``fn(*args)`` in a child process; its value, or :class:`ChildFailed`.

    A ReconError in the child comes back as its problem document (4xx); a
    crash or the time limit as a 500/504 problem.
    """
    ctx = context()
    receiver, sender = ctx.Pipe(duplex=False)
    process = ctx.Process(target=_call, args=(sender, lifeline(), fn, args),  # type: ignore[attr-defined]
                          daemon=True)
    process.start()
    sender.close()
    try:
        if receiver.poll(timeout):
            try:
                kind, value = receiver.recv()
            except EOFError:
                kind, value = "crash", None
        else:
            process.kill()
            process.join()
            raise ChildFailed(problem(
                504, "time_limit", "Time limit exceeded",
                f"{what} took longer than {timeout:g} s and was stopped",
            ))
    finally:
        receiver.close()
    process.join(timeout=10)
    if kind == "ok":
        return value
    if kind == "error":
        raise ChildFailed(value)
    raise ChildFailed(problem(
        500, "worker_crashed", "Worker crashed",
        f"the worker process of {what} {_describe_exit(process.exitcode)}",
    ))


class DecodersBusy(Exception):
    """Every decoding slot is taken (503 with Retry-After)."""


#: Longest an upload waits for a decoding slot before its 503, s.
DECODE_WAIT = 5.0


class Decoders:
    """Uploads decoded and checked in child processes, at most ``size`` at once.

    An upload waits up to ``wait`` s for a slot (a burst of ordinary uploads
    gets through); past that it is refused, so decoder bombs cannot queue up.

    Each child has ``time_limit`` seconds and ``memory_bytes`` of address
    space beyond its start; a crash, a hang or a memory bomb costs only that
    child and comes back as a 4xx problem document (the file's fault).
    """

    def __init__(self, size: int, time_limit: float, memory_bytes: int,
                 wait: float = DECODE_WAIT,
                 decode: Callable[..., str] = worker.check_upload) -> None:
        self.size = size
        self.wait = wait
        #: What a child runs: ``decode(path, request, limits, memory_bytes) -> kind``.
        self.decode = decode
        self.time_limit = time_limit
        self.memory_bytes = memory_bytes
        self._slots = threading.BoundedSemaphore(size)

    def check(self, path: str, request: dict[str, Any], limits: dict[str, int],
              name: str) -> str:
        """``"depth"`` or ``"points"``; ChildFailed with a 4xx problem, or DecodersBusy."""
        if not self._slots.acquire(timeout=self.wait):
            raise DecodersBusy(f"{self.size} uploads (the limit, MANHATTAN_MESH_MAX_DECODES) "
                               f"were being decoded for all of {self.wait:g} s")
        try:
            kind: str = call_in_process(
                self.decode, (path, request, limits, self.memory_bytes),
                self.time_limit, f"decoding {name}")
            return kind
        except ChildFailed as exc:
            code = exc.problem["type"].rsplit(":", 1)[-1]
            if code == "time_limit":
                raise ChildFailed(problem(
                    422, "decode_time_limit", "Upload could not be decoded",
                    f"decoding {name} took longer than {self.time_limit:g} s "
                    "(MANHATTAN_MESH_DECODE_TIME_LIMIT) and was stopped; expected a file "
                    "whose declared sizes fit its bytes")) from None
            if code == "worker_crashed":
                raise ChildFailed(problem(
                    422, "decoder_crashed", "Upload could not be decoded",
                    f"the decoder crashed on {name} ({exc.problem['detail']}); the file is "
                    "malformed in a way its reader does not survive")) from None
            raise
        finally:
            self._slots.release()


#: How often the dispatcher looks at its children and the queue, s.
TICK_S = 0.05
#: How long it waits after a tick that failed (the database away, say), s.
UNAVAILABLE_PAUSE_S = 1.0


class SlotsBusy(Exception):
    """No process slot came free in time for an export (503 with Retry-After)."""


@dataclass
class _Running:
    job_id: str
    process: BaseProcess
    started: float
    token: str
    renewed: float


class Dispatcher:
    """Runs queued jobs and exports in at most ``workers`` child processes.

    A job runs within ``time_limit`` s under a lease of ``lease`` s that this
    dispatcher renews while its child lives; jobs whose lease ran out (left by
    a service that died) are queued again, up to ``max_attempts`` starts.
    """

    def __init__(self, store: SqlJobStore, workers: int, time_limit: float,
                 limits: dict[str, int],
                 on_finish: Callable[[str, str, float], None] | None = None,
                 lease: float = 30.0, max_attempts: int = 3) -> None:
        self.store = store
        self.workers = workers
        self.time_limit = time_limit
        self.limits = limits
        self.on_finish = on_finish
        self.lease = lease
        self.max_attempts = max_attempts
        self._running: dict[str, _Running] = {}
        self._wake = threading.Event()
        self._stop = threading.Event()
        self._thread: threading.Thread | None = None
        self._lock = threading.Lock()
        #: Process slots: a job or an export holds one while its child runs.
        self._slots = threading.Semaphore(workers)
        self._exports_waiting = 0
        self._next_sweep = 0.0

    # --- life cycle ------------------------------------------------------------------

    def start(self) -> None:
        # Start the forkserver (and its imports) now, not on the first upload.
        threading.Thread(target=warm_up, name="forkserver-warm-up", daemon=True).start()
        self._sweep()
        self._thread = threading.Thread(target=self._loop, name="dispatcher", daemon=True)
        self._thread.start()

    def stop(self, grace: float = 2.0) -> None:
        """Stop dispatching; running children are stopped and their jobs queued again."""
        self._stop.set()
        self._wake.set()
        if self._thread is not None:
            self._thread.join(timeout=grace + 5)
        with self._lock:
            running = list(self._running.values())
            self._running.clear()
        for entry in running:
            entry.process.terminate()
        for entry in running:
            entry.process.join(timeout=grace)
            if entry.process.is_alive():
                entry.process.kill()
                entry.process.join()
        if running:
            self.store.release([entry.job_id for entry in running])

    @property
    def alive(self) -> bool:
        return self._thread is not None and self._thread.is_alive()

    def notify(self) -> None:
        """A job was queued: look now rather than at the next tick."""
        self._wake.set()

    def running_ids(self) -> list[str]:
        with self._lock:
            return list(self._running)

    def cancel(self, job_id: str) -> None:
        """Stop the child of ``job_id`` if it runs (the job is being deleted)."""
        with self._lock:
            entry = self._running.pop(job_id, None)
        if entry is not None:
            entry.process.kill()
            entry.process.join()
            self._slots.release()

    def call(self, fn: Callable[..., Any], args: tuple[Any, ...], timeout: float, what: str,
             wait: float) -> Any:
        """:func:`call_in_process` in one of the job slots, ahead of queued jobs.

        Raises :class:`SlotsBusy` when no slot comes free within ``wait`` s.
        """
        with self._lock:
            self._exports_waiting += 1
        try:
            if not self._slots.acquire(timeout=wait):
                raise SlotsBusy(f"all {self.workers} worker processes stayed busy for "
                                f"{wait:g} s")
        finally:
            with self._lock:
                self._exports_waiting -= 1
        try:
            return call_in_process(fn, args, timeout, what)
        finally:
            self._slots.release()
            self._wake.set()

    # --- the loop --------------------------------------------------------------------

    def _loop(self) -> None:
        while not self._stop.is_set():
            pause = TICK_S
            try:
                self._reap()
                self._renew()
                if time.monotonic() >= self._next_sweep:
                    self._sweep()
                self._fill()
            except StoreUnavailable as exc:  # the database is away: wait, then try again
                logger.warning("dispatcher waits for the job database: %s", exc)
                pause = UNAVAILABLE_PAUSE_S
            except Exception:  # the dispatcher must outlive any one failure
                logger.exception("dispatcher tick failed")
                pause = UNAVAILABLE_PAUSE_S
            self._wake.wait(pause)
            self._wake.clear()

    def _sweep(self) -> None:
        """Queue again the jobs whose lease ran out; fail those started too often."""
        self._next_sweep = time.monotonic() + min(self.lease / 3, 5.0)
        requeued, exhausted = self.store.requeue_expired(self.max_attempts,
                                                         keep=self.running_ids())
        if requeued:
            logger.info("requeued %d job(s) whose worker stopped: %s",
                        len(requeued), ", ".join(requeued))
        for job_id in exhausted:
            logger.warning("job %s failed (retries_exhausted)", job_id)
            if self.on_finish is not None:
                self.on_finish("failed", "retries_exhausted", 0.0)

    def _renew(self) -> None:
        now = time.monotonic()
        with self._lock:
            due = [e for e in self._running.values() if now - e.renewed > self.lease / 3]
        for entry in due:
            if self.store.renew(entry.job_id, entry.token, self.lease):
                entry.renewed = now
                continue
            record = self.store.get(entry.job_id)
            if record is None or not record.done:
                # Deleted, or no longer under this child's lease: it must not go on.
                logger.warning("job %s lost its lease; its worker is stopped", entry.job_id)
                entry.process.kill()

    def _fill(self) -> None:
        while not self._stop.is_set():
            with self._lock:
                if self._exports_waiting:
                    return  # a waiting export takes the next free slot
            if not self._slots.acquire(blocking=False):
                return
            try:
                record = self.store.claim_next(self.lease)
            except BaseException:  # the database is away: the slot stays free
                self._slots.release()
                raise
            if record is None:
                self._slots.release()
                return
            assert record.lease_token is not None
            process = context().Process(  # type: ignore[attr-defined]
                target=worker.run_job,
                args=(self.store.locator, str(self.store.data_dir), record.id,
                      self.limits, record.lease_token, lifeline()),
                name=f"job-{record.id[:8]}", daemon=True,
            )
            try:
                process.start()  # the first start waits for the forkserver's imports
            except BaseException:
                self._slots.release()  # the job's lease runs out and it is run again
                raise
            now = time.monotonic()
            with self._lock:
                self._running[record.id] = _Running(record.id, process, now,
                                                    record.lease_token, 0.0)
            logger.info("job %s started (attempt %d)", record.id, record.attempts)
            self._renew()  # at once: the start may have taken a while

    def _reap(self) -> None:
        now = time.monotonic()
        with self._lock:
            entries = list(self._running.values())
        for entry in entries:
            process = entry.process
            if process.is_alive():
                if now - entry.started > self.time_limit:
                    process.kill()
                    process.join()
                    if not self._forget(entry.job_id):
                        continue
                    self.store.fail(entry.job_id, problem(
                        504, "time_limit", "Time limit exceeded",
                        f"the reconstruction took longer than {self.time_limit:g} s and was "
                        "stopped; a smaller input or a larger downsample_step may help",
                    ), token=entry.token)
                    self._finished(entry, "failed", "time_limit")
                continue
            process.join()
            if not self._forget(entry.job_id):
                continue
            record = self.store.get(entry.job_id)
            if (record is not None and record.status == "running"
                    and record.lease_token == entry.token):
                # The child died without reporting: a crash, never silently lost.
                self.store.fail(entry.job_id, problem(
                    500, "worker_crashed", "Worker crashed",
                    f"the worker process {_describe_exit(process.exitcode)} "
                    "before finishing the reconstruction",
                ), token=entry.token)
                self._finished(entry, "failed", "worker_crashed")
            elif record is not None:
                reason = record.error["type"].rsplit(":", 1)[-1] if record.error else ""
                self._finished(entry, record.status, reason)

    def _forget(self, job_id: str) -> bool:
        """Drop a finished child and free its slot; False if another thread did (cancel)."""
        with self._lock:
            entry = self._running.pop(job_id, None)
        if entry is None:
            return False
        self._slots.release()
        return True

    def _finished(self, entry: _Running, status: str, reason: str) -> None:
        logger.info("job %s %s%s", entry.job_id, status, f" ({reason})" if reason else "")
        if self.on_finish is not None:
            self.on_finish(status, reason, time.monotonic() - entry.started)


#: The members of an uploaded zip (a posed sequence) may declare at most this many times
#: the upload limit, uncompressed: depth PNGs hardly compress further, text lists do.
ZIP_EXPANSION = 4


def job_limits(max_bytes: int, max_points: int, max_pixels: int,
               max_frames: int | None = None) -> dict[str, int]:
    """The ReadLimits fields a worker reads its job's upload with (``max_frames``: of a
    posed sequence)."""
    limits = {"max_bytes": max_bytes, "max_points": max_points, "max_pixels": max_pixels,
              "max_unpacked_bytes": ZIP_EXPANSION * max_bytes}
    if max_frames is not None:
        limits["max_frames"] = max_frames
    return limits
