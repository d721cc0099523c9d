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
from dataclasses import dataclass

import numpy as np
from numpy.typing import NDArray

from core.errors import InvalidInput, ReconstructionFailed
from core.inputs import DepthFrame, InputData, PointCloud
from core.params import Parameters
from core.pipeline.frame import (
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
from core.pipeline.objects import RoomBounds, find_objects
from core.pipeline.planes import PlaneHypothesis, hypothesis_planes
from core.pipeline.preprocess import Samples, auto_step, prepare_cloud, prepare_depth
from core.pipeline.structure import (
    WALL_RASTER,
    Footprint,
    WallLine,
    build_footprint,
    find_ceiling,
    find_floor,
    find_walls,
    seen_through,
)
from core.scene import (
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
    Reconstruction,
    Scene,
    Wall,
)

log = logging.getLogger(__name__)

Progress = Callable[[str, float], None]

#: Angle within which a full-resolution sample's normal must agree with a
#: structure plane to be labelled as it (looser than the frame's: labels
#: see every sample, edges included).
LABEL_NORMAL_DEG = 35.0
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
    return float(params.plane_tolerance)


def _planes(
    r: NDArray[np.float64], samples: Samples, params: Parameters, tolerance: float
) -> list[list[PlaneHypothesis]]:
    return hypothesis_planes(
        samples.points_input @ r.T,
        samples.normals_input @ r.T,
        samples.weights,
        inlier_angle_deg=params.axis_inlier_angle_deg,
        bandwidth=max(params.plane_bandwidth, tolerance / 2),
        tolerance=tolerance,
        min_support=params.min_plane_area * 0.25,
    )


def estimate_frame(
    samples: Samples,
    params: Parameters,
    rng: np.random.Generator,
    gravity: NDArray[np.float64] | None,
) -> FrameResult:
    """Steps 5-8: candidates, choice, refinement, validation, up, plane refinement."""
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
    agreement, n_patches = validate_frame(r, points, normals, params, rng)
    validated = n_patches > 0 and agreement >= params.validation_min_agreement

    tolerance = _plane_tolerance(samples, params)
    planes = _planes(r, samples, params, tolerance)
    up = decide_up(
        r, samples.points_input, samples.weights, planes,
        kind=samples.kind, gravity=gravity, min_support=params.min_plane_area,
        normals=samples.normals_input if samples.kind == "depth" else None,
    )
    r = canonical_horizontal(with_up(r, up))
    for _ in range(2):
        planes = _planes(r, samples, params, tolerance)
        r = refine_with_planes(
            r, samples.points_input, samples.normals_input, planes,
            params.refine_inlier_angle_deg, samples.sigma,
        )
    planes = _planes(r, samples, params, tolerance)
    return FrameResult(r, agreement, validated, up, planes)


def _label_samples(
    samples: Samples,
    r: NDArray[np.float64],
    floor: Floor,
    ceiling: Ceiling | None,
    walls: tuple[Wall, ...],
    footprint: Footprint,
    params: Parameters,
) -> tuple[NDArray[np.uint8], NDArray[np.int32]]:
    """Label every valid sample (contract codes) and the element it belongs to."""
    aligned = samples.full_points_input @ r.T
    normals = samples.full_normals_input @ r.T
    has_normal = np.isfinite(normals[:, 0])
    tol = params.plane_tolerance + 3.0 * samples.full_sigma
    cos_label = np.cos(np.radians(LABEL_NORMAL_DEG))
    n_valid = len(aligned)
    best_dist = np.full(n_valid, np.inf)
    labels = np.full(n_valid, LABEL_CLUTTER, dtype=np.uint8)
    element = np.full(n_valid, -1, dtype=np.int32)
    inside = footprint.contains(aligned[:, :2], margin=params.outlier_margin)

    def claim(dist: NDArray[np.float64], axis: int, mask: NDArray[np.bool_], code: int,
              index: int) -> None:
        agrees = np.where(has_normal, np.abs(np.nan_to_num(normals[:, axis])) >= cos_label,
                          dist <= tol * NO_NORMAL_FACTOR)
        hit = mask & agrees & (dist <= tol) & (dist < best_dist)
        best_dist[hit] = dist[hit]
        labels[hit] = code
        element[hit] = index

    z = aligned[:, 2]
    claim(np.abs(z - floor.height), 2, inside, LABEL_FLOOR, 0)
    top = ceiling.height if ceiling is not None else float(np.percentile(z, 99.5))
    next_index = 1
    if ceiling is not None:
        claim(np.abs(z - ceiling.height), 2, inside, LABEL_CEILING, 1)
        next_index = 2
    for k, wall in enumerate(walls):
        axis = wall.axis_index
        t = aligned[:, 1 - axis]
        margin = params.outlier_margin
        in_span = (t >= wall.start - margin) & (t <= wall.end + margin)
        in_height = (z >= floor.height - margin) & (z <= top + margin)
        claim(np.abs(aligned[:, axis] - wall.offset), axis, in_span & in_height, LABEL_WALL,
              next_index + k)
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


def _structure(
    samples: Samples, frame: FrameResult, params: Parameters
) -> tuple[Floor, Ceiling | None, tuple[Wall, ...], Footprint]:
    r = frame.aligned_from_input
    aligned = samples.points_input @ r.T
    normals = samples.normals_input @ r.T
    z = aligned[:, 2]
    floor_plane = find_floor(frame.planes[2], z, samples.weights, params)
    ceiling_plane = find_ceiling(frame.planes[2], z, samples.weights, floor_plane, params)
    top_z = (
        ceiling_plane.offset if ceiling_plane is not None else float(np.percentile(z, 99.5))
    )
    # A depth camera sits at the origin of the input frame, so of the aligned one.
    viewpoint = (0.0, 0.0) if samples.kind == "depth" else None
    lines = find_walls(
        frame.planes, aligned, normals, samples.weights, floor_plane.offset, top_z, params,
        viewpoint, samples.planar, samples.at_border,
    )
    cos_in = np.cos(np.radians(params.axis_inlier_angle_deg))
    on_floor = (np.abs(z - floor_plane.offset) <= floor_plane.tolerance) & (
        np.abs(normals[:, 2]) >= cos_in
    )
    # Floor-level evidence: the floor itself and what stands on it (seen from
    # above, furniture covers floor that the sensor could not see).
    standing = (z > floor_plane.offset + floor_plane.tolerance) & (z < floor_plane.offset + 1.2)
    inside_walls = np.ones(len(z), dtype=bool)
    for line in lines:
        d = (aligned[:, line.axis] - line.offset) * line.inward
        inside_walls &= ~(line.covers(aligned[:, 1 - line.axis]) & (d < -2 * line.tolerance))
    evidence = aligned[(on_floor | standing) & inside_walls, :2]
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
    footprint = build_footprint(lines, evidence, params, viewpoint)
    walls = _wall_values(footprint, lines, aligned, normals, floor_plane.offset, top_z, params)

    floor_inliers = on_floor & footprint.contains(aligned[:, :2])
    residual_floor = (
        float(np.median(np.abs(z[floor_inliers] - floor_plane.offset)))
        if floor_inliers.any() else 0.0
    )
    res = params.footprint_resolution
    if floor_inliers.any():
        cells = np.unique(np.floor(aligned[floor_inliers, :2] / res).astype(np.int64), axis=0)
        observed_fraction = min(1.0, len(cells) * res * res / max(footprint.area, 1e-9))
    else:
        observed_fraction = 0.0
    floor = Floor(float(floor_plane.offset), round(observed_fraction, 4), residual_floor)
    ceiling = None
    if ceiling_plane is not None:
        on_ceiling = (np.abs(z - ceiling_plane.offset) <= ceiling_plane.tolerance) & (
            np.abs(normals[:, 2]) >= cos_in
        )
        ceiling = Ceiling(
            float(ceiling_plane.offset), True,
            float(np.median(np.abs(z[on_ceiling] - ceiling_plane.offset)))
            if on_ceiling.any() else None,
        )
    return floor, ceiling, walls, footprint


def _objects(
    samples: Samples,
    r: NDArray[np.float64],
    floor: Floor,
    ceiling: Ceiling | None,
    walls: tuple[Wall, ...],
    params: Parameters,
    labels: NDArray[np.uint8],
    element: NDArray[np.int32],
) -> tuple[Cuboid, ...]:
    """Step 11: cuboids for what is left; samples inside one become label 4 (in place)."""
    aligned = samples.full_points_input @ r.T
    normals = samples.full_normals_input @ r.T
    z = aligned[:, 2]
    top = ceiling.height if ceiling is not None else float(np.percentile(z, 99.5))
    room = RoomBounds(
        floor.height, top, walls, (0.0, 0.0, 0.0) if samples.kind == "depth" else None
    )
    # Samples hugging a structure plane (the fringe of a wall's noise, a
    # skirting board) are not objects and would chain objects together.
    band = 2.0 * (params.plane_tolerance + 2.0 * samples.full_sigma)
    clear = (z - floor.height > band) & (top - z > band)
    for wall in walls:
        t = aligned[:, 1 - wall.axis_index]
        in_span = (t >= wall.start) & (t <= wall.end)
        clear &= ~(in_span & (np.abs(aligned[:, wall.axis_index] - wall.offset) <= band))
    cuboids, inside = find_objects(
        aligned, normals, samples.full_sigma, (labels == LABEL_CLUTTER) & clear, room, params,
        at_border=samples.full_at_border,
    )
    first = 1 + (ceiling is not None) + len(walls)
    claim = (inside >= 0) & (labels == LABEL_CLUTTER)
    labels[claim] = LABEL_OBJECT
    element[claim] = first + inside[claim]
    return cuboids


def _prepare(data: InputData, params: Parameters, step: float) -> Samples:
    if isinstance(data, DepthFrame):
        return prepare_depth(data, params, int(step))
    return prepare_cloud(data, params, float(step))


def reconstruct(
    data: InputData,
    params: Parameters | None = None,
    *,
    gravity: tuple[float, float, float] | NDArray[np.float64] | None = None,
    progress: Progress | None = None,
) -> Reconstruction:
    """Reconstruct the room in a depth frame or a point cloud.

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

    Returns
    -------
    Reconstruction
        The scene (aligned frame) and a label per input sample, in input order.
    """
    params = params or Parameters()
    if not isinstance(data, DepthFrame | PointCloud):
        raise InvalidInput(f"expected a DepthFrame or PointCloud, got {type(data).__name__}")
    gravity_input: NDArray[np.float64] | None = None
    if gravity is not None:
        gravity_input = np.asarray(gravity, dtype=np.float64).reshape(-1)
        if gravity_input.shape != (3,) or not np.isfinite(gravity_input).all():
            raise InvalidInput(f"gravity must be three finite numbers, got {gravity!r}")
        if np.linalg.norm(gravity_input) < 1e-9:
            raise InvalidInput("gravity must be a non-zero vector (pointing up)")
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
            frame = estimate_frame(samples, params, rng, gravity_input)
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
        floor, ceiling, walls, footprint = _structure(samples, frame, params)
    with timer.stage("labels", 0.8):
        labels_valid, element_valid = _label_samples(
            samples, frame.aligned_from_input, floor, ceiling, walls, footprint, params
        )
    with timer.stage("objects", 0.9):
        objects = _objects(samples, frame.aligned_from_input, floor, ceiling, walls, params,
                           labels_valid, element_valid)
    shape = data.depth_m.shape if isinstance(data, DepthFrame) else (data.n_samples,)
    labels = np.full(int(np.prod(shape)), LABEL_UNUSED, dtype=np.uint8)
    element = np.full(int(np.prod(shape)), -1, dtype=np.int32)
    labels[samples.full_index] = labels_valid
    element[samples.full_index] = element_valid
    points_all = np.full((int(np.prod(shape)), 3), np.nan)
    points_all[samples.full_index] = samples.full_points_input

    r = frame.aligned_from_input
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
        ),
        floor=floor,
        ceiling=ceiling,
        walls=walls,
        footprint=footprint.polygon,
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
