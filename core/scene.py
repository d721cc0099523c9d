"""The scene: frozen values for the output contract (``shared/contract/scene-v1.md``).

Every position here is in the *aligned* frame, ``p_aligned = R @ p_input``
with ``R = frame.aligned_from_input``; metres throughout.
"""

from __future__ import annotations

import math
from collections.abc import Mapping
from dataclasses import dataclass, field
from types import MappingProxyType
from typing import Any, Literal

import numpy as np
from numpy.typing import NDArray

from manhattan_mesh.core.errors import InvalidInput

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
#: What an unobserved floor's height was inferred from (``Floor.inferred_from``):
#: the walls' bottoms, the lowest supporting surfaces and bottoms of standing
#: things, or a level below the lowest sample.
FLOOR_INFERENCES = ("walls", "objects", "samples")
#: Tolerance of unit vectors (``up_runner_up``, oblique wall normals), of an oblique
#: wall's endpoints lying on its plane, and of polygon edges being axis-parallel, m.
GEOMETRY_TOLERANCE = 1e-6
#: Least distance between an oblique wall's endpoints, m: ten times the contract's
#: precision of lengths, so they stay distinct in ``scene.json``.
MIN_OBLIQUE_LENGTH = 1e-5


def _check_finite(owner: str, **values: float) -> None:
    for name, value in values.items():
        if not math.isfinite(value):
            raise InvalidInput(f"{owner}.{name} must be finite, got {value!r}")


def _check_fraction(owner: str, **values: float) -> None:
    for name, value in values.items():
        if not 0.0 <= value <= 1.0:  # NaN fails too
            raise InvalidInput(f"{owner}.{name} must be a number in [0, 1], got {value!r}")


def _check_vector(owner: str, name: str, value: tuple[float, ...], size: int) -> None:
    if len(value) != size or not all(math.isfinite(v) for v in value):
        raise InvalidInput(f"{owner}.{name} must be {size} finite numbers, got {value!r}")


def _check_unit(owner: str, name: str, value: tuple[float, ...]) -> None:
    length = math.hypot(*value)
    if abs(length - 1.0) > GEOMETRY_TOLERANCE:
        raise InvalidInput(
            f"{owner}.{name} must be a unit vector (length 1 within {GEOMETRY_TOLERANCE:g}), "
            f"got {value!r} of length {length:.9g}"
        )


def polygon_area(polygon: tuple[tuple[float, float], ...]) -> float:
    """Signed area of a polygon in aligned (x, y), m^2: positive when counter-clockwise."""
    if len(polygon) < 3:
        return 0.0
    p = np.asarray(polygon, dtype=np.float64)
    q = np.roll(p, -1, axis=0)
    return float(0.5 * np.sum(p[:, 0] * q[:, 1] - q[:, 0] * p[:, 1]))


def rectilinear_polygon_problem(polygon: tuple[tuple[float, float], ...]) -> str | None:
    """What keeps ``polygon`` from being a contract polygon, or None when it is one.

    A contract polygon (the footprint, a room's outline) has at least 4 finite
    corners in aligned (x, y), every edge parallel to the x or y axis (within
    :data:`GEOMETRY_TOLERANCE`), and runs counter-clockwise around a positive area.
    """
    if len(polygon) < 4:
        return f"needs >= 4 corners, got {len(polygon)}"
    if not all(len(c) == 2 and all(math.isfinite(v) for v in c) for c in polygon):
        return "corners must be pairs of finite numbers"
    for k, (a, b) in enumerate(zip(polygon, polygon[1:] + polygon[:1], strict=True)):
        if min(abs(b[0] - a[0]), abs(b[1] - a[1])) > GEOMETRY_TOLERANCE:
            return (
                f"edges must be parallel to the aligned x or y axis, got edge {k} "
                f"from {tuple(a)} to {tuple(b)}"
            )
    area = polygon_area(polygon)
    if not area > 0:
        return f"must be counter-clockwise with a positive area, got signed area {area:.6g} m^2"
    return None


@dataclass(frozen=True, slots=True)
class SequenceInfo:
    """A posed sequence a fused map was made of (``core.fusion``).

    ``layout`` is what it was read as ("7scenes", "tum") or "frames" (given
    frame by frame: a map session); ``names`` the frames' names, in order.
    """

    frames: int
    layout: str = "frames"
    names: tuple[str, ...] = ()


@dataclass(frozen=True, slots=True)
class InputInfo:
    """What came in and how much of it was used.

    ``sequence`` is set for a map fused from posed frames: its input frame is
    then the world frame of the poses, and ``kind`` is "points" (the map is
    reconstructed as the cloud of its voxels).
    """

    kind: Literal["points", "depth"]
    points_in: int
    points_used: int
    image_size: tuple[int, int] | None = None  # (H, W) px, depth maps only
    source: str = ""
    sequence: SequenceInfo | None = None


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
    #: How sure the core is that row 2 is up, 0-1 (1.0 with a gravity hint).
    up_confidence: float = 1.0
    #: The second most likely up: a unit vector in the input frame, and its confidence.
    up_runner_up: Vec3 | None = None
    up_runner_up_confidence: float | None = None

    def __post_init__(self) -> None:
        r = np.asarray(self.aligned_from_input, dtype=np.float64)
        if r.shape != (3, 3) or not np.isfinite(r).all():
            raise InvalidInput(f"rotation must be a finite 3x3 matrix, got shape {r.shape}")
        if not np.allclose(r @ r.T, np.eye(3), atol=1e-6) or np.linalg.det(r) < 0:
            raise InvalidInput("rotation must be orthonormal with det +1")
        if not 0.0 <= self.confidence <= 1.0:
            raise InvalidInput(f"frame confidence must be in [0, 1], got {self.confidence}")
        _check_fraction("frame", up_confidence=self.up_confidence)
        if (self.up_runner_up is None) != (self.up_runner_up_confidence is None):
            raise InvalidInput(
                "frame.up_runner_up and frame.up_runner_up_confidence must be given together "
                f"or both be None, got up_runner_up={self.up_runner_up!r} and "
                f"up_runner_up_confidence={self.up_runner_up_confidence!r}"
            )
        if self.up_runner_up is not None and self.up_runner_up_confidence is not None:
            _check_vector("frame", "up_runner_up", tuple(self.up_runner_up), 3)
            _check_unit("frame", "up_runner_up", tuple(self.up_runner_up))
            _check_fraction("frame", up_runner_up_confidence=self.up_runner_up_confidence)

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
    """The floor plane ``aligned z == height``.

    ``observed`` is False when the floor plane was not seen (a depth frame
    looking at cabinets from close by) and its height was inferred;
    ``inferred_from`` then says from what (:data:`FLOOR_INFERENCES`): the
    walls' bottoms, the objects (the lowest supporting surfaces, the bottoms
    of standing things) or the samples (below the lowest one). It is None
    exactly when the floor was observed.
    """

    height: float
    observed_fraction: float
    residual: float  # median point-to-plane distance of its samples, m
    id: str = "floor"
    observed: bool = True
    inferred_from: Literal["walls", "objects", "samples"] | None = None

    def __post_init__(self) -> None:
        _check_finite("floor", height=self.height, residual=self.residual)
        if self.inferred_from is not None and self.inferred_from not in FLOOR_INFERENCES:
            raise InvalidInput(
                f"floor.inferred_from must be one of {', '.join(FLOOR_INFERENCES)} or None, "
                f"got {self.inferred_from!r}"
            )
        if self.observed and self.inferred_from is not None:
            raise InvalidInput(
                "floor.inferred_from must be None when the floor was observed, "
                f"got {self.inferred_from!r}"
            )
        if not self.observed and self.inferred_from is None:
            raise InvalidInput(
                "floor.inferred_from must say what the height of an unobserved floor was "
                f"inferred from ({', '.join(FLOOR_INFERENCES)}), got None"
            )


@dataclass(frozen=True, slots=True)
class Ceiling:
    """The ceiling plane ``aligned z == height``."""

    height: float
    observed: bool
    residual: float | None
    id: str = "ceiling"
    #: Fraction of the ceiling (footprint area) that was seen, 0-1.
    observed_fraction: float = 0.0

    def __post_init__(self) -> None:
        _check_finite("ceiling", height=self.height)
        _check_fraction("ceiling", observed_fraction=self.observed_fraction)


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
class ObliqueWall:
    """A vertical wall off the Manhattan axes (a 45-degree wall cutting a corner).

    Its plane is ``normal . (x, y) == offset`` in aligned coordinates; ``normal``
    is a horizontal unit vector pointing into the room. The wall runs from
    ``start`` to ``end`` (aligned (x, y), both on the plane) and from
    ``bottom`` to ``top`` (aligned z), metres.
    """

    id: str
    normal: tuple[float, float]
    offset: float
    start: tuple[float, float]
    end: tuple[float, float]
    bottom: float
    top: float
    observed_fraction: float
    residual: float | None = None

    def __post_init__(self) -> None:
        owner = f"oblique wall {self.id}"
        _check_vector(owner, "normal", tuple(self.normal), 2)
        _check_vector(owner, "start", tuple(self.start), 2)
        _check_vector(owner, "end", tuple(self.end), 2)
        _check_finite(owner, offset=self.offset, bottom=self.bottom, top=self.top)
        _check_unit(owner, "normal", tuple(self.normal))
        _check_fraction(owner, observed_fraction=self.observed_fraction)
        if self.residual is not None:
            _check_finite(owner, residual=self.residual)
        if not self.top > self.bottom:
            raise InvalidInput(f"{owner}: top ({self.top}) must exceed bottom ({self.bottom})")
        if not self.length >= MIN_OBLIQUE_LENGTH:
            raise InvalidInput(
                f"{owner}: start and end must be at least {MIN_OBLIQUE_LENGTH:g} m apart, "
                f"got {tuple(self.start)} and {tuple(self.end)}"
            )
        nx, ny = self.normal
        for name, (x, y) in (("start", self.start), ("end", self.end)):
            off = nx * x + ny * y - self.offset
            if abs(off) > GEOMETRY_TOLERANCE:
                raise InvalidInput(
                    f"{owner}: {name} {(x, y)} must lie on the plane normal . (x, y) == "
                    f"{self.offset} within {GEOMETRY_TOLERANCE:g} m, got {off:.3g} m off it"
                )

    @property
    def length(self) -> float:
        """Horizontal length from ``start`` to ``end``, m."""
        return math.hypot(self.end[0] - self.start[0], self.end[1] - self.start[1])

    @property
    def angle_deg(self) -> float:
        """Angle between the wall and the nearest aligned axis, degrees (0-45)."""
        a, b = sorted((abs(self.normal[0]), abs(self.normal[1])))
        return math.degrees(math.atan2(a, b))


@dataclass(frozen=True, slots=True)
class RoomOutline:
    """One room of the space: its floor polygon and what bounds and joins it.

    ``polygon`` is in aligned (x, y), metres: counter-clockwise, rectilinear,
    at least 4 corners. ``walls`` are the ids of the walls (or oblique walls)
    around it; ``neighbours`` the ids of the rooms joined to it by an
    opening. A room is not an element: it has no solid and no label.
    """

    id: str
    polygon: tuple[tuple[float, float], ...]
    walls: tuple[str, ...] = ()
    neighbours: tuple[str, ...] = ()

    def __post_init__(self) -> None:
        if not isinstance(self.id, str) or not self.id:
            raise InvalidInput(f"a room id must be a non-empty string, got {self.id!r}")
        problem = rectilinear_polygon_problem(tuple(self.polygon))
        if problem is not None:
            raise InvalidInput(f"room {self.id}: polygon {problem}")
        for name in ("walls", "neighbours"):
            ids = list(getattr(self, name))
            repeated = sorted({i for i in ids if ids.count(i) > 1})
            if repeated:
                raise InvalidInput(f"room {self.id}: {name} lists {repeated} more than once")
        if self.id in self.neighbours:
            raise InvalidInput(f"room {self.id} cannot be its own neighbour")

    @property
    def area(self) -> float:
        """Floor area of the room, m^2."""
        return polygon_area(tuple(self.polygon))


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


#: Anything with an id in ``Scene.elements``.
Element = Floor | Ceiling | Wall | ObliqueWall | Cuboid


@dataclass(frozen=True, slots=True)
class Scene:
    """A reconstructed room, as the contract describes it.

    ``oblique_walls`` are elements like the walls (they follow them in
    :attr:`elements`); ``rooms`` are not elements: outlines of the rooms of
    the space, whose ``walls`` name walls or oblique walls of this scene and
    whose ``neighbours`` name each other.
    """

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
    oblique_walls: tuple[ObliqueWall, ...] = ()
    rooms: tuple[RoomOutline, ...] = ()

    def __post_init__(self) -> None:
        ids = [e.id for e in self.elements]
        duplicates = sorted({i for i in ids if ids.count(i) > 1})
        if duplicates:
            raise InvalidInput(f"element ids must be unique, repeated: {duplicates}")
        if len(self.footprint) and len(self.footprint) < 4:
            raise InvalidInput(f"footprint needs >= 4 corners, got {len(self.footprint)}")
        room_ids = [room.id for room in self.rooms]
        repeated = sorted({i for i in room_ids if room_ids.count(i) > 1})
        if repeated:
            raise InvalidInput(f"room ids must be unique, repeated: {repeated}")
        clashes = sorted(set(room_ids) & set(ids))
        if clashes:
            raise InvalidInput(f"room ids must differ from element ids, both: {clashes}")
        wall_ids = {w.id for w in self.walls} | {w.id for w in self.oblique_walls}
        by_id = {room.id: room for room in self.rooms}
        for room in self.rooms:
            unknown = [w for w in room.walls if w not in wall_ids]
            if unknown:
                raise InvalidInput(
                    f"room {room.id}: walls must be ids of walls or oblique walls, got "
                    f"{unknown}; the scene's are {sorted(wall_ids)}"
                )
            for other in room.neighbours:
                if other not in by_id:
                    raise InvalidInput(
                        f"room {room.id}: neighbour {other!r} is not a room of the scene "
                        f"({sorted(by_id)})"
                    )
                if room.id not in by_id[other].neighbours:
                    raise InvalidInput(
                        f"room {room.id} lists {other} as a neighbour, but {other} does not "
                        f"list {room.id}: an opening joins both"
                    )

    @property
    def elements(self) -> tuple[Element, ...]:
        """Every element with an id, in the contract's order.

        Floor, ceiling (if any), walls, oblique walls, objects: the indices of
        ``Reconstruction.element_index`` and of the labels legends count in this
        order. Rooms are not elements.
        """
        head: tuple[Element, ...] = (self.floor,)
        if self.ceiling is not None:
            head += (self.ceiling,)
        return head + self.walls + self.oblique_walls + self.objects

    @property
    def first_object_index(self) -> int:
        """Index of the first object in :attr:`elements` (objects come last)."""
        return len(self.elements) - len(self.objects)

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
    frame_labels : mapping of frame name -> (H, W) uint8, or None
        For a map fused from a posed sequence (``scene.input.sequence``): the
        contract label code of every pixel of every frame, in the sequence's
        order (the ``frame_labels`` export). None otherwise: ``labels`` then
        are the input's own samples'.
    """

    scene: Scene
    labels: NDArray[np.uint8]
    element_index: NDArray[np.int32]
    points_input: NDArray[np.float64]
    frame_labels: Mapping[str, NDArray[np.uint8]] | None = None

    def __post_init__(self) -> None:
        if self.labels.shape != self.element_index.shape:
            raise InvalidInput("labels and element_index must have one shape")
        if self.points_input.shape[:-1] != self.labels.shape:
            raise InvalidInput("points_input must have one row per label")
        for name in ("labels", "element_index", "points_input"):
            array = np.array(getattr(self, name), copy=True)
            array.setflags(write=False)
            object.__setattr__(self, name, array)
        if self.frame_labels is not None:
            frames: dict[str, NDArray[np.uint8]] = {}
            for frame, codes in self.frame_labels.items():
                codes = np.asarray(codes)
                if codes.ndim != 2 or codes.dtype != np.uint8:
                    raise InvalidInput(
                        f"frame_labels[{frame!r}] must be (H, W) uint8 label codes, got "
                        f"{codes.dtype} of shape {codes.shape}")
                array = np.array(codes, copy=True)
                array.setflags(write=False)
                frames[str(frame)] = array
            object.__setattr__(self, "frame_labels", MappingProxyType(frames))

    def legend(self) -> dict[str, Any]:
        """Label codes and the element ids by index, for the labels export."""
        return {
            "labels": {str(k): v for k, v in LABEL_NAMES.items()},
            "elements": [e.id for e in self.scene.elements],
        }
