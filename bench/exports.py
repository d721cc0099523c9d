"""Export benchmark: size and time of every registered format on real scenes.

Each real file (``../shared/data/real/``, read as ``bench/accuracy.py`` reads
it) is reconstructed once; then its solids are built (cuboids, and with
detail meshes) and every exporter writes it ``--repeat`` times. The table
gives the file size and the median export time, plus the time to build the
solids. Times are milliseconds of wall clock on this machine, medians.

Usage::

    python bench/exports.py                         # kitchen frame and room scan
    python bench/exports.py --files pcl_room_scan1.pcd --repeat 7
    python bench/exports.py --detail mesh           # objects as detail meshes
"""

from __future__ import annotations

import argparse
import statistics
import sys
import time
from pathlib import Path

REPO = Path(__file__).resolve().parents[1]
if str(REPO) not in sys.path:  # run as a script: make ``bench`` importable
    sys.path.insert(0, str(REPO))

from bench.accuracy import REAL_DIR, REAL_FILES  # noqa: E402
from manhattan_mesh.core.pipeline import reconstruct  # noqa: E402
from manhattan_mesh.core.readers import read_input  # noqa: E402
from manhattan_mesh.core.solids import build_solids  # noqa: E402
from manhattan_mesh.exporters.base import ExportOptions, file_name, render  # noqa: E402
from manhattan_mesh.exporters.registry import get_exporter, list_exporters  # noqa: E402

DEFAULT_FILES = ("7scenes_redkitchen_frame-000008.depth.png", "pcl_room_scan1.pcd")


def _median_ms(fn: object, repeat: int) -> tuple[float, object]:
    times, value = [], None
    for _ in range(repeat):
        started = time.perf_counter()
        value = fn()  # type: ignore[operator]
        times.append(1000.0 * (time.perf_counter() - started))
    return statistics.median(times), value


def bench_file(name: str, repeat: int, detail: str) -> list[str]:
    path = REAL_DIR / name
    data = read_input(path, **REAL_FILES[name])
    result = reconstruct(data)
    scene = result.scene
    options = ExportOptions(detail=detail)  # type: ignore[arg-type]
    solids_ms, solids = _median_ms(
        lambda: build_solids(result, detail=detail == "mesh"), max(1, repeat // 2)
    )
    lines = [
        f"{name}: {data.n_samples} samples, {len(scene.walls)} walls, "
        f"{len(scene.objects)} objects, ceiling {'yes' if scene.ceiling else 'no'}; "
        f"solids ({detail}) {solids_ms:.1f} ms",
        f"{'format':<11} {'file':<15} {'bytes':>10} {'export ms':>10}",
    ]
    for info in list_exporters():
        exporter = get_exporter(info.name)
        if info.name == "labels_png" and result.labels.ndim != 2:
            continue
        ms, payload = _median_ms(lambda e=exporter: render(e, result, options, solids), repeat)
        size = len(payload)  # type: ignore[arg-type]
        lines.append(
            f"{info.name:<11} {file_name(exporter, options):<15} {size:>10,} {ms:>10.1f}"
        )
    return lines


def main(argv: list[str] | None = None) -> int:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--files", nargs="*", default=list(DEFAULT_FILES))
    parser.add_argument("--repeat", type=int, default=5, help="runs per export (median)")
    parser.add_argument("--detail", choices=("cuboids", "mesh"), default="cuboids")
    args = parser.parse_args(argv)
    for name in args.files:
        print("\n".join(bench_file(name, args.repeat, args.detail)))
        print()
    return 0


if __name__ == "__main__":
    sys.exit(main())
