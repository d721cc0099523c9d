"""The benchmark script's tables and JSON, on the perfect prediction (fast, no open3d)."""

from __future__ import annotations

import json
from pathlib import Path

import pytest

from bench.accuracy import case_table, main, summary_table
from bench.metrics import evaluate, summarise, truth_as_reconstruction
from manhattan_mesh.core.synthetic import benchmark_cases


def test_tables_show_every_case_and_target() -> None:
    cases = benchmark_cases(seed=0, quick=True, limit=1)
    for case in cases:
        row = evaluate(truth_as_reconstruction(case.truth, case.data), case.truth, case.kind)
        row["time_s"] = 0.1
        table = case_table("perfect", [case.name], [row])
        assert case.name in table and "frame" in table
        summary = summary_table("targets", {"ours": summarise([row], case.kind), "o3d": None})
        assert "MISS" not in summary and summary.count("PASS") >= 8


def test_main_without_methods_writes_json(tmp_path: Path,
                                          capsys: pytest.CaptureFixture[str]) -> None:
    out = tmp_path / "acc.json"
    assert main(["--quick", "--cases", "1", "--no-project", "--no-baseline",
                 "--json", str(out)]) == 0
    report = json.loads(out.read_text())
    assert report["kinds"]["cloud"]["cases"] == ["c01-rect-wou"]
    assert report["kinds"]["depth"]["cases"] == ["d01-rect"]
    assert "2 cases generated" in capsys.readouterr().out
