"""Free space and the unseen (thesis 5.3's voxels), aligned frame, m.

The rays from the camera to its samples cross free space; what lies behind a
nearer sample on a line of sight was not seen. :func:`carve_into_unseen` is
the stage: a box partly hidden behind something nearer, or cut by the border
of the view, grows into space the camera did not see.
"""

from __future__ import annotations

from collections.abc import Callable
from dataclasses import dataclass

import numpy as np
from numpy.typing import NDArray
from scipy.spatial import cKDTree

from manhattan_mesh.core.params import Parameters
from manhattan_mesh.core.pipeline.objects.candidate import Candidate, RoomBounds
from manhattan_mesh.core.pipeline.objects.faces import face_name, faces_observed

#: Rays traced for the free space of a depth frame; a slab of a box's growth
#: that is more than this fraction seen-free stops it.
FREE_SPACE_RAYS = 8_000
CARVE_FREE_FRACTION = 0.1
#: Only a side across the line of sight grows: the horizontal line of sight
#: to the box's centre makes a cosine of at most this with the side's axis.
CARVE_MAX_RAY_COS = 0.6
#: A nearer sample within this angle of a line of sight hides what is behind, deg.
OCCLUDER_ANGLE_DEG = 2.0
#: Voxels of the free-space grid above which nothing is carved (memory).
MAX_FREE_GRID_VOXELS = 30_000_000
#: Probes of a slab, as fractions of the box along its width (both
#: horizontal axes) and its height.
PROBE_FRACTIONS = (0.1, 0.5, 0.9)


@dataclass(frozen=True, slots=True, eq=False)
class _FreeGrid:
    """The voxels the sensor saw through.

    Attributes
    ----------
    origin : (3,) float64, aligned frame, m: the grid's lowest corner
    voxel : float, m
    dims : (3,) int64: the grid's size in voxels
    free : (nx, ny, nz) bool: seen through
    """

    origin: NDArray[np.float64]
    voxel: float
    dims: NDArray[np.int64]
    free: NDArray[np.bool_]


@dataclass(frozen=True, slots=True, eq=False)
class _LinesOfSight:
    """The directions of (a subset of) the samples from the camera, to ask
    what lies nearer along a line of sight.

    Attributes
    ----------
    viewpoint : (3,) float64, aligned frame, m
    tree : cKDTree of the samples' unit directions from ``viewpoint``
    ranges : (S,) float64, m: each sample's distance from ``viewpoint``
    owner : (S,) int64: the candidate each sample belongs to (its position
        in the list of candidates), -1 if none
    chord : float: ``OCCLUDER_ANGLE_DEG`` as a chord of the unit sphere
    voxel : float, m
    """

    viewpoint: NDArray[np.float64]
    tree: cKDTree
    ranges: NDArray[np.float64]
    owner: NDArray[np.int64]
    chord: float
    voxel: float

    def hide(self, point: NDArray[np.float64], own: int) -> bool:
        """Whether something else nearer stands on the line of sight to ``point``.

        Parameters
        ----------
        point : (3,) float64, aligned frame, m
        own : int: the candidate asking, whose own samples do not hide it
        """
        ray = point - self.viewpoint
        distance = float(np.linalg.norm(ray))
        near = np.asarray(self.tree.query_ball_point(ray / distance, self.chord), dtype=np.int64)
        if len(near) == 0:
            return False
        others = near[self.owner[near] != own]
        return bool(np.any(self.ranges[others] < distance - 2.0 * self.voxel))


def is_back(box: Candidate, axis: int, side: int, room: RoomBounds) -> bool:
    """Whether the ``side`` face along ``axis`` faces away from the sensor (its back)."""
    if room.viewpoint is None:
        return True
    center = 0.5 * (box.lo[axis] + box.hi[axis])
    return bool((center - room.viewpoint[axis]) * side > 0)


def _free_space(
    points: NDArray[np.float64], viewpoint: NDArray[np.float64], voxel: float,
    origin: NDArray[np.float64], dims: NDArray[np.int64],
) -> NDArray[np.bool_]:
    """Voxels the sensor saw through: every ray from the camera to a sample
    crossed free space up to (nearly) the sample (thesis 5.3's voxels).

    Parameters
    ----------
    points : (N, 3) float64, aligned frame, m: finite samples
    viewpoint, origin : (3,) float64, aligned frame, m
    dims : (3,) int64: the grid's size in voxels

    Returns
    -------
    free : (nx, ny, nz) bool
    """
    stride = max(1, len(points) // FREE_SPACE_RAYS)
    targets = points[::stride]
    lengths = np.linalg.norm(targets - viewpoint, axis=1)
    steps = int(np.ceil(float(lengths.max()) / voxel))
    free = np.zeros(int(np.prod(dims)), dtype=bool)
    fractions = (np.arange(steps) + 0.5) / steps
    offsets_voxels = ((targets - viewpoint) / voxel).astype(np.float32)
    start = ((viewpoint - origin) / voxel).astype(np.float32)
    dims32 = dims.astype(np.int32)
    reach = lengths - 1.5 * voxel
    for chunk in np.array_split(fractions, max(1, steps // 16)):
        # Stop a voxel and a half short of each surface.
        short = chunk[:, None] * lengths[None, :] < reach[None, :]
        ray, target = np.nonzero(short)
        # In voxel units from the grid's corner, in float32 (a ray's cells, not
        # its millimetres, matter): half the memory traffic of float64.
        along = start + chunk[ray, None].astype(np.float32) * offsets_voxels[target]
        cells = along.astype(np.int32)
        ok = np.all((along >= 0) & (cells < dims32), axis=1)
        cells = cells[ok]
        free[(cells[:, 0] * dims32[1] + cells[:, 1]) * dims32[2] + cells[:, 2]] = True
    return free.reshape(tuple(dims))


def _free_grid(
    pts: NDArray[np.float64], viewpoint: NDArray[np.float64], voxel: float
) -> _FreeGrid | None:
    """The free space on a grid holding the samples and the camera; None
    when the grid would exceed ``MAX_FREE_GRID_VOXELS``.

    Parameters
    ----------
    pts : (N, 3) float64, aligned frame, m: the finite samples
    viewpoint : (3,) float64, aligned frame, m
    """
    lo_all = np.minimum(pts.min(axis=0), viewpoint) - voxel
    hi_all = np.maximum(pts.max(axis=0), viewpoint) + voxel
    dims = np.ceil((hi_all - lo_all) / voxel).astype(np.int64) + 1
    if int(np.prod(dims)) > MAX_FREE_GRID_VOXELS:
        return None
    return _FreeGrid(lo_all, voxel, dims, _free_space(pts, viewpoint, voxel, lo_all, dims))


def _lines_of_sight(
    points: NDArray[np.float64],
    valid: NDArray[np.bool_],
    candidates: list[Candidate],
    viewpoint: NDArray[np.float64],
    voxel: float,
) -> _LinesOfSight:
    """The lines of sight to every ``FREE_SPACE_RAYS``-th finite sample.

    Parameters
    ----------
    points : (K, 3) float64, aligned frame, m: every sample
    valid : (K,) bool: the finite ones
    """
    pts = points[valid]
    stride = max(1, len(pts) // FREE_SPACE_RAYS)
    sub = pts[::stride]
    owner = np.full(len(points), -1, dtype=np.int64)
    for k, b in enumerate(candidates):
        owner[b.index] = k
    offsets = sub - viewpoint
    ranges = np.linalg.norm(offsets, axis=1)
    return _LinesOfSight(
        viewpoint=viewpoint,
        tree=cKDTree(offsets / ranges[:, None]),
        ranges=ranges,
        owner=owner[valid][::stride],
        chord=2.0 * np.sin(np.radians(OCCLUDER_ANGLE_DEG) / 2.0),
        voxel=voxel,
    )


def carve_into_unseen(
    candidates: list[Candidate],
    points: NDArray[np.float64],
    room: RoomBounds,
    params: Parameters,
    at_border: NDArray[np.bool_] | None,
) -> None:
    """A box partly hidden behind something nearer goes on into space the
    camera did not see (in place).

    Its unobserved side faces move outward, a voxel at a time, while the
    space there is hidden behind a nearer sample and not seen through (free
    voxels), at most doubling the box and at most ``max_attach_depth``. An
    occluder's silhouette is not the box's face.

    Parameters
    ----------
    candidates : list of Candidate
    points : (K, 3) float64, aligned frame, m: every sample (NaN where invalid)
    room : RoomBounds, with a viewpoint
    params : Parameters
    at_border : (K,) bool, optional: samples at the edge of the frame's view
    """
    if not candidates:
        return
    voxel = params.object_voxel
    viewpoint = np.asarray(room.viewpoint, dtype=np.float64)
    valid = np.asarray(np.isfinite(points).all(axis=1))
    # The free space and the lines of sight are built when a first face needs
    # them: most views leave no side face to carve.
    grid: _FreeGrid | None = None
    sight: _LinesOfSight | None = None
    max_steps = int(params.max_attach_depth / voxel)
    for number, box in enumerate(candidates):
        observed = set(faces_observed(points[box.index], box.lo, box.hi,
                                      params.plane_tolerance, voxel))
        # A box the border of the view cuts goes on outside the view.
        cut_by_view = at_border is not None and bool(at_border[box.index].any())
        ray = 0.5 * (box.lo + box.hi) - viewpoint
        ray[2] = 0.0
        ray /= max(float(np.linalg.norm(ray)), 1e-9)
        for axis in (0, 1):
            for side in (-1, 1):
                face = face_name(axis, side)
                if face in observed or face in box.inferred:
                    continue
                # Only the sides, across the line of sight, can be cut by a
                # nearer object's silhouette; the back is always unseen.
                if abs(ray[axis]) > CARVE_MAX_RAY_COS:
                    continue
                if grid is None or sight is None:
                    grid = _free_grid(points[valid], viewpoint, voxel)
                    if grid is None:
                        return
                    sight = _lines_of_sight(points, valid, candidates, viewpoint, voxel)
                moved = _unseen_steps(box, number, axis, side, grid, sight, cut_by_view,
                                      max_steps)
                if moved:
                    if side > 0:
                        box.hi[axis] += moved * voxel
                    else:
                        box.lo[axis] -= moved * voxel
                    box.inferred.add(face)


def _unseen_steps(
    box: Candidate,
    number: int,
    axis: int,
    side: int,
    grid: _FreeGrid,
    sight: _LinesOfSight,
    cut_by_view: bool,
    max_steps: int,
) -> int:
    """How many voxels the box's ``side`` face along ``axis`` can move into the unseen.

    Each step's slab must be (nearly) not seen through and, unless the view's
    border cuts the box, hidden behind something nearer; at most double what
    was seen (the hidden part is a guess), at most ``max_steps``.

    Parameters
    ----------
    number : int: the box's position in the list of candidates
    """
    voxel = grid.voxel
    other = 1 - axis
    lo_c = np.floor((box.lo - grid.origin) / voxel).astype(np.int64)
    hi_c = np.ceil((box.hi - grid.origin) / voxel).astype(np.int64)
    lo_c = np.clip(lo_c, 0, grid.dims - 1)
    hi_c = np.clip(hi_c, 1, grid.dims)
    moved = 0
    limit = min(max_steps, round((box.hi[axis] - box.lo[axis]) / voxel))
    for step in range(1, limit + 1):
        layer = (hi_c[axis] - 1 + step) if side > 0 else (lo_c[axis] - step)
        if not 0 <= layer < grid.dims[axis]:
            break
        index: list[slice | int] = [slice(None)] * 3
        index[axis] = layer
        index[other] = slice(lo_c[other], hi_c[other])
        index[2] = slice(lo_c[2], hi_c[2])
        slab = grid.free[tuple(index)]
        if slab.size == 0 or slab.mean() > CARVE_FREE_FRACTION:
            break
        probes = _slab_probes(box, axis, grid.origin[axis] + (layer + 0.5) * voxel)
        if not cut_by_view and not any(sight.hide(probe, number) for probe in probes):
            break  # not seen, but not hidden either: no evidence
        moved = step
    return moved


def _slab_probes(box: Candidate, axis: int, at: float) -> list[NDArray[np.float64]]:
    """Points spread over the box's cross-section, moved to ``at`` along ``axis``.

    Returns
    -------
    probes : list of (3,) float64, aligned frame, m
    """
    probes = []
    for t in PROBE_FRACTIONS:
        for h in PROBE_FRACTIONS:
            probe = box.lo + np.array([t, t, h]) * (box.hi - box.lo)
            probe[axis] = at
            probes.append(probe)
    return probes


#: A slab at a side of a fused map's box that is more than this share free
#: space (a ray crossed it in some frame) is not the box's; probes per side
#: of a slab's grid, at most.
TRIM_FREE_FRACTION = 0.5
TRIM_PROBES = 8


def trim_free_space(
    candidates: list[Candidate],
    points: NDArray[np.float64],
    is_free: Callable[[NDArray[np.float64]], NDArray[np.bool_]],
    cell: float,
) -> None:
    """A fused map's boxes give up the space its rays passed through (in place).

    A box's completed sides (gravity, a wall behind) may reach into space that
    another frame saw through: there is nothing there. Each horizontal side
    moves inward a free voxel at a time while the slab there holds none of
    the box's own samples and more than ``TRIM_FREE_FRACTION`` of it is
    free, keeping at least one voxel of the box.

    Parameters
    ----------
    candidates : list of Candidate
    points : (K, 3) float64, aligned frame, m: every sample
    is_free : callable((P, 3) aligned points) -> (P,) bool
    cell : float, m: the free space's voxel
    """
    fractions = (np.arange(TRIM_PROBES) + 0.5) / TRIM_PROBES
    for box in candidates:
        own = points[box.index]
        for axis in (0, 1):
            other = 1 - axis
            for side in (-1, 1):
                while box.hi[axis] - box.lo[axis] > 2.0 * cell:
                    if side > 0:
                        a, b = box.hi[axis] - cell, box.hi[axis]
                    else:
                        a, b = box.lo[axis], box.lo[axis] + cell
                    if bool(((own[:, axis] >= a) & (own[:, axis] <= b)).any()):
                        break
                    u = box.lo[other] + fractions * (box.hi[other] - box.lo[other])
                    v = box.lo[2] + fractions * (box.hi[2] - box.lo[2])
                    uu, vv = np.meshgrid(u, v, indexing="ij")
                    probes = np.empty((uu.size, 3))
                    probes[:, axis] = 0.5 * (a + b)
                    probes[:, other] = uu.ravel()
                    probes[:, 2] = vv.ravel()
                    if float(np.mean(is_free(probes))) <= TRIM_FREE_FRACTION:
                        break
                    if side > 0:
                        box.hi[axis] -= cell
                    else:
                        box.lo[axis] += cell


__all__ = ["carve_into_unseen", "is_back", "trim_free_space"]
