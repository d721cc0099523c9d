"""The family benchmark: its statistics, its coverage, and a tiny run of the script."""

from __future__ import annotations

import collections
import json
import math
from pathlib import Path
from types import SimpleNamespace

import numpy as np
import pytest

from bench.family import (
    CHECKS,
    Config,
    compare,
    group_summary,
    load_case,
    main,
    make_case,
    save_case,
)
from bench.metrics import (
    evaluate,
    failed_metrics,
    truth_as_reconstruction,
    wall_candidates,
    wilson_interval,
)
from manhattan_mesh.core.inputs import DepthFrame
from manhattan_mesh.core.synthetic import (
    CAMERA_FAMILIES,
    FAMILY_POSES,
    MULTI_ROOM_KINDS,
    ROOM_KINDS,
    family_attributes,
    family_case,
    family_values,
    make_room,
    sample_cloud,
)


def test_wilson_interval() -> None:
    lo, hi = wilson_interval(0, 200)
    assert lo == 0.0 and hi == pytest.approx(0.01884, abs=1e-5)
    lo, hi = wilson_interval(5, 200)  # 2.5 %: the textbook [1.07 %, 5.72 %]
    assert lo == pytest.approx(0.01071, abs=1e-4) and hi == pytest.approx(0.05720, abs=1e-4)
    lo, hi = wilson_interval(200, 200)
    assert hi == 1.0 and lo == pytest.approx(1 - 0.01884, abs=1e-5)
    a, b = wilson_interval(37, 120)
    c, d = wilson_interval(120 - 37, 120)
    assert (a, b) == pytest.approx((1 - d, 1 - c))  # symmetric in success and failure
    assert all(math.isnan(v) for v in wilson_interval(0, 0))


def test_family_covers_every_attribute_value() -> None:
    for kind, n in (("cloud", 200), ("depth", 200)):
        counts: collections.Counter[tuple[str, str]] = collections.Counter()
        for i in range(n):
            for key, value in family_attributes(0, kind, i).items():
                counts[key, value] += 1
        values = family_values(kind)
        for key, options in values.items():
            for value in options:
                assert counts[key, value] >= 10, (kind, key, value, counts[key, value])
        if kind == "cloud":
            assert all(counts["room", k] >= 15 for k in ROOM_KINDS)
            assert all(counts["pose", p] == 50 for p in FAMILY_POSES)
            assert 20 <= counts["chamfer", "yes"] <= 60
            assert 12 <= counts["height", "2.1"] <= 35 and 12 <= counts["height", "4.5"] <= 35
            for condition in ("outliers", "missing_wall", "duplicates", "bending"):
                assert 0.15 * n <= counts[condition, "yes"] <= 0.45 * n, condition
            assert 0.15 * n <= counts["doors", "open"] <= 0.45 * n
            assert 0.15 * n <= counts["ceiling", "partial"] <= 0.45 * n
            assert 0.15 * n <= counts["ceiling", "missing"] <= 0.45 * n
        else:
            assert all(counts["camera", c] >= 25 for c in CAMERA_FAMILIES)
            assert all(counts["room", k] >= 10 for k in MULTI_ROOM_KINDS)


def test_attributes_are_drawn_without_making_the_case() -> None:
    case = family_case(0, "depth", 4, half_res=True)
    assert case.family == family_attributes(0, "depth", 4)
    assert case.family["camera"] == "through_door" and case.room.partitions
    assert case.name.startswith("fd004-")


def test_case_cache_round_trip(tmp_path: Path) -> None:
    config = Config(0, 0.05, True, tmp_path, False, False, 1)
    for kind, index in (("cloud", 12), ("depth", 8)):
        made = make_case(config, kind, index)
        again = make_case(config, kind, index)  # from the cache now
        assert len(list(tmp_path.glob(f"{kind}-*.npz"))) == 1
        assert again.name == made.name and again.family == made.family
        assert again.room == made.room
        for field in ("labels", "element_index", "aligned_from_input"):
            np.testing.assert_array_equal(getattr(again.truth, field), getattr(made.truth, field))
        for field in ("walls", "footprint", "objects", "visible_walls", "rooms", "oblique_walls",
                      "ceiling_observed_fraction", "floor_visible", "missing_walls",
                      "floor_height", "ceiling_height"):
            assert getattr(again.truth, field) == getattr(made.truth, field), field
        if isinstance(made.data, DepthFrame):
            assert isinstance(again.data, DepthFrame)
            np.testing.assert_array_equal(again.data.depth_m, made.data.depth_m)
            assert again.data.intrinsics == made.data.intrinsics
        else:
            np.testing.assert_array_equal(again.data.points_input, made.data.points_input)
    path = tmp_path / "copy"
    save_case(made, path)
    loaded = load_case(path)
    assert loaded is not None and loaded.name == made.name
    assert load_case(tmp_path / "absent") is None


def test_checks_and_summary_on_perfect_and_failed_cases() -> None:
    case = family_case(0, "cloud", 7, points_scale=0.05)
    good = evaluate(truth_as_reconstruction(case.truth, case.data), case.truth, "cloud")
    bad = failed_metrics(case.truth, "cloud", "ReconstructionFailed: nothing")
    for check, rule in CHECKS.items():
        assert rule(good, "cloud") is not False, check
        # a raised case misses every check but "spurious" (it predicted no wall at all)
        assert rule(bad, "cloud") is not (check != "spurious"), check
    s = group_summary([good, bad], "cloud")
    assert s["n"] == 2 and s["up_fail"] == 1 and s["errors"] == 1
    assert s["wall_recall"] == pytest.approx(0.5) and s["frame_over"] == 0
    assert s["fp_iou_below"] == 1 and s["f1_below"] == 1
    # the new metrics are there, in both
    for key in ("room_iou", "rooms_true", "rooms_pred", "oblique_found", "floor_observed_pred",
                "ceiling_found", "ceiling_true_fraction", "up_confidence"):
        assert key in good and key in bad, key
    assert good["rooms_true"] == 2 and good["ceiling_found"]


def test_compare_lists_new_failures_first() -> None:
    def report(up: bool) -> dict[str, object]:
        metrics = {"up_ok": up, "frame_deg": 0.01, "walls_matched": 4, "walls_true": 4,
                   "spurious": 0, "fp_iou": 0.99, "f1_structure": 0.99}
        return {"seed": 0, "generator_version": 1, "cases": [
            {"kind": "cloud", "index": 3, "name": "fc003-x", "metrics": {"ours": metrics}}]}

    text = compare(report(True), report(False))
    assert "new failures: 1" in text and "up" in text.split("new passes")[0]
    assert "new passes: 0" in text
    assert "new failures: 0" in compare(report(False), report(True))


def test_main_runs_a_tiny_family(tmp_path: Path, capsys: pytest.CaptureFixture[str]) -> None:
    out = tmp_path / "family.json"
    assert main(["--clouds", "2", "--frames", "2", "--points-scale", "0.05", "--half-res",
                 "--json", str(out), "-q"]) == 0
    text = capsys.readouterr().out
    for expected in ("Whole-room point clouds: ours (2 cases)", "Depth frames: ours (2 cases)",
                     "room=rectangular", "pose=upright", "camera=no_floor", "up correct",
                     "no floor in view", "Worst whole-room point clouds", "95% CI"):
        assert expected in text, expected
    report = json.loads(out.read_text())
    assert [(c["kind"], c["index"]) for c in report["cases"]] == [
        ("cloud", 0), ("cloud", 1), ("depth", 0), ("depth", 1)]
    for case in report["cases"]:
        assert case["family"] and "frame_deg" in case["metrics"]["ours"]
        assert case["name"].startswith("fc" if case["kind"] == "cloud" else "fd")
    assert set(report["targets"]) == {"ours/cloud", "ours/depth"}
    # comparing a report with itself changes nothing
    assert main(["--clouds", "1", "--frames", "0", "--points-scale", "0.05", "-q",
                 "--compare", str(out), "--only", "index=0"]) == 0
    assert "new failures: 0" in capsys.readouterr().out


@pytest.mark.slow
def test_the_full_family_runs(tmp_path: Path) -> None:
    out = tmp_path / "family.json"
    assert main(["--jobs", "2", "--json", str(out), "-q"]) == 0
    report = json.loads(out.read_text())
    kinds = collections.Counter(c["kind"] for c in report["cases"])
    assert kinds == {"cloud": 200, "depth": 200}
    assert all("ours" in c["metrics"] for c in report["cases"])


@pytest.mark.slow
def test_jobs_give_the_results_of_one_process(tmp_path: Path) -> None:
    reports = []
    for jobs in (1, 2):
        out = tmp_path / f"jobs{jobs}.json"
        assert main(["--clouds", "3", "--frames", "3", "--points-scale", "0.1", "--half-res",
                     "--jobs", str(jobs), "--json", str(out), "-q"]) == 0
        reports.append(json.loads(out.read_text()))
    for a, b in zip(reports[0]["cases"], reports[1]["cases"], strict=True):
        assert a["name"] == b["name"]
        ma, mb = dict(a["metrics"]["ours"]), dict(b["metrics"]["ours"])
        ma.pop("time_s"), mb.pop("time_s")
        assert ma == mb, a["name"]


# --------------------------------------------------------------------------- new metrics


class _With:
    """A scene (or anything) with some attributes added or replaced."""

    def __init__(self, base: object, **extra: object) -> None:
        self._base = base
        self.__dict__.update(extra)

    def __getattr__(self, name: str) -> object:
        return getattr(self._base, name)


def _oblique(p0: tuple[float, float], p1: tuple[float, float],
             normal: tuple[float, float], shift: float = 0.0) -> SimpleNamespace:
    n = np.asarray(normal)
    a, b = np.asarray(p0) + shift * n, np.asarray(p1) + shift * n
    return SimpleNamespace(normal=tuple(n), offset=float(n @ a), start=tuple(a), end=tuple(b))


def test_room_and_oblique_metrics() -> None:
    room = make_room("two_rooms", 4, chamfer=True, doors=0)
    cloud, truth = sample_cloud(room, 4, n_points=5_000, pose="upright")
    rec = truth_as_reconstruction(truth, cloud)
    (ow,) = truth.oblique_walls

    def score(**extra: object) -> dict[str, object]:
        scene = _With(rec.scene, **extra)
        return evaluate(SimpleNamespace(scene=scene, labels=rec.labels,
                                        element_index=rec.element_index,
                                        points_input=rec.points_input), truth, "cloud")

    rooms = [SimpleNamespace(polygon=r) for r in truth.rooms]
    m = score(rooms=rooms, oblique_walls=[_oblique(ow.p0, ow.p1, ow.normal)])
    assert m["room_iou"] == pytest.approx(1.0) and m["rooms_true"] == m["rooms_pred"] == 2
    assert m["oblique_found"] == 1.0 and m["oblique_true"] == 1
    # one room for the whole space: each true room's best IoU is its share of the footprint
    m = score(rooms=[], oblique_walls=[_oblique(ow.p0, ow.p1, (-ow.normal[0], -ow.normal[1]))])
    assert 0.2 < m["room_iou"] < 0.8 and m["rooms_pred"] == 0
    assert m["oblique_found"] == 1.0  # the normal's sign does not matter
    m = score(rooms=rooms[:1], oblique_walls=[_oblique(ow.p0, ow.p1, ow.normal, shift=0.2)])
    assert m["room_iou"] == pytest.approx(0.5) and m["oblique_found"] == 0.0  # 20 cm off
    # an axis wall is no match for the oblique one, and nothing makes NaN only without rooms
    no_rooms = evaluate(SimpleNamespace(scene=_With(rec.scene, rooms=None), labels=rec.labels,
                                        element_index=rec.element_index,
                                        points_input=rec.points_input), truth, "cloud")
    assert math.isnan(no_rooms["room_iou"]) and no_rooms["oblique_found"] == 0.0
    # the chamfer is never a recall candidate; partition faces are
    assert no_rooms["walls_true"] == len(truth.walls)


def test_wall_candidates_skip_slivers() -> None:
    room = make_room("rectangular", 0, inset="pillar")
    _, truth = sample_cloud(room, 0, n_points=2_000)
    short = [i for i, w in enumerate(truth.walls) if w.end - w.start < 0.3]
    candidates = wall_candidates(truth, "cloud")
    assert set(candidates) == set(range(len(truth.walls))) - set(short)
    assert wall_candidates(truth, "depth") == list(truth.visible_walls)
