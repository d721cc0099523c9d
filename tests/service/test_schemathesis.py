"""Schemathesis against a live server: the OpenAPI document is what the service does.

A bounded run (``--max-examples``, a fixed seed) of every phase (examples,
coverage, fuzzing, stateful through the document's links) with ``--checks
all``: no 5xx, every status and content type documented, ``Allow`` right on
405s, the document's own examples accepted, invalid data refused. The one
exception is in ``schemathesis.toml`` beside this file, with its reason.
"""

from __future__ import annotations

import subprocess
import sys
from pathlib import Path

import pytest

from tests.service._live import live_server

CONFIG = Path(__file__).with_name("schemathesis.toml")
#: The Schemathesis command of the project's environment (the ``test`` extra).
ST = Path(sys.executable).with_name("st")
#: Examples per operation and phase: about two minutes on two cores.
MAX_EXAMPLES = 80


@pytest.mark.fuzz
@pytest.mark.skipif(not ST.exists(), reason=f"Schemathesis is not installed ({ST})")
def test_schemathesis_finds_nothing(tmp_path: Path) -> None:
    with live_server(tmp_path / "data", workers=1) as server:
        run = subprocess.run(
            [str(ST), "--config-file", str(CONFIG), "run", f"{server.base_url}/openapi.json",
             "--checks", "all", "--max-examples", str(MAX_EXAMPLES), "--workers", "1",
             "--seed", "1", "--request-timeout", "60"],
            cwd=tmp_path, capture_output=True, text=True, timeout=900, check=False)
        with server.client() as client:
            assert client.get("/healthz").status_code == 200
    summary = run.stdout[run.stdout.rfind("SUMMARY"):]
    print(f"\n{summary}")
    assert run.returncode == 0, run.stdout[-8000:] + run.stderr[-2000:]
    assert "Failures:" not in summary and " passed" in summary, summary
