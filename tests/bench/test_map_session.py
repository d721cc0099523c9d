"""The map-session benchmark runs both modes and prints its tables (a few appends)."""

from __future__ import annotations

import pytest

from bench.map_session import KITCHEN_SEQ, main


def test_both_modes_print_latency_and_memory(capsys: pytest.CaptureFixture[str]) -> None:
    assert main(["--appends", "4", "--rss-every", "2", "--kitchen-frames", "2"]) == 0
    out = capsys.readouterr().out
    assert "### Append latency, ms" in out and "### Resident memory every 2 appends" in out
    streams = ["long (4 appends"] + (["kitchen (real, first 2 frames)"]
                                     if KITCHEN_SEQ.is_dir() else [])
    for stream in streams:
        for mode in ("in-process", "http"):
            assert any(line.startswith(f"| {stream}") and f"| {mode} |" in line
                       for line in out.splitlines()), (stream, mode, out)
    assert "| 4 |" in out  # the memory row after the last append
