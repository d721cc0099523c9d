"""Fit the objects' confidence map (``core.pipeline.objects.constraints.CALIBRATION``).

A cuboid's confidence should be the probability that it is a true object:
that its one-to-one assignment to a true box (``bench.metrics.object_metrics``)
has IoU 0.25 or more. This runs the benchmark family (one seed, clouds and
depth frames), records each cuboid's evidence (``constraints.EVIDENCE``) and
whether it was a true object, fits a logistic regression (L2, on
standardised evidence) and prints the fitted map as a Python tuple, with the
reliability tables of the map in use and of the fitted one on the same
cases. Fit on one seed, check on another (``bench/family.py`` prints the
reliability of the map in use) and on the real S3DIS room (``bench/real.py``).

Usage::

    python bench/calibrate.py --seed 1 --jobs 2 --cache /tmp/family-cache-1
    python bench/calibrate.py --seed 1 --clouds 50 --frames 50     # quicker
"""

from __future__ import annotations

import argparse
import multiprocessing
import sys
from collections.abc import Sequence
from pathlib import Path
from typing import Any

REPO = Path(__file__).resolve().parents[1]
if str(REPO) not in sys.path:  # run as a script: make ``bench`` importable
    sys.path.insert(0, str(REPO))

import numpy as np  # noqa: E402
from numpy.typing import NDArray  # noqa: E402
from scipy.optimize import minimize  # noqa: E402

from bench.family import Config, make_case, select  # noqa: E402
from bench.metrics import OBJECT_IOU_LOOSE, evaluate, reliability, reliability_table  # noqa: E402

#: L2 weight of the logistic fit, on standardised evidence.
L2 = 1.0

_CONFIG: Config | None = None


def _init(config: Config) -> None:
    global _CONFIG
    _CONFIG = config


def cuboid_evidence(task: tuple[str, int]) -> tuple[list[list[float]], list[float], list[float]]:
    """One case: each cuboid's evidence, confidence in use and assigned IoU."""
    import manhattan_mesh.core.pipeline.objects as objects
    from manhattan_mesh.core.pipeline import reconstruct

    assert _CONFIG is not None
    try:
        case = make_case(_CONFIG, *task)
    except Exception:  # the generator failed (bench/family.py counts it failed)
        return [], [], []
    rated: list[Any] = []
    original = objects.rate

    def recording(kept: list[Any], *args: Any, **kwargs: Any) -> None:
        original(kept, *args, **kwargs)
        rated.extend(kept)

    objects.rate = recording  # type: ignore[assignment]
    try:
        rec = reconstruct(case.data)
    except Exception:  # a failed case has no cuboids to calibrate
        return [], [], []
    finally:
        objects.rate = original  # type: ignore[assignment]
    metrics = evaluate(rec, case.truth, case.kind)
    evidence = [np.asarray(box.evidence, dtype=np.float64).tolist() for box in rated]
    # ``rated`` is in the order of the scene's cuboids (``to_cuboids(kept)``).
    assert len(evidence) == len(metrics["obj_pred_iou"])
    return evidence, metrics["obj_pred_confidence"], metrics["obj_pred_iou"]


def fit(evidence: NDArray[np.float64], truth: NDArray[np.bool_]) -> NDArray[np.float64]:
    """Intercept and weights of the logistic regression of ``truth`` on ``evidence``.

    The fit is on standardised columns with an L2 penalty ``L2`` (not on the
    intercept); the weights returned apply to the raw evidence.
    """
    mean = evidence.mean(axis=0)
    scale = evidence.std(axis=0)
    scale[scale == 0] = 1.0
    x = np.column_stack([np.ones(len(evidence)), (evidence - mean) / scale])
    y = truth.astype(np.float64)

    def loss(w: NDArray[np.float64]) -> tuple[float, NDArray[np.float64]]:
        z = x @ w
        p = 1.0 / (1.0 + np.exp(-z))
        nll = float(np.sum(np.logaddexp(0.0, z) - y * z)) + 0.5 * L2 * float(w[1:] @ w[1:])
        grad = x.T @ (p - y)
        grad[1:] += L2 * w[1:]
        return nll, grad

    w = minimize(loss, np.zeros(x.shape[1]), jac=True, method="L-BFGS-B").x
    weights = w[1:] / scale
    return np.r_[w[0] - float(weights @ mean), weights]


def main(argv: Sequence[str] | None = None) -> int:
    parser = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    parser.add_argument("--seed", type=int, default=1, help="seed of the family to fit on")
    parser.add_argument("--clouds", type=int, default=200, help="clouds (200)")
    parser.add_argument("--frames", type=int, default=200, help="depth frames (200)")
    parser.add_argument("--jobs", type=int, default=1, help="worker processes")
    parser.add_argument("--cache", type=Path, default=None, help="cached cases (bench/family.py)")
    args = parser.parse_args(argv)
    from manhattan_mesh.core.pipeline.objects.constraints import CALIBRATION, EVIDENCE

    config = Config(args.seed, 1.0, False, args.cache, True, False, 1)
    tasks = select(args.seed, args.clouds, args.frames, {})
    if args.jobs > 1:
        with multiprocessing.get_context("forkserver").Pool(
                args.jobs, initializer=_init, initargs=(config,)) as pool:
            results = []
            for k, result in enumerate(pool.imap(cuboid_evidence, tasks, chunksize=1), 1):
                results.append(result)
                if k % 50 == 0:
                    print(f"[{k}/{len(tasks)}]", file=sys.stderr, flush=True)
    else:
        _init(config)
        results = [cuboid_evidence(t) for t in tasks]
    evidence = np.array([e for r in results for e in r[0]], dtype=np.float64)
    in_use = np.array([c for r in results for c in r[1]], dtype=np.float64)
    iou = np.array([v for r in results for v in r[2]], dtype=np.float64)
    truth = iou >= OBJECT_IOU_LOOSE
    print(f"seed {args.seed}: {len(tasks)} cases, {len(iou)} cuboids, "
          f"{int(truth.sum())} true objects (IoU >= {OBJECT_IOU_LOOSE})\n")
    print(reliability_table("the map in use", reliability(in_use, iou)) + "\n")
    w = fit(evidence, truth)
    fitted = 1.0 / (1.0 + np.exp(-(w[0] + evidence @ w[1:])))
    print(reliability_table("the fitted map, on the cases it was fitted on",
                            reliability(fitted, iou)) + "\n")
    print("in use: " + ", ".join(f"{v:.3g}" for v in CALIBRATION))
    print("weights: intercept " + ", ".join(f"{n} {v:+.3f}" for n, v in zip(EVIDENCE, w[1:],
                                                                            strict=True)))
    print("CALIBRATION = (" + ", ".join(f"{v:.4f}" for v in w) + ")")
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
