"""Accuracy metrics of a reconstruction against synthetic ground truth.

Everything here works on any object shaped like ``core.scene.Reconstruction``
(``rec.scene.frame.matrix``, ``rec.scene.floor.height``, ``rec.scene.ceiling``,
``rec.scene.walls``, ``rec.scene.footprint``, ``rec.labels`` and, for plane
residuals, ``rec.element_index`` and ``rec.points_input``), so the project's
pipeline and the Open3D baseline go through one code path.

Frames: both the estimate and the truth are Manhattan frames with row 2 up,
``p_aligned = R @ p_input``. They can only agree up to a symmetry of the
frame: a quarter turn about up (the 4-element group, for the *frame* error)
or any of the 24 rotations of the cube (the *axes* error). The estimate is
compared with the truth after snapping ``R_est @ R_gt.T`` to the nearest
group element ``G``; positions of the estimate are mapped into the truth's
aligned frame with ``p_true = G.T @ p_est``.

Objects (``rec.scene.objects``, cuboids with ``center`` and ``size``) are
mapped the same way (sizes by ``|G.T|``) and matched one-to-one to the true
boxes by 3-D IoU (``object_metrics``).

Scenes may carry more than the contract's version 1 (read with ``getattr``,
so older scenes still score): ``scene.rooms`` (each with a ``polygon``),
``scene.oblique_walls`` (``normal``, ``offset``, ``start``, ``end``),
``scene.floor.observed`` and ``scene.frame.up_confidence``.
"""

from __future__ import annotations

import math
from collections.abc import Iterable, Mapping, Sequence
from dataclasses import dataclass
from typing import Any

import numpy as np
from numpy.typing import NDArray
from scipy.optimize import linear_sum_assignment

from manhattan_mesh.core.camera import backproject
from manhattan_mesh.core.inputs import DepthFrame, PointCloud
from manhattan_mesh.core.scene import (
    LABEL_CEILING,
    LABEL_FLOOR,
    LABEL_OBJECT,
    LABEL_WALL,
    Ceiling,
    Cuboid,
    Floor,
    InputInfo,
    ManhattanFrame,
    Reconstruction,
    Scene,
    Wall,
)
from manhattan_mesh.core.synthetic import GroundTruth, signed_permutations

FloatArray = NDArray[np.float64]

#: A predicted wall matches a true one within this offset, m.
WALL_MATCH_TOLERANCE_M = 0.10
#: True walls shorter than this are no recall candidates of a cloud (end caps, slivers), m.
MIN_CANDIDATE_WALL_M = 0.3
#: An oblique wall matches within this angle (degrees) and this distance (m).
OBLIQUE_MATCH_DEG = 10.0
OBLIQUE_MATCH_M = 0.10
#: z of the two-sided 95 % normal quantile, for Wilson intervals.
WILSON_Z95 = 1.959963984540054
#: ... and their spans overlap by this much (or half the shorter span), m.
WALL_MIN_OVERLAP_M = 0.2
#: The estimate's up is "correct" within this angle, degrees.
UP_CORRECT_DEG = 10.0
#: Raster cell of the footprint IoU, m.
IOU_CELL_M = 0.01
#: A depth frame "sees" an object with at least this many samples of it.
OBJECT_MIN_SAMPLES = 150
#: IoU thresholds of object recall and precision.
OBJECT_IOU_LOOSE = 0.25
OBJECT_IOU_STRICT = 0.5
#: Object kinds of the truth that count for the object targets (round things are clutter).
OBJECT_KINDS = ("box", "item")
STRUCTURE_LABELS = (LABEL_FLOOR, LABEL_CEILING, LABEL_WALL)


def _rotation_z(quarter_turns: int) -> FloatArray:
    c, s = [(1, 0), (0, 1), (-1, 0), (0, -1)][quarter_turns % 4]
    return np.array([[c, -s, 0], [s, c, 0], [0, 0, 1]], dtype=np.float64)


#: Rotations about the up axis by multiples of 90 degrees.
Z_QUARTER_TURNS: tuple[FloatArray, ...] = tuple(_rotation_z(k) for k in range(4))


#: The 24 proper rotations mapping the coordinate axes onto themselves.
CUBE_ROTATIONS: tuple[FloatArray, ...] = tuple(signed_permutations())


def snap_to_group(r_rel: FloatArray, group: Sequence[FloatArray]) -> FloatArray:
    """The group element nearest ``r_rel`` (3, 3) in the Frobenius norm."""
    scores = [float(np.sum(g * r_rel)) for g in group]  # trace(G.T @ R)
    return group[int(np.argmax(scores))]


def worst_axis_deg(r_a: FloatArray, r_b: FloatArray) -> float:
    """Largest angle between corresponding rows (axes) of two rotations, degrees."""
    return float(_angles_deg(np.asarray(r_a), np.asarray(r_b)).max())


def _angles_deg(u: FloatArray, v: FloatArray) -> FloatArray:
    """Angles between rows of u and v, degrees; atan2 keeps tiny angles accurate."""
    cross = np.linalg.norm(np.cross(u, v), axis=-1)
    return np.degrees(np.arctan2(cross, np.sum(u * v, axis=-1)))


@dataclass(frozen=True, slots=True)
class FrameErrors:
    """Frame errors of an estimate, degrees, and the snapped rotations.

    ``snap`` is the nearest quarter turn about up, ``snap_axes`` the nearest of
    the 24 cube rotations (they agree when up is correct).
    """

    frame_deg: float
    axes_deg: float
    up_deg: float
    snap: FloatArray
    snap_axes: FloatArray

    @property
    def up_correct(self) -> bool:
        return self.up_deg < UP_CORRECT_DEG


def frame_errors(r_est: FloatArray, r_gt: FloatArray) -> FrameErrors:
    """Compare two aligned-from-input rotations (3, 3), row 2 up.

    ``frame_deg`` allows the 4 quarter turns about up, ``axes_deg`` the 24
    cube rotations; both report the worst axis of the residual rotation.
    ``up_deg`` is the angle between the two up vectors (rows 2).
    """
    r_est = np.asarray(r_est, dtype=np.float64)
    r_gt = np.asarray(r_gt, dtype=np.float64)
    r_rel = r_est @ r_gt.T
    g4 = snap_to_group(r_rel, Z_QUARTER_TURNS)
    g24 = snap_to_group(r_rel, CUBE_ROTATIONS)
    return FrameErrors(
        frame_deg=worst_axis_deg(r_est, g4 @ r_gt),
        axes_deg=worst_axis_deg(r_est, g24 @ r_gt),
        up_deg=float(_angles_deg(r_est[2], r_gt[2])),
        snap=g4,
        snap_axes=g24,
    )


# --------------------------------------------------------------------------- walls


@dataclass(frozen=True, slots=True)
class PlainWall:
    """A wall reduced to what matching needs, in one aligned frame, metres."""

    axis: int  # 0 for x, 1 for y
    offset: float
    inward: int
    start: float
    end: float
    observed_fraction: float = 1.0


def _axis_index(axis: Any) -> int:
    if isinstance(axis, str):
        return {"x": 0, "y": 1}[axis]
    return int(axis)


def plain_wall(wall: Any) -> PlainWall:
    """A ``core.scene.Wall``, a ``WallTruth`` or anything with those attributes."""
    return PlainWall(
        _axis_index(wall.axis), float(wall.offset), int(wall.inward), float(wall.start),
        float(wall.end), float(getattr(wall, "observed_fraction", 1.0)),
    )


def wall_in_truth_frame(wall: PlainWall, snap: FloatArray) -> PlainWall:
    """Map a wall of the estimate into the truth's aligned frame, ``p_true = snap.T @ p_est``.

    ``snap`` is a quarter turn about up: the plane ``p_est[a] == offset`` is
    ``(snap[a] . p_true) == offset``, and ``snap[a]`` is +-1 on one horizontal axis.
    """
    a, c = wall.axis, 1 - wall.axis
    b = int(np.argmax(np.abs(snap[a, :2])))
    sigma = float(np.sign(snap[a, b]))
    d = int(np.argmax(np.abs(snap[c, :2])))
    tau = float(np.sign(snap[c, d]))
    lo, hi = sorted((tau * wall.start, tau * wall.end))
    return PlainWall(b, sigma * wall.offset, int(sigma * wall.inward), lo, hi,
                     wall.observed_fraction)


def _compatible(p: PlainWall, t: PlainWall, tolerance: float) -> bool:
    """Same axis, offsets within ``tolerance`` and spans that really overlap."""
    overlap = min(p.end, t.end) - max(p.start, t.start)
    shorter = min(p.end - p.start, t.end - t.start)
    needed = min(WALL_MIN_OVERLAP_M, 0.5 * shorter)
    return p.axis == t.axis and abs(p.offset - t.offset) <= tolerance and overlap >= needed


@dataclass(frozen=True, slots=True)
class WallMatch:
    """Result of matching predicted walls (truth frame) to true walls."""

    pairs: tuple[tuple[int, int, float], ...]  # (true index, predicted index, |d offset| m)
    n_true: int
    spurious: int

    @property
    def recall(self) -> float:
        return len(self.pairs) / self.n_true if self.n_true else float("nan")

    @property
    def offset_error_m(self) -> float:
        return float(np.median([e for _, _, e in self.pairs])) if self.pairs else float("nan")


def match_walls(predicted: Sequence[PlainWall], true: Sequence[PlainWall],
                candidates: Iterable[int] | None = None,
                tolerance: float = WALL_MATCH_TOLERANCE_M) -> WallMatch:
    """Match predicted walls to true walls.

    A predicted wall is compatible with a true wall when both lie on the same
    axis, their offsets differ by at most ``tolerance`` and their spans
    overlap by at least ``min(WALL_MIN_OVERLAP_M, half the shorter span)``.

    Parameters
    ----------
    predicted : walls of the estimate, already in the truth's aligned frame
    true : every true wall
    candidates : indices of the true walls that should be found (all by
        default; the visible ones for a depth frame)
    tolerance : float
        Largest offset difference of a match, m.

    Returns
    -------
    WallMatch
        A candidate true wall is found when some predicted wall is compatible
        with it; its pair is the compatible prediction with the nearest offset
        (so a wall split in two pieces is found once, and one prediction may
        cover two coplanar true walls). ``spurious`` counts predicted walls
        with ``observed_fraction > 0`` compatible with no true wall at all (a
        wall that exists is not spurious, even when barely visible); inferred
        walls (``observed_fraction == 0``) are never spurious.
    """
    wanted = list(range(len(true))) if candidates is None else sorted(set(candidates))
    pairs = []
    for i in wanted:
        options = [(abs(p.offset - true[i].offset), j) for j, p in enumerate(predicted)
                   if _compatible(p, true[i], tolerance)]
        if options:
            err, j = min(options)
            pairs.append((i, j, err))
    spurious = sum(
        1 for p in predicted
        if p.observed_fraction > 0 and not any(_compatible(p, t, tolerance) for t in true)
    )
    return WallMatch(tuple(pairs), len(wanted), spurious)


def wall_candidates(truth: GroundTruth, kind: str) -> list[int]:
    """Indices of the true walls a method should find.

    A whole-room cloud: every wall at least ``MIN_CANDIDATE_WALL_M`` long
    (missing walls too: an inferred wall may find them). A depth frame: the
    visible walls (``VISIBLE_WALL_AREA_M2`` seen). Oblique walls never are.
    """
    if kind == "cloud":
        return [i for i, w in enumerate(truth.walls) if w.end - w.start >= MIN_CANDIDATE_WALL_M]
    return list(truth.visible_walls)


# --------------------------------------------------------------------------- statistics


def wilson_interval(successes: float, n: float, z: float = WILSON_Z95) -> tuple[float, float]:
    """Wilson score interval of a binomial proportion ``successes / n`` (95 % by default).

    Returns ``(lo, hi)`` in [0, 1]; NaNs when ``n`` is 0. For 0 of 200 the
    upper bound is 0.0188: a failure rate below 1.9 % cannot be told from zero.
    """
    if n <= 0:
        return float("nan"), float("nan")
    p = successes / n
    z2 = z * z
    denominator = 1.0 + z2 / n
    centre = (p + z2 / (2 * n)) / denominator
    half = z * math.sqrt(max(p * (1 - p) / n + z2 / (4 * n * n), 0.0)) / denominator
    lo = 0.0 if successes <= 0 else max(0.0, centre - half)  # exact ends, not 1e-18
    hi = 1.0 if successes >= n else min(1.0, centre + half)
    return lo, hi


# --------------------------------------------------------------------------- footprint


def inside_polygon(x: FloatArray, y: FloatArray, polygon: FloatArray) -> NDArray[np.bool_]:
    """Even-odd test of points against a polygon (K, 2), vectorised over the points."""
    inside = np.zeros(np.shape(x), dtype=bool)
    for i in range(len(polygon)):
        x0, y0 = polygon[i]
        x1, y1 = polygon[i - 1]
        if y0 == y1:
            continue
        crosses = (y0 > y) != (y1 > y)
        inside ^= crosses & (x < x0 + (y - y0) * (x1 - x0) / (y1 - y0))
    return inside


PolygonLike = FloatArray | Sequence[Sequence[float]]


def polygon_iou(a: PolygonLike, b: PolygonLike, cell: float = IOU_CELL_M) -> float:
    """Intersection over union of two simple polygons (K, 2), rasterised on a ``cell`` grid, m."""
    pa, pb = np.asarray(a, dtype=np.float64), np.asarray(b, dtype=np.float64)
    if len(pa) < 3 or len(pb) < 3:
        return 0.0
    lo = np.minimum(pa.min(axis=0), pb.min(axis=0))
    hi = np.maximum(pa.max(axis=0), pb.max(axis=0))
    xs = np.arange(lo[0] + cell / 2, hi[0], cell)
    ys = np.arange(lo[1] + cell / 2, hi[1], cell)
    gx, gy = np.meshgrid(xs, ys)
    ia, ib = inside_polygon(gx, gy, pa), inside_polygon(gx, gy, pb)
    union = np.count_nonzero(ia | ib)
    return float(np.count_nonzero(ia & ib) / union) if union else 0.0


def _in_truth_frame_2d(points: Any, snap: FloatArray) -> FloatArray:
    """(K, 2) aligned (x, y) of the estimate -> the truth's: rows ``p @ G[:2, :2]``."""
    return np.asarray(points, dtype=np.float64).reshape(-1, 2) @ snap[:2, :2]


def room_metrics(scene: Any, truth: GroundTruth, kind: str,
                 snap: FloatArray | None) -> dict[str, Any]:
    """Rooms of a plan: ``room_iou`` the mean over true rooms of the best IoU of a predicted room.

    Predicted rooms are ``scene.rooms`` (each with a ``polygon`` of (x, y) in
    the estimate's aligned frame); an empty ``rooms`` means one room, the
    footprint (the truth's convention). ``room_iou`` is NaN when the scene
    has no ``rooms`` attribute (or for a depth frame), 0 when the frames are
    not comparable.
    """
    nan = float("nan")
    true_rooms = tuple(truth.rooms) or (truth.footprint,)
    predicted = getattr(scene, "rooms", None)
    out: dict[str, Any] = {"rooms_true": len(true_rooms),
                           "rooms_pred": nan if predicted is None else len(predicted)}
    if kind != "cloud" or predicted is None:
        out["room_iou"] = nan
        return out
    if snap is None:
        out["room_iou"] = 0.0
        return out
    outlines = [r.polygon for r in predicted] or [scene.footprint]
    polygons = [_in_truth_frame_2d(poly, snap) for poly in outlines]
    best = []
    for room in true_rooms:
        t = np.asarray(room, dtype=np.float64)
        t_lo, t_hi = t.min(axis=0), t.max(axis=0)
        scores = [polygon_iou(q, t) for q in polygons if len(q) >= 3
                  and np.all(q.min(axis=0) < t_hi) and np.all(q.max(axis=0) > t_lo)]
        best.append(max(scores, default=0.0))
    out["room_iou"] = float(np.mean(best))
    return out


def oblique_metrics(scene: Any, truth: GroundTruth, snap: FloatArray | None) -> dict[str, Any]:
    """45-degree walls: ``oblique_found``, the fraction of true ones some predicted one matches.

    A predicted oblique wall (``scene.oblique_walls``: ``normal`` (2,),
    ``offset``, ``start`` (2,), ``end`` (2,), aligned frame) matches a true
    one when their planes are within ``OBLIQUE_MATCH_DEG`` (either normal
    sign), the predicted plane passes within ``OBLIQUE_MATCH_M`` of the true
    wall's midpoint, and their spans along it overlap by at least
    ``min(WALL_MIN_OVERLAP_M, half the shorter)``. NaN without true oblique walls.
    """
    true = tuple(truth.oblique_walls)
    predicted = tuple(getattr(scene, "oblique_walls", ()) or ())
    out: dict[str, Any] = {"oblique_true": len(true), "oblique_pred": len(predicted),
                           "oblique_matched": 0}
    if not true:
        out["oblique_found"] = float("nan")
        return out
    if snap is None:
        out["oblique_found"] = 0.0
        return out
    cos_tol = math.cos(math.radians(OBLIQUE_MATCH_DEG))
    matched = 0
    for t in true:
        p0, p1 = np.asarray(t.p0, dtype=np.float64), np.asarray(t.p1, dtype=np.float64)
        n_true = np.asarray(t.normal, dtype=np.float64)
        direction = (p1 - p0) / np.linalg.norm(p1 - p0)
        mid = (p0 + p1) / 2
        t_span = sorted((float(p0 @ direction), float(p1 @ direction)))
        for w in predicted:
            n = _in_truth_frame_2d(w.normal, snap)[0]
            ends = _in_truth_frame_2d([w.start, w.end], snap)
            cos = float(n @ n_true) / max(float(np.linalg.norm(n)), 1e-12)
            if abs(cos) < cos_tol:
                continue
            if abs(float(n @ mid) - float(w.offset)) / max(float(np.linalg.norm(n)), 1e-12) > \
                    OBLIQUE_MATCH_M:
                continue
            p_span = sorted(float(e @ direction) for e in ends)
            overlap = min(p_span[1], t_span[1]) - max(p_span[0], t_span[0])
            shorter = min(p_span[1] - p_span[0], t_span[1] - t_span[0])
            if overlap >= min(WALL_MIN_OVERLAP_M, 0.5 * shorter):
                matched += 1
                break
    out["oblique_matched"] = matched
    out["oblique_found"] = matched / len(true)
    return out


# --------------------------------------------------------------------------- labels


def f1_score(predicted: NDArray[np.bool_], true: NDArray[np.bool_]) -> float:
    """F1 of a binary prediction; NaN when both are empty."""
    tp = np.count_nonzero(predicted & true)
    wrong = np.count_nonzero(predicted ^ true)
    return float(2 * tp / (2 * tp + wrong)) if tp + wrong else float("nan")


def label_scores(predicted: NDArray[np.integer], true: NDArray[np.integer]) -> dict[str, float]:
    """Structure F1 (labels 1-3 against the rest) and per-class F1, over valid samples.

    Samples the truth marks unused (0, invalid depth) are left out; a valid
    sample the prediction leaves unused counts as non-structure.
    """
    pred = np.asarray(predicted).ravel()
    ref = np.asarray(true).ravel()
    if pred.shape != ref.shape:
        raise ValueError(f"label shapes differ: {np.shape(predicted)} vs {np.shape(true)}")
    valid = ref != 0
    pred, ref = pred[valid], ref[valid]
    return {
        "f1_structure": f1_score(np.isin(pred, STRUCTURE_LABELS), np.isin(ref, STRUCTURE_LABELS)),
        "f1_floor": f1_score(pred == LABEL_FLOOR, ref == LABEL_FLOOR),
        "f1_ceiling": f1_score(pred == LABEL_CEILING, ref == LABEL_CEILING),
        "f1_wall": f1_score(pred == LABEL_WALL, ref == LABEL_WALL),
    }


def plane_residuals_m(rec: Any) -> float:
    """Median over structure planes of the median point-to-plane distance of their samples, m.

    Uses ``rec.element_index`` (index into ``rec.scene.elements``) and
    ``rec.points_input``; NaN when they are missing or no plane has samples.
    """
    index = getattr(rec, "element_index", None)
    points = getattr(rec, "points_input", None)
    if index is None or points is None:
        return float("nan")
    scene = rec.scene
    elements = getattr(scene, "elements", None)
    if elements is None:
        elements = (scene.floor, *(() if scene.ceiling is None else (scene.ceiling,)),
                    *scene.walls)
    index = np.asarray(index).ravel()
    pts = np.asarray(points, dtype=np.float64).reshape(-1, 3)
    aligned = pts @ np.asarray(scene.frame.matrix).T
    residuals = []
    for k, element in enumerate(elements):
        if hasattr(element, "axis"):
            axis, offset = _axis_index(element.axis), float(element.offset)
        elif hasattr(element, "height"):
            axis, offset = 2, float(element.height)
        else:
            continue  # objects are not planes
        coords = aligned[index == k, axis]
        coords = coords[np.isfinite(coords)]
        if len(coords):
            residuals.append(float(np.median(np.abs(coords - offset))))
    return float(np.median(residuals)) if residuals else float("nan")


# --------------------------------------------------------------------------- objects


def box_iou_matrix(lo_a: FloatArray, hi_a: FloatArray, lo_b: FloatArray,
                   hi_b: FloatArray) -> FloatArray:
    """3-D IoU of every pair of axis-aligned boxes: corners (A, 3), (B, 3) -> (A, B)."""
    lo_a, hi_a, lo_b, hi_b, inter = _boxes_and_overlap(lo_a, hi_a, lo_b, hi_b)
    vol_a = np.prod(hi_a - lo_a, axis=-1)
    vol_b = np.prod(hi_b - lo_b, axis=-1)
    union = vol_a[:, None] + vol_b[None] - inter
    with np.errstate(invalid="ignore", divide="ignore"):
        return np.where(union > 0, inter / union, 0.0)


def _boxes_and_overlap(
    lo_a: FloatArray, hi_a: FloatArray, lo_b: FloatArray, hi_b: FloatArray
) -> tuple[FloatArray, FloatArray, FloatArray, FloatArray, FloatArray]:
    """The corners as (A, 3) and (B, 3) float64, and the (A, B) volumes of their overlaps."""
    lo_a, hi_a, lo_b, hi_b = (np.asarray(v, dtype=np.float64).reshape(-1, 3)
                              for v in (lo_a, hi_a, lo_b, hi_b))
    edges = np.minimum(hi_a[:, None], hi_b[None]) - np.maximum(lo_a[:, None], lo_b[None])
    return lo_a, hi_a, lo_b, hi_b, np.prod(np.clip(edges, 0.0, None), axis=-1)


def object_candidates(truth: GroundTruth, kind: str) -> tuple[list[int], list[int]]:
    """Indices of the true objects that should be found: (boxes and items, round things).

    Every object of a whole-room cloud; for a depth frame, the objects with at
    least ``OBJECT_MIN_SAMPLES`` samples (object ``k`` has element index
    ``2 + len(truth.walls) + k``, the numbering of ``core.synthetic``).
    """
    n = len(truth.objects)
    if kind == "cloud":
        seen = np.ones(n, dtype=bool)
    else:
        index = np.asarray(truth.element_index).ravel()
        first = 2 + len(truth.walls)
        counts = np.bincount(index[index >= first] - first, minlength=n)[:n]
        seen = counts >= OBJECT_MIN_SAMPLES
    boxes = [k for k, o in enumerate(truth.objects) if seen[k] and o.kind in OBJECT_KINDS]
    round_ = [k for k, o in enumerate(truth.objects) if seen[k] and o.kind not in OBJECT_KINDS]
    return boxes, round_


def _corners(centers: FloatArray, sizes: FloatArray) -> tuple[FloatArray, FloatArray]:
    c = np.asarray(centers, dtype=np.float64).reshape(-1, 3)
    h = np.asarray(sizes, dtype=np.float64).reshape(-1, 3) / 2
    return c - h, c + h


def object_metrics(rec: Any, truth: GroundTruth, kind: str,
                   snap: FloatArray | None) -> dict[str, Any]:
    """Object metrics of one reconstruction: cuboids against the true boxes.

    Parameters
    ----------
    rec : Reconstruction-shaped (``rec.scene.objects``: cuboids with ``center``
        and ``size`` in the estimate's aligned frame; ``rec.labels``)
    truth : GroundTruth
    kind : "cloud" or "depth" (which true objects count: ``object_candidates``)
    snap : (3, 3) signed permutation ``G`` with ``p_est = G @ p_true``, or None
        when the frames are not comparable (every object is then missed)

    Returns
    -------
    dict
        Each cuboid is mapped into the truth frame (``G.T @ center``,
        ``|G.T| @ size``) and assigned one-to-one to a true object (any kind,
        seen or not) by the Hungarian method on the 3-D IoU. Over the counted
        true objects (boxes and items; in a depth frame only the seen ones):
        ``obj_iou`` mean IoU (0 for a missed object), ``obj_recall25`` /
        ``obj_recall50`` the fraction matched with IoU >= 0.25 / 0.5, with
        their counts ``obj_true``, ``obj_hit25``, ``obj_hit50`` and
        ``obj_iou_sum``. ``obj_precision25`` is the fraction of the
        ``obj_pred`` cuboids matched with IoU >= 0.25 to some true object (a
        cuboid on a round thing or on a hidden object is not spurious),
        ``obj_pred_hit25`` its count; ``obj_pred_confidence`` and
        ``obj_pred_iou`` list each cuboid's confidence and the IoU of its
        assignment (0 when unassigned), for :func:`reliability`.
        ``round_iou`` is the mean IoU of the counted round objects that got a
        cuboid (IoU > 0; ``round_matched`` of ``round_true``), outside the
        targets. ``f1_object`` is the F1 of label 4 (object) per valid
        sample. ``obj_true_<mode>`` / ``obj_pred_<mode>`` count the failure
        modes of :func:`_object_modes`.
    """
    nan = float("nan")
    boxes, round_ = object_candidates(truth, kind)
    cuboids = tuple(rec.scene.objects)
    iou_true = np.zeros(len(truth.objects))
    pred_best = np.zeros(len(cuboids))
    corners = None
    if snap is not None:
        g = np.asarray(snap, dtype=np.float64)
        # Rows of G.T @ c: the cuboids in the truth frame.
        centers = np.array([c.center for c in cuboids], dtype=np.float64).reshape(-1, 3) @ g
        sizes = np.array([c.size for c in cuboids], dtype=np.float64).reshape(-1, 3) @ np.abs(g)
        p_lo, p_hi = _corners(centers, sizes)
        t_lo, t_hi = _corners(np.array([o.center for o in truth.objects]).reshape(-1, 3),
                              np.array([o.size for o in truth.objects]).reshape(-1, 3))
        corners = (p_lo, p_hi, t_lo, t_hi)
        if cuboids and truth.objects:
            iou = box_iou_matrix(p_lo, p_hi, t_lo, t_hi)  # (predicted, true)
            rows, cols = linear_sum_assignment(iou, maximize=True)
            iou_true[cols] = iou[rows, cols]
            pred_best[rows] = iou[rows, cols]
    counted = iou_true[boxes]
    n_true, n_pred = len(boxes), len(cuboids)
    modes = _object_modes(corners, boxes + round_, n_pred)
    hit25 = int(np.count_nonzero(counted >= OBJECT_IOU_LOOSE))
    hit50 = int(np.count_nonzero(counted >= OBJECT_IOU_STRICT))
    pred_hit25 = int(np.count_nonzero(pred_best >= OBJECT_IOU_LOOSE))
    round_iou = iou_true[round_]
    round_iou = round_iou[round_iou > 0]
    labels = np.asarray(rec.labels).ravel()
    ref = np.asarray(truth.labels).ravel()
    valid = ref != 0
    return {
        "obj_true": n_true,
        "obj_pred": n_pred,
        "obj_iou": float(counted.mean()) if n_true else nan,
        "obj_iou_sum": float(counted.sum()),
        "obj_hit25": hit25,
        "obj_hit50": hit50,
        "obj_recall25": hit25 / n_true if n_true else nan,
        "obj_recall50": hit50 / n_true if n_true else nan,
        "obj_pred_hit25": pred_hit25,
        "obj_precision25": pred_hit25 / n_pred if n_pred else nan,
        "round_true": len(round_),
        "round_matched": len(round_iou),
        "round_iou": float(round_iou.mean()) if len(round_iou) else nan,
        "f1_object": f1_score(labels[valid] == LABEL_OBJECT, ref[valid] == LABEL_OBJECT),
        "obj_pred_confidence": [float(c.confidence) for c in cuboids],
        "obj_pred_iou": pred_best.tolist(),
        **modes,
    }


def _object_modes(corners: tuple[FloatArray, FloatArray, FloatArray, FloatArray] | None,
                  counted: Sequence[int], n_pred: int) -> dict[str, int]:
    """Failure modes (``detection_scores``) of the cuboids against the counted true objects.

    ``corners`` are the cuboids' and every true object's (lo, hi) in the truth
    frame, None when the frames are not comparable (every object is then
    missed and every cuboid false). By volume (the true objects are boxes);
    keys ``obj_true_<mode>`` and ``obj_pred_<mode>``.
    """
    keys = {f"obj_true_{m}": 0 for m in TRUE_MODES} | {f"obj_pred_{m}": 0 for m in PRED_MODES}
    if corners is None:
        keys["obj_true_missed"], keys["obj_pred_false"] = len(counted), n_pred
        return keys
    p_lo, p_hi, t_lo_all, t_hi_all = corners
    index = np.asarray(counted, dtype=np.int64)
    t_lo, t_hi = t_lo_all[index], t_hi_all[index]
    out = detection_scores(p_lo, p_hi, t_lo, t_hi, held_by_volume(p_lo, p_hi, t_lo, t_hi))
    keys.update({f"obj_true_{m}": n for m, n in out["true_modes"].items()})
    keys.update({f"obj_pred_{m}": n for m, n in out["pred_modes"].items()})
    return keys


#: A cuboid holds an object when this share of the object's samples lies in it
#: (grown by ``HOLD_MARGIN_M``): a cuboid holding two objects merged them.
HOLDS_MOST = 0.5
#: A cuboid holds a piece of an object from this share of its samples, or
#: when this share of the cuboid's own volume lies in the object's box (a
#: small box on a big object is a piece of it, not a false box).
HOLDS_PIECE = 0.2
PIECE_INSIDE = 0.5
HOLD_MARGIN_M = 0.02
#: Failure modes of object detection, true side and predicted side.
TRUE_MODES = ("matched", "merged", "split", "poor_fit", "missed")
PRED_MODES = ("matched", "merged", "fragment", "false")


def held_by_samples(pred_lo: FloatArray, pred_hi: FloatArray,
                    true_points: Sequence[FloatArray]) -> FloatArray:
    """(P, T): share of each true object's samples inside each cuboid (grown by ``HOLD_MARGIN_M``).

    ``pred_lo``/``pred_hi`` (P, 3) and each of the ``true_points`` (n_t, 3) are
    in one aligned frame, m.
    """
    lo_p = np.asarray(pred_lo, dtype=np.float64).reshape(-1, 3) - HOLD_MARGIN_M
    hi_p = np.asarray(pred_hi, dtype=np.float64).reshape(-1, 3) + HOLD_MARGIN_M
    held = np.zeros((len(lo_p), len(true_points)))
    for t, q in enumerate(true_points):
        q = np.asarray(q, dtype=np.float64).reshape(-1, 3)
        if len(q):
            inside = ((q[None] >= lo_p[:, None]) & (q[None] <= hi_p[:, None])).all(axis=-1)
            held[:, t] = inside.mean(axis=1)
    return held


def held_by_volume(pred_lo: FloatArray, pred_hi: FloatArray, true_lo: FloatArray,
                   true_hi: FloatArray) -> FloatArray:
    """(P, T): share of each true box's volume inside each cuboid (one aligned frame, m)."""
    _, _, lo_t, hi_t, inter = _boxes_and_overlap(pred_lo, pred_hi, true_lo, true_hi)
    volume = np.prod(hi_t - lo_t, axis=-1)
    with np.errstate(invalid="ignore", divide="ignore"):
        return np.where(volume[None] > 0, inter / volume[None], 0.0)


def detection_scores(pred_lo: FloatArray, pred_hi: FloatArray, true_lo: FloatArray,
                     true_hi: FloatArray, held: FloatArray) -> dict[str, Any]:
    """Class-agnostic detection of true boxes by cuboids, with failure modes.

    Parameters
    ----------
    pred_lo, pred_hi : (P, 3) float, the cuboids' corners, aligned frame, m
    true_lo, true_hi : (T, 3) float, the true boxes' corners, the same frame, m
    held : (P, T) float: how much of each true object each cuboid holds
        (:func:`held_by_samples` on real scans, :func:`held_by_volume` on boxes)

    Returns
    -------
    dict
        Cuboids are assigned one-to-one to the true boxes by the Hungarian
        method on 3-D IoU. ``recall25/50``, ``precision25/50`` and ``f1_25/50``
        count assignments with IoU >= 0.25 / 0.5; ``mean_best_iou`` is the
        mean over true objects of the best IoU any cuboid reaches. Failure
        modes, from what each cuboid holds (``HOLDS_MOST``, ``HOLDS_PIECE``,
        ``PIECE_INSIDE``):
        a true object unmatched at 0.25 is ``merged`` when a cuboid holding
        most of it also holds most of another, ``split`` when two or more
        cuboids hold pieces of it, ``missed`` when none does, else
        ``poor_fit``; an unmatched cuboid is ``merged`` (it holds most of two
        or more objects), a ``fragment`` (it holds a piece of one) or
        ``false`` (it holds no piece of any object). ``true_modes`` and
        ``pred_modes`` count them. ``pred_iou`` is each cuboid's assigned IoU
        (0 when unassigned).
    """
    lo_p = np.asarray(pred_lo, dtype=np.float64).reshape(-1, 3)
    hi_p = np.asarray(pred_hi, dtype=np.float64).reshape(-1, 3)
    lo_t = np.asarray(true_lo, dtype=np.float64).reshape(-1, 3)
    hi_t = np.asarray(true_hi, dtype=np.float64).reshape(-1, 3)
    n_true, n_pred = len(lo_t), len(lo_p)
    held = np.asarray(held, dtype=np.float64).reshape(n_pred, n_true)
    iou = box_iou_matrix(lo_p, hi_p, lo_t, hi_t)  # (pred, true)
    assigned = np.zeros((n_pred, n_true), dtype=bool)
    if n_pred and n_true:
        rows, cols = linear_sum_assignment(iou, maximize=True)
        assigned[rows, cols] = True
    out: dict[str, Any] = {"n_true": n_true, "n_pred": n_pred}
    for name, threshold in (("25", OBJECT_IOU_LOOSE), ("50", OBJECT_IOU_STRICT)):
        hit = assigned & (iou >= threshold)
        recall = float(hit.any(axis=0).mean()) if n_true else float("nan")
        precision = float(hit.any(axis=1).mean()) if n_pred else float("nan")
        out[f"recall{name}"], out[f"precision{name}"] = recall, precision
        out[f"f1_{name}"] = (2 * recall * precision / (recall + precision)
                             if n_true and n_pred and recall + precision > 0 else 0.0)
    out["mean_best_iou"] = float(iou.max(axis=0).mean()) if n_true and n_pred else 0.0
    out["pred_iou"] = (np.where(assigned, iou, 0.0).max(axis=1).tolist() if n_true
                       else [0.0] * n_pred)
    matched = assigned & (iou >= OBJECT_IOU_LOOSE)
    matched_t: NDArray[np.bool_] = np.asarray(matched.any(axis=0), dtype=bool)
    matched_p: NDArray[np.bool_] = np.asarray(matched.any(axis=1), dtype=bool)
    holds_most = held >= HOLDS_MOST
    merging = holds_most.sum(axis=1) >= 2  # cuboids holding most of two objects or more
    pieces = (held >= HOLDS_PIECE) | (held_by_volume(lo_t, hi_t, lo_p, hi_p).T >= PIECE_INSIDE)
    true_modes = dict.fromkeys(TRUE_MODES, 0)
    for t in range(n_true):
        if matched_t[t]:
            mode = "matched"
        elif (holds_most[:, t] & merging).any():
            mode = "merged"
        elif pieces[:, t].sum() >= 2:
            mode = "split"
        elif not pieces[:, t].any():
            mode = "missed"
        else:
            mode = "poor_fit"
        true_modes[mode] += 1
    pred_modes = dict.fromkeys(PRED_MODES, 0)
    for p in range(n_pred):
        if matched_p[p]:
            mode = "matched"
        elif merging[p]:
            mode = "merged"
        elif pieces[p].any():
            mode = "fragment"
        else:
            mode = "false"
        pred_modes[mode] += 1
    out["true_modes"], out["pred_modes"] = true_modes, pred_modes
    return out


#: An observed face lies on its samples within this, m (real scans).
FACE_ON_SAMPLES_M = 0.03
#: A face's samples are where the outermost this share of them lie.
FACE_PERCENTILE = 2.0


def face_offsets(rec: Any) -> FloatArray:
    """How far each cuboid's observed faces lie from the samples it holds, m.

    For every cuboid and every face it reports observed (``faces_observed``),
    the distance along the face's axis between the face and the
    ``FACE_PERCENTILE`` outermost share of the samples labelled as the
    cuboid (``rec.element_index``), in the scene's aligned frame.

    Parameters
    ----------
    rec : Reconstruction-shaped (``scene.objects``, ``scene.elements``,
        ``scene.frame.matrix``, ``element_index``, ``points_input``)
    """
    scene = rec.scene
    index = {e.id: k for k, e in enumerate(scene.elements)}
    element = np.asarray(rec.element_index).ravel()
    points = np.asarray(rec.points_input, dtype=np.float64).reshape(-1, 3)
    aligned = points @ np.asarray(scene.frame.matrix, dtype=np.float64).T
    out: list[float] = []
    for c in scene.objects:
        own = aligned[element == index[c.id]]
        own = own[np.all(np.isfinite(own), axis=1)]
        if len(own) == 0:
            continue
        lo = np.asarray(c.center) - 0.5 * np.asarray(c.size)
        hi = lo + np.asarray(c.size)
        for face in getattr(c, "faces_observed", ()):
            axis = "xyz".index(face[0])
            if face[1] == "-":
                out.append(abs(float(np.percentile(own[:, axis], FACE_PERCENTILE)) - lo[axis]))
            else:
                out.append(abs(hi[axis] - float(np.percentile(own[:, axis],
                                                              100 - FACE_PERCENTILE))))
    return np.asarray(out, dtype=np.float64)


#: Confidence bins of the reliability table.
RELIABILITY_BINS = (0.0, 0.2, 0.4, 0.6, 0.8, 1.0)


def reliability(confidence: Sequence[float], iou: Sequence[float],
                threshold: float = OBJECT_IOU_LOOSE) -> list[dict[str, float]]:
    """How often a cuboid of each confidence is a true object (IoU >= ``threshold``).

    Parameters
    ----------
    confidence, iou : one per cuboid, pooled over cases: its confidence and
        the IoU of its one-to-one assignment to a true object (0 if none)

    Returns
    -------
    list of dict
        Per bin of ``RELIABILITY_BINS`` (the last one closed): ``lo``, ``hi``,
        ``n``, ``mean_confidence`` and ``true_rate``; then one row ``lo`` 0,
        ``hi`` 1 for all, whose ``ece`` is the expected calibration error
        (the count-weighted mean of |true rate - mean confidence|).
    """
    c = np.asarray(confidence, dtype=np.float64)
    hit = np.asarray(iou, dtype=np.float64) >= threshold
    edges = np.asarray(RELIABILITY_BINS)
    which = np.clip(np.searchsorted(edges, c, side="right") - 1, 0, len(edges) - 2)
    rows: list[dict[str, float]] = []
    gap = 0.0
    for k in range(len(edges) - 1):
        sel = which == k
        n = int(sel.sum())
        mean_c = float(c[sel].mean()) if n else math.nan
        rate = float(hit[sel].mean()) if n else math.nan
        if n:
            gap += n * abs(rate - mean_c)
        rows.append({"lo": float(edges[k]), "hi": float(edges[k + 1]), "n": n,
                     "mean_confidence": mean_c, "true_rate": rate})
    rows.append({"lo": 0.0, "hi": 1.0, "n": len(c),
                 "mean_confidence": float(c.mean()) if len(c) else math.nan,
                 "true_rate": float(hit.mean()) if len(c) else math.nan,
                 "ece": gap / len(c) if len(c) else math.nan})
    return rows


def reliability_table(title: str, rows: Sequence[Mapping[str, float]]) -> str:
    """:func:`reliability`'s rows as a printed table."""
    lines = [title, f"{'confidence':>12} {'cuboids':>8} {'mean conf':>10} {'true rate':>10}"]
    for r in rows:
        label = "all" if "ece" in r else f"{r['lo']:.1f}-{r['hi']:.1f}"
        lines.append(f"{label:>12} {r['n']:>8d} {r['mean_confidence']:>10.3f} "
                     f"{r['true_rate']:>10.3f}")
    if rows and "ece" in rows[-1]:
        lines.append(f"expected calibration error {rows[-1]['ece']:.3f}")
    return "\n".join(lines)


# --------------------------------------------------------------------------- one case


def evaluate(rec: Any, truth: GroundTruth, kind: str) -> dict[str, Any]:
    """Every metric of one reconstruction against its truth.

    Parameters
    ----------
    rec : Reconstruction-shaped
    truth : GroundTruth
    kind : "cloud" (whole room: footprint IoU) or "depth" (walls: the visible ones)

    Returns
    -------
    dict
        Angles in degrees, lengths in centimetres, ratios in [0, 1]; NaN where
        a metric does not apply (no ceiling predicted) or cannot be computed
        (up is wrong, so heights and walls are not comparable).
    """
    scene = rec.scene
    fe = frame_errors(scene.frame.matrix, truth.aligned_from_input)
    out: dict[str, Any] = {
        "frame_deg": fe.frame_deg,
        "axes_deg": fe.axes_deg,
        "up_deg": fe.up_deg,
        "up_ok": fe.up_correct,
        "n_walls": len(scene.walls),
    }
    nan = float("nan")
    true_walls = [plain_wall(w) for w in truth.walls]
    candidates = wall_candidates(truth, kind)
    if fe.up_correct:
        out["floor_cm"] = 100 * abs(float(scene.floor.height) - truth.floor_height)
        ceiling = scene.ceiling
        out["ceiling_cm"] = (nan if ceiling is None
                             else 100 * abs(float(ceiling.height) - truth.ceiling_height))
        predicted = [wall_in_truth_frame(plain_wall(w), fe.snap) for w in scene.walls]
        match = match_walls(predicted, true_walls, candidates)
        out["wall_cm"] = 100 * match.offset_error_m
        out["wall_recall"] = match.recall
        out["walls_matched"] = len(match.pairs)
        out["walls_true"] = match.n_true
        out["spurious"] = match.spurious
        if kind == "cloud":
            fp = np.asarray(scene.footprint, dtype=np.float64).reshape(-1, 2)
            fp_true_frame = fp @ fe.snap[:2, :2]  # rows: (G.T @ p)^T = p^T @ G
            out["fp_iou"] = polygon_iou(fp_true_frame, truth.footprint)
        else:
            out["fp_iou"] = nan
    else:
        n_true = len(list(candidates))
        out.update(floor_cm=nan, ceiling_cm=nan, wall_cm=nan, wall_recall=0.0 if n_true else nan,
                   walls_matched=0, walls_true=n_true,
                   spurious=sum(1 for w in scene.walls if w.observed_fraction > 0),
                   fp_iou=0.0 if kind == "cloud" else nan)
    out.update(label_scores(rec.labels, truth.labels))
    out["residual_cm"] = 100 * plane_residuals_m(rec)
    # Objects: in the quarter-turn frame when up is right; otherwise the boxes are still
    # compared in the nearest cube-rotation frame (a wrong up already misses its targets).
    out.update(object_metrics(rec, truth, kind, fe.snap if fe.up_correct else fe.snap_axes))
    snap = fe.snap if fe.up_correct else None
    out.update(room_metrics(scene, truth, kind, snap))
    out.update(oblique_metrics(scene, truth, snap))
    out.update(_observation_metrics(scene, truth))
    return out


def _observation_metrics(scene: Any, truth: GroundTruth) -> dict[str, Any]:
    """What the scene says it observed, beside what the input holds."""
    return {
        "floor_observed_pred": bool(getattr(scene.floor, "observed", True)),
        "floor_visible_true": bool(truth.floor_visible),
        "ceiling_found": scene.ceiling is not None,
        "ceiling_true_fraction": float(truth.ceiling_observed_fraction),
        "up_confidence": float(getattr(scene.frame, "up_confidence", float("nan"))),
    }


def failed_metrics(truth: GroundTruth, kind: str, error: str) -> dict[str, Any]:
    """The metrics of a case whose reconstruction raised: every target misses."""
    nan = float("nan")
    n_true = len(wall_candidates(truth, kind))
    boxes, round_ = object_candidates(truth, kind)
    n_objects = len(boxes)
    return {
        "frame_deg": nan, "axes_deg": nan, "up_deg": nan, "up_ok": False, "n_walls": 0,
        "floor_cm": nan, "ceiling_cm": nan, "wall_cm": nan,
        "wall_recall": 0.0 if n_true else nan, "walls_matched": 0, "walls_true": n_true,
        "spurious": 0, "fp_iou": 0.0 if kind == "cloud" else nan,
        "f1_structure": 0.0, "f1_floor": 0.0, "f1_ceiling": nan, "f1_wall": 0.0,
        "residual_cm": nan,
        "obj_true": n_objects, "obj_pred": 0, "obj_iou": 0.0 if n_objects else nan,
        "obj_iou_sum": 0.0, "obj_hit25": 0, "obj_hit50": 0,
        "obj_recall25": 0.0 if n_objects else nan, "obj_recall50": 0.0 if n_objects else nan,
        "obj_pred_hit25": 0, "obj_precision25": nan,
        "obj_pred_confidence": [], "obj_pred_iou": [],
        "round_true": len(round_), "round_matched": 0, "round_iou": nan, "f1_object": 0.0,
        # rooms: NaN, as no scene says whether it would have had rooms
        "room_iou": nan, "rooms_true": len(tuple(truth.rooms) or (truth.footprint,)),
        "rooms_pred": 0,
        "oblique_true": len(truth.oblique_walls), "oblique_pred": 0, "oblique_matched": 0,
        "oblique_found": 0.0 if truth.oblique_walls else nan,
        "floor_observed_pred": False, "floor_visible_true": bool(truth.floor_visible),
        "ceiling_found": False, "ceiling_true_fraction": float(truth.ceiling_observed_fraction),
        "up_confidence": nan,
        "error": error,
    }


# --------------------------------------------------------------------------- summary


@dataclass(frozen=True, slots=True)
class Target:
    """An accuracy target: ``statistic`` of ``metric`` over cases compared with ``bound``."""

    label: str
    metric: str
    statistic: str  # "median", "worst", "all", "pooled", "total"
    bound: float
    higher_is_better: bool = False
    kinds: tuple[str, ...] = ("cloud", "depth")

    def describe(self) -> str:
        if self.statistic == "all":
            return "every case"
        op = ">=" if self.higher_is_better else "<="
        if self.statistic == "total":
            return f"total == {self.bound:g}"
        return f"{self.statistic} {op} {self.bound:g}"


TARGETS: tuple[Target, ...] = (
    Target("frame error deg", "frame_deg", "median", 0.05),
    Target("frame error deg", "frame_deg", "worst", 0.3),
    Target("up correct", "up_ok", "all", 1.0, higher_is_better=True),
    Target("floor error cm", "floor_cm", "median", 0.5),
    Target("wall offset cm", "wall_cm", "median", 1.0),
    Target("wall recall", "wall_recall", "pooled", 0.98, higher_is_better=True),
    Target("spurious walls", "spurious", "total", 0.0),
    Target("footprint IoU", "fp_iou", "median", 0.97, higher_is_better=True, kinds=("cloud",)),
    Target("structure F1", "f1_structure", "median", 0.98, higher_is_better=True),
    Target("object mean IoU", "obj_iou", "pooled", 0.80, higher_is_better=True,
           kinds=("cloud",)),
    Target("object mean IoU", "obj_iou", "pooled", 0.55, higher_is_better=True,
           kinds=("depth",)),
    Target("object P@.25", "obj_precision25", "pooled", 0.8, higher_is_better=True),
    Target("object F1", "f1_object", "median", 0.9, higher_is_better=True),
)

#: Summary values shown beside the targets, without one of their own.
REPORTED: tuple[Target, ...] = (
    Target("object R@.25", "obj_recall25", "pooled", math.nan, higher_is_better=True),
    Target("object R@.5", "obj_recall50", "pooled", math.nan, higher_is_better=True),
)

#: Pooled statistics: metric -> (numerator, denominator) counts summed over cases.
#: Object mean IoU pools every counted true object of every case.
POOLED: dict[str, tuple[str, str]] = {
    "wall_recall": ("walls_matched", "walls_true"),
    "obj_iou": ("obj_iou_sum", "obj_true"),
    "obj_recall25": ("obj_hit25", "obj_true"),
    "obj_recall50": ("obj_hit50", "obj_true"),
    "obj_precision25": ("obj_pred_hit25", "obj_pred"),
}

#: Metrics whose NaN means "the method failed here" (counted as worst), not "not applicable".
_FAILURE_IF_NAN = {"frame_deg": math.inf, "axes_deg": math.inf, "up_deg": math.inf,
                   "floor_cm": math.inf, "fp_iou": 0.0, "f1_structure": 0.0}


def statistic(rows: Sequence[Mapping[str, Any]], metric: str, how: str,
              higher_is_better: bool = False) -> float:
    """One summary value over cases; NaNs of failures count as the worst value."""
    if how == "pooled":  # e.g. wall recall over every true wall of every case
        if metric not in POOLED:
            raise ValueError(f"no pooled form of {metric!r}; known: {', '.join(POOLED)}")
        numerator, denominator = POOLED[metric]
        total = sum(float(r.get(denominator, 0)) for r in rows)
        hits = sum(float(r.get(numerator, 0)) for r in rows)
        return hits / total if total else float("nan")
    values = np.array([float(r.get(metric, math.nan)) for r in rows], dtype=np.float64)
    if metric in _FAILURE_IF_NAN:
        values = np.where(np.isnan(values), _FAILURE_IF_NAN[metric], values)
    values = values[~np.isnan(values)]
    if len(values) == 0:
        return float("nan")
    if how == "median":
        return float(np.median(values))
    if how == "worst":
        return float(values.min() if higher_is_better else values.max())
    if how == "all":
        return float(values.min())
    if how == "total":
        return float(values.sum())
    raise ValueError(f"unknown statistic {how!r}; known: median, worst, all, pooled, total")


def passes(target: Target, value: float) -> bool:
    """Whether a summary value meets its target (NaN never does)."""
    if math.isnan(value):
        return False
    if target.statistic == "total":
        return value == target.bound
    return value >= target.bound if target.higher_is_better else value <= target.bound


def summarise(rows: Sequence[Mapping[str, Any]], kind: str) -> list[dict[str, Any]]:
    """Check every target that applies to ``kind`` on the per-case metric rows.

    The rows of ``REPORTED`` follow the targets, with ``"pass": None``.
    """
    out = []
    for t in TARGETS:
        if kind not in t.kinds:
            continue
        value = statistic(rows, t.metric, t.statistic, t.higher_is_better)
        out.append({"target": t.label, "rule": t.describe(), "metric": t.metric,
                    "statistic": t.statistic, "value": value, "pass": passes(t, value)})
    for t in REPORTED:  # no target: "pass" is None
        if kind not in t.kinds:
            continue
        value = statistic(rows, t.metric, t.statistic, t.higher_is_better)
        out.append({"target": t.label, "rule": f"{t.statistic} (no target)", "metric": t.metric,
                    "statistic": t.statistic, "value": value, "pass": None})
    return out


# ----------------------------------------------------------------- the truth as an estimate


def input_points(data: PointCloud | DepthFrame) -> FloatArray:
    """Input-frame positions of every sample: (N, 3) or (H, W, 3) float64, metres."""
    if isinstance(data, DepthFrame):
        return backproject(data.depth_m, data.intrinsics)
    return np.asarray(data.points_input, dtype=np.float64)


def _vec3(v: Iterable[float]) -> tuple[float, float, float]:
    x, y, z = (float(c) for c in v)
    return (x, y, z)


def truth_as_reconstruction(truth: GroundTruth, data: PointCloud | DepthFrame) -> Reconstruction:
    """The ground truth dressed as a ``Reconstruction``: the perfect prediction."""
    r = truth.aligned_from_input
    rows = (_vec3(r[0]), _vec3(r[1]), _vec3(r[2]))
    is_depth = isinstance(data, DepthFrame)
    walls = tuple(
        Wall(f"wall_{i}", w.axis, w.offset, w.inward, w.start, w.end,
             1.0 if i in truth.visible_walls else 0.0)
        for i, w in enumerate(truth.walls)
    )
    objects = tuple(
        Cuboid(id=f"object_{j}", center=o.center, size=o.size,
               label="clutter" if o.kind == "round" else "object")
        for j, o in enumerate(truth.objects)
    )
    scene = Scene(
        input=InputInfo("depth" if is_depth else "points", truth.n_samples,
                        int(np.count_nonzero(truth.labels)),
                        data.shape if isinstance(data, DepthFrame) else None),
        frame=ManhattanFrame(rows, 1.0, True, 1.0, "px" if is_depth else "m"),
        floor=Floor(truth.floor_height, 1.0, 0.0),
        ceiling=Ceiling(truth.ceiling_height, True, 0.0),
        walls=walls,
        footprint=truth.footprint,
        objects=objects,
    )
    return Reconstruction(scene, truth.labels, truth.element_index, input_points(data))


# --------------------------------------------------------------------------- posed sequences


def footprint_iou(scene: Any, truth: GroundTruth, snap: FloatArray | None) -> float:
    """IoU of ``scene.footprint`` (the estimate's aligned frame) with the truth's footprint.

    ``snap`` is the quarter turn ``G`` of :func:`frame_errors` (``p_est = G @ p_true``),
    None when up is wrong (the IoU is then 0). The rule ``evaluate`` applies to clouds,
    for inputs whose footprint is not scored there (a depth frame against its room).
    """
    if snap is None:
        return 0.0
    fp = np.asarray(scene.footprint, dtype=np.float64).reshape(-1, 2)
    return polygon_iou(fp @ snap[:2, :2], truth.footprint)


def object_f1_25(metrics: Mapping[str, Any], suffix: str = "") -> float:
    """F1 at IoU 0.25 of one case from ``object_metrics``' counts (NaN without true objects)."""
    true = float(metrics.get(f"obj_true{suffix}") or 0)
    pred = float(metrics.get(f"obj_pred{suffix}") or 0)
    if not true:
        return float("nan")
    recall = float(metrics.get(f"obj_hit25{suffix}") or 0) / true
    precision = float(metrics.get(f"obj_pred_hit25{suffix}") or 0) / pred if pred else 0.0
    return 2 * recall * precision / (recall + precision) if recall + precision > 0 else 0.0


@dataclass(frozen=True, slots=True)
class _ScoredView:
    """A scene with the per-sample labels to score it by (``evaluate``'s ``rec``)."""

    scene: Any
    labels: NDArray[np.integer]
    element_index: NDArray[np.integer] | None = None
    points_input: FloatArray | None = None


#: Object metrics kept, with the suffix ``_all``, when every object of the room counts.
_ROOM_OBJECT_KEYS = ("obj_true", "obj_pred", "obj_iou", "obj_iou_sum", "obj_hit25",
                     "obj_pred_hit25")


def _room_objects(rec: Any, truth: GroundTruth, snap: FloatArray) -> dict[str, Any]:
    """``object_metrics`` with every box and item of the room counted (``_all`` keys)."""
    m = object_metrics(rec, truth, "cloud", snap)
    out = {f"{k}_all": m[k] for k in _ROOM_OBJECT_KEYS}
    out["obj_f1_25_all"] = object_f1_25(out, "_all")
    return out


def _wall_recall_all(scene: Any, truth: GroundTruth, snap: FloatArray | None) -> float:
    """Recall of every true wall ``MIN_CANDIDATE_WALL_M`` or longer (0 when not comparable)."""
    every = wall_candidates(truth, "cloud")
    if not every:
        return float("nan")
    if snap is None:
        return 0.0
    predicted = [wall_in_truth_frame(plain_wall(w), snap) for w in scene.walls]
    return match_walls(predicted, [plain_wall(w) for w in truth.walls], every).recall


def evaluate_frame_of_sequence(rec: Any, truth: GroundTruth) -> dict[str, Any]:
    """A depth frame of a sequence reconstructed alone, against its own truth.

    ``evaluate(rec, truth, "depth")`` (walls and objects: those the frame
    sees), plus, against the whole room as for the fused map, ``fp_iou``
    (its footprint against the room's), ``wall_recall_all`` and the ``_all``
    object metrics (every object of the room counts); and ``obj_f1_25``.
    """
    out = evaluate(rec, truth, "depth")
    fe = frame_errors(rec.scene.frame.matrix, truth.aligned_from_input)
    snap = fe.snap if fe.up_correct else None
    out["fp_iou"] = footprint_iou(rec.scene, truth, snap)
    out["wall_recall_all"] = _wall_recall_all(rec.scene, truth, snap)
    out["n_objects"] = len(rec.scene.objects)
    out["obj_f1_25"] = object_f1_25(out)
    out.update(_room_objects(rec, truth, fe.snap if fe.up_correct else fe.snap_axes))
    return out


def evaluate_sequence(fused: Any, truth: Any) -> dict[str, Any]:
    """A fused map of a posed sequence against the room's truth.

    Parameters
    ----------
    fused : SequenceReconstruction-shaped
        ``fused.reconstruction`` (a Reconstruction whose input frame is the
        world of the poses: ``scene.frame.matrix`` is aligned-from-world),
        ``fused.frame_labels`` (frame name -> (H, W) labels).
    truth : core.synthetic.SequenceTruth

    Returns
    -------
    dict
        ``evaluate``'s metrics of the fused scene against ``truth.in_world()``
        (the room in the contract's aligned frame of a world input, so the
        frames are matched as for any input: a quarter turn about up): frame,
        floor and wall errors; wall recall over the walls some frame sees;
        labels scored on every frame's pixels (``frame_labels`` joined in
        frame order; a frame without labels counts as unlabelled); objects
        seen by the frames (``OBJECT_MIN_SAMPLES`` of them in all). Plus
        ``fp_iou`` against the whole footprint, ``residual_cm`` on the fused
        points, ``obj_f1_25``, the ``_all`` object metrics (every object of
        the room) and ``wall_recall_all`` (every wall ``MIN_CANDIDATE_WALL_M``
        or longer).
    """
    world = truth.in_world()
    rec = fused.reconstruction
    shapes = [f.labels.shape for f in truth.frames]
    labels = np.concatenate([
        np.asarray(fused.frame_labels.get(name, np.zeros(shape, np.uint8))).reshape(-1)
        for name, shape in zip(truth.names, shapes, strict=True)])
    view = _ScoredView(rec.scene, labels)
    out = evaluate(view, world, "depth")
    fe = frame_errors(rec.scene.frame.matrix, world.aligned_from_input)
    snap = fe.snap if fe.up_correct else None
    out["fp_iou"] = footprint_iou(rec.scene, world, snap)
    out["residual_cm"] = 100 * plane_residuals_m(rec)
    out["obj_f1_25"] = object_f1_25(out)
    out.update(_room_objects(view, world, fe.snap if fe.up_correct else fe.snap_axes))
    out["wall_recall_all"] = _wall_recall_all(rec.scene, world, snap)
    out["n_objects"] = len(rec.scene.objects)
    return out
