"""The distributed mode: jobs run by Celery workers from a Redis broker, state in PostgreSQL.

With ``MANHATTAN_MESH_BROKER_URL`` (``redis://...``) and
``MANHATTAN_MESH_DATABASE_URL`` (``postgresql://...``) set, and a data folder
every host shares:

- ``manhattan-mesh serve`` takes uploads, decodes and checks them in its own
  children (as embedded), stores the job in PostgreSQL and sends its id to
  the broker (:class:`CeleryExecutor`). Exports run in the API host's
  children, bounded by its ``workers`` slots.
- ``manhattan-mesh worker`` runs a Celery worker (prefork, late acks,
  prefetch 1, soft and hard time limits, recycled after a number of jobs).
  Its task (:func:`run_job_task`) claims the job by id under a lease, renews
  the lease while it runs, and records the result only while it holds it.
- The broker carries only "job X is queued"; PostgreSQL is the truth. Each
  API process's sweeper queues again jobs whose lease ran out (their worker
  died), fails those started too often, and announces again jobs queued
  longer than ``reannounce_after`` (a message lost with a broker restart):
  a duplicate message is harmless, as only one claim of a queued job wins.
"""

from __future__ import annotations

import logging
import threading
import time
from typing import Any

from manhattan_mesh.service import worker
from manhattan_mesh.service.jobs import LocalWork
from manhattan_mesh.service.runner import (
    Decoders,
    Dispatcher,
    job_limits,
)
from manhattan_mesh.service.settings import Settings, get_settings
from manhattan_mesh.service.store import SqlJobStore, StoreUnavailable

logger = logging.getLogger(__name__)

#: How often an API process looks whether the jobs it accepted are done, s.
WATCH_INTERVAL = 0.5

#: The task's name and the queue it goes on.
TASK = "manhattan_mesh.run_job"
QUEUE = "manhattan_mesh"


def make_celery(settings: Settings) -> Any:
    """The Celery app of ``settings`` (its broker, limits and task)."""
    from celery import Celery

    app = Celery("manhattan_mesh", broker=settings.broker_url, set_as_current=False)
    app.conf.update(
        task_acks_late=True,  # a message is acknowledged once its job is done
        task_reject_on_worker_lost=True,  # a worker that dies leaves its message queued
        worker_prefetch_multiplier=1,
        # The job's own timer (worker.time_limit) stops it at its limit; Celery's limits,
        # timed by the pool about once a second, are the backstops.
        task_soft_time_limit=settings.job_time_limit + 5,
        task_time_limit=settings.job_time_limit + 30,
        worker_max_tasks_per_child=settings.worker_max_jobs,
        task_default_queue=QUEUE,
        task_ignore_result=True,
        broker_connection_retry_on_startup=True,
        broker_transport_options={"visibility_timeout": max(3600, 4 * settings.job_time_limit)},
        worker_hijack_root_logger=False,
    )
    app.task(name=TASK)(run_job_task)
    return app


def run_job_task(job_id: str) -> None:
    """Run job ``job_id`` in this worker, if it is still queued (Celery task)."""
    settings = get_settings()
    assert settings.database_url is not None
    store = worker.process_store(settings.database_url, str(settings.data_dir))
    record = store.claim(job_id, settings.job_lease)
    if record is None:  # taken by another worker, done, or deleted: nothing to do
        return
    assert record.lease_token is not None
    token = record.lease_token
    stop = threading.Event()

    def renew() -> None:
        while not stop.wait(settings.job_lease / 3):
            try:
                if not store.renew(job_id, token, settings.job_lease):
                    logger.warning("job %s lost its lease; its result will be dropped", job_id)
                    return
            except StoreUnavailable as exc:
                logger.warning("could not renew the lease of job %s: %s", job_id, exc)

    renewer = threading.Thread(target=renew, name=f"lease-{job_id[:8]}", daemon=True)
    renewer.start()
    logger.info("job %s started (attempt %d)", job_id, record.attempts)
    try:
        worker.run_job(settings.database_url, str(settings.data_dir), job_id,
                       job_limits(settings.max_upload_bytes, settings.max_points,
                                  settings.max_pixels, settings.max_sequence_frames), token,
                       time_limit_s=settings.job_time_limit)
    finally:
        stop.set()
        renewer.join(timeout=5)


class CeleryExecutor(LocalWork):
    """Jobs to the broker; uploads decoded and exports made on this host."""

    def __init__(self, settings: Settings, store: SqlJobStore, decoders: Decoders,
                 on_finish: Any = None) -> None:
        # Process slots for exports only: this dispatcher's loop never runs (jobs go to
        # the broker).
        super().__init__(decoders, Dispatcher(store, settings.workers,
                                              settings.job_time_limit, {}))
        self.settings = settings
        self.store = store
        self.celery = make_celery(settings)
        self.on_finish = on_finish
        self._announced: dict[str, float] = {}
        self._accepted: set[str] = set()  # jobs accepted here and not yet seen done
        self._watch_lock = threading.Lock()
        self._stop = threading.Event()
        self._thread: threading.Thread | None = None

    # --- life cycle ------------------------------------------------------------------

    def start(self) -> None:
        self._thread = threading.Thread(target=self._loop, name="sweeper", daemon=True)
        self._thread.start()

    def stop(self) -> None:
        self._stop.set()
        if self._thread is not None:
            self._thread.join(timeout=10)

    @property
    def alive(self) -> bool:
        return self._thread is not None and self._thread.is_alive()

    def checks(self) -> dict[str, str]:
        checks = {"sweeper": "ok" if self.alive else "not running"}
        try:
            with self.celery.connection_for_write() as connection:
                connection.ensure_connection(max_retries=1, timeout=2)
            checks["broker"] = "ok"
        except Exception as exc:  # any broker error: not ready
            checks["broker"] = f"{type(exc).__name__}: {exc}"
        return checks

    # --- the executor ----------------------------------------------------------------

    def queued(self, job_id: str) -> None:
        """A job accepted here: to the broker, and watched until it is done."""
        with self._watch_lock:
            self._accepted.add(job_id)
        self._send(job_id)

    def _send(self, job_id: str) -> None:
        try:
            self.celery.send_task(TASK, (job_id,), queue=QUEUE)
            self._announced[job_id] = time.monotonic()
        except Exception as exc:  # the broker is away: the sweeper announces it later
            logger.warning("could not send job %s to the broker: %s", job_id, exc)

    def cancel(self, job_id: str) -> None:
        """Nothing runs here; the worker finds its lease gone and drops its result."""
        self._announced.pop(job_id, None)
        with self._watch_lock:
            self._accepted.discard(job_id)

    # --- the sweeper -----------------------------------------------------------------

    def _loop(self) -> None:
        sweep_every = min(self.settings.job_lease / 3, 5.0)
        next_sweep = time.monotonic() + sweep_every
        while not self._stop.wait(WATCH_INTERVAL):
            try:
                self.watch()
                if time.monotonic() >= next_sweep:
                    next_sweep = time.monotonic() + sweep_every
                    self.sweep()
            except StoreUnavailable as exc:
                logger.warning("sweeper waits for the job database: %s", exc)
            except Exception:  # the sweeper must outlive any one failure
                logger.exception("sweep failed")

    def watch(self) -> None:
        """Report each job accepted here once a worker has finished it: its outcome to
        this process's metrics (each job is counted by the API process that accepted
        it, so the processes' counts add up), and the requests waiting for it wake."""
        with self._watch_lock:
            ids = list(self._accepted)
        if not ids:
            return
        records = {record.id: record for record in self.store.get_many(ids)}
        with self._watch_lock:
            for job_id in ids:
                record = records.get(job_id)
                if record is None or record.done:  # deleted elsewhere, or done
                    self._accepted.discard(job_id)
        for record in records.values():
            if record.done and self.on_finish is not None:
                reason = record.error["type"].rsplit(":", 1)[-1] if record.error else ""
                seconds = ((record.finished_at or 0.0) - record.started_at
                           if record.started_at is not None else 0.0)
                self.on_finish(record.status, reason, max(0.0, seconds))

    def sweep(self) -> None:
        """Queue again what lost its worker; announce again what waited too long."""
        requeued, exhausted = self.store.requeue_expired(self.settings.max_attempts)
        if requeued:
            logger.info("requeued %d job(s) whose worker stopped: %s", len(requeued),
                        ", ".join(requeued))
        for job_id in exhausted:
            logger.warning("job %s failed (retries_exhausted)", job_id)
            if self.on_finish is not None:
                self.on_finish("failed", "retries_exhausted", 0.0)
        for job_id in requeued:
            self._send(job_id)
        waited = self.settings.reannounce_after
        queued = self.store.queued_jobs()
        now, wall = time.monotonic(), time.time()
        for job_id, created_at in queued:
            if (wall - created_at >= waited
                    and now - self._announced.get(job_id, -waited) >= waited):
                self._send(job_id)
        still = {job_id for job_id, _ in queued}  # forget what is no longer queued
        self._announced = {j: t for j, t in self._announced.items() if j in still}
