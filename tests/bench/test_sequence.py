"""The sequence benchmark: its scoring of fused maps on the truth itself, and tiny runs."""

from __future__ import annotations

import json
from pathlib import Path
from types import SimpleNamespace

import numpy as np
import pytest

from bench.metrics import evaluate_sequence, truth_as_reconstruction
from bench.sequence import (
    CHECKS,
    KITCHEN_DIR,
    case_attributes,
    compare,
    floor_layers,
    main,
    make_case,
    run_real,
    time_fusion,
)
from manhattan_mesh.core.camera import Intrinsics
from manhattan_mesh.core.fusion import reconstruct_sequence
from manhattan_mesh.core.inputs import PointCloud
from manhattan_mesh.core.synthetic import make_room, posed_sequence

#: A 32x24 camera with the Kinect's field of view.
SMALL = Intrinsics(26.25, 26.25, 15.5, 11.5, 32, 24)


@pytest.fixture(scope="module")
def sequence_and_truth():
    room = make_room("l_shaped", 4, furniture="sparse")
    return posed_sequence(room, "turn", 6, rng=0, intrinsics=SMALL)


def _perfect(truth, quarter_turns: int = 0, tilt: bool = False) -> SimpleNamespace:
    """The truth dressed as a fused map (world input frame), its frame turned about up."""
    world = truth.in_world()
    cloud = PointCloud(np.zeros((world.n_samples, 3)))
    rec = truth_as_reconstruction(world, cloud)
    c, s = [(1, 0), (0, 1), (-1, 0), (0, -1)][quarter_turns % 4]
    g = np.array([[c, -s, 0], [s, c, 0], [0, 0, 1]], dtype=np.float64)
    if tilt:  # up is the truth's x: nothing compares
        g = np.array([[0, 0, 1], [0, 1, 0], [-1, 0, 0]], dtype=np.float64)
    rotation = g @ world.aligned_from_input
    frame = type(rec.scene.frame)(tuple(tuple(float(v) for v in row) for row in rotation),
                                  1.0, True, 1.0, "m")
    if tilt:
        scene = type(rec.scene)(input=rec.scene.input, frame=frame, floor=rec.scene.floor,
                                ceiling=rec.scene.ceiling, walls=rec.scene.walls,
                                footprint=rec.scene.footprint, objects=rec.scene.objects)
        return SimpleNamespace(reconstruction=type(rec)(scene, rec.labels, rec.element_index,
                                                        rec.points_input),
                               frame_labels={n: f.labels for n, f in
                                             zip(truth.names, truth.frames, strict=True)})
    walls = []
    for w in rec.scene.walls:  # p_est = G @ p_true
        a = w.axis_index
        b = int(np.argmax(np.abs(g[:2, a])))
        sign = int(np.sign(g[b, a]))
        other = int(np.sign(g[1 - b, 1 - a]))
        lo, hi = sorted((other * w.start, other * w.end))
        walls.append(type(w)(w.id, "xy"[b], sign * w.offset, sign * w.inward, lo, hi,
                             w.observed_fraction))
    objects = tuple(type(o)(id=o.id, center=tuple(float(v) for v in g @ np.asarray(o.center)),
                            size=tuple(float(v) for v in np.abs(g) @ np.asarray(o.size)),
                            label=o.label) for o in rec.scene.objects)
    footprint = tuple(tuple(float(v) for v in g[:2, :2] @ np.asarray(p))
                      for p in rec.scene.footprint)
    floor = rec.scene.floor
    scene = type(rec.scene)(input=rec.scene.input, frame=frame, floor=floor,
                            ceiling=rec.scene.ceiling, walls=tuple(walls), footprint=footprint,
                            objects=objects)
    labels = {name: f.labels for name, f in zip(truth.names, truth.frames, strict=True)}
    return SimpleNamespace(reconstruction=type(rec)(scene, rec.labels, rec.element_index,
                                                    rec.points_input),
                           frame_labels=labels)


@pytest.mark.parametrize("quarter_turns", [0, 1, 2, 3])
def test_the_truth_scores_perfectly_in_any_quarter_turn(sequence_and_truth,
                                                         quarter_turns: int) -> None:
    _, truth = sequence_and_truth
    m = evaluate_sequence(_perfect(truth, quarter_turns), truth)
    assert m["up_ok"] and m["frame_deg"] == pytest.approx(0.0, abs=1e-6)
    assert m["floor_cm"] == pytest.approx(0.0, abs=1e-6)
    assert m["wall_recall"] == 1.0 and m["wall_recall_all"] == 1.0 and m["spurious"] == 0
    assert m["wall_cm"] == pytest.approx(0.0, abs=1e-6)
    assert m["fp_iou"] == pytest.approx(1.0, abs=1e-3)
    assert m["f1_structure"] == 1.0
    if m["obj_true"]:
        assert m["obj_iou"] == pytest.approx(1.0) and m["obj_f1_25"] == 1.0
    assert m["obj_true_all"] >= m["obj_true"]


def test_a_wrong_up_or_missing_labels_score_as_failures(sequence_and_truth) -> None:
    _, truth = sequence_and_truth
    m = evaluate_sequence(_perfect(truth, tilt=True), truth)
    assert not m["up_ok"] and m["fp_iou"] == 0.0 and m["wall_recall"] == 0.0
    perfect = _perfect(truth)
    perfect.frame_labels = dict(list(perfect.frame_labels.items())[:3])  # half the frames
    m = evaluate_sequence(perfect, truth)
    assert 0.3 < m["f1_structure"] < 0.8  # unlabelled frames count as non-structure


def test_floor_layers_tell_a_doubled_floor() -> None:
    gen = np.random.default_rng(0)
    one = gen.normal(0.0, 0.004, 5000)
    assert len(floor_layers(one, 0.0)) == 1
    two = np.concatenate([one, gen.normal(0.05, 0.004, 3000)])
    assert floor_layers(two, 0.0) == pytest.approx([0.0, 0.05], abs=0.006)
    assert floor_layers(np.array([]), 0.0) == []


def test_cases_are_made_from_their_seed_alone() -> None:
    a = case_attributes(0, "walk", 3)
    assert a == case_attributes(0, "walk", 3) and a["path"] == "walk"
    seq_a, truth_a, _ = make_case(0, "turn", 1, 3)
    seq_b, truth_b, _ = make_case(0, "turn", 1, 3)
    assert np.array_equal(truth_a.world_from_room, truth_b.world_from_room)
    assert all(np.array_equal(x.world_from_camera, y.world_from_camera)
               for x, y in zip(seq_a, seq_b, strict=True))


def test_main_runs_a_tiny_benchmark(tmp_path: Path, capsys: pytest.CaptureFixture[str]) -> None:
    pytest.importorskip("manhattan_mesh.core.fusion")
    out = tmp_path / "sequence.json"
    assert main(["--cases", "1", "--frames", "2", "--no-timing", "--json", str(out), "-q"]) == 0
    text = capsys.readouterr().out
    for expected in ("360-degree turns (1 cases)", "walks along the walls (1 cases)",
                     "best frame", "footprint IoU", "object mIoU gain", "room=rectangular",
                     "Worst cases", "95% CI"):
        assert expected in text, expected
    report = json.loads(out.read_text())
    assert [(c["path"], c["index"]) for c in report["cases"]] == [("turn", 0), ("walk", 0)]
    for case in report["cases"]:
        assert "error" not in case
        assert len(case["frames"]) == 2 and "fp_iou" in case["single"]["best"]
        assert "frame_deg" in case["fused"] or "error" in case["fused"]
        assert all(rule(case) in (True, False, None) for rule in CHECKS.values())
    # the tables come back from the report alone
    assert main(["--tables", str(out)]) == 0
    again = capsys.readouterr().out
    assert "walks along the walls (1 cases)" in again and "from " + str(out) in again
    # a report against itself changes nothing; a case that lost its walls is a new failure
    assert "new failures: 0" in compare(report, report)
    worse = json.loads(out.read_text())
    worse["cases"][0]["fused"] = {"error": "ReconstructionFailed: x", "up_ok": False}
    changes = compare(report, worse)
    assert "new failures: 0" not in changes and worse["cases"][0]["name"] in changes


def test_fusion_is_timed_on_full_size_frames() -> None:
    pytest.importorskip("manhattan_mesh.core.fusion")
    timing = time_fusion(0, n_frames=2)
    assert timing["frames"] == 2 and timing["size"] == "640x480"
    assert timing["time_s"] > 0 and "error" not in timing


@pytest.mark.skipif(not KITCHEN_DIR.is_dir(), reason="the real kitchen sequence is not there")
def test_the_real_kitchen_reports_floor_walls_and_objects() -> None:
    pytest.importorskip("manhattan_mesh.core.fusion")
    text, report = run_real(quiet=True, frames=2)
    assert "floor:" in text and "walls (" in text and "objects (" in text
    assert "each frame alone (2 of 2" in text
    fused = report["fused"]
    assert fused["floor_layers"] >= 1 and fused["floor_residual_cm"] >= 0
    assert len(report["frames_alone"]) == 2


@pytest.mark.parametrize(("path", "index"), [("turn", 10), ("walk", 9)])
def test_walls_hidden_behind_furniture_are_found_from_where_the_cameras_stood(
        path: str, index: int) -> None:
    # Benchmark cases where furniture against the walls hides the floor before
    # them, and a window or a door shows planes beyond them: a wall faces the
    # side its samples were seen from. Judged by the floor beside them, half
    # the turn's walls and a wall of the walk were lost (recall 0.5 and 0.83,
    # footprint IoU 0.67 and 0.73).
    sequence, truth, _ = make_case(0, path, index, 24)
    metrics = evaluate_sequence(reconstruct_sequence(sequence), truth)
    assert metrics["wall_recall"] == 1.0
    assert metrics["fp_iou"] >= 0.78


@pytest.mark.parametrize(("path", "index"), [("turn", 16), ("turn", 2)])
def test_far_walls_of_a_turn_are_planes_of_the_map(path: str, index: int) -> None:
    # A turn's far walls (3-4 m away, 2 cm of depth noise) were slabs 15 cm
    # thick in the map before each frame was filtered on its surfaces: too
    # rough to be planes, so never walls (recall 0.67 and 0.8, footprint IoU
    # 0.68 and 0.97).
    sequence, truth, _ = make_case(0, path, index, 24)
    metrics = evaluate_sequence(reconstruct_sequence(sequence), truth)
    assert metrics["wall_recall"] == 1.0
    assert metrics["fp_iou"] >= 0.95

