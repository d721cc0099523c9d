"""Steps 5-8 of METHOD.md: the Manhattan frame, validated, with up decided, refined.

The result is ``aligned_from_input``: a proper rotation whose rows are the
aligned x, y and z axes in input coordinates, row 2 pointing up (against
gravity).
"""

from __future__ import annotations

import numpy as np
from numpy.typing import NDArray
from scipy import ndimage
from scipy.spatial import cKDTree

from manhattan_mesh.core.params import Parameters
from manhattan_mesh.core.pipeline.directions import (
    closest_rotation,
    direction_modes,
    horizontal_pair,
    kmeans_em_directions,
)
from manhattan_mesh.core.pipeline.planes import PlaneHypothesis
from manhattan_mesh.core.pipeline.up import UpDecision, decide_up

__all__ = ["UpDecision", "decide_up"]
#: Cell of the in-plane grid that splits a hypothesis into connected patches, m.
PATCH_CELL = 0.1
#: Plane fits keep samples within this distance of the fitted plane (plus
#: 2.5 sigma of depth noise), m; and refit this many times.
FIT_BAND = 0.012
FIT_ITERATIONS = 3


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
        # With nothing perpendicular to it (one flat wall in view), the pair is
        # arbitrary: the caller turns it toward the prior up.
        horizontal, _ = horizontal_pair(first, normals, weights)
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
