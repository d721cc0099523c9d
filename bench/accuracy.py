"""Accuracy benchmark: the project's pipeline and an Open3D baseline, side by side.

Every synthetic case (``core.synthetic.benchmark_cases``: whole-room clouds and
Kinect-like depth frames, with ground truth) goes through
``core.pipeline.reconstruct`` and through ``bench.o3d_baseline.reconstruct_o3d``;
one metric code path (``bench.metrics``) scores both. With ``--real`` the
project also runs on the real frames and scans in ``../shared/data/real/``.

Usage::

    python bench/accuracy.py                 # 12 clouds + 12 depth frames
    python bench/accuracy.py --quick         # 3 + 3 small cases
    python bench/accuracy.py --cases 4 --seed 1 --no-baseline --json out.json
    python bench/accuracy.py --no-project    # the baseline alone
    python bench/accuracy.py --o3d-threads 2 # faster baseline, RANSAC no longer reproducible
    python bench/accuracy.py --real          # also the real data

Angles are degrees, lengths centimetres, times seconds. Tables go to stdout.
Cloud case names carry their options: ``w`` windows, ``o`` outliers seen
through them, ``u`` uneven density. "recall" is found/expected true walls
(every wall of a whole-room cloud, the visible walls of a depth frame).
The objects table matches each method's cuboids to the true boxes and items
(in a depth frame, those with 150 samples or more) by 3-D IoU: mean IoU, recall
at IoU 0.25 and 0.5, precision at 0.25 and the F1 of the object label.
"""

from __future__ import annotations

import argparse
import json
import math
import platform
import sys
import time
from collections.abc import Callable, Sequence
from pathlib import Path
from typing import Any

REPO = Path(__file__).resolve().parents[1]
if str(REPO) not in sys.path:  # run as a script: make ``bench`` importable
    sys.path.insert(0, str(REPO))

import numpy as np  # noqa: E402

from bench.metrics import (  # noqa: E402
    evaluate,
    failed_metrics,
    plane_residuals_m,
    summarise,
)
from manhattan_mesh.core.synthetic import Case, benchmark_cases  # noqa: E402

REAL_DIR = REPO.parent / "shared" / "data" / "real"

#: How to read each real file (``shared/data/real/MANIFEST.md``).
REAL_FILES: dict[str, dict[str, Any]] = {
    "7scenes_redkitchen_frame-000008.depth.png": {
        "intrinsics": "585,585,320,240", "depth_scale": 1000.0},
    "sun_corridor_depth.png": {
        "intrinsics": "570.34,570.34,320,240", "depth_encoding": "sun"},
    "nyu_basement_rawdepth.pgm": {
        "intrinsics": "582.624,582.691,313.045,238.444", "depth_encoding": "nyu_disparity"},
    "redwood_iclnuim_livingroom1_depth_00000.png": {
        "intrinsics": "525,525,319.5,239.5", "depth_scale": 1000.0},
    "pcl_room_scan1.pcd": {},
}

Method = Callable[[Any], Any]


def load_project() -> tuple[Method | None, str]:
    """``core.pipeline.reconstruct``, or None and why not."""
    try:
        from manhattan_mesh.core.pipeline import reconstruct  # type: ignore[attr-defined]
    except Exception as exc:  # absent, or still being written
        return None, f"manhattan_mesh.core.pipeline.reconstruct is not available ({exc})"
    return ((lambda data: reconstruct(data, params=None, gravity=None)),
            "manhattan_mesh.core.pipeline")


def load_baseline(seed: int, threads: int) -> tuple[Method | None, str]:
    """The Open3D baseline, or None and why not."""
    try:
        import open3d

        from bench.o3d_baseline import BaselineOptions, reconstruct_o3d
    except ImportError as exc:
        return None, f"open3d is not installed ({exc}); pip install -e '.[bench]'"
    options = BaselineOptions(threads=threads)
    note = f"open3d {open3d.__version__}, RANSAC seed {seed}, {threads} thread(s)"
    return (lambda data: reconstruct_o3d(data, seed=seed, options=options)), note


def run_method(method: Method, case: Case) -> tuple[dict[str, Any], Any]:
    """Metrics of one method on one case (a raised error becomes a failed case)."""
    start = time.perf_counter()
    try:
        rec = method(case.data)
    except Exception as exc:  # a failure is a result here, not a crash of the benchmark
        metrics = failed_metrics(case.truth, case.kind, f"{type(exc).__name__}: {exc}")
        metrics["time_s"] = time.perf_counter() - start
        return metrics, None
    elapsed = time.perf_counter() - start
    metrics = evaluate(rec, case.truth, case.kind)
    metrics["time_s"] = elapsed
    return metrics, rec


# --------------------------------------------------------------------------- formatting


def _fmt(value: Any, spec: str = ".3f", width: int = 7) -> str:
    if value is None or (isinstance(value, float) and math.isnan(value)):
        return "-".rjust(width)
    if isinstance(value, float) and math.isinf(value):
        return "inf".rjust(width)
    return format(value, spec).rjust(width)


#: (header, unit, metric key, format spec, width)
_COLUMNS: tuple[tuple[str, str, str, str, int], ...] = (
    ("frame", "deg", "frame_deg", ".3f", 8),
    ("axes", "deg", "axes_deg", ".3f", 8),
    ("up", "deg", "up_deg", ".2f", 7),
    ("floor", "cm", "floor_cm", ".2f", 7),
    ("ceil", "cm", "ceiling_cm", ".2f", 7),
    ("wall", "cm", "wall_cm", ".2f", 7),
    ("recall", "", "recall", "", 7),
    ("spur", "", "spurious", "d", 5),
    ("fpIoU", "", "fp_iou", ".3f", 6),
    ("F1", "struct", "f1_structure", ".3f", 6),
    ("F1", "floor", "f1_floor", ".3f", 6),
    ("F1", "ceil", "f1_ceiling", ".3f", 6),
    ("F1", "wall", "f1_wall", ".3f", 6),
    ("resid", "cm", "residual_cm", ".2f", 6),
    ("time", "s", "time_s", ".2f", 6),
)
_NAME_WIDTH = 15


def case_table(title: str, names: Sequence[str], rows: Sequence[dict[str, Any]]) -> str:
    """One fixed-width table: a row per case."""
    head1 = "case".ljust(_NAME_WIDTH) + "".join(h.rjust(w) for h, _, _, _, w in _COLUMNS)
    head2 = "".ljust(_NAME_WIDTH) + "".join(u.rjust(w) for _, u, _, _, w in _COLUMNS)
    lines = [title, head1, head2, "-" * len(head1)]
    for name, row in zip(names, rows, strict=True):
        cells = []
        for _, _, key, spec, width in _COLUMNS:
            if key == "recall":
                text = f"{row.get('walls_matched', 0)}/{row.get('walls_true', 0)}"
                cells.append(text.rjust(width))
            else:
                cells.append(_fmt(row.get(key), spec, width))
        line = name[:_NAME_WIDTH].ljust(_NAME_WIDTH) + "".join(cells)
        if "error" in row:
            line += f"  !! {row['error'][:60]}"
        lines.append(line)
    return "\n".join(lines)


#: Object columns of one method: (header, unit, metric key or count pair, format spec, width).
_OBJECT_COLUMNS: tuple[tuple[str, str, str, str, int], ...] = (
    ("pred", "", "obj_pred", "d", 5),
    ("IoU", "mean", "obj_iou", ".3f", 6),
    ("R@.25", "", "obj_hit25/obj_true", "", 7),
    ("R@.5", "", "obj_hit50/obj_true", "", 7),
    ("P@.25", "", "obj_pred_hit25/obj_pred", "", 7),
    ("F1", "obj", "f1_object", ".3f", 6),
    ("IoU", "round", "round_iou", ".3f", 6),
)


def _object_cells(row: dict[str, Any] | None) -> str:
    cells = []
    for _, _, key, spec, width in _OBJECT_COLUMNS:
        if row is None:
            cells.append("-".rjust(width))
        elif "/" in key:
            hit, total = key.split("/")
            cells.append(f"{row.get(hit, 0)}/{row.get(total, 0)}".rjust(width))
        else:
            cells.append(_fmt(row.get(key), spec, width))
    return "".join(cells)


def object_table(title: str, names: Sequence[str],
                 rows: dict[str, Sequence[dict[str, Any]]]) -> str:
    """Object metrics of every method side by side: a row per case.

    ``true`` counts the true boxes and items that should be found (the seen
    ones in a depth frame); R and P are matched/true and matched/predicted
    counts; "round IoU" is the mean IoU of the round things that got a box.
    """
    methods = list(rows)
    block = sum(w for *_, w in _OBJECT_COLUMNS)
    head0 = "".ljust(_NAME_WIDTH + 5) + "".join(f"  {m}".ljust(block) for m in methods)
    head1 = "case".ljust(_NAME_WIDTH) + "true".rjust(5) + "".join(
        "".join(h.rjust(w) for h, _, _, _, w in _OBJECT_COLUMNS) for _ in methods)
    head2 = "".ljust(_NAME_WIDTH + 5) + "".join(
        "".join(u.rjust(w) for _, u, _, _, w in _OBJECT_COLUMNS) for _ in methods)
    lines = [title, head0.rstrip(), head1, head2, "-" * len(head1)]
    for k, name in enumerate(names):
        n_true = next((r[k].get("obj_true") for r in rows.values()), None)
        line = name[:_NAME_WIDTH].ljust(_NAME_WIDTH) + _fmt(n_true, "d", 5)
        line += "".join(_object_cells(rows[m][k]) for m in methods)
        lines.append(line)
    return "\n".join(lines)


def summary_table(title: str, summaries: dict[str, list[dict[str, Any]] | None]) -> str:
    """Targets against the medians/worst values of each method."""
    methods = list(summaries)
    head = f"{'target':<18}{'rule':<18}" + "".join(f"{m:>12}{'':>6}" for m in methods)
    lines = [title, head, "-" * len(head)]
    reference = next((s for s in summaries.values() if s is not None), None)
    if reference is None:
        return "\n".join([*lines, "(no method ran)"])
    for k, item in enumerate(reference):
        line = f"{item['target']:<18}{item['rule']:<18}"
        for m in methods:
            s = summaries[m]
            if s is None:
                line += f"{'-':>12}{'':>6}"
                continue
            value = s[k]["value"]
            text = ("yes" if value == 1.0 else "no") if s[k]["statistic"] == "all" \
                else _fmt(value, ".4f", 12).strip()
            verdict = "" if s[k]["pass"] is None else ("PASS" if s[k]["pass"] else "MISS")
            line += f"{text:>12}{verdict:>6}"
        lines.append(line)
    return "\n".join(lines)


def _timing_line(label: str, rows: Sequence[dict[str, Any]]) -> str:
    times = [r["time_s"] for r in rows]
    return (f"{label}: total {sum(times):.1f} s, median {np.median(times):.2f} s, "
            f"max {max(times):.2f} s per case")


# --------------------------------------------------------------------------- real data


def run_real(methods: dict[str, Method]) -> tuple[str, list[dict[str, Any]]]:
    """Run each method on every known file of the real data; a table and the rows."""
    lines = [f"Real data ({REAL_DIR}); walls: all / observed (the rest close the footprint)"]
    try:
        from manhattan_mesh.core.readers import read_input  # type: ignore[attr-defined]
    except Exception as exc:  # absent, or still being written
        lines.append(f"  skipped: core.readers.read_input is not available ({exc})")
        return "\n".join(lines), []
    if not REAL_DIR.is_dir():
        return "\n".join([*lines, "  skipped: the directory does not exist"]), []
    head = (f"{'file':<46}{'method':<10}{'floor m':>9}{'ceil m':>8}{'height':>8}{'walls':>6}"
            f"{'seen':>5}{'resid cm':>9}{'time s':>8}")
    lines += [head, "-" * len(head)]
    rows: list[dict[str, Any]] = []
    for path in sorted(REAL_DIR.iterdir()):
        if path.name not in REAL_FILES:
            continue
        try:
            data = read_input(path, **REAL_FILES[path.name])
        except Exception as exc:
            lines.append(f"{path.name:<46}read failed: {type(exc).__name__}: {exc}"[:140])
            continue
        for label, method in methods.items():
            start = time.perf_counter()
            try:
                rec = method(data)
            except Exception as exc:
                lines.append(f"{path.name:<46}{label:<10}failed: {type(exc).__name__}: {exc}"[:140])
                rows.append({"file": path.name, "method": label, "error": str(exc)})
                continue
            elapsed = time.perf_counter() - start
            scene = rec.scene
            floor = float(scene.floor.height)
            ceiling = None if scene.ceiling is None else float(scene.ceiling.height)
            row = {
                "file": path.name, "method": label, "floor_m": floor, "ceiling_m": ceiling,
                "room_height_m": None if ceiling is None else ceiling - floor,
                "walls": len(scene.walls),
                "walls_observed": sum(1 for w in scene.walls if w.observed_fraction > 0),
                "residual_cm": 100 * plane_residuals_m(rec),
                "time_s": elapsed,
            }
            rows.append(row)
            lines.append(
                f"{path.name[:45]:<46}{label:<10}{_fmt(floor, '.3f', 9)}{_fmt(ceiling, '.3f', 8)}"
                f"{_fmt(row['room_height_m'], '.3f', 8)}"
                f"{row['walls']:>6d}{row['walls_observed']:>5d}"
                f"{_fmt(row['residual_cm'], '.2f', 9)}{elapsed:>8.2f}"
            )
    return "\n".join(lines), rows


# --------------------------------------------------------------------------- main


def _jsonable(value: Any) -> Any:
    if isinstance(value, dict):
        return {k: _jsonable(v) for k, v in value.items()}
    if isinstance(value, list | tuple):
        return [_jsonable(v) for v in value]
    if isinstance(value, np.generic):
        value = value.item()
    if isinstance(value, float) and not math.isfinite(value):
        return None
    return value


def main(argv: Sequence[str] | None = None) -> int:
    parser = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    parser.add_argument("--quick", action="store_true", help="3 + 3 small cases")
    parser.add_argument("--cases", type=int, default=None, metavar="N",
                        help="only the first N cases of each kind")
    parser.add_argument("--seed", type=int, default=0, metavar="S", help="seed of the cases")
    parser.add_argument("--no-baseline", action="store_true", help="skip the Open3D baseline")
    parser.add_argument("--no-project", action="store_true", help="skip the project's pipeline")
    parser.add_argument("--o3d-threads", type=int, default=1, metavar="T",
                        help="Open3D threads (more than 1 is faster but not reproducible)")
    parser.add_argument("--real", action="store_true", help="also run on ../shared/data/real/")
    parser.add_argument("--json", type=Path, default=None, metavar="OUT",
                        help="write every number to this JSON file")
    args = parser.parse_args(argv)

    methods: dict[str, Method] = {}
    notes = []
    if not args.no_project:
        method, note = load_project()
        notes.append(f"ours: {note}")
        if method is not None:
            methods["ours"] = method
    if not args.no_baseline:
        method, note = load_baseline(args.seed, args.o3d_threads)
        notes.append(f"o3d:  {note}")
        if method is not None:
            methods["o3d"] = method
    print(f"manhattan-mesh accuracy benchmark  seed={args.seed}  quick={args.quick}  "
          f"python {platform.python_version()}  numpy {np.__version__}")
    for note in notes:
        print("  " + note)

    start = time.perf_counter()
    cases = benchmark_cases(seed=args.seed, quick=args.quick, limit=args.cases)
    print(f"  {len(cases)} cases generated in {time.perf_counter() - start:.1f} s\n")

    results: dict[str, dict[str, list[dict[str, Any]]]] = {}
    for case in cases:
        for label, method in methods.items():
            metrics, _ = run_method(method, case)
            results.setdefault(case.kind, {}).setdefault(label, []).append(metrics)

    report: dict[str, Any] = {"seed": args.seed, "quick": args.quick, "kinds": {}}
    titles = {"cloud": "Whole-room point clouds", "depth": "Depth frames"}
    for kind in ("cloud", "depth"):
        kind_cases = [c for c in cases if c.kind == kind]
        if not kind_cases:
            continue
        names = [c.name for c in kind_cases]
        summaries: dict[str, list[dict[str, Any]] | None] = {}
        for label in ("ours", "o3d"):
            rows = results.get(kind, {}).get(label)
            if rows is None:
                if (label == "ours" and args.no_project) or (label == "o3d" and args.no_baseline):
                    continue
                summaries[label] = None
                continue
            print(case_table(f"{titles[kind]}: {label} ({len(rows)} cases)", names, rows))
            print(_timing_line(f"  {label} time", rows) + "\n")
            summaries[label] = summarise(rows, kind)
        ran = {m: results[kind][m] for m in ("ours", "o3d") if m in results.get(kind, {})}
        if ran:
            print(object_table(f"{titles[kind]}: objects", names, ran) + "\n")
        print(summary_table(f"{titles[kind]}: targets", summaries) + "\n")
        report["kinds"][kind] = {
            "cases": names,
            "metrics": {m: results.get(kind, {}).get(m) for m in methods},
            "summary": summaries,
        }

    if args.real:
        text, rows = run_real(methods)
        print(text + "\n")
        report["real"] = rows

    if args.json is not None:
        args.json.write_text(json.dumps(_jsonable(report), indent=2) + "\n")
        print(f"wrote {args.json}")
    return 0


if __name__ == "__main__":
    sys.exit(main())
