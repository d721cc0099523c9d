"""The Manhattan pipeline end to end (METHOD.md steps 1-10).

``reconstruct`` turns a depth frame or a point cloud into a ``Reconstruction``:
the contract's scene plus one label per input sample.
"""

from __future__ import annotations

import logging
import math
import time
from collections.abc import Callable, Iterator
from contextlib import contextmanager
from dataclasses import dataclass, replace

import numpy as np
from numpy.typing import NDArray
from scipy import ndimage

from manhattan_mesh.core.camera import fit_pinhole
from manhattan_mesh.core.errors import InvalidInput, ReconstructionFailed
from manhattan_mesh.core.inputs import DepthFrame, InputData, PointCloud, up_vector
from manhattan_mesh.core.params import Parameters
from manhattan_mesh.core.pipeline.evidence import ViewEvidence
from manhattan_mesh.core.pipeline.frame import (
    UpDecision,
    axis_inliers,
    candidate_frames,
    canonical_horizontal,
    decide_up,
    refine_with_normals,
    refine_with_planes,
    triad_support,
    validate_frame,
    with_up,
)
from manhattan_mesh.core.pipeline.objects import RoomBounds, find_objects
from manhattan_mesh.core.pipeline.planes import PlaneHypothesis, hypothesis_planes
from manhattan_mesh.core.pipeline.preprocess import Samples, auto_step, prepare_cloud, prepare_depth
from manhattan_mesh.core.pipeline.structure import (
    WALL_RASTER,
    FloorInference,
    Footprint,
    ObliqueLine,
    WallLine,
    behind_walls,
    build_footprint,
    close_doorways,
    find_ceiling,
    find_floor,
    find_oblique_walls,
    find_walls,
    infer_floor,
    seen_through,
    split_rooms,
)
from manhattan_mesh.core.scene import (
    LABEL_CEILING,
    LABEL_CLUTTER,
    LABEL_FLOOR,
    LABEL_OBJECT,
    LABEL_OUTLIER,
    LABEL_UNUSED,
    LABEL_WALL,
    Ceiling,
    Cuboid,
    Floor,
    InputInfo,
    ManhattanFrame,
    ObliqueWall,
    Reconstruction,
    RoomOutline,
    Scene,
    Wall,
)

log = logging.getLogger(__name__)

Progress = Callable[[str, float], None]

#: Angle within which a full-resolution sample's normal must agree with a
#: structure plane to be labelled as it (looser than the frame's: labels
#: see every sample, edges included).
LABEL_NORMAL_DEG = 35.0
#: What stands on the floor below this height covers floor (m); above it only
#: level surfaces do (a wardrobe's top), not what a scan saw through an opening.
STANDING_HEIGHT = 1.2
#: Points taken along each camera ray as free-space evidence of the floor plan.
RAY_EVIDENCE_STEPS = 20
#: Samples with no normal may join a plane only this close to it, in units of
#: their tolerance.
NO_NORMAL_FACTOR = 0.5


@dataclass(frozen=True, slots=True)
class FrameResult:
    aligned_from_input: NDArray[np.float64]
    agreement: float
    validated: bool
    up: UpDecision
    planes: list[list[PlaneHypothesis]]


class _Timer:
    def __init__(self, progress: Progress | None) -> None:
        self.timings: dict[str, float] = {}
        self.progress = progress

    @contextmanager
    def stage(self, name: str, fraction: float) -> Iterator[None]:
        if self.progress is not None:
            self.progress(name, fraction)
        start = time.perf_counter()
        try:
            yield
        finally:
            elapsed = (time.perf_counter() - start) * 1000.0
            self.timings[name] = self.timings.get(name, 0.0) + elapsed
            log.debug("stage %s took %.1f ms", name, elapsed)


def _plane_tolerance(samples: Samples, params: Parameters) -> float:
    """Inlier half-width for sample planes: base tolerance plus 2 sigma of typical noise."""
    if samples.kind == "depth":
        sigma = params.depth_noise_base + params.depth_noise_quadratic * (
            np.percentile(samples.points_input[:, 2], 75) - 0.4
        ) ** 2
        return float(params.plane_tolerance + 2.0 * sigma)
    # Clouds: the noise measured in the scan (``preprocess.cloud_noise``).
    return float(params.plane_tolerance + 2.0 * np.median(samples.sigma))


def _planes(
    r: NDArray[np.float64], samples: Samples, params: Parameters, tolerance: float
) -> list[list[PlaneHypothesis]]:
    # Only reliable normals make planes: scattered outliers and noise do not.
    return hypothesis_planes(
        samples.points_input @ r.T,
        samples.normals_input @ r.T,
        np.where(samples.planar, samples.weights, 0.0),
        inlier_angle_deg=params.axis_inlier_angle_deg,
        bandwidth=max(params.plane_bandwidth, tolerance / 2),
        tolerance=tolerance,
        min_support=params.min_plane_area * 0.25,
    )


#: Priors for an axis the scene leaves free: a camera's up (its -y), a cloud's +z.
UP_CAM = np.array([0.0, -1.0, 0.0])
UP_INPUT = np.array([0.0, 0.0, 1.0])
#: An axis with less than this share of the normals is not seen in the scene.
MIN_AXIS_SHARE = 0.02


def _settle_free_axes(
    aligned_from_input: NDArray[np.float64],
    normals: NDArray[np.float64],
    weights: NDArray[np.float64],
    angle_deg: float,
    prior_up: NDArray[np.float64],
) -> NDArray[np.float64]:
    """Turn the axes the scene does not determine toward the prior up.

    A view of one flat wall fixes one axis (its normal); the rotation about
    it is then arbitrary. When exactly one axis holds almost all the
    normals, the other two are turned about it so that one of them lies as
    close as it can to ``prior_up`` (input frame), the camera's or the
    cloud's usual up, which the up decision then weighs like any prior.
    """
    label = axis_inliers(aligned_from_input, normals, angle_deg)
    share = np.array([weights[label == k].sum() for k in range(3)]) / max(weights.sum(), 1e-12)
    seen = share >= MIN_AXIS_SHARE
    if int(seen.sum()) != 1:
        return aligned_from_input
    fixed = aligned_from_input[int(np.argmax(seen))]
    up = prior_up - (prior_up @ fixed) * fixed
    if np.linalg.norm(up) < 1e-6:
        return aligned_from_input
    up /= np.linalg.norm(up)
    return np.stack([fixed, np.cross(up, fixed), up])


def estimate_frame(
    samples: Samples,
    params: Parameters,
    rng: np.random.Generator,
    gravity: NDArray[np.float64] | None,
    evidence: ViewEvidence | None = None,
) -> FrameResult:
    """Steps 5-8: candidates, choice, refinement, validation, up, plane refinement.

    With ``evidence`` (a fused map) its cameras' up weighs in the up
    decision, and a frame it already has is refined instead of searched for.
    """
    usable = samples.planar & np.isfinite(samples.normals_input[:, 0])
    index = np.flatnonzero(usable)
    if len(index) < 50:
        raise ReconstructionFailed(
            f"only {len(index)} samples have a reliable normal; expected at least 50 "
            "planar samples to find the Manhattan frame"
        )
    if len(index) > params.max_points_for_frame:
        index = np.sort(rng.choice(index, params.max_points_for_frame, replace=False))
    normals = samples.normals_input[index]
    weights = samples.weights[index]
    points = samples.points_input[index]
    if evidence is not None and evidence.initial_frame is not None:
        candidates = [np.asarray(evidence.initial_frame, dtype=np.float64)]
    else:
        candidates = candidate_frames(normals, weights, rng, use_em=samples.kind == "depth")
    supports = [
        triad_support(c, normals, weights, params.axis_inlier_angle_deg) for c in candidates
    ]
    r = candidates[int(np.argmax(supports))]
    r = refine_with_normals(
        r, normals, weights,
        (params.axis_inlier_angle_deg, 0.5 * (params.axis_inlier_angle_deg
                                              + params.refine_inlier_angle_deg),
         params.refine_inlier_angle_deg),
    )
    r = _settle_free_axes(r, normals, weights, params.axis_inlier_angle_deg,
                          UP_CAM if samples.kind == "depth" else UP_INPUT)
    agreement, n_patches = validate_frame(r, points, normals, params, rng)
    validated = n_patches > 0 and agreement >= params.validation_min_agreement

    tolerance = _plane_tolerance(samples, params)
    planes = _planes(r, samples, params, tolerance)
    up = decide_up(
        r, samples.points_input, samples.weights, planes,
        kind=samples.kind, gravity=gravity, min_support=params.min_plane_area,
        normals=samples.normals_input, planar=samples.planar,
        cameras_up=None if evidence is None else evidence.cameras_up[None, :],
        coverage=1.0 if evidence is None else evidence.coverage,
    )
    r = canonical_horizontal(with_up(r, up))
    # A map's frame refined from the last one moves little: one pass of the planes.
    refining = evidence is not None and evidence.initial_frame is not None
    for _ in range(1 if refining else 2):
        planes = _planes(r, samples, params, tolerance)
        r = refine_with_planes(
            r, samples.points_input, samples.normals_input, planes,
            params.refine_inlier_angle_deg, samples.sigma,
        )
    planes = _planes(r, samples, params, tolerance)
    return FrameResult(r, agreement, validated, up, planes)


#: How many robust sigmas of the floor's own scatter its label reaches above it,
#: and at least how far (m); the scatter needs this many samples below the floor.
FLOOR_SIGMAS = 2.5
MIN_FLOOR_REACH = 0.005
MIN_SCATTER_SAMPLES = 200


def rotate(points: NDArray[np.float64], r: NDArray[np.float64]) -> NDArray[np.float64]:
    """``points @ r.T`` for (N, 3) points and a (3, 3) rotation, as a C-ordered array.

    numpy's matmul of an (N, 3) array by a 3x3 one is several times slower
    than the product of the transposes; the result is the same to the last
    bit or two.
    """
    return np.ascontiguousarray((r @ points.T).T)


@dataclass(frozen=True, slots=True)
class _Aligned:
    """Every valid sample's position and normal in the aligned frame, computed once."""

    points: NDArray[np.float64]  # (K, 3), aligned frame, m
    normals: NDArray[np.float64]  # (K, 3), aligned frame, unit or NaN

    @classmethod
    def of(cls, samples: Samples, r: NDArray[np.float64]) -> _Aligned:
        """The full-resolution samples rotated by ``r`` (aligned_from_input)."""
        return cls(rotate(samples.full_points_input, r), rotate(samples.full_normals_input, r))


def _label_samples(
    samples: Samples,
    full: _Aligned,
    floor: Floor,
    ceiling: Ceiling | None,
    walls: tuple[Wall, ...],
    footprint: Footprint,
    params: Parameters,
    oblique_walls: tuple[ObliqueWall, ...] = (),
    floor_scatter: bool = False,
) -> tuple[NDArray[np.uint8], NDArray[np.int32]]:
    """Label every valid sample (contract codes) and the element it belongs to.

    With ``floor_scatter`` (a cloud, whose noise is alike everywhere) the
    floor's band reaches above the floor only as far as its own scatter
    does, measured below it, where nothing else lies (``FLOOR_SIGMAS``
    robust sigmas): the base of a chair 1-2 cm above a floor scanned to
    half a centimetre is not floor.
    """
    aligned, normals = full.points, full.normals
    has_normal = np.isfinite(normals[:, 0])
    tol = params.plane_tolerance + 3.0 * samples.full_sigma
    cos_label = np.cos(np.radians(LABEL_NORMAL_DEG))
    n_valid = len(aligned)
    best_dist = np.full(n_valid, np.inf)
    labels = np.full(n_valid, LABEL_CLUTTER, dtype=np.uint8)
    element = np.full(n_valid, -1, dtype=np.int32)
    inside = footprint.contains(aligned[:, :2], margin=params.outlier_margin)

    # Per axis, once: whether a sample's normal faces along it (no normal: False).
    facing = [np.abs(np.nan_to_num(normals[:, axis])) >= cos_label for axis in range(3)]
    near_without_normal = tol * NO_NORMAL_FACTOR
    # Contiguous coordinate columns: every wall reads two of them.
    columns = [np.ascontiguousarray(aligned[:, axis]) for axis in range(3)]

    def claim(dist: NDArray[np.float64], axis: int, mask: NDArray[np.bool_], code: int,
              index: int) -> None:
        agrees = np.where(has_normal, facing[axis], dist <= near_without_normal)
        hit = mask & agrees & (dist <= tol) & (dist < best_dist)
        best_dist[hit] = dist[hit]
        labels[hit] = code
        element[hit] = index

    z = columns[2]
    floor_mask = inside
    if floor_scatter:
        below = inside & (z < floor.height) & (z >= floor.height - tol)
        if below.sum() >= MIN_SCATTER_SAMPLES:
            # Half-normal below the plane: sigma = 1.4826 * median |residual|.
            sigma = 1.4826 * float(np.median(floor.height - z[below]))
            reach = max(FLOOR_SIGMAS * sigma, MIN_FLOOR_REACH)
            floor_mask = inside & (z - floor.height <= reach)
    claim(np.abs(z - floor.height), 2, floor_mask, LABEL_FLOOR, 0)
    top = ceiling.height if ceiling is not None else float(np.percentile(z, 99.5))
    next_index = 1
    if ceiling is not None:
        claim(np.abs(z - ceiling.height), 2, inside, LABEL_CEILING, 1)
        next_index = 2
    in_height = (z >= floor.height - params.outlier_margin) & (z <= top + params.outlier_margin)
    for k, wall in enumerate(walls):
        axis = wall.axis_index
        t = columns[1 - axis]
        margin = params.outlier_margin
        in_span = (t >= wall.start - margin) & (t <= wall.end + margin)
        claim(np.abs(columns[axis] - wall.offset), axis, in_span & in_height, LABEL_WALL,
              next_index + k)
    for k, wall in enumerate(walls):
        layer = _wall_layer(columns, facing[wall.axis_index], labels == LABEL_CLUTTER, wall,
                            floor.height, top, tol)
        labels[layer] = LABEL_WALL
        element[layer] = next_index + k
    next_index += len(walls)
    for k, oblique in enumerate(oblique_walls):
        normal = np.asarray(oblique.normal)
        start = np.asarray(oblique.start)
        unit = (np.asarray(oblique.end) - start) / oblique.length
        t = (aligned[:, :2] - start) @ unit
        dist = np.abs(aligned[:, :2] @ normal - oblique.offset)
        agrees = np.where(has_normal, np.abs(np.nan_to_num(normals[:, :2]) @ normal) >= cos_label,
                          dist <= tol * NO_NORMAL_FACTOR)
        margin = params.outlier_margin
        hit = ((t >= -margin) & (t <= oblique.length + margin) & (z >= floor.height - margin)
               & (z <= top + margin) & agrees & (dist <= tol) & (dist < best_dist))
        best_dist[hit] = dist[hit]
        labels[hit] = LABEL_WALL
        element[hit] = next_index + k
    unclaimed = labels == LABEL_CLUTTER
    outside = ~footprint.contains(aligned[:, :2], margin=params.outlier_margin + tol.mean())
    below = z < floor.height - np.maximum(params.outlier_margin, tol)
    above = (
        z > ceiling.height + np.maximum(params.outlier_margin, tol)
        if ceiling is not None
        else np.zeros(n_valid, dtype=bool)
    )
    labels[unclaimed & (outside | below | above)] = LABEL_OUTLIER
    return labels, element


#: A wall's surface may stand off its plane by this much, m: a dado, a window
#: recess, a misregistered pass of the scan, a fused mesh that bends.
LAYER_DEPTH = 0.15
#: Raster cell of a wall's layers (along the wall, height), m; least area of a
#: layer, m^2; a layer reaches the floor or the top within this, m, or runs along
#: this share of the wall.
LAYER_CELL = 0.1
MIN_LAYER_AREA = 0.5
#: Patches of a layer this many cells apart are joined.
LAYER_JOIN = 2
LAYER_REACH = 0.25
LAYER_SPAN = 0.6


def _wall_layer(
    columns: list[NDArray[np.float64]],
    facing: NDArray[np.bool_],
    free: NDArray[np.bool_],
    wall: Wall,
    floor_z: float,
    top_z: float,
    tol: NDArray[np.float64],
) -> NDArray[np.bool_]:
    """Samples of a wall's surface that stand off its plane (real walls are not flat).

    Samples facing along the wall's axis within ``LAYER_DEPTH`` of its plane
    (beyond its tolerance), unclaimed so far, are rasterised over the wall
    (along it, height); a connected sheet of them of at least
    ``MIN_LAYER_AREA`` that reaches the floor or the top, or runs along most
    of the wall, is part of the wall's surface: the lower panel of a wall, a
    window's recess, a bent or misregistered scan of it. A picture or a
    cabinet front does none of these (and a cabinet stands further off).
    """
    axis = wall.axis_index
    t, z = columns[1 - axis], columns[2]
    d = np.abs(columns[axis] - wall.offset)
    candidate = (free & facing & (d > tol) & (d <= LAYER_DEPTH)
                 & (t >= wall.start) & (t <= wall.end) & (z >= floor_z) & (z <= top_z))
    index = np.flatnonzero(candidate)
    out = np.zeros(len(z), dtype=bool)
    if len(index) < 10:
        return out
    it = ((t[index] - wall.start) / LAYER_CELL).astype(np.int64)
    iz = ((z[index] - floor_z) / LAYER_CELL).astype(np.int64)
    grid = np.zeros((int(it.max()) + 1, int(iz.max()) + 1), dtype=bool)
    grid[it, iz] = True
    # Patches seen between the things standing before the wall are one layer.
    joined = ndimage.binary_dilation(grid, iterations=LAYER_JOIN)
    labelled, count = ndimage.label(joined, structure=np.ones((3, 3), dtype=bool))
    if count == 0:
        return out
    of_sample = labelled[it, iz]
    cells = np.bincount(labelled[grid], minlength=count + 1)[1:]
    z_lo = ndimage.minimum(z[index], of_sample, index=np.arange(1, count + 1))
    z_hi = ndimage.maximum(z[index], of_sample, index=np.arange(1, count + 1))
    t_lo = ndimage.minimum(t[index], of_sample, index=np.arange(1, count + 1))
    t_hi = ndimage.maximum(t[index], of_sample, index=np.arange(1, count + 1))
    reaches = ((np.asarray(z_lo) <= floor_z + LAYER_REACH)
               | (np.asarray(z_hi) >= top_z - LAYER_REACH))
    spans = np.asarray(t_hi) - np.asarray(t_lo) >= LAYER_SPAN * wall.length
    keep = (cells * LAYER_CELL**2 >= MIN_LAYER_AREA) & (reaches | spans)
    out[index[keep[of_sample - 1]]] = True
    return out


def _wall_values(
    footprint: Footprint,
    lines: list[WallLine],
    aligned: NDArray[np.float64],
    normals_aligned: NDArray[np.float64],
    floor_z: float,
    top_z: float,
    params: Parameters,
) -> tuple[Wall, ...]:
    """One wall per footprint edge, with its observed fraction and residual."""
    polygon = footprint.polygon
    cos_in = np.cos(np.radians(params.axis_inlier_angle_deg))
    walls: list[Wall] = []
    n = len(polygon)
    for k in range(n):
        (x0, y0), (x1, y1) = polygon[k], polygon[(k + 1) % n]
        if x0 == x1:
            axis, offset, start, end = 0, x0, min(y0, y1), max(y0, y1)
            inward = -1 if y1 > y0 else 1
        else:
            axis, offset, start, end = 1, y0, min(x0, x1), max(x0, x1)
            inward = 1 if x1 > x0 else -1
        line = next(
            (w for w in lines if w.axis == axis and abs(w.offset - offset) < 1e-9), None
        )
        observed = 0.0
        residual: float | None = None
        if line is not None:
            t = aligned[:, 1 - axis]
            d = aligned[:, axis] - offset
            sel = (
                (np.abs(d) <= line.tolerance)
                & (np.abs(normals_aligned[:, axis]) >= cos_in)
                & (t >= start)
                & (t <= end)
                & (aligned[:, 2] >= floor_z)
                & (aligned[:, 2] <= top_z)
            )
            if sel.any():
                nt = max(1, math.ceil((end - start) / WALL_RASTER))
                nz = max(1, math.ceil((top_z - floor_z) / WALL_RASTER))
                it = np.clip(((t[sel] - start) / WALL_RASTER).astype(np.int64), 0, nt - 1)
                iz = np.clip(((aligned[sel, 2] - floor_z) / WALL_RASTER).astype(np.int64), 0,
                             nz - 1)
                observed = float(len(np.unique(it * nz + iz))) / (nt * nz)
                residual = float(np.median(np.abs(d[sel])))
        walls.append(
            Wall(f"wall_{k}", "x" if axis == 0 else "y", float(offset), inward, float(start),
                 float(end), round(observed, 4), residual)
        )
    return tuple(walls)


@dataclass(frozen=True, slots=True)
class Structure:
    """Floor, ceiling, walls and footprint, and the notes for the user."""

    floor: Floor
    ceiling: Ceiling | None
    walls: tuple[Wall, ...]
    footprint: Footprint
    warnings: tuple[str, ...] = ()
    rooms: tuple[RoomOutline, ...] = ()
    oblique_walls: tuple[ObliqueWall, ...] = ()


#: Free space counts for the floor plan between these heights above the
#: floor and below the top, m (under a table is not seen through from above).
FREE_EVIDENCE_BAND = (0.1, 0.1)


def _free_evidence(evidence: ViewEvidence, r: NDArray[np.float64], floor_z: float,
                   top_z: float, lines: list[WallLine], resolution: float
                   ) -> NDArray[np.float64]:
    """Aligned (x, y) of the space a fused map's rays crossed inside the room.

    Each free voxel inside the walls, between the floor and the top, gives
    points on the plan's grid over its square (``resolution`` apart), so that
    it covers its area as floor samples would.
    """
    centres = evidence.free_points(r)
    z = centres[:, 2]
    keep = (z > floor_z + FREE_EVIDENCE_BAND[0]) & (z < top_z - FREE_EVIDENCE_BAND[1])
    xy = np.unique(np.round(centres[keep, :2] / evidence.free_cell).astype(np.int64), axis=0)
    centres_xy = xy.astype(np.float64) * evidence.free_cell
    n = max(1, round(evidence.free_cell / resolution))
    steps = (np.arange(n) + 0.5) / n - 0.5
    grid = np.stack(np.meshgrid(steps, steps, indexing="ij"), axis=-1).reshape(-1, 2)
    points = (centres_xy[:, None, :] + grid[None, :, :] * evidence.free_cell).reshape(-1, 2)
    return points[~behind_walls(points, lines)]


def _structure(samples: Samples, frame: FrameResult, params: Parameters,
               views: ViewEvidence | None = None) -> Structure:
    r = frame.aligned_from_input
    aligned = rotate(samples.points_input, r)
    normals = rotate(samples.normals_input, r)
    z = aligned[:, 2]
    notes: list[str] = []
    cos_in = np.cos(np.radians(params.axis_inlier_angle_deg))
    tolerance = _plane_tolerance(samples, params)
    floor_plane = find_floor(frame.planes[2], z, samples.weights, params)
    # A depth camera sits at the origin of the input frame, so of the aligned one.
    viewpoint = (0.0, 0.0) if samples.kind == "depth" else None
    # The top of what was seen; scattered samples (outliers) are not surfaces.
    provisional_top = float(np.percentile(z[samples.planar] if samples.planar.any() else z, 99.5))
    if floor_plane is not None:
        floor_z, floor_tolerance = floor_plane.offset, floor_plane.tolerance
    else:
        # No floor in view: walls and things stand on a floor below them all.
        floor_z, floor_tolerance = float(np.percentile(z, 0.5)), tolerance
    seen_from = None if views is None else rotate(views.seen_from(samples.points_input), r)
    free_at = None if views is None else (lambda points: views.free_at(points, r))
    lines = find_walls(
        frame.planes, aligned, normals, samples.weights, floor_z, provisional_top, params,
        viewpoint, samples.planar, samples.at_border, seen_from, free_at,
    )
    inferred_from: FloorInference | None = None
    if floor_plane is None:
        on_walls = np.zeros(len(z), dtype=bool)
        for line in lines:
            on_walls |= (np.abs(aligned[:, line.axis] - line.offset) <= line.tolerance) & (
                line.covers(aligned[:, 1 - line.axis])
            )
        floor_z, inferred_from = infer_floor(
            z, on_walls, samples.at_border, samples.full_points_input @ r[2])
        what = {"walls": "the bottoms of the walls",
                "objects": "the bottoms of the things standing in it",
                "samples": "the lowest samples, cut by the border of the view; it is lower "
                           "still by an unknown amount"}[inferred_from]
        notes.append(
            f"no floor in view: the floor (observed: false) is put at {floor_z:.3f} m "
            f"(aligned z), at {what}"
        )
    wall_top = max((line.heights[1] for line in lines), default=None)
    ceiling_plane = find_ceiling(frame.planes[2], z, samples.weights, floor_z, wall_top, params)
    if floor_plane is None and ceiling_plane is None and not lines:
        raise ReconstructionFailed(_no_structure(frame.planes, len(z), params))
    top_z = ceiling_plane.offset if ceiling_plane is not None else provisional_top
    obliques = find_oblique_walls(aligned, normals, samples.weights, samples.planar, floor_z,
                                  top_z, tolerance, params, viewpoint)
    on_floor = (np.abs(z - floor_z) <= floor_tolerance) & (np.abs(normals[:, 2]) >= cos_in)
    # Floor-level evidence: the floor itself and what stands on it (seen from
    # above, furniture covers floor that the sensor could not see).
    # Scattered samples (outliers, noise) are no evidence of anything; the
    # walls' own samples lie on the plan's boundary, not inside it. A tall
    # wardrobe's top covers the floor it stands on, as a table's does.
    on_walls = np.zeros(len(z), dtype=bool)
    for line in lines:
        on_walls |= np.abs(aligned[:, line.axis] - line.offset) <= 2 * line.tolerance
    level = np.abs(normals[:, 2]) >= cos_in
    standing = ((z > floor_z + floor_tolerance) & samples.planar & ~on_walls
                & ((z < floor_z + STANDING_HEIGHT) | (level & (z < top_z - 2 * tolerance))))
    candidate = on_floor | standing
    # A fused map's views looked through doors and windows they did not pass.
    bounding = lines if views is None else close_doorways(lines)
    inside_walls = ~behind_walls(aligned[candidate, :2], bounding)
    evidence = aligned[candidate, :2][inside_walls]
    if viewpoint is not None:
        # Every ray from the camera to what it saw crossed free space inside
        # the room: its trace on the floor plan is evidence too (a far wall
        # seen over furniture has no visible floor in front of it).
        fractions = np.linspace(0.05, 0.98, RAY_EVIDENCE_STEPS)
        along_rays = (fractions[:, None, None] * aligned[None, :, :2]).reshape(-1, 2)
        evidence = np.vstack([evidence, along_rays])
        keep = np.ones(len(evidence), dtype=bool)
        for line in lines:
            keep &= ~seen_through(evidence, line, lines, viewpoint)
        evidence = evidence[keep]
    if views is not None:
        # Floor a fused map's rays passed over is inside the room, seen or not.
        evidence = np.vstack([evidence, _free_evidence(views, r, floor_z, top_z, bounding,
                                                       params.footprint_resolution)])
    footprint = build_footprint(lines, evidence, params, viewpoint, obliques)
    walls = _wall_values(footprint, lines, aligned, normals, floor_z, top_z, params)
    oblique_walls = _oblique_values(obliques, footprint, aligned, normals, floor_z, top_z)
    for wall in oblique_walls:
        notes.append(
            f"{wall.id}: a vertical plane {wall.angle_deg:.0f} deg off the Manhattan axes, "
            f"{wall.length:.2f} m wide, is a wall outside the contract's axis walls; its "
            "samples are labelled wall (element " + wall.id + "), and the rectilinear "
            "footprint follows it in steps"
        )

    res = params.footprint_resolution
    area = max(footprint.area, 1e-9)
    floor_inliers = on_floor & footprint.contains(aligned[:, :2])
    observed_fraction = 0.0
    residual_floor = 0.0
    if floor_plane is not None and floor_inliers.any():
        residual_floor = float(np.median(np.abs(z[floor_inliers] - floor_z)))
        cells = np.unique(np.floor(aligned[floor_inliers, :2] / res).astype(np.int64), axis=0)
        observed_fraction = min(1.0, len(cells) * res * res / area)
    floor = Floor(float(floor_z), round(observed_fraction, 4), residual_floor,
                  observed=floor_plane is not None, inferred_from=inferred_from)
    ceiling = None
    if ceiling_plane is not None:
        on_ceiling = (np.abs(z - ceiling_plane.offset) <= ceiling_plane.tolerance) & (
            np.abs(normals[:, 2]) >= cos_in
        )
        seen = on_ceiling & footprint.contains(aligned[:, :2])
        cells = np.unique(np.floor(aligned[seen, :2] / res).astype(np.int64), axis=0)
        ceiling = Ceiling(
            float(ceiling_plane.offset), True,
            float(np.median(np.abs(z[on_ceiling] - ceiling_plane.offset)))
            if on_ceiling.any() else None,
            observed_fraction=round(min(1.0, len(cells) * res * res / area), 4),
        )
    return Structure(floor, ceiling, walls, footprint, tuple(notes),
                     _rooms(footprint, walls), oblique_walls)


def _no_structure(planes: list[list[PlaneHypothesis]], n_samples: int,
                  params: Parameters) -> str:
    """What was seen in an input with no floor, wall or ceiling, for the error."""
    def largest(axes: tuple[int, ...], what: str) -> str:
        sizes = sorted((p.support for a in axes for p in planes[a]), reverse=True)[:3]
        if not sizes:
            return f"no {what} plane"
        return f"the largest {what} ones " + ", ".join(f"{v:.2f}" for v in sizes) + " m^2"

    return (
        f"no structure plane in {n_samples} samples: expected a floor, a wall (a vertical "
        f"plane rising {params.wall_min_height} m above the rest) or a ceiling of at least "
        f"{params.min_plane_area} m^2; seen: {largest((2,), 'horizontal')}, "
        f"{largest((0, 1), 'vertical')}"
    )


def _oblique_values(
    lines: list[ObliqueLine],
    footprint: Footprint,
    aligned: NDArray[np.float64],
    normals_aligned: NDArray[np.float64],
    floor_z: float,
    top_z: float,
) -> tuple[ObliqueWall, ...]:
    """The oblique walls of the scene, with their observed fraction and residual.

    An oblique wall is kept where it stands inside the footprint (a plane
    seen outside it, through an opening, is not one of the room's walls).
    """
    out: list[ObliqueWall] = []
    for line in lines:
        mid = 0.5 * np.add(line.start, line.end) + 0.05 * np.asarray(line.normal)
        if not footprint.contains(mid[None, :])[0]:
            continue
        d = line.distance(aligned[:, :2])
        t = line.along(aligned[:, :2])
        sel = ((np.abs(d) <= line.tolerance)
               & (np.abs(normals_aligned[:, :2] @ np.asarray(line.normal))
                  >= np.cos(np.radians(15.0)))
               & (t >= 0) & (t <= line.length) & (aligned[:, 2] >= floor_z)
               & (aligned[:, 2] <= top_z))
        observed = 0.0
        residual: float | None = None
        if sel.any():
            nt = max(1, math.ceil(line.length / WALL_RASTER))
            nz = max(1, math.ceil((top_z - floor_z) / WALL_RASTER))
            it = np.clip((t[sel] / WALL_RASTER).astype(np.int64), 0, nt - 1)
            iz = np.clip(((aligned[sel, 2] - floor_z) / WALL_RASTER).astype(np.int64), 0, nz - 1)
            observed = float(len(np.unique(it * nz + iz))) / (nt * nz)
            residual = float(np.median(np.abs(d[sel])))
        out.append(ObliqueWall(
            f"oblique_wall_{len(out)}", line.normal, line.offset, line.start, line.end,
            float(floor_z), float(top_z), round(min(observed, 1.0), 4), residual,
        ))
    return tuple(out)


def _rooms(footprint: Footprint, walls: tuple[Wall, ...]) -> tuple[RoomOutline, ...]:
    """The footprint's rooms (``structure.split_rooms``) with the walls around each."""
    cells = split_rooms(footprint)
    out = []
    for k, room in enumerate(cells):
        around = []
        polygon = room.polygon
        for wall in walls:
            for (x0, y0), (x1, y1) in zip(polygon, polygon[1:] + polygon[:1], strict=True):
                on_x = wall.axis == "x" and x0 == x1 and abs(x0 - wall.offset) < 1e-9
                on_y = wall.axis == "y" and y0 == y1 and abs(y0 - wall.offset) < 1e-9
                if not (on_x or on_y):
                    continue
                a, b = sorted((y0, y1) if on_x else (x0, x1))
                if min(b, wall.end) - max(a, wall.start) > 1e-6:
                    around.append(wall.id)
                    break
        out.append(RoomOutline(f"room_{k}", polygon, tuple(around),
                               tuple(f"room_{j}" for j in room.neighbours)))
    return tuple(out)


def _objects(
    samples: Samples,
    full: _Aligned,
    floor: Floor,
    ceiling: Ceiling | None,
    walls: tuple[Wall, ...],
    params: Parameters,
    labels: NDArray[np.uint8],
    element: NDArray[np.int32],
    n_oblique: int = 0,
    views: ViewEvidence | None = None,
    r: NDArray[np.float64] | None = None,
) -> tuple[Cuboid, ...]:
    """Step 11: cuboids for what is left; samples inside one become label 4 (in place)."""
    aligned, normals = full.points, full.normals
    z = aligned[:, 2]
    top = ceiling.height if ceiling is not None else float(np.percentile(z, 99.5))
    room = RoomBounds(
        floor.height, top, walls, (0.0, 0.0, 0.0) if samples.kind == "depth" else None,
        ceiling is not None,
    )
    # Samples hugging a structure plane (the fringe of a wall's noise, a
    # skirting board) are not objects and would chain objects together.
    band = 2.0 * (params.plane_tolerance + 2.0 * samples.full_sigma)
    clear = (z - floor.height > band) & (top - z > band)
    for wall in walls:
        t = aligned[:, 1 - wall.axis_index]
        in_span = (t >= wall.start) & (t <= wall.end)
        clear &= ~(in_span & (np.abs(aligned[:, wall.axis_index] - wall.offset) <= band))
    is_free = None
    if views is not None and r is not None:
        rotation = r
        is_free = lambda p: views.free_at(p, rotation)  # noqa: E731
    cuboids, inside = find_objects(
        aligned, normals, samples.full_sigma, (labels == LABEL_CLUTTER) & clear, room, params,
        at_border=samples.full_at_border, is_free=is_free, free_cell=(
            views.free_cell if views is not None else None),
    )
    first = 1 + (ceiling is not None) + len(walls) + n_oblique
    claim = (inside >= 0) & (labels == LABEL_CLUTTER)
    labels[claim] = LABEL_OBJECT
    element[claim] = first + inside[claim]
    return cuboids


def _runner_up(
    aligned_from_input: NDArray[np.float64], up: UpDecision
) -> tuple[float, float, float] | None:
    """The runner-up's up direction in the input frame (unit), or None.

    ``aligned_from_input`` is the final rotation (row 2 the chosen up); the
    runner-up was one of the six signed axes of the frame, so it is the
    signed row of the final rotation nearest to the one it was.
    """
    if up.runner_up is None or up.candidate_frame is None:
        return None
    axis, sign = up.runner_up
    direction = sign * up.candidate_frame[axis]
    rows = aligned_from_input
    k = int(np.argmax(np.abs(rows @ direction)))
    v = np.sign(float(rows[k] @ direction)) * rows[k]
    return (float(v[0]), float(v[1]), float(v[2]))


def _prepare(data: InputData, params: Parameters, step: float) -> Samples:
    if isinstance(data, DepthFrame):
        return prepare_depth(data, params, int(step))
    return prepare_cloud(data, params, float(step))


def _organised_as_depth(cloud: PointCloud) -> DepthFrame | None:
    """An organised cloud in a pinhole camera's frame, as that camera's depth frame.

    Its grid and its frame are a depth camera's (``core.camera.fit_pinhole``
    recovers the intrinsics), so the depth pipeline applies whole: image-grid
    normals, the camera's viewpoint, the border of its view, its -y as the
    prior for up. None when the cloud is not a pinhole camera's.
    """
    if cloud.organised_shape is None:
        return None
    intrinsics = fit_pinhole(cloud.points_input, cloud.organised_shape)
    if intrinsics is None:
        log.info("%s: organised, but not a pinhole camera's frame; read as a point cloud",
                 cloud.source)
        return None
    depth = cloud.points_input[:, 2].reshape(cloud.organised_shape)
    log.info("%s: an organised cloud in a camera frame (fx %.1f, fy %.1f, cx %.1f, cy %.1f "
             "px, fitted): reconstructed as that camera's depth frame", cloud.source,
             intrinsics.fx, intrinsics.fy, intrinsics.cx, intrinsics.cy)
    return DepthFrame(np.where(depth > 0, depth, np.nan), intrinsics, source=cloud.source)


def reconstruct(
    data: InputData,
    params: Parameters | None = None,
    *,
    gravity: tuple[float, float, float] | NDArray[np.float64] | None = None,
    progress: Progress | None = None,
    views: ViewEvidence | None = None,
) -> Reconstruction:
    """Reconstruct the room in a depth frame or a point cloud.

    An organised cloud (``PointCloud.organised_shape``) in a pinhole camera's
    frame is reconstructed as that camera's depth frame; its results are
    given per point, in input order, like any cloud's.

    Parameters
    ----------
    data : DepthFrame or PointCloud
    params : Parameters, optional
        Defaults to ``Parameters()``.
    gravity : (3,) float, input frame, optional
        A vector pointing *up* (against gravity), e.g. from an IMU; it decides
        which Manhattan axis is up instead of the scene's own evidence.
    progress : callable(stage, fraction), optional
        Called at the start of each stage.
    views : ViewEvidence, optional
        For a point cloud fused from posed frames (``core.fusion``): its
        cameras' up and the free space their rays crossed.

    Returns
    -------
    Reconstruction
        The scene (aligned frame) and a label per input sample, in input order.
    """
    params = params or Parameters()
    if not isinstance(data, DepthFrame | PointCloud):
        raise InvalidInput(f"expected a DepthFrame or PointCloud, got {type(data).__name__}")
    if isinstance(data, PointCloud):
        as_depth = _organised_as_depth(data)
        if as_depth is not None:
            rec = _reconstruct(as_depth, params, gravity, progress)
            return Reconstruction(
                scene=replace(rec.scene, input=replace(
                    rec.scene.input, kind="points", points_in=data.n_samples, image_size=None)),
                labels=rec.labels.reshape(-1),
                element_index=rec.element_index.reshape(-1),
                points_input=np.where(np.isfinite(rec.points_input.reshape(-1, 3)),
                                      data.points_input, np.nan),
            )
    return _reconstruct(data, params, gravity, progress, views)


def _reconstruct(
    data: InputData,
    params: Parameters,
    gravity: tuple[float, float, float] | NDArray[np.float64] | None,
    progress: Progress | None,
    views: ViewEvidence | None = None,
) -> Reconstruction:
    # As given (the scene records it), and as the unit vector the frame search uses.
    gravity_input: NDArray[np.float64] | None = None
    gravity_up: NDArray[np.float64] | None = None
    if gravity is not None:
        gravity_up = up_vector(gravity)
        gravity_input = np.asarray(gravity, dtype=np.float64).reshape(-1)
    rng = np.random.default_rng(params.seed)
    timer = _Timer(progress)
    warnings: list[str] = []

    if isinstance(data, DepthFrame):
        step: float = params.downsample_step or auto_step(data.shape[1])
        max_step: float = params.max_downsample_step
        grow: Callable[[float], float] = lambda s: float(math.ceil(s * 1.5))  # noqa: E731
    else:
        step, max_step = params.cell_size, params.max_cell_size
        grow = lambda s: s * 1.5  # noqa: E731

    frame: FrameResult | None = None
    samples: Samples | None = None
    # Thesis Fig. 3.14: when random patches disagree with the axes, simplify
    # the scene with a larger step and try again.
    while True:
        with timer.stage("prepare", 0.05):
            samples = _prepare(data, params, step)
        with timer.stage("frame", 0.3):
            frame = estimate_frame(samples, params, rng, gravity_up, views)
        if frame.validated or grow(step) > max_step + 1e-9:
            break
        log.info("frame not validated (agreement %.2f) at step %g; retrying", frame.agreement,
                 step)
        step = grow(step)
    if not frame.validated:
        warnings.append(
            f"frame not validated: {frame.agreement:.0%} of random patches agree with the "
            "axes; the scene may not be Manhattan"
        )
    if frame.up.warning:
        warnings.append(frame.up.warning)

    with timer.stage("structure", 0.7):
        structure = _structure(samples, frame, params, views)
    floor, ceiling, walls, footprint = (structure.floor, structure.ceiling, structure.walls,
                                        structure.footprint)
    warnings.extend(structure.warnings)
    r = frame.aligned_from_input
    with timer.stage("labels", 0.8):
        full = _Aligned.of(samples, r)
        labels_valid, element_valid = _label_samples(
            samples, full, floor, ceiling, walls, footprint, params,
            structure.oblique_walls, floor_scatter=not isinstance(data, DepthFrame),
        )
    with timer.stage("objects", 0.9):
        objects = _objects(samples, full, floor, ceiling, walls, params, labels_valid,
                           element_valid, len(structure.oblique_walls), views, r)
        del full  # two (K, 3) arrays: a dense cloud's are hundreds of MB
    shape = data.depth_m.shape if isinstance(data, DepthFrame) else (data.n_samples,)
    labels = np.full(int(np.prod(shape)), LABEL_UNUSED, dtype=np.uint8)
    element = np.full(int(np.prod(shape)), -1, dtype=np.int32)
    if samples.full_of_input is not None:  # a dense cloud: each point as its cell's mean
        assert isinstance(data, PointCloud)
        represented = samples.full_of_input >= 0
        row = samples.full_of_input[represented]
        labels[represented] = labels_valid[row]
        element[represented] = element_valid[row]
        points_all = data.points_input
    else:
        labels[samples.full_index] = labels_valid
        element[samples.full_index] = element_valid
        if len(samples.full_index) == len(labels):  # every sample valid: already in order
            points_all = samples.full_points_input
        else:
            points_all = np.full((len(labels), 3), np.nan)
            points_all[samples.full_index] = samples.full_points_input

    scene = Scene(
        input=InputInfo(
            kind="depth" if isinstance(data, DepthFrame) else "points",
            points_in=samples.n_input,
            points_used=len(samples.points_input),
            image_size=data.shape if isinstance(data, DepthFrame) else None,
            source=data.source,
        ),
        frame=ManhattanFrame(
            tuple(tuple(float(v) for v in row) for row in r),  # type: ignore[arg-type]
            confidence=round(float(frame.agreement), 4),
            validated=bool(frame.validated),
            downsample_step=float(step),
            downsample_unit="px" if isinstance(data, DepthFrame) else "m",
            up_source="gravity_hint" if gravity_input is not None else "estimated",
            up_confidence=round(frame.up.confidence, 4),
            up_runner_up=_runner_up(r, frame.up),
            up_runner_up_confidence=None if frame.up.runner_up is None
            else round(float(frame.up.runner_up_confidence or 0.0), 4),
        ),
        floor=floor,
        ceiling=ceiling,
        walls=walls,
        footprint=footprint.polygon,
        rooms=structure.rooms,
        oblique_walls=structure.oblique_walls,
        objects=objects,
        timings_ms=tuple((k, round(v, 2)) for k, v in timer.timings.items()),
        warnings=tuple(warnings),
        parameters=tuple(params.to_dict().items()),
        gravity_hint=None if gravity_input is None else tuple(float(v) for v in gravity_input),  # type: ignore[arg-type]
    )
    if progress is not None:
        progress("done", 1.0)
    return Reconstruction(
        scene=scene,
        labels=labels.reshape(shape),
        element_index=element.reshape(shape),
        points_input=points_all.reshape(*shape, 3),
    )


__all__ = ["axis_inliers", "reconstruct"]
