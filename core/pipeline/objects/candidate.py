"""What the stages of the objects step pass along, aligned frame, m.

:class:`RoomBounds` is what objects must stay inside. A :class:`Candidate` is
one object as the stages build it: its box, the samples it came from, what it
was judged to be, what it stands on, the wall it is put against and which
faces a rule completed. Only :func:`.constraints.to_cuboids` turns candidates
into the scene's :class:`~core.scene.Cuboid` values, where an object is
named by its id (``object_3``) and so is its support.
"""

from __future__ import annotations

from dataclasses import dataclass, field
from enum import Enum
from typing import Literal

import numpy as np
from numpy.typing import NDArray

from manhattan_mesh.core.scene import Wall

#: Least size of a cuboid along any axis, m.
MIN_SIZE = 0.02
#: What is no wider than this, m, is chair-sized: a part is not split where
#: its top steps, and a back above a seat is one object with it.
SEAT_SIZED = 0.9

#: What a candidate was judged to be: a box, or a curved thing given a tight box.
Shape = Literal["box", "round"]


class Ground(Enum):
    """What an object stands on when it stands on no other object."""

    FLOOR = "floor"


#: The floor, as an object's support (its value is the contract's ``"floor"``).
FLOOR = Ground.FLOOR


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
    ceiling : whether ``top_z`` is a ceiling that was found
    """

    floor_z: float
    top_z: float
    walls: tuple[Wall, ...]
    viewpoint: tuple[float, float, float] | None
    ceiling: bool = False


@dataclass(slots=True, eq=False)
class Candidate:
    """One object in the making; the stages change it in place.

    Compared and hashed by identity, so that another candidate can name it
    as its support and candidates can key a mapping.

    Attributes
    ----------
    lo, hi : (3,) float64, aligned frame, m
        The box's lowest and highest corners.
    index : (n,) int64
        Its samples: indices into the step's ``points_aligned``.
    shape : "box" or "round"
    manhattan_fraction : float in [0, 1]
        The share of its samples' normals along a Manhattan axis (capped for
        a thing too small to judge): its confidence before faces count.
    inferred : set of face names (``"x-"``, ..., ``"z+"``)
        Faces a rule put where they are (gravity, a wall, the unseen).
    attached_to : Wall or None
        The wall a face of it was put against (the first one).
    support : Candidate, FLOOR or None
        What it stands on; None until gravity is applied.
    guessed : bool
        Its depth is a default, neither seen nor bounded by a wall.
    tucked : bool
        It was cut from under a top (a chair under a table): its box may
        reach under that top's box.
    observed : tuple of face names
        Faces its samples cover, set when it is rated at the end.
    confidence : float in [0, 1]
        Set when it is rated at the end.
    evidence : (N_EVIDENCE,) float64
        What its confidence was computed from (``constraints.evidence``), set
        with it.
    """

    lo: NDArray[np.float64]
    hi: NDArray[np.float64]
    index: NDArray[np.int64]
    shape: Shape
    manhattan_fraction: float
    inferred: set[str] = field(default_factory=set)
    attached_to: Wall | None = None
    support: Candidate | Ground | None = None
    guessed: bool = False
    tucked: bool = False
    observed: tuple[str, ...] = ()
    confidence: float = 0.0
    evidence: NDArray[np.float64] | None = None


__all__ = ["FLOOR", "MIN_SIZE", "SEAT_SIZED", "Candidate", "Ground", "RoomBounds", "Shape"]
