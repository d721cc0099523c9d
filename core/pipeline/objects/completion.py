"""Completing a box by the thesis's rules (5.2): gravity and walls.

An object stands on the floor or on the object whose top carries it; a face
close to a wall goes against it, and an object seen only from the front
reaches back to the wall behind it. One object seen in two parts one above
the other is first merged. Aligned frame, metres.
"""

from __future__ import annotations

import numpy as np
from numpy.typing import NDArray

from core.params import Parameters
from core.pipeline.objects.candidate import RoomBounds, _Box
from core.pipeline.objects.faces import _wall_behind
from core.pipeline.objects.occlusion import _is_back

#: An object's bottom this far above the floor, m, with no support found
#: under it, looks for a support top within this distance beside it, m.
FLOATING = 0.15
NEAR_SUPPORT = 0.3
#: A support's samples within this of its top, on cells of this size over
#: the object's footprint grown by this ring, must cover this fraction, m.
CARRY_BAND = 0.05
CARRY_CELL = 0.1
CARRY_RING = 0.1
CARRY_FRACTION = 0.35
#: Depth given to an object seen only from the front with no wall behind, m.
DEFAULT_DEPTH = 0.5
#: Parts one above the other whose footprints overlap this much (IoU) are
#: one object.
MERGE_FOOTPRINT_IOU = 0.5
#: An object's bottom within this of a support's top stands on it, m.
SUPPORT_GAP = 0.25


def _carries(support: _Box, box: _Box, points: NDArray[np.float64]) -> bool:
    """Whether ``support``'s top is really under ``box``: its samples at its top
    height cover enough of ``box``'s footprint and a ring around it (the
    footprint itself is hidden under what stands there). Chairs' seats
    half under a table top do not carry it; the table carries the cup.
    """
    own = points[support.index]
    top = own[:, 2] >= support.hi[2] - CARRY_BAND
    lo = box.lo[:2] - CARRY_RING
    hi = box.hi[:2] + CARRY_RING
    n = np.maximum(1, np.ceil((hi - lo) / CARRY_CELL)).astype(np.int64)
    xy = own[top, :2]
    inside = np.all((xy >= lo) & (xy < hi), axis=1)
    cells = np.floor((xy[inside] - lo) / CARRY_CELL).astype(np.int64)
    covered = len(np.unique(cells[:, 0] * n[1] + cells[:, 1])) if len(cells) else 0
    return covered >= CARRY_FRACTION * n[0] * n[1]


def _merge_stacked_halves(
    boxes: list[_Box], shapes: list[str], manhattan: list[float], params: Parameters
) -> tuple[list[_Box], list[str], list[float]]:
    """One object seen in two parts one above the other (a table top above its
    legs and the chairs' seats, when the legs are hidden) is merged: the upper
    part starts where the lower ends and their footprints mostly coincide.
    An item on a table is far smaller than the table, so it stays apart."""
    merged = True
    while merged:
        merged = False
        for i, upper in enumerate(boxes):
            for j, lower in enumerate(boxes):
                if i == j or abs(upper.lo[2] - lower.hi[2]) > params.object_voxel * 1.5:
                    continue
                overlap = np.maximum(
                    np.minimum(upper.hi[:2], lower.hi[:2]) - np.maximum(upper.lo[:2], lower.lo[:2]),
                    0.0,
                )
                inter = float(np.prod(overlap))
                union = float(np.prod(upper.hi[:2] - upper.lo[:2])) + float(
                    np.prod(lower.hi[:2] - lower.lo[:2])
                ) - inter
                if union <= 0 or inter / union < MERGE_FOOTPRINT_IOU:
                    continue
                lower.lo = np.minimum(lower.lo, upper.lo)
                lower.hi = np.maximum(lower.hi, upper.hi)
                lower.index = np.concatenate([lower.index, upper.index])
                manhattan[j] = max(manhattan[j], manhattan[i])
                if shapes[i] == "box":
                    shapes[j] = "box"
                del boxes[i], shapes[i], manhattan[i]
                merged = True
                break
            if merged:
                break
    return boxes, shapes, manhattan


def _complete(
    boxes: list[_Box], room: RoomBounds, params: Parameters, points: NDArray[np.float64]
) -> None:
    """Thesis 5.2: gravity and walls complete what the sensor did not see."""
    order = sorted(range(len(boxes)), key=lambda i: boxes[i].lo[2])
    for rank, i in enumerate(order):
        box = boxes[i]
        # Gravity: stand on the highest object top below, else on the floor.
        support_z, support = room.floor_z, "floor"
        for j in order[:rank]:
            other = boxes[j]
            overlap = np.minimum(box.hi[:2], other.hi[:2]) - np.maximum(box.lo[:2], other.lo[:2])
            area = float(np.prod(np.maximum(overlap, 0.0)))
            own = float(np.prod(box.hi[:2] - box.lo[:2]))
            if (
                area > 0.3 * own
                and other.hi[2] <= box.lo[2] + params.attach_distance
                and other.hi[2] >= box.lo[2] - SUPPORT_GAP
                and other.hi[2] > support_z
                and _carries(other, box, points)
            ):
                support_z, support = float(other.hi[2]), f"#{j}"
        if support == "floor" and box.lo[2] - room.floor_z > FLOATING:
            # Nothing found under a raised object: the top it rests on may be
            # partly hidden (behind what stands on it). Take the nearest top
            # at its bottom's height and extend that support under it.
            best_gap, best_j = NEAR_SUPPORT, -1
            for j in order[:rank]:
                other = boxes[j]
                if abs(other.hi[2] - box.lo[2]) > params.attach_distance:
                    continue
                # Only a smaller thing rests on a partly hidden top (a cup on
                # a table); a table top does not rest on a chair beside it.
                if np.prod(box.hi[:2] - box.lo[:2]) > 0.5 * np.prod(other.hi[:2] - other.lo[:2]):
                    continue
                gap = np.maximum(np.maximum(other.lo[:2] - box.hi[:2], box.lo[:2] - other.hi[:2]),
                                 0.0)
                if float(gap.max()) < best_gap:
                    best_gap, best_j = float(gap.max()), j
            if best_j >= 0:
                other = boxes[best_j]
                other.lo[:2] = np.minimum(other.lo[:2], box.lo[:2])
                other.hi[:2] = np.maximum(other.hi[:2], box.hi[:2])
                support_z, support = float(other.hi[2]), f"#{best_j}"
        if box.lo[2] - support_z > 1e-9:
            box.inferred.add("z-")
        box.lo[2] = support_z
        box.supported_by = support
        # Walls: a face close to a wall goes against it; an object seen only
        # from the front (thin along an axis) reaches back to the wall behind.
        for axis in (0, 1):
            thin = box.hi[axis] - box.lo[axis] < 2 * params.object_voxel
            for side in (-1, 1):
                face = f"{'xyz'[axis]}{'+' if side > 0 else '-'}"
                back = _is_back(box, axis, side, room)
                near = _wall_behind(box, room.walls, axis, side, params.attach_distance)
                if near is None and thin and back:
                    near = _wall_behind(box, room.walls, axis, side, params.max_attach_depth)
                if near is not None:
                    if side > 0:
                        box.hi[axis] = near.offset
                    else:
                        box.lo[axis] = near.offset
                    box.inferred.add(face)
                    box.attached_to = box.attached_to or near.id
                elif thin and back and room.viewpoint is not None:
                    # Only the front was seen and no wall stands behind it:
                    # give it a furniture's depth, no more than its width.
                    width = box.hi[1 - axis] - box.lo[1 - axis]
                    depth = float(np.clip(width, params.object_voxel * 2, DEFAULT_DEPTH))
                    if side > 0:
                        box.hi[axis] = box.lo[axis] + depth
                    else:
                        box.lo[axis] = box.hi[axis] - depth
                    box.inferred.add(face)
                    box.guessed = True
                    thin = False
