"""Step 11 of METHOD.md: objects as completed cuboids (thesis chapter 5).

Once floor, walls and ceiling are known, what is left inside the room is
objects. They are found as connected components on a voxel grid (thesis
5.1), split where two objects stand side by side (a stove beside a sink,
which thesis 5.4 could not separate) and where one stands on another (an
item on a table), and fitted with cuboids aligned with the Manhattan frame:
faces where the density along an axis changes sharply (eq. 5.1), completed by
the thesis's rules (5.2): gravity (an object stands on the floor or on the
object below it) and, when only the front is seen, the wall behind it. Curved
things get a tight, low-confidence cuboid flagged ``round``, or stay clutter
when small; objects never cut into walls, floor, ceiling or each other.

The stages live in their own modules: :mod:`.segmentation` (candidate
objects), :mod:`.faces` (face fitting), :mod:`.completion` (gravity and
walls), :mod:`.occlusion` (free space and the unseen), :mod:`.constraints`
(the room's shell, no overlaps).

All positions here are in the aligned frame, metres.
"""

from __future__ import annotations

import logging

import numpy as np
from numpy.typing import NDArray
from scipy import ndimage

from core.params import Parameters
from core.pipeline.objects.candidate import MIN_SIZE, RoomBounds, _Box
from core.pipeline.objects.completion import _complete, _merge_stacked_halves
from core.pipeline.objects.constraints import (
    MIN_OBJECT_CONFIDENCE,
    MIN_ROUND_CONFIDENCE,
    _clip_to_room,
    _separate,
)
from core.pipeline.objects.faces import (
    MANHATTAN_NORMAL_DEG,
    ROUND_MIN_SIZE,
    SLIVER,
    SMALL_OBJECT_CONFIDENCE,
    _faces_observed,
    _snap_faces,
)
from core.pipeline.objects.occlusion import _carve_into_unseen
from core.pipeline.objects.segmentation import (
    EDGE_BIN_VOXELS,
    ITEM_MAX,
    MIN_OBJECT_SAMPLES,
    _split_fine_gaps,
    _split_side_by_side,
    _split_stacked,
    density_edges,
)
from core.scene import FACE_NAMES, Cuboid

log = logging.getLogger(__name__)


def find_objects(
    points_aligned: NDArray[np.float64],
    normals_aligned: NDArray[np.float64],
    sigma: NDArray[np.float64],
    candidate: NDArray[np.bool_],
    room: RoomBounds,
    params: Parameters,
    at_border: NDArray[np.bool_] | None = None,
) -> tuple[tuple[Cuboid, ...], NDArray[np.int32]]:
    """Objects among the candidate samples, as completed cuboids (thesis chapter 5).

    Parameters
    ----------
    points_aligned : (K, 3) float64, aligned frame, m: every valid sample
    normals_aligned : (K, 3) float64, aligned frame (NaN where unknown)
    sigma : (K,) float64, m: each sample's expected noise
    candidate : (K,) bool: samples that are not structure nor outliers
    room : RoomBounds
    at_border : (K,) bool, optional: samples at the edge of a depth frame's view

    Returns
    -------
    cuboids : tuple of Cuboid, ids ``object_0``, ...
    object_of_sample : (K,) int32: index into ``cuboids`` of the cuboid each
        sample lies in (samples inside a cuboid, candidate or not), -1 if none
    """
    none = np.full(len(points_aligned), -1, dtype=np.int32)
    index = np.flatnonzero(candidate)
    voxel = params.object_voxel
    if len(index) == 0:
        return (), none
    pts = points_aligned[index]
    origin = pts.min(axis=0) - voxel
    cells = np.floor((pts - origin) / voxel).astype(np.int64)
    dims = cells.max(axis=0) + 2
    if int(np.prod(dims)) > 50_000_000:
        log.warning("object grid of %s voxels is too large; no objects", dims.tolist())
        return (), none
    occupied = np.zeros(tuple(dims), dtype=bool)
    occupied[cells[:, 0], cells[:, 1], cells[:, 2]] = True
    components, _ = ndimage.label(occupied, structure=np.ones((3, 3, 3)))
    part_grid = np.zeros(tuple(dims), dtype=np.int32)
    n_parts = 0
    for k, slices in enumerate(ndimage.find_objects(components), start=1):
        if slices is None:
            continue
        mask = components[slices] == k
        if mask.sum() < params.min_object_voxels:
            continue
        for stacked in _split_stacked(mask, round(ITEM_MAX / voxel)):
            for part in _split_side_by_side(stacked, voxel, params.split_jump):
                labelled, n_pieces = ndimage.label(part, structure=np.ones((3, 3, 3)))
                for piece in range(1, n_pieces + 1):
                    piece_mask = labelled == piece
                    if piece_mask.sum() < params.min_object_voxels:
                        continue
                    n_parts += 1
                    part_grid[slices][piece_mask] = n_parts
    part_of = part_grid[cells[:, 0], cells[:, 1], cells[:, 2]]
    # Small things touching each other (items side by side on a table) are
    # often apart by less than a voxel: look for gaps between their samples.
    for p in range(1, n_parts + 1):
        members = np.flatnonzero(part_of == p)
        if len(members) < 2 * MIN_OBJECT_SAMPLES:
            continue
        for fine in _split_fine_gaps(pts[members])[1:]:
            n_parts += 1
            part_of[members[fine]] = n_parts
    boxes: list[_Box] = []
    shapes: list[str] = []
    manhattan: list[float] = []
    cos_m = np.cos(np.radians(MANHATTAN_NORMAL_DEG))
    bin_width = voxel * EDGE_BIN_VOXELS
    for p in range(1, n_parts + 1):
        members = index[part_of == p]
        if len(members) < MIN_OBJECT_SAMPLES:
            continue
        coords = points_aligned[members]
        lo = np.empty(3)
        hi = np.empty(3)
        for axis in range(3):
            lo[axis], hi[axis] = density_edges(
                coords, axis, bin_width, voxel, params.edge_gamma
            )
        normals = normals_aligned[members]
        _snap_faces(coords, normals, lo, hi)
        if hi[0] - lo[0] < SLIVER and hi[1] - lo[1] < SLIVER:
            continue  # what was seen is a sliver, not an object
        known = np.isfinite(normals[:, 0])
        fraction = (
            float(np.mean(np.abs(normals[known]).max(axis=1) >= cos_m)) if known.any() else 1.0
        )
        # Normals at the sampling scale say little about a small thing's
        # shape: only an object a few cells wide is judged round.
        judged = float(np.min(hi[:2] - lo[:2])) >= ROUND_MIN_SIZE
        shape = "round" if judged and fraction < params.round_fraction else "box"
        if not judged:
            fraction = min(fraction, SMALL_OBJECT_CONFIDENCE)
        if shape == "round" and float(np.prod(hi - lo)) < params.min_round_volume:
            continue  # small and curved: clutter, not forced into a box
        boxes.append(_Box(lo, hi, members, set()))
        shapes.append(shape)
        manhattan.append(fraction)

    boxes, shapes, manhattan = _merge_stacked_halves(boxes, shapes, manhattan, params)
    _complete(boxes, room, params, points_aligned)
    if room.viewpoint is not None:
        _carve_into_unseen(boxes, points_aligned, room, params, at_border)
    for box in boxes:
        _clip_to_room(box, room)
    strength = [float(np.prod(b.hi - b.lo)) * m for b, m in zip(boxes, manhattan, strict=True)]
    _separate(boxes, strength)

    cuboids: list[Cuboid] = []
    kept: list[int] = []
    tolerance = params.plane_tolerance

    def faces_and_confidence(i: int) -> tuple[list[str], float]:
        box = boxes[i]
        band = tolerance + 2.0 * float(np.median(sigma[box.index]))
        seen = _faces_observed(points_aligned[box.index], box.lo, box.hi, band, voxel)
        seen = [f for f in seen if f not in box.inferred]
        confidence = manhattan[i] * (0.5 + 0.5 * min(1.0, len(seen) / 3.0))
        if shapes[i] == "round":
            confidence = min(confidence, 0.4)
        if box.guessed:
            confidence *= 0.5
        return seen, float(np.clip(confidence, 0.0, 1.0))

    for i, box in enumerate(boxes):
        size = box.hi - box.lo
        if np.any(size < MIN_SIZE):
            continue
        thin = min(size[0], size[1]) < 2 * voxel
        if thin and size[2] >= params.wall_min_height and box.attached_to is None:
            continue  # a tall, thin, free-standing surface: a wall fragment
        floor_confidence = MIN_ROUND_CONFIDENCE if shapes[i] == "round" else MIN_OBJECT_CONFIDENCE
        if faces_and_confidence(i)[1] < floor_confidence:
            continue  # too little of a box in it: clutter
        kept.append(i)
    rename = {f"#{i}": f"object_{k}" for k, i in enumerate(kept)}

    def resolve(support: str | None) -> str | None:
        # A dropped support hands its object down to what it stood on.
        seen: set[str] = set()
        while support is not None and support.startswith("#") and support not in rename:
            if support in seen:
                return None
            seen.add(support)
            support = boxes[int(support[1:])].supported_by
        return rename.get(support, support) if support else None

    for k, i in enumerate(kept):
        box = boxes[i]
        supported = resolve(box.supported_by)
        # It stands on its support as that finally is (a dropped support
        # hands it down; separation may have lowered a support's top).
        if supported is None or supported == "floor":
            box.lo[2] = room.floor_z
        else:
            box.lo[2] = min(boxes[kept[int(supported.split("_")[1])]].hi[2], box.hi[2] - MIN_SIZE)
        observed, confidence = faces_and_confidence(i)
        inferred = [f for f in FACE_NAMES if f not in observed]
        cuboids.append(
            Cuboid(
                id=f"object_{k}",
                center=tuple(float(v) for v in 0.5 * (box.lo + box.hi)),  # type: ignore[arg-type]
                size=tuple(float(v) for v in box.hi - box.lo),  # type: ignore[arg-type]
                label="object",
                observed_faces=len(observed),
                confidence=round(confidence, 4),
                attached_to=box.attached_to,
                faces_observed=tuple(observed),
                faces_inferred=tuple(inferred),
                supported_by=supported,
                shape=shapes[i],  # type: ignore[arg-type]
            )
        )
    object_of_sample = none.copy()
    margin = tolerance
    for k, cuboid in enumerate(cuboids):
        lo = cuboid.lo - margin
        hi = cuboid.hi + margin
        inside = np.all((points_aligned >= lo) & (points_aligned <= hi), axis=1)
        object_of_sample[inside & (object_of_sample < 0)] = k
    return tuple(cuboids), object_of_sample


__all__ = ["EDGE_BIN_VOXELS", "RoomBounds", "density_edges", "find_objects"]
