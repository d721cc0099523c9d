"""Worker processes: the job dispatcher, and one-off calls (exports) in a child.

Processes come from a ``forkserver`` that has imported the core once, so a
child starts in tens of milliseconds, with no threads inherited from the
server. A child that crashes (a segfault in a native library) or outlives
its time limit is killed; its job is failed with a problem document and the
server goes on.

:class:`Dispatcher` is a thread in the server: it claims queued jobs from
the store while fewer than ``workers`` run, starts :func:`service.worker.run_job`
for each, and watches them.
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

from service import worker
from service.problems import problem, problem_of
from service.store import JobStore

logger = logging.getLogger(__name__)

#: Modules the forkserver imports once, so every child starts warm.
PRELOAD = [
    "numpy", "scipy.spatial", "scipy.ndimage", "core.pipeline", "core.pipeline.warm",
    "core.readers",
    "core.solids", "exporters.registry", "exporters.gltf", "exporters.usd", "exporters.obj",
    "exporters.ply", "exporters.labels", "exporters.json", "service.worker",
]

_CONTEXT: BaseContext | None = None
_CONTEXT_LOCK = threading.Lock()


def context() -> BaseContext:
    """The multiprocessing context of every worker (forkserver, preloaded)."""
    global _CONTEXT
    with _CONTEXT_LOCK:
        if _CONTEXT is None:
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
        process = context().Process(target=_noop, daemon=True)  # type: ignore[attr-defined]
        process.start()
        process.join(timeout=60)
    except Exception:  # a later job will try again and report what fails
        logger.exception("could not start the worker forkserver")


def _noop() -> None:
    """A child that does nothing (warm-up)."""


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


def _call(conn: multiprocessing.connection.Connection, fn: Callable[..., Any],
          args: tuple[Any, ...]) -> None:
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
    process = ctx.Process(target=_call, args=(sender, fn, args), daemon=True)  # type: ignore[attr-defined]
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


@dataclass
class _Running:
    job_id: str
    process: BaseProcess
    started: float


class Dispatcher:
    """Runs queued jobs in at most ``workers`` child processes, each within ``time_limit`` s."""

    def __init__(self, store: JobStore, workers: int, time_limit: float,
                 limits: dict[str, int],
                 on_finish: Callable[[str, str, float], None] | None = None) -> None:
        self.store = store
        self.workers = workers
        self.time_limit = time_limit
        self.limits = limits
        self.on_finish = on_finish
        self._running: dict[str, _Running] = {}
        self._wake = threading.Event()
        self._stop = threading.Event()
        self._thread: threading.Thread | None = None
        self._lock = threading.Lock()

    # --- life cycle ------------------------------------------------------------------

    def start(self) -> None:
        # Start the forkserver (and its imports) now, not on the first upload.
        threading.Thread(target=warm_up, name="forkserver-warm-up", daemon=True).start()
        requeued = self.store.requeue_running()
        if requeued:
            logger.info("requeued %d job(s) left running by the last run: %s",
                        len(requeued), ", ".join(requeued))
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
            self.store.requeue_running()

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

    # --- the loop --------------------------------------------------------------------

    def _loop(self) -> None:
        while not self._stop.is_set():
            try:
                self._reap()
                self._fill()
            except Exception:  # the dispatcher must outlive any one failure
                logger.exception("dispatcher tick failed")
            self._wake.wait(0.05)
            self._wake.clear()

    def _fill(self) -> None:
        while not self._stop.is_set():
            with self._lock:
                if len(self._running) >= self.workers:
                    return
            record = self.store.claim_next()
            if record is None:
                return
            process = context().Process(  # type: ignore[attr-defined]
                target=worker.run_job,
                args=(str(self.store.database), str(self.store.data_dir), record.id,
                      self.limits),
                name=f"job-{record.id[:8]}", daemon=True,
            )
            process.start()
            logger.info("job %s started (attempt %d)", record.id, record.attempts)
            with self._lock:
                self._running[record.id] = _Running(record.id, process, time.monotonic())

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
                    self._forget(entry.job_id)
                    self.store.fail(entry.job_id, problem(
                        504, "time_limit", "Time limit exceeded",
                        f"the reconstruction took longer than {self.time_limit:g} s and was "
                        "stopped; a smaller input or a larger downsample_step may help",
                    ))
                    self._finished(entry, "failed", "time_limit")
                continue
            process.join()
            self._forget(entry.job_id)
            record = self.store.get(entry.job_id)
            if record is not None and record.status == "running":
                # The child died without reporting: a crash, never silently lost.
                self.store.fail(entry.job_id, problem(
                    500, "worker_crashed", "Worker crashed",
                    f"the worker process {_describe_exit(process.exitcode)} "
                    "before finishing the reconstruction",
                ))
                self._finished(entry, "failed", "worker_crashed")
            elif record is not None:
                reason = record.error["type"].rsplit(":", 1)[-1] if record.error else ""
                self._finished(entry, record.status, reason)

    def _forget(self, job_id: str) -> None:
        with self._lock:
            self._running.pop(job_id, None)

    def _finished(self, entry: _Running, status: str, reason: str) -> None:
        logger.info("job %s %s%s", entry.job_id, status, f" ({reason})" if reason else "")
        if self.on_finish is not None:
            self.on_finish(status, reason, time.monotonic() - entry.started)


def job_limits(max_bytes: int, max_points: int, max_pixels: int) -> dict[str, int]:
    """The ReadLimits fields a worker reads its job's upload with."""
    return {"max_bytes": max_bytes, "max_points": max_points, "max_pixels": max_pixels}
