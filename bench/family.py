"""Failure rates on the randomised benchmark family, per attribute value, with 95 % intervals.

The family (``core.synthetic.family_cases``) is 200 whole-room clouds and 200
Kinect-like depth frames whose attributes vary widely (room kind, pose or
camera, height, chamfer, insets, furniture, doors, ceiling, outliers,
missing walls, duplicated surfaces, bending, noise, density, ...), each made
from its own seed. Every case goes through ``core.pipeline.reconstruct``
(and, with ``--baseline``, the Open3D baseline) and one metric code path
(``bench.metrics.evaluate``); a raised error is a failed case.

Usage::

    python bench/family.py                        # 200 clouds + 200 frames
    python bench/family.py --jobs 2 --json out.json
    python bench/family.py --clouds 20 --frames 0 --only pose=tilted --only room=hall
    python bench/family.py --only kind=cloud --only index=17       # one case
    python bench/family.py --compare old.json --json new.json      # what changed
    python bench/family.py --cache /tmp/family-cache               # generate once

Per kind it prints one row per attribute value: n, up failures (count, rate,
Wilson 95 % interval), frame error median / worst over the cases with up
right and how many exceed 0.2 deg, pooled wall recall (Wilson interval),
spurious walls per case, footprint IoU (clouds) and structure F1 medians
with the number below target, errors, median time; then the targets and the
worst cases, each with the command that makes it again. Angles are degrees,
times seconds.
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

from bench.accuracy import _fmt, _jsonable, load_baseline, load_project, run_method  # noqa: E402
from bench.metrics import (  # noqa: E402
    PRED_MODES,
    TRUE_MODES,
    reliability,
    reliability_table,
    wilson_interval,
)
from bench.pool import parse_only, run_tasks  # noqa: E402
from manhattan_mesh.core.camera import Intrinsics  # noqa: E402
from manhattan_mesh.core.inputs import DepthFrame, PointCloud  # noqa: E402
from manhattan_mesh.core.synthetic import (  # noqa: E402
    FAMILY_VERSION,
    Blob,
    Box,
    Case,
    Cylinder,
    GroundTruth,
    ObjectTruth,
    ObliqueWallTruth,
    Opening,
    Partition,
    PartitionOpening,
    Room,
    WallTruth,
    family_attributes,
    family_case,
    family_values,
)

KINDS = ("cloud", "depth")
TITLES = {"cloud": "Whole-room point clouds", "depth": "Depth frames"}

#: Targets of the family (the README's accuracy targets, tightened for rare cases).
UP_CORRECT_TARGET = 0.995
FRAME_MEDIAN_TARGET_DEG = 0.02
FRAME_WORST_TARGET_DEG = 0.2
WALL_RECALL_TARGET = 0.98
SPURIOUS_PER_CASE_TARGET = 0.05
FOOTPRINT_IOU_TARGET = 0.97
STRUCTURE_F1_TARGET = 0.985
#: Object targets (the objects issue): precision at IoU 0.25, mean IoU, label F1.
OBJECT_PRECISION_TARGET = 0.85
OBJECT_IOU_TARGET = {"cloud": 0.85, "depth": 0.65}
OBJECT_F1_TARGET = 0.92


def _finite(values: Iterable[Any]) -> list[float]:
    out = []
    for v in values:
        if v is None:
            continue
        f = float(v)
        if math.isfinite(f):
            out.append(f)
    return out


def _failed_or(value: Any, worst: float) -> float:
    """A metric of a case, its NaN (a failure) counted as ``worst``."""
    f = float("nan") if value is None else float(value)
    return worst if math.isnan(f) else f


#: Per-case checks for --compare and the worst-case lists: name -> (row -> pass, None = n/a).
CHECKS: dict[str, Callable[[Mapping[str, Any], str], bool | None]] = {
    "error": lambda r, k: "error" not in r,
    "up": lambda r, k: bool(r.get("up_ok")),
    "frame": lambda r, k: None if not r.get("up_ok")
    else _failed_or(r.get("frame_deg"), math.inf) <= FRAME_WORST_TARGET_DEG,
    "walls": lambda r, k: None if not r.get("walls_true")
    else r.get("walls_matched", 0) == r.get("walls_true"),
    "spurious": lambda r, k: (r.get("spurious") or 0) == 0,
    "footprint": lambda r, k: None if k != "cloud"
    else _failed_or(r.get("fp_iou"), 0.0) >= FOOTPRINT_IOU_TARGET,
    "structure": lambda r, k: _failed_or(r.get("f1_structure"), 0.0) >= STRUCTURE_F1_TARGET,
    "objects": lambda r, k: None if not r.get("obj_true") or r.get("obj_pred") is None
    else r.get("obj_hit25") == r.get("obj_true") and r.get("obj_pred_hit25") == r.get("obj_pred"),
}


# --------------------------------------------------------------------------- statistics


def group_summary(rows: Sequence[Mapping[str, Any]], kind: str) -> dict[str, Any]:
    """The family table's numbers over some cases (one attribute value)."""
    n = len(rows)
    up_fail = sum(1 for r in rows if not r.get("up_ok"))
    up_right = [r for r in rows if r.get("up_ok")]
    frame = _finite(r.get("frame_deg") for r in up_right)
    matched = sum(int(r.get("walls_matched") or 0) for r in rows)
    true = sum(int(r.get("walls_true") or 0) for r in rows)
    fp = [_failed_or(r.get("fp_iou"), 0.0) for r in rows] if kind == "cloud" else []
    f1 = [_failed_or(r.get("f1_structure"), 0.0) for r in rows]
    times = _finite(r.get("time_s") for r in rows)
    return {
        "n": n,
        "up_fail": up_fail,
        "up_fail_rate": up_fail / n if n else math.nan,
        "up_fail_ci": wilson_interval(up_fail, n),
        "frame_median": float(np.median(frame)) if frame else math.nan,
        "frame_worst": max(frame) if frame else math.nan,
        "frame_over": sum(1 for f in frame if f > FRAME_WORST_TARGET_DEG),
        "wall_recall": matched / true if true else math.nan,
        "wall_recall_ci": wilson_interval(matched, true),
        "walls_true": true,
        "spurious_per_case": sum(int(r.get("spurious") or 0) for r in rows) / n if n
        else math.nan,
        "fp_iou_median": float(np.median(fp)) if fp else math.nan,
        "fp_iou_below": sum(1 for v in fp if v < FOOTPRINT_IOU_TARGET),
        "f1_median": float(np.median(f1)) if f1 else math.nan,
        "f1_below": sum(1 for v in f1 if v < STRUCTURE_F1_TARGET),
        "errors": sum(1 for r in rows if "error" in r),
        "time_median": float(np.median(times)) if times else math.nan,
    }


def object_summary(rows: Sequence[Mapping[str, Any]]) -> dict[str, Any]:
    """The objects table's numbers over some cases: pooled counts, failure modes by count."""

    def total(key: str) -> float:
        return float(sum(_finite(r.get(key) for r in rows)))

    true, pred = total("obj_true"), total("obj_pred")
    hit25, hit50, pred_hit = total("obj_hit25"), total("obj_hit50"), total("obj_pred_hit25")
    recall = hit25 / true if true else math.nan
    precision = pred_hit / pred if pred else math.nan
    f1 = [_failed_or(r.get("f1_object"), 0.0) for r in rows if r.get("obj_true")]
    out = {
        "n": len(rows), "true": int(true), "pred": int(pred),
        "recall25": recall, "precision25": precision,
        "precision25_ci": wilson_interval(pred_hit, pred),
        "f1_25": 2 * recall * precision / (recall + precision)
        if true and pred and recall + precision > 0 else math.nan,
        "recall50": hit50 / true if true else math.nan,
        "mean_iou": total("obj_iou_sum") / true if true else math.nan,
        "f1_label_median": float(np.median(f1)) if f1 else math.nan,
    }
    for mode in TRUE_MODES[1:]:
        out[f"true_{mode}"] = int(total(f"obj_true_{mode}"))
    for mode in PRED_MODES[1:]:
        out[f"pred_{mode}"] = int(total(f"obj_pred_{mode}"))
    return out


def _pct(x: float) -> str:
    return "-" if math.isnan(x) else f"{100 * x:.1f}"


def _ci(ci: tuple[float, float]) -> str:
    lo, hi = ci
    return "-" if math.isnan(lo) else f"[{100 * lo:.1f}-{100 * hi:.1f}]"


#: (header, width, cell) of the family table; percentages are of cases (walls for recall).
_TABLE: tuple[tuple[str, int, Callable[[dict[str, Any]], str]], ...] = (
    ("n", 5, lambda s: str(s["n"])),
    ("up-fail", 8, lambda s: str(s["up_fail"])),
    ("%", 6, lambda s: _pct(s["up_fail_rate"])),
    ("95% CI %", 13, lambda s: _ci(s["up_fail_ci"])),
    ("frame-med", 10, lambda s: _fmt(s["frame_median"], ".4f", 10).strip()),
    ("worst", 8, lambda s: _fmt(s["frame_worst"], ".3f", 8).strip()),
    (">0.2", 5, lambda s: str(s["frame_over"])),
    ("recall%", 8, lambda s: _pct(s["wall_recall"])),
    ("95% CI %", 13, lambda s: _ci(s["wall_recall_ci"])),
    ("spur/c", 7, lambda s: _fmt(s["spurious_per_case"], ".2f", 7).strip()),
    ("fpIoU", 6, lambda s: _fmt(s["fp_iou_median"], ".3f", 6).strip()),
    ("<.97", 5, lambda s: "-" if math.isnan(s["fp_iou_median"]) else str(s["fp_iou_below"])),
    ("F1str", 6, lambda s: _fmt(s["f1_median"], ".3f", 6).strip()),
    ("<.985", 6, lambda s: str(s["f1_below"])),
    ("err", 4, lambda s: str(s["errors"])),
    ("time", 6, lambda s: _fmt(s["time_median"], ".2f", 6).strip()),
)
_LABEL_WIDTH = 30
#: (header, width, cell) of the objects table: counts pooled over the cases.
_OBJECT_TABLE: tuple[tuple[str, int, Callable[[dict[str, Any]], str]], ...] = (
    ("n", 5, lambda s: str(s["n"])),
    ("true", 6, lambda s: str(s["true"])),
    ("boxes", 6, lambda s: str(s["pred"])),
    ("R.25", 6, lambda s: _fmt(s["recall25"], ".3f", 6).strip()),
    ("P.25", 6, lambda s: _fmt(s["precision25"], ".3f", 6).strip()),
    ("95% CI %", 13, lambda s: _ci(s["precision25_ci"])),
    ("F1.25", 6, lambda s: _fmt(s["f1_25"], ".3f", 6).strip()),
    ("R.5", 6, lambda s: _fmt(s["recall50"], ".3f", 6).strip()),
    ("mIoU", 6, lambda s: _fmt(s["mean_iou"], ".3f", 6).strip()),
    ("F1lab", 6, lambda s: _fmt(s["f1_label_median"], ".3f", 6).strip()),
    ("merged", 7, lambda s: str(s["true_merged"])),
    ("split", 6, lambda s: str(s["true_split"])),
    ("poor", 5, lambda s: str(s["true_poor_fit"])),
    ("missed", 7, lambda s: str(s["true_missed"])),
    ("m-box", 6, lambda s: str(s["pred_merged"])),
    ("frag", 5, lambda s: str(s["pred_fragment"])),
    ("false", 6, lambda s: str(s["pred_false"])),
)


def family_table(title: str, kind: str, results: Sequence[Mapping[str, Any]],
                 method: str, objects: bool = False) -> str:
    """One row per attribute value (every attribute, every value), after an "all" row.

    ``objects`` prints the objects table (:func:`object_summary`) instead of
    the structure's (:func:`group_summary`).
    """
    columns = _OBJECT_TABLE if objects else _TABLE
    head = "value".ljust(_LABEL_WIDTH) + "".join(h.rjust(w) for h, w, _ in columns)
    lines = [title, head, "-" * len(head)]

    def line(label: str, rows: list[Mapping[str, Any]]) -> str:
        s = object_summary(rows) if objects else group_summary(rows, kind)
        return label[:_LABEL_WIDTH].ljust(_LABEL_WIDTH) + "".join(
            cell(s).rjust(w) for _, w, cell in columns)

    metrics = [r["metrics"][method] for r in results]
    lines.append(line("all", metrics))
    for attribute, values in family_values(kind).items():
        for value in values:
            rows = [m for r, m in zip(results, metrics, strict=True)
                    if r["family"].get(attribute) == value]
            if rows:
                lines.append(line(f"{attribute}={value}", rows))
    return "\n".join(lines)


def target_rows(kind: str, results: Sequence[Mapping[str, Any]],
                method: str) -> list[dict[str, Any]]:
    """Each family target with its value over ``kind``'s cases and whether it passes."""
    rows = [r["metrics"][method] for r in results]
    s = group_summary(rows, kind)
    n = s["n"]
    up_ok = n - s["up_fail"]
    up_ci = wilson_interval(up_ok, n)
    out = [
        {"target": "up correct", "rule": f">= {100 * UP_CORRECT_TARGET:.1f} % of cases",
         "value": f"{up_ok}/{n} = {_pct(up_ok / n if n else math.nan)} % {_ci(up_ci)}",
         "pass": n > 0 and up_ok / n >= UP_CORRECT_TARGET},
        {"target": "frame error median", "rule": f"<= {FRAME_MEDIAN_TARGET_DEG} deg (up right)",
         "value": _fmt(s["frame_median"], ".4f", 0),
         "pass": s["frame_median"] <= FRAME_MEDIAN_TARGET_DEG},
        {"target": "frame error worst", "rule": f"<= {FRAME_WORST_TARGET_DEG} deg (up right)",
         "value": f"{_fmt(s['frame_worst'], '.3f', 0)} ({s['frame_over']} over)",
         "pass": s["frame_worst"] <= FRAME_WORST_TARGET_DEG},
        {"target": "wall recall", "rule": f">= {WALL_RECALL_TARGET} pooled",
         "value": f"{_fmt(s['wall_recall'], '.4f', 0)} {_ci(s['wall_recall_ci'])}",
         "pass": s["wall_recall"] >= WALL_RECALL_TARGET},
        {"target": "spurious walls", "rule": f"<= {SPURIOUS_PER_CASE_TARGET} per case",
         "value": _fmt(s["spurious_per_case"], ".3f", 0),
         "pass": s["spurious_per_case"] <= SPURIOUS_PER_CASE_TARGET},
    ]
    if kind == "cloud":
        out.append({"target": "footprint IoU", "rule": f"median >= {FOOTPRINT_IOU_TARGET}",
                    "value": f"{_fmt(s['fp_iou_median'], '.4f', 0)} "
                             f"({s['fp_iou_below']}/{n} below)",
                    "pass": s["fp_iou_median"] >= FOOTPRINT_IOU_TARGET})
    out.append({"target": "structure F1", "rule": f"median >= {STRUCTURE_F1_TARGET}",
                "value": f"{_fmt(s['f1_median'], '.4f', 0)} ({s['f1_below']}/{n} below)",
                "pass": s["f1_median"] >= STRUCTURE_F1_TARGET})
    out.append({"target": "errors", "rule": "none", "value": str(s["errors"]),
                "pass": s["errors"] == 0})
    o = object_summary(rows)
    iou_target = OBJECT_IOU_TARGET[kind]
    out += [
        {"target": "object precision", "rule": f">= {OBJECT_PRECISION_TARGET} at IoU 0.25",
         "value": f"{_fmt(o['precision25'], '.3f', 0)} {_ci(o['precision25_ci'])}",
         "pass": o["precision25"] >= OBJECT_PRECISION_TARGET},
        {"target": "object mean IoU", "rule": f">= {iou_target} (pooled)",
         "value": _fmt(o["mean_iou"], ".3f", 0), "pass": o["mean_iou"] >= iou_target},
        {"target": "object label F1", "rule": f"median >= {OBJECT_F1_TARGET}",
         "value": _fmt(o["f1_label_median"], ".3f", 0),
         "pass": o["f1_label_median"] >= OBJECT_F1_TARGET},
    ]
    if kind == "depth":
        no_floor = [r["metrics"][method] for r in results
                    if not r["metrics"][method].get("floor_visible_true", True)]
        raised = sum(1 for m in no_floor if "error" in m)
        out.append({"target": "no floor in view", "rule": "every one returns a scene",
                    "value": f"{raised} of {len(no_floor)} raised", "pass": raised == 0})
    return out


def targets_table(title: str, rows: Sequence[Mapping[str, Any]]) -> str:
    lines = [title]
    for r in rows:
        verdict = "PASS" if r["pass"] else "MISS"
        lines.append(f"  {r['target']:<20}{r['rule']:<28}{r['value']:<36}{verdict}")
    return "\n".join(lines)


def reproduce(seed: int, kind: str, index: int) -> str:
    """The commands that make case ``index`` again and run it."""
    return (f"python bench/family.py --seed {seed} --only kind={kind} --only index={index}   # "
            f"or: from core.synthetic import family_case; "
            f"case = family_case({seed}, {kind!r}, {index})")


#: Worst-case lists: (title, metric, check, True when high values are bad).
_WORST: tuple[tuple[str, str, str, bool], ...] = (
    ("up error, deg", "up_deg", "up", True),
    ("frame error (up right), deg", "frame_deg", "frame", True),
    ("wall recall", "wall_recall", "walls", False),
    ("spurious walls", "spurious", "spurious", True),
    ("footprint IoU", "fp_iou", "footprint", False),
    ("structure F1", "f1_structure", "structure", False),
)


def worst_cases(kind: str, results: Sequence[Mapping[str, Any]], method: str, seed: int,
                count: int = 5) -> str:
    """Per metric, the worst of the cases that miss its check, with how to make them again."""
    lines = [f"Worst {TITLES[kind].lower()} ({method})"]
    for title, metric, check, high_is_bad in _WORST:
        off = []
        for r in results:
            m = r["metrics"][method]
            if "error" in m or CHECKS[check](m, kind) is not False:
                continue  # raised (listed below), passes, or does not apply
            value = _failed_or(m.get(metric), math.inf if high_is_bad else -math.inf)
            off.append((value, r))
        if check == "footprint" and kind != "cloud":
            continue
        off.sort(key=lambda vr: -vr[0] if high_is_bad else vr[0])
        lines.append(f"  {title}: {len(off)} case(s) off target" + (":" if off else ""))
        for value, r in off[:count]:
            lines.append(f"    {r['name']:<62} {value:.4g}")
            lines.append(f"      {reproduce(seed, r['kind'], r['index'])}")
    errors = [r for r in results if "error" in r["metrics"][method]]
    lines.append(f"  errors: {len(errors)}" + (":" if errors else ""))
    for r in errors[:count]:
        lines.append(f"    {r['name']:<62} {r['metrics'][method]['error'][:100]}")
        lines.append(f"      {reproduce(seed, r['kind'], r['index'])}")
    return "\n".join(lines)


def compare(old: Mapping[str, Any], new: Mapping[str, Any]) -> str:
    """Cases whose checks changed between two --json reports: new failures first."""
    old_cases = {(c["kind"], c["index"]): c for c in old.get("cases", [])}
    failures, fixes = [], []
    for case in new.get("cases", []):
        before = old_cases.get((case["kind"], case["index"]))
        if before is None:
            continue
        for method, metrics in case["metrics"].items():
            previous = before["metrics"].get(method)
            if previous is None:
                continue
            for check, rule in CHECKS.items():
                was, now = rule(previous, case["kind"]), rule(metrics, case["kind"])
                if was is None or now is None or was == now:
                    continue
                text = f"  {method:<5} {check:<10} {case['name']}"
                (failures if was and not now else fixes).append(text)
    same_seed = old.get("seed") == new.get("seed") and \
        old.get("generator_version") == new.get("generator_version")
    lines = ["Changes against the old report" +
             ("" if same_seed else " (different seed or generator: cases differ!)"),
             f" new failures: {len(failures)}", *failures, f" new passes: {len(fixes)}", *fixes]
    return "\n".join(lines)


# --------------------------------------------------------------------------- the cache


def _truth_to_dict(t: GroundTruth) -> dict[str, Any]:
    return {
        "floor_height": t.floor_height, "ceiling_height": t.ceiling_height,
        "walls": [list(w) for w in t.walls], "footprint": [list(p) for p in t.footprint],
        "objects": [[list(o.center), list(o.size), o.kind] for o in t.objects],
        "visible_walls": list(t.visible_walls), "rooms": [[list(p) for p in r] for r in t.rooms],
        "oblique_walls": [[list(w.p0), list(w.p1), list(w.normal)] for w in t.oblique_walls],
        "ceiling_observed_fraction": t.ceiling_observed_fraction,
        "floor_visible": t.floor_visible, "missing_walls": list(t.missing_walls),
    }


def _pair(v: Sequence[float]) -> tuple[float, float]:
    return (float(v[0]), float(v[1]))


def _triple(v: Sequence[float]) -> tuple[float, float, float]:
    return (float(v[0]), float(v[1]), float(v[2]))


def _truth_from_dict(d: Mapping[str, Any], arrays: Mapping[str, np.ndarray]) -> GroundTruth:
    return GroundTruth(
        aligned_from_input=arrays["aligned_from_input"],
        floor_height=d["floor_height"], ceiling_height=d["ceiling_height"],
        walls=tuple(WallTruth(w[0], w[1], int(w[2]), w[3], w[4]) for w in d["walls"]),
        footprint=tuple(_pair(p) for p in d["footprint"]),
        objects=tuple(ObjectTruth(_triple(c), _triple(s), k) for c, s, k in d["objects"]),
        labels=arrays["labels"], element_index=arrays["element_index"],
        visible_walls=tuple(d["visible_walls"]),
        rooms=tuple(tuple(_pair(p) for p in r) for r in d["rooms"]),
        oblique_walls=tuple(ObliqueWallTruth(_pair(a), _pair(b), _pair(n))
                            for a, b, n in d["oblique_walls"]),
        ceiling_observed_fraction=d["ceiling_observed_fraction"],
        floor_visible=d["floor_visible"], missing_walls=tuple(d["missing_walls"]),
    )


def _room_to_dict(room: Room) -> dict[str, Any]:
    return {
        "kind": room.kind, "footprint": [list(p) for p in room.footprint], "height": room.height,
        "openings": [dataclasses.asdict(o) for o in room.openings],
        "boxes": [dataclasses.asdict(b) for b in room.boxes],
        "cylinders": [dataclasses.asdict(c) for c in room.cylinders],
        "blobs": [dataclasses.asdict(b) for b in room.blobs],
        "partitions": [dataclasses.asdict(p) for p in room.partitions],
        "rooms": [[list(p) for p in r] for r in room.rooms],
        "allow_oblique": room.allow_oblique,
    }


def _room_from_dict(d: Mapping[str, Any]) -> Room:
    return Room(
        kind=d["kind"], footprint=tuple(_pair(p) for p in d["footprint"]), height=d["height"],
        openings=tuple(Opening(**o) for o in d["openings"]),
        boxes=tuple(Box(_triple(b["lo"]), _triple(b["hi"]), b["kind"]) for b in d["boxes"]),
        cylinders=tuple(Cylinder(_pair(c["center"]), c["radius"], c["bottom"], c["top"])
                        for c in d["cylinders"]),
        blobs=tuple(Blob(_triple(b["center"]), _triple(b["radii"])) for b in d["blobs"]),
        partitions=tuple(
            Partition(p["axis"], p["lo"], p["hi"], p["start"], p["end"],
                      tuple(PartitionOpening(**o) for o in p["openings"]))
            for p in d["partitions"]),
        rooms=tuple(tuple(_pair(p) for p in r) for r in d["rooms"]),
        allow_oblique=d["allow_oblique"],
    )


def cache_key(seed: int, kind: str, index: int, points_scale: float, half_res: bool) -> str:
    scale = "" if points_scale == 1.0 else f"-p{points_scale:g}"
    res = "-half" if half_res else ""
    return f"{kind}-s{seed}-i{index:03d}-v{FAMILY_VERSION}{scale}{res}"


def save_case(case: Case, path: Path) -> None:
    """``path``.npz (data and truth arrays) and ``path``.json (the rest), written atomically."""
    arrays: dict[str, np.ndarray] = {
        "labels": np.asarray(case.truth.labels),
        "element_index": np.asarray(case.truth.element_index),
        "aligned_from_input": np.asarray(case.truth.aligned_from_input),
    }
    meta: dict[str, Any] = {"name": case.name, "kind": case.kind, "family": case.family,
                            "source": case.data.source, "truth": _truth_to_dict(case.truth),
                            "room": _room_to_dict(case.room)}
    if isinstance(case.data, DepthFrame):
        arrays["depth_m"] = np.asarray(case.data.depth_m)
        k = case.data.intrinsics
        meta["intrinsics"] = [k.fx, k.fy, k.cx, k.cy, k.width, k.height]
    else:
        arrays["points_input"] = np.asarray(case.data.points_input)
        meta["organised_shape"] = case.data.organised_shape
    path.parent.mkdir(parents=True, exist_ok=True)
    tmp = path.with_name(path.name + ".tmp")
    with open(tmp.with_suffix(".npz"), "wb") as f:
        np.savez(f, **arrays)
    tmp.with_suffix(".json").write_text(json.dumps(meta))
    tmp.with_suffix(".npz").replace(path.with_suffix(".npz"))
    tmp.with_suffix(".json").replace(path.with_suffix(".json"))


def load_case(path: Path) -> Case | None:
    """A case saved by :func:`save_case`, or None when it is not there."""
    npz, js = path.with_suffix(".npz"), path.with_suffix(".json")
    if not (npz.exists() and js.exists()):
        return None
    meta = json.loads(js.read_text())
    with np.load(npz) as z:
        arrays = {k: z[k] for k in z.files}
    data: DepthFrame | PointCloud
    if "depth_m" in arrays:
        fx, fy, cx, cy, width, height = meta["intrinsics"]
        data = DepthFrame(arrays["depth_m"], Intrinsics(fx, fy, cx, cy, width, height),
                          source=meta["source"])
    else:
        shape = meta.get("organised_shape")
        data = PointCloud(arrays["points_input"], source=meta["source"],
                          organised_shape=None if shape is None else (shape[0], shape[1]))
    return Case(meta["name"], meta["kind"], data, _truth_from_dict(meta["truth"], arrays),
                _room_from_dict(meta["room"]), dict(meta["family"]))


# --------------------------------------------------------------------------- running


@dataclasses.dataclass(frozen=True)
class Config:
    """What every worker needs to make and run a case."""

    seed: int
    points_scale: float
    half_res: bool
    cache: Path | None
    project: bool
    baseline: bool
    o3d_threads: int


_METHODS: dict[str, Any] | None = None
_CONFIG: Config | None = None


def _init_worker(config: Config) -> None:
    global _METHODS, _CONFIG
    _CONFIG = config
    methods: dict[str, Any] = {}
    if config.project:
        method, note = load_project()
        if method is None:
            raise RuntimeError(note)
        methods["ours"] = method
    if config.baseline:
        method, note = load_baseline(config.seed, config.o3d_threads)
        if method is None:
            raise RuntimeError(note)
        methods["o3d"] = method
    _METHODS = methods


def make_case(config: Config, kind: str, index: int) -> Case:
    """Case ``index``: from the cache when it holds it, else generated (and cached)."""
    path = None
    if config.cache is not None:
        path = config.cache / cache_key(config.seed, kind, index, config.points_scale,
                                        config.half_res)
        cached = load_case(path)
        if cached is not None:
            return cached
    case = family_case(config.seed, kind, index, points_scale=config.points_scale,
                       half_res=config.half_res)
    if path is not None:
        save_case(case, path)
    return case


def run_task(task: tuple[str, int]) -> dict[str, Any]:
    """Make one case and run every method on it (in a worker, or in-process)."""
    assert _CONFIG is not None and _METHODS is not None
    kind, index = task
    start = time.perf_counter()
    try:
        case = make_case(_CONFIG, kind, index)
    except Exception as exc:  # the generator failed: a failed case of every method
        error = f"generation failed: {type(exc).__name__}: {exc}"
        family = family_attributes(_CONFIG.seed, kind, index)
        return {"name": f"{'fc' if kind == 'cloud' else 'fd'}{index:03d}-generation-failed",
                "kind": kind, "index": index, "family": family,
                "gen_s": time.perf_counter() - start,
                "metrics": {label: {"error": error, "up_ok": False} for label in _METHODS}}
    generated = time.perf_counter() - start
    metrics = {label: run_method(method, case)[0] for label, method in _METHODS.items()}
    return {"name": case.name, "kind": kind, "index": index, "family": case.family,
            "gen_s": generated, "metrics": _jsonable(metrics)}


def select(seed: int, n_clouds: int, n_frames: int,
           only: Mapping[str, set[str]]) -> list[tuple[str, int]]:
    """The (kind, index) of every case the filter keeps, clouds first."""
    tasks = []
    for kind, count in (("cloud", n_clouds), ("depth", n_frames)):
        for i in range(count):
            have = {**family_attributes(seed, kind, i), "kind": kind,
                    "index": str(i)}
            if all(have.get(key) in values for key, values in only.items()):
                tasks.append((kind, i))
    return tasks


def run_all(tasks: Sequence[tuple[str, int]], config: Config, jobs: int,
            progress: Callable[[int, dict[str, Any]], None] | None = None
            ) -> list[dict[str, Any]]:
    """Every task's result, in task order; ``jobs`` > 1 runs them in worker processes."""
    return run_tasks(tasks, run_task, _init_worker, (config,), jobs,
                     ["__main__", "manhattan_mesh.core.synthetic", "bench.metrics",
                      *(["manhattan_mesh.core.pipeline"] if config.project else [])], progress)


def main(argv: Sequence[str] | None = None) -> int:
    parser = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    parser.add_argument("--seed", type=int, default=0, metavar="S", help="seed of the family")
    parser.add_argument("--clouds", type=int, default=200, metavar="N", help="clouds (200)")
    parser.add_argument("--frames", type=int, default=200, metavar="N", help="depth frames (200)")
    parser.add_argument("--jobs", type=int, default=1, metavar="J", help="worker processes")
    parser.add_argument("--only", action="append", default=[], metavar="KEY=VALUE",
                        help="keep the cases with this attribute value (repeatable: the same "
                             "key ORs, different keys AND); keys: the attributes, kind, index")
    parser.add_argument("--json", type=Path, default=None, metavar="OUT",
                        help="write every per-case metric with its attributes")
    parser.add_argument("--compare", type=Path, default=None, metavar="OLD",
                        help="print the cases whose checks changed against an older --json")
    parser.add_argument("--cache", type=Path, default=None, metavar="DIR",
                        help="keep generated cases here (npz + json) and reuse them")
    parser.add_argument("--baseline", action="store_true", help="also run the Open3D baseline")
    parser.add_argument("--no-project", action="store_true", help="skip the project's pipeline")
    parser.add_argument("--o3d-threads", type=int, default=1, metavar="T",
                        help="Open3D threads (more than 1 is faster but not reproducible)")
    parser.add_argument("--points-scale", type=float, default=1.0, metavar="F",
                        help="scale the clouds' 100k-400k points (small clouds for tests)")
    parser.add_argument("--half-res", action="store_true",
                        help="render the depth frames at 320x240 instead of 640x480")
    parser.add_argument("--worst", type=int, default=5, metavar="K",
                        help="worst cases listed per metric")
    parser.add_argument("-q", "--quiet", action="store_true", help="no progress on stderr")
    args = parser.parse_args(argv)

    config = Config(args.seed, args.points_scale, args.half_res, args.cache,
                    not args.no_project, args.baseline, args.o3d_threads)
    methods = (["ours"] if config.project else []) + (["o3d"] if config.baseline else [])
    tasks = select(args.seed, args.clouds, args.frames, parse_only(args.only))
    print(f"manhattan-mesh family benchmark  seed={args.seed}  generator v{FAMILY_VERSION}  "
          f"{sum(k == 'cloud' for k, _ in tasks)} clouds + {sum(k == 'depth' for k, _ in tasks)} "
          f"frames  jobs={args.jobs}  python {platform.python_version()}  numpy {np.__version__}")
    start = time.perf_counter()

    def progress(done: int, result: dict[str, Any]) -> None:
        if args.quiet:
            return
        notes = [f"{m}: {r['error'][:60]}" for m, r in result["metrics"].items() if "error" in r]
        print(f"[{done}/{len(tasks)}] {result['name']} ({result['gen_s']:.1f} s to make) "
              + "; ".join(notes), file=sys.stderr, flush=True)

    results = run_all(tasks, config, args.jobs, progress)
    elapsed = time.perf_counter() - start
    print(f"  {len(results)} cases in {elapsed:.0f} s "
          f"(making them: {sum(r['gen_s'] for r in results):.0f} s)\n")

    report: dict[str, Any] = {
        "seed": args.seed, "n_clouds": args.clouds, "n_frames": args.frames,
        "generator_version": FAMILY_VERSION, "points_scale": args.points_scale,
        "half_res": args.half_res, "only": sorted(args.only), "methods": methods,
        "cases": results, "targets": {},
    }
    for method in methods:
        for kind in KINDS:
            kind_results = [r for r in results if r["kind"] == kind]
            if not kind_results:
                continue
            title = f"{TITLES[kind]}: {method} ({len(kind_results)} cases)"
            print(family_table(title, kind, kind_results, method) + "\n")
            print(family_table(
                f"{TITLES[kind]}: {method}, objects (counts pooled; failure modes: true objects "
                "merged / split / poor fit / missed, boxes merged / fragment / false)",
                kind, kind_results, method, objects=True) + "\n")
            metrics = [r["metrics"][method] for r in kind_results if method in r["metrics"]]
            confidence = [c for m in metrics for c in m.get("obj_pred_confidence", [])]
            if confidence:
                rel = reliability(confidence,
                                  [v for m in metrics for v in m.get("obj_pred_iou", [])])
                report.setdefault("reliability", {})[f"{method}/{kind}"] = rel
                print(reliability_table(
                    f"{TITLES[kind]}: {method}, cuboid confidence against how often such a "
                    "cuboid is a true object (IoU >= 0.25)", rel) + "\n")
            rows = target_rows(kind, kind_results, method)
            report["targets"][f"{method}/{kind}"] = rows
            print(targets_table(f"{TITLES[kind]}: {method}, targets", rows) + "\n")
            print(worst_cases(kind, kind_results, method, args.seed, args.worst) + "\n")
    if args.compare is not None:
        print(compare(json.loads(args.compare.read_text()), report) + "\n")
    if args.json is not None:
        args.json.write_text(json.dumps(_jsonable(report), indent=1) + "\n")
        print(f"wrote {args.json}")
    return 0


if __name__ == "__main__":
    sys.exit(main())
