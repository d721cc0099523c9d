"""What the stages of the objects step pass along: the room's bounds and the
candidate objects, aligned frame, m."""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np
from numpy.typing import NDArray

from core.scene import Wall

#: Least size of a cuboid along any axis, m.
MIN_SIZE = 0.02


@dataclass(frozen=True, slots=True)
class RoomBounds:
    """What objects must stay inside, aligned frame, m.

    Attributes
    ----------
    floor_z, top_z : heights of the floor and of the ceiling (or the top of
        the data when there is no ceiling)
    walls : the scene's walls
    viewpoint : the sensor's position for a depth frame (the aligned origin),
        None for a cloud
    """

    floor_z: float
    top_z: float
    walls: tuple[Wall, ...]
    viewpoint: tuple[float, float, float] | None


@dataclass(slots=True)
class _Box:
    lo: NDArray[np.float64]
    hi: NDArray[np.float64]
    index: NDArray[np.int64]  # the candidate samples of this object
    inferred: set[str]
    attached_to: str | None = None
    supported_by: str | None = None
    guessed: bool = False  # its depth is a default, not seen nor bounded by a wall
