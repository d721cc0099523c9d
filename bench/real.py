"""Real-data benchmark: the project's pipeline and the Open3D baseline on real, labelled data.

Four sections, each skipped with a printed reason when its data is absent
(``../shared/data/real/``, see its MANIFEST.md):

``s3dis``
    The labelled S3DIS office room, as given and under ``--rotations`` seeded
    random rotations ``p -> R @ p``. The S3DIS classes are mapped to the
    contract (ceiling 2, floor 1, wall 3; beam, column, window and door left
    out of every score; the rest non-structure). Per run: F1, precision and
    recall of floor, ceiling, wall and structure (labels 1-3 against the
    rest), where each class's samples went, up, floor and ceiling errors.
``files``
    Every file of ``bench.accuracy.REAL_FILES``, with the checks MANIFEST.md
    supports: the PCL robot scan's floor and ceiling, the SUN corridor's
    width, Redwood's pose, a floor below every depth camera.
``sequence``
    49 frames of the 7-Scenes kitchen: each frame's up and floor plane,
    mapped to the world frame the poses share, must agree across frames (and
    with ``7scenes_redkitchen_frame-000008``).
``organised``
    Each real depth frame back-projected into an organised cloud (camera
    frame, image grid kept) and an unorganised one (its valid points,
    shuffled), reconstructed as point clouds: the project's method only (the
    baseline ignores the grid); their up and floor should be the depth frame's.

Usage::

    python bench/real.py                          # everything, 4 rotations, with the baseline
    python bench/real.py --only s3dis --rotations 1 --no-baseline
    python bench/real.py --only files --only sequence --json out.json

Angles are degrees, heights metres, height errors and spreads centimetres,
times seconds. Tables go to stdout; ``--json`` writes every number.
"""

from __future__ import annotations

import argparse
import json
import platform
import re
import sys
import time
from collections.abc import Callable, Iterable, Sequence
from dataclasses import dataclass
from pathlib import Path
from typing import Any

REPO = Path(__file__).resolve().parents[1]
if str(REPO) not in sys.path:  # run as a script: make ``bench`` importable
    sys.path.insert(0, str(REPO))

import numpy as np  # noqa: E402
from numpy.typing import NDArray  # noqa: E402

from bench.accuracy import (  # noqa: E402
    REAL_DIR,
    REAL_FILES,
    _fmt,
    _jsonable,
    load_baseline,
    load_project,
)
from bench.metrics import (  # noqa: E402
    FACE_ON_SAMPLES_M,
    PRED_MODES,
    STRUCTURE_LABELS,
    TRUE_MODES,
    UP_CORRECT_DEG,
    detection_scores,
    face_offsets,
    held_by_samples,
    label_scores,
    reliability,
    reliability_table,
)
from manhattan_mesh.core.scene import (  # noqa: E402
    LABEL_CEILING,
    LABEL_CLUTTER,
    LABEL_FLOOR,
    LABEL_NAMES,
    LABEL_OBJECT,
    LABEL_UNUSED,
    LABEL_WALL,
)

FloatArray = NDArray[np.float64]
Method = Callable[[Any], Any]

SECTIONS = ("s3dis", "files", "sequence", "organised")

S3DIS_FILE = "s3dis_office_room_labelled.npz"
SEQUENCE_DIR = "7scenes_redkitchen_seq"
KITCHEN_FRAME = "7scenes_redkitchen_frame-000008.depth.png"
KITCHEN_POSE = "7scenes_redkitchen_frame-000008.pose.txt"
REDWOOD_FRAME = "redwood_iclnuim_livingroom1_depth_00000.png"
REDWOOD_LOG = "redwood_iclnuim_livingroom1_trajectory.log"
SUN_FRAME = "sun_corridor_depth.png"
PCL_SCAN = "pcl_room_scan1.pcd"
#: How the sequence's frames are read (MANIFEST.md: 7-Scenes K, millimetres).
SEQUENCE_READ: dict[str, Any] = {"intrinsics": "585,585,320,240", "depth_scale": 1000.0}
#: Every this many frames of the sequence also goes through the organised section.
ORGANISED_SEQUENCE_STRIDE = 8

# --------------------------------------------------------------------------- S3DIS labels

#: S3DIS class names by index (MANIFEST.md).
S3DIS_CLASSES: tuple[str, ...] = (
    "ceiling", "floor", "wall", "beam", "column", "window", "door",
    "table", "chair", "sofa", "bookcase", "board", "clutter",
)
#: Truth code of a sample left out of every score; ``bench.metrics.label_scores``
#: leaves truth 0 out too.
TRUTH_IGNORED = LABEL_UNUSED
#: S3DIS class index -> the truth's contract label. Beam, column, window and
#: door are neither structure nor not (a column is structure the contract has
#: no name for; a door or window lies in its wall): ignored. Furniture and the
#: board are objects, clutter is clutter; the scores only tell 1-3 from the rest.
S3DIS_TO_CONTRACT: NDArray[np.uint8] = np.array(
    [LABEL_CEILING, LABEL_FLOOR, LABEL_WALL,
     TRUTH_IGNORED, TRUTH_IGNORED, TRUTH_IGNORED, TRUTH_IGNORED,
     LABEL_OBJECT, LABEL_OBJECT, LABEL_OBJECT, LABEL_OBJECT, LABEL_OBJECT, LABEL_CLUTTER],
    dtype=np.uint8,
)
#: The scored classes: name -> the contract labels that count as that class.
SCORED_CLASSES: dict[str, tuple[int, ...]] = {
    "structure": tuple(STRUCTURE_LABELS),
    "floor": (LABEL_FLOOR,),
    "ceiling": (LABEL_CEILING,),
    "wall": (LABEL_WALL,),
}
#: Half-width of the height band of the "plane oracle" (the pipeline's default
#: ``plane_tolerance``), m.
PLANE_BAND_M = 0.03
#: Predicted label codes 0-6, the columns of the confusion counts.
N_LABELS = max(LABEL_NAMES) + 1
#: Targets on S3DIS: (metric key, least value).
S3DIS_TARGETS: tuple[tuple[str, float], ...] = (
    ("f1_wall", 0.85),
    ("f1_floor", 0.95),
    ("f1_ceiling", 0.80),
    ("f1_structure", 0.88),
)

#: The S3DIS classes scored as objects (the furniture pieces and the board).
S3DIS_OBJECT_CLASSES: tuple[str, ...] = ("table", "chair", "sofa", "bookcase", "board")
#: Object targets on S3DIS (class-agnostic F1 at IoU 0.25 and 0.5).
S3DIS_OBJECT_TARGETS: tuple[tuple[str, float], ...] = (("f1_25", 0.6), ("f1_50", 0.4))

# --------------------------------------------------------------------------- checks

#: MANIFEST.md: the PCL robot scan's floor and ceiling, input z, m, and tolerances.
PCL_FLOOR_Z_M, PCL_FLOOR_TOL_M = -1.27, 0.03
PCL_CEILING_Z_M, PCL_CEILING_TOL_M = 1.66, 0.04
#: ... its input z is up, within this angle, degrees.
PCL_UP_DEG = 2.0
#: MANIFEST.md: the SUN corridor is about 1.35 m wide; the intrinsics are +-10 %.
SUN_WIDTH_M, SUN_WIDTH_REL_TOL = 1.35, 0.10
#: MANIFEST.md: Redwood's world +y is up, its floor at world y = 0.13 m.
REDWOOD_FLOOR_Y_M = 0.13
REDWOOD_UP_DEG = 1.5
REDWOOD_FLOOR_TOL_M = 0.03
#: A depth camera is held this far above the floor, m.
CAMERA_HEIGHT_RANGE_M = (0.4, 1.6)
#: Up vectors of frames of one sequence agree within this angle (else an "up outlier"), degrees.
UP_OUTLIER_DEG = 5.0
#: A frame's floor this far from the sequence's median is listed, cm.
FLOOR_OUTLIER_CM = 5.0
#: The up of a cloud made from a depth frame agrees with the frame's within this angle, degrees.
ORGANISED_AGREE_DEG = 3.0
#: The camera frame's prior direction for up (y points down).
CAMERA_UP_PRIOR = np.array([0.0, -1.0, 0.0])


# --------------------------------------------------------------------------- scoring helpers


def s3dis_to_contract(s3dis_labels: NDArray[np.integer]) -> NDArray[np.uint8]:
    """Map S3DIS class indices to the truth's contract labels.

    Parameters
    ----------
    s3dis_labels : (N,) int, S3DIS class index 0-12

    Returns
    -------
    (N,) uint8
        1 floor, 2 ceiling, 3 wall, 4 furniture and board, 5 clutter, and
        ``TRUTH_IGNORED`` (0) for beam, column, window and door.
    """
    labels = np.asarray(s3dis_labels)
    if labels.size and (labels.min() < 0 or labels.max() >= len(S3DIS_CLASSES)):
        raise ValueError(f"S3DIS classes are 0-{len(S3DIS_CLASSES) - 1}, "
                         f"got {labels.min()}..{labels.max()}")
    out: NDArray[np.uint8] = S3DIS_TO_CONTRACT[labels.astype(np.intp)]
    return out


def precision_recall(predicted: NDArray[np.bool_], true: NDArray[np.bool_]) -> tuple[float, float]:
    """Precision and recall of a binary prediction; NaN where the denominator is 0."""
    tp = np.count_nonzero(predicted & true)
    n_pred, n_true = np.count_nonzero(predicted), np.count_nonzero(true)
    nan = float("nan")
    return (tp / n_pred if n_pred else nan), (tp / n_true if n_true else nan)


def label_report(predicted: NDArray[np.integer], truth: NDArray[np.integer]) -> dict[str, float]:
    """F1, precision and recall of every scored class, over the samples not ignored.

    Parameters
    ----------
    predicted : (N,) int, contract labels 0-6 of the method (0, unused,
        counts as non-structure)
    truth : (N,) int, contract labels of the truth; ``TRUTH_IGNORED`` (0) samples
        are left out of every score

    Returns
    -------
    dict
        ``f1_<class>``, ``precision_<class>``, ``recall_<class>`` for each of
        ``SCORED_CLASSES`` (structure is labels 1-3 against the rest), and
        ``n_scored`` / ``n_ignored`` sample counts.
    """
    scores: dict[str, float] = dict(label_scores(predicted, truth))  # F1s; leaves truth 0 out
    pred = np.asarray(predicted).ravel()
    ref = np.asarray(truth).ravel()
    keep = ref != TRUTH_IGNORED
    pred, ref = pred[keep], ref[keep]
    for name, codes in SCORED_CLASSES.items():
        p, r = precision_recall(np.isin(pred, codes), np.isin(ref, codes))
        scores[f"precision_{name}"] = p
        scores[f"recall_{name}"] = r
    scores["n_scored"] = int(np.count_nonzero(keep))
    scores["n_ignored"] = int(keep.size - np.count_nonzero(keep))
    return scores


def failed_label_report() -> dict[str, float]:
    """The scores of a method that raised: 0 for every F1, precision and recall."""
    return {f"{m}_{c}": 0.0 for c in SCORED_CLASSES for m in ("f1", "precision", "recall")}


def confusion_counts(true_class: NDArray[np.integer], predicted: NDArray[np.integer],
                     n_true: int = len(S3DIS_CLASSES), n_pred: int = N_LABELS) -> NDArray[np.int64]:
    """How many samples of each true class got each predicted label.

    Parameters
    ----------
    true_class : (N,) int in [0, n_true), e.g. the S3DIS class
    predicted : (N,) int in [0, n_pred), the method's contract labels

    Returns
    -------
    (n_true, n_pred) int64
        ``counts[c, k]``: samples of class ``c`` labelled ``k``.
    """
    t = np.asarray(true_class, dtype=np.int64).ravel()
    p = np.asarray(predicted, dtype=np.int64).ravel()
    if t.shape != p.shape:
        raise ValueError(f"shapes differ: {np.shape(true_class)} vs {np.shape(predicted)}")
    counts = np.bincount(t * n_pred + p, minlength=n_true * n_pred)
    return counts[: n_true * n_pred].reshape(n_true, n_pred).astype(np.int64)


def angles_deg(u: FloatArray, v: FloatArray) -> FloatArray:
    """Angles between the rows of ``u`` (N, 3) and ``v`` (3,) or (N, 3), degrees.

    Any lengths (the angle does not depend on them); ``atan2`` keeps small
    angles accurate.
    """
    u = np.asarray(u, dtype=np.float64)
    v = np.asarray(v, dtype=np.float64)
    cross = np.linalg.norm(np.cross(u, v), axis=-1)
    return np.asarray(np.degrees(np.arctan2(cross, np.sum(u * v, axis=-1))), dtype=np.float64)


def angle_deg(u: Iterable[float], v: Iterable[float]) -> float:
    """Angle between two 3-vectors (any length, one frame), degrees."""
    return float(angles_deg(np.asarray(list(u), dtype=np.float64)[None],
                            np.asarray(list(v), dtype=np.float64))[0])


def up_error_deg(aligned_from_input: FloatArray, up_true_input: FloatArray) -> float:
    """Angle between an estimate's up (row 2 of ``aligned_from_input``, (3, 3)) and the true up.

    ``up_true_input`` (3,) is in the same input frame; degrees.
    """
    return angle_deg(np.asarray(aligned_from_input, dtype=np.float64)[2], up_true_input)


def aligned_height(points_input: FloatArray, aligned_from_input: FloatArray) -> float:
    """Median aligned z of some samples, m: where an estimate's frame puts their plane.

    Parameters
    ----------
    points_input : (N, 3) float, input frame, m (e.g. the truth's floor samples)
    aligned_from_input : (3, 3) the estimate's ``frame.matrix``

    Returns
    -------
    float
        ``median(points_input @ R[2])``, comparable with ``floor.height``;
        NaN for no samples.
    """
    pts = np.asarray(points_input, dtype=np.float64).reshape(-1, 3)
    if not len(pts):
        return float("nan")
    return float(np.median(pts @ np.asarray(aligned_from_input, dtype=np.float64)[2]))


def random_rotations(count: int, seed: int) -> FloatArray:
    """``count`` uniformly random rotations (count, 3, 3), seeded (scipy ``Rotation.random``)."""
    from scipy.spatial.transform import Rotation

    if count <= 0:
        return np.zeros((0, 3, 3))
    matrices = Rotation.random(count, rng=np.random.default_rng(seed)).as_matrix()
    return np.asarray(matrices, dtype=np.float64).reshape(count, 3, 3)


def _unit_rows(vectors: FloatArray) -> FloatArray:
    v = np.asarray(vectors, dtype=np.float64).reshape(-1, 3)
    norms = np.linalg.norm(v, axis=1)
    ok = np.isfinite(v).all(axis=1) & (norms > 0)
    return np.asarray(v[ok] / norms[ok, None], dtype=np.float64)


def robust_mean_direction(vectors: FloatArray, inlier_deg: float = UP_OUTLIER_DEG,
                          iterations: int = 20) -> FloatArray:
    """Mean direction of the largest group of agreeing unit vectors; the far ones are ignored.

    Starts at the vector with the most others within ``inlier_deg`` (a tie
    goes to the one nearest its neighbours on average, then to the first), then
    repeatedly takes the normalised mean of the vectors within ``inlier_deg``
    of the estimate. A consensus start, not a coordinate-wise median: frames
    whose up is a wall's normal fall in clusters of their own, far from any
    average.

    Parameters
    ----------
    vectors : (N, 3) float, one frame (e.g. each frame's up in world)
        Non-finite or zero rows are ignored; lengths do not matter.
    inlier_deg : float
        Vectors within this angle of the estimate make the next one, degrees.

    Returns
    -------
    (3,) float64, unit

    Raises
    ------
    ValueError
        When no row is usable.
    """
    v = _unit_rows(vectors)
    if not len(v):
        raise ValueError("no finite non-zero vector to average")
    cross = np.linalg.norm(np.cross(v[:, None, :], v[None, :, :]), axis=-1)
    pairwise = np.degrees(np.arctan2(cross, v @ v.T))
    near = pairwise < inlier_deg
    counts = near.sum(axis=1)
    spread = np.where(near, pairwise, 0.0).sum(axis=1) / counts
    candidates = np.flatnonzero(counts == counts.max())
    mean = v[candidates[int(np.argmin(spread[candidates]))]]
    for _ in range(iterations):
        total = v[angles_deg(v, mean) < inlier_deg].sum(axis=0)
        if np.linalg.norm(total) < 1e-12:
            break
        new = total / np.linalg.norm(total)
        if np.allclose(new, mean, atol=1e-12):
            break
        mean = new
    return np.asarray(mean, dtype=np.float64)


def direction_spread(vectors: FloatArray, reference: FloatArray,
                     outlier_deg: float = UP_OUTLIER_DEG) -> dict[str, Any]:
    """How far directions stray from a reference direction.

    Parameters
    ----------
    vectors : (N, 3) float, one frame; reference : (3,) float, the same frame

    Returns
    -------
    dict
        ``angles_deg`` (N,) list, ``median_deg``, ``max_deg``, and
        ``n_outliers`` (beyond ``outlier_deg``).
    """
    angles = angles_deg(np.asarray(vectors, dtype=np.float64).reshape(-1, 3), reference)
    nan = float("nan")
    return {
        "angles_deg": [float(a) for a in angles],
        "median_deg": float(np.median(angles)) if len(angles) else nan,
        "max_deg": float(angles.max()) if len(angles) else nan,
        "n_outliers": int(np.count_nonzero(angles > outlier_deg)),
    }


def floor_offsets_world(world_from_cam: FloatArray, camera_in_world: FloatArray,
                        aligned_from_cam: FloatArray, floor_heights: FloatArray,
                        up_world: FloatArray) -> FloatArray:
    """Each frame's floor plane as an offset along a common world up, m.

    The floor point under frame ``i``'s camera is
    ``camera_in_world[i] + world_from_cam[i] @ aligned_from_cam[i].T @ (0, 0, h_i)``
    (the aligned frame has the camera at its origin, and ``h_i`` is the
    floor's aligned z); its offset is that point projected on ``up_world``.

    Parameters
    ----------
    world_from_cam : (N, 3, 3) rotations of the camera-to-world poses
    camera_in_world : (N, 3) camera positions, world frame, m
    aligned_from_cam : (N, 3, 3) each frame's ``scene.frame.matrix`` (input = camera frame)
    floor_heights : (N,) each frame's ``floor.height``, m
    up_world : (3,) the common up, world frame (normalised here)

    Returns
    -------
    (N,) float64, m
    """
    w = np.asarray(world_from_cam, dtype=np.float64).reshape(-1, 3, 3)
    c = np.asarray(camera_in_world, dtype=np.float64).reshape(-1, 3)
    r = np.asarray(aligned_from_cam, dtype=np.float64).reshape(-1, 3, 3)
    h = np.asarray(floor_heights, dtype=np.float64).reshape(-1)
    up = np.asarray(up_world, dtype=np.float64) / np.linalg.norm(up_world)
    floor_aligned = np.zeros((len(h), 3))
    floor_aligned[:, 2] = h
    floor_cam = np.einsum("nji,nj->ni", r, floor_aligned)  # R.T @ (0, 0, h)
    floor_world = c + np.einsum("nij,nj->ni", w, floor_cam)
    return np.asarray(floor_world @ up, dtype=np.float64)


def offset_spread(offsets_m: FloatArray) -> dict[str, float]:
    """Spread of plane offsets (m): median (m), median absolute deviation and max deviation (cm)."""
    x = np.asarray(offsets_m, dtype=np.float64).ravel()
    x = x[np.isfinite(x)]
    if not len(x):
        nan = float("nan")
        return {"median_m": nan, "mad_cm": nan, "max_dev_cm": nan}
    median = float(np.median(x))
    dev = np.abs(x - median)
    return {"median_m": median, "mad_cm": 100 * float(np.median(dev)),
            "max_dev_cm": 100 * float(dev.max())}


def read_pose(path: Path) -> FloatArray:
    """A 7-Scenes ``.pose.txt``: the 4x4 camera-to-world matrix (camera position in column 3, m)."""
    pose = np.loadtxt(path, dtype=np.float64)
    if pose.shape != (4, 4):
        raise ValueError(f"{path}: expected a 4x4 pose, got shape {pose.shape}")
    return np.asarray(pose, dtype=np.float64)


def read_trajectory_log(path: Path) -> list[FloatArray]:
    """Camera-to-world 4x4 poses of a Redwood ``.log``: per frame an "i j k" line, then 4 rows."""
    lines = [line.split() for line in path.read_text().splitlines() if line.strip()]
    if len(lines) % 5:
        raise ValueError(f"{path}: expected blocks of 5 lines, got {len(lines)} lines")
    poses = []
    for k in range(0, len(lines), 5):
        pose = np.array([[float(v) for v in row] for row in lines[k + 1: k + 5]])
        if pose.shape != (4, 4):
            raise ValueError(f"{path}: pose {k // 5} is not 4x4")
        poses.append(pose)
    return poses


# --------------------------------------------------------------------------- running methods


@dataclass(frozen=True, slots=True)
class Outcome:
    """One method on one input: the reconstruction, or why it failed; seconds."""

    rec: Any | None
    error: str | None
    time_s: float


def run_timed(method: Method, data: Any) -> Outcome:
    """Run a method; a raised error is a result here, not a crash of the benchmark."""
    start = time.perf_counter()
    try:
        rec = method(data)
    except Exception as exc:
        return Outcome(None, f"{type(exc).__name__}: {exc}", time.perf_counter() - start)
    return Outcome(rec, None, time.perf_counter() - start)


def _scene_summary(scene: Any) -> dict[str, Any]:
    """What every section reports of a scene: heights (aligned z, m), walls, up, warnings."""
    ceiling = scene.ceiling
    return {
        "up_input": [float(v) for v in np.asarray(scene.frame.matrix)[2]],
        "up_confidence": getattr(scene.frame, "up_confidence", None),
        "floor_m": float(scene.floor.height),
        "floor_observed": bool(getattr(scene.floor, "observed", True)),
        "ceiling_m": None if ceiling is None else float(ceiling.height),
        "walls": len(scene.walls),
        "walls_observed": sum(1 for w in scene.walls if w.observed_fraction > 0),
        "rooms": len(getattr(scene, "rooms", ())),
        "warnings": list(scene.warnings),
    }


@dataclass(frozen=True, slots=True)
class SceneOnly:
    """What the cache keeps of a reconstruction: its scene (the per-sample arrays are large)."""

    scene: Any


class Runner:
    """The methods, plus a cache of their outcomes by input key (so sections share runs).

    The first run of ``(method, key)`` returns the whole reconstruction; a
    repeated one returns the cached outcome, whose ``rec`` is a ``SceneOnly``.
    """

    def __init__(self, methods: dict[str, Method]) -> None:
        self.methods = methods
        self._cache: dict[tuple[str, str], Outcome] = {}

    def run(self, label: str, key: str, data: Any) -> Outcome:
        cached = self._cache.get((label, key))
        if cached is not None:
            return cached
        outcome = run_timed(self.methods[label], data)
        scene = None if outcome.rec is None else SceneOnly(outcome.rec.scene)
        self._cache[(label, key)] = Outcome(scene, outcome.error, outcome.time_s)
        return outcome


def _read(path: Path, options: dict[str, Any]) -> tuple[Any | None, str | None]:
    try:
        from manhattan_mesh.core.readers import read_input

        return read_input(path, **options), None
    except Exception as exc:
        return None, f"{type(exc).__name__}: {exc}"


def _skip(title: str, reason: str) -> tuple[str, dict[str, Any]]:
    return f"{title}\n  skipped: {reason}", {"skipped": reason}


# --------------------------------------------------------------------------- formatting


@dataclass(frozen=True, slots=True)
class Column:
    """A table column: header, unit line, row key, format spec ("s" text, "b" yes/no), width."""

    header: str
    unit: str
    key: str
    spec: str
    width: int


def _cell(value: Any, spec: str, width: int) -> str:
    if spec == "s":
        return f" {'-' if value is None else str(value)}"[:width].ljust(width)
    if spec == "b":
        return ("-" if value is None else ("yes" if value else "no")).rjust(width)
    if isinstance(value, bool):
        value = int(value)
    return _fmt(value, spec, width)


def table(title: str, columns: Sequence[Column], rows: Sequence[dict[str, Any]],
          note_key: str = "error") -> str:
    """A fixed-width table: one line per row; a row's ``note_key`` text follows its line."""
    head1 = "".join(c.header.rjust(c.width) if c.spec != "s" else f" {c.header}".ljust(c.width)
                    for c in columns)
    head2 = "".join(c.unit.rjust(c.width) if c.spec != "s" else f" {c.unit}".ljust(c.width)
                    for c in columns)
    lines = [title, head1.rstrip(), head2.rstrip(), "-" * len(head1)]
    for row in rows:
        line = "".join(_cell(row.get(c.key), c.spec, c.width) for c in columns)
        if row.get(note_key):
            line += f"  !! {str(row[note_key])[:90]}"
        lines.append(line.rstrip())
    return "\n".join(lines)


# --------------------------------------------------------------------------- 1. S3DIS

_S3DIS_RUN_COLUMNS = (
    Column("method", "", "method", "s", 7),
    Column("run", "", "run", "s", 7),
    Column("upOK", "", "up_correct", "b", 5),
    Column("up", "deg", "up_deg", ".2f", 7),
    Column("upconf", "", "up_confidence", ".2f", 7),
    Column("floor", "cm", "floor_cm", ".2f", 7),
    Column("ceil", "found", "ceiling_found", "b", 6),
    Column("ceil", "cm", "ceiling_cm", ".2f", 7),
    Column("walls", "", "walls", "d", 6),
    Column("seen", "", "walls_observed", "d", 5),
    Column("rooms", "", "rooms", "d", 6),
    Column("warn", "", "n_warnings", "d", 5),
    Column("F1", "struct", "f1_structure", ".3f", 7),
    Column("F1", "floor", "f1_floor", ".3f", 7),
    Column("F1", "ceil", "f1_ceiling", ".3f", 7),
    Column("F1", "wall", "f1_wall", ".3f", 7),
    Column("time", "s", "time_s", ".2f", 7),
)
_S3DIS_PR_COLUMNS = (
    Column("method", "", "method", "s", 7),
    Column("run", "", "run", "s", 7),
    *(Column(h, c[:6], f"{k}_{c}", ".3f", 8)
      for c in SCORED_CLASSES for h, k in (("P", "precision"), ("R", "recall"))),
)


def score_s3dis_objects(scene: Any, points_input: FloatArray, s3dis_labels: NDArray[np.integer],
                        instances: NDArray[np.integer]) -> dict[str, Any]:
    """The scene's cuboids against the S3DIS furniture instances (``S3DIS_OBJECT_CLASSES``).

    Both are compared in the scene's aligned frame: a true box is the
    axis-aligned bounds of its instance's samples there
    (``bench.metrics.detection_scores``, with its failure modes).

    Parameters
    ----------
    points_input : (N, 3) float, input frame, m
    s3dis_labels, instances : (N,) int, S3DIS class and instance of each sample
    """
    matrix = np.asarray(scene.frame.matrix, dtype=np.float64)
    aligned = np.asarray(points_input, dtype=np.float64) @ matrix.T
    codes = [S3DIS_CLASSES.index(c) for c in S3DIS_OBJECT_CLASSES]
    is_object = np.isin(s3dis_labels, codes)
    # Each instance's samples, grouped in one sort.
    _, inverse = np.unique(np.asarray(instances)[is_object], return_inverse=True)
    order = np.argsort(inverse, kind="stable")
    true_points = np.split(aligned[is_object][order], np.cumsum(np.bincount(inverse))[:-1])
    cuboids = tuple(scene.objects)
    lo = np.array([c.lo for c in cuboids], dtype=np.float64).reshape(-1, 3)
    hi = np.array([c.hi for c in cuboids], dtype=np.float64).reshape(-1, 3)
    scores = detection_scores(lo, hi, [q.min(axis=0) for q in true_points],
                              [q.max(axis=0) for q in true_points],
                              held_by_samples(lo, hi, true_points))
    scores["pred_confidence"] = [float(c.confidence) for c in cuboids]
    return scores


def score_s3dis_run(outcome: Outcome, points_input: FloatArray, s3dis_labels: NDArray[np.integer],
                    rotation: FloatArray,
                    instances: NDArray[np.integer] | None = None) -> dict[str, Any]:
    """Every number of one S3DIS run.

    Parameters
    ----------
    outcome : the method's run on ``points_input``
    points_input : (N, 3) float, input frame (``rotation @`` the file's points), m
    s3dis_labels : (N,) int, S3DIS classes
    rotation : (3, 3) the rotation applied to the file's (z up) points

    Returns
    -------
    dict
        ``label_report`` keys; ``up_correct`` / ``up_deg`` (row 2 of the frame
        against ``rotation @ (0, 0, 1)``); ``floor_cm`` and ``ceiling_cm``,
        ``floor.height`` / ``ceiling.height`` minus the median aligned z of the
        floor / ceiling class samples in the estimate's frame; ``confusion``
        (S3DIS class name -> counts of predicted labels 0-6); the scene summary.
    """
    truth = s3dis_to_contract(s3dis_labels)
    row: dict[str, Any] = {"rotation": np.asarray(rotation).tolist(), "time_s": outcome.time_s}
    rec = outcome.rec
    if rec is None:
        row.update(failed_label_report())
        row.update(error=outcome.error, up_correct=False, ceiling_found=False)
        return row
    scene = rec.scene
    labels = np.asarray(rec.labels).ravel()
    matrix = np.asarray(scene.frame.matrix, dtype=np.float64)
    up_true = np.asarray(rotation, dtype=np.float64) @ np.array([0.0, 0.0, 1.0])
    row.update(label_report(labels, truth))
    row.update(_scene_summary(scene))
    row["n_warnings"] = len(row["warnings"])
    row["up_deg"] = up_error_deg(matrix, up_true)
    row["up_correct"] = row["up_deg"] < UP_CORRECT_DEG
    floor_true = aligned_height(points_input[truth == LABEL_FLOOR], matrix)
    ceiling_true = aligned_height(points_input[truth == LABEL_CEILING], matrix)
    row["floor_true_m"], row["ceiling_true_m"] = floor_true, ceiling_true
    row["floor_cm"] = 100 * (row["floor_m"] - floor_true)
    row["ceiling_found"] = scene.ceiling is not None
    row["ceiling_cm"] = None if scene.ceiling is None else 100 * (row["ceiling_m"] - ceiling_true)
    counts = confusion_counts(s3dis_labels, labels)
    row["confusion"] = {name: counts[c].tolist() for c, name in enumerate(S3DIS_CLASSES)}
    if instances is not None:
        row["objects"] = score_s3dis_objects(scene, points_input, s3dis_labels, instances)
        offsets = face_offsets(rec)
        row["objects"]["faces_observed"] = len(offsets)
        row["objects"]["face_median_cm"] = (100 * float(np.median(offsets)) if len(offsets)
                                            else float("nan"))
        row["objects"]["faces_within"] = (float(np.mean(offsets <= FACE_ON_SAMPLES_M))
                                          if len(offsets) else float("nan"))
    return row


def summarise_s3dis(rows: Sequence[dict[str, Any]]) -> dict[str, Any]:
    """Mean and min over runs of each F1, pass (the min reaches the target), up-correct count."""
    out: dict[str, Any] = {"runs": len(rows),
                           "up_correct": sum(1 for r in rows if r.get("up_correct"))}
    for key, target in S3DIS_TARGETS:
        values = np.array([r.get(key, 0.0) for r in rows], dtype=np.float64)
        values = np.nan_to_num(values, nan=0.0)
        mean, low = float(values.mean()), float(values.min())
        out[key] = {"mean": mean, "min": low, "target": target, "pass": low >= target}
    return out


def confusion_table(title: str, confusion: dict[str, list[int]]) -> str:
    """True S3DIS class (rows, with the label it is scored as) -> predicted label counts."""
    names = [LABEL_NAMES[k] for k in range(N_LABELS)]
    head = f"{'true class':<12}{'as':<9}{'samples':>8}" + "".join(f"{n:>9}" for n in names)
    lines = [title, head, "-" * len(head)]
    for c, name in enumerate(S3DIS_CLASSES):
        counts = confusion.get(name, [0] * N_LABELS)
        total = sum(counts)
        if not total:
            continue
        code = int(S3DIS_TO_CONTRACT[c])
        scored = "ignored" if code == TRUTH_IGNORED else (
            LABEL_NAMES[code] if code in (LABEL_FLOOR, LABEL_CEILING, LABEL_WALL) else "other")
        lines.append(f"{name:<12}{scored:<9}{total:>8d}" + "".join(f"{n:>9d}" for n in counts))
    return "\n".join(lines)


def s3dis_summary_table(summaries: dict[str, dict[str, Any]]) -> str:
    """Mean and min over runs of each F1 per method, against the targets."""
    methods = list(summaries)
    head0 = f"{'':<22}" + "".join(f"{m:>8}{'':>16}" for m in methods)
    head = f"{'target':<22}" + "".join(f"{'mean':>8}{'min':>8}{'':>8}" for _ in methods)
    lines = ["S3DIS: targets (PASS when every run, the min, reaches the target)",
             head0.rstrip(), head.rstrip(), "-" * len(head)]
    for key, target in S3DIS_TARGETS:
        line = f"{key.replace('f1_', 'F1 ') + f' >= {target:.2f}':<22}"
        for m in methods:
            s = summaries[m][key]
            line += f"{s['mean']:>8.3f}{s['min']:>8.3f}{'PASS' if s['pass'] else 'MISS':>8}"
        lines.append(line)
    line = f"{'up correct (runs)':<22}"
    for m in methods:
        line += f"{summaries[m]['up_correct']:>8d}/{summaries[m]['runs']:<7d}{'':>8}"
    lines.append(line.rstrip())
    return "\n".join(lines)


_S3DIS_OBJECT_COLUMNS = (
    Column("method", "", "method", "s", 7),
    Column("run", "", "run", "s", 7),
    Column("true", "", "n_true", "d", 5),
    Column("boxes", "", "n_pred", "d", 6),
    Column("R", "@.25", "recall25", ".3f", 7),
    Column("P", "@.25", "precision25", ".3f", 7),
    Column("F1", "@.25", "f1_25", ".3f", 7),
    Column("R", "@.5", "recall50", ".3f", 7),
    Column("P", "@.5", "precision50", ".3f", 7),
    Column("F1", "@.5", "f1_50", ".3f", 7),
    Column("best", "IoU", "mean_best_iou", ".3f", 7),
    Column("faces", "seen", "faces_observed", "d", 6),
    Column("face", "cm", "face_median_cm", ".1f", 6),
    Column("<=3cm", "", "faces_within", ".2f", 6),
    *(Column(m[:6], "true", f"t_{m}", "d", 7) for m in TRUE_MODES[1:]),
    *(Column(m[:6], "boxes", f"p_{m}", "d", 7) for m in PRED_MODES[1:]),
)


def s3dis_objects_table(rows: Sequence[dict[str, Any]]) -> str:
    """Per run: detection of the furniture instances and its failure modes; the targets."""
    flat = []
    for r in rows:
        o = r.get("objects")
        if o is None:
            continue
        flat.append({"method": r["method"], "run": r["run"], **o,
                     **{f"t_{m}": n for m, n in o["true_modes"].items()},
                     **{f"p_{m}": n for m, n in o["pred_modes"].items()}})
    title = ("S3DIS objects: cuboids against the " + ", ".join(S3DIS_OBJECT_CLASSES)
             + " instances (class-agnostic, aligned frame); failure modes: true objects "
             "merged / split / poor fit / missed, boxes merged / fragment / false")
    lines = [table(title, _S3DIS_OBJECT_COLUMNS, flat)]
    for method in dict.fromkeys(r["method"] for r in flat):
        mine = [r for r in flat if r["method"] == method]
        for key, target in S3DIS_OBJECT_TARGETS:
            values = np.array([r[key] for r in mine], dtype=np.float64)
            lines.append(f"  {method:<8} {key.replace('f1_', 'F1 @.'):<8} >= {target:.2f}: "
                         f"mean {values.mean():.3f}, min {values.min():.3f}  "
                         f"{'PASS' if values.min() >= target else 'MISS'}")
        confidence = [c for r in mine for c in r.get("pred_confidence", [])]
        if confidence:
            lines.append("\n" + reliability_table(
                f"S3DIS objects, {method}: cuboid confidence against how often such a cuboid "
                "is a furniture instance (IoU >= 0.25), all runs pooled",
                reliability(confidence, [v for r in mine for v in r.get("pred_iou", [])])))
    return "\n".join(lines)


def plane_oracle(points_up: FloatArray, s3dis_labels: NDArray[np.integer],
                 band_m: float = PLANE_BAND_M) -> dict[str, Any]:
    """What labelling by height alone can reach: every sample near the floor's / ceiling's plane.

    Parameters
    ----------
    points_up : (N, 3) float, z up (the file's frame), m
    s3dis_labels : (N,) int, S3DIS classes
    band_m : float
        A sample within this height of the class's median z is labelled as it, m.

    Returns
    -------
    dict
        ``f1_floor`` / ``f1_ceiling`` of that labelling (scored as ``label_report``),
        and ``near_floor`` / ``near_ceiling``: samples of other, scored classes
        in the band, by S3DIS class name.
    """
    truth = s3dis_to_contract(s3dis_labels)
    z = np.asarray(points_up, dtype=np.float64)[:, 2]
    out: dict[str, Any] = {"band_m": band_m}
    for name, code in (("floor", LABEL_FLOOR), ("ceiling", LABEL_CEILING)):
        height = float(np.median(z[truth == code]))
        near = np.abs(z - height) <= band_m
        predicted = np.where(near, code, LABEL_CLUTTER).astype(np.uint8)
        out[f"f1_{name}"] = label_report(predicted, truth)[f"f1_{name}"]
        others = near & (truth != code) & (truth != TRUTH_IGNORED)
        counts = np.bincount(np.asarray(s3dis_labels)[others], minlength=len(S3DIS_CLASSES))
        out[f"near_{name}"] = {S3DIS_CLASSES[c]: int(n) for c, n in enumerate(counts) if n}
    return out


def run_s3dis(runner: Runner, rotations: int, seed: int) -> tuple[str, dict[str, Any]]:
    """Section 1: the labelled S3DIS room as given and under ``rotations`` random rotations."""
    title = f"S3DIS office room ({S3DIS_FILE}), as given and under {rotations} random rotations"
    path = REAL_DIR / S3DIS_FILE
    if not path.is_file():
        return _skip(title, f"{path} does not exist")
    if not runner.methods:
        return _skip(title, "no method to run")
    from manhattan_mesh.core.inputs import PointCloud

    with np.load(path) as npz:
        xyz = np.asarray(npz["xyz"], dtype=np.float64)
        s3dis = np.asarray(npz["label"], dtype=np.int64)
        instances = np.asarray(npz["instance"], dtype=np.int64)
    runs = [("given", np.eye(3))] + [
        (f"rot{k + 1}", r) for k, r in enumerate(random_rotations(rotations, seed))]
    results: dict[str, list[dict[str, Any]]] = {}
    for label in runner.methods:
        for name, rotation in runs:
            points = xyz @ rotation.T
            outcome = runner.run(label, f"s3dis/{name}", PointCloud(points, source=S3DIS_FILE))
            row = score_s3dis_run(outcome, points, s3dis, rotation, instances)
            row.update(method=label, run=name)
            results.setdefault(label, []).append(row)
    rows = [r for label in results for r in results[label]]
    summaries = {label: summarise_s3dis(results[label]) for label in results}
    n_ignored = int(np.count_nonzero(s3dis_to_contract(s3dis) == TRUTH_IGNORED))
    parts = [
        table(f"{title}\n  {len(xyz)} samples, {n_ignored} ignored (beam, column, window, door); "
              "floor/ceil cm: estimate minus the median aligned z of the class's samples",
              _S3DIS_RUN_COLUMNS, rows),
        table("S3DIS: precision (P) and recall (R) of each class", _S3DIS_PR_COLUMNS, rows),
    ]
    for label in results:
        given = results[label][0]
        if "confusion" in given:
            parts.append(confusion_table(
                f"S3DIS: where each class's samples went, {label}, as given", given["confusion"]))
    parts.append(s3dis_summary_table(summaries))
    parts.append(s3dis_objects_table(rows))
    oracle = plane_oracle(xyz, s3dis)
    parts.append("\n".join(
        f"data: labelling every sample within {100 * PLANE_BAND_M:g} cm of the {name}'s median "
        f"height as {name} gives F1 {name} {oracle[f'f1_{name}']:.3f}; other classes in that "
        "band: " + (", ".join(f"{c} {n}" for c, n in oracle[f"near_{name}"].items()) or "none")
        for name in ("floor", "ceiling")))
    warned = {w for r in rows for w in r.get("warnings", ())}
    if warned:
        parts.append("warnings: " + "; ".join(sorted(warned)))
    report = {"file": S3DIS_FILE, "n_samples": len(xyz), "n_ignored": n_ignored,
              "targets": dict(S3DIS_TARGETS), "runs": results, "summary": summaries,
              "plane_oracle": oracle}
    return "\n\n".join(parts), report


# --------------------------------------------------------------------------- 2. the real files


@dataclass(frozen=True, slots=True)
class Check:
    """One check the manifest supports: what, the measured value as text, PASS/MISS (None: n/a)."""

    file: str
    method: str
    name: str
    measured: str
    passed: bool | None

    def line(self) -> str:
        verdict = {True: "PASS", False: "MISS", None: "n/a"}[self.passed]
        return f"{verdict:<5}{self.method:<6}{self.file[:44]:<45}{self.name:<50}{self.measured}"


def check_pcl_scan(scene: Any) -> list[tuple[str, str, bool | None]]:
    """The robot scan: input z up (2 deg), floor z = -1.27 +- 3 cm, ceiling z = +1.66 +- 4 cm."""
    up = up_error_deg(np.asarray(scene.frame.matrix), np.array([0.0, 0.0, 1.0]))
    floor = float(scene.floor.height)
    out: list[tuple[str, str, bool | None]] = [
        (f"up = input z (< {PCL_UP_DEG:g} deg)", f"{up:.2f} deg", up < PCL_UP_DEG),
        (f"floor z = {PCL_FLOOR_Z_M} +- {100 * PCL_FLOOR_TOL_M:g} cm", f"{floor:+.3f} m",
         abs(floor - PCL_FLOOR_Z_M) <= PCL_FLOOR_TOL_M),
    ]
    name = f"ceiling z = {PCL_CEILING_Z_M:+} +- {100 * PCL_CEILING_TOL_M:g} cm"
    if scene.ceiling is None:
        out.append((name, "no ceiling", False))
    else:
        ceiling = float(scene.ceiling.height)
        out.append((name, f"{ceiling:+.3f} m", abs(ceiling - PCL_CEILING_Z_M) <= PCL_CEILING_TOL_M))
    return out


def corridor_side_walls(walls: Sequence[Any]) -> tuple[Any, Any] | None:
    """The two facing observed walls of a corridor: (low side, inward +1; high side, inward -1).

    Among observed walls (``observed_fraction > 0``), on each axis with both
    sides, the best-observed wall of each side; of two such axes, the one
    whose pair is better observed (its lesser observed fraction). None when
    no axis has both sides.
    """
    best: tuple[float, Any, Any] | None = None
    for axis in ("x", "y"):
        seen = [w for w in walls if w.axis == axis and w.observed_fraction > 0]
        low = [w for w in seen if w.inward == 1]
        high = [w for w in seen if w.inward == -1]
        if not low or not high:
            continue
        left = max(low, key=lambda w: w.observed_fraction)
        right = max(high, key=lambda w: w.observed_fraction)
        score = min(left.observed_fraction, right.observed_fraction)
        if best is None or score > best[0]:
            best = (score, left, right)
    return None if best is None else (best[1], best[2])


def check_sun_corridor(scene: Any) -> list[tuple[str, str, bool | None]]:
    """The SUN corridor: two side walls 1.35 m apart +-10 %, the camera (aligned origin) between."""
    name = f"side walls {SUN_WIDTH_M} m apart +-{100 * SUN_WIDTH_REL_TOL:g} %, camera between"
    pair = corridor_side_walls(scene.walls)
    if pair is None:
        return [(name, "no two facing observed walls", False)]
    left, right = pair
    width = right.offset - left.offset
    ok = abs(width - SUN_WIDTH_M) <= SUN_WIDTH_REL_TOL * SUN_WIDTH_M and \
        left.offset < 0.0 < right.offset
    return [(name, f"{width:.3f} m ({left.axis}: {left.offset:+.3f} .. {right.offset:+.3f})", ok)]


def check_redwood(scene: Any,
                  world_from_cam_pose: FloatArray) -> list[tuple[str, str, bool | None]]:
    """Redwood: up within 1.5 deg of the pose's world +y, the floor where the pose puts it (+-3 cm).

    ``world_from_cam_pose`` (4, 4) is the frame's camera-to-world pose; the
    world floor is at y = 0.13 m, so the floor lies ``camera_y - 0.13`` below
    the camera (the aligned origin).
    """
    pose = np.asarray(world_from_cam_pose, dtype=np.float64)
    up_cam = pose[:3, :3].T @ np.array([0.0, 1.0, 0.0])
    camera_height = float(pose[1, 3]) - REDWOOD_FLOOR_Y_M
    up = up_error_deg(np.asarray(scene.frame.matrix), up_cam)
    floor = float(scene.floor.height)
    return [
        (f"up = the pose's world +y (< {REDWOOD_UP_DEG:g} deg)", f"{up:.2f} deg",
         up < REDWOOD_UP_DEG),
        (f"floor {camera_height:.3f} m below camera +- {100 * REDWOOD_FLOOR_TOL_M:g} cm",
         f"{-floor:.3f} m below", abs(floor + camera_height) <= REDWOOD_FLOOR_TOL_M),
    ]


def check_floor_below_camera(scene: Any) -> list[tuple[str, str, bool | None]]:
    """A depth frame: an observed floor 0.4-1.6 m below the camera (n/a when not observed)."""
    lo, hi = CAMERA_HEIGHT_RANGE_M
    name = f"floor {lo:g}-{hi:g} m below the camera"
    below = -float(scene.floor.height)
    if not getattr(scene.floor, "observed", True):
        return [(name, f"{below:.3f} m, floor not observed", None)]
    return [(name, f"{below:.3f} m below", lo < below < hi)]


_FILE_COLUMNS = (
    Column("file", "", "file", "s", 44),
    Column("method", "", "method", "s", 7),
    Column("floor", "m", "floor_m", ".3f", 8),
    Column("seen", "", "floor_observed", "b", 5),
    Column("ceil", "m", "ceiling_m", ".3f", 7),
    Column("walls", "", "walls", "d", 6),
    Column("seen", "", "walls_observed", "d", 5),
    Column("upconf", "", "up_confidence", ".2f", 7),
    Column("warn", "", "n_warnings", "d", 5),
    Column("time", "s", "time_s", ".2f", 7),
)


def run_files(runner: Runner) -> tuple[str, dict[str, Any]]:
    """Section 2: every file of ``REAL_FILES`` and the checks MANIFEST.md supports."""
    title = f"Real files ({REAL_DIR}); floor/ceiling: aligned z (depth frames: the camera is at 0)"
    if not REAL_DIR.is_dir():
        return _skip(title, f"{REAL_DIR} does not exist")
    if not runner.methods:
        return _skip(title, "no method to run")
    rows: list[dict[str, Any]] = []
    checks: list[Check] = []
    redwood_pose: FloatArray | None = None
    if (REAL_DIR / REDWOOD_LOG).is_file():
        redwood_pose = read_trajectory_log(REAL_DIR / REDWOOD_LOG)[0]
    for name, options in REAL_FILES.items():
        path = REAL_DIR / name
        if not path.is_file():
            rows.append({"file": name, "method": "-", "error": "missing"})
            continue
        data, error = _read(path, options)
        if data is None:
            rows.append({"file": name, "method": "-", "error": f"read failed: {error}"})
            continue
        for label in runner.methods:
            outcome = runner.run(label, f"file/{name}", data)
            row: dict[str, Any] = {"file": name, "method": label, "time_s": outcome.time_s}
            if outcome.rec is None:
                row["error"] = outcome.error
                rows.append(row)
                checks.append(Check(name, label, "reconstructs", outcome.error or "", False))
                continue
            scene = outcome.rec.scene
            row.update(_scene_summary(scene))
            row["n_warnings"] = len(row["warnings"])
            rows.append(row)
            found: list[tuple[str, str, bool | None]] = []
            if data.kind == "depth":
                found += check_floor_below_camera(scene)
            if name == PCL_SCAN:
                found += check_pcl_scan(scene)
            elif name == SUN_FRAME:
                found += check_sun_corridor(scene)
            elif name == REDWOOD_FRAME and redwood_pose is not None:
                found += check_redwood(scene, redwood_pose)
            checks += [Check(name, label, n, m, p) for n, m, p in found]
    lines = [table(title, _FILE_COLUMNS, rows), "",
             "Real files: checks (MANIFEST.md)"]
    lines += [c.line() for c in checks]
    if KITCHEN_FRAME in REAL_FILES:
        lines.append(f"(the check of {KITCHEN_FRAME}'s up against the sequence's common up "
                     "is in the sequence section)")
    for r in rows:
        for w in r.get("warnings", ()):
            lines.append(f"warning: {r['method']} {r['file']}: {w}")
    passed = [c.passed for c in checks if c.passed is not None]
    lines.append(f"{sum(passed)}/{len(passed)} checks pass")
    report = {"rows": rows, "checks": [
        {"file": c.file, "method": c.method, "check": c.name, "measured": c.measured,
         "pass": c.passed} for c in checks]}
    return "\n".join(lines), report


# --------------------------------------------------------------------------- 3. the sequence


@dataclass(frozen=True, slots=True)
class PosedFrame:
    """A depth frame with its camera-to-world pose."""

    name: str
    path: Path
    pose: FloatArray  # (4, 4) camera-to-world


def sequence_frames(directory: Path) -> list[PosedFrame]:
    """A 7-Scenes sequence folder's frames (``frame-XXXXXX.depth.png``, ``.pose.txt``), in order."""
    frames = []
    for depth in sorted(directory.glob("frame-*.depth.png")):
        stem = depth.name.removesuffix(".depth.png")
        frames.append(PosedFrame(stem, depth, read_pose(directory / f"{stem}.pose.txt")))
    return frames


def world_up(scene: Any, pose: FloatArray) -> FloatArray:
    """A depth frame's up in the world frame: ``world_from_cam @ frame.matrix[2]``, (3,)."""
    return np.asarray(np.asarray(pose)[:3, :3] @ np.asarray(scene.frame.matrix)[2],
                      dtype=np.float64)


def summarise_sequence(frames: Sequence[PosedFrame], outcomes: Sequence[Outcome]) -> dict[str, Any]:
    """World-frame agreement of one method over a sequence.

    Returns
    -------
    dict
        ``ok`` / ``failed`` frame counts with the errors, ``floor_observed``;
        ``mean_up`` (world, the robust mean of each frame's world up) and
        ``up`` (``direction_spread`` from it, degrees); ``floor``
        (``offset_spread`` of the observed floors' offsets along the mean up)
        and ``per_frame`` rows.
    """
    per_frame: list[dict[str, Any]] = []
    ups, poses, matrices, heights, observed = [], [], [], [], []
    for frame, outcome in zip(frames, outcomes, strict=True):
        row: dict[str, Any] = {"frame": frame.name, "time_s": outcome.time_s}
        if outcome.rec is None:
            row["error"] = outcome.error
            per_frame.append(row)
            continue
        scene = outcome.rec.scene
        row.update(_scene_summary(scene))
        row["up_world"] = world_up(scene, frame.pose).tolist()
        per_frame.append(row)
        ups.append(row["up_world"])
        poses.append(frame.pose)
        matrices.append(np.asarray(scene.frame.matrix, dtype=np.float64))
        heights.append(float(scene.floor.height))
        observed.append(row["floor_observed"])
    out: dict[str, Any] = {
        "frames": len(frames), "ok": len(ups), "failed": len(frames) - len(ups),
        "errors": {r["frame"]: r["error"] for r in per_frame if "error" in r},
        "floor_observed": int(sum(observed)),
        "time_s": float(sum(o.time_s for o in outcomes)),
        "per_frame": per_frame,
    }
    if not ups:
        return out
    mean_up = robust_mean_direction(np.array(ups))
    out["mean_up"] = mean_up.tolist()
    out["up"] = direction_spread(np.array(ups), mean_up)
    ok_rows = [r for r in per_frame if "error" not in r]
    for r, angle in zip(ok_rows, out["up"]["angles_deg"], strict=True):
        r["up_dev_deg"] = angle
    pose_arr = np.array(poses)
    offsets = floor_offsets_world(pose_arr[:, :3, :3], pose_arr[:, :3, 3], np.array(matrices),
                                  np.array(heights), mean_up)
    # Every frame's floor, inferred ones included: what a user gets when the floor is not seen.
    out["floor_all"] = offset_spread(offsets)
    seen = np.array(observed, dtype=bool)
    if seen.any():
        out["floor"] = offset_spread(offsets[seen])
    reference = out.get("floor", out["floor_all"])["median_m"]
    for r, offset in zip(ok_rows, offsets, strict=True):
        r["floor_offset_m"] = float(offset)
        r["floor_dev_cm"] = 100 * (float(offset) - reference)
    return out


def compare_to_sequence(summary: dict[str, Any], outcome: Outcome,
                        pose: FloatArray) -> dict[str, Any]:
    """One more posed frame against a sequence's summary (``summarise_sequence``).

    Returns
    -------
    dict
        ``up_dev_deg``, its world up's angle from the sequence's mean up;
        ``pass`` when below ``UP_OUTLIER_DEG``; ``frames_agreeing``, how many
        sequence frames have their up within that angle of this frame's; and,
        with an observed floor, ``floor_dev_cm`` from the sequence's median
        floor offset along the mean up.
    """
    out: dict[str, Any] = {"time_s": outcome.time_s}
    if outcome.rec is None or "mean_up" not in summary:
        out["error"] = outcome.error or "the sequence has no up"
        out["pass"] = False
        return out
    scene = outcome.rec.scene
    mean_up = np.asarray(summary["mean_up"])
    out["up_world"] = world_up(scene, pose).tolist()
    out["up_dev_deg"] = angle_deg(out["up_world"], mean_up)
    out["pass"] = out["up_dev_deg"] < UP_OUTLIER_DEG
    ups = [r["up_world"] for r in summary["per_frame"] if "up_world" in r]
    out["frames_agreeing"] = int(np.count_nonzero(
        angles_deg(np.array(ups), np.asarray(out["up_world"])) < UP_OUTLIER_DEG))
    out["floor_observed"] = bool(getattr(scene.floor, "observed", True))
    offset = floor_offsets_world(pose[None, :3, :3], pose[None, :3, 3],
                                 np.asarray(scene.frame.matrix)[None],
                                 np.array([scene.floor.height]), mean_up)[0]
    out["floor_offset_m"] = float(offset)
    # Against the observed floors of the sequence, else (none seen) against all of them.
    out["floor_reference"] = "observed" if "floor" in summary else "all"
    reference = summary.get("floor", summary["floor_all"])["median_m"]
    out["floor_dev_cm"] = 100 * (float(offset) - reference)
    return out


def frame_ranges(names: Sequence[str]) -> str:
    """Frame names as compact ranges of their numbers: ``151, 163, 166-199``."""
    numbers = sorted({int(n.rsplit("-", 1)[-1]) for n in names})
    runs: list[list[int]] = []  # [first, last] of each run of consecutive numbers
    for n in numbers:
        if runs and runs[-1][1] == n - 1:
            runs[-1][1] = n
        else:
            runs.append([n, n])
    return ", ".join(str(a) if a == b else f"{a}-{b}" for a, b in runs)


def _wrapped(head: str, items: Sequence[str], width: int = 100) -> list[str]:
    lines = [head]
    for item in items:
        if len(lines[-1]) + len(item) + 2 > width:
            lines.append("   ")
        lines[-1] += f" {item},"
    lines[-1] = lines[-1].rstrip(",")
    return lines


def run_sequence(runner: Runner) -> tuple[str, dict[str, Any]]:
    """Section 3: the 7-Scenes kitchen sequence in its shared world frame."""
    directory = REAL_DIR / SEQUENCE_DIR
    title = (f"7-Scenes kitchen sequence ({SEQUENCE_DIR}): up and floor in the shared world "
             f"frame; up outlier > {UP_OUTLIER_DEG:g} deg from the robust mean up")
    if not directory.is_dir():
        return _skip(title, f"{directory} does not exist")
    if not runner.methods:
        return _skip(title, "no method to run")
    frames = sequence_frames(directory)
    if not frames:
        return _skip(title, f"no frame-*.depth.png in {directory}")
    summaries: dict[str, dict[str, Any]] = {}
    kitchen: dict[str, dict[str, Any]] = {}
    kitchen_path = REAL_DIR / KITCHEN_FRAME
    kitchen_data: Any | None = None
    kitchen_error: str | None = "missing"
    if kitchen_path.is_file() and (REAL_DIR / KITCHEN_POSE).is_file():
        kitchen_data, kitchen_error = _read(kitchen_path, REAL_FILES.get(KITCHEN_FRAME, {}))
    for label in runner.methods:
        outcomes = []
        for frame in frames:
            data, error = _read(frame.path, SEQUENCE_READ)
            outcomes.append(runner.run(label, f"seq/{frame.name}", data) if data is not None
                            else Outcome(None, f"read failed: {error}", 0.0))
        summaries[label] = summarise_sequence(frames, outcomes)
        if kitchen_data is not None:
            outcome = runner.run(label, f"file/{KITCHEN_FRAME}", kitchen_data)
            kitchen[label] = compare_to_sequence(summaries[label], outcome,
                                                 read_pose(REAL_DIR / KITCHEN_POSE))
        else:
            kitchen[label] = {"error": f"{KITCHEN_FRAME}: {kitchen_error}", "pass": False}

    head = (f"{'method':<8}{'ok':>4}{'fail':>5}{'floor':>6}{'up med':>8}{'up max':>8}"
            f"{'outl':>5}{'flr MAD':>8}{'flr max':>8}{'time':>7}{'median':>7}")
    unit = (f"{'':<8}{'':>4}{'':>5}{'seen':>6}{'deg':>8}{'deg':>8}{'':>5}{'cm':>8}{'cm':>8}"
            f"{'s':>7}{'s':>7}")
    lines = [title, f"  {len(frames)} frames {frames[0].name} .. {frames[-1].name}", head, unit,
             "-" * len(head)]
    for label, s in summaries.items():
        up = s.get("up", {})
        floor = s.get("floor", {})
        times = [r["time_s"] for r in s["per_frame"]]
        lines.append(
            f"{label:<8}{s['ok']:>4d}{s['failed']:>5d}{s['floor_observed']:>6d}"
            f"{_fmt(up.get('median_deg'), '.2f', 8)}{_fmt(up.get('max_deg'), '.2f', 8)}"
            f"{_fmt(up.get('n_outliers'), 'd', 5)}"
            f"{_fmt(floor.get('mad_cm'), '.2f', 8)}{_fmt(floor.get('max_dev_cm'), '.2f', 8)}"
            f"{s['time_s']:>7.1f}{float(np.median(times)):>7.2f}")
    for label, s in summaries.items():
        if "mean_up" in s:
            lines.append(f"{label}: mean up (world) " + " ".join(f"{v:+.4f}" for v in s["mean_up"]))
        if s.get("floor_observed", 0) < s["ok"]:
            spread = s["floor_all"]
            lines.append(f"{label}: every floor, {s['ok'] - s['floor_observed']} of them inferred "
                         f"(not observed): MAD {spread['mad_cm']:.2f} cm, max "
                         f"{spread['max_dev_cm']:.2f} cm from their median")
        by_error: dict[str, tuple[str, list[str]]] = {}  # numbers blanked -> (first, frames)
        for r in s["per_frame"]:
            if "error" in r:
                kind = re.sub(r"#(, #)+", "#", re.sub(r"\d+(\.\d+)?", "#", r["error"]))
                by_error.setdefault(kind, (r["error"], []))[1].append(r["frame"])
        for error, names in by_error.values():
            lines.append(f"{label}: raised in {len(names)} ({frame_ranges(names)}), e.g. "
                         f"{names[0].rsplit('-', 1)[-1]}: {error[:110]}")
        outliers = [f"{frame_ranges([r['frame']])} {r['up_dev_deg']:.1f}" for r in s["per_frame"]
                    if r.get("up_dev_deg", 0.0) > UP_OUTLIER_DEG]
        if outliers:
            lines += _wrapped(f"{label}: up outliers (frame deg):", outliers)
        floors = [f"{frame_ranges([r['frame']])} {r['floor_dev_cm']:+.1f}" for r in s["per_frame"]
                  if abs(r.get("floor_dev_cm", 0.0)) > FLOOR_OUTLIER_CM]
        if floors:
            lines += _wrapped(f"{label}: floors > {FLOOR_OUTLIER_CM:g} cm off the median "
                              "(frame cm):", floors)
    lines.append("")
    lines.append(f"{KITCHEN_FRAME} against the sequence's mean up "
                 f"(check: < {UP_OUTLIER_DEG:g} deg)")
    for label, k in kitchen.items():
        verdict = "PASS" if k.get("pass") else "MISS"
        if "error" in k:
            lines.append(f"{verdict:<5}{label:<6}{k['error'][:100]}")
            continue
        floor_text = (f"floor{'' if k['floor_observed'] else ' (not observed)'} "
                      f"{k['floor_dev_cm']:+.2f} cm from the median of the sequence's "
                      f"{'observed' if k['floor_reference'] == 'observed' else 'inferred'} floors")
        lines.append(f"{verdict:<5}{label:<6}up {k['up_dev_deg']:.2f} deg from the mean up, "
                     f"{floor_text}; {k['frames_agreeing']}/{summaries[label]['ok']} frames' "
                     f"up within {UP_OUTLIER_DEG:g} deg of its up")
    report = {"frames": [f.name for f in frames], "methods": summaries, "kitchen_frame": kitchen}
    return "\n".join(lines), report


# --------------------------------------------------------------------------- 4. organised clouds

_ORGANISED_COLUMNS = (
    Column("frame", "", "frame", "s", 44),
    Column("variant", "", "variant", "s", 12),
    Column("up vs", "depth", "up_vs_depth_deg", ".2f", 8),
    Column("agree", f"<{ORGANISED_AGREE_DEG:g}", "up_agrees", "b", 6),
    Column("up vs", "-y deg", "up_vs_prior_deg", ".2f", 8),
    Column("floor", "m", "floor_m", ".3f", 8),
    Column("dfloor", "cm", "floor_diff_cm", "+.2f", 8),
    Column("walls", "", "walls", "d", 6),
    Column("time", "s", "time_s", ".2f", 7),
)


def organised_clouds(depth_frame: Any, seed: int) -> tuple[Any, Any]:
    """A depth frame as an organised cloud and as an unorganised one.

    Returns
    -------
    organised : PointCloud, (H*W, 3) camera frame, NaN at invalid pixels, ``organised_shape=(H, W)``
    unorganised : PointCloud, its valid points in a seeded random order, no grid
    """
    from manhattan_mesh.core.camera import backproject
    from manhattan_mesh.core.inputs import PointCloud

    points_cam = backproject(depth_frame.depth_m, depth_frame.intrinsics)
    h, w = points_cam.shape[:2]
    flat = points_cam.reshape(-1, 3)
    organised = PointCloud(flat, source=f"{depth_frame.source} (organised)", organised_shape=(h, w))
    valid = flat[np.isfinite(flat).all(axis=1)]
    order = np.random.default_rng(seed).permutation(len(valid))
    unorganised = PointCloud(valid[order], source=f"{depth_frame.source} (shuffled)")
    return organised, unorganised


def _organised_row(frame: str, variant: str, outcome: Outcome,
                   reference: Any | None) -> dict[str, Any]:
    row: dict[str, Any] = {"frame": frame, "variant": variant, "time_s": outcome.time_s}
    if outcome.rec is None:
        row["error"] = outcome.error
        return row
    scene = outcome.rec.scene
    row.update(_scene_summary(scene))
    up = np.asarray(scene.frame.matrix)[2]
    row["up_vs_prior_deg"] = angle_deg(up, CAMERA_UP_PRIOR)
    if reference is not None and reference is not scene:
        row["up_vs_depth_deg"] = angle_deg(up, np.asarray(reference.frame.matrix)[2])
        row["up_agrees"] = row["up_vs_depth_deg"] < ORGANISED_AGREE_DEG
        # Same input frame (the camera's) and no translation: the heights compare directly.
        row["floor_diff_cm"] = 100 * (float(scene.floor.height) - float(reference.floor.height))
    return row


def run_organised(runner: Runner, seed: int) -> tuple[str, dict[str, Any]]:
    """Section 4: each real depth frame as an organised and an unorganised cloud."""
    title = ("Organised clouds from the real depth frames (the project's method; the baseline "
             "ignores the image grid): up and floor against the depth frame's")
    if not REAL_DIR.is_dir():
        return _skip(title, f"{REAL_DIR} does not exist")
    if "ours" not in runner.methods:
        return _skip(title, "the project's method is not available")
    inputs: list[tuple[str, str, Path, dict[str, Any]]] = [
        (name, f"file/{name}", REAL_DIR / name, options) for name, options in REAL_FILES.items()]
    directory = REAL_DIR / SEQUENCE_DIR
    if directory.is_dir():
        inputs += [(f"{SEQUENCE_DIR}/{f.name}", f"seq/{f.name}", f.path, SEQUENCE_READ)
                   for f in sequence_frames(directory)[::ORGANISED_SEQUENCE_STRIDE]]
    rows: list[dict[str, Any]] = []
    for k, (name, key, path, options) in enumerate(inputs):
        if not path.is_file():
            continue
        data, error = _read(path, options)
        if data is None:
            rows.append({"frame": name, "variant": "depth", "error": f"read failed: {error}"})
            continue
        if data.kind != "depth":
            continue
        depth = runner.run("ours", key, data)
        reference = None if depth.rec is None else depth.rec.scene
        rows.append(_organised_row(name, "depth", depth, reference))
        organised, unorganised = organised_clouds(data, seed + k)
        for variant, cloud in (("organised", organised), ("unorganised", unorganised)):
            outcome = runner.run("ours", f"{key}/{variant}", cloud)
            rows.append(_organised_row(name, variant, outcome, reference))
    lines = [table(title, _ORGANISED_COLUMNS, rows)]
    depth_raised = sum(1 for r in rows if r["variant"] == "depth" and "error" in r)
    for variant in ("organised", "unorganised"):
        mine = [r for r in rows if r["variant"] == variant]
        compared = [r for r in mine if "up_agrees" in r]
        agree = sum(1 for r in compared if r["up_agrees"])
        raised = sum(1 for r in mine if "error" in r)
        lines.append(f"{variant}: up within {ORGANISED_AGREE_DEG:g} deg of the depth frame's in "
                     f"{agree} of the {len(compared)} frames where both returned a scene; raised "
                     f"in {raised} of {len(mine)} (the depth frame in {depth_raised})")
    return "\n".join(lines), {"rows": rows}


# --------------------------------------------------------------------------- main


def main(argv: Sequence[str] | None = None) -> int:
    parser = argparse.ArgumentParser(description=(__doc__ or "").split("\n\n")[0])
    parser.add_argument("--rotations", type=int, default=4, metavar="K",
                        help="random rotations of the S3DIS room (besides the room as given)")
    parser.add_argument("--seed", type=int, default=0, metavar="S",
                        help="seed of the rotations, the shuffles and the baseline's RANSAC")
    parser.add_argument("--no-baseline", action="store_true", help="skip the Open3D baseline")
    parser.add_argument("--json", type=Path, default=None, metavar="OUT",
                        help="write every number to this JSON file")
    parser.add_argument("--only", action="append", choices=SECTIONS, default=None,
                        help="run only this section (repeatable)")
    args = parser.parse_args(argv)
    sections = args.only or list(SECTIONS)

    methods: dict[str, Method] = {}
    notes: dict[str, str] = {}
    method, notes["ours"] = load_project()
    if method is not None:
        methods["ours"] = method
    if not args.no_baseline:
        method, notes["o3d"] = load_baseline(args.seed, threads=1)
        if method is not None:
            methods["o3d"] = method
    print(f"manhattan-mesh real-data benchmark  seed={args.seed}  rotations={args.rotations}  "
          f"python {platform.python_version()}  numpy {np.__version__}")
    for label, note in notes.items():
        print(f"  {label + ':':<6}{note}")
    print(f"  data: {REAL_DIR}\n")

    runner = Runner(methods)
    report: dict[str, Any] = {"seed": args.seed, "rotations": args.rotations,
                              "methods": notes, "real_dir": str(REAL_DIR), "sections": sections}
    start = time.perf_counter()
    for section in SECTIONS:
        if section not in sections:
            continue
        if section == "s3dis":
            text, part = run_s3dis(runner, args.rotations, args.seed)
        elif section == "files":
            text, part = run_files(runner)
        elif section == "sequence":
            text, part = run_sequence(runner)
        else:
            text, part = run_organised(runner, args.seed)
        report[section] = part
        print(text + "\n", flush=True)
    report["time_s"] = time.perf_counter() - start
    print(f"total {report['time_s']:.1f} s")

    if args.json is not None:
        args.json.write_text(json.dumps(_jsonable(report), indent=2) + "\n")
        print(f"wrote {args.json}")
    return 0


if __name__ == "__main__":
    sys.exit(main())
