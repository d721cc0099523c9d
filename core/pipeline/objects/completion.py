"""Completing a box by the thesis's rules (5.2): gravity and walls, aligned frame, m.

An object stands on the floor or on the object whose top carries it; a face
close to a wall goes against it, and an object seen only from the front
reaches back to the wall behind it. Before that, one object seen in two
parts one above the other is merged (:func:`merge_stacked_halves`).
:func:`complete` is the stage.
"""

from __future__ import annotations

import numpy as np
from numpy.typing import NDArray

from manhattan_mesh.core.params import Parameters
from manhattan_mesh.core.pipeline.objects.candidate import (
    FLOOR,
    SEAT_SIZED,
    Candidate,
    Ground,
    RoomBounds,
)
from manhattan_mesh.core.pipeline.objects.faces import face_name, wall_behind
from manhattan_mesh.core.pipeline.objects.occlusion import is_back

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
#: Parts one above the other are also one object when together they are
#: seat-sized (``SEAT_SIZED``) and the smaller's footprint lies this much
#: inside the other's (a chair's back above its seat; a cup on a table is apart).
MERGE_CONTAINED = 0.5
#: An object's bottom within this of a support's top stands on it, m.
SUPPORT_GAP = 0.25
#: A support's top overlaps more than this fraction of the footprint of
#: what stands on it.
SUPPORT_OVERLAP = 0.3
#: What rests on a partly hidden top has at most this fraction of its
#: footprint, and grows it by at most this fraction when taken in.
HIDDEN_SUPPORT_AREA = 0.5
HIDDEN_GROWTH = 0.25
#: Parts one above the other are halves of one object when the upper starts
#: within this many voxels of where the lower ends.
MERGE_GAP_VOXELS = 1.5


def merge_stacked_halves(candidates: list[Candidate], params: Parameters) -> list[Candidate]:
    """One object seen in two parts one above the other (a table top above its
    legs and the chairs' seats, when the legs are hidden) is merged: the upper
    part starts where the lower ends and their footprints mostly coincide.
    An item on a table is far smaller than the table, so it stays apart.

    The lower part takes in the upper (in place), which leaves ``candidates``;
    the pairs are looked for again from the start after each merge.
    """
    while (pair := _stacked_pair(candidates, params.object_voxel)) is not None:
        upper, lower = pair
        lower.lo = np.minimum(lower.lo, upper.lo)
        lower.hi = np.maximum(lower.hi, upper.hi)
        lower.index = np.concatenate([lower.index, upper.index])
        lower.manhattan_fraction = max(lower.manhattan_fraction, upper.manhattan_fraction)
        if upper.shape == "box":
            lower.shape = "box"
        candidates.remove(upper)
    return candidates


def _stacked_pair(
    candidates: list[Candidate], voxel: float
) -> tuple[Candidate, Candidate] | None:
    """The first (upper, lower) pair of halves of one object, None if none."""
    for upper in candidates:
        for lower in candidates:
            if upper is lower or abs(upper.lo[2] - lower.hi[2]) > voxel * MERGE_GAP_VOXELS:
                continue
            overlap = np.maximum(
                np.minimum(upper.hi[:2], lower.hi[:2]) - np.maximum(upper.lo[:2], lower.lo[:2]),
                0.0,
            )
            inter = float(np.prod(overlap))
            union = float(np.prod(upper.hi[:2] - upper.lo[:2])) + float(
                np.prod(lower.hi[:2] - lower.lo[:2])
            ) - inter
            smaller = min(float(np.prod(upper.hi[:2] - upper.lo[:2])),
                          float(np.prod(lower.hi[:2] - lower.lo[:2])))
            span = np.maximum(upper.hi[:2], lower.hi[:2]) - np.minimum(upper.lo[:2], lower.lo[:2])
            # A chair's back on its seat: one inside the other's outline,
            # together no bigger than a seat.
            seat_sized = (float(span.max()) <= SEAT_SIZED
                          and inter >= MERGE_CONTAINED * smaller)
            if union <= 0 or (inter / union < MERGE_FOOTPRINT_IOU and not seat_sized):
                continue
            return upper, lower
    return None


def complete(
    candidates: list[Candidate], room: RoomBounds, params: Parameters,
    points: NDArray[np.float64],
) -> None:
    """Thesis 5.2: gravity and walls complete what the sensor did not see (in place).

    From the lowest bottom up, each candidate stands on what is under it,
    then goes against the walls behind it.

    Parameters
    ----------
    candidates : list of Candidate
    room : RoomBounds
    params : Parameters
    points : (K, 3) float64, aligned frame, m: every sample
    """
    order = sorted(range(len(candidates)), key=lambda i: candidates[i].lo[2])
    for rank, i in enumerate(order):
        below = [candidates[j] for j in order[:rank]]
        _stand(candidates[i], below, room, params, points)
        _against_walls(candidates[i], room, params)


def _stand(
    box: Candidate, below: list[Candidate], room: RoomBounds, params: Parameters,
    points: NDArray[np.float64],
) -> None:
    """Gravity: stand on the highest object top below that carries it, else on
    the floor (in place). ``below`` are the candidates done before it.

    Parameters
    ----------
    points : (K, 3) float64, aligned frame, m: every sample
    """
    support_z = room.floor_z
    support: Candidate | Ground = FLOOR
    for other in below:
        overlap = np.minimum(box.hi[:2], other.hi[:2]) - np.maximum(box.lo[:2], other.lo[:2])
        area = float(np.prod(np.maximum(overlap, 0.0)))
        own = float(np.prod(box.hi[:2] - box.lo[:2]))
        if (
            area > SUPPORT_OVERLAP * own
            and other.hi[2] <= box.lo[2] + params.attach_distance
            and other.hi[2] >= box.lo[2] - SUPPORT_GAP
            and other.hi[2] > support_z
            and _carries(other, box, points)
        ):
            support_z, support = float(other.hi[2]), other
    if support is FLOOR and box.lo[2] - room.floor_z > FLOATING:
        # Nothing found under a raised object: the top it rests on may be
        # hidden under it (a shelf unit on a desk hides the desk's top).
        # A top at its bottom's height under enough of it carries it; else
        # take the nearest top beside it and extend that support under it.
        under = _top_under(box, below, params)
        if under is not None:
            support_z, support = float(under.hi[2]), under
        hidden = None if under is not None else _hidden_support(box, below, params)
        if hidden is not None:
            hidden.lo[:2] = np.minimum(hidden.lo[:2], box.lo[:2])
            hidden.hi[:2] = np.maximum(hidden.hi[:2], box.hi[:2])
            support_z, support = float(hidden.hi[2]), hidden
    if box.lo[2] - support_z > 1e-9:
        box.inferred.add("z-")
    box.lo[2] = support_z
    box.support = support


def _top_under(box: Candidate, below: list[Candidate], params: Parameters) -> Candidate | None:
    """The highest top at ``box``'s bottom height (within ``attach_distance``)
    under ``SUPPORT_OVERLAP`` of its footprint, of something larger than it; None if none."""
    own = float(np.prod(box.hi[:2] - box.lo[:2]))
    best: Candidate | None = None
    for other in below:
        if abs(other.hi[2] - box.lo[2]) > params.attach_distance:
            continue
        if np.prod(other.hi[:2] - other.lo[:2]) <= own:
            continue
        overlap = np.minimum(box.hi[:2], other.hi[:2]) - np.maximum(box.lo[:2], other.lo[:2])
        if float(np.prod(np.maximum(overlap, 0.0))) < SUPPORT_OVERLAP * own:
            continue
        if best is None or other.hi[2] > best.hi[2]:
            best = other
    return best


def _hidden_support(
    box: Candidate, below: list[Candidate], params: Parameters
) -> Candidate | None:
    """The nearest top beside ``box`` at its bottom's height, within
    ``NEAR_SUPPORT``, of something larger than it; None if none."""
    best_gap = NEAR_SUPPORT
    best: Candidate | None = None
    for other in below:
        if abs(other.hi[2] - box.lo[2]) > params.attach_distance:
            continue
        # Only a smaller thing rests on a partly hidden top (a cup on
        # a table); a table top does not rest on a chair beside it.
        if np.prod(box.hi[:2] - box.lo[:2]) > HIDDEN_SUPPORT_AREA * np.prod(
            other.hi[:2] - other.lo[:2]
        ):
            continue
        # Only a top partly hidden: taking the object in grows it a little
        # (a seat sliver on a desk's edge does not stretch the desk a metre).
        union = np.maximum(other.hi[:2], box.hi[:2]) - np.minimum(other.lo[:2], box.lo[:2])
        if np.prod(union) > (1.0 + HIDDEN_GROWTH) * np.prod(other.hi[:2] - other.lo[:2]):
            continue
        gap = np.maximum(np.maximum(other.lo[:2] - box.hi[:2], box.lo[:2] - other.hi[:2]),
                         0.0)
        if float(gap.max()) < best_gap:
            best_gap, best = float(gap.max()), other
    return best


def _against_walls(box: Candidate, room: RoomBounds, params: Parameters) -> None:
    """Walls: a face close to a wall goes against it; an object seen only from
    the front (thin along an axis) reaches back to the wall behind (in place)."""
    for axis in (0, 1):
        thin = box.hi[axis] - box.lo[axis] < 2 * params.object_voxel
        for side in (-1, 1):
            face = face_name(axis, side)
            back = is_back(box, axis, side, room)
            near = wall_behind(box, room.walls, axis, side, params.attach_distance)
            if near is None and thin and back:
                near = wall_behind(box, room.walls, axis, side, params.max_attach_depth)
            if near is not None:
                if side > 0:
                    box.hi[axis] = near.offset
                else:
                    box.lo[axis] = near.offset
                box.inferred.add(face)
                if box.attached_to is None:
                    box.attached_to = near
            elif thin and back and room.viewpoint is not None:
                _give_depth(box, axis, side, params)
                thin = False


def _give_depth(box: Candidate, axis: int, side: int, params: Parameters) -> None:
    """Only the front was seen and no wall stands behind it: give it a
    furniture's depth, no more than its width (in place)."""
    width = box.hi[1 - axis] - box.lo[1 - axis]
    depth = float(np.clip(width, params.object_voxel * 2, DEFAULT_DEPTH))
    if side > 0:
        box.hi[axis] = box.lo[axis] + depth
    else:
        box.lo[axis] = box.hi[axis] - depth
    box.inferred.add(face_name(axis, side))
    box.guessed = True


def _carries(support: Candidate, box: Candidate, points: NDArray[np.float64]) -> bool:
    """Whether ``support``'s top is really under ``box``: its samples at its top
    height cover enough of ``box``'s footprint and a ring around it (the
    footprint itself is hidden under what stands there). Chairs' seats
    half under a table top do not carry it; the table carries the cup.

    Parameters
    ----------
    points : (K, 3) float64, aligned frame, m: every sample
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


__all__ = ["complete", "merge_stacked_halves"]
