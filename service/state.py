"""What one running app holds: settings, the job store, the dispatcher, the metrics."""

from __future__ import annotations

import threading
from collections import defaultdict
from dataclasses import dataclass, field

from fastapi import Request

from service.observability import Metrics
from service.runner import Decoders, Dispatcher
from service.settings import Settings
from service.store import JobStore


@dataclass
class ServiceState:
    settings: Settings
    store: JobStore
    dispatcher: Dispatcher
    metrics: Metrics
    decoders: Decoders
    export_locks: defaultdict[str, threading.Lock] = field(
        default_factory=lambda: defaultdict(threading.Lock)
    )
    locks_guard: threading.Lock = field(default_factory=threading.Lock)
    #: Uploads are queued one at a time, so the queue's bound holds exactly.
    accept_lock: threading.Lock = field(default_factory=threading.Lock)

    def export_lock(self, key: str) -> threading.Lock:
        with self.locks_guard:
            return self.export_locks[key]


def get_state(request: Request) -> ServiceState:
    state: ServiceState = request.app.state.service
    return state
