"""Steps 5-8 of METHOD.md: the Manhattan frame, validated, with up decided, refined.

The result is ``aligned_from_input``: a proper rotation whose rows are the
aligned x, y and z axes in input coordinates, row 2 pointing up (against
gravity).
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np
from numpy.typing import NDArray
from scipy import ndimage
from scipy.spatial import cKDTree

from core.params import Parameters
from core.pipeline.directions import (
    closest_rotation,
    direction_modes,
    horizontal_pair,
    kmeans_em_directions,
)
from core.pipeline.planes import PlaneHypothesis

#: Camera "up" in the camera frame (x right, y down, z forward).
UP_CAM = np.array([0.0, -1.0, 0.0])
#: Cell of the in-plane grid that splits a hypothesis into connected patches, m.
PATCH_CELL = 0.1
#: Plane fits keep samples within this distance of the fitted plane (plus
#: 2.5 sigma of depth noise), m; and refit this many times.
FIT_BAND = 0.012
FIT_ITERATIONS = 3
#: A gravity hint further than this from every axis is reported.
GRAVITY_WARN_DEG = 15.0


def axis_inliers(
    aligned_from_input: NDArray[np.float64], normals: NDArray[np.float64], angle_deg: float
) -> NDArray[np.int64]:
    """Index of the axis each normal lies within ``angle_deg`` of, or -1.

    Parameters
    ----------
    normals : (M, 3) float64, input frame, unit
    """
    dots = np.abs(normals @ aligned_from_input.T)
    best = np.argmax(dots, axis=1)
    ok = dots[np.arange(len(normals)), best] >= np.cos(np.radians(angle_deg))
    return np.where(ok, best, -1)


def triad_support(
    aligned_from_input: NDArray[np.float64],
    normals: NDArray[np.float64],
    weights: NDArray[np.float64],
    angle_deg: float,
) -> float:
    """Weighted fraction of normals within ``angle_deg`` of one of the three axes."""
    inlier = axis_inliers(aligned_from_input, normals, angle_deg) >= 0
    return float(weights[inlier].sum() / max(weights.sum(), 1e-300))


def candidate_frames(
    normals: NDArray[np.float64],
    weights: NDArray[np.float64],
    rng: np.random.Generator,
    use_em: bool,
) -> list[NDArray[np.float64]]:
    """Frame hypotheses: vertical-first triads from the strongest modes (thesis 4.3)
    and, for depth frames, the k-means-initialised EM triad (thesis 3.5).

    Each is a rotation whose rows are three perpendicular directions; which
    of them is up is decided later.
    """
    modes, _ = direction_modes(normals, weights, max_modes=6)
    out: list[NDArray[np.float64]] = []
    for first in modes[:3]:
        horizontal, support = horizontal_pair(first, normals, weights)
        if support <= 0:
            continue
        rows = np.stack([horizontal, np.cross(first, horizontal), first])
        out.append(closest_rotation(rows))
    if use_em or not out:
        out.append(kmeans_em_directions(normals, weights, rng))
    return out


def refine_with_normals(
    aligned_from_input: NDArray[np.float64],
    normals: NDArray[np.float64],
    weights: NDArray[np.float64],
    angles_deg: tuple[float, ...],
) -> NDArray[np.float64]:
    """Re-fit the rotation to the inlier normals of each axis (METHOD step 8).

    Per axis the principal direction of the inliers' scatter; the three are
    joined into the nearest rotation weighted by their support (Wahba's
    problem, solved by SVD). Inlier angles shrink over the iterations.
    """
    r = aligned_from_input.copy()
    for angle in angles_deg:
        label = axis_inliers(r, normals, angle)
        b = np.zeros((3, 3))
        for k in range(3):
            sel = label == k
            if sel.sum() < 3:
                b[k] += r[k] * 1e-9
                continue
            w = weights[sel]
            scatter = (normals[sel] * w[:, None]).T @ normals[sel]
            values, vectors = np.linalg.eigh(scatter)
            v = vectors[:, -1]
            v = v if v @ r[k] >= 0 else -v
            b[k] = values[-1] * v
        r = closest_rotation(b)
    return r


def _largest_patch(
    sel: NDArray[np.bool_], aligned: NDArray[np.float64], axis: int
) -> NDArray[np.bool_]:
    """The samples of ``sel`` in the largest 8-connected patch of their plane.

    Parameters
    ----------
    sel : (M,) bool
    aligned : (M, 3) float64, aligned frame, m
    axis : int: the plane's normal axis
    """
    index = np.flatnonzero(sel)
    others = [k for k in range(3) if k != axis]
    uv = aligned[index][:, others]
    cells = np.floor((uv - uv.min(axis=0)) / PATCH_CELL).astype(np.int64)
    grid = np.zeros(tuple(cells.max(axis=0) + 1), dtype=bool)
    grid[cells[:, 0], cells[:, 1]] = True
    labelled, count = ndimage.label(grid, structure=np.ones((3, 3)))
    if count <= 1:
        return sel
    of_sample = labelled[cells[:, 0], cells[:, 1]]
    biggest = int(np.argmax(np.bincount(of_sample)[1:])) + 1
    out = np.zeros_like(sel)
    out[index[of_sample == biggest]] = True
    return out


def refine_with_planes(
    aligned_from_input: NDArray[np.float64],
    points: NDArray[np.float64],
    normals: NDArray[np.float64],
    planes: list[list[PlaneHypothesis]],
    angle_deg: float,
    sigma: NDArray[np.float64] | None = None,
    max_planes_per_axis: int = 6,
) -> NDArray[np.float64]:
    """Re-fit the rotation to the big planes themselves (METHOD step 8).

    Each big hypothesis plane's inliers are fitted by PCA (total least
    squares, weighted by the samples' inverse noise variance), giving a normal
    far more precise than any one sample's; the rotation that best maps those
    normals onto their axes, weighted by each fit's information, solves
    Wahba's problem by SVD.

    Parameters
    ----------
    points : (M, 3) float64, input frame
    normals : (M, 3) float64, input frame
    planes : per-axis hypotheses in the frame ``aligned_from_input``
    sigma : (M,) float64, m, optional: expected noise of each sample
    """
    r = aligned_from_input
    aligned = points @ r.T
    label = axis_inliers(r, normals, angle_deg)
    # Depth noise grows with depth squared: weight by the inverse variance so
    # far, noisy samples do not tilt the fit (weighted total least squares).
    if sigma is None or not np.any(sigma > 0):
        precision = np.ones(len(points))
        band = np.full(len(points), FIT_BAND)
    else:
        precision = 1.0 / np.maximum(sigma, 1e-4) ** 2
        band = FIT_BAND + 2.5 * sigma
    b = np.zeros((3, 3))
    for axis, axis_planes in enumerate(planes):
        biggest = sorted(axis_planes, key=lambda p: -p.support)[:max_planes_per_axis]
        for plane in biggest:
            sel = (label == axis) & (np.abs(aligned[:, axis] - plane.offset) <= plane.tolerance)
            if sel.sum() < 20:
                continue
            # Two parallel faces a few centimetres apart (two cabinets) share
            # a hypothesis; fitting both at once tilts the normal. Fit the
            # largest connected patch only.
            sel = _largest_patch(sel, aligned, axis)
            if sel.sum() < 20:
                continue
            candidates_p = points[sel]
            w_all = precision[sel]
            keep = np.ones(len(candidates_p), dtype=bool)
            for _ in range(FIT_ITERATIONS):
                w = w_all[keep]
                center = (w @ candidates_p[keep]) / w.sum()
                local = candidates_p[keep] - center
                values, vectors = np.linalg.eigh((local * w[:, None]).T @ local)
                n = vectors[:, 0]
                # Refit on the samples close to the fitted plane itself: the
                # band around the axis-aligned offset also holds the fringe of
                # adjacent faces at the plane's edges.
                residual = np.abs((candidates_p - center) @ n)
                keep = residual <= band[sel]
                if keep.sum() < 20:
                    break
            n = n if n @ r[axis] >= 0 else -n
            # The fitted normal's tilt has variance ~ 1 / (in-plane weighted
            # scatter): weight each plane by that information, so a large,
            # near, precise plane counts more than a small, far, noisy one.
            b[axis] += float(values[1]) * n
    if np.count_nonzero(np.linalg.norm(b, axis=1) > 0) < 2:
        return r
    for axis in range(3):
        if not np.linalg.norm(b[axis]) > 0:
            b[axis] = r[axis] * 1e-9
    return closest_rotation(b)


def validate_frame(
    aligned_from_input: NDArray[np.float64],
    points: NDArray[np.float64],
    normals: NDArray[np.float64],
    params: Parameters,
    rng: np.random.Generator,
) -> tuple[float, int]:
    """Validation by random patches (thesis 3.4, Fig. 3.13).

    A patch starts at a random sample and takes the nearest samples whose
    normals agree with the seed's (within 10 degrees) until it holds
    ``validation_patch_size`` of them; its normal is fitted by PCA. The frame
    agrees with the patch when that normal is within
    ``validation_angle_deg`` of an axis.

    Returns
    -------
    agreement : float: fraction of planar patches that agree with the frame
    n_patches : int: planar patches grown
    """
    size = params.validation_patch_size
    n = len(points)
    if n < size * 3:
        return 0.0, 0
    seeds = rng.choice(n, size=min(params.validation_patches, n), replace=False)
    tree = cKDTree(points)
    k = min(n, size * 4)
    _, nb = tree.query(points[seeds], k=k)
    agree_normal = np.abs(np.einsum("pkc,pc->pk", normals[nb], normals[seeds])) >= np.cos(
        np.radians(10.0)
    )
    planar = agree_normal.sum(axis=1) >= size
    if not planar.any():
        return 0.0, 0
    # The first ``size`` agreeing neighbours of each planar seed, nearest first.
    rank = np.cumsum(agree_normal, axis=1)
    take = agree_normal & (rank <= size) & planar[:, None]
    patch_points = points[nb[planar]][take[planar]].reshape(-1, size, 3)
    local = patch_points - patch_points.mean(axis=1, keepdims=True)
    covariance = np.einsum("pki,pkj->pij", local, local)
    _, vectors = np.linalg.eigh(covariance)
    patch_normals = vectors[:, :, 0]
    agree = axis_inliers(aligned_from_input, patch_normals, params.validation_angle_deg) >= 0
    return float(agree.mean()), int(planar.sum())


@dataclass(frozen=True, slots=True)
class UpDecision:
    """Which axis is up and why."""

    axis: int
    sign: int
    scores: tuple[float, ...]
    source: str
    warning: str | None = None


def _on_big_planes(
    aligned: NDArray[np.float64],
    planes: list[list[PlaneHypothesis]],
    min_support: float,
) -> NDArray[np.bool_]:
    """Samples within tolerance of any big hypothesis plane (walls, floor, ceiling, ...)."""
    on = np.zeros(len(aligned), dtype=bool)
    for axis, axis_planes in enumerate(planes):
        for plane in axis_planes:
            if plane.support >= min_support:
                on |= np.abs(aligned[:, axis] - plane.offset) <= plane.tolerance
    return on


#: Distance from the room's bounds inside which samples count as contents, m.
SHELL_MARGIN = 0.15


def _room_bounds(
    coords: NDArray[np.float64], axis_planes: list[PlaneHypothesis], min_support: float
) -> tuple[float, float]:
    """The room's extent along one axis: its outermost big planes when they are a
    room apart, else the 2-98 % range of the samples (the data's own extent is
    stretched by whatever was seen through openings)."""
    big = [p for p in axis_planes if p.support >= min_support]
    if len(big) >= 2 and big[-1].offset - big[0].offset >= 1.5:
        return big[0].offset, big[-1].offset
    lo, hi = np.percentile(coords, [2, 98])
    return float(lo), float(hi)


def decide_up(
    aligned_from_input: NDArray[np.float64],
    points: NDArray[np.float64],
    weights: NDArray[np.float64],
    planes: list[list[PlaneHypothesis]],
    *,
    kind: str,
    gravity: NDArray[np.float64] | None,
    min_support: float,
    normals: NDArray[np.float64] | None = None,
) -> UpDecision:
    """Decide which signed axis is up (METHOD step 7: *up*, not just the vertical).

    With a gravity hint, the axis nearest to it. Otherwise each of the six
    signed axes is scored by the gravity evidence in the scene: things rest
    on the floor, so what is not the room shell sits low between the two
    outermost planes of the vertical axis (mass asymmetry); the floor is a
    large plane with (almost) nothing below it; and, for depth frames, a
    camera is held roughly upright (its -y) and sees horizontal surfaces
    mostly from above (``normals`` oriented toward the sensor).
    """
    if gravity is not None:
        g = gravity / np.linalg.norm(gravity)
        dots = aligned_from_input @ g
        axis = int(np.argmax(np.abs(dots)))
        angle = float(np.degrees(np.arccos(min(1.0, abs(float(dots[axis]))))))
        warning = None
        if angle > GRAVITY_WARN_DEG:
            warning = (
                f"gravity hint is {angle:.1f} deg from the nearest Manhattan axis; "
                "used that axis as up"
            )
        return UpDecision(axis, int(np.sign(dots[axis])), (), "gravity_hint", warning)

    aligned = points @ aligned_from_input.T
    bounds = [_room_bounds(aligned[:, axis], planes[axis], min_support) for axis in range(3)]
    # The room's contents: off every big plane, and away from the shell (a
    # complete ceiling's fringe must not outweigh the furniture).
    interior = np.ones(len(aligned), dtype=bool)
    for axis, (lo_b, hi_b) in enumerate(bounds):
        coords = aligned[:, axis]
        interior &= (coords > lo_b + SHELL_MARGIN) & (coords < hi_b - SHELL_MARGIN)
    free_w = np.where(interior & ~_on_big_planes(aligned, planes, min_support), weights, 0.0)
    scores = np.zeros(6)
    facing = np.zeros(3)
    if normals is not None:
        dots = normals @ aligned_from_input.T
        for axis in range(3):
            along = np.abs(dots[:, axis]) >= np.cos(np.radians(20.0))
            w_along = weights[along]
            if w_along.sum() > 0:
                facing[axis] = float(np.sign(dots[along, axis]) @ w_along / w_along.sum())
    largest_pair = max(
        (sum(sorted(p.support for p in ps)[-2:]) for ps in planes), default=1.0
    ) or 1.0
    for axis in range(3):
        coords = aligned[:, axis]
        big = [p for p in planes[axis] if p.support >= min_support]
        lo, hi = bounds[axis]
        span = max(hi - lo, 1e-6)
        t = np.clip((coords - lo) / span, 0.0, 1.0)
        total = free_w.sum()
        low_minus_high = float(free_w[t < 0.5].sum() - free_w[t >= 0.5].sum()) / max(total, 1e-12)
        for sign in (1, -1):
            asym = low_minus_high * sign
            # Depth frames: asymmetry is weak evidence (the view cuts the room).
            score = (0.5 if kind == "depth" else 2.0) * asym
            if big:
                floor = big[0] if sign == 1 else big[-1]
                below = (coords - floor.offset) * sign < -2 * floor.tolerance
                below_frac = float(weights[below].sum() / max(weights.sum(), 1e-12))
                score += 0.5 * (below_frac < 0.05)
                # Floor and ceiling are the largest planes of most rooms.
                score += 0.5 * sum(sorted(p.support for p in big)[-2:]) / largest_pair
            if kind == "depth":
                up_cam = float((sign * aligned_from_input[axis]) @ UP_CAM)
                score += 1.5 * up_cam
                # Normals face the camera; horizontal surfaces are mostly seen
                # from above (floor, tables, counters), so theirs point up.
                score += 1.0 * sign * facing[axis]
            scores[2 * axis + (0 if sign == 1 else 1)] = score
    best = int(np.argmax(scores))
    return UpDecision(best // 2, 1 if best % 2 == 0 else -1, tuple(scores.tolist()), "estimated")


def with_up(aligned_from_input: NDArray[np.float64], decision: UpDecision) -> NDArray[np.float64]:
    """Reorder the rows so that row 2 is the chosen up axis, keeping det = +1."""
    axis, sign = decision.axis, decision.sign
    others = [k for k in range(3) if k != axis]
    up = sign * aligned_from_input[axis]
    x = aligned_from_input[others[0]]
    y = np.cross(up, x)
    return np.stack([x, y, up])


def canonical_horizontal(
    aligned_from_input: NDArray[np.float64],
) -> NDArray[np.float64]:
    """Fix the remaining choice among the four rotations about up.

    Aligned x is the horizontal axis closest to the input's x (for a depth
    frame the camera's x, right, so the camera looks roughly along +y).
    Deterministic for the same input.
    """
    up = aligned_from_input[2]
    reference = np.array([1.0, 0.0, 0.0])
    candidates = [aligned_from_input[0], aligned_from_input[1], -aligned_from_input[0],
                  -aligned_from_input[1]]
    scores = [float(c @ reference) for c in candidates]
    x = candidates[int(np.argmax(scores))]
    return np.stack([x, np.cross(up, x), up])
