"""Faces of a candidate's box (thesis eq. 5.1, 5.2, 5.3), aligned frame, m.

:func:`fit_candidates` is the stage that gives each part of the contents its
box: eq. 5.1's density edges, each observed face then put on its samples,
and its shape judged from its normals (a box, or a round thing). The other
stages ask here which faces samples cover and which wall stands behind a
face. Faces are named by axis and side: ``"x-"`` is the face at the lowest
aligned x, ``"z+"`` the top.
"""

from __future__ import annotations

import numpy as np
from numpy.typing import NDArray

from manhattan_mesh.core.params import Parameters
from manhattan_mesh.core.pipeline.objects.candidate import MIN_SIZE, Candidate, Shape
from manhattan_mesh.core.pipeline.objects.segmentation import (
    EDGE_BIN_VOXELS,
    MIN_OBJECT_SAMPLES,
    density_edges,
)
from manhattan_mesh.core.scene import Wall

#: A face is observed when samples cover this fraction of it.
MIN_FACE_COVERAGE = 0.12
#: Normals within this angle of an axis count as Manhattan (shape test), deg.
MANHATTAN_NORMAL_DEG = 20.0
#: Least horizontal size for the shape (box or round) to be judged, m; the
#: confidence of a smaller object is capped here.
ROUND_MIN_SIZE = 0.3
SMALL_OBJECT_CONFIDENCE = 0.6
#: A face snaps to the samples within this far outside / inside its density
#: edge whose normals face along its axis, when there are this many, m.
FACE_SNAP_OUT = 0.03
FACE_SNAP_IN = 0.1
FACE_SNAP_MIN_SAMPLES = 10
#: A box thinner than this in both horizontal directions is a sliver (a door
#: frame's edge, a wall's fringe), not an object, m.
SLIVER = 0.08

def face_name(axis: int, side: int) -> str:
    """The name of the face on ``side`` (-1 or 1) along ``axis`` (0, 1, 2): ``"y+"``."""
    return f"{'xyz'[axis]}{'+' if side > 0 else '-'}"


def fit_candidates(
    points_aligned: NDArray[np.float64],
    normals_aligned: NDArray[np.float64],
    parts: list[NDArray[np.int64]],
    params: Parameters,
    tucked: NDArray[np.bool_],
) -> list[Candidate]:
    """A candidate object for each part large enough and not clutter, in order.

    Parameters
    ----------
    points_aligned : (K, 3) float64, aligned frame, m
    normals_aligned : (K, 3) float64, aligned frame (NaN where unknown)
    parts : list of (n,) int64: each part's samples, indices into ``points_aligned``
    params : Parameters
    tucked : (len(parts),) bool: the parts cut from under a top (``segment``)
    """
    candidates: list[Candidate] = []
    for k, members in enumerate(parts):
        if len(members) < MIN_OBJECT_SAMPLES:
            continue
        candidate = _fit_candidate(points_aligned, normals_aligned, members, params)
        if candidate is not None:
            candidate.tucked = bool(tucked[k])
            candidates.append(candidate)
    return candidates


def _fit_candidate(
    points_aligned: NDArray[np.float64],
    normals_aligned: NDArray[np.float64],
    members: NDArray[np.int64],
    params: Parameters,
) -> Candidate | None:
    """The box of one part's samples, or None for a sliver or small curved clutter.

    Parameters
    ----------
    points_aligned, normals_aligned : (K, 3) float64, aligned frame (m; NaN
        normals where unknown)
    members : (n,) int64: the part's samples, indices into ``points_aligned``
    """
    voxel = params.object_voxel
    bin_width = voxel * EDGE_BIN_VOXELS
    coords = points_aligned[members]
    lo = np.empty(3)
    hi = np.empty(3)
    for axis in range(3):
        lo[axis], hi[axis] = density_edges(coords, axis, bin_width, voxel, params.edge_gamma)
    normals = normals_aligned[members]
    _snap_faces(coords, normals, lo, hi)
    if hi[0] - lo[0] < SLIVER and hi[1] - lo[1] < SLIVER:
        return None  # what was seen is a sliver, not an object
    shape, fraction = _judge_shape(normals, lo, hi, params)
    if shape == "round" and float(np.prod(hi - lo)) < params.min_round_volume:
        return None  # small and curved: clutter, not forced into a box
    return Candidate(lo, hi, members, shape, fraction)


def _judge_shape(
    normals: NDArray[np.float64],
    lo: NDArray[np.float64],
    hi: NDArray[np.float64],
    params: Parameters,
) -> tuple[Shape, float]:
    """A box or a round thing, by the share of its normals along a Manhattan axis.

    Parameters
    ----------
    normals : (n, 3) float64, aligned frame (NaN where unknown)
    lo, hi : (3,) float64, aligned frame, m: its box

    Returns
    -------
    shape : "box" or "round"
    manhattan_fraction : float in [0, 1], capped at ``SMALL_OBJECT_CONFIDENCE``
        for a thing too small to judge
    """
    cos_m = np.cos(np.radians(MANHATTAN_NORMAL_DEG))
    known = np.isfinite(normals[:, 0])
    fraction = (
        float(np.mean(np.abs(normals[known]).max(axis=1) >= cos_m)) if known.any() else 1.0
    )
    # Normals at the sampling scale say little about a small thing's
    # shape: only an object a few cells wide is judged round.
    judged = float(np.min(hi[:2] - lo[:2])) >= ROUND_MIN_SIZE
    shape: Shape = "round" if judged and fraction < params.round_fraction else "box"
    if not judged:
        fraction = min(fraction, SMALL_OBJECT_CONFIDENCE)
    return shape, fraction


def _snap_faces(
    coords: NDArray[np.float64],
    normals: NDArray[np.float64],
    lo: NDArray[np.float64],
    hi: NDArray[np.float64],
) -> None:
    """Put each observed face on its samples: the median of the samples near
    the density edge whose normals face along the axis (in place).

    Eq. 5.1 finds where the density starts, which is the outer tail of the
    noise; the face itself is where its samples are.

    Parameters
    ----------
    coords : (n, 3) float64, aligned frame, m: the object's samples
    normals : (n, 3) float64, aligned frame (NaN where unknown)
    lo, hi : (3,) float64, aligned frame, m: its box, changed in place
    """
    cos = np.cos(np.radians(MANHATTAN_NORMAL_DEG))
    with np.errstate(invalid="ignore"):
        along = np.abs(normals) >= cos
    for axis in range(3):
        c = coords[:, axis]
        for side, edge in ((-1, lo[axis]), (1, hi[axis])):
            inward = (edge - c) * side
            near = along[:, axis] & (inward >= -FACE_SNAP_OUT) & (inward <= FACE_SNAP_IN)
            if near.sum() >= FACE_SNAP_MIN_SAMPLES:
                value = float(np.median(c[near]))
                if side < 0:
                    lo[axis] = min(value, hi[axis] - MIN_SIZE)
                else:
                    hi[axis] = max(value, lo[axis] + MIN_SIZE)


def faces_observed(
    points: NDArray[np.float64], lo: NDArray[np.float64], hi: NDArray[np.float64],
    tolerance: float, cell: float,
) -> list[str]:
    """Faces of the box ``[lo, hi]`` that samples cover (thesis 5.3: observed vs unseen).

    A face is covered when the samples within ``tolerance`` of its plane
    fall in at least ``MIN_FACE_COVERAGE`` of its cells of size ``cell``.

    Parameters
    ----------
    points : (n, 3) float64, aligned frame, m
    lo, hi : (3,) float64, aligned frame, m
    tolerance, cell : float, m

    Returns
    -------
    faces : list of face names, in the order of ``core.scene.FACE_NAMES``
    """
    observed: list[str] = []
    for axis in range(3):
        others = [k for k in range(3) if k != axis]
        n_cells = np.maximum(1, np.ceil((hi[others] - lo[others]) / cell)).astype(np.int64)
        for side, plane in ((-1, lo[axis]), (1, hi[axis])):
            near = np.abs(points[:, axis] - plane) <= tolerance
            if not near.any():
                continue
            uv = np.floor((points[near][:, others] - lo[others]) / cell).astype(np.int64)
            uv = np.clip(uv, 0, n_cells - 1)
            covered = len(np.unique(uv[:, 0] * n_cells[1] + uv[:, 1]))
            if covered >= MIN_FACE_COVERAGE * n_cells[0] * n_cells[1]:
                observed.append(face_name(axis, side))
    return observed


def wall_behind(
    box: Candidate, walls: tuple[Wall, ...], axis: int, side: int, reach: float
) -> Wall | None:
    """The nearest wall facing the box's ``side`` face along ``axis`` within ``reach``.

    The wall must face the box (``inward`` against ``side``), lie at most
    ``reach`` m beyond the face (or a quarter of that inside it) and span
    more than half of the box's width along it.
    """
    face = box.hi[axis] if side > 0 else box.lo[axis]
    other = 1 - axis
    best: Wall | None = None
    for wall in walls:
        if wall.axis_index != axis or wall.inward != -side:
            continue
        gap = (wall.offset - face) * side
        if -reach * 0.25 <= gap <= reach and min(box.hi[other], wall.end) - max(
            box.lo[other], wall.start
        ) > 0.5 * (box.hi[other] - box.lo[other]) and (
            best is None or abs(wall.offset - face) < abs(best.offset - face)
        ):
            best = wall
    return best


__all__ = ["face_name", "faces_observed", "fit_candidates", "wall_behind"]
