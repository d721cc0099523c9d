"""Faces of a candidate's box: put on their samples, observed or not, and the
wall behind one (thesis 5.2, 5.3). Aligned frame, metres."""

from __future__ import annotations

import numpy as np
from numpy.typing import NDArray

from core.pipeline.objects.candidate import MIN_SIZE, _Box
from core.scene import Wall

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


def _faces_observed(
    points: NDArray[np.float64], lo: NDArray[np.float64], hi: NDArray[np.float64],
    tolerance: float, cell: float,
) -> list[str]:
    """Faces of the box ``[lo, hi]`` that samples cover (thesis 5.3: observed vs unseen)."""
    observed: list[str] = []
    for axis in range(3):
        others = [k for k in range(3) if k != axis]
        n_cells = np.maximum(1, np.ceil((hi[others] - lo[others]) / cell)).astype(np.int64)
        for side, plane in (("-", lo[axis]), ("+", hi[axis])):
            near = np.abs(points[:, axis] - plane) <= tolerance
            if not near.any():
                continue
            uv = np.floor((points[near][:, others] - lo[others]) / cell).astype(np.int64)
            uv = np.clip(uv, 0, n_cells - 1)
            covered = len(np.unique(uv[:, 0] * n_cells[1] + uv[:, 1]))
            if covered >= MIN_FACE_COVERAGE * n_cells[0] * n_cells[1]:
                observed.append(f"{'xyz'[axis]}{side}")
    return observed


def _wall_behind(
    box: _Box, walls: tuple[Wall, ...], axis: int, side: int, reach: float
) -> Wall | None:
    """The nearest wall facing the box's ``side`` face along ``axis`` within ``reach``."""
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
