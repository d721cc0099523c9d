"""What one running app holds: settings, the job and map layers, what they run on, metrics."""

from __future__ import annotations

from dataclasses import dataclass

from fastapi import Request

from manhattan_mesh.service.jobs import Jobs
from manhattan_mesh.service.maps import Maps
from manhattan_mesh.service.observability import Metrics
from manhattan_mesh.service.runner import Decoders, Dispatcher
from manhattan_mesh.service.settings import Settings
from manhattan_mesh.service.store import SqlJobStore


@dataclass
class ServiceState:
    settings: Settings
    store: SqlJobStore
    dispatcher: Dispatcher
    metrics: Metrics
    decoders: Decoders
    jobs: Jobs
    maps: Maps


def get_state(request: Request) -> ServiceState:
    state: ServiceState = request.app.state.service
    return state
