"""``reconstruct`` end to end: determinism, the contract, errors, timings, the quick benchmark."""

from __future__ import annotations

import math
from typing import TYPE_CHECKING

import numpy as np
import pytest

from bench.metrics import evaluate
from manhattan_mesh.core.contract import scene_to_dict, validate_scene_dict
from manhattan_mesh.core.errors import InvalidInput, ReconstructionFailed
from manhattan_mesh.core.inputs import DepthFrame, PointCloud
from manhattan_mesh.core.params import Parameters
from manhattan_mesh.core.pipeline import reconstruct
from manhattan_mesh.core.scene import LABEL_WALL, Reconstruction
from manhattan_mesh.core.synthetic import QUICK_INTRINSICS, Case, benchmark_cases

if TYPE_CHECKING:
    from tests.core.pipeline.conftest import Run, Runs

KINDS = ("rectangular", "l_shaped", "alcove")
RUNS = [("cloud", k) for k in KINDS] + [("depth", k) for k in KINDS]
STAGES = ("prepare", "frame", "structure", "labels")


def _run(runs: Runs, kind: str, room: str) -> Run:
    return runs.cloud(room) if kind == "cloud" else runs.depth(room)


def _without_timings(document: dict) -> dict:
    return {k: v for k, v in document.items() if k != "timings_ms"}


@pytest.fixture(scope="module")
def again(runs: Runs) -> dict[str, tuple[Reconstruction, list[tuple[str, float]]]]:
    """The rectangular room reconstructed a second time, with its progress reports."""
    out = {}
    for kind in ("cloud", "depth"):
        calls: list[tuple[str, float]] = []
        rec = reconstruct(_run(runs, kind, "rectangular").data,
                          progress=lambda stage, fraction, c=calls: c.append((stage, fraction)))
        out[kind] = (rec, calls)
    return out


@pytest.mark.parametrize("kind", ["cloud", "depth"])
def test_same_input_gives_the_same_result(runs: Runs, again: dict, kind: str) -> None:
    first = _run(runs, kind, "rectangular").rec
    second, _ = again[kind]

    assert second.labels.tobytes() == first.labels.tobytes()
    assert second.element_index.tobytes() == first.element_index.tobytes()
    assert _without_timings(scene_to_dict(second.scene)) == _without_timings(
        scene_to_dict(first.scene)
    )
    assert second.scene.frame == first.scene.frame
    assert second.scene.walls == first.scene.walls


@pytest.mark.parametrize(("kind", "room"), RUNS)
def test_scene_validates_against_the_contract(runs: Runs, kind: str, room: str) -> None:
    run = _run(runs, kind, room)
    scene = run.rec.scene
    document = scene_to_dict(scene)

    validate_scene_dict(document)

    assert document["schema_version"] == "1" and document["units"] == "m"
    assert document["input"]["kind"] == ("points" if kind == "cloud" else "depth")
    assert document["input"]["points_in"] == run.data.n_samples
    assert 0 < document["input"]["points_used"] <= run.data.n_samples
    if kind == "depth":
        assert tuple(document["input"]["image_size"]) == (240, 320)
    ids = [e.id for e in scene.elements]
    assert ids[0] == "floor" and len(set(ids)) == len(ids)
    assert dict(scene.parameters) == Parameters().to_dict()


@pytest.mark.parametrize(
    "data",
    [np.zeros((500, 3)), [[0.0, 0.0, 0.0]] * 500, None, "room.ply"],
    ids=["ndarray", "list", "none", "path"],
)
def test_reconstruct_rejects_what_is_not_an_input(data: object) -> None:
    with pytest.raises(InvalidInput, match="DepthFrame or PointCloud"):
        reconstruct(data)  # type: ignore[arg-type]


@pytest.mark.parametrize(
    "gravity",
    [(0.0, 0.0, 0.0), (math.nan, 0.0, 1.0), (0.0, math.inf, 1.0), (0.0, 1.0), (1e-12, 0.0, 0.0)],
    ids=["zero", "nan", "inf", "two_values", "tiny"],
)
def test_reconstruct_rejects_an_unusable_gravity_hint(runs: Runs, gravity: tuple) -> None:
    with pytest.raises(InvalidInput, match="gravity"):
        reconstruct(runs.cloud("rectangular").data, gravity=gravity)


def _single_wall_frame() -> DepthFrame:
    """A camera looking at a flat wall 2 m ahead, pitched 10 degrees down at it."""
    intr = QUICK_INTRINSICS
    u, v = np.meshgrid(np.arange(320.0), np.arange(240.0))
    rays = np.stack([(u - intr.cx) / intr.fx, (v - intr.cy) / intr.fy, np.ones_like(u)], -1)
    normal = np.array([0.0, np.sin(np.radians(10.0)), -np.cos(np.radians(10.0))])
    depth = -2.0 / (rays @ normal)
    depth = np.round(depth + np.random.default_rng(0).normal(0.0, 0.002, depth.shape), 3)
    return DepthFrame(depth, intr)


def test_a_view_of_a_single_wall_gives_the_wall_and_an_inferred_floor() -> None:
    """Partial views give what was seen: one wall, and a floor below it all, inferred."""
    rec = reconstruct(_single_wall_frame())

    scene = rec.scene
    validate_scene_dict(scene_to_dict(scene))
    # Up is the camera's -y, turned 10 degrees with the wall it looks at.
    up_true = np.array([0.0, -np.cos(np.radians(10.0)), -np.sin(np.radians(10.0))])
    assert scene.frame.matrix[2] @ up_true > np.cos(np.radians(1.0))
    observed = [w for w in scene.walls if w.observed_fraction > 0]
    assert len(observed) == 1 and observed[0].observed_fraction > 0.9
    assert abs(abs(observed[0].offset) - 2.0) < 0.02
    assert not scene.floor.observed and scene.floor.inferred_from == "samples"
    assert any("no floor in view" in w for w in scene.warnings)
    # The floor is at or below (almost) everything seen.
    aligned = rec.points_input.reshape(-1, 3) @ scene.frame.matrix.T
    assert scene.floor.height <= np.nanpercentile(aligned[:, 2], 0.5)
    assert float(np.mean(rec.labels == LABEL_WALL)) > 0.95


def test_input_without_any_structure_plane_says_what_was_seen() -> None:
    """Scattered points (no surface at all), and a small cabinet alone (no structure)."""
    blob = np.random.default_rng(0).normal(size=(50_000, 3)) * [2.0, 2.0, 1.0]
    with pytest.raises(ReconstructionFailed, match="0 samples have a reliable normal"):
        reconstruct(PointCloud(blob))

    rng = np.random.default_rng(1)
    # Its top (0.36 m^2) is too small for a floor, its sides too low for walls.
    u, v = rng.uniform(0.0, 1.0, (2, 40_000))
    face = rng.integers(0, 5, 40_000)
    size = np.array([0.6, 0.6, 0.8])
    cabinet = np.select(
        [face[:, None] == k for k in range(5)],
        [np.column_stack([u, v, np.ones_like(u)]), np.column_stack([np.zeros_like(u), u, v]),
         np.column_stack([np.ones_like(u), u, v]), np.column_stack([u, np.zeros_like(u), v]),
         np.column_stack([u, np.ones_like(u), v])],
    ) * size + rng.normal(0.0, 0.002, (40_000, 3))
    with pytest.raises(ReconstructionFailed, match="no structure plane") as failure:
        reconstruct(PointCloud(cabinet))
    message = str(failure.value)
    assert "expected a floor, a wall" in message and "the largest vertical ones 0.3" in message


@pytest.mark.parametrize("kind", ["cloud", "depth"])
def test_timings_name_the_stages_and_progress_reports_them(again: dict, kind: str) -> None:
    rec, calls = again[kind]

    timings = dict(rec.scene.timings_ms)
    names = list(timings)
    assert set(STAGES) <= set(names)  # later stages (objects, ...) may follow
    assert [n for n in names if n in STAGES] == list(STAGES)
    assert all(math.isfinite(t) and t >= 0 for t in timings.values())
    stages = [s for s, _ in calls]
    assert stages[-1] == "done" and calls[-1][1] == 1.0
    assert list(dict.fromkeys(stages[:-1])) == names  # the same stages, in order
    fractions = [f for _, f in calls]
    assert fractions == sorted(fractions) and all(0.0 <= f <= 1.0 for f in fractions)


# --------------------------------------------------------------------------- the quick benchmark


_QUICK_CASES = benchmark_cases(seed=0, quick=True)
_KNOWN_MISSES: dict[str, str] = {}


def _case_param(case: Case) -> object:
    if case.name in _KNOWN_MISSES:
        mark = pytest.mark.xfail(strict=True, reason=_KNOWN_MISSES[case.name])
        return pytest.param(case, id=case.name, marks=mark)
    return pytest.param(case, id=case.name)


@pytest.mark.parametrize("case", [_case_param(c) for c in _QUICK_CASES])
def test_quick_benchmark_case_meets_the_targets(case: Case) -> None:
    """Every quick benchmark case on its own meets the per-case side of bench.metrics.TARGETS."""
    rec = reconstruct(case.data)
    m = evaluate(rec, case.truth, case.kind)
    assert m["up_ok"] and m["frame_deg"] < 0.3, m
    assert m["floor_cm"] < 1.0, m
    assert m["wall_recall"] == 1.0 and m["spurious"] == 0, m
    assert m["wall_cm"] < 1.0, m
    assert m["f1_structure"] >= 0.97, m
    if case.kind == "cloud":
        assert m["fp_iou"] >= 0.97 and m["ceiling_cm"] < 1.0, m
