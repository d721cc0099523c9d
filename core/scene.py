"""The scene: frozen values for the output contract (``shared/contract/scene-v1.md``).

Every position here is in the *aligned* frame, ``p_aligned = R @ p_input``
with ``R = frame.aligned_from_input``; metres throughout.
"""

from __future__ import annotations

import math
from dataclasses import dataclass, field
from typing import Any, Literal

import numpy as np
from numpy.typing import NDArray

from core.errors import InvalidInput

SCHEMA_VERSION = "1"

Vec3 = tuple[float, float, float]
Matrix3 = tuple[Vec3, Vec3, Vec3]

#: Label codes of the contract.
LABEL_UNUSED = 0
LABEL_FLOOR = 1
LABEL_CEILING = 2
LABEL_WALL = 3
LABEL_OBJECT = 4
LABEL_CLUTTER = 5
LABEL_OUTLIER = 6
LABEL_NAMES: dict[int, str] = {
    LABEL_UNUSED: "unused",
    LABEL_FLOOR: "floor",
    LABEL_CEILING: "ceiling",
    LABEL_WALL: "wall",
    LABEL_OBJECT: "object",
    LABEL_CLUTTER: "clutter",
    LABEL_OUTLIER: "outlier",
}

AXIS_NAMES = ("x", "y", "z")
#: Faces of a cuboid: axis and side.
FACE_NAMES = ("x-", "x+", "y-", "y+", "z-", "z+")


def _check_finite(owner: str, **values: float) -> None:
    for name, value in values.items():
        if not math.isfinite(value):
            raise InvalidInput(f"{owner}.{name} must be finite, got {value!r}")


@dataclass(frozen=True, slots=True)
class InputInfo:
    """What came in and how much of it was used."""

    kind: Literal["points", "depth"]
    points_in: int
    points_used: int
    image_size: tuple[int, int] | None = None  # (H, W) px, depth maps only
    source: str = ""


@dataclass(frozen=True, slots=True)
class ManhattanFrame:
    """The Manhattan frame found by the core (thesis 3.5, 4.3).

    ``aligned_from_input`` is the contract's ``frame.rotation``: a proper
    rotation whose row 2 is *up* in input coordinates.
    """

    aligned_from_input: Matrix3
    confidence: float
    validated: bool
    downsample_step: float
    downsample_unit: Literal["px", "m"]
    up_source: Literal["estimated", "gravity_hint"] = "estimated"

    def __post_init__(self) -> None:
        r = np.asarray(self.aligned_from_input, dtype=np.float64)
        if r.shape != (3, 3) or not np.isfinite(r).all():
            raise InvalidInput(f"rotation must be a finite 3x3 matrix, got shape {r.shape}")
        if not np.allclose(r @ r.T, np.eye(3), atol=1e-6) or np.linalg.det(r) < 0:
            raise InvalidInput("rotation must be orthonormal with det +1")
        if not 0.0 <= self.confidence <= 1.0:
            raise InvalidInput(f"frame confidence must be in [0, 1], got {self.confidence}")

    @property
    def matrix(self) -> NDArray[np.float64]:
        """``aligned_from_input`` as a (3, 3) float64 array."""
        return np.asarray(self.aligned_from_input, dtype=np.float64)

    @property
    def up_input(self) -> NDArray[np.float64]:
        """Up (against gravity), (3,) unit vector in the input frame."""
        return self.matrix[2].copy()


@dataclass(frozen=True, slots=True)
class Floor:
    """The floor plane ``aligned z == height``."""

    height: float
    observed_fraction: float
    residual: float  # median point-to-plane distance of its samples, m
    id: str = "floor"

    def __post_init__(self) -> None:
        _check_finite("floor", height=self.height, residual=self.residual)


@dataclass(frozen=True, slots=True)
class Ceiling:
    """The ceiling plane ``aligned z == height``."""

    height: float
    observed: bool
    residual: float | None
    id: str = "ceiling"

    def __post_init__(self) -> None:
        _check_finite("ceiling", height=self.height)


@dataclass(frozen=True, slots=True)
class Wall:
    """A wall on the plane ``aligned[axis] == offset``, from ``start`` to ``end``.

    ``inward`` (+1/-1) points to the room's interior along ``axis``;
    ``start``/``end`` bound it along the other horizontal axis.
    """

    id: str
    axis: Literal["x", "y"]
    offset: float
    inward: int
    start: float
    end: float
    observed_fraction: float
    residual: float | None = None

    def __post_init__(self) -> None:
        if self.axis not in ("x", "y"):
            raise InvalidInput(f"wall axis must be 'x' or 'y', got {self.axis!r}")
        if self.inward not in (1, -1):
            raise InvalidInput(f"wall inward must be +1 or -1, got {self.inward!r}")
        _check_finite("wall", offset=self.offset, start=self.start, end=self.end)
        if not self.end > self.start:
            raise InvalidInput(f"wall {self.id}: end ({self.end}) must exceed start ({self.start})")

    @property
    def axis_index(self) -> int:
        return AXIS_NAMES.index(self.axis)

    @property
    def length(self) -> float:
        return self.end - self.start


@dataclass(frozen=True, slots=True)
class Cuboid:
    """An object: a box with edges parallel to the aligned axes.

    Faces are named by axis and side: ``"x-"`` is the face at the lowest
    aligned x, ``"z+"`` the top. ``faces_observed`` were seen in the data,
    ``faces_inferred`` were completed (gravity, a wall behind, thesis 5.2).
    ``supported_by`` is the floor or the object it stands on; ``attached_to``
    the wall it touches. ``shape`` is ``"box"``, or ``"round"`` for a curved
    or free-form thing given a tight, low-confidence cuboid.
    """

    id: str
    center: Vec3
    size: Vec3  # full lengths along aligned x, y, z, m
    label: str = "object"
    observed_faces: int = 0
    confidence: float = 0.0
    attached_to: str | None = None
    faces_observed: tuple[str, ...] = ()
    faces_inferred: tuple[str, ...] = ()
    supported_by: str | None = None
    shape: Literal["box", "round"] = "box"

    def __post_init__(self) -> None:
        if any(s <= 0 or not math.isfinite(s) for s in self.size):
            raise InvalidInput(f"cuboid {self.id}: sizes must be positive, got {self.size}")
        if not all(math.isfinite(c) for c in self.center):
            raise InvalidInput(f"cuboid {self.id}: centre must be finite, got {self.center}")
        if not 0.0 <= self.confidence <= 1.0:
            raise InvalidInput(f"cuboid {self.id}: confidence must be in [0, 1]")
        unknown = set(self.faces_observed + self.faces_inferred) - set(FACE_NAMES)
        if unknown:
            raise InvalidInput(f"cuboid {self.id}: unknown faces {sorted(unknown)}")
        if self.faces_observed and self.observed_faces != len(self.faces_observed):
            raise InvalidInput(
                f"cuboid {self.id}: observed_faces ({self.observed_faces}) must count "
                f"faces_observed {self.faces_observed}"
            )

    @property
    def lo(self) -> NDArray[np.float64]:
        """Lowest corner, (3,) aligned frame, m."""
        return np.asarray(self.center) - 0.5 * np.asarray(self.size)

    @property
    def hi(self) -> NDArray[np.float64]:
        """Highest corner, (3,) aligned frame, m."""
        return np.asarray(self.center) + 0.5 * np.asarray(self.size)


@dataclass(frozen=True, slots=True)
class Scene:
    """A reconstructed room, as the contract describes it."""

    input: InputInfo
    frame: ManhattanFrame
    floor: Floor
    ceiling: Ceiling | None
    walls: tuple[Wall, ...]
    footprint: tuple[tuple[float, float], ...]
    objects: tuple[Cuboid, ...] = ()
    timings_ms: tuple[tuple[str, float], ...] = ()
    warnings: tuple[str, ...] = ()
    parameters: tuple[tuple[str, Any], ...] = ()
    gravity_hint: Vec3 | None = None
    schema_version: str = field(default=SCHEMA_VERSION)
    units: str = "m"

    def __post_init__(self) -> None:
        ids = [e.id for e in self.elements]
        duplicates = sorted({i for i in ids if ids.count(i) > 1})
        if duplicates:
            raise InvalidInput(f"element ids must be unique, repeated: {duplicates}")
        if len(self.footprint) and len(self.footprint) < 4:
            raise InvalidInput(f"footprint needs >= 4 corners, got {len(self.footprint)}")

    @property
    def elements(self) -> tuple[Floor | Ceiling | Wall | Cuboid, ...]:
        """Every element with an id, in the contract's order."""
        head: tuple[Floor | Ceiling | Wall | Cuboid, ...] = (self.floor,)
        if self.ceiling is not None:
            head += (self.ceiling,)
        return head + self.walls + self.objects

    @property
    def room_height(self) -> float | None:
        return None if self.ceiling is None else self.ceiling.height - self.floor.height


@dataclass(eq=False, slots=True)
class Reconstruction:
    """A scene together with its per-sample results, in input order.

    Parameters
    ----------
    scene : Scene
    labels : (N,) or (H, W) uint8
        Contract label code of every input sample.
    element_index : same shape as labels, int32
        Index into ``scene.elements`` of the element each sample belongs to,
        -1 for none.
    points_input : (N, 3) or (H, W, 3) float64, input frame, metres
        The samples' positions (NaN where invalid).
    """

    scene: Scene
    labels: NDArray[np.uint8]
    element_index: NDArray[np.int32]
    points_input: NDArray[np.float64]

    def __post_init__(self) -> None:
        if self.labels.shape != self.element_index.shape:
            raise InvalidInput("labels and element_index must have one shape")
        if self.points_input.shape[:-1] != self.labels.shape:
            raise InvalidInput("points_input must have one row per label")
        for name in ("labels", "element_index", "points_input"):
            array = np.array(getattr(self, name), copy=True)
            array.setflags(write=False)
            object.__setattr__(self, name, array)

    def legend(self) -> dict[str, Any]:
        """Label codes and the element ids by index, for the labels export."""
        return {
            "labels": {str(k): v for k, v in LABEL_NAMES.items()},
            "elements": [e.id for e in self.scene.elements],
        }
