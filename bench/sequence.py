"""Posed depth sequences fused into one map, against the room's truth and against each frame alone.

Each case is a furnished room of the generator (``core.synthetic.make_room``)
and a posed depth sequence through it (``core.synthetic.posed_sequence``): a
camera turning 360 degrees on the spot ("turn") or walking the loop 0.8-1.2 m
from the walls ("walk"), with pose noise per frame (1.5 cm and 1 degree, 2 cm
and 1 degree, or none) and the poses in a random world frame. The sequence
goes through ``core.fusion.reconstruct_sequence`` and is scored against the
room (``bench.metrics.evaluate_sequence``); every frame also goes alone
through ``core.pipeline.reconstruct`` and is scored against what it sees
(``bench.metrics.evaluate_frame_of_sequence``, the single-frame benchmark's
rules), and per case the best and the median frame are kept per metric. A
raised error is a failed case.

``--real`` runs the 7-Scenes kitchen sequence instead (49 real Kinect frames,
``../shared/data/real/7scenes_redkitchen_seq/``): the fused map's floor
(residual, number of floor layers), walls and objects, beside each frame
reconstructed alone.

Usage::

    python bench/sequence.py                                   # 30 turns + 30 walks, 24 frames
    python bench/sequence.py --jobs 2 --json sequence.json
    python bench/sequence.py --cases 2 --frames 12 --paths turn  # a quick look
    python bench/sequence.py --only room=l_shaped --only index=3 # one case
    python bench/sequence.py --compare sequence.json --json new.json
    python bench/sequence.py --tables sequence.json            # its tables again
    python bench/sequence.py --real --json kitchen.json         # the real kitchen

It prints, per path, the fused map beside the best and the median single
frame (medians over the cases of: frame error, floor and wall offset errors,
wall recall, footprint IoU, structure F1, object F1 at IoU 0.25 and mean IoU,
against what each sees and against the whole room); the targets with the
share of cases that miss each (Wilson 95 % intervals); a row per attribute
value; the time to fuse (frames per second, and 50 full-size frames into a
scene); and the worst cases with the command that makes each again. Angles
are degrees, lengths centimetres, times seconds.
"""

from __future__ import annotations

import argparse
import dataclasses
import json
import math
import platform
import sys
import time
from collections.abc import Callable, Iterable, Mapping, Sequence
from pathlib import Path
from typing import Any

REPO = Path(__file__).resolve().parents[1]
if str(REPO) not in sys.path:  # run as a script: make ``bench`` importable
    sys.path.insert(0, str(REPO))

import numpy as np  # noqa: E402
from numpy.typing import NDArray  # noqa: E402

from bench.accuracy import REAL_DIR, _fmt, _jsonable  # noqa: E402
from bench.metrics import (  # noqa: E402
    CUBE_ROTATIONS,
    PlainWall,
    evaluate_frame_of_sequence,
    evaluate_sequence,
    match_walls,
    object_candidates,
    plain_wall,
    snap_to_group,
    wall_in_truth_frame,
    wilson_interval,
    worst_axis_deg,
)
from bench.pool import parse_only, run_tasks  # noqa: E402
from manhattan_mesh.core.camera import CAMERA_PRESETS  # noqa: E402
from manhattan_mesh.core.errors import InvalidInput  # noqa: E402
from manhattan_mesh.core.inputs import DepthFrame  # noqa: E402
from manhattan_mesh.core.scene import LABEL_FLOOR  # noqa: E402
from manhattan_mesh.core.sequence import DepthSequence, FrameRef, check_pose  # noqa: E402
from manhattan_mesh.core.synthetic import (  # noqa: E402
    KINECT_INTRINSICS,
    QUICK_INTRINSICS,
    SEQUENCE_PATHS,
    SequenceTruth,
    make_room,
    posed_sequence,
)

#: Room kinds per path (a walk needs every part of the room twice its distance
#: to the walls wide: no alcove).
ROOMS: dict[str, tuple[str, ...]] = {
    "turn": ("rectangular", "l_shaped", "alcove", "t_shaped", "u_shaped"),
    "walk": ("rectangular", "l_shaped", "t_shaped", "u_shaped"),
}
FURNITURE = ("sparse", "normal", "living", "against_walls")
#: Pose noise levels: (translation sigma m, rotation sigma deg), and how often each is drawn.
NOISE: dict[str, tuple[float, float]] = {
    "1.5cm-1deg": (0.015, 1.0), "2cm-1deg": (0.02, 1.0), "none": (0.0, 0.0)}
NOISE_P = (0.6, 0.2, 0.2)
#: Version of the cases: change it when the generator of the cases changes.
CASES_VERSION = 1
_PATH_OFFSET = {"turn": 11, "walk": 12}
#: Rooms drawn for a case before it counts as failed to generate (a walk needs a free loop).
_ROOM_ATTEMPTS = 12

#: The issue's targets (synthetic sequences, 360 degrees, with pose noise).
FOOTPRINT_IOU_TARGET = 0.95
WALL_RECALL_TARGET = 0.98
STRUCTURE_F1_TARGET = 0.97
OBJECT_IOU_GAIN_TARGET = 0.15
FUSE_50_TARGET_S = 5.0
#: Frames of the timing run (full-size Kinect frames).
TIMING_FRAMES = 50
#: The real kitchen: a floor-labelled point within this of the plane is on it, m.
REAL_FLOOR_RESIDUAL_TARGET_CM = 1.5

#: (label, metric key, higher is better) of the comparison table.
METRICS: tuple[tuple[str, str, bool], ...] = (
    ("frame error deg", "frame_deg", False),
    ("floor error cm", "floor_cm", False),
    ("wall offset cm", "wall_cm", False),
    ("wall recall (seen)", "wall_recall", True),
    ("wall recall (room)", "wall_recall_all", True),
    ("spurious walls", "spurious", False),
    ("footprint IoU", "fp_iou", True),
    ("structure F1", "f1_structure", True),
    ("object F1@.25 (seen)", "obj_f1_25", True),
    ("object mean IoU (seen)", "obj_iou", True),
    ("object F1@.25 (room)", "obj_f1_25_all", True),
    ("object mean IoU (room)", "obj_iou_all", True),
    ("plane residual cm", "residual_cm", False),
    ("time s", "time_s", False),
)
#: Metrics whose NaN means a failure (counted as the worst value), not "does not apply".
_WORST_IF_NAN = {"frame_deg": math.inf, "floor_cm": math.inf, "fp_iou": 0.0,
                 "f1_structure": 0.0, "wall_recall_all": 0.0}
#: Per-sample metric keys kept in the report, per frame and for the fused map.
KEPT = ("frame_deg", "up_ok", "floor_cm", "wall_cm", "wall_recall", "walls_matched",
        "walls_true", "wall_recall_all", "spurious", "n_walls", "fp_iou", "f1_structure",
        "f1_floor", "f1_wall", "residual_cm", "obj_true", "obj_pred", "obj_iou",
        "obj_iou_sum", "obj_hit25", "obj_pred_hit25", "obj_f1_25", "f1_object",
        "obj_true_all", "obj_pred_all", "obj_iou_all", "obj_iou_sum_all", "obj_hit25_all",
        "obj_pred_hit25_all", "obj_f1_25_all", "n_objects", "time_s", "error")


def _finite(values: Iterable[Any]) -> list[float]:
    out = []
    for v in values:
        if v is None:
            continue
        f = float(v)
        if math.isfinite(f):
            out.append(f)
    return out


def _value(m: Mapping[str, Any], key: str) -> float:
    """A metric of a case; a failure's NaN (or a raised case) counted as its worst value."""
    v = m.get(key)
    f = math.nan if v is None else float(v)
    if math.isnan(f) and (key in _WORST_IF_NAN or "error" in m):
        higher = next((h for _, k, h in METRICS if k == key), True)
        return _WORST_IF_NAN.get(key, 0.0 if higher else math.inf)
    return f


def _median(values: Iterable[float]) -> float:
    finite = [v for v in values if not math.isnan(v)]
    return float(np.median(finite)) if finite else math.nan


# --------------------------------------------------------------------------- cases


def case_attributes(seed: int, path: str, index: int) -> dict[str, str]:
    """The attributes of case ``index`` of ``path``, without making it."""
    gen = np.random.default_rng((seed, _PATH_OFFSET[path], index))
    kinds = ROOMS[path]
    return {"path": path, "room": kinds[index % len(kinds)],
            "furniture": FURNITURE[int(gen.integers(len(FURNITURE)))],
            "noise": str(gen.choice(list(NOISE), p=NOISE_P))}


def case_name(path: str, index: int, attrs: Mapping[str, str]) -> str:
    return f"{path}{index:03d}-{attrs['room']}-{attrs['furniture']}-{attrs['noise']}"


def make_case(seed: int, path: str, index: int, n_frames: int, full_res: bool = False
              ) -> tuple[DepthSequence, SequenceTruth, dict[str, str]]:
    """Case ``index`` of ``path``: its room and sequence, from ``(seed, path, index)`` alone.

    A room whose walk has no free loop (furniture in the way) is drawn again,
    up to ``_ROOM_ATTEMPTS`` times.
    """
    attrs = case_attributes(seed, path, index)
    intrinsics = KINECT_INTRINSICS if full_res else QUICK_INTRINSICS
    error: Exception | None = None
    for attempt in range(_ROOM_ATTEMPTS):
        gen = np.random.default_rng((seed, _PATH_OFFSET[path], index, attempt, CASES_VERSION))
        room = make_room(attrs["room"], gen, furniture=attrs["furniture"])
        try:
            sequence, truth = posed_sequence(room, path, n_frames, rng=gen,  # type: ignore[arg-type]
                                             pose_noise=NOISE[attrs["noise"]],
                                             intrinsics=intrinsics)
        except InvalidInput as exc:
            error = exc
            continue
        return sequence, truth, attrs
    raise InvalidInput(f"no room of case {path} {index} takes its camera path: {error}")


# --------------------------------------------------------------------------- methods


def load_fusion() -> tuple[Callable[[DepthSequence], Any] | None, str]:
    """``core.fusion.reconstruct_sequence``, or None and why not."""
    try:
        from manhattan_mesh.core.fusion import reconstruct_sequence
    except Exception as exc:  # absent, or still being written
        return None, f"manhattan_mesh.core.fusion.reconstruct_sequence is not available ({exc})"
    return (lambda sequence: reconstruct_sequence(sequence)), "manhattan_mesh.core.fusion"


def load_single() -> tuple[Callable[[Any], Any] | None, str]:
    """``core.pipeline.reconstruct`` for one frame, or None and why not."""
    try:
        from manhattan_mesh.core.pipeline import reconstruct
    except Exception as exc:
        return None, f"manhattan_mesh.core.pipeline.reconstruct is not available ({exc})"
    return (lambda frame: reconstruct(frame)), "manhattan_mesh.core.pipeline"


def _kept(metrics: Mapping[str, Any]) -> dict[str, Any]:
    return {k: metrics[k] for k in KEPT if k in metrics}


def _timed(method: Callable[[Any], Any], data: Any) -> tuple[Any | None, str | None, float]:
    start = time.perf_counter()
    try:
        out = method(data)
    except Exception as exc:  # a failure is a result here, not a crash of the benchmark
        return None, f"{type(exc).__name__}: {exc}", time.perf_counter() - start
    return out, None, time.perf_counter() - start


def single_summary(frames: Sequence[Mapping[str, Any]]) -> dict[str, dict[str, float]]:
    """A case's single frames: per metric the best and the median frame (failures count as
    worst), and the object mean IoU pooled over every frame's objects (``pooled``)."""
    best, median = {}, {}
    for _, key, higher in METRICS:
        values = [_value(f, key) for f in frames]
        finite = [v for v in values if not math.isnan(v)]
        if not finite:
            best[key] = median[key] = math.nan
            continue
        best[key] = max(finite) if higher else min(finite)
        median[key] = float(np.median(finite))
    pooled = {}
    for suffix in ("", "_all"):
        true = sum(float(f.get(f"obj_true{suffix}") or 0) for f in frames)
        iou = sum(float(f.get(f"obj_iou_sum{suffix}") or 0) for f in frames)
        pooled[f"obj_iou{suffix}"] = iou / true if true else math.nan
    return {"best": best, "median": median, "pooled": pooled}


@dataclasses.dataclass(frozen=True)
class Config:
    """What every worker needs to make and run a case."""

    seed: int
    n_frames: int
    full_res: bool
    fused: bool
    single: bool


_CONFIG: Config | None = None
_FUSION: Callable[[DepthSequence], Any] | None = None
_SINGLE: Callable[[Any], Any] | None = None


def _init_worker(config: Config) -> None:
    global _CONFIG, _FUSION, _SINGLE
    _CONFIG = config
    _FUSION = load_fusion()[0] if config.fused else None
    _SINGLE = load_single()[0] if config.single else None


def run_task(task: tuple[str, int]) -> dict[str, Any]:
    """Make one case; fuse it and reconstruct each frame alone; score both."""
    assert _CONFIG is not None
    path, index = task
    attrs = case_attributes(_CONFIG.seed, path, index)
    out: dict[str, Any] = {"name": case_name(path, index, attrs), "path": path,
                           "index": index, "family": attrs}
    start = time.perf_counter()
    try:
        sequence, truth, _ = make_case(_CONFIG.seed, path, index, _CONFIG.n_frames,
                                       _CONFIG.full_res)
    except Exception as exc:  # the generator failed: a failed case
        out["gen_s"] = time.perf_counter() - start
        out["error"] = f"generation failed: {type(exc).__name__}: {exc}"
        return out
    out["gen_s"] = time.perf_counter() - start
    out["frames_n"] = len(sequence)
    out["truth"] = {"walls": len(truth.truth.walls), "walls_seen": len(truth.truth.visible_walls),
                    "objects": len(object_candidates(truth.truth, "cloud")[0]),
                    "objects_seen": len(object_candidates(truth.truth, "depth")[0])}
    if _FUSION is not None:
        fused, error, elapsed = _timed(_FUSION, sequence)
        if fused is None:
            out["fused"] = {"error": error, "time_s": elapsed, "up_ok": False}
        else:
            metrics = _kept(evaluate_sequence(fused, truth))
            metrics["time_s"] = elapsed
            metrics["frames_per_s"] = len(sequence) / elapsed if elapsed > 0 else math.nan
            out["fused"] = metrics
    if _SINGLE is not None:
        frames = []
        for frame, own in zip(sequence, truth.frames, strict=True):
            rec, error, elapsed = _timed(_SINGLE, frame.depth)
            if rec is None:
                frames.append({"error": error, "time_s": elapsed, "up_ok": False})
                continue
            try:
                metrics = _kept(evaluate_frame_of_sequence(rec, own))
            except Exception as exc:  # scoring a strange scene must not stop the run
                metrics = {"error": f"scoring failed: {type(exc).__name__}: {exc}"}
            metrics["time_s"] = elapsed
            frames.append(metrics)
        out["frames"] = frames
        out["single"] = single_summary(frames)
    return _jsonable(out)


def select(seed: int, paths: Sequence[str], n_cases: int,
           only: Mapping[str, set[str]]) -> list[tuple[str, int]]:
    tasks = []
    for path in paths:
        for i in range(n_cases):
            have = {**case_attributes(seed, path, i), "index": str(i)}
            if all(have.get(key) in values for key, values in only.items()):
                tasks.append((path, i))
    return tasks


def run_all(tasks: Sequence[tuple[str, int]], config: Config, jobs: int,
            progress: Callable[[int, dict[str, Any]], None] | None = None
            ) -> list[dict[str, Any]]:
    """Every task's result, in task order; ``jobs`` > 1 runs them in worker processes."""
    return run_tasks(tasks, run_task, _init_worker, (config,), jobs,
                     ["__main__", "manhattan_mesh.core.synthetic", "bench.metrics",
                      "manhattan_mesh.core.pipeline"], progress)


# --------------------------------------------------------------------------- statistics


def _has_noise(r: Mapping[str, Any]) -> bool:
    return r["family"].get("noise") != "none"


#: How the fused map's object mean IoU is compared with the single frames': name ->
#: (fused metric, single-frame statistic, its metric). "room", the target's: every object of
#: the room, against the frame that maps them best. "best seen": each frame against what it
#: sees (the single-frame benchmark's rule), its best frame; a frame that sees one object
#: well scores near 1, so this one cannot show a gain of 0.15. "pooled seen": the same, pooled
#: over every frame's objects, as the single-frame benchmark pools its cases.
GAINS: dict[str, tuple[str, str, str]] = {
    "room": ("obj_iou_all", "best", "obj_iou_all"),
    "best seen": ("obj_iou", "best", "obj_iou"),
    "pooled seen": ("obj_iou", "pooled", "obj_iou"),
}


def _gain(r: Mapping[str, Any], how: str = "room") -> float:
    """Fused object mean IoU minus the single frames' (``GAINS``); NaN without objects."""
    fused, single = r.get("fused"), r.get("single")
    fused_key, statistic, single_key = GAINS[how]
    count = r.get("truth", {}).get("objects" if fused_key.endswith("_all") else "objects_seen")
    if fused is None or single is None or not count:
        return math.nan
    other = single[statistic].get(single_key)
    other = math.nan if other is None else float(other)
    return _value(fused, fused_key) - (0.0 if math.isnan(other) else other)


#: Per-case checks of the targets: name -> (case -> pass, None = does not apply).
CHECKS: dict[str, Callable[[Mapping[str, Any]], bool | None]] = {
    "error": lambda r: None if "fused" not in r and "error" not in r
    else "error" not in r and "error" not in r.get("fused", {}),
    "footprint": lambda r: None if "fused" not in r
    else _value(r["fused"], "fp_iou") >= FOOTPRINT_IOU_TARGET,
    "walls": lambda r: None if "fused" not in r or not r["fused"].get("walls_true", 1)
    else _value(r["fused"], "wall_recall") >= WALL_RECALL_TARGET,
    "structure": lambda r: None if "fused" not in r
    else _value(r["fused"], "f1_structure") >= STRUCTURE_F1_TARGET,
    "objects": lambda r: None if math.isnan(_gain(r)) else _gain(r) >= OBJECT_IOU_GAIN_TARGET,
}
#: (target label, check, rule, metric, its bound): the value is the median over the cases,
#: but for wall recall, pooled over every wall the frames see (as the family benchmark pools).
TARGETS: tuple[tuple[str, str, str, str, float], ...] = (
    ("footprint IoU", "footprint", f"median >= {FOOTPRINT_IOU_TARGET}", "fp_iou",
     FOOTPRINT_IOU_TARGET),
    ("wall recall", "walls", f"pooled >= {WALL_RECALL_TARGET} (seen walls)", "wall_recall",
     WALL_RECALL_TARGET),
    ("structure F1", "structure", f"median >= {STRUCTURE_F1_TARGET}", "f1_structure",
     STRUCTURE_F1_TARGET),
    ("object mIoU gain", "objects", f"median >= +{OBJECT_IOU_GAIN_TARGET} over best frame",
     "gain", OBJECT_IOU_GAIN_TARGET),
)


def _case_metric(r: Mapping[str, Any], metric: str) -> float:
    if metric == "gain":
        return _gain(r)
    if metric.startswith("gain:"):
        return _gain(r, metric.removeprefix("gain:"))
    if "fused" not in r:
        return math.nan
    return _value(r["fused"], metric)


def _pct(x: float) -> str:
    return "-" if math.isnan(x) else f"{100 * x:.1f}"


def _ci(ci: tuple[float, float]) -> str:
    lo, hi = ci
    return "-" if math.isnan(lo) else f"[{100 * lo:.1f}-{100 * hi:.1f}]"


def comparison_table(title: str, results: Sequence[Mapping[str, Any]]) -> str:
    """Per metric: the fused map's median over the cases beside the best and median frame's."""
    head = (f"{'metric':<26}{'fused':>9}{'best frame':>12}{'median frame':>14}"
            f"{'fused>best':>12}")
    lines = [title, head, "-" * len(head)]
    cases = [r for r in results if "error" not in r]
    for label, key, higher in METRICS:
        fused = [_value(r["fused"], key) for r in cases if "fused" in r]
        best = [float(r["single"]["best"][key]) if r["single"]["best"].get(key) is not None
                else math.nan for r in cases if "single" in r]
        median = [float(r["single"]["median"][key])
                  if r["single"]["median"].get(key) is not None else math.nan
                  for r in cases if "single" in r]
        pairs = [(_value(r["fused"], key), r["single"]["best"].get(key)) for r in cases
                 if "fused" in r and "single" in r]
        better = [] if key == "time_s" else [
            (f > b) if higher else (f < b) for f, b in pairs
            if b is not None and not math.isnan(f) and not math.isnan(float(b))]
        spec = ".4f" if key in ("frame_deg",) else ".3f"
        lines.append(f"{label:<26}{_fmt(_median(fused), spec, 9)}{_fmt(_median(best), spec, 12)}"
                     f"{_fmt(_median(median), spec, 14)}"
                     f"{(f'{sum(better)}/{len(better)}' if better else '-'):>12}")
    lines.append("  medians over the cases; 'best frame' is each case's best single frame per "
                 "metric, 'fused>best' how many cases the fused map beats it in")
    return "\n".join(lines)


def target_rows(results: Sequence[Mapping[str, Any]]) -> list[dict[str, Any]]:
    """Each target over the cases with pose noise: median, cases that miss it, Wilson interval."""
    noisy = [r for r in results if _has_noise(r)]
    rows = []
    for label, check, rule, metric, bound in TARGETS:
        verdicts = [CHECKS[check](r) for r in noisy]
        applies = [v for v in verdicts if v is not None]
        missed = sum(1 for v in applies if not v)
        if check == "walls":
            value = group_row(noisy)["recall"]
        else:
            value = _median(_case_metric(r, metric) for r in noisy
                            if CHECKS[check](r) is not None)
        ok = not math.isnan(value) and value >= bound
        rows.append({"target": label, "rule": rule, "value": value, "n": len(applies),
                     "missed": missed, "missed_rate": missed / len(applies) if applies
                     else math.nan, "missed_ci": wilson_interval(missed, len(applies)),
                     "pass": ok and bool(applies)})
    for how in GAINS:  # the other ways to compare objects, beside the target's
        if how == "room":
            continue
        gains = [g for g in (_gain(r, how) for r in noisy) if not math.isnan(g)]
        missed = sum(1 for g in gains if g < OBJECT_IOU_GAIN_TARGET)
        rows.append({"target": f"  gain, {how}", "rule": "median (no target)",
                     "value": _median(gains),
                     "n": len(gains), "missed": missed,
                     "missed_rate": missed / len(gains) if gains else math.nan,
                     "missed_ci": wilson_interval(missed, len(gains)), "pass": None})
    errors = sum(1 for r in noisy if CHECKS["error"](r) is False)
    rows.append({"target": "errors", "rule": "none", "value": math.nan, "n": len(noisy),
                 "missed": errors, "missed_rate": errors / len(noisy) if noisy else math.nan,
                 "missed_ci": wilson_interval(errors, len(noisy)), "pass": errors == 0})
    return rows


def targets_table(title: str, rows: Sequence[Mapping[str, Any]]) -> str:
    head = (f"  {'target':<22}{'rule':<40}{'value':>8}{'missed':>9}{'%':>7}{'95% CI %':>14}")
    lines = [title, head]
    for r in rows:
        verdict = "" if r["pass"] is None else "PASS" if r["pass"] else "MISS"
        lines.append(f"  {r['target']:<22}{r['rule']:<40}{_fmt(r['value'], '.3f', 8)}"
                     f"{str(r['missed']) + '/' + str(r['n']):>9}{_pct(r['missed_rate']):>7}"
                     f"{_ci(r['missed_ci']):>14}  {verdict}")
    lines.append("  over the cases with pose noise; PASS when the value meets the target; "
                 "'missed': cases that do not (each its own). Object gains: fused mean IoU minus "
                 "the single frames'; the target's: every object of the room, against the frame "
                 "that maps them best; 'best seen': each frame against what it sees; 'pooled "
                 "seen': the same pooled over the frames")
    return "\n".join(lines)


def group_row(rows: Sequence[Mapping[str, Any]]) -> dict[str, Any]:
    """The attribute table's numbers over some cases."""
    fused = [r["fused"] for r in rows if "fused" in r]
    matched = sum(int(f.get("walls_matched") or 0) for f in fused)
    true = sum(int(f.get("walls_true") or 0) for f in fused)
    obj_true = sum(float(f.get("obj_true_all") or 0) for f in fused)
    return {
        "n": len(rows),
        "fp": _median(_value(f, "fp_iou") for f in fused),
        "fp_missed": sum(1 for r in rows if CHECKS["footprint"](r) is False),
        "recall": matched / true if true else math.nan,
        "recall_missed": sum(1 for r in rows if CHECKS["walls"](r) is False),
        "f1": _median(_value(f, "f1_structure") for f in fused),
        "f1_missed": sum(1 for r in rows if CHECKS["structure"](r) is False),
        "miou": sum(float(f.get("obj_iou_sum_all") or 0) for f in fused) / obj_true
        if obj_true else math.nan,
        "miou_best": _median(float(r["single"]["best"]["obj_iou_all"])
                             if r.get("single")
                             and r["single"]["best"].get("obj_iou_all") is not None
                             else math.nan for r in rows),
        "gain": _median(_gain(r) for r in rows),
        "gain_missed": sum(1 for r in rows if CHECKS["objects"](r) is False),
        "errors": sum(1 for r in rows if CHECKS["error"](r) is False),
        "fuse_s": _median(float(f["time_s"]) for f in fused if "time_s" in f),
        "fps": _median(float(f.get("frames_per_s") or math.nan) for f in fused),
    }


_GROUP_COLUMNS: tuple[tuple[str, int, Callable[[dict[str, Any]], str]], ...] = (
    ("n", 4, lambda s: str(s["n"])),
    ("fpIoU", 7, lambda s: _fmt(s["fp"], ".3f", 7).strip()),
    ("<.95", 5, lambda s: str(s["fp_missed"])),
    ("recall", 7, lambda s: _fmt(s["recall"], ".3f", 7).strip()),
    ("<.98", 5, lambda s: str(s["recall_missed"])),
    ("F1str", 7, lambda s: _fmt(s["f1"], ".3f", 7).strip()),
    ("<.97", 5, lambda s: str(s["f1_missed"])),
    ("mIoU", 6, lambda s: _fmt(s["miou"], ".3f", 6).strip()),
    ("best1", 6, lambda s: _fmt(s["miou_best"], ".3f", 6).strip()),
    ("gain", 7, lambda s: _fmt(s["gain"], "+.3f", 7).strip()),
    ("<.15", 5, lambda s: str(s["gain_missed"])),
    ("err", 4, lambda s: str(s["errors"])),
    ("fuse s", 7, lambda s: _fmt(s["fuse_s"], ".2f", 7).strip()),
    ("fr/s", 6, lambda s: _fmt(s["fps"], ".1f", 6).strip()),
)


def attribute_table(title: str, results: Sequence[Mapping[str, Any]]) -> str:
    """One row per attribute value after an "all" row: the fused maps; their object mean
    IoU over the room's objects (pooled) beside the best single frame's ('best1', median) and
    the gain over it (median)."""
    width = 26
    head = "value".ljust(width) + "".join(h.rjust(w) for h, w, _ in _GROUP_COLUMNS)
    lines = [title, head, "-" * len(head)]

    def line(label: str, rows: Sequence[Mapping[str, Any]]) -> str:
        s = group_row(rows)
        return label[:width].ljust(width) + "".join(c(s).rjust(w) for _, w, c in _GROUP_COLUMNS)

    lines.append(line("all", results))
    keys = [k for k in ("room", "furniture", "noise") if any(k in r["family"] for r in results)]
    for key in keys:
        values = sorted({r["family"][key] for r in results})
        for value in values:
            rows = [r for r in results if r["family"].get(key) == value]
            lines.append(line(f"{key}={value}", rows))
    return "\n".join(lines)


def reproduce(seed: int, r: Mapping[str, Any], n_frames: int) -> str:
    return (f"python bench/sequence.py --seed {seed} --paths {r['path']} --frames {n_frames} "
            f"--cases {r['index'] + 1} --only index={r['index']}")


def worst_cases(results: Sequence[Mapping[str, Any]], seed: int, n_frames: int,
                count: int = 5) -> str:
    lines = ["Worst cases"]
    for label, check, _, metric, _ in TARGETS:
        off = [(_case_metric(r, metric), r) for r in results if CHECKS[check](r) is False]
        off.sort(key=lambda vr: vr[0])
        lines.append(f"  {label}: {len(off)} case(s) off target" + (":" if off else ""))
        for value, r in off[:count]:
            lines.append(f"    {r['name']:<48} {value:.4g}")
            lines.append(f"      {reproduce(seed, r, n_frames)}")
    errors = [r for r in results if CHECKS["error"](r) is False]
    lines.append(f"  errors: {len(errors)}" + (":" if errors else ""))
    for r in errors[:count]:
        message = r.get("error") or r.get("fused", {}).get("error", "")
        lines.append(f"    {r['name']:<48} {message[:100]}")
        lines.append(f"      {reproduce(seed, r, n_frames)}")
    return "\n".join(lines)


def compare(old: Mapping[str, Any], new: Mapping[str, Any]) -> str:
    """Cases whose checks changed between two --json reports: new failures first."""
    before = {(c["path"], c["index"]): c for c in old.get("cases", [])}
    failures: list[str] = []
    fixes: list[str] = []
    for case in new.get("cases", []):
        previous = before.get((case["path"], case["index"]))
        if previous is None:
            continue
        for check, rule in CHECKS.items():
            was, now = rule(previous), rule(case)
            if was is None or now is None or was == now:
                continue
            (failures if was and not now else fixes).append(f"  {check:<10} {case['name']}")
    same = all(old.get(k) == new.get(k) for k in ("seed", "cases_version", "n_frames"))
    return "\n".join(["Changes against the old report"
                      + ("" if same else " (different seed, frames or cases: cases differ!)"),
                      f" new failures: {len(failures)}", *failures,
                      f" new passes: {len(fixes)}", *fixes])


# --------------------------------------------------------------------------- timing


def time_fusion(seed: int, n_frames: int = TIMING_FRAMES) -> dict[str, Any]:
    """Seconds to fuse ``n_frames`` full-size (640x480) frames of a turn into a scene."""
    fusion, note = load_fusion()
    if fusion is None:
        return {"skipped": note}
    room = make_room("rectangular", np.random.default_rng((seed, 13)), furniture="normal")
    sequence, _ = posed_sequence(room, "turn", n_frames, rng=np.random.default_rng((seed, 14)),
                                 intrinsics=KINECT_INTRINSICS)
    frames = list(sequence)  # rendered before the clock starts
    warm = DepthSequence.of(frames[:2], source="warm-up")
    _timed(fusion, warm)  # imports and caches, outside the measurement
    whole = DepthSequence.of(frames, source=sequence.source)
    _, error, elapsed = _timed(fusion, whole)
    out: dict[str, Any] = {"frames": n_frames, "size": "640x480", "time_s": elapsed,
                           "frames_per_s": n_frames / elapsed if elapsed > 0 else math.nan,
                           "pass": error is None and elapsed <= FUSE_50_TARGET_S}
    if error is not None:
        out["error"] = error
    return out


def timing_lines(results: Sequence[Mapping[str, Any]], timing: Mapping[str, Any]) -> str:
    fused = [r["fused"] for r in results if "fused" in r and "error" not in r["fused"]]
    single = [f["time_s"] for r in results for f in r.get("frames", []) if "time_s" in f]
    lines = ["Time"]
    if fused:
        lines.append(f"  fusing a case: median {_median(f['time_s'] for f in fused):.2f} s, "
                     f"{_median(f['frames_per_s'] for f in fused):.1f} frames/s "
                     f"(slowest {max(f['time_s'] for f in fused):.2f} s)")
    if single:
        lines.append(f"  one frame alone: median {_median(single):.3f} s")
    if "skipped" in timing:
        lines.append(f"  {TIMING_FRAMES} frames into a scene: skipped: {timing['skipped']}")
    elif timing:
        verdict = "PASS" if timing["pass"] else "MISS"
        lines.append(f"  {timing['frames']} frames ({timing['size']}) fused into a scene in "
                     f"{timing['time_s']:.2f} s ({timing['frames_per_s']:.1f} frames/s; target "
                     f"<= {FUSE_50_TARGET_S:g} s)  {verdict}"
                     + (f"  !! {timing['error'][:80]}" if "error" in timing else ""))
    return "\n".join(lines)


# --------------------------------------------------------------------------- the real kitchen

#: The 7-Scenes kitchen sequence (``../shared/data/real/MANIFEST.md``): Kinect v1 depth in
#: millimetres, K = 585, 585, 320, 240.
KITCHEN_DIR = REAL_DIR / "7scenes_redkitchen_seq"
KITCHEN_INTRINSICS = CAMERA_PRESETS["7scenes"].intrinsics
KITCHEN_DEPTH_SCALE = CAMERA_PRESETS["7scenes"].depth_scale
#: Floor layers: heights of floor-labelled points in bins of this, m; a layer is a local
#: maximum over +-FLOOR_LAYER_GAP_M holding FLOOR_LAYER_SHARE of the highest one's count.
FLOOR_BIN_M = 0.005
FLOOR_LAYER_GAP_M = 0.03
FLOOR_LAYER_SHARE = 0.15
FLOOR_BAND_M = 0.15
#: A table: a free-standing object (no wall it is attached to) whose top is this high
#: above the floor, m, at least this wide both ways, m, and this large, m^2 (a table seen
#: from one side is a narrow box).
TABLE_TOP_RANGE_M = (0.6, 0.95)
TABLE_MIN_SIDE_M = 0.3
TABLE_MIN_AREA_M2 = 0.25


def load_kitchen(directory: Path = KITCHEN_DIR) -> tuple[DepthSequence, str]:
    """The kitchen sequence as a DepthSequence, and what read it.

    Through ``core.readers.sequence.read_sequence`` when it is there, else a
    local reader of the 7-Scenes layout (``frame-NNNNNN.depth.png`` uint16 mm,
    ``frame-NNNNNN.pose.txt`` 4x4 camera-to-world), frames read lazily.
    """
    try:
        from manhattan_mesh.core.readers.sequence import (
            read_sequence,
        )
    except ImportError:
        pass
    else:
        return (read_sequence(directory, intrinsics=KITCHEN_INTRINSICS,
                              depth_scale=KITCHEN_DEPTH_SCALE),
                "manhattan_mesh.core.readers.sequence")
    from PIL import Image

    def loader(path: Path) -> Callable[[], DepthFrame]:
        def load() -> DepthFrame:
            with Image.open(path) as image:
                raw = np.asarray(image, dtype=np.float64)
            return DepthFrame(raw / KITCHEN_DEPTH_SCALE, KITCHEN_INTRINSICS, source=str(path))
        return load

    refs = []
    for depth in sorted(directory.glob("frame-*.depth.png")):
        name = depth.name.removesuffix(".depth.png")
        pose = check_pose(np.loadtxt(directory / f"{name}.pose.txt"), name)
        refs.append(FrameRef(name, pose, loader(depth)))
    return DepthSequence(tuple(refs), str(directory), "7scenes"), "a local 7-Scenes reader"


def floor_layers(heights: NDArray[np.float64], floor: float) -> list[float]:
    """Heights of the distinct floor layers among floor-labelled samples (aligned z, m).

    A fused floor doubled by pose errors shows two layers a few centimetres apart.
    """
    z = heights[np.isfinite(heights)]
    z = z[np.abs(z - floor) <= FLOOR_BAND_M]
    if len(z) == 0:
        return []
    edges = np.arange(floor - FLOOR_BAND_M, floor + FLOOR_BAND_M + FLOOR_BIN_M, FLOOR_BIN_M)
    counts, _ = np.histogram(z, bins=edges)
    reach = max(1, round(FLOOR_LAYER_GAP_M / FLOOR_BIN_M))
    padded = np.pad(counts, reach)
    window = np.lib.stride_tricks.sliding_window_view(padded, 2 * reach + 1).max(axis=1)
    maxima = np.flatnonzero((counts == window) & (counts >= FLOOR_LAYER_SHARE * counts.max())
                            & (counts > 0))
    # plateaus: one layer per run of equal neighbouring maxima
    peaks = [int(p) for k, p in enumerate(maxima) if k == 0 or p - maxima[k - 1] > reach]
    return [float(edges[p] + FLOOR_BIN_M / 2) for p in peaks]


def floor_report(rec: Any) -> dict[str, Any]:
    """A reconstruction's floor: its height, the residual of its floor-labelled samples, layers."""
    scene = rec.scene
    labels = np.asarray(rec.labels).reshape(-1)
    points = np.asarray(rec.points_input, dtype=np.float64).reshape(-1, 3)
    z = points[labels == LABEL_FLOOR] @ np.asarray(scene.frame.matrix, dtype=np.float64)[2]
    z = z[np.isfinite(z)]
    floor = float(scene.floor.height)
    return {"floor_m": floor, "floor_observed": bool(getattr(scene.floor, "observed", True)),
            "floor_samples": len(z),
            "floor_residual_cm": 100 * float(np.median(np.abs(z - floor))) if len(z)
            else math.nan,
            "floor_layers": len(floor_layers(z, floor))}


def _wall_row(w: Any) -> dict[str, Any]:
    return {"id": w.id, "axis": w.axis, "offset_m": float(w.offset), "inward": int(w.inward),
            "start_m": float(w.start), "end_m": float(w.end),
            "length_m": float(w.end - w.start), "observed": float(w.observed_fraction)}


def _object_row(c: Any, floor: float) -> dict[str, Any]:
    lo, hi = c.lo, c.hi
    table = (c.label == "object" and c.attached_to is None
             and TABLE_TOP_RANGE_M[0] <= hi[2] - floor <= TABLE_TOP_RANGE_M[1]
             and min(c.size[0], c.size[1]) >= TABLE_MIN_SIDE_M
             and c.size[0] * c.size[1] >= TABLE_MIN_AREA_M2)
    return {"id": c.id, "label": c.label, "size_m": [float(v) for v in c.size],
            "center_m": [float(v) for v in c.center], "top_above_floor_m": float(hi[2] - floor),
            "bottom_above_floor_m": float(lo[2] - floor), "attached_to": c.attached_to,
            "confidence": float(c.confidence), "table_like": bool(table)}


def frame_into_map(scene: Any, world_from_camera: NDArray[np.float64],
                   map_scene: Any) -> tuple[NDArray[np.float64], NDArray[np.float64], float]:
    """How a frame's aligned frame sits in the map's: ``p_map = G @ p_frame + s``.

    Returns ``G`` (the nearest of the 24 cube rotations to ``R_map @ R_wc @
    R_frame.T``), ``s = R_map @ t_wc`` (m) and the residual angle between the
    two frames, degrees.
    """
    r_map = np.asarray(map_scene.frame.matrix, dtype=np.float64)
    r_frame = np.asarray(scene.frame.matrix, dtype=np.float64)
    pose = np.asarray(world_from_camera, dtype=np.float64)
    m = r_map @ pose[:3, :3] @ r_frame.T
    g = snap_to_group(m, CUBE_ROTATIONS)
    return g, r_map @ pose[:3, 3], worst_axis_deg(m, g)


def walls_into_map(scene: Any, g: NDArray[np.float64], s: NDArray[np.float64]) -> list[PlainWall]:
    """A frame's walls in the map's aligned frame (``frame_into_map``); up must agree."""
    out = []
    for w in scene.walls:
        moved = wall_in_truth_frame(plain_wall(w), g.T)  # p_frame = G.T @ (p_map - s)
        b = moved.axis
        out.append(PlainWall(b, moved.offset + float(s[b]), moved.inward,
                             moved.start + float(s[1 - b]), moved.end + float(s[1 - b]),
                             moved.observed_fraction))
    return out


def run_real(quiet: bool = False, frames: int | None = None) -> tuple[str, dict[str, Any]]:
    """The kitchen sequence fused, beside each of its frames reconstructed alone."""
    title = (f"7-Scenes kitchen sequence ({KITCHEN_DIR.name}): the fused map beside each frame "
             "alone; heights above the map's floor, positions in the map's aligned frame (m)")
    if not KITCHEN_DIR.is_dir():
        return f"{title}\n  skipped: {KITCHEN_DIR} does not exist", {"skipped": "no data"}
    fusion, fusion_note = load_fusion()
    single, single_note = load_single()
    sequence, reader = load_kitchen()
    if frames is not None:
        sequence = DepthSequence(tuple(sequence.frames[:frames]), sequence.source,
                                 sequence.layout)
    lines = [title, f"  {len(sequence)} frames {sequence.frames[0].name} .. "
             f"{sequence.frames[-1].name}, read by {reader}"]
    report: dict[str, Any] = {"frames": [f.name for f in sequence.frames], "reader": reader}
    if fusion is None:
        lines.append(f"  fused map: skipped: {fusion_note}")
        return "\n".join(lines), {**report, "skipped": fusion_note}
    fused, error, elapsed = _timed(fusion, sequence)
    if fused is None:
        lines.append(f"  fused map: failed in {elapsed:.2f} s: {error}")
        return "\n".join(lines), {**report, "error": error, "time_s": elapsed}
    rec = fused.reconstruction
    scene = rec.scene
    fmap = {**floor_report(rec), "time_s": elapsed, "points": len(rec.labels),
            "walls": [_wall_row(w) for w in scene.walls],
            "objects": [_object_row(c, float(scene.floor.height)) for c in scene.objects],
            "up_world": [float(v) for v in np.asarray(scene.frame.matrix)[2]],
            "warnings": list(scene.warnings)}
    report["fused"] = fmap
    floor = fmap["floor_m"]
    verdict = ("PASS" if fmap["floor_residual_cm"] <= REAL_FLOOR_RESIDUAL_TARGET_CM
               and fmap["floor_layers"] == 1 else "MISS")
    lines += [
        f"  fused in {elapsed:.2f} s ({len(sequence) / elapsed:.1f} frames/s), "
        f"{fmap['points']} map points; up (world) "
        + " ".join(f"{v:+.3f}" for v in fmap["up_world"]),
        f"  floor: {fmap['floor_residual_cm']:.2f} cm median residual of its "
        f"{fmap['floor_samples']} floor points, {fmap['floor_layers']} floor layer(s) "
        f"(target: one, <= {REAL_FLOOR_RESIDUAL_TARGET_CM:g} cm)  {verdict}",
        f"  walls ({len(scene.walls)}):",
        f"    {'id':<10}{'axis':>5}{'offset':>9}{'from':>8}{'to':>8}{'length':>8}{'seen':>6}"]
    for w in fmap["walls"]:
        lines.append(f"    {w['id']:<10}{w['axis']:>5}{w['offset_m']:>9.3f}{w['start_m']:>8.2f}"
                     f"{w['end_m']:>8.2f}{w['length_m']:>8.2f}{w['observed']:>6.2f}")
    tables = [o for o in fmap["objects"] if o["table_like"]]
    lines.append(f"  objects ({len(scene.objects)}; table-like: free-standing, top "
                 f"{TABLE_TOP_RANGE_M[0]:g}-{TABLE_TOP_RANGE_M[1]:g} m, sides >= "
                 f"{TABLE_MIN_SIDE_M:g} m, >= {TABLE_MIN_AREA_M2:g} m^2: {len(tables)}):")
    lines.append(f"    {'id':<11}{'label':<8}{'size x y z':>20}{'centre x y':>16}{'top':>6}"
                 f"{'conf':>6}  attached / table")
    for o in sorted(fmap["objects"], key=lambda o: -float(np.prod(o["size_m"]))):
        size, centre = o["size_m"], o["center_m"]
        lines.append(f"    {o['id']:<11}{o['label']:<8}"
                     f"{size[0]:>7.2f}{size[1]:>6.2f}{size[2]:>6.2f}"
                     f"{centre[0]:>8.2f}{centre[1]:>8.2f}{o['top_above_floor_m']:>6.2f}"
                     f"{o['confidence']:>6.2f}  {o['attached_to'] or '-'}"
                     + ("  TABLE" if o["table_like"] else ""))
    for warning in fmap["warnings"]:
        lines.append(f"  warning: {warning}")
    if single is None:
        lines.append(f"  single frames: skipped: {single_note}")
        return "\n".join(lines), report

    map_walls = [plain_wall(w) for w in scene.walls]
    observed = [k for k, w in enumerate(scene.walls) if w.observed_fraction > 0]
    rows = []
    for frame in sequence:
        rec1, error, elapsed = _timed(single, frame.depth)
        row: dict[str, Any] = {"frame": frame.name, "time_s": elapsed}
        if rec1 is None:
            rows.append({**row, "error": error})
            if not quiet:
                print(f"[{frame.name}] {error}", file=sys.stderr, flush=True)
            continue
        s1 = rec1.scene
        g, shift, angle = frame_into_map(s1, frame.world_from_camera, scene)
        row.update(floor_report(rec1))
        row["frame_vs_map_deg"] = angle
        row["up_agrees"] = bool(g[2, 2] > 0.5)
        row["walls"] = len(s1.walls)
        row["walls_observed"] = sum(1 for w in s1.walls if w.observed_fraction > 0)
        row["objects"] = len(s1.objects)
        row["table_like"] = 0
        if row["up_agrees"]:
            row["floor_vs_map_cm"] = 100 * (float(s1.floor.height) + float(shift[2]) - floor)
            match = match_walls(walls_into_map(s1, g, shift), map_walls, observed)
            row["map_walls_found"] = len(match.pairs)
            for c in s1.objects:
                centre = g @ np.asarray(c.center) + shift
                size = np.abs(g) @ np.asarray(c.size)
                moved = dataclasses.replace(c, center=tuple(float(v) for v in centre),
                                            size=tuple(float(v) for v in size))
                row["table_like"] += int(_object_row(moved, floor)["table_like"])
        rows.append(row)
        if not quiet:
            print(f"[{frame.name}] {elapsed:.2f} s", file=sys.stderr, flush=True)
    report["frames_alone"] = rows
    ok = [r for r in rows if "error" not in r]
    lines.append("")
    lines.append(f"  each frame alone ({len(ok)} of {len(rows)} reconstructed; floor vs map: its "
                 "floor's height in the map's frame minus the map's; map walls found: of the "
                 f"{len(observed)} observed walls of the map):")
    head = f"    {'':<22}{'min':>9}{'median':>9}{'max':>9}{'fused':>9}"
    lines += [head, "    " + "-" * (len(head) - 4)]
    fused_values = {"floor_residual_cm": fmap["floor_residual_cm"],
                    "floor_layers": fmap["floor_layers"], "walls": len(scene.walls),
                    "walls_observed": len(observed), "map_walls_found": len(observed),
                    "objects": len(scene.objects), "table_like": len(tables),
                    "floor_vs_map_cm": 0.0, "frame_vs_map_deg": 0.0, "time_s": fmap["time_s"]}
    for label, key in (("floor residual cm", "floor_residual_cm"),
                       ("floor layers", "floor_layers"),
                       ("floor vs map cm", "floor_vs_map_cm"),
                       ("frame vs map deg", "frame_vs_map_deg"),
                       ("walls", "walls"), ("walls observed", "walls_observed"),
                       ("map walls found", "map_walls_found"),
                       ("objects", "objects"), ("table-like objects", "table_like"),
                       ("time s", "time_s")):
        values = _finite(r.get(key) for r in ok)
        spec = "d" if key in ("floor_layers", "walls", "walls_observed", "map_walls_found",
                              "objects", "table_like") else ".2f"
        cells = [_fmt(min(values), ".2f", 9) if values else _fmt(None, ".2f", 9),
                 _fmt(float(np.median(values)), ".2f", 9) if values else _fmt(None, ".2f", 9),
                 _fmt(max(values), ".2f", 9) if values else _fmt(None, ".2f", 9)]
        if spec == "d" and values:
            cells = [f"{int(min(values)):>9d}", f"{float(np.median(values)):>9.1f}",
                     f"{int(max(values)):>9d}"]
        fused_cell = fused_values.get(key)
        lines.append(f"    {label:<22}{''.join(cells)}"
                     f"{_fmt(fused_cell, spec if spec != 'd' else 'd', 9)}")
    disagree = [r["frame"] for r in ok if not r["up_agrees"]]
    if disagree:
        lines.append(f"    up disagrees with the map's in {len(disagree)} frame(s): "
                     + ", ".join(disagree[:8]))
    for r in rows:
        if "error" in r:
            lines.append(f"    {r['frame']}: raised: {r['error'][:100]}")
    return "\n".join(lines), report


# --------------------------------------------------------------------------- main


def main(argv: Sequence[str] | None = None) -> int:
    parser = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    parser.add_argument("--seed", type=int, default=0, metavar="S", help="seed of the cases")
    parser.add_argument("--cases", type=int, default=30, metavar="N", help="cases per path (30)")
    parser.add_argument("--frames", type=int, default=24, metavar="N",
                        help="frames per sequence (24: a turn in 15-degree steps)")
    parser.add_argument("--paths", default="turn,walk", metavar="P",
                        help="camera paths, comma-separated (turn,walk)")
    parser.add_argument("--full-res", action="store_true",
                        help="render 640x480 frames instead of 320x240")
    parser.add_argument("--jobs", type=int, default=1, metavar="J", help="worker processes")
    parser.add_argument("--only", action="append", default=[], metavar="KEY=VALUE",
                        help="keep the cases with this attribute value (repeatable: the same "
                             "key ORs, different keys AND); keys: room, furniture, noise, index")
    parser.add_argument("--no-single", action="store_true", help="skip the single frames")
    parser.add_argument("--no-timing", action="store_true",
                        help=f"skip fusing {TIMING_FRAMES} full-size frames against the clock")
    parser.add_argument("--real", action="store_true",
                        help="the real 7-Scenes kitchen sequence instead of the synthetic cases")
    parser.add_argument("--json", type=Path, default=None, metavar="OUT",
                        help="write every per-case metric with its attributes")
    parser.add_argument("--compare", type=Path, default=None, metavar="OLD",
                        help="print the cases whose checks changed against an older --json")
    parser.add_argument("--tables", type=Path, default=None, metavar="REPORT",
                        help="print the tables of a saved --json report instead of running")
    parser.add_argument("--worst", type=int, default=5, metavar="K", help="worst cases listed")
    parser.add_argument("-q", "--quiet", action="store_true", help="no progress on stderr")
    args = parser.parse_args(argv)

    if args.real:
        text, real = run_real(quiet=args.quiet)
        print(text)
        if args.json is not None:
            args.json.write_text(json.dumps(_jsonable(real), indent=1) + "\n")
            print(f"wrote {args.json}")
        return 0

    if args.tables is not None:  # the tables of a saved report, without running anything
        report = json.loads(args.tables.read_text())
        print(f"manhattan-mesh sequence benchmark  seed={report['seed']}  cases "
              f"v{report['cases_version']}  {len(report['cases'])} sequences of "
              f"{report['n_frames']} frames ({report['size']}), from {args.tables}\n")
    else:
        report = run_cases(args)
    results = report["cases"]
    fused = any("fused" in r for r in results)
    for path in report["paths"]:
        rows = [r for r in results if r["path"] == path]
        if not rows:
            continue
        title = "360-degree turns" if path == "turn" else "walks along the walls"
        print(comparison_table(f"{title} ({len(rows)} cases): the fused map beside the single "
                               "frames", rows) + "\n")
        if fused:
            targets = target_rows(rows)
            report["targets"][path] = targets
            print(targets_table(f"{title}: targets (the issue's, for 360-degree turns with pose "
                                "noise)", targets) + "\n")
            print(attribute_table(f"{title}: per attribute (fused; mIoU pooled, best1 = the best "
                                  "frame's, gain = fused - best1, medians)", rows) + "\n")
    if fused and not args.no_timing and args.tables is None:
        report["timing"] = time_fusion(report["seed"])
    print(timing_lines(results, report.get("timing", {})) + "\n")
    if fused:
        print(worst_cases(results, report["seed"], report["n_frames"], args.worst) + "\n")
    if args.compare is not None:
        print(compare(json.loads(args.compare.read_text()), report) + "\n")
    if args.json is not None:
        args.json.write_text(json.dumps(_jsonable(report), indent=1) + "\n")
        print(f"wrote {args.json}")
    return 0


def run_cases(args: argparse.Namespace) -> dict[str, Any]:
    """Make, run and score the cases the options select: the report without its tables."""
    paths = [p.strip() for p in args.paths.split(",") if p.strip()]
    unknown = [p for p in paths if p not in SEQUENCE_PATHS]
    if unknown:
        raise SystemExit(f"unknown path(s) {', '.join(unknown)}; "
                         f"known: {', '.join(SEQUENCE_PATHS)}")
    fusion, fusion_note = load_fusion()
    single, single_note = load_single()
    config = Config(args.seed, args.frames, args.full_res, fusion is not None,
                    single is not None and not args.no_single)
    tasks = select(args.seed, paths, args.cases, parse_only(args.only))
    size = "640x480" if args.full_res else "320x240"
    print(f"manhattan-mesh sequence benchmark  seed={args.seed}  cases v{CASES_VERSION}  "
          f"{len(tasks)} sequences of {args.frames} frames ({size})  jobs={args.jobs}  "
          f"python {platform.python_version()}  numpy {np.__version__}")
    print(f"  fused: {fusion_note if fusion is not None else 'skipped: ' + fusion_note}")
    print(f"  single frames: {'skipped' if args.no_single else single_note}")
    start = time.perf_counter()

    def progress(done: int, result: dict[str, Any]) -> None:
        if args.quiet:
            return
        note = result.get("error") or result.get("fused", {}).get("error") or ""
        print(f"[{done}/{len(tasks)}] {result['name']} ({result['gen_s']:.1f} s to make) "
              f"{note[:80]}", file=sys.stderr, flush=True)

    results = run_all(tasks, config, args.jobs, progress)
    print(f"  {len(results)} cases in {time.perf_counter() - start:.0f} s "
          f"(making them: {sum(r['gen_s'] for r in results):.0f} s)\n")
    return {"seed": args.seed, "cases_version": CASES_VERSION, "n_cases": args.cases,
            "n_frames": args.frames, "size": size, "paths": paths, "only": sorted(args.only),
            "cases": results, "targets": {}}

if __name__ == "__main__":
    sys.exit(main())
