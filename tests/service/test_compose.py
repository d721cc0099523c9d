"""``compose.yaml``: the distributed service in containers, with settings that exist."""

from __future__ import annotations

import re
from pathlib import Path

import yaml

from manhattan_mesh.service.settings import Settings

COMPOSE = Path(__file__).resolve().parents[2] / "compose.yaml"


def test_compose_runs_two_apis_workers_redis_and_postgres() -> None:
    services = yaml.safe_load(COMPOSE.read_text("utf-8"))["services"]
    assert set(services) == {"api-a", "api-b", "worker", "redis", "postgres"}
    for name in ("api-a", "api-b"):
        assert services[name]["command"].startswith("serve ")
    assert services["worker"]["command"].startswith("worker ")
    for name in ("api-a", "api-b", "worker"):
        environment = services[name]["environment"]
        assert environment["MANHATTAN_MESH_DATABASE_URL"].startswith("postgresql://")
        assert environment["MANHATTAN_MESH_BROKER_URL"].startswith("redis://")
        assert services[name]["volumes"] == ["data:/home/manhattan/data"]
        known = {f"MANHATTAN_MESH_{field.upper()}" for field in Settings.model_fields}
        assert set(environment) <= known, set(environment) - known


def test_compose_settings_are_valid() -> None:
    environment = yaml.safe_load(COMPOSE.read_text("utf-8"))["services"]["api-a"]["environment"]
    values = {k.removeprefix("MANHATTAN_MESH_").lower():
              re.sub(r"\$\{[^}]+\}", "a-key-of-sixteen-chars", v) for k, v in environment.items()}
    settings = Settings(**values)
    assert settings.broker_url is not None and settings.database_url is not None
