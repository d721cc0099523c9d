"""Free space and the unseen: in a depth frame, a box's side hidden behind
something nearer grows into space the camera did not see (thesis 5.3's
voxels). Aligned frame, metres."""

from __future__ import annotations

import numpy as np
from numpy.typing import NDArray
from scipy.spatial import cKDTree

from core.params import Parameters
from core.pipeline.objects.candidate import RoomBounds, _Box
from core.pipeline.objects.faces import _faces_observed

#: Rays traced for the free space of a depth frame; a slab of a box's growth
#: that is more than this fraction seen-free stops it.
FREE_SPACE_RAYS = 8_000
CARVE_FREE_FRACTION = 0.1
CARVE_MAX_RAY_COS = 0.6
#: A nearer sample within this angle of a line of sight hides what is behind, deg.
OCCLUDER_ANGLE_DEG = 2.0


def _is_back(box: _Box, axis: int, side: int, room: RoomBounds) -> bool:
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
    crossed free space up to (nearly) the sample (thesis 5.3's voxels)."""
    stride = max(1, len(points) // FREE_SPACE_RAYS)
    targets = points[::stride]
    lengths = np.linalg.norm(targets - viewpoint, axis=1)
    steps = int(np.ceil(float(lengths.max()) / voxel))
    free = np.zeros(tuple(dims), dtype=bool)
    fractions = (np.arange(steps) + 0.5) / steps
    for chunk in np.array_split(fractions, max(1, steps // 16)):
        # Stop a voxel and a half short of each surface.
        along = viewpoint + chunk[:, None, None] * (targets - viewpoint)[None, :, :]
        short = chunk[:, None] * lengths[None, :] < lengths[None, :] - 1.5 * voxel
        cells = np.floor((along[short] - origin) / voxel).astype(np.int64)
        ok = np.all((cells >= 0) & (cells < dims), axis=1)
        free[cells[ok, 0], cells[ok, 1], cells[ok, 2]] = True
    return free


def _carve_into_unseen(
    boxes: list[_Box],
    points: NDArray[np.float64],
    room: RoomBounds,
    params: Parameters,
    at_border: NDArray[np.bool_] | None,
) -> None:
    """A box partly hidden behind something nearer goes on into space the
    camera did not see: its unobserved side faces move outward, a voxel at a
    time, while the space there is hidden behind a nearer sample and not
    seen through (free voxels), at most doubling the box and at most
    ``max_attach_depth``. An occluder's silhouette is not the box's face."""
    if not boxes:
        return
    voxel = params.object_voxel
    viewpoint = np.asarray(room.viewpoint, dtype=np.float64)
    valid = np.isfinite(points).all(axis=1)
    pts = points[valid]
    lo_all = np.minimum(pts.min(axis=0), viewpoint) - voxel
    hi_all = np.maximum(pts.max(axis=0), viewpoint) + voxel
    dims = np.ceil((hi_all - lo_all) / voxel).astype(np.int64) + 1
    if int(np.prod(dims)) > 30_000_000:
        return
    free = _free_space(pts, viewpoint, voxel, lo_all, dims)
    # Directions of the samples from the camera, to ask what lies nearer
    # along a line of sight.
    stride = max(1, len(pts) // FREE_SPACE_RAYS)
    sub = pts[::stride]
    owner = np.full(len(points), -1, dtype=np.int64)
    for k, b in enumerate(boxes):
        owner[b.index] = k
    sub_owner = owner[valid][::stride]
    offsets = sub - viewpoint
    ranges = np.linalg.norm(offsets, axis=1)
    sight = cKDTree(offsets / ranges[:, None])
    chord = 2.0 * np.sin(np.radians(OCCLUDER_ANGLE_DEG) / 2.0)

    def hidden(point: NDArray[np.float64], own: int) -> bool:
        """Whether something else nearer stands on the line of sight to ``point``."""
        ray = point - viewpoint
        distance = float(np.linalg.norm(ray))
        near = np.asarray(sight.query_ball_point(ray / distance, chord), dtype=np.int64)
        if len(near) == 0:
            return False
        others = near[sub_owner[near] != own]
        return bool(np.any(ranges[others] < distance - 2.0 * voxel))

    tolerance = params.plane_tolerance
    max_steps = int(params.max_attach_depth / voxel)
    for number, box in enumerate(boxes):
        observed = set(_faces_observed(points[box.index], box.lo, box.hi, tolerance, voxel))
        # A box the border of the view cuts goes on outside the view.
        cut_by_view = at_border is not None and bool(at_border[box.index].any())
        ray = 0.5 * (box.lo + box.hi) - viewpoint
        ray[2] = 0.0
        ray /= max(float(np.linalg.norm(ray)), 1e-9)
        for axis in (0, 1):
            other = 1 - axis
            for side in (-1, 1):
                face = f"{'xyz'[axis]}{'+' if side > 0 else '-'}"
                if face in observed or face in box.inferred:
                    continue
                # Only the sides, across the line of sight, can be cut by a
                # nearer object's silhouette; the back is always unseen.
                if abs(ray[axis]) > CARVE_MAX_RAY_COS:
                    continue
                lo_c = np.floor((box.lo - lo_all) / voxel).astype(np.int64)
                hi_c = np.ceil((box.hi - lo_all) / voxel).astype(np.int64)
                lo_c = np.clip(lo_c, 0, dims - 1)
                hi_c = np.clip(hi_c, 1, dims)
                moved = 0
                # At most double what was seen: the hidden part is a guess.
                limit = min(max_steps, round((box.hi[axis] - box.lo[axis]) / voxel))
                for step in range(1, limit + 1):
                    layer = (hi_c[axis] - 1 + step) if side > 0 else (lo_c[axis] - step)
                    if not 0 <= layer < dims[axis]:
                        break
                    index: list[slice | int] = [slice(None)] * 3
                    index[axis] = layer
                    index[other] = slice(lo_c[other], hi_c[other])
                    index[2] = slice(lo_c[2], hi_c[2])
                    slab = free[tuple(index)]
                    if slab.size == 0 or slab.mean() > CARVE_FREE_FRACTION:
                        break
                    probes = []
                    for t in (0.1, 0.5, 0.9):
                        for h in (0.1, 0.5, 0.9):
                            probe = box.lo + np.array([t, t, h]) * (box.hi - box.lo)
                            probe[axis] = lo_all[axis] + (layer + 0.5) * voxel
                            probes.append(probe)
                    if not cut_by_view and not any(hidden(probe, number) for probe in probes):
                        break  # not seen, but not hidden either: no evidence
                    moved = step
                if moved:
                    if side > 0:
                        box.hi[axis] += moved * voxel
                    else:
                        box.lo[axis] -= moved * voxel
                    box.inferred.add(face)
