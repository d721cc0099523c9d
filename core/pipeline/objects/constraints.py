"""What no object may break: it stays inside the room and out of the others.
Aligned frame, metres."""

from __future__ import annotations

import numpy as np

from core.pipeline.objects.candidate import RoomBounds, _Box

#: Below this confidence a group of samples is clutter, not an object (a
#: round one below the second).
MIN_OBJECT_CONFIDENCE = 0.1
MIN_ROUND_CONFIDENCE = 0.2
#: Overlap volumes below this are touching, not intersecting, m^3.
TOUCH_VOLUME = 1e-6


def _clip_to_room(box: _Box, room: RoomBounds) -> None:
    """No object cuts into floor, ceiling or a wall: clip it on the room's side."""
    box.lo[2] = max(box.lo[2], room.floor_z)
    box.hi[2] = min(box.hi[2], room.top_z)
    for wall in room.walls:
        axis, other = wall.axis_index, 1 - wall.axis_index
        if min(box.hi[other], wall.end) - max(box.lo[other], wall.start) <= 0:
            continue
        if wall.inward == 1 and box.lo[axis] < wall.offset < box.hi[axis]:
            box.lo[axis] = wall.offset
        elif wall.inward == -1 and box.lo[axis] < wall.offset < box.hi[axis]:
            box.hi[axis] = wall.offset


def _separate(boxes: list[_Box], strength: list[float]) -> None:
    """No two objects intersect: the weaker gives way along its shallowest overlap."""
    for _ in range(4):
        moved = False
        for i in range(len(boxes)):
            for j in range(i + 1, len(boxes)):
                a, b = boxes[i], boxes[j]
                overlap = np.minimum(a.hi, b.hi) - np.maximum(a.lo, b.lo)
                if np.any(overlap <= 0) or float(np.prod(overlap)) < TOUCH_VOLUME:
                    continue
                weak, strong = (a, b) if strength[i] < strength[j] else (b, a)
                axis = int(np.argmin(overlap))
                if weak.lo[axis] + weak.hi[axis] < strong.lo[axis] + strong.hi[axis]:
                    weak.hi[axis] = strong.lo[axis]
                else:
                    weak.lo[axis] = strong.hi[axis]
                moved = True
        if not moved:
            return
