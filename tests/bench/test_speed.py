"""The speed benchmark's modes run and print their tables (tiny sizes, no Open3D)."""

from __future__ import annotations

import itertools

import pytest

from bench.speed import READER_CASES, _import_times, main


def test_readers_mode_prints_a_row_per_format(capsys: pytest.CaptureFixture[str]) -> None:
    assert main(["--readers", "--points", "2000", "--repeat", "1", "--no-open3d"]) == 0
    out = capsys.readouterr().out
    assert "### 2,000 points" in out and "Open3D skipped" in out
    for case in READER_CASES:
        assert f"| {case.label} |" in out


def test_import_times_are_parsed_largest_first() -> None:
    rows = _import_times("import json")
    assert rows[0][0] == "json"
    assert all(a[2] >= b[2] for a, b in itertools.pairwise(rows))


def test_a_mode_is_required(capsys: pytest.CaptureFixture[str]) -> None:
    with pytest.raises(SystemExit):
        main([])
    assert "--readers" in capsys.readouterr().err
