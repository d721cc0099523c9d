"""Synthetic indoor scenes with ground truth, for the tests and the accuracy benchmark.

The generator's *world* frame has z up and the floor at z = 0. A room is a
rectilinear footprint (a rectangle, an L-shape, or a rectangle with an
alcove) extruded to its height, furnished with boxes against the walls and
free-standing ones, small items on tables, round clutter (vertical cylinders
and an ellipsoidal blob), and with windows and doors cut out of its walls.

Two kinds of input come out of a room, each with its :class:`GroundTruth`:

- :func:`sample_cloud`: a whole-room, unorganised point cloud (thesis chapter
  4): area-proportional samples of every visible surface, regions sampled
  10-30x denser (a scanner that lingered), outliers seen through the windows,
  Gaussian noise, and a random rigid pose, so that the input frame is
  arbitrary.
- :func:`render_depth`: one Kinect-like depth frame (thesis chapter 3),
  ray-cast from a camera inside the room, then the sensor model: axial noise
  (Nguyen, Izadi and Lovell 2012), millimetre quantisation, dropouts at depth
  edges, the sensor's range and a few random dropouts. Its input frame is the
  camera frame (x right, y down, z forward).

The ground truth is given in the contract's *aligned* frame,
``p_aligned = aligned_from_input @ p_input`` with no translation, whose axes
are the world's axes. Heights, offsets and the footprint therefore include the
pose's translation. Everything is vectorised numpy and seeded: the same seed
gives the same bytes.

Beyond those rooms (whose bytes stay what they were), the generator makes a
broad randomised *family* (:func:`family_cases`, :func:`family_case`) whose
attributes vary widely so that rare failures show:

- footprints: ``t_shaped``, ``u_shaped``, ``corridor`` (1.2-2 m wide, 5-12 m
  long), ``hall`` (about 15 x 10 m), optional rectilinear insets (a recess or
  a pillar 0.15-0.5 m deep) and a 45-degree *chamfer* cutting one convex
  corner. The chamfer is the one wall not parallel to an axis: a footprint
  may hold 45-degree edges only when its :class:`Room` says
  ``allow_oblique=True``; such an edge is an :class:`ObliqueWallTruth`, not a
  :class:`WallTruth`, and its samples carry element index ``-2 - k``;
- multi-room plans (``two_rooms``, ``three_rooms``, ``corridor_rooms``,
  ``l_split``): interior :class:`Partition` slabs from floor to ceiling with
  doors (a lintel above) and open passages. Each face of a slab is a truth
  wall; jambs, end caps and lintel undersides are wall samples of no element
  (-1). ``GroundTruth.rooms`` holds each room's free floor polygon;
- furniture levels ``none``, ``sparse``, ``normal`` (the original), ``living``
  (a table on legs with chairs around and under it, a sofa, a bed, shelf
  units full of books: furniture of several boxes, one object each),
  ``crowded``, ``against_walls`` and ``wardrobes``;
- clouds (:func:`sample_cloud`): poses ``upright``, ``tilted``, ``arbitrary``
  and ``permuted``, doors open onto an adjacent space (floor and walls of no
  element), scattered outliers, a missing or partial ceiling, a missing wall,
  duplicated surfaces from misregistration, a bent mesh, density ratios up to
  1:50;
- depth frames (:func:`render_depth`): camera families ``standard``,
  ``no_floor``, ``floor_only``, ``tilted`` and ``through_door``, a radial and
  scale depth bias, and the same frame as an organised cloud
  (:func:`organised_cloud`).

A room also gives a posed depth *sequence* (:func:`posed_sequence`): a camera
turning 360 degrees on the spot or walking along the walls, each frame a
:func:`render_depth` with its camera-to-world pose, perturbed by pose noise
and given in a random world frame, with a :class:`SequenceTruth`.
"""

from __future__ import annotations

import itertools
import math
from collections.abc import Callable, Collection, Iterator, Mapping
from dataclasses import dataclass, field
from typing import Literal, NamedTuple

import numpy as np
from numpy.typing import NDArray
from scipy.spatial.transform import Rotation

from manhattan_mesh.core.camera import Intrinsics, backproject
from manhattan_mesh.core.errors import InvalidInput
from manhattan_mesh.core.inputs import DepthFrame, PointCloud
from manhattan_mesh.core.scene import (
    LABEL_CEILING,
    LABEL_CLUTTER,
    LABEL_FLOOR,
    LABEL_OBJECT,
    LABEL_OUTLIER,
    LABEL_UNUSED,
    LABEL_WALL,
)
from manhattan_mesh.core.sequence import DepthSequence, PosedFrame

__all__ = [
    "CAMERA_FAMILIES",
    "FAMILY_POSES",
    "FAMILY_ROOM_KINDS",
    "FAMILY_VERSION",
    "FURNITURE_LEVELS",
    "KINECT_INTRINSICS",
    "MULTI_ROOM_KINDS",
    "QUICK_INTRINSICS",
    "ROOM_KINDS",
    "SEQUENCE_PATHS",
    "SEQUENCE_POSE_NOISE",
    "Blob",
    "Box",
    "CameraPose",
    "Case",
    "Cylinder",
    "GroundTruth",
    "ObjectTruth",
    "ObliqueWallTruth",
    "Opening",
    "Partition",
    "PartitionOpening",
    "Room",
    "SequenceTruth",
    "WallTruth",
    "axial_noise_sigma",
    "benchmark_cases",
    "family_attributes",
    "family_case",
    "family_cases",
    "family_values",
    "make_room",
    "organised_cloud",
    "posed_sequence",
    "render_depth",
    "sample_cloud",
]

FloatArray = NDArray[np.float64]
BoolArray = NDArray[np.bool_]
RngLike = np.random.Generator | int | None
Vec2 = tuple[float, float]
Vec3 = tuple[float, float, float]

#: Kinect v1 depth camera with the ROS/OpenNI default calibration.
KINECT_INTRINSICS = Intrinsics(525.0, 525.0, 319.5, 239.5, 640, 480)
#: The same camera at half resolution, for quick tests.
QUICK_INTRINSICS = Intrinsics(262.5, 262.5, 159.5, 119.5, 320, 240)

#: Valid range of the simulated sensor, m.
DEPTH_MIN_M = 0.5
DEPTH_MAX_M = 4.5
#: Axial noise sigma(z) = A + B (z - Z0)^2 (Nguyen, Izadi, Lovell 2012,
#: "Modeling Kinect sensor noise for improved 3D reconstruction and tracking").
AXIAL_NOISE_A_M = 0.0012
AXIAL_NOISE_B_PER_M = 0.0019
AXIAL_NOISE_Z0_M = 0.4
#: The sensor reports whole millimetres.
DEPTH_QUANTUM_M = 0.001
#: A relative depth jump to a 4-neighbour above this marks a depth edge.
EDGE_JUMP_FRACTION = 0.05
EDGE_DROP_PROBABILITY = 0.9
RANDOM_DROP_PROBABILITY = 0.003
#: A wall counts as visible in a depth frame from this much observed area, m^2.
VISIBLE_WALL_AREA_M2 = 0.3

#: Camera height range above the floor, m, and its pitch range, degrees.
CAMERA_HEIGHT_RANGE_M = (0.8, 1.6)
CAMERA_PITCH_RANGE_DEG = (-30.0, -5.0)
CAMERA_ROLL_MAX_DEG = 3.0
#: Outliers seen through a window lie this far beyond the wall plane, m.
OUTLIER_DEPTH_RANGE_M = (0.2, 3.0)
#: Density multiplier range of the regions a scanner lingered on.
DENSE_FACTOR_RANGE = (10.0, 30.0)

#: Every footprint kind of :func:`make_room`; the last four are multi-room plans.
ROOM_KINDS = ("rectangular", "l_shaped", "alcove", "t_shaped", "u_shaped", "corridor", "hall",
              "two_rooms", "three_rooms", "corridor_rooms", "l_split")
MULTI_ROOM_KINDS = ("two_rooms", "three_rooms", "corridor_rooms", "l_split")
#: Furniture levels of :func:`make_room` ("normal" is the original furnishing).
FURNITURE_LEVELS = ("none", "sparse", "normal", "living", "crowded", "against_walls",
                    "wardrobes")
#: Poses of :func:`sample_cloud` (``pose=True`` is "arbitrary", ``False`` the identity).
CLOUD_POSES = ("identity", "upright", "tilted", "arbitrary", "permuted")
#: Camera families of :func:`render_depth`.
CAMERA_FAMILIES = ("standard", "no_floor", "floor_only", "tilted", "through_door")

#: Thickness range of an interior partition, m.
PARTITION_THICKNESS_RANGE_M = (0.08, 0.2)
#: Width and height of a door in a partition, m, and the width of an open passage.
PARTITION_DOOR_WIDTH_M = (0.8, 1.0)
PARTITION_DOOR_TOP_M = (2.0, 2.1)
PASSAGE_WIDTH_M = (1.2, 2.5)
#: A door's top stays this far below the ceiling (a lintel or a frame above it), m.
DOOR_HEAD_CLEARANCE_M = 0.05
#: Least width of a room between partitions, m.
MIN_ROOM_WIDTH_M = 2.2
#: Legs of a 45-degree chamfer, m, and the depth and width ranges of an inset, m.
CHAMFER_LEG_RANGE_M = (0.5, 1.5)
INSET_DEPTH_RANGE_M = (0.15, 0.5)
INSET_WIDTH_RANGE_M = (0.6, 2.5)
#: How deep the adjacent space seen through an open outer door is, m.
ADJACENT_DEPTH_RANGE_M = (1.0, 3.0)
#: Scattered outliers fill the room's bounding box grown by this much, m.
SCATTER_MARGIN_M = 0.5
#: Radius of the misregistered region and length of its shift, m.
DUPLICATE_RADIUS_RANGE_M = (1.0, 2.5)
DUPLICATE_SHIFT_RANGE_M = (0.01, 0.30)
#: Wavelength range of the bending of fused meshes, m.
BEND_WAVELENGTH_RANGE_M = (1.0, 4.0)
#: Tilt range of the "tilted" cloud pose, and the perturbation of "permuted", degrees.
TILT_RANGE_DEG = (1.0, 15.0)
PERMUTED_PERTURBATION_MAX_DEG = 3.0
#: Largest radial coefficient k of the depth bias ``depth *= 1 + k r^2`` and scale error.
DEPTH_BEND_MAX = 0.01
DEPTH_SCALE_ERROR_MAX = 0.005
#: A floor_only frame may keep at most this fraction of wall pixels.
FLOOR_ONLY_MAX_WALL_FRACTION = 0.01

#: Distance a surface sample is pushed along its normal to test visibility, m.
_PROBE_M = 1e-3
#: Nearest accepted ray parameter, m (the camera is never on a surface).
_RAY_EPS_M = 1e-6
#: Direction components smaller than this are nudged, to keep slab tests finite.
_TINY = 1e-12

WallAxis = Literal["x", "y"]
ObjectKind = Literal["box", "round", "item"]


def _generator(rng: RngLike) -> np.random.Generator:
    return rng if isinstance(rng, np.random.Generator) else np.random.default_rng(rng)


def axial_noise_sigma(depth_m: FloatArray) -> FloatArray:
    """Axial noise of a Kinect-like sensor (Nguyen et al. 2012).

    Parameters
    ----------
    depth_m : (...) float, metres

    Returns
    -------
    sigma : (...) float64, metres
    """
    z = np.asarray(depth_m, dtype=np.float64)
    return AXIAL_NOISE_A_M + AXIAL_NOISE_B_PER_M * (z - AXIAL_NOISE_Z0_M) ** 2


# --------------------------------------------------------------------------- values


class WallTruth(NamedTuple):
    """A wall on the plane ``p[axis] == offset``, from ``start`` to ``end``.

    ``inward`` (+1/-1) points to the room's interior along ``axis``; ``start``
    and ``end`` bound the wall along the other horizontal axis, metres.
    """

    axis: WallAxis
    offset: float
    inward: int
    start: float
    end: float

    @property
    def axis_index(self) -> int:
        return 0 if self.axis == "x" else 1


class ObliqueWallTruth(NamedTuple):
    """A vertical wall that is not parallel to an axis: the segment ``p0 -> p1``.

    ``p0``/``p1`` are its ends in (x, y), metres, and ``normal`` its unit
    normal pointing into the room, so the plane is ``normal . p == offset``.
    """

    p0: Vec2
    p1: Vec2
    normal: Vec2

    @property
    def offset(self) -> float:
        return self.normal[0] * self.p0[0] + self.normal[1] * self.p0[1]

    @property
    def length(self) -> float:
        return math.hypot(self.p1[0] - self.p0[0], self.p1[1] - self.p0[1])


class ObjectTruth(NamedTuple):
    """An axis-aligned box: ``center`` and full ``size`` along x, y, z, metres."""

    center: Vec3
    size: Vec3
    kind: ObjectKind


@dataclass(frozen=True, slots=True)
class Box:
    """A furniture box (``kind="box"``) or an item on a table (``kind="item"``).

    ``lo``/``hi`` are its corners in the world frame, metres. Boxes of one
    ``group`` (0 or more) are the parts of one piece of furniture (a
    table's top and legs, a chair's seat, back and legs, a shelf unit and
    the books on it): one true object, the bounds of its parts.
    """

    lo: Vec3
    hi: Vec3
    kind: Literal["box", "item"] = "box"
    group: int = -1

    def __post_init__(self) -> None:
        if not all(h > lo for lo, h in zip(self.lo, self.hi, strict=True)):
            raise InvalidInput(f"box needs hi > lo on every axis, got {self.lo} and {self.hi}")


@dataclass(frozen=True, slots=True)
class Cylinder:
    """A vertical cylinder (a bin, a round table), world frame, metres."""

    center: Vec2
    radius: float
    bottom: float
    top: float


@dataclass(frozen=True, slots=True)
class Blob:
    """An axis-aligned ellipsoid (a bean bag, a ball), world frame, metres."""

    center: Vec3
    radii: Vec3


@dataclass(frozen=True, slots=True)
class Opening:
    """A rectangular hole in wall ``wall``: a window or a door.

    ``start``/``end`` run along the wall (its other horizontal axis),
    ``bottom``/``top`` are heights above the floor, metres.
    """

    wall: int
    start: float
    end: float
    bottom: float
    top: float
    kind: Literal["window", "door"]


@dataclass(frozen=True, slots=True)
class PartitionOpening:
    """A gap in a partition: a door (``top`` below the ceiling, a lintel above) or a passage.

    ``start``/``end`` run along the partition, ``top`` is the gap's height, m
    (the room height for a passage, which is open to the ceiling).
    """

    start: float
    end: float
    top: float
    kind: Literal["door", "passage"]


@dataclass(frozen=True, slots=True)
class Partition:
    """An interior wall: an axis-aligned slab from the floor to the ceiling.

    With ``axis="x"`` its two faces are the planes ``x == lo`` and ``x == hi``
    and it runs from ``start`` to ``end`` along y (``axis="y"`` likewise).
    Each face is a :class:`WallTruth` of the room (``inward`` pointing away
    from the slab); the faces of its openings' jambs, its end caps and the
    underside of a lintel are wall surfaces of no truth wall.
    """

    axis: WallAxis
    lo: float
    hi: float
    start: float
    end: float
    openings: tuple[PartitionOpening, ...] = ()

    def __post_init__(self) -> None:
        if not 0 < self.hi - self.lo <= 0.5:
            raise InvalidInput(f"a partition is 0-0.5 m thick, got {self.lo} to {self.hi}")
        if not self.end > self.start:
            raise InvalidInput(f"a partition needs end > start, got {self.start}, {self.end}")
        edge = self.start
        for o in sorted(self.openings, key=lambda o: o.start):
            if not (edge <= o.start < o.end <= self.end and o.top > 0):
                raise InvalidInput(f"partition openings must lie inside it, apart: {o}")
            edge = o.end

    @property
    def axis_index(self) -> int:
        return 0 if self.axis == "x" else 1

    def faces(self) -> tuple[WallTruth, WallTruth]:
        """Its two faces: the one at ``lo`` (facing -axis), then the one at ``hi``."""
        return (WallTruth(self.axis, self.lo, -1, self.start, self.end),
                WallTruth(self.axis, self.hi, 1, self.start, self.end))


#: Relative tolerance of the 45-degree test of an oblique footprint edge.
_DIAGONAL_TOLERANCE = 1e-9


def _edge_kind(p0: Vec2, p1: Vec2) -> Literal["x", "y", "diagonal", "other"]:
    """Which wall an edge is: "y" (y constant), "x", a 45-degree "diagonal", or "other"."""
    dx, dy = p1[0] - p0[0], p1[1] - p0[1]
    if dy == 0 and dx != 0:
        return "y"
    if dx == 0 and dy != 0:
        return "x"
    if abs(abs(dx) - abs(dy)) <= _DIAGONAL_TOLERANCE * max(1.0, abs(dx), abs(dy)):
        return "diagonal"
    return "other"


def _walls_from_footprint(footprint: tuple[Vec2, ...]) -> tuple[WallTruth, ...]:
    """One wall per axis-parallel edge, in footprint order (45-degree edges are skipped)."""
    walls = []
    n = len(footprint)
    for i in range(n):
        (x0, y0), (x1, y1) = footprint[i], footprint[(i + 1) % n]
        # CCW polygon: the interior is on the left of each edge.
        if y0 == y1:
            walls.append(WallTruth("y", y0, 1 if x1 > x0 else -1, min(x0, x1), max(x0, x1)))
        elif x0 == x1:
            walls.append(WallTruth("x", x0, -1 if y1 > y0 else 1, min(y0, y1), max(y0, y1)))
    return tuple(walls)


def _oblique_from_footprint(footprint: tuple[Vec2, ...]) -> tuple[ObliqueWallTruth, ...]:
    out = []
    n = len(footprint)
    for i in range(n):
        p0, p1 = footprint[i], footprint[(i + 1) % n]
        if p0[0] != p1[0] and p0[1] != p1[1]:
            length = math.hypot(p1[0] - p0[0], p1[1] - p0[1])
            # CCW: the interior is on the left, normal = direction turned +90 degrees
            normal = (-(p1[1] - p0[1]) / length, (p1[0] - p0[0]) / length)
            out.append(ObliqueWallTruth(p0, p1, normal))
    return tuple(out)


@dataclass(frozen=True, slots=True)
class Room:
    """Room geometry in the generator's world frame (z up, floor at z = 0).

    Parameters
    ----------
    kind : str
        One of :data:`ROOM_KINDS`, or anything else for hand-made rooms.
    footprint : tuple of (x, y), metres
        Counter-clockwise polygon of axis-parallel edges (and 45-degree ones
        when ``allow_oblique``). Wall ``i`` is its ``i``-th axis-parallel
        edge (corner ``i`` to ``i + 1`` when there is no oblique edge).
    height : float
        Floor-to-ceiling height, m.
    openings, boxes, cylinders, blobs : tuples
        Windows/doors, furniture and items, round clutter.
    partitions : tuple of Partition
        Interior walls. Their faces follow the footprint's walls in
        ``walls``: partition ``k`` adds its ``lo`` face, then its ``hi`` face.
    rooms : tuple of polygons
        The floor polygon of each room of a multi-room plan (counter-clockwise,
        the free floor between walls and partition faces); empty means one
        room, the footprint.
    allow_oblique : bool
        Accept 45-degree footprint edges (a chamfered corner); they become
        ``oblique_walls``, not ``walls``.
    """

    kind: str
    footprint: tuple[Vec2, ...]
    height: float
    openings: tuple[Opening, ...] = ()
    boxes: tuple[Box, ...] = ()
    cylinders: tuple[Cylinder, ...] = ()
    blobs: tuple[Blob, ...] = ()
    partitions: tuple[Partition, ...] = ()
    rooms: tuple[tuple[Vec2, ...], ...] = ()
    allow_oblique: bool = False
    walls: tuple[WallTruth, ...] = field(init=False)
    oblique_walls: tuple[ObliqueWallTruth, ...] = field(init=False)

    def __post_init__(self) -> None:
        fp = tuple((float(x), float(y)) for x, y in self.footprint)
        if len(fp) < 4:
            raise InvalidInput(f"a footprint needs >= 4 corners, got {len(fp)}")
        for i in range(len(fp)):
            edge = _edge_kind(fp[i], fp[(i + 1) % len(fp)])
            if edge == "other" or (edge == "diagonal" and not self.allow_oblique):
                raise InvalidInput(
                    f"footprint edge {i} is not axis-parallel: {fp[i]} to {fp[(i + 1) % len(fp)]}"
                    + ("" if edge == "other" else " (a 45-degree edge needs allow_oblique=True)")
                )
        if _signed_area(np.asarray(fp)) <= 0:
            raise InvalidInput("footprint must be counter-clockwise")
        if not self.height > 0:
            raise InvalidInput(f"room height must be > 0 m, got {self.height}")
        for room in self.rooms:
            if len(room) < 3 or _signed_area(np.asarray(room, dtype=np.float64)) <= 0:
                raise InvalidInput("every room polygon must be counter-clockwise")
        object.__setattr__(self, "footprint", fp)
        faces = tuple(face for part in self.partitions for face in part.faces())
        object.__setattr__(self, "walls", _walls_from_footprint(fp) + faces)
        object.__setattr__(self, "oblique_walls", _oblique_from_footprint(fp))

    @property
    def n_outer_walls(self) -> int:
        """How many of ``walls`` are footprint edges (the rest are partition faces)."""
        return len(self.walls) - 2 * len(self.partitions)

    @property
    def box_objects(self) -> tuple[int, ...]:
        """For each box, the index of the object it is (a part of): boxes of one
        group are one object, numbered where the group's first box stands."""
        of_group: dict[int, int] = {}
        out: list[int] = []
        n_objects = 0
        for b in self.boxes:
            if b.group >= 0 and b.group in of_group:
                out.append(of_group[b.group])
                continue
            if b.group >= 0:
                of_group[b.group] = n_objects
            out.append(n_objects)
            n_objects += 1
        return tuple(out)

    @property
    def objects(self) -> tuple[ObjectTruth, ...]:
        """Every object's bounding box in the world frame: boxes (a group's
        parts as one), cylinders, blobs."""
        out: list[ObjectTruth] = []
        owner = self.box_objects
        for k in range(len(set(owner))):
            parts = [b for b, o in zip(self.boxes, owner, strict=True) if o == k]
            lo = np.min([b.lo for b in parts], axis=0)
            hi = np.max([b.hi for b in parts], axis=0)
            out.append(ObjectTruth(_vec3((lo + hi) / 2), _vec3(hi - lo), parts[0].kind))
        for c in self.cylinders:
            out.append(
                ObjectTruth(
                    (c.center[0], c.center[1], (c.bottom + c.top) / 2),
                    (2 * c.radius, 2 * c.radius, c.top - c.bottom),
                    "round",
                )
            )
        for s in self.blobs:
            out.append(ObjectTruth(s.center, _vec3(2 * np.asarray(s.radii)), "round"))
        return tuple(out)


@dataclass(frozen=True, slots=True)
class CameraPose:
    """A camera in the world frame.

    Parameters
    ----------
    position : (x, y, z), world frame, metres
    yaw_deg : float
        Heading of the optical axis, counter-clockwise from world +x, degrees.
    pitch_deg : float
        Elevation of the optical axis, degrees (negative looks down).
    roll_deg : float
        Rotation about the optical axis, degrees.
    """

    position: Vec3
    yaw_deg: float
    pitch_deg: float
    roll_deg: float = 0.0

    def world_from_cam(self) -> FloatArray:
        """(3, 3) rotation taking camera-frame (x right, y down, z forward) to world axes."""
        yaw, pitch, roll = (math.radians(a) for a in (self.yaw_deg, self.pitch_deg, self.roll_deg))
        forward = np.array(
            [math.cos(pitch) * math.cos(yaw), math.cos(pitch) * math.sin(yaw), math.sin(pitch)]
        )
        right = np.array([math.sin(yaw), -math.cos(yaw), 0.0])  # forward x up, normalised
        down = np.cross(forward, right)
        c, s = math.cos(roll), math.sin(roll)
        right, down = c * right + s * down, -s * right + c * down
        return np.stack([right, down, forward], axis=1)


@dataclass(frozen=True, eq=False, slots=True)
class GroundTruth:
    """What a perfect reconstruction of one synthetic input would say.

    Every position is in the aligned frame ``p_aligned = aligned_from_input @
    p_input`` (no translation), whose axes are the generator's world axes.

    Attributes
    ----------
    aligned_from_input : (3, 3) float64
        Proper rotation, row 2 is up in input coordinates.
    floor_height, ceiling_height : float
        Aligned z of the floor and the ceiling, m.
    walls : tuple of WallTruth, aligned frame, metres
        One per footprint edge, in footprint order.
    footprint : tuple of (x, y), aligned frame, metres
        Counter-clockwise rectilinear polygon.
    objects : tuple of ObjectTruth, aligned frame, metres
        Furniture boxes, items ("item") and round clutter ("round", bounding box).
    labels : (N,) or (H, W) uint8
        Contract label code of every input sample (0 for invalid pixels).
    element_index : same shape as labels, int32
        0 floor, 1 ceiling, 2 + i wall i, 2 + n_walls + j object j, -1 none.
    visible_walls : tuple of int
        Walls with at least ``VISIBLE_WALL_AREA_M2`` observed (every wall but
        the ``missing_walls`` for a whole-room cloud).
    rooms : tuple of polygons, aligned frame, metres
        Each room's free floor polygon, counter-clockwise (the footprint for
        a single room; door gaps in partitions belong to no room).
    oblique_walls : tuple of ObliqueWallTruth, aligned frame, metres
        The 45-degree walls; their samples are walls of element ``-2 - k``.
    ceiling_observed_fraction : float
        Fraction of the ceiling the input has samples of, by design: 1 for a
        whole ceiling, 0 for a missing one (depth frames: 1).
    floor_visible : bool
        Whether the input has floor samples.
    missing_walls : tuple of int
        Walls left without any sample (still true walls, to be inferred).
    """

    aligned_from_input: FloatArray
    floor_height: float
    ceiling_height: float
    walls: tuple[WallTruth, ...]
    footprint: tuple[Vec2, ...]
    objects: tuple[ObjectTruth, ...]
    labels: NDArray[np.uint8]
    element_index: NDArray[np.int32]
    visible_walls: tuple[int, ...]
    rooms: tuple[tuple[Vec2, ...], ...] = ()
    oblique_walls: tuple[ObliqueWallTruth, ...] = ()
    ceiling_observed_fraction: float = 1.0
    floor_visible: bool = True
    missing_walls: tuple[int, ...] = ()

    def __post_init__(self) -> None:
        r = np.array(self.aligned_from_input, dtype=np.float64, copy=True)
        if r.shape != (3, 3) or not np.allclose(r @ r.T, np.eye(3), atol=1e-9):
            raise InvalidInput("aligned_from_input must be an orthonormal 3x3 matrix")
        if np.linalg.det(r) < 0:
            raise InvalidInput("aligned_from_input must be a proper rotation (det +1)")
        labels = np.array(self.labels, dtype=np.uint8, copy=True)
        element = np.array(self.element_index, dtype=np.int32, copy=True)
        if labels.shape != element.shape:
            raise InvalidInput("labels and element_index must have one shape")
        arrays = (("aligned_from_input", r), ("labels", labels), ("element_index", element))
        for name, array in arrays:
            array.setflags(write=False)
            object.__setattr__(self, name, array)

    @property
    def n_samples(self) -> int:
        return int(self.labels.size)


@dataclass(frozen=True, slots=True)
class Case:
    """One benchmark input with its truth.

    ``family`` holds the attribute values a case of :func:`family_cases` was
    drawn with (``{"room": "t_shaped", "pose": "tilted", ...}``); empty for
    the other cases. A depth case's ``data`` is a DepthFrame, or the same
    frame as an organised PointCloud (``family["delivery"] == "organised"``).
    """

    name: str
    kind: Literal["cloud", "depth"]
    data: PointCloud | DepthFrame
    truth: GroundTruth
    room: Room
    family: dict[str, str] = field(default_factory=dict)


# --------------------------------------------------------------------------- geometry helpers


def _vec3(a: FloatArray | list[float] | tuple[float, ...]) -> Vec3:
    x, y, z = (float(v) for v in a)
    return (x, y, z)


def _signed_area(poly: FloatArray) -> float:
    x, y = poly[:, 0], poly[:, 1]
    return 0.5 * float(np.sum(x * np.roll(y, -1) - np.roll(x, -1) * y))


def _inside_polygon(x: FloatArray, y: FloatArray, poly: FloatArray) -> BoolArray:
    """Even-odd test of points (x, y) against a polygon (K, 2), vectorised over points."""
    inside = np.zeros(np.shape(x), dtype=bool)
    n = len(poly)
    for i in range(n):
        x0, y0 = poly[i]
        x1, y1 = poly[i - 1]
        if y0 == y1:  # a horizontal edge never crosses a horizontal ray
            continue
        crosses = (y0 > y) != (y1 > y)
        x_cross = x0 + (y - y0) * (x1 - x0) / (y1 - y0)
        inside ^= crosses & (x < x_cross)
    return inside


def _rect_inside(lo: FloatArray, hi: FloatArray, poly: FloatArray, margin: float) -> bool:
    """Whether the rectangle [lo, hi] grown by ``margin`` lies inside the polygon."""
    lo_m, hi_m = lo - margin, hi + margin
    gx, gy = np.meshgrid(np.linspace(lo_m[0], hi_m[0], 6), np.linspace(lo_m[1], hi_m[1], 6))
    if not _inside_polygon(gx.ravel(), gy.ravel(), poly).all():
        return False
    strictly = np.all((poly > lo_m) & (poly < hi_m), axis=1)
    return not bool(strictly.any())


def _overlaps(lo: FloatArray, hi: FloatArray, taken: list[tuple[FloatArray, FloatArray]],
              gap: float) -> bool:
    return any(bool(np.all(lo < h + gap) and np.all(hi > lo2 - gap)) for lo2, h in taken)


def _footprint(kind: str, gen: np.random.Generator, width: float | None,
               depth: float | None) -> FloatArray:
    if kind == "rectangular":
        w = width or gen.uniform(3.0, 6.5)
        d = depth or gen.uniform(2.8, 5.5)
        pts = [(0, 0), (w, 0), (w, d), (0, d)]
    elif kind == "l_shaped":
        w = width or gen.uniform(4.0, 7.0)
        d = depth or gen.uniform(3.6, 6.0)
        cw, cd = gen.uniform(0.35, 0.55) * w, gen.uniform(0.35, 0.55) * d
        pts = [(0, 0), (w, 0), (w, d - cd), (w - cw, d - cd), (w - cw, d), (0, d)]
    elif kind == "alcove":
        w = width or gen.uniform(3.5, 6.5)
        d = depth or gen.uniform(3.0, 5.5)
        aw = gen.uniform(0.9, min(1.8, w - 1.2))
        ad = gen.uniform(0.5, 1.2)
        a0 = gen.uniform(0.5, w - aw - 0.5)
        pts = [(0, 0), (w, 0), (w, d), (a0 + aw, d), (a0 + aw, d + ad), (a0, d + ad),
               (a0, d), (0, d)]
    else:
        raise InvalidInput(f"unknown room kind {kind!r}; known kinds: {', '.join(ROOM_KINDS)}")
    poly = np.asarray(pts, dtype=np.float64)
    for _ in range(int(gen.integers(4))):  # a quarter turn keeps the polygon rectilinear and CCW
        poly = np.stack([-poly[:, 1], poly[:, 0]], axis=1)
    centre = (poly.min(axis=0) + poly.max(axis=0)) / 2
    return poly - centre + gen.uniform(-1.0, 1.0, 2)


# --------------------------------------------------------------------------- plans

Rect = tuple[float, float, float, float]  # x0, y0, x1, y1
#: Cell sides on the outside of a plan reach this far, so that clipping the
#: cells by the footprint keeps a recess pushed out of an outer wall, m.
_CELL_REACH_M = 50.0


class _GapSpec(NamedTuple):
    rect: Rect
    kind: str  # "door" or "passage"
    top: float  # drawn door top, m (inf for a passage: it reaches the ceiling)


class _PartSpec(NamedTuple):
    rect: Rect
    gaps: tuple[_GapSpec, ...]


class _Layout(NamedTuple):
    """A plan in the world frame: the footprint, partition slabs and room cells."""

    poly: FloatArray
    parts: tuple[_PartSpec, ...]
    cells: tuple[Rect, ...]


_Gap = tuple[float, float, str, float]  # s0, s1, kind, drawn top


def _draw_gap(gen: np.random.Generator, s_lo: float, s_hi: float,
              kinds: tuple[str, ...] = ("door", "passage")) -> _Gap | None:
    """A door or passage along [s_lo, s_hi], 0.3 m from its ends: (s0, s1, kind, top)."""
    kind = "door" if len(kinds) == 1 or gen.random() < 0.6 else "passage"
    if kind == "passage":
        width = gen.uniform(*PASSAGE_WIDTH_M)
        if s_hi - s_lo < width + 0.6:
            kind = "door"
    if kind == "door":
        width = gen.uniform(*PARTITION_DOOR_WIDTH_M)
        if s_hi - s_lo < width + 0.6:
            return None
    s0 = gen.uniform(s_lo + 0.3, s_hi - 0.3 - width)
    top = gen.uniform(*PARTITION_DOOR_TOP_M) if kind == "door" else math.inf
    return s0, s0 + width, kind, top


def _slab(axis: int, lo: float, hi: float, start: float, end: float,
          gaps: list[_Gap | None]) -> _PartSpec:
    """A partition slab as rectangles: ``axis`` 0 means faces x == lo, hi."""
    def rect(a0: float, a1: float, s0: float, s1: float) -> Rect:
        return (a0, s0, a1, s1) if axis == 0 else (s0, a0, s1, a1)

    specs = tuple(_GapSpec(rect(lo, hi, g[0], g[1]), g[2], g[3]) for g in gaps if g is not None)
    return _PartSpec(rect(lo, hi, start, end), specs)


def _split_widths(gen: np.random.Generator, total: float, n: int, thickness: float) -> FloatArray:
    free = total - (n - 1) * thickness - n * MIN_ROOM_WIDTH_M
    if free < 0:
        raise InvalidInput(f"{total:.2f} m is too short for {n} rooms of >= {MIN_ROOM_WIDTH_M} m")
    return MIN_ROOM_WIDTH_M + free * gen.dirichlet(np.full(n, 2.0))


def _layout(kind: str, gen: np.random.Generator, width: float | None,
            depth: float | None) -> _Layout:
    """The footprint (and partitions and cells) of the kinds added for the family."""
    far = _CELL_REACH_M
    parts: list[_PartSpec] = []
    cells: list[Rect] = []
    if kind == "t_shaped":
        w = width or gen.uniform(5.0, 8.0)
        bd = depth or gen.uniform(2.5, 4.0)
        sw = gen.uniform(2.0, min(3.5, w - 2.0))
        sd = gen.uniform(2.0, 4.0)
        a = gen.uniform(0.8, w - sw - 0.8)
        pts = [(a, 0), (a + sw, 0), (a + sw, sd), (w, sd), (w, sd + bd), (0, sd + bd), (0, sd),
               (a, sd)]
    elif kind == "u_shaped":
        w = width or gen.uniform(5.5, 9.0)
        d = depth or gen.uniform(4.5, 7.0)
        arm_max = max(min(2.8, (w - 1.2) / 2), 1.0)
        a1, a2 = gen.uniform(min(1.5, arm_max), arm_max, 2)
        gd = gen.uniform(1.0, max(d - 1.6, 1.1))
        pts = [(0, 0), (w, 0), (w, d), (w - a2, d), (w - a2, d - gd), (a1, d - gd), (a1, d),
               (0, d)]
    elif kind == "corridor":
        w = width or gen.uniform(5.0, 12.0)
        d = depth or gen.uniform(1.2, 2.0)
        pts = [(0, 0), (w, 0), (w, d), (0, d)]
    elif kind == "hall":
        w = width or gen.uniform(13.5, 16.5)
        d = depth or gen.uniform(8.5, 11.5)
        pts = [(0, 0), (w, 0), (w, d), (0, d)]
    elif kind in ("two_rooms", "three_rooms"):
        n = 2 if kind == "two_rooms" else 3
        w = width or (gen.uniform(6.0, 10.0) if n == 2 else gen.uniform(8.5, 13.0))
        d = depth or gen.uniform(3.5, 6.0)
        t = gen.uniform(*PARTITION_THICKNESS_RANGE_M)
        widths = _split_widths(gen, w, n, t)
        pts = [(0, 0), (w, 0), (w, d), (0, d)]
        x = 0.0
        for k in range(n):
            x1 = x + widths[k]
            cells.append((-far if k == 0 else x, -far, far + w if k == n - 1 else x1, far + d))
            if k < n - 1:
                parts.append(_slab(0, x1, x1 + t, 0.0, d, [_draw_gap(gen, 0.0, d)]))
            x = x1 + t
    elif kind == "corridor_rooms":
        w = width or gen.uniform(7.0, 12.0)
        d = depth or gen.uniform(5.0, 8.0)
        cw = gen.uniform(1.2, 2.0)
        t = gen.uniform(*PARTITION_THICKNESS_RANGE_M)
        n = int(gen.integers(2, 4))
        if w < n * MIN_ROOM_WIDTH_M + (n - 1) * t:
            n = 2
        widths = _split_widths(gen, w, n, t)
        pts = [(0, 0), (w, 0), (w, d), (0, d)]
        cells.append((-far, -far, far + w, cw))
        doors: list[_Gap | None] = []
        x = 0.0
        for k in range(n):
            x1 = x + widths[k]
            cells.append((-far if k == 0 else x, cw + t, far + w if k == n - 1 else x1, far + d))
            doors.append(_draw_gap(gen, x, x1, ("door",)))
            if k < n - 1:
                gap = _draw_gap(gen, cw + t, d, ("door",)) if gen.random() < 0.3 else None
                parts.append(_slab(0, x1, x1 + t, cw + t, d, [gap]))
            x = x1 + t
        parts.insert(0, _slab(1, cw, cw + t, 0.0, w, doors))
    elif kind == "l_split":
        w = width or gen.uniform(6.0, 8.0)
        d = depth or gen.uniform(4.5, 7.0)
        cw, cd = gen.uniform(0.35, 0.55) * w, gen.uniform(0.35, 0.55) * d
        t = gen.uniform(*PARTITION_THICKNESS_RANGE_M)
        pts = [(0, 0), (w, 0), (w, d - cd), (w - cw, d - cd), (w - cw, d), (0, d)]
        if gen.random() < 0.5:  # continue the inner corner's y wall across the L
            parts.append(_slab(1, d - cd, d - cd + t, 0.0, w - cw,
                               [_draw_gap(gen, 0.0, w - cw)]))
            cells += [(-far, -far, far + w, d - cd), (-far, d - cd + t, far + w, far + d)]
        else:  # continue its x wall
            parts.append(_slab(0, w - cw, w - cw + t, 0.0, d - cd,
                               [_draw_gap(gen, 0.0, d - cd)]))
            cells += [(-far, -far, w - cw, far + d), (w - cw + t, -far, far + w, far + d)]
    else:
        raise InvalidInput(f"unknown room kind {kind!r}; known kinds: {', '.join(ROOM_KINDS)}")
    poly = np.asarray(pts, dtype=np.float64)
    turns = int(gen.integers(4))
    for _ in range(turns):  # a quarter turn keeps the polygon rectilinear and CCW
        poly = np.stack([-poly[:, 1], poly[:, 0]], axis=1)
    centre = (poly.min(axis=0) + poly.max(axis=0)) / 2
    shift = gen.uniform(-1.0, 1.0, 2)

    def place(r: Rect) -> Rect:
        c = np.array([[r[0], r[1]], [r[2], r[3]]], dtype=np.float64)
        for _ in range(turns):
            c = np.stack([-c[:, 1], c[:, 0]], axis=1)
        c = c - centre + shift  # the footprint's own arithmetic: shared edges stay equal
        lo, hi = c.min(axis=0), c.max(axis=0)
        return (float(lo[0]), float(lo[1]), float(hi[0]), float(hi[1]))

    placed = tuple(_PartSpec(place(pa.rect), tuple(_GapSpec(place(g.rect), g.kind, g.top)
                                                  for g in pa.gaps)) for pa in parts)
    return _Layout(poly - centre + shift, placed, tuple(place(c) for c in cells))


def _partition(spec: _PartSpec, height: float) -> Partition:
    """A Partition from its rectangles; a door's top stays below the ceiling."""
    x0, y0, x1, y1 = spec.rect
    axis = 0 if x1 - x0 < y1 - y0 else 1
    lo, hi = (x0, x1) if axis == 0 else (y0, y1)
    start, end = (y0, y1) if axis == 0 else (x0, x1)
    openings = []
    for g in sorted(spec.gaps, key=lambda g: g.rect[1 - axis]):
        s0, s1 = (g.rect[1], g.rect[3]) if axis == 0 else (g.rect[0], g.rect[2])
        top = height if g.kind == "passage" else min(g.top, height - DOOR_HEAD_CLEARANCE_M)
        kind: Literal["door", "passage"] = "door" if g.kind == "door" else "passage"
        openings.append(PartitionOpening(s0, s1, float(top), kind))
    return Partition("x" if axis == 0 else "y", lo, hi, start, end, tuple(openings))


def _edge_frame(poly: FloatArray, i: int) -> tuple[FloatArray, FloatArray, FloatArray, float]:
    """Edge i of a CCW polygon: start, unit direction, inward unit normal, length."""
    p0, p1 = poly[i], poly[(i + 1) % len(poly)]
    length = float(np.hypot(*(p1 - p0)))
    u = (p1 - p0) / length
    return p0, u, np.array([-u[1], u[0]]), length


def _blocked_spans(poly: FloatArray, i: int, rects: list[Rect]) -> list[tuple[float, float]]:
    """Where partitions meet axis edge i, as spans of distance from its start, m."""
    p0, u, _, length = _edge_frame(poly, i)
    a = 0 if abs(u[0]) > 0.5 else 1  # the axis the edge runs along
    line = p0[1 - a]
    spans = []
    for r in rects:
        lo, hi = (r[0], r[2]) if a == 0 else (r[1], r[3])
        across = (r[1], r[3]) if a == 0 else (r[0], r[2])
        if min(abs(across[0] - line), abs(across[1] - line)) > 1e-6:
            continue
        s = sorted(((lo - p0[a]) * u[a], (hi - p0[a]) * u[a]))
        if s[1] > 0 and s[0] < length:
            spans.append((s[0], s[1]))
    return spans


def _segments_cross(a0: FloatArray, a1: FloatArray, b0: FloatArray, b1: FloatArray) -> bool:
    def orient(p: FloatArray, q: FloatArray, r: FloatArray) -> float:
        return float((q[0] - p[0]) * (r[1] - p[1]) - (q[1] - p[1]) * (r[0] - p[0]))

    eps = 1e-9
    d1, d2 = orient(b0, b1, a0), orient(b0, b1, a1)
    d3, d4 = orient(a0, a1, b0), orient(a0, a1, b1)
    if ((d1 > eps and d2 < -eps) or (d1 < -eps and d2 > eps)) and \
            ((d3 > eps and d4 < -eps) or (d3 < -eps and d4 > eps)):
        return True

    def on(p: FloatArray, q: FloatArray, r: FloatArray, d: float) -> bool:
        return abs(d) <= eps and min(p[0], q[0]) - eps <= r[0] <= max(p[0], q[0]) + eps and \
            min(p[1], q[1]) - eps <= r[1] <= max(p[1], q[1]) + eps

    return on(b0, b1, a0, d1) or on(b0, b1, a1, d2) or on(a0, a1, b0, d3) or on(a0, a1, b1, d4)


def _is_simple(poly: FloatArray) -> bool:
    """Whether no two non-adjacent edges of the polygon touch."""
    n = len(poly)
    for i in range(n):
        for j in range(i + 2, n):
            if i == 0 and j == n - 1:
                continue
            if _segments_cross(poly[i], poly[(i + 1) % n], poly[j], poly[(j + 1) % n]):
                return False
    return True


def _cut_chamfer(poly: FloatArray, gen: np.random.Generator, rects: list[Rect]) -> FloatArray:
    """Cut one convex corner with a 45-degree wall, legs 0.5-1.5 m, clear of partitions."""
    n = len(poly)
    options: list[tuple[int, float]] = []
    for i in range(n):
        e_in, e_out = poly[i] - poly[i - 1], poly[(i + 1) % n] - poly[i]
        if e_in[0] * e_out[1] - e_in[1] * e_out[0] <= 0:
            continue  # reflex corner
        limit = CHAMFER_LEG_RANGE_M[1]
        for k, from_start in (((i - 1) % n, False), (i, True)):
            _, _, _, length = _edge_frame(poly, k)
            limit = min(limit, length - 0.3)
            for s0, s1 in _blocked_spans(poly, k, rects):
                limit = min(limit, (s0 if from_start else length - s1) - 0.3)
        if limit >= CHAMFER_LEG_RANGE_M[0]:
            options.append((i, limit))
    if not options:
        return poly
    i, limit = options[int(gen.integers(len(options)))]
    leg = gen.uniform(CHAMFER_LEG_RANGE_M[0], limit)
    corner = poly[i]
    back = np.sign(poly[i - 1] - corner)
    ahead = np.sign(poly[(i + 1) % n] - corner)
    cut = np.array([corner + leg * back, corner + leg * ahead])
    return np.concatenate([poly[:i], cut, poly[i + 1:]])


def _add_inset(poly: FloatArray, gen: np.random.Generator, mode: str,
               rects: list[Rect]) -> FloatArray:
    """Push a rectilinear notch into ("pillar") or out of ("recess") one axis edge."""
    n = len(poly)
    axis_edges = [i for i in range(n)
                  if _edge_kind(tuple(poly[i]), tuple(poly[(i + 1) % n])) in ("x", "y")]
    lengths = np.array([_edge_frame(poly, i)[3] for i in axis_edges])
    usable = lengths >= INSET_WIDTH_RANGE_M[0] + 0.6
    if not usable.any():
        return poly
    weights = np.where(usable, lengths, 0.0)
    for _ in range(30):
        i = axis_edges[int(gen.choice(len(axis_edges), p=weights / weights.sum()))]
        p0, u, inward, length = _edge_frame(poly, i)
        width = gen.uniform(INSET_WIDTH_RANGE_M[0], min(INSET_WIDTH_RANGE_M[1], length - 0.6))
        s0 = gen.uniform(0.3, length - 0.3 - width)
        depth_m = gen.uniform(*INSET_DEPTH_RANGE_M)
        spans = _blocked_spans(poly, i, rects)
        if any(s0 - 0.3 < b1 and s0 + width + 0.3 > b0 for b0, b1 in spans):
            continue
        a = 0 if abs(u[0]) > 0.5 else 1
        if any(_face_on_line(r, a, float(p0[1 - a])) for r in rects):
            continue  # a partition face continues this wall: a notch would cut a room's side
        n_dir = inward if mode == "pillar" else -inward
        q0 = p0 + s0 * u
        q1 = p0 + (s0 + width) * u
        notch = np.array([q0, q0 + depth_m * n_dir, q1 + depth_m * n_dir, q1])
        candidate = np.concatenate([poly[:i + 1], notch, poly[i + 1:]])
        if not _is_simple(candidate):
            continue
        lo, hi = notch.min(axis=0), notch.max(axis=0)
        if any(lo[0] < r[2] + 0.3 and hi[0] > r[0] - 0.3 and lo[1] < r[3] + 0.3
               and hi[1] > r[1] - 0.3 for r in rects):
            continue
        return candidate
    return poly


def _face_on_line(r: Rect, a: int, line: float) -> bool:
    """Whether slab r runs along axis ``a`` with a face on the line ``p[1 - a] == line``."""
    along = r[2] - r[0] if a == 0 else r[3] - r[1]
    across = r[3] - r[1] if a == 0 else r[2] - r[0]
    lo, hi = (r[1], r[3]) if a == 0 else (r[0], r[2])
    return along > across and (abs(lo - line) < 1e-6 or abs(hi - line) < 1e-6)


def _clip_to_rect(poly: FloatArray, rect: Rect) -> FloatArray:
    """Sutherland-Hodgman clip of a polygon (K, 2) by an axis-aligned rectangle."""
    out = [tuple(p) for p in poly]
    for axis, bound, keep_below in ((0, rect[0], False), (0, rect[2], True),
                                    (1, rect[1], False), (1, rect[3], True)):
        src, out = out, []
        if not src:
            break
        for k in range(len(src)):
            cur, prev = np.asarray(src[k]), np.asarray(src[k - 1])
            cur_in = cur[axis] <= bound if keep_below else cur[axis] >= bound
            prev_in = prev[axis] <= bound if keep_below else prev[axis] >= bound
            if cur_in != prev_in:
                f = (bound - prev[axis]) / (cur[axis] - prev[axis])
                x = prev + f * (cur - prev)
                x[axis] = bound
                out.append(tuple(x))
            if cur_in:
                out.append(tuple(cur))
    return _clean_polygon(np.asarray(out, dtype=np.float64).reshape(-1, 2))


def _clean_polygon(poly: FloatArray, eps: float = 1e-9) -> FloatArray:
    """Drop repeated and collinear corners."""
    pts = [p for k, p in enumerate(poly) if np.abs(p - poly[k - 1]).max() > eps] if len(poly) \
        else []
    changed = True
    while changed and len(pts) >= 3:
        changed = False
        for k in range(len(pts)):
            a, b, c = pts[k - 1], pts[k], pts[(k + 1) % len(pts)]
            if abs((b[0] - a[0]) * (c[1] - b[1]) - (b[1] - a[1]) * (c[0] - b[0])) <= eps:
                del pts[k]
                changed = True
                break
    return np.asarray(pts, dtype=np.float64).reshape(-1, 2)


def _place_openings(walls: tuple[WallTruth, ...], height: float, gen: np.random.Generator,
                    n_windows: int, n_doors: int,
                    blocked: Mapping[int, list[tuple[float, float]]] | None = None,
                    ) -> tuple[Opening, ...]:
    lengths = np.array([w.end - w.start for w in walls])
    taken: dict[int, list[tuple[float, float]]] = {
        i: list((blocked or {}).get(i, [])) for i in range(len(walls))}
    openings: list[Opening] = []
    plan: list[Literal["window", "door"]] = []
    plan += ["door"] * n_doors
    plan += ["window"] * n_windows
    for kind in plan:
        for _ in range(40):
            i = int(gen.choice(len(walls), p=lengths / lengths.sum()))
            wall = walls[i]
            if kind == "door":
                width, bottom, top = gen.uniform(0.8, 0.95), 0.0, gen.uniform(1.95, 2.1)
                top = min(top, height - DOOR_HEAD_CLEARANCE_M)
            else:
                width = gen.uniform(0.6, 1.6)
                bottom = gen.uniform(0.7, 1.0)
                top = min(bottom + gen.uniform(0.8, 1.4), height - 0.15)
            if wall.end - wall.start < width + 0.6:
                continue
            s0 = gen.uniform(wall.start + 0.3, wall.end - 0.3 - width)
            if any(s0 < e + 0.3 and s0 + width > s - 0.3 for s, e in taken[i]):
                continue
            taken[i].append((s0, s0 + width))
            openings.append(Opening(i, s0, s0 + width, bottom, top, kind))
            break
    return tuple(openings)


_HEIGHT_CATALOGUE_M = ((0.4, 0.5), (0.75, 0.9), (0.85, 1.0), (1.1, 1.3), (1.8, 2.1))


def make_room(
    kind: str = "rectangular",
    rng: RngLike = None,
    *,
    width: float | None = None,
    depth: float | None = None,
    height: float | None = None,
    windows: int | None = None,
    doors: int | None = None,
    n_against: int | None = None,
    n_free: int | None = None,
    items: bool = True,
    round_objects: bool = True,
    furniture: str = "normal",
    chamfer: bool = False,
    inset: str | None = None,
) -> Room:
    """Make a furnished room in the world frame (z up, floor at z = 0).

    Parameters
    ----------
    kind : one of ROOM_KINDS
        "rectangular", "l_shaped", "alcove", "t_shaped", "u_shaped",
        "corridor" (1.2-2 m wide, 5-12 m long), "hall" (about 15 x 10 m), or
        a multi-room plan: "two_rooms", "three_rooms" (a rectangle split by
        partitions with a door or a passage each), "corridor_rooms" (a
        corridor along one side, 2-3 rooms off it, a door each), "l_split"
        (an L split at its inner corner).
    rng : numpy Generator, int or None
        Seed or generator of every random choice.
    width, depth : float, optional
        Size of the main rectangle, m (random when None; a corridor's
        length and width, a hall's or a plan's outline).
    height : float, optional
        Floor-to-ceiling height, m (uniform in 2.4-3.2 when None; 2.1 and
        4.5 work too: door tops stay 5 cm below the ceiling, furniture 0.3 m).
    windows : int, optional
        Number of windows (1-2 when None; 0 for none).
    doors : int, optional
        Number of doors (0-1 when None).
    n_against, n_free : int, optional
        Furniture boxes touching a wall / free-standing tables and chests.
    items : bool
        Put small boxes on the tables.
    round_objects : bool
        Add a bin, maybe a round table, and a blob.
    furniture : one of FURNITURE_LEVELS
        "normal" (the boxes, tables, items and round clutter above), "none",
        "sparse" (1-2 boxes), "crowded" (12-25 objects: tables with chairs,
        shelves, items), "against_walls" (boxes along most of one or two
        walls, a few more against others) or "wardrobes" (2-4 boxes
        1.9-2.2 m tall, 0.55-0.65 m deep, 1-2.4 m wide against walls).
    chamfer : bool
        Cut one convex corner with a 45-degree wall (legs 0.5-1.5 m).
    inset : {None, "recess", "pillar"}
        Push a notch 0.15-0.5 m deep and 0.6-2.5 m wide out of one wall
        (a recess) or into the room (a pillar, a chimney breast).

    Returns
    -------
    Room
    """
    if furniture not in FURNITURE_LEVELS:
        raise InvalidInput(f"unknown furniture level {furniture!r}; known: "
                           f"{', '.join(FURNITURE_LEVELS)}")
    if inset not in (None, "recess", "pillar"):
        raise InvalidInput(f"inset must be None, 'recess' or 'pillar', got {inset!r}")
    gen = _generator(rng)
    if kind in ("rectangular", "l_shaped", "alcove"):
        layout = _Layout(_footprint(kind, gen, width, depth), (), ())
    else:
        layout = _layout(kind, gen, width, depth)
    h = float(height if height is not None else gen.uniform(2.4, 3.2))
    slabs = [part.rect for part in layout.parts]
    poly = layout.poly
    if chamfer:
        poly = _cut_chamfer(poly, gen, slabs)
    if inset is not None:
        poly = _add_inset(poly, gen, inset, slabs)
    footprint = tuple((float(x), float(y)) for x, y in poly)
    partitions = tuple(_partition(spec, h) for spec in layout.parts)
    outer = _walls_from_footprint(footprint)
    walls = outer + tuple(face for part in partitions for face in part.faces())
    n_windows = int(gen.integers(1, 3)) if windows is None else windows
    n_doors = int(gen.integers(0, 2)) if doors is None else doors
    openings = _place_openings(outer, h, gen, n_windows, n_doors,
                               _partition_ends(outer, partitions))

    taken: list[tuple[FloatArray, FloatArray]] = []
    for o in openings:  # keep the floor in front of a door clear
        if o.kind != "door":
            continue
        wall = walls[o.wall]
        a, b = wall.axis_index, 1 - wall.axis_index
        lo, hi = np.zeros(2), np.zeros(2)
        lo[a], hi[a] = sorted((wall.offset, wall.offset + wall.inward * 0.9))
        lo[b], hi[b] = o.start, o.end
        taken.append((lo, hi))
    taken += _partition_keepouts(partitions)
    rooms = tuple(tuple((float(x), float(y)) for x, y in _clip_to_rect(poly, cell))
                  for cell in layout.cells)
    if furniture != "normal":
        boxes_, cylinders_, blobs_ = _furnish(furniture, gen, poly, walls, openings, taken, h,
                                              items, round_objects)
        return _room(kind, footprint, h, openings, boxes_, cylinders_, blobs_, partitions, rooms,
                     chamfer)

    boxes: list[Box] = []
    lengths = np.array([w.end - w.start for w in walls])
    for _ in range(int(gen.integers(2, 5)) if n_against is None else n_against):
        for _attempt in range(30):
            i = int(gen.choice(len(walls), p=lengths / lengths.sum()))
            wall = walls[i]
            a, b = wall.axis_index, 1 - wall.axis_index
            w_len = gen.uniform(0.5, 2.0)
            depth_m = gen.uniform(0.35, 0.65)
            lo_h, hi_h = _HEIGHT_CATALOGUE_M[int(gen.integers(len(_HEIGHT_CATALOGUE_M)))]
            box_h = min(gen.uniform(lo_h, hi_h), h - 0.3)
            if wall.end - wall.start < w_len + 0.1:
                continue
            s0 = gen.uniform(wall.start + 0.02, wall.end - w_len - 0.02)
            blocked = any(
                o.wall == i and s0 < o.end + 0.05 and s0 + w_len > o.start - 0.05
                and (o.kind == "door" or box_h > o.bottom - 0.05)
                for o in openings
            )
            if blocked:
                continue
            lo, hi = np.zeros(2), np.zeros(2)
            lo[a], hi[a] = sorted((wall.offset, wall.offset + wall.inward * depth_m))
            lo[b], hi[b] = s0, s0 + w_len
            if not _rect_inside(lo, hi, poly, -1e-6) or _overlaps(lo, hi, taken, 0.05):
                continue
            taken.append((lo, hi))
            boxes.append(Box((lo[0], lo[1], 0.0), (hi[0], hi[1], box_h)))
            break

    tables: list[Box] = []
    for _ in range(int(gen.integers(1, 3)) if n_free is None else n_free):
        for _attempt in range(30):
            is_table = bool(gen.random() < 0.7)
            if is_table:
                size = np.array([gen.uniform(0.8, 1.6), gen.uniform(0.6, 1.0)])
                box_h = gen.uniform(0.70, 0.78)
            else:
                size = gen.uniform(0.4, 0.8, 2)
                box_h = gen.uniform(0.4, 0.5)
            if gen.random() < 0.5:
                size = size[::-1]
            if np.any(poly.max(axis=0) - poly.min(axis=0) < size):
                continue  # wider than the room (a corridor)
            lo = gen.uniform(poly.min(axis=0), poly.max(axis=0) - size)
            hi = lo + size
            if not _rect_inside(lo, hi, poly, 0.35) or _overlaps(lo, hi, taken, 0.3):
                continue
            taken.append((lo, hi))
            box = Box((lo[0], lo[1], 0.0), (hi[0], hi[1], box_h))
            boxes.append(box)
            if is_table:
                tables.append(box)
            break

    if items:
        for table in tables:
            boxes.extend(_items_on(gen, table))

    cylinders: list[Cylinder] = []
    blobs: list[Blob] = []
    if round_objects:
        specs = [("bin", 0.05, 0.05)]
        if gen.random() < 0.5:
            specs.append(("table", 0.3, 0.3))
        specs.append(("blob", 0.1, 0.1))
        for what, margin, gap in specs:
            for _attempt in range(40):
                if what == "bin":
                    r, top = gen.uniform(0.12, 0.2), gen.uniform(0.3, 0.5)
                    half = np.array([r, r])
                elif what == "table":
                    r, top = gen.uniform(0.35, 0.5), gen.uniform(0.7, 0.76)
                    half = np.array([r, r])
                else:
                    radii = np.array([gen.uniform(0.25, 0.4), gen.uniform(0.25, 0.4),
                                      gen.uniform(0.18, 0.28)])
                    half = radii[:2]
                if np.any(poly.max(axis=0) - poly.min(axis=0) < 2 * half):
                    continue
                c = gen.uniform(poly.min(axis=0) + half, poly.max(axis=0) - half)
                lo, hi = c - half, c + half
                if not _rect_inside(lo, hi, poly, margin) or _overlaps(lo, hi, taken, gap):
                    continue
                taken.append((lo, hi))
                if what == "blob":
                    blobs.append(Blob((c[0], c[1], radii[2]), _vec3(radii)))
                else:
                    cylinders.append(Cylinder((c[0], c[1]), r, 0.0, top))
                break

    return _room(kind, footprint, h, openings, boxes, cylinders, blobs, partitions, rooms,
                 chamfer)


def _room(kind: str, footprint: tuple[Vec2, ...], h: float, openings: tuple[Opening, ...],
          boxes: list[Box], cylinders: list[Cylinder], blobs: list[Blob],
          partitions: tuple[Partition, ...], rooms: tuple[tuple[Vec2, ...], ...],
          chamfer: bool) -> Room:
    """The Room, every number a plain float."""
    def clean(v: tuple[float, ...]) -> tuple[float, ...]:
        return tuple(float(x) for x in v)

    return Room(
        kind=kind,
        footprint=footprint,
        height=h,
        openings=tuple(
            Opening(o.wall, float(o.start), float(o.end), float(o.bottom), float(o.top), o.kind)
            for o in openings
        ),
        boxes=tuple(Box(_vec3(clean(b.lo)), _vec3(clean(b.hi)), b.kind, b.group)
                    for b in boxes),
        cylinders=tuple(
            Cylinder((float(c.center[0]), float(c.center[1])), float(c.radius), c.bottom,
                     float(c.top))
            for c in cylinders
        ),
        blobs=tuple(Blob(_vec3(clean(s.center)), _vec3(clean(s.radii))) for s in blobs),
        partitions=partitions,
        rooms=rooms if len(rooms) > 1 else (),
        allow_oblique=chamfer,
    )


def _partition_ends(outer: tuple[WallTruth, ...], partitions: tuple[Partition, ...]
                    ) -> dict[int, list[tuple[float, float]]]:
    """Where each partition meets an outer wall: spans along the wall, m."""
    out: dict[int, list[tuple[float, float]]] = {}
    for i, w in enumerate(outer):
        for part in partitions:
            if part.axis == w.axis:
                continue  # parallel to the wall
            if min(abs(part.start - w.offset), abs(part.end - w.offset)) < 1e-6 and \
                    part.lo < w.end and part.hi > w.start:
                out.setdefault(i, []).append((part.lo, part.hi))
    return out


#: Furniture may touch a partition's faces: its keep-out is the slab shrunk by this, m.
_SLAB_SHRINK_M = 0.06
#: The floor this far in front of a door or a passage stays clear, m.
_DOOR_CLEARANCE_M = 0.9


def _partition_keepouts(partitions: tuple[Partition, ...]
                        ) -> list[tuple[FloatArray, FloatArray]]:
    """Rectangles furniture must keep out of: the slabs, and the floor before their gaps."""
    out = []
    for part in partitions:
        a, b = part.axis_index, 1 - part.axis_index
        lo, hi = np.zeros(2), np.zeros(2)
        lo[a], hi[a] = part.lo + _SLAB_SHRINK_M, part.hi - _SLAB_SHRINK_M
        lo[b], hi[b] = part.start + _SLAB_SHRINK_M, part.end - _SLAB_SHRINK_M
        out.append((lo, hi))
        for o in part.openings:
            lo, hi = np.zeros(2), np.zeros(2)
            lo[a], hi[a] = part.lo - _DOOR_CLEARANCE_M, part.hi + _DOOR_CLEARANCE_M
            lo[b], hi[b] = o.start, o.end
            out.append((lo, hi))
    return out


Taken = list[tuple[FloatArray, FloatArray]]


def _opening_blocks(openings: tuple[Opening, ...], i: int, s0: float, s1: float,
                    box_h: float) -> bool:
    """Whether a box against wall i over [s0, s1], ``box_h`` tall, covers a door or window."""
    return any(o.wall == i and s0 < o.end + 0.05 and s1 > o.start - 0.05
               and (o.kind == "door" or box_h > o.bottom - 0.05) for o in openings)


def _wall_box(wall: WallTruth, s0: float, s1: float, depth_m: float
              ) -> tuple[FloatArray, FloatArray]:
    a, b = wall.axis_index, 1 - wall.axis_index
    lo, hi = np.zeros(2), np.zeros(2)
    lo[a], hi[a] = sorted((wall.offset, wall.offset + wall.inward * depth_m))
    lo[b], hi[b] = s0, s1
    return lo, hi


def _against_box(gen: np.random.Generator, walls: tuple[WallTruth, ...],
                 openings: tuple[Opening, ...], poly: FloatArray, taken: Taken, h: float,
                 width_m: tuple[float, float], depth_m: tuple[float, float],
                 height_m: tuple[float, float] | None = None, attempts: int = 30) -> Box | None:
    """A box against a wall (chosen by length), clear of openings and of what is taken."""
    lengths = np.array([w.end - w.start for w in walls])
    for _ in range(attempts):
        i = int(gen.choice(len(walls), p=lengths / lengths.sum()))
        wall = walls[i]
        w_len = gen.uniform(*width_m)
        d = gen.uniform(*depth_m)
        if height_m is None:
            lo_h, hi_h = _HEIGHT_CATALOGUE_M[int(gen.integers(len(_HEIGHT_CATALOGUE_M)))]
            box_h = min(gen.uniform(lo_h, hi_h), h - 0.3)
        else:
            box_h = min(gen.uniform(*height_m), h - 0.15)
        if wall.end - wall.start < w_len + 0.1:
            continue
        s0 = gen.uniform(wall.start + 0.02, wall.end - w_len - 0.02)
        if _opening_blocks(openings, i, s0, s0 + w_len, box_h):
            continue
        lo, hi = _wall_box(wall, s0, s0 + w_len, d)
        if not _rect_inside(lo, hi, poly, -1e-6) or _overlaps(lo, hi, taken, 0.05):
            continue
        taken.append((lo, hi))
        return Box((lo[0], lo[1], 0.0), (hi[0], hi[1], box_h))
    return None


def _free_box(gen: np.random.Generator, poly: FloatArray, taken: Taken, table: bool,
              margin: float = 0.35, attempts: int = 30) -> Box | None:
    """A free-standing table (0.7-0.78 m) or chest (0.4-0.5 m), 0.3 m from everything."""
    for _ in range(attempts):
        if table:
            size = np.array([gen.uniform(0.8, 1.8), gen.uniform(0.6, 1.0)])
            box_h = gen.uniform(0.70, 0.78)
        else:
            size = gen.uniform(0.4, 0.8, 2)
            box_h = gen.uniform(0.4, 0.5)
        if gen.random() < 0.5:
            size = size[::-1]
        if np.any(poly.max(axis=0) - poly.min(axis=0) < size):
            continue
        lo = gen.uniform(poly.min(axis=0), poly.max(axis=0) - size)
        hi = lo + size
        if not _rect_inside(lo, hi, poly, margin) or _overlaps(lo, hi, taken, 0.3):
            continue
        taken.append((lo, hi))
        return Box((lo[0], lo[1], 0.0), (hi[0], hi[1], box_h))
    return None


def _beside(t_lo: FloatArray, t_hi: FloatArray, axis: int, sign: int, gap: float,
            size: float) -> tuple[float, float]:
    """Along ``axis``, the span of ``size`` that starts ``gap`` beyond the
    ``sign`` side of the rectangle ``t_lo``-``t_hi`` (a negative gap reaches under it)."""
    start = t_hi[axis] + gap if sign > 0 else t_lo[axis] - gap - size
    return float(start), float(start + size)


def _chairs(gen: np.random.Generator, table: Box, poly: FloatArray, taken: Taken) -> list[Box]:
    """2-4 chair-sized boxes 3-12 cm from a table's sides."""
    out = []
    t_lo, t_hi = np.asarray(table.lo[:2]), np.asarray(table.hi[:2])
    for _ in range(int(gen.integers(2, 5))):
        for _attempt in range(8):
            size = gen.uniform(0.4, 0.5)
            c, sign = int(gen.integers(2)), (1 if gen.random() < 0.5 else -1)
            gap = gen.uniform(0.03, 0.12)
            lo, hi = np.zeros(2), np.zeros(2)
            lo[c], hi[c] = _beside(t_lo, t_hi, c, sign, gap, size)
            o = 1 - c
            lo[o] = gen.uniform(t_lo[o] - 0.1, max(t_hi[o] - size + 0.1, t_lo[o] - 0.1 + 1e-3))
            hi[o] = lo[o] + size
            if not _rect_inside(lo, hi, poly, 0.05) or _overlaps(lo, hi, taken, 0.02):
                continue
            taken.append((lo, hi))
            out.append(Box((lo[0], lo[1], 0.0), (hi[0], hi[1], gen.uniform(0.45, 0.95))))
            break
    return out


def _items_on(gen: np.random.Generator, table: Box) -> list[Box]:
    """1-3 small boxes on a table top."""
    out: list[Box] = []
    on_top: Taken = []
    t_lo, t_hi = np.asarray(table.lo[:2]), np.asarray(table.hi[:2])
    for _ in range(int(gen.integers(1, 4))):
        for _attempt in range(20):
            size = gen.uniform(0.1, 0.35, 2)
            item_h = gen.uniform(0.05, 0.3)
            if np.any(size > t_hi - t_lo - 0.06):
                continue
            lo = gen.uniform(t_lo + 0.03, t_hi - 0.03 - size)
            hi = lo + size
            if _overlaps(lo, hi, on_top, 0.02):
                continue
            on_top.append((lo, hi))
            top = table.hi[2]
            out.append(Box((lo[0], lo[1], top), (hi[0], hi[1], top + item_h), "item"))
            break
    return out


def _bin(gen: np.random.Generator, poly: FloatArray, taken: Taken) -> Cylinder | None:
    for _ in range(40):
        r, top = gen.uniform(0.12, 0.2), gen.uniform(0.3, 0.5)
        c = gen.uniform(poly.min(axis=0) + r, poly.max(axis=0) - r)
        lo, hi = c - r, c + r
        if not _rect_inside(lo, hi, poly, 0.05) or _overlaps(lo, hi, taken, 0.05):
            continue
        taken.append((lo, hi))
        return Cylinder((float(c[0]), float(c[1])), float(r), 0.0, float(top))
    return None


def _fill_wall(gen: np.random.Generator, walls: tuple[WallTruth, ...], i: int,
               openings: tuple[Opening, ...], poly: FloatArray, taken: Taken,
               h: float) -> list[Box]:
    """Boxes side by side along most of wall i (cabinets, sideboards, shelves)."""
    wall = walls[i]
    out = []
    s = wall.start + gen.uniform(0.02, 0.15)
    end = wall.end - 0.02
    depth_m = gen.uniform(0.4, 0.6)
    while end - s >= 0.3:
        w_len = min(gen.uniform(0.4, 1.6), end - s)
        lo_h, hi_h = _HEIGHT_CATALOGUE_M[int(gen.integers(len(_HEIGHT_CATALOGUE_M)))]
        box_h = min(gen.uniform(lo_h, hi_h), h - 0.3)
        if _opening_blocks(openings, i, s, s + w_len, box_h):
            s += 0.1
            continue
        lo, hi = _wall_box(wall, s, s + w_len, depth_m + gen.uniform(-0.05, 0.05))
        if not _rect_inside(lo, hi, poly, -1e-6) or _overlaps(lo, hi, taken, 0.0):
            s += 0.1
            continue
        taken.append((lo, hi))
        out.append(Box((lo[0], lo[1], 0.0), (hi[0], hi[1], box_h)))
        s += w_len + gen.uniform(0.0, 0.04)
    return out


def _furnish(level: str, gen: np.random.Generator, poly: FloatArray,
             walls: tuple[WallTruth, ...], openings: tuple[Opening, ...], taken: Taken,
             h: float, items: bool, round_objects: bool
             ) -> tuple[list[Box], list[Cylinder], list[Blob]]:
    """Furniture of the levels other than "normal" (see make_room).

    ``taken`` holds what must stay clear: door clearances, partition keep-outs.
    """
    boxes: list[Box] = []
    cylinders: list[Cylinder] = []
    tables: list[Box] = []

    def add(box: Box | None) -> None:
        if box is not None:
            boxes.append(box)

    def table_and_bin() -> None:
        # Half the time a free table (with items), and a round bin.
        if gen.random() < 0.5:
            table = _free_box(gen, poly, taken, table=True)
            if table is not None:
                boxes.append(table)
                if items:
                    boxes.extend(_items_on(gen, table))
        if round_objects:
            bin_ = _bin(gen, poly, taken)
            if bin_ is not None:
                cylinders.append(bin_)

    if level == "none":
        return [], [], []
    if level == "sparse":
        add(_against_box(gen, walls, openings, poly, taken, h, (0.5, 2.0), (0.35, 0.65)))
        if gen.random() < 0.5:
            add(_free_box(gen, poly, taken, table=bool(gen.random() < 0.6)))
        return boxes, [], []
    if level == "crowded":
        target = int(gen.integers(12, 26))
        for _ in range(int(gen.integers(1, 4))):
            table = _free_box(gen, poly, taken, table=True, margin=0.7)
            if table is not None:
                tables.append(table)
                boxes.append(table)
                boxes += _chairs(gen, table, poly, taken)
        for _ in range(int(gen.integers(1, 4))):  # shelves
            add(_against_box(gen, walls, openings, poly, taken, h, (0.6, 1.6), (0.28, 0.4),
                             (1.0, 2.0)))
        if items:
            for table in tables:
                boxes += _items_on(gen, table)
        if round_objects:
            bin_ = _bin(gen, poly, taken)
            if bin_ is not None:
                cylinders.append(bin_)
        for _ in range(40):
            if len(boxes) + len(cylinders) >= target:
                break
            if gen.random() < 0.6:
                add(_against_box(gen, walls, openings, poly, taken, h, (0.4, 1.6), (0.35, 0.65),
                                 attempts=5))
            else:
                add(_free_box(gen, poly, taken, table=False, attempts=5))
        return boxes, cylinders, []
    if level == "against_walls":
        lengths = np.array([w.end - w.start for w in walls])
        long_walls = np.flatnonzero(lengths >= 1.5)
        if len(long_walls):
            k = min(int(gen.integers(1, 3)), len(long_walls))
            weights = lengths[long_walls] / lengths[long_walls].sum()
            for i in gen.choice(long_walls, size=k, replace=False, p=weights):
                boxes += _fill_wall(gen, walls, int(i), openings, poly, taken, h)
        for _ in range(int(gen.integers(1, 4))):
            add(_against_box(gen, walls, openings, poly, taken, h, (0.5, 2.0), (0.35, 0.65)))
        table_and_bin()
        return boxes, cylinders, []
    if level == "living":
        return _furnish_living(gen, poly, walls, openings, taken, h, items, round_objects)
    # wardrobes
    for _ in range(int(gen.integers(2, 5))):
        add(_against_box(gen, walls, openings, poly, taken, h, (1.0, 2.4), (0.55, 0.65),
                         (1.9, 2.2)))
    table_and_bin()
    return boxes, cylinders, []


#: Parts of composite furniture ("living"): a table's top and legs, a
#: chair's seat, back and legs, boards of shelf units, m.
TABLE_TOP_M = 0.03
TABLE_LEG_M = 0.05
CHAIR_SEAT_M = 0.05
CHAIR_LEG_M = 0.035
BOARD_M = 0.02


def _legged_table(t: Box, group: int) -> list[Box]:
    """A table in the footprint and height of ``t``: a top on four legs."""
    lo, hi, top = t.lo, t.hi, t.hi[2]
    parts = [Box((lo[0], lo[1], top - TABLE_TOP_M), (hi[0], hi[1], top), "box", group)]
    for x in (lo[0], hi[0] - TABLE_LEG_M):
        for y in (lo[1], hi[1] - TABLE_LEG_M):
            parts.append(Box((x, y, 0.0), (x + TABLE_LEG_M, y + TABLE_LEG_M, top - TABLE_TOP_M),
                             "box", group))
    return parts


def _chair(lo: FloatArray, hi: FloatArray, seat: float, back: float, axis: int, sign: int,
           group: int) -> list[Box]:
    """A chair on ``lo``-``hi`` (x, y): seat at ``seat`` m, a back up to ``back`` m
    on its ``sign`` side along ``axis``, four legs."""
    parts = [Box((lo[0], lo[1], seat - CHAIR_SEAT_M), (hi[0], hi[1], seat), "box", group)]
    b_lo, b_hi = np.array([lo[0], lo[1], seat]), np.array([hi[0], hi[1], back])
    if sign > 0:
        b_lo[axis] = hi[axis] - CHAIR_SEAT_M
    else:
        b_hi[axis] = lo[axis] + CHAIR_SEAT_M
    parts.append(Box(_vec3(b_lo), _vec3(b_hi), "box", group))
    for x in (lo[0], hi[0] - CHAIR_LEG_M):
        for y in (lo[1], hi[1] - CHAIR_LEG_M):
            parts.append(Box((x, y, 0.0), (x + CHAIR_LEG_M, y + CHAIR_LEG_M,
                                           seat - CHAIR_SEAT_M), "box", group))
    return parts


def _chairs_at(gen: np.random.Generator, table: Box, poly: FloatArray, taken: Taken,
               groups: Iterator[int]) -> list[Box]:
    """2-4 chairs at a legged table's sides, half of them pushed under its top
    (the seat 15-25 cm under it, the back outside)."""
    out: list[Box] = []
    t_lo, t_hi = np.asarray(table.lo[:2]), np.asarray(table.hi[:2])
    # A chair may reach under the table's top: only the rest must stay clear.
    others = [r for r in taken if not (np.allclose(r[0], t_lo) and np.allclose(r[1], t_hi))]
    for _ in range(int(gen.integers(2, 5))):
        for _attempt in range(8):
            size = gen.uniform(0.42, 0.5)
            c, sign = int(gen.integers(2)), (1 if gen.random() < 0.5 else -1)
            reach = -gen.uniform(0.15, 0.25) if gen.random() < 0.5 else gen.uniform(0.03, 0.12)
            lo, hi = np.zeros(2), np.zeros(2)
            lo[c], hi[c] = _beside(t_lo, t_hi, c, sign, reach, size)
            o = 1 - c
            if t_hi[o] - t_lo[o] < size + 2 * TABLE_LEG_M + 0.06:
                continue
            lo[o] = gen.uniform(t_lo[o] + TABLE_LEG_M + 0.03, t_hi[o] - TABLE_LEG_M - 0.03 - size)
            hi[o] = lo[o] + size
            if not _rect_inside(lo, hi, poly, 0.05) or _overlaps(lo, hi, others, 0.02):
                continue
            taken.append((lo, hi))
            others.append((lo, hi))
            seat = gen.uniform(0.42, 0.48)
            out += _chair(lo, hi, seat, gen.uniform(0.8, 0.95), c, sign, next(groups))
            break
    return out


def _wall_side(box: Box, walls: tuple[WallTruth, ...]) -> tuple[int, int]:
    """The (axis, side) of ``box``'s face that stands on a wall (from ``_against_box``)."""
    for w in walls:
        a = w.axis_index
        for side, face in ((-1, box.lo[a]), (1, box.hi[a])):
            if abs(face - w.offset) < 1e-6 and w.inward == -side:
                return a, side
    return 0, -1


def _sofa(box: Box, walls: tuple[WallTruth, ...], group: int) -> list[Box]:
    """A sofa in ``box``: a base to 0.42 m, a back on the wall's side, two arms."""
    a, side = _wall_side(box, walls)
    lo, hi = np.asarray(box.lo, dtype=float), np.asarray(box.hi, dtype=float)
    base_hi = hi.copy()
    base_hi[2] = 0.42
    back_lo = lo.copy()
    back_hi = hi.copy()
    if side > 0:
        back_lo[a] = hi[a] - 0.2
    else:
        back_hi[a] = lo[a] + 0.2
    parts = [Box(_vec3(lo), _vec3(base_hi), "box", group),
             Box((back_lo[0], back_lo[1], 0.42), _vec3(back_hi), "box", group)]
    o = 1 - a
    for end in (-1, 1):
        arm_lo, arm_hi = lo.copy(), hi.copy()
        arm_lo[2], arm_hi[2] = 0.42, 0.62
        if end > 0:
            arm_lo[o] = hi[o] - 0.18
        else:
            arm_hi[o] = lo[o] + 0.18
        parts.append(Box(_vec3(arm_lo), _vec3(arm_hi), "box", group))
    return parts


def _bed(box: Box, walls: tuple[WallTruth, ...], group: int) -> list[Box]:
    """A bed in ``box``: a frame to 0.25 m, a mattress to 0.5 m, a headboard on the wall."""
    a, side = _wall_side(box, walls)
    lo, hi = np.asarray(box.lo, dtype=float), np.asarray(box.hi, dtype=float)
    frame_hi = hi.copy()
    frame_hi[2] = 0.25
    head_lo, head_hi = lo.copy(), hi.copy()
    if side > 0:
        head_lo[a] = hi[a] - 0.06
    else:
        head_hi[a] = lo[a] + 0.06
    mat_lo, mat_hi = lo + 0.03, hi - 0.03
    mat_lo[2], mat_hi[2] = 0.25, 0.5
    return [Box(_vec3(lo), _vec3(frame_hi), "box", group),
            Box(_vec3(mat_lo), _vec3(mat_hi), "box", group),
            Box((head_lo[0], head_lo[1], 0.25), _vec3(head_hi), "box", group)]


def _shelf_unit(gen: np.random.Generator, box: Box, walls: tuple[WallTruth, ...],
                group: int) -> list[Box]:
    """An open shelf unit in ``box`` (back on the wall), full of books: one object."""
    a, side = _wall_side(box, walls)
    o = 1 - a
    lo, hi = np.asarray(box.lo, dtype=float), np.asarray(box.hi, dtype=float)
    parts: list[Box] = []

    def board(b_lo: FloatArray, b_hi: FloatArray) -> None:
        parts.append(Box(_vec3(b_lo), _vec3(b_hi), "box", group))

    back_lo, back_hi = lo.copy(), hi.copy()
    if side > 0:
        back_lo[a] = hi[a] - BOARD_M
    else:
        back_hi[a] = lo[a] + BOARD_M
    board(back_lo, back_hi)
    for end in (-1, 1):
        s_lo, s_hi = lo.copy(), hi.copy()
        if end > 0:
            s_lo[o] = hi[o] - BOARD_M
        else:
            s_hi[o] = lo[o] + BOARD_M
        board(s_lo, s_hi)
    levels = np.arange(0.0, hi[2] - 0.2, gen.uniform(0.3, 0.4))
    for z in [*levels, hi[2] - BOARD_M]:
        b_lo, b_hi = lo.copy(), hi.copy()
        b_lo[o] += BOARD_M
        b_hi[o] -= BOARD_M
        b_lo[2], b_hi[2] = z, z + BOARD_M
        board(b_lo, b_hi)
        if z >= hi[2] - BOARD_M - 1e-9:
            break
        # Books standing on this board, from the back, most of its length.
        s = lo[o] + BOARD_M
        while s < hi[o] - BOARD_M - 0.05:
            w = min(gen.uniform(0.05, 0.3), hi[o] - BOARD_M - s)
            if gen.random() < 0.8:
                k_lo, k_hi = lo.copy(), hi.copy()
                depth = (hi[a] - lo[a] - BOARD_M) * gen.uniform(0.6, 0.95)
                if side > 0:
                    k_hi[a], k_lo[a] = hi[a] - BOARD_M, hi[a] - BOARD_M - depth
                else:
                    k_lo[a], k_hi[a] = lo[a] + BOARD_M, lo[a] + BOARD_M + depth
                k_lo[o], k_hi[o] = s, s + w
                k_lo[2] = z + BOARD_M
                k_hi[2] = min(z + BOARD_M + gen.uniform(0.15, 0.28), z + 0.28)
                board(k_lo, k_hi)
            s += w + gen.uniform(0.0, 0.03)
    return parts


def _furnish_living(gen: np.random.Generator, poly: FloatArray,
                    walls: tuple[WallTruth, ...], openings: tuple[Opening, ...],
                    taken: Taken, h: float, items: bool, round_objects: bool
                    ) -> tuple[list[Box], list[Cylinder], list[Blob]]:
    """A lived-in room: a table on legs with chairs around and under it, a
    sofa, a bed half the time, shelf units full of books, items on the table."""
    groups = itertools.count()
    boxes: list[Box] = []
    cylinders: list[Cylinder] = []
    table = _free_box(gen, poly, taken, table=True, margin=0.7)
    if table is not None:
        boxes += _legged_table(table, next(groups))
        boxes += _chairs_at(gen, table, poly, taken, groups)
        if items:
            boxes += _items_on(gen, table)
    sofa = _against_box(gen, walls, openings, poly, taken, h, (1.6, 2.4), (0.8, 0.95),
                        (0.8, 0.95))
    if sofa is not None:
        boxes += _sofa(sofa, walls, next(groups))
    if gen.random() < 0.5:
        bed = _against_box(gen, walls, openings, poly, taken, h, (1.4, 1.8), (1.9, 2.1),
                           (0.9, 1.1))
        if bed is not None:
            boxes += _bed(bed, walls, next(groups))
    for _ in range(int(gen.integers(1, 3))):
        shelf = _against_box(gen, walls, openings, poly, taken, h, (0.6, 1.2), (0.28, 0.4),
                             (1.0, 2.0))
        if shelf is not None:
            boxes += _shelf_unit(gen, shelf, walls, next(groups))
    if round_objects:
        bin_ = _bin(gen, poly, taken)
        if bin_ is not None:
            cylinders.append(bin_)
    return boxes, cylinders, []


# --------------------------------------------------------------------------- shared geometry


def _partition_pieces(part: Partition, face_walls: tuple[int, int], height: float
                      ) -> list[tuple[FloatArray, FloatArray, NDArray[np.int32]]]:
    """A partition as solid boxes: full-height segments between its gaps, lintels above doors.

    Returns (lo (3,), hi (3,), element (3, 2)) per box: the element index of
    each face (axis, lo/hi side). The two faces normal to the partition's axis
    are its truth walls (``2 + face_walls``); jambs, end caps and a lintel's
    underside are walls of no element (-1).
    """
    a, b = part.axis_index, 1 - part.axis_index
    element = np.full((3, 2), -1, dtype=np.int32)
    element[a] = (2 + face_walls[0], 2 + face_walls[1])
    spans: list[tuple[float, float, float]] = []  # (s0, s1, bottom)
    edge = part.start
    for o in sorted(part.openings, key=lambda o: o.start):
        if o.start > edge:
            spans.append((edge, o.start, 0.0))
        if o.top < height:
            spans.append((o.start, o.end, o.top))
        edge = o.end
    if part.end > edge:
        spans.append((edge, part.end, 0.0))
    out = []
    for s0, s1, bottom in spans:
        lo, hi = np.zeros(3), np.zeros(3)
        lo[a], hi[a] = part.lo, part.hi
        lo[b], hi[b] = s0, s1
        lo[2], hi[2] = bottom, height
        out.append((lo, hi, element))
    return out


class _Geometry:
    """Arrays of a room for vectorised tests, and the element numbering of the truth."""

    def __init__(self, room: Room) -> None:
        self.room = room
        self.poly = np.asarray(room.footprint, dtype=np.float64)
        self.height = room.height
        self.walls = room.walls
        self.n_walls = len(room.walls)
        self.outer_walls = room.walls[:room.n_outer_walls]
        self.oblique = room.oblique_walls
        self.openings = [[o for o in room.openings if o.wall == i] for i in range(self.n_walls)]
        self.box_lo = np.array([b.lo for b in room.boxes], dtype=np.float64).reshape(-1, 3)
        self.box_hi = np.array([b.hi for b in room.boxes], dtype=np.float64).reshape(-1, 3)
        self.box_label = [LABEL_OBJECT for _ in room.boxes]
        self.first_box = 2 + self.n_walls
        #: Element of each box: its object's (a group's parts share one).
        self.box_element = [self.first_box + k for k in room.box_objects]
        self.first_cylinder = self.first_box + len(set(room.box_objects))
        self.first_blob = self.first_cylinder + len(room.cylinders)
        pieces = []
        for k, part in enumerate(room.partitions):
            first = room.n_outer_walls + 2 * k
            pieces += _partition_pieces(part, (first, first + 1), room.height)
        self.piece_lo = np.array([p[0] for p in pieces], dtype=np.float64).reshape(-1, 3)
        self.piece_hi = np.array([p[1] for p in pieces], dtype=np.float64).reshape(-1, 3)
        self.piece_element = np.array([p[2] for p in pieces], dtype=np.int32).reshape(-1, 3, 2)
        #: Adjacent spaces seen through open doors (set by the samplers that want them).
        self.adjacent: list[_Adjacent] = []

    def strips(self) -> list[tuple[FloatArray, FloatArray]]:
        """The partitions' footprints (x, y) lo/hi."""
        out = []
        for part in self.room.partitions:
            a, b = part.axis_index, 1 - part.axis_index
            lo, hi = np.zeros(2), np.zeros(2)
            lo[a], hi[a] = part.lo, part.hi
            lo[b], hi[b] = part.start, part.end
            out.append((lo, hi))
        return out

    def free(self, q: FloatArray) -> BoolArray:
        """Whether points (M, 3) lie in the room's free space (inside, outside every solid)."""
        x, y, z = q[:, 0], q[:, 1], q[:, 2]
        ok = (z > 0) & (z < self.height) & _inside_polygon(x, y, self.poly)
        for lo, hi in zip(self.box_lo, self.box_hi, strict=True):
            ok &= ~np.all((q > lo) & (q < hi), axis=1)
        for lo, hi in zip(self.piece_lo, self.piece_hi, strict=True):
            ok &= ~np.all((q > lo) & (q < hi), axis=1)
        for c in self.room.cylinders:
            inside = (x - c.center[0]) ** 2 + (y - c.center[1]) ** 2 < c.radius**2
            ok &= ~(inside & (z > c.bottom) & (z < c.top))
        for s in self.room.blobs:
            ok &= ~(np.sum(((q - s.center) / np.asarray(s.radii)) ** 2, axis=1) < 1.0)
        return ok

    def in_opening(self, wall: int, s: FloatArray, z: FloatArray) -> BoolArray:
        """Whether wall coordinates (s along the wall, z up) fall in one of its openings."""
        hole = np.zeros(np.shape(s), dtype=bool)
        for o in self.openings[wall]:
            hole |= (s > o.start) & (s < o.end) & (z > o.bottom) & (z < o.top)
        return hole


def _truth(room: Room, aligned_from_input: FloatArray, shift: FloatArray,
           labels: NDArray[np.uint8], element: NDArray[np.int32],
           visible: tuple[int, ...], *, ceiling_fraction: float = 1.0,
           missing: tuple[int, ...] = ()) -> GroundTruth:
    """Ground truth whose aligned frame is the world frame shifted by ``shift`` (3,), m."""
    walls = tuple(
        WallTruth(w.axis, w.offset + float(shift[w.axis_index]), w.inward,
                  w.start + float(shift[1 - w.axis_index]), w.end + float(shift[1 - w.axis_index]))
        for w in room.walls
    )
    sx, sy = float(shift[0]), float(shift[1])
    footprint = tuple((x + sx, y + sy) for x, y in room.footprint)
    objects = tuple(
        ObjectTruth(_vec3(np.asarray(o.center) + shift), o.size, o.kind) for o in room.objects
    )
    rooms = tuple(tuple((x + sx, y + sy) for x, y in r) for r in room.rooms) or (footprint,)
    oblique = tuple(ObliqueWallTruth((w.p0[0] + sx, w.p0[1] + sy), (w.p1[0] + sx, w.p1[1] + sy),
                                     w.normal) for w in room.oblique_walls)
    return GroundTruth(
        aligned_from_input=aligned_from_input,
        floor_height=float(shift[2]),
        ceiling_height=room.height + float(shift[2]),
        walls=walls,
        footprint=footprint,
        objects=objects,
        labels=labels,
        element_index=element,
        visible_walls=visible,
        rooms=rooms,
        oblique_walls=oblique,
        ceiling_observed_fraction=float(ceiling_fraction),
        floor_visible=bool(np.any(labels == LABEL_FLOOR)),
        missing_walls=missing,
    )


# --------------------------------------------------------------------------- point clouds


@dataclass(frozen=True, slots=True)
class _Planar:
    """An axis-aligned rectangle; its visible side faces ``sign`` along ``axis``."""

    axis: int
    sign: int
    offset: float
    lo: tuple[float, float]  # bounds on the two other axes, in increasing axis order
    hi: tuple[float, float]
    label: int
    element: int
    wall: int  # wall index for the opening test, -1 otherwise

    @property
    def others(self) -> tuple[int, int]:
        u, v = (i for i in range(3) if i != self.axis)
        return u, v


def _planar_patches(geom: _Geometry) -> list[_Planar]:
    room = geom.room
    (x0, y0), (x1, y1) = geom.poly.min(axis=0), geom.poly.max(axis=0)
    patches = [
        _Planar(2, 1, 0.0, (x0, y0), (x1, y1), LABEL_FLOOR, 0, -1),
        _Planar(2, -1, room.height, (x0, y0), (x1, y1), LABEL_CEILING, 1, -1),
    ]
    for i, w in enumerate(geom.outer_walls):
        a = w.axis_index
        # other axes in increasing order: (1, 2) for an x-wall, (0, 2) for a y-wall
        patches.append(
            _Planar(a, w.inward, w.offset, (w.start, 0.0), (w.end, room.height), LABEL_WALL,
                    2 + i, i)
        )
    for j, (lo, hi) in enumerate(zip(geom.box_lo, geom.box_hi, strict=True)):
        for a in range(3):
            u, v = (i for i in range(3) if i != a)
            for sign, off in ((-1, lo[a]), (1, hi[a])):
                patches.append(
                    _Planar(a, sign, float(off), (float(lo[u]), float(lo[v])),
                            (float(hi[u]), float(hi[v])), geom.box_label[j],
                            geom.box_element[j], -1)
                )
    for lo, hi, element in zip(geom.piece_lo, geom.piece_hi, geom.piece_element, strict=True):
        for a in range(3):
            u, v = (i for i in range(3) if i != a)
            for side, (sign, off) in enumerate(((-1, lo[a]), (1, hi[a]))):
                if a == 2 and (off <= 0.0 or off >= room.height):
                    continue  # on the floor or against the ceiling: never seen
                patches.append(
                    _Planar(a, sign, float(off), (float(lo[u]), float(lo[v])),
                            (float(hi[u]), float(hi[v])), LABEL_WALL, int(element[a, side]), -1)
                )
    return patches


class _Chunks:
    """Accumulates sampled points with their probe normals and codes."""

    def __init__(self) -> None:
        self.points: list[FloatArray] = []
        self.normals: list[FloatArray] = []
        self.labels: list[NDArray[np.uint8]] = []
        self.elements: list[NDArray[np.int32]] = []
        self.walls: list[NDArray[np.int32]] = []

    def add(self, points: FloatArray, normals: FloatArray, label: int, element: int,
            wall: int) -> None:
        n = len(points)
        if n == 0:
            return
        self.points.append(points)
        self.normals.append(normals)
        self.labels.append(np.full(n, label, dtype=np.uint8))
        self.elements.append(np.full(n, element, dtype=np.int32))
        self.walls.append(np.full(n, wall, dtype=np.int32))

    def concat(self) -> tuple[FloatArray, FloatArray, NDArray[np.uint8], NDArray[np.int32],
                              NDArray[np.int32]]:
        if not self.points:
            e = np.zeros((0, 3))
            return e, e, np.zeros(0, np.uint8), np.zeros(0, np.int32), np.zeros(0, np.int32)
        return (np.concatenate(self.points), np.concatenate(self.normals),
                np.concatenate(self.labels), np.concatenate(self.elements),
                np.concatenate(self.walls))


def _rect_samples(p: _Planar, lo: FloatArray, hi: FloatArray, n: int,
                  gen: np.random.Generator) -> tuple[FloatArray, FloatArray]:
    u, v = p.others
    pts = np.empty((n, 3))
    pts[:, p.axis] = p.offset
    pts[:, u] = gen.uniform(lo[0], hi[0], n)
    pts[:, v] = gen.uniform(lo[1], hi[1], n)
    normal = np.zeros(3)
    normal[p.axis] = p.sign
    return pts, np.broadcast_to(normal, (n, 3))


def _cylinder_side(c: Cylinder, n: int, gen: np.random.Generator) -> tuple[FloatArray, FloatArray]:
    theta = gen.uniform(0.0, 2 * np.pi, n)
    normal = np.stack([np.cos(theta), np.sin(theta), np.zeros(n)], axis=1)
    pts = np.stack([c.center[0] + c.radius * normal[:, 0], c.center[1] + c.radius * normal[:, 1],
                    gen.uniform(c.bottom, c.top, n)], axis=1)
    return pts, normal


def _cylinder_top(c: Cylinder, n: int, gen: np.random.Generator) -> tuple[FloatArray, FloatArray]:
    rho = c.radius * np.sqrt(gen.random(n))
    theta = gen.uniform(0.0, 2 * np.pi, n)
    pts = np.stack([c.center[0] + rho * np.cos(theta), c.center[1] + rho * np.sin(theta),
                    np.full(n, c.top)], axis=1)
    return pts, np.broadcast_to(np.array([0.0, 0.0, 1.0]), (n, 3))


def _blob_candidates(s: Blob, density: float,
                     gen: np.random.Generator) -> tuple[FloatArray, FloatArray]:
    """Area-uniform ellipsoid samples: sphere directions thinned by the area element."""
    a, b, c = s.radii
    w_max = max(b * c, a * c, a * b)
    n = int(gen.poisson(density * 4 * np.pi * w_max))
    d = gen.standard_normal((n, 3))
    d /= np.linalg.norm(d, axis=1, keepdims=True)
    w = np.sqrt((b * c * d[:, 0]) ** 2 + (a * c * d[:, 1]) ** 2 + (a * b * d[:, 2]) ** 2)
    keep = gen.random(n) < w / w_max
    d = d[keep]
    radii = np.asarray(s.radii)
    pts = np.asarray(s.center) + d * radii
    normal = d / radii
    normal /= np.linalg.norm(normal, axis=1, keepdims=True)
    return pts, normal


_Region = tuple[FloatArray, FloatArray, float]  # lo (3,), hi (3,), density factor


def _clip_segment(p0: FloatArray, p1: FloatArray, lo: FloatArray,
                  hi: FloatArray) -> tuple[float, float] | None:
    """Parameter range [t0, t1] of the segment p0 -> p1 (2-D) inside the box [lo, hi]."""
    t0, t1 = 0.0, 1.0
    d = p1 - p0
    for k in range(2):
        if abs(d[k]) < _TINY:
            if not lo[k] <= p0[k] <= hi[k]:
                return None
            continue
        ta, tb = (lo[k] - p0[k]) / d[k], (hi[k] - p0[k]) / d[k]
        t0, t1 = max(t0, min(ta, tb)), min(t1, max(ta, tb))
    return (t0, t1) if t1 > t0 else None


def _oblique_samples(w: ObliqueWallTruth, t: tuple[float, float], z: tuple[float, float], n: int,
                     gen: np.random.Generator) -> tuple[FloatArray, FloatArray]:
    f = gen.uniform(t[0], t[1], n)
    p0, p1 = np.asarray(w.p0), np.asarray(w.p1)
    xy = p0 + f[:, None] * (p1 - p0)
    pts = np.column_stack([xy, gen.uniform(z[0], z[1], n)])
    return pts, np.broadcast_to(np.array([w.normal[0], w.normal[1], 0.0]), (n, 3))


SampleFilter = Callable[[FloatArray, NDArray[np.uint8], NDArray[np.int32]], BoolArray]


def _sample_surfaces(geom: _Geometry, patches: list[_Planar], density: float,
                     regions: list[_Region], gen: np.random.Generator,
                     keep_filter: SampleFilter | None = None,
                     ) -> tuple[FloatArray, NDArray[np.uint8], NDArray[np.int32]]:
    """Visible surface samples at ``density`` per m^2, denser by each region's factor.

    ``keep_filter(points, labels, elements)`` may drop more samples (a
    partial ceiling).
    """
    chunks = _Chunks()
    for p in patches:
        lo, hi = np.asarray(p.lo), np.asarray(p.hi)
        n = int(gen.poisson(density * np.prod(hi - lo)))
        chunks.add(*_rect_samples(p, lo, hi, n, gen), p.label, p.element, p.wall)
        u, v = p.others
        for r_lo, r_hi, factor in regions:
            if not r_lo[p.axis] <= p.offset <= r_hi[p.axis]:
                continue
            c_lo = np.maximum(lo, r_lo[[u, v]])
            c_hi = np.minimum(hi, r_hi[[u, v]])
            if np.any(c_hi <= c_lo):
                continue
            n = int(gen.poisson(density * (factor - 1) * np.prod(c_hi - c_lo)))
            chunks.add(*_rect_samples(p, c_lo, c_hi, n, gen), p.label, p.element, p.wall)

    def add_curved(sampler_out: tuple[FloatArray, FloatArray], region: _Region | None,
                   element: int) -> None:
        pts, nrm = sampler_out
        if region is not None:
            keep = np.all((pts >= region[0]) & (pts <= region[1]), axis=1)
            pts, nrm = pts[keep], nrm[keep]
        chunks.add(pts, nrm, LABEL_CLUTTER, element, -1)

    room = geom.room
    passes: list[tuple[float, _Region | None]] = [(density, None)]
    passes += [(density * (factor - 1), (lo, hi, factor)) for lo, hi, factor in regions]
    for k, c in enumerate(room.cylinders):
        side_area = 2 * np.pi * c.radius * (c.top - c.bottom)
        top_area = np.pi * c.radius**2
        for dens, region in passes:
            element = geom.first_cylinder + k
            add_curved(_cylinder_side(c, int(gen.poisson(dens * side_area)), gen), region,
                       element)
            add_curved(_cylinder_top(c, int(gen.poisson(dens * top_area)), gen), region,
                       element)
    for k, s in enumerate(room.blobs):
        for dens, region in passes:
            add_curved(_blob_candidates(s, dens, gen), region, geom.first_blob + k)
    for k, ow in enumerate(geom.oblique):  # the 45-degree wall: a vertical rectangle
        n = int(gen.poisson(density * ow.length * room.height))
        chunks.add(*_oblique_samples(ow, (0.0, 1.0), (0.0, room.height), n, gen), LABEL_WALL,
                   -2 - k, -1)
        for r_lo, r_hi, factor in regions:
            span = _clip_segment(np.asarray(ow.p0), np.asarray(ow.p1), r_lo[:2], r_hi[:2])
            z0, z1 = max(0.0, float(r_lo[2])), min(room.height, float(r_hi[2]))
            if span is None or z1 <= z0:
                continue
            area = (span[1] - span[0]) * ow.length * (z1 - z0)
            n = int(gen.poisson(density * (factor - 1) * area))
            chunks.add(*_oblique_samples(ow, span, (z0, z1), n, gen), LABEL_WALL, -2 - k, -1)

    pts, normals, labels, elements, walls = chunks.concat()
    keep = geom.free(pts + _PROBE_M * normals)
    for i, w in enumerate(geom.walls):
        on = np.flatnonzero(walls == i)
        s = pts[on, 1 - w.axis_index]
        keep[on[geom.in_opening(i, s, pts[on, 2])]] = False
    if keep_filter is not None:
        keep &= keep_filter(pts, labels, elements)
    return pts[keep], labels[keep], elements[keep]


def _sample_outliers(geom: _Geometry, n: int,
                     gen: np.random.Generator) -> FloatArray:
    """Points seen through the windows, 0.2-3 m beyond the wall plane, outside the room."""
    windows = [o for o in geom.room.openings if o.kind == "window"]
    if n == 0 or not windows:
        return np.zeros((0, 3))
    area = np.array([(o.end - o.start) * (o.top - o.bottom) for o in windows])
    counts = gen.multinomial(n, area / area.sum())
    out = []
    for o, count in zip(windows, counts, strict=True):
        wall = geom.walls[o.wall]
        a, b = wall.axis_index, 1 - wall.axis_index
        m = 3 * int(count) + 16
        aperture = np.empty((m, 3))
        aperture[:, a] = wall.offset
        aperture[:, b] = gen.uniform(o.start, o.end, m)
        aperture[:, 2] = gen.uniform(o.bottom, o.top, m)
        # A scanner standing 2 m inside the room, at eye height, looks out through the window.
        viewpoint = np.zeros(3)
        viewpoint[a] = wall.offset + 2.0 * wall.inward
        viewpoint[b] = (o.start + o.end) / 2
        viewpoint[2] = 1.4
        ray = aperture - viewpoint
        beyond = gen.uniform(*OUTLIER_DEPTH_RANGE_M, m)
        pts = aperture + ray * (beyond / np.abs(ray[:, a]))[:, None]
        outside = ~_inside_polygon(pts[:, 0], pts[:, 1], geom.poly)
        out.append(pts[outside][: int(count)])
    return np.concatenate(out)


def _random_pose(gen: np.random.Generator) -> tuple[FloatArray, FloatArray]:
    input_from_world = Rotation.random(rng=gen).as_matrix()
    translation = gen.uniform(-5.0, 5.0, 3)
    return input_from_world, translation


def signed_permutations() -> list[FloatArray]:
    """The 24 proper rotations that map the axes onto the axes (the cube's rotations)."""
    out = []
    for perm in itertools.permutations(range(3)):
        for signs in itertools.product((1.0, -1.0), repeat=3):
            m = np.zeros((3, 3))
            m[range(3), perm] = signs
            if np.linalg.det(m) > 0:
                out.append(m)
    return out


def _family_pose(pose: str, gen: np.random.Generator) -> tuple[FloatArray, FloatArray]:
    """input_from_world and a translation for the poses "upright", "tilted", "permuted"."""
    if pose == "upright":
        return np.eye(3), gen.uniform(-5.0, 5.0, 3)
    if pose == "tilted":
        yaw = Rotation.from_euler("z", gen.uniform(0.0, 360.0), degrees=True)
        phi = gen.uniform(0.0, 2 * np.pi)
        tilt = np.radians(gen.uniform(*TILT_RANGE_DEG))
        axis = np.array([np.cos(phi), np.sin(phi), 0.0])
        rotation = (Rotation.from_rotvec(tilt * axis) * yaw).as_matrix()
        return rotation, gen.uniform(-5.0, 5.0, 3)
    if pose == "permuted":
        # up (world z) becomes +-x, +-y or -z of the input: exactly, or within 3 degrees
        options = [m for m in signed_permutations() if m[2, 2] != 1.0]
        rotation = options[int(gen.integers(len(options)))]
        if gen.random() < 0.5:
            axis = gen.standard_normal(3)
            axis /= np.linalg.norm(axis)
            angle = np.radians(gen.uniform(0.0, PERMUTED_PERTURBATION_MAX_DEG))
            rotation = Rotation.from_rotvec(angle * axis).as_matrix() @ rotation
        return rotation, gen.uniform(-5.0, 5.0, 3)
    raise InvalidInput(f"unknown pose {pose!r}; known: {', '.join(CLOUD_POSES)}")


class _Adjacent(NamedTuple):
    """The space beyond an open outer door: floor and walls, no truth element.

    Along the wall's axis it reaches from the wall plane ``depth`` m outward;
    along the wall it spans ``lo``..``hi``.
    """

    door: Opening
    wall: WallTruth
    depth: float
    lo: float
    hi: float

    def rect(self) -> tuple[FloatArray, FloatArray]:
        a, b = self.wall.axis_index, 1 - self.wall.axis_index
        lo, hi = np.zeros(2), np.zeros(2)
        lo[a], hi[a] = sorted((self.wall.offset, self.wall.offset - self.wall.inward * self.depth))
        lo[b], hi[b] = self.lo, self.hi
        return lo, hi


def _make_adjacent(room: Room, gen: np.random.Generator) -> list[_Adjacent]:
    """An adjacent space behind every outer door, where it does not overlap the room."""
    poly = np.asarray(room.footprint, dtype=np.float64)
    out = []
    for o in room.openings:
        if o.kind != "door":
            continue
        wall = room.walls[o.wall]
        depth_m = gen.uniform(*ADJACENT_DEPTH_RANGE_M)
        margins = gen.uniform(0.5, 2.5, 2)
        for shrink in (1.0, 0.3):
            space = _Adjacent(o, wall, max(depth_m * shrink, ADJACENT_DEPTH_RANGE_M[0] * shrink),
                              o.start - margins[0] * shrink, o.end + margins[1] * shrink)
            lo, hi = space.rect()
            gx, gy = np.meshgrid(np.linspace(lo[0], hi[0], 25), np.linspace(lo[1], hi[1], 25))
            a = wall.axis_index
            probe = np.stack([gx.ravel(), gy.ravel()], axis=1)
            probe = probe[np.abs(probe[:, a] - wall.offset) > 0.02]
            if not _inside_polygon(probe[:, 0], probe[:, 1], poly).any():
                out.append(space)
                break
    return out


def _sample_adjacent(geom: _Geometry, n: int, gen: np.random.Generator
                     ) -> tuple[FloatArray, NDArray[np.uint8]]:
    """Samples of the adjacent spaces as a scanner inside sees them through the doors."""
    spaces = geom.adjacent
    if n == 0 or not spaces:
        return np.zeros((0, 3)), np.zeros(0, np.uint8)
    area = np.array([(s.door.end - s.door.start) * (s.door.top - s.door.bottom) for s in spaces])
    counts = gen.multinomial(n, area / area.sum())
    pts_out, labels_out = [], []
    h = geom.height
    for space, count in zip(spaces, counts, strict=True):
        o, wall = space.door, space.wall
        a, b = wall.axis_index, 1 - wall.axis_index
        m = 4 * int(count) + 32
        aperture = np.empty((m, 3))
        aperture[:, a] = wall.offset
        aperture[:, b] = gen.uniform(o.start, o.end, m)
        aperture[:, 2] = gen.uniform(o.bottom, o.top, m)
        view = np.empty((m, 3))
        view[:, a] = wall.offset + wall.inward * gen.uniform(0.8, 3.0, m)
        view[:, b] = (o.start + o.end) / 2 + gen.uniform(-1.5, 1.5, m)
        view[:, 2] = gen.uniform(1.0, 1.7, m)
        inside = _inside_polygon(view[:, 0], view[:, 1], geom.poly)
        ray = aperture - view
        with np.errstate(divide="ignore", invalid="ignore"):
            far = wall.offset - wall.inward * space.depth
            hits = np.stack([
                np.where(ray[:, 2] < 0, -view[:, 2] / ray[:, 2], np.inf),  # floor
                (far - view[:, a]) / ray[:, a],  # far wall
                (space.lo - view[:, b]) / ray[:, b],  # side walls
                (space.hi - view[:, b]) / ray[:, b],
            ], axis=1)
        hits = np.where(hits > 1.0 + 1e-9, hits, np.inf)
        which = np.argmin(hits, axis=1)
        s_hit = hits[np.arange(m), which]
        p = view + s_hit[:, None] * ray
        ok = inside & np.isfinite(s_hit) & (p[:, 2] >= 0.0) & (p[:, 2] <= h)
        p, which = p[ok][: int(count)], which[ok][: int(count)]
        p[which == 0, 2] = 0.0
        pts_out.append(p)
        labels_out.append(np.where(which == 0, LABEL_FLOOR, LABEL_WALL).astype(np.uint8))
    return np.concatenate(pts_out), np.concatenate(labels_out)


def _ceiling_patches(geom: _Geometry, gen: np.random.Generator
                     ) -> tuple[list[tuple[FloatArray, FloatArray]], float]:
    """Random rectangles covering 3-30 % of the ceiling, and the fraction they cover."""
    cell = 0.05
    lo, hi = geom.poly.min(axis=0), geom.poly.max(axis=0)
    gx, gy = np.meshgrid(np.arange(lo[0] + cell / 2, hi[0], cell),
                         np.arange(lo[1] + cell / 2, hi[1], cell))
    region = _inside_polygon(gx, gy, geom.poly)
    for s_lo, s_hi in geom.strips():
        region &= ~((gx > s_lo[0]) & (gx < s_hi[0]) & (gy > s_lo[1]) & (gy < s_hi[1]))
    target = gen.uniform(0.03, 0.30)
    k = int(gen.integers(1, 5))
    areas = target * region.sum() * cell**2 * gen.dirichlet(np.ones(k))
    cells = np.flatnonzero(region.ravel())
    rects = []
    covered = np.zeros_like(region)
    for a in areas:
        aspect = gen.uniform(0.5, 2.0)
        size = np.array([math.sqrt(a * aspect), math.sqrt(a / aspect)])
        c = int(cells[int(gen.integers(len(cells)))])
        centre = np.array([gx.ravel()[c], gy.ravel()[c]])
        r_lo, r_hi = centre - size / 2, centre + size / 2
        rects.append((r_lo, r_hi))
        covered |= (gx >= r_lo[0]) & (gx <= r_hi[0]) & (gy >= r_lo[1]) & (gy <= r_hi[1])
    n_region = max(int(np.count_nonzero(region)), 1)
    fraction = float(np.count_nonzero(covered & region)) / n_region
    return rects, fraction


def _bend_samples(room: Room, pts: FloatArray, labels: NDArray[np.uint8],
                  elements: NDArray[np.int32], amplitude: float,
                  gen: np.random.Generator) -> FloatArray:
    """Displace floor and wall samples along their normal by a smooth field, |d| <= amplitude.

    The field is the mean of two plane waves of wavelength 1-4 m in random
    directions (a fused mesh bends like that by 1-3 cm).
    """
    normals = np.zeros_like(pts)
    normals[labels == LABEL_FLOOR, 2] = 1.0
    for i, w in enumerate(room.walls):
        normals[elements == 2 + i, w.axis_index] = w.inward
    for k, ow in enumerate(room.oblique_walls):
        normals[elements == -2 - k, :2] = ow.normal
    field_m = np.zeros(len(pts))
    for _ in range(2):
        direction = gen.standard_normal(3)
        direction /= np.linalg.norm(direction)
        wavenumber = 2 * np.pi / gen.uniform(*BEND_WAVELENGTH_RANGE_M)
        field_m += 0.5 * np.sin(wavenumber * (pts @ direction) + gen.uniform(0.0, 2 * np.pi))
    return pts + (amplitude * field_m)[:, None] * normals


def sample_cloud(
    room: Room,
    rng: RngLike = None,
    n_points: int = 200_000,
    noise: float = 0.005,
    uneven: bool = True,
    outliers: bool = True,
    pose: bool | str = True,
    *,
    dense_factor: tuple[float, float] = DENSE_FACTOR_RANGE,
    ceiling: str = "whole",
    missing_walls: int = 0,
    duplicates: bool = False,
    scattered: float = 0.0,
    bend: float = 0.0,
    adjacent: bool = False,
) -> tuple[PointCloud, GroundTruth]:
    """Sample a whole-room point cloud, as a fused multi-frame scan would give it.

    Every visible surface (floor and ceiling minus what furniture covers, walls
    minus their openings, the exposed faces of furniture boxes and items,
    cylinder sides and tops, the blob) is sampled in proportion to its area.

    Parameters
    ----------
    room : Room
    rng : numpy Generator, int or None
    n_points : int
        Exact number of points returned (surface samples plus outliers).
    noise : float
        Standard deviation of the isotropic Gaussian noise, m.
    uneven : bool
        Sample 2-4 regions 10-30x denser, like a scanner that lingered.
    outliers : bool
        Add 0.5-2 % of points seen through the windows, 0.2-3 m beyond them.
    pose : bool or str
        True or "arbitrary": a uniformly random rotation and a translation
        (up to 5 m per axis); False or "identity": the world frame;
        "upright": a translation only; "tilted": up tilted by 1-15 degrees
        about a random horizontal axis after a random yaw; "permuted": a
        signed permutation of the axes with up on +-x, +-y or -z (half the
        time perturbed by up to 3 degrees), then a translation.
    dense_factor : (float, float)
        Density multiplier range of the dense regions (10-30 by default; up to 50).
    ceiling : {"whole", "partial", "missing"}
        "partial" keeps the ceiling only in 1-4 random rectangles covering
        3-30 % of it (``truth.ceiling_observed_fraction``).
    missing_walls : {0, 1}
        Leave this many outer walls (not partition faces) without a sample;
        they stay truth walls (``truth.missing_walls``).
    duplicates : bool
        Misregistration: copy the samples within 1-2.5 m of a random sample,
        shifted by 1-30 cm, and subsample back (the copies keep their labels).
    scattered : float
        Fraction (0-0.1) of the points spread uniformly over the room's
        bounding box grown by 0.5 m, labelled outliers.
    bend : float
        Amplitude, m (up to 0.03), of a smooth displacement of the floor and
        wall samples along their normal, wavelengths 1-4 m.
    adjacent : bool
        Open outer doors show the space beyond: its floor (at floor height,
        1-3 m deep) and walls, labelled floor and wall of no element (-1),
        0.5-1.5 % of the points per door.

    Returns
    -------
    cloud : PointCloud
        ``points_input`` (n_points, 3) float64, input frame, metres, in random order.
    truth : GroundTruth
        Labels (n_points,) in the same order.
    """
    if n_points < 100:
        raise InvalidInput(f"n_points must be >= 100, got {n_points}")
    if noise < 0:
        raise InvalidInput(f"noise must be >= 0 m, got {noise}")
    if ceiling not in ("whole", "partial", "missing"):
        raise InvalidInput(f"ceiling must be 'whole', 'partial' or 'missing', got {ceiling!r}")
    if not 0.0 <= scattered <= 0.5:
        raise InvalidInput(f"scattered must be a fraction in [0, 0.5], got {scattered}")
    gen = _generator(rng)
    geom = _Geometry(room)
    patches = _planar_patches(geom)
    has_windows = any(o.kind == "window" for o in room.openings)
    n_out = round(gen.uniform(0.005, 0.02) * n_points) if outliers and has_windows else 0

    # Scan conditions (no random draw unless asked, so the defaults keep their bytes).
    missing: tuple[int, ...] = ()
    if missing_walls:
        lengths = np.array([w.end - w.start for w in geom.outer_walls])
        weights = np.where(lengths >= 1.0, lengths, 0.0)
        missing = tuple(sorted(int(i) for i in gen.choice(
            len(lengths), size=min(missing_walls, int(np.count_nonzero(weights))),
            replace=False, p=weights / weights.sum())))
        patches = [p for p in patches if not (p.label == LABEL_WALL and p.wall in missing)]
    ceiling_fraction = 1.0
    keep_filter: SampleFilter | None = None
    if ceiling == "missing":
        patches = [p for p in patches if p.label != LABEL_CEILING]
        ceiling_fraction = 0.0
    elif ceiling == "partial":
        rects, ceiling_fraction = _ceiling_patches(geom, gen)

        def keep_filter(q: FloatArray, lab: NDArray[np.uint8],
                        el: NDArray[np.int32]) -> BoolArray:
            seen = np.zeros(len(q), dtype=bool)
            for r_lo, r_hi in rects:
                seen |= np.all((q[:, :2] >= r_lo) & (q[:, :2] <= r_hi), axis=1)
            return (lab != LABEL_CEILING) | seen

    n_adj = 0
    if adjacent:
        geom.adjacent = _make_adjacent(room, gen)
        if geom.adjacent:
            n_adj = round(float(gen.uniform(0.005, 0.015, len(geom.adjacent)).sum()) * n_points)
    n_scatter = round(scattered * n_points)
    n_surface = n_points - n_out - n_adj - n_scatter

    # Pilot: a sparse uniform sample sets the density and seeds the dense regions.
    nominal = sum(float(np.prod(np.subtract(p.hi, p.lo))) for p in patches)
    pilot_density = 20_000.0 / nominal
    pilot, _, _ = _sample_surfaces(geom, patches, pilot_density, [], gen, keep_filter)
    regions: list[_Region] = []
    weight = np.ones(len(pilot))
    if uneven:
        for _ in range(int(gen.integers(2, 5))):
            centre = pilot[int(gen.integers(len(pilot)))]
            half = gen.uniform(0.25, 0.6)
            factor = gen.uniform(*dense_factor)
            regions.append((centre - half, centre + half, factor))
            inside = np.all(np.abs(pilot - centre) <= half, axis=1)
            weight += (factor - 1) * inside
    density = pilot_density * n_surface / weight.sum() * 1.05
    for _ in range(8):
        pts, labels, elements = _sample_surfaces(geom, patches, density, regions, gen,
                                                 keep_filter)
        if len(pts) >= n_surface:
            break
        density *= 1.1 * n_surface / max(len(pts), 1)
    else:  # pragma: no cover - the density estimate is never this far off
        raise RuntimeError("could not reach the requested number of points")
    pick = np.sort(gen.choice(len(pts), n_surface, replace=False))
    pts, labels, elements = pts[pick], labels[pick], elements[pick]
    if duplicates:  # a misregistered region: shifted copies, then back to n_surface samples
        centre = pts[int(gen.integers(len(pts)))]
        radius = gen.uniform(*DUPLICATE_RADIUS_RANGE_M)
        direction = gen.standard_normal(3)
        shift_m = direction / np.linalg.norm(direction) * gen.uniform(*DUPLICATE_SHIFT_RANGE_M)
        ball = np.linalg.norm(pts - centre, axis=1) < radius
        pts = np.concatenate([pts, pts[ball] + shift_m])
        labels = np.concatenate([labels, labels[ball]])
        elements = np.concatenate([elements, elements[ball]])
        pick = np.sort(gen.choice(len(pts), n_surface, replace=False))
        pts, labels, elements = pts[pick], labels[pick], elements[pick]

    out_pts = _sample_outliers(geom, n_out, gen)
    pts_world = np.concatenate([pts, out_pts])
    labels = np.concatenate([labels, np.full(len(out_pts), LABEL_OUTLIER, np.uint8)])
    elements = np.concatenate([elements, np.full(len(out_pts), -1, np.int32)])
    if n_adj:
        adj_pts, adj_labels = _sample_adjacent(geom, n_adj, gen)
        if len(adj_pts) < n_adj:  # doors too small to fill: top up with scattered outliers
            n_scatter += n_adj - len(adj_pts)
        pts_world = np.concatenate([pts_world, adj_pts])
        labels = np.concatenate([labels, adj_labels])
        elements = np.concatenate([elements, np.full(len(adj_pts), -1, np.int32)])
    if n_scatter:
        lo = np.append(geom.poly.min(axis=0), 0.0) - SCATTER_MARGIN_M
        hi = np.append(geom.poly.max(axis=0), room.height) + SCATTER_MARGIN_M
        pts_world = np.concatenate([pts_world, gen.uniform(lo, hi, (n_scatter, 3))])
        labels = np.concatenate([labels, np.full(n_scatter, LABEL_OUTLIER, np.uint8)])
        elements = np.concatenate([elements, np.full(n_scatter, -1, np.int32)])
    if bend > 0:
        pts_world = _bend_samples(room, pts_world, labels, elements, bend, gen)
    if noise > 0:
        pts_world = pts_world + gen.normal(0.0, noise, pts_world.shape)
    order = gen.permutation(len(pts_world))
    pts_world, labels, elements = pts_world[order], labels[order], elements[order]

    if pose is True or pose == "arbitrary":
        input_from_world, translation = _random_pose(gen)
    elif pose is False or pose == "identity":
        input_from_world, translation = np.eye(3), np.zeros(3)
    else:
        input_from_world, translation = _family_pose(str(pose), gen)
    points_input = pts_world @ input_from_world.T + translation
    aligned_from_input = input_from_world.T
    # aligned = R p_input = p_world + R t: the truth's positions shift by R t.
    shift = aligned_from_input @ translation
    visible = tuple(i for i in range(len(room.walls)) if i not in missing)
    truth = _truth(room, aligned_from_input, shift, labels, elements, visible,
                   ceiling_fraction=ceiling_fraction, missing=missing)
    return PointCloud(points_input, source=f"synthetic {room.kind} cloud"), truth


# --------------------------------------------------------------------------- depth frames


class _Backdrop(NamedTuple):
    """An outside surface seen through an opening: plane p[axis] == offset.

    Outliers by default; an adjacent space's walls are walls of no element.
    """

    axis: int
    offset: float
    start: float
    end: float
    label: int = LABEL_OUTLIER
    top: float = math.inf


def _make_backdrops(room: Room, gen: np.random.Generator,
                    adjacent: list[_Adjacent] | None = None) -> list[_Backdrop]:
    out = []
    for space in adjacent or ():
        a, b = space.wall.axis_index, 1 - space.wall.axis_index
        far = space.wall.offset - space.wall.inward * space.depth
        near = sorted((space.wall.offset, far))
        out += [_Backdrop(a, far, space.lo, space.hi, LABEL_WALL, room.height),
                _Backdrop(b, space.lo, near[0], near[1], LABEL_WALL, room.height),
                _Backdrop(b, space.hi, near[0], near[1], LABEL_WALL, room.height)]
    open_doors = {id(space.door) for space in adjacent or ()}
    for o in room.openings:
        if id(o) in open_doors:
            continue  # its adjacent space is there instead
        if o.kind == "window" and gen.random() < 0.25:
            continue  # open sky: no return through this window
        wall = room.walls[o.wall]
        distance = gen.uniform(*OUTLIER_DEPTH_RANGE_M) if o.kind == "window" \
            else gen.uniform(1.0, 3.0)
        out.append(_Backdrop(wall.axis_index, wall.offset - wall.inward * distance,
                             o.start - 1.5, o.end + 1.5))
    return out


def _raycast(geom: _Geometry, backdrops: list[_Backdrop], origin: FloatArray,
             dirs: FloatArray) -> tuple[FloatArray, NDArray[np.uint8], NDArray[np.int32]]:
    """Nearest hit of every ray ``origin + t * dirs``, all rays at once.

    Parameters
    ----------
    origin : (3,) float64, world frame, metres
    dirs : (M, 3) float64, world frame
        Not normalised: with camera-frame rays of unit z, ``t`` is the depth.

    Returns
    -------
    t : (M,) float64
        Ray parameter of the nearest hit, inf for none.
    label : (M,) uint8
    element : (M,) int32
    """
    m = len(dirs)
    d = np.where(np.abs(dirs) < _TINY, _TINY, dirs)
    t_best = np.full(m, np.inf)
    label = np.zeros(m, dtype=np.uint8)
    element = np.full(m, -1, dtype=np.int32)

    def offer(t: FloatArray, hit: BoolArray, code: int, index: int) -> None:
        better = hit & (t > _RAY_EPS_M) & (t < t_best)
        t_best[better] = t[better]
        label[better] = code
        element[better] = index

    with np.errstate(divide="ignore", invalid="ignore", over="ignore"):
        h = geom.height
        # floor and ceiling; floor seen outside the footprint (through a door) is outside
        for code, z_plane, index in ((LABEL_FLOOR, 0.0, 0), (LABEL_CEILING, h, 1)):
            t = (z_plane - origin[2]) / d[:, 2]
            hit = t > 0
            px = origin[0] + t * d[:, 0]
            py = origin[1] + t * d[:, 1]
            inside = np.zeros(m, dtype=bool)
            inside[hit] = _inside_polygon(px[hit], py[hit], geom.poly)
            offer(t, hit & inside, code, index)
            if code == LABEL_FLOOR:
                beyond = np.zeros(m, dtype=bool)  # the floor of an adjacent space
                for space in geom.adjacent:
                    a_lo, a_hi = space.rect()
                    beyond |= (px >= a_lo[0]) & (px <= a_hi[0]) & (py >= a_lo[1]) & \
                        (py <= a_hi[1])
                if geom.adjacent:
                    offer(t, hit & ~inside & beyond, LABEL_FLOOR, -1)
                    offer(t, hit & ~inside & ~beyond, LABEL_OUTLIER, -1)
                else:
                    offer(t, hit & ~inside, LABEL_OUTLIER, -1)
        for k, ow in enumerate(geom.oblique):  # 45-degree walls: seen from the inside only
            nx, ny = ow.normal
            facing = d[:, 0] * nx + d[:, 1] * ny
            t = (ow.offset - origin[0] * nx - origin[1] * ny) / facing
            px = origin[0] + t * d[:, 0] - ow.p0[0]
            py = origin[1] + t * d[:, 1] - ow.p0[1]
            along = (px * (ow.p1[0] - ow.p0[0]) + py * (ow.p1[1] - ow.p0[1])) / ow.length
            pz = origin[2] + t * d[:, 2]
            hit = (t > 0) & (facing < 0) & (along >= 0) & (along <= ow.length) & (pz >= 0) & \
                (pz <= h)
            offer(t, hit, LABEL_WALL, -2 - k)
        for i, w in enumerate(geom.outer_walls):
            a, b = w.axis_index, 1 - w.axis_index
            t = (w.offset - origin[a]) / d[:, a]
            ps = origin[b] + t * d[:, b]
            pz = origin[2] + t * d[:, 2]
            hit = (t > 0) & (ps >= w.start) & (ps <= w.end) & (pz >= 0) & (pz <= h)
            hit &= ~geom.in_opening(i, ps, pz)
            front = d[:, a] * w.inward < 0  # travelling against inward: the room side
            offer(t, hit & front, LABEL_WALL, 2 + i)
            offer(t, hit & ~front, LABEL_OUTLIER, -1)  # a wall's outer face, through an opening
        inv = np.ascontiguousarray((1.0 / d).T)  # (3, M): one row per axis, fast to slice
        for j, (lo, hi) in enumerate(zip(geom.box_lo, geom.box_hi, strict=True)):
            t_near, t_far, _ = _slab_test(origin, inv, lo, hi)
            offer(t_near, t_near <= t_far, geom.box_label[j], geom.box_element[j])
        for lo, hi, faces in zip(geom.piece_lo, geom.piece_hi, geom.piece_element, strict=True):
            t_near, t_far, axis = _slab_test(origin, inv, lo, hi)
            better = (t_near <= t_far) & (t_near > _RAY_EPS_M) & (t_near < t_best)
            rows = np.flatnonzero(better)
            enter = axis[rows]  # the face a ray enters through: moving to -axis, the hi face
            side = (d[rows, enter] < 0).astype(np.intp)
            t_best[rows] = t_near[rows]
            label[rows] = LABEL_WALL
            element[rows] = faces[enter, side]
        for k, c in enumerate(geom.room.cylinders):
            ox, oy = origin[0] - c.center[0], origin[1] - c.center[1]
            qa = d[:, 0] ** 2 + d[:, 1] ** 2
            qb = 2 * (d[:, 0] * ox + d[:, 1] * oy)
            qc = ox**2 + oy**2 - c.radius**2
            disc = qb**2 - 4 * qa * qc
            t = (-qb - np.sqrt(np.maximum(disc, 0.0))) / (2 * qa)
            z = origin[2] + t * d[:, 2]
            offer(t, (disc >= 0) & (z >= c.bottom) & (z <= c.top), LABEL_CLUTTER,
                  geom.first_cylinder + k)
            t = (c.top - origin[2]) / d[:, 2]
            px = ox + t * d[:, 0]
            py = oy + t * d[:, 1]
            offer(t, px**2 + py**2 <= c.radius**2, LABEL_CLUTTER, geom.first_cylinder + k)
        for k, s in enumerate(geom.room.blobs):
            radii = np.asarray(s.radii)
            o = (origin - np.asarray(s.center)) / radii
            e = d / radii
            qa = np.sum(e * e, axis=1)
            qb = 2 * (e @ o)
            qc = float(o @ o) - 1.0
            disc = qb**2 - 4 * qa * qc
            t = (-qb - np.sqrt(np.maximum(disc, 0.0))) / (2 * qa)
            offer(t, disc >= 0, LABEL_CLUTTER, geom.first_blob + k)
        for bd in backdrops:
            t = (bd.offset - origin[bd.axis]) / d[:, bd.axis]
            ps = origin[1 - bd.axis] + t * d[:, 1 - bd.axis]
            pz = origin[2] + t * d[:, 2]
            hit = (t > 0) & (t < t_best) & (ps >= bd.start) & (ps <= bd.end) & (pz >= 0)
            hit &= pz <= min(h + 1.0, bd.top)
            idx = np.flatnonzero(hit)
            p = origin + t[idx, None] * d[idx]
            hit[idx] = ~_inside_polygon(p[:, 0], p[:, 1], geom.poly)
            offer(t, hit, bd.label, -1)
    return t_best, label, element


def _slab_test(origin: FloatArray, inv: FloatArray, lo: FloatArray, hi: FloatArray
               ) -> tuple[FloatArray, FloatArray, NDArray[np.intp]]:
    """Ray-box slab test: entry and exit parameters, and the axis of the entry face.

    ``inv`` (3, M) holds the reciprocal ray directions, one row per axis.
    Column by column (max and min are exact, so this equals the (M, 3)
    reductions, faster).
    """
    t_near = t_far = axis = None
    for k in range(3):
        t1 = (lo[k] - origin[k]) * inv[k]
        t2 = (hi[k] - origin[k]) * inv[k]
        enter, leave = np.minimum(t1, t2), np.maximum(t1, t2)
        if t_near is None or t_far is None or axis is None:
            t_near, t_far, axis = enter, leave, np.zeros(len(enter), dtype=np.intp)
        else:
            later = enter > t_near
            axis = np.where(later, k, axis)
            t_near = np.maximum(t_near, enter)
            t_far = np.minimum(t_far, leave)
    assert t_near is not None and t_far is not None and axis is not None
    return t_near, t_far, axis


def _pixel_rays(intrinsics: Intrinsics, height: int, width: int, stride: int = 1) -> FloatArray:
    """Camera-frame rays with unit z, (H', W', 3): the ray parameter is the depth."""
    u = np.arange(0, width, stride, dtype=np.float64)
    v = np.arange(0, height, stride, dtype=np.float64)
    x = np.broadcast_to((u[None, :] - intrinsics.cx) / intrinsics.fx, (len(v), len(u)))
    y = np.broadcast_to((v[:, None] - intrinsics.cy) / intrinsics.fy, (len(v), len(u)))
    return np.stack([x, y, np.ones_like(x)], axis=-1)


def _image_size(intrinsics: Intrinsics) -> tuple[int, int]:
    return (intrinsics.height or 480, intrinsics.width or 640)


def _random_camera(geom: _Geometry, backdrops: list[_Backdrop], intrinsics: Intrinsics,
                   gen: np.random.Generator, wall_margin: float = 0.5,
                   object_gap: float = 0.4) -> CameraPose:
    """A camera inside the room that sees floor, walls and mostly valid range.

    It stands ``wall_margin`` from the walls and ``object_gap`` from furniture;
    when no spot is that free (a narrow corridor with wardrobes) it tries again
    at half the distances.
    """
    h, w = _image_size(intrinsics)
    rays = _pixel_rays(intrinsics, h, w, stride=max(h // 30, 1)).reshape(-1, 3)
    lo, hi = geom.poly.min(axis=0), geom.poly.max(axis=0)
    objects = [(np.asarray(o.center[:2]) - np.asarray(o.size[:2]) / 2,
                np.asarray(o.center[:2]) + np.asarray(o.size[:2]) / 2) for o in geom.room.objects]
    objects += geom.strips()
    best: tuple[float, CameraPose] | None = None
    for _ in range(400):
        xy = gen.uniform(lo, hi)
        if not _rect_inside(xy, xy, geom.poly, wall_margin) or \
                _overlaps(xy, xy, objects, object_gap):
            continue
        pose = CameraPose(
            (float(xy[0]), float(xy[1]), float(gen.uniform(*CAMERA_HEIGHT_RANGE_M))),
            float(gen.uniform(0.0, 360.0)),
            float(gen.uniform(*CAMERA_PITCH_RANGE_DEG)),
            float(gen.uniform(-CAMERA_ROLL_MAX_DEG, CAMERA_ROLL_MAX_DEG)),
        )
        t, label, _ = _raycast(geom, backdrops, np.asarray(pose.position),
                               rays @ pose.world_from_cam().T)
        valid = (t >= DEPTH_MIN_M) & (t <= DEPTH_MAX_M)
        score = min(valid.mean() / 0.75, np.mean(label == LABEL_FLOOR) / 0.12,
                    np.mean(label == LABEL_WALL) / 0.25,
                    float(np.median(t[valid])) / 1.4 if valid.any() else 0.0,
                    0.12 / max(float(np.mean(label == LABEL_OUTLIER)), 1e-9))
        if score >= 1.0:
            return pose
        if best is None or score > best[0]:
            best = (score, pose)
    if best is None:
        if wall_margin > 0.25:
            return _random_camera(geom, backdrops, intrinsics, gen, wall_margin / 2,
                                  object_gap / 2)
        raise InvalidInput("no free camera position in this room")
    return best[1]


Score = Callable[[CameraPose, FloatArray, NDArray[np.uint8], FloatArray], float]


def _search_camera(geom: _Geometry, backdrops: list[_Backdrop], intrinsics: Intrinsics,
                   propose: Callable[[], CameraPose | None], score: Score,
                   tries: int = 300) -> CameraPose | None:
    """The first proposed pose whose coarse ray cast scores >= 1, else the best one."""
    h, w = _image_size(intrinsics)
    rays = _pixel_rays(intrinsics, h, w, stride=max(h // 30, 1)).reshape(-1, 3)
    best: tuple[float, CameraPose] | None = None
    for _ in range(tries):
        pose = propose()
        if pose is None:
            continue
        dirs = rays @ pose.world_from_cam().T
        t, label, _ = _raycast(geom, backdrops, np.asarray(pose.position), dirs)
        value = score(pose, t, label, dirs)
        if value >= 1.0:
            return pose
        if best is None or value > best[0]:
            best = (value, pose)
    return None if best is None else best[1]


def _keepouts(geom: _Geometry) -> list[tuple[FloatArray, FloatArray]]:
    out = [(np.asarray(o.center[:2]) - np.asarray(o.size[:2]) / 2,
            np.asarray(o.center[:2]) + np.asarray(o.size[:2]) / 2) for o in geom.room.objects]
    return out + geom.strips()


def _free_spot(geom: _Geometry, xy: FloatArray, keepouts: list[tuple[FloatArray, FloatArray]],
               wall_margin: float, object_gap: float = 0.3) -> bool:
    return _rect_inside(xy, xy, geom.poly, wall_margin) and \
        not _overlaps(xy, xy, keepouts, object_gap)


def _valid(t: FloatArray) -> BoolArray:
    return (t >= DEPTH_MIN_M) & (t <= DEPTH_MAX_M)


def _sees_floor(t: FloatArray, label: NDArray[np.uint8]) -> bool:
    # a little beyond the range: noise may bring a far floor pixel back in
    return bool(np.any((label == LABEL_FLOOR) & (t <= DEPTH_MAX_M + 0.05)))


def _yaw_towards(frm: FloatArray, to: FloatArray) -> float:
    return float(np.degrees(np.arctan2(to[1] - frm[1], to[0] - frm[0])))


def _family_camera(geom: _Geometry, backdrops: list[_Backdrop], intrinsics: Intrinsics,
                   family: str, gen: np.random.Generator, slack: float = 1.0) -> CameraPose:
    """A camera of one of the families other than "standard" (see render_depth).

    Its distances to walls and furniture are scaled by ``slack``; when no
    spot is free it tries again at half of them.
    """
    lo, hi = geom.poly.min(axis=0), geom.poly.max(axis=0)
    keepouts = _keepouts(geom)
    h = geom.height

    def level_height() -> float:
        return float(gen.uniform(CAMERA_HEIGHT_RANGE_M[0], min(CAMERA_HEIGHT_RANGE_M[1], h - 0.3)))

    if family == "tilted":
        def propose() -> CameraPose | None:
            xy = gen.uniform(lo, hi)
            if not _free_spot(geom, xy, keepouts, 0.5 * slack, 0.4 * slack):
                return None
            return CameraPose((float(xy[0]), float(xy[1]), level_height()),
                              float(gen.uniform(0.0, 360.0)), float(gen.uniform(-45.0, 15.0)),
                              float(gen.uniform(-20.0, 20.0)))

        def score(pose: CameraPose, t: FloatArray, label: NDArray[np.uint8],
                  dirs: FloatArray) -> float:
            valid = _valid(t)
            return min(valid.mean() / 0.7, np.mean(label == LABEL_WALL) / 0.2,
                       float(np.median(t[valid])) / 1.3 if valid.any() else 0.0,
                       0.12 / max(float(np.mean(label == LABEL_OUTLIER)), 1e-9))

    elif family == "floor_only":
        def propose() -> CameraPose | None:
            xy = gen.uniform(lo, hi)
            if not _free_spot(geom, xy, keepouts, 0.8 * slack, 0.3 * slack):
                return None
            # A low camera (a robot's) pitched down sees only floor within its
            # range. (A camera pointed straight down at a bare floor sees what
            # one pointed at a bare wall sees: nothing tells which is up.)
            return CameraPose((float(xy[0]), float(xy[1]), float(gen.uniform(0.3, 1.2))),
                              float(gen.uniform(0.0, 360.0)), float(gen.uniform(-55.0, -25.0)),
                              float(gen.uniform(-CAMERA_ROLL_MAX_DEG, CAMERA_ROLL_MAX_DEG)))

        def score(pose: CameraPose, t: FloatArray, label: NDArray[np.uint8],
                  dirs: FloatArray) -> float:
            walls = float(np.mean(label == LABEL_WALL))
            return min(_valid(t).mean() / 0.7, 1.0) * (1.0 if walls == 0 else 0.9 - walls)

    elif family == "no_floor":
        walls = [w for w in geom.walls if w.end - w.start >= 1.0]
        lengths = np.array([w.end - w.start for w in walls])
        tall = [(np.asarray(b.lo), np.asarray(b.hi)) for b in geom.room.boxes
                if b.hi[2] >= 1.5 and b.kind == "box"]

        def propose() -> CameraPose | None:
            normal = np.zeros(2)
            foot = np.zeros(2)
            if tall and gen.random() < 0.6:  # in front of a wardrobe or a shelf
                b_lo, b_hi = tall[int(gen.integers(len(tall)))]
                a = int(gen.integers(2))
                side = 1 if gen.random() < 0.5 else -1
                normal[a] = side
                foot[a] = b_hi[a] if side > 0 else b_lo[a]
                foot[1 - a] = gen.uniform(b_lo[1 - a], b_hi[1 - a])
                distance = gen.uniform(0.6, 1.2)
            else:  # in front of a wall
                w = walls[int(gen.choice(len(walls), p=lengths / lengths.sum()))]
                normal[w.axis_index] = w.inward
                foot[w.axis_index] = w.offset
                foot[1 - w.axis_index] = gen.uniform(w.start + 0.3, w.end - 0.3)
                distance = gen.uniform(0.6, 2.0)
            xy = foot + distance * normal
            if not _free_spot(geom, xy, keepouts, 0.3 * slack, 0.3 * slack):
                return None
            yaw = _yaw_towards(xy, foot) + gen.uniform(-35.0, 35.0)
            return CameraPose((float(xy[0]), float(xy[1]), level_height()), float(yaw),
                              float(gen.uniform(0.0, 25.0)),
                              float(gen.uniform(-CAMERA_ROLL_MAX_DEG, CAMERA_ROLL_MAX_DEG)))

        def score(pose: CameraPose, t: FloatArray, label: NDArray[np.uint8],
                  dirs: FloatArray) -> float:
            if _sees_floor(t, label):
                return 0.0
            return min(_valid(t).mean() / 0.5, 1.0)

    elif family == "through_door":
        gaps = [(part, o) for part in geom.room.partitions for o in part.openings]
        if not gaps:
            raise InvalidInput("a through_door camera needs a room with partitions")

        def propose() -> CameraPose | None:
            part, o = gaps[int(gen.integers(len(gaps)))]
            a, b = part.axis_index, 1 - part.axis_index
            side = 1 if gen.random() < 0.5 else -1
            xy, gap_centre = np.zeros(2), np.zeros(2)
            xy[a] = (part.hi if side < 0 else part.lo) - side * gen.uniform(0.8, 2.5)
            xy[b] = (o.start + o.end) / 2 + gen.uniform(-0.6, 0.6)
            gap_centre[a], gap_centre[b] = (part.lo + part.hi) / 2, (o.start + o.end) / 2
            if not _free_spot(geom, xy, keepouts, 0.4 * slack, 0.3 * slack):
                return None
            return CameraPose((float(xy[0]), float(xy[1]), level_height()),
                              _yaw_towards(xy, gap_centre) + float(gen.uniform(-20.0, 20.0)),
                              float(gen.uniform(-20.0, -3.0)),
                              float(gen.uniform(-CAMERA_ROLL_MAX_DEG, CAMERA_ROLL_MAX_DEG)))

        strips = geom.strips()

        def score(pose: CameraPose, t: FloatArray, label: NDArray[np.uint8],
                  dirs: FloatArray) -> float:
            valid = _valid(t)
            if not valid.any():
                return 0.0
            origin = np.asarray(pose.position)
            p = origin + t[valid, None] * dirs[valid]
            beyond = np.zeros(len(p), dtype=bool)
            for part, (s_lo, s_hi) in zip(geom.room.partitions, strips, strict=True):
                a = part.axis_index
                mid = (s_lo[a] + s_hi[a]) / 2
                beyond |= np.sign(p[:, a] - mid) != np.sign(origin[a] - mid)
            # the next room's walls in range, not only its floor
            far_walls = beyond & (label[valid] == LABEL_WALL)
            return min(valid.mean() / 0.6, beyond.mean() / 0.1, far_walls.mean() / 0.04)

    else:
        raise InvalidInput(f"unknown camera family {family!r}; known: {', '.join(CAMERA_FAMILIES)}")
    pose = _search_camera(geom, backdrops, intrinsics, propose, score)
    if pose is None:
        if slack > 0.5:
            return _family_camera(geom, backdrops, intrinsics, family, gen, slack / 2)
        raise InvalidInput(f"no free {family} camera position in this room")
    return pose


def _no_floor_fallback(geom: _Geometry) -> CameraPose:
    """A camera that cannot see the floor: 0.8 m before the longest wall, pitched up 25 deg.

    With roll 0 and a pitch above the half vertical field of view (24.6 deg
    for the Kinect), no ray descends.
    """
    wall = max(geom.walls, key=lambda w: w.end - w.start)
    xy = np.zeros(2)
    xy[wall.axis_index] = wall.offset + 0.8 * wall.inward
    xy[1 - wall.axis_index] = (wall.start + wall.end) / 2
    foot = xy.copy()
    foot[wall.axis_index] = wall.offset
    return CameraPose((float(xy[0]), float(xy[1]), min(1.2, geom.height - 0.3)),
                      _yaw_towards(xy, foot), 26.0, 0.0)


def _depth_edges(depth: FloatArray) -> BoolArray:
    """Pixels whose depth jumps by more than EDGE_JUMP_FRACTION to a 4-neighbour."""
    edge = np.zeros(depth.shape, dtype=bool)
    with np.errstate(invalid="ignore"):
        for axis in (0, 1):
            a = depth[:-1, :] if axis == 0 else depth[:, :-1]
            b = depth[1:, :] if axis == 0 else depth[:, 1:]
            jump = np.abs(a - b) > EDGE_JUMP_FRACTION * np.minimum(a, b)
            jump &= np.isfinite(a) & np.isfinite(b)
            if axis == 0:
                edge[:-1, :] |= jump
                edge[1:, :] |= jump
            else:
                edge[:, :-1] |= jump
                edge[:, 1:] |= jump
    return edge


def render_depth(
    room: Room,
    rng: RngLike = None,
    camera: CameraPose | None = None,
    noise: bool = True,
    intrinsics: Intrinsics | None = None,
    *,
    camera_family: str = "standard",
    bend: bool = False,
    adjacent: bool = False,
) -> tuple[DepthFrame, GroundTruth]:
    """Ray-cast one depth frame from a Kinect-like camera inside the room.

    Parameters
    ----------
    room : Room
    rng : numpy Generator, int or None
    camera : CameraPose, optional
        Where the camera is; by default a random pose inside the room at
        0.8-1.6 m, pitch -5..-30 deg, roll within +-3 deg, that sees the floor
        and some walls.
    noise : bool
        Apply the sensor model (axial noise, millimetre quantisation, edge and
        random dropouts). The 0.5-4.5 m range applies either way.
    intrinsics : Intrinsics, optional
        Defaults to ``KINECT_INTRINSICS`` (640x480, f = 525 px).
    camera_family : str
        Where a random camera goes (ignored with ``camera``): "standard" (as
        above); "no_floor" (0.6-2 m before a wall, or 0.6-1.2 m before a
        wardrobe or shelf, level or pitched up 0-25 deg: no floor pixel, which
        is checked); "floor_only" (0.3-1.2 m high, pitched -25..-55 deg, away from
        walls: at most 1 % wall pixels, checked); "tilted" (pitch -45..+15
        deg, roll up to 20 deg); "through_door" (1-3 m before a door or
        passage of a partition, looking through it).
    bend : bool
        A smooth depth bias: ``depth *= (1 + k r^2) (1 + s)`` with ``r`` the
        image radius normalised to 1 at the corners, ``|k| <= 0.01`` and a
        scale error ``|s| <= 0.005``, before the sensor noise.
    adjacent : bool
        Open outer doors show an adjacent space (floor and walls of no element).

    Returns
    -------
    frame : DepthFrame
        ``depth_m`` (H, W) float64, metres along the optical axis, NaN invalid.
    truth : GroundTruth
        Its input frame is the camera frame; labels (H, W), 0 for invalid pixels.
    """
    gen = _generator(rng)
    intr = intrinsics or KINECT_INTRINSICS
    h, w = _image_size(intr)
    geom = _Geometry(room)
    if adjacent:
        geom.adjacent = _make_adjacent(room, gen)
    backdrops = _make_backdrops(room, gen, geom.adjacent)
    rays_cam = _pixel_rays(intr, h, w).reshape(-1, 3)
    if camera is not None or camera_family == "standard":
        pose = camera or _random_camera(geom, backdrops, intr, gen)
        world_from_cam = pose.world_from_cam()
        origin = np.asarray(pose.position, dtype=np.float64)
        rays_world = rays_cam @ world_from_cam.T
        t, label, element = _raycast(geom, backdrops, origin, rays_world)
    else:
        best: tuple[float, CameraPose] | None = None
        for _attempt in range(6):  # the coarse search may miss a few pixels: check them all
            pose = cast_pose = _family_camera(geom, backdrops, intr, camera_family, gen)
            t, label, element = _raycast(geom, backdrops, np.asarray(pose.position),
                                         rays_cam @ pose.world_from_cam().T)
            if camera_family == "no_floor" and _sees_floor(t, label):
                continue
            wall_fraction = float(np.mean(label == LABEL_WALL))
            if camera_family == "floor_only" and wall_fraction > FLOOR_ONLY_MAX_WALL_FRACTION:
                if best is None or wall_fraction < best[0]:
                    best = (wall_fraction, pose)
                continue
            break
        else:
            if camera_family == "no_floor":
                pose = _no_floor_fallback(geom)
            elif best is not None:
                pose = best[1]
        world_from_cam = pose.world_from_cam()
        origin = np.asarray(pose.position, dtype=np.float64)
        rays_world = rays_cam @ world_from_cam.T
        if pose is not cast_pose:
            t, label, element = _raycast(geom, backdrops, origin, rays_world)

    depth_true = t.reshape(h, w)
    finite = np.isfinite(depth_true)
    z = np.where(finite, depth_true, 0.0)
    keep = finite.copy()
    if bend:
        k_radial = gen.uniform(-DEPTH_BEND_MAX, DEPTH_BEND_MAX)
        scale = gen.uniform(-DEPTH_SCALE_ERROR_MAX, DEPTH_SCALE_ERROR_MAX)
        v, u = np.mgrid[0:h, 0:w].astype(np.float64)
        r2 = ((u - intr.cx) ** 2 + (v - intr.cy) ** 2) / (intr.cx**2 + intr.cy**2)
        z = z * (1.0 + k_radial * r2) * (1.0 + scale)
    if noise:
        keep &= ~(_depth_edges(depth_true) & (gen.random((h, w)) < EDGE_DROP_PROBABILITY))
        z = z + gen.standard_normal((h, w)) * axial_noise_sigma(z)
        z = np.round(z / DEPTH_QUANTUM_M) * DEPTH_QUANTUM_M
        keep &= gen.random((h, w)) >= RANDOM_DROP_PROBABILITY
    keep &= (z >= DEPTH_MIN_M) & (z <= DEPTH_MAX_M)
    depth = np.where(keep, z, 0.0)

    labels = np.where(keep, label.reshape(h, w), LABEL_UNUSED).astype(np.uint8)
    elements = np.where(keep, element.reshape(h, w), -1).astype(np.int32)
    # Area a pixel covers on a wall: z^2 / (fx fy |n . ray|) for a unit-z ray.
    visible = []
    flat_keep = keep.ravel()
    for i, wall in enumerate(room.walls):
        on = flat_keep & (element == 2 + i)
        area = t[on] ** 2 / (intr.fx * intr.fy * np.abs(rays_world[on, wall.axis_index]))
        if area.sum() >= VISIBLE_WALL_AREA_M2:
            visible.append(i)

    # aligned = world_from_cam @ p_cam = p_world - camera position
    truth = _truth(room, world_from_cam, -origin, labels, elements, tuple(visible))
    frame = DepthFrame(depth, intr, source=f"synthetic {room.kind} depth")
    return frame, truth


def organised_cloud(frame: DepthFrame) -> PointCloud:
    """A depth frame as an organised point cloud in its camera frame.

    ``points_input`` (H*W, 3), row ``k`` the pixel ``(k // W, k % W)``, NaN
    rows for invalid pixels; ``organised_shape`` (H, W).
    """
    points = backproject(frame.depth_m, frame.intrinsics).reshape(-1, 3)
    return PointCloud(points, source=frame.source.replace("depth", "organised cloud"),
                      organised_shape=frame.shape)


# --------------------------------------------------------------------------- posed sequences

#: Camera paths of :func:`posed_sequence`.
SEQUENCE_PATHS = ("turn", "walk")
#: Camera height of a sequence, m (at most 0.3 m under the ceiling).
SEQUENCE_HEIGHT_RANGE_M = (1.0, 1.6)
#: Pitch of a sequence's camera, degrees (negative looks down).
SEQUENCE_PITCH_RANGE_DEG = (-25.0, -10.0)
#: A walk keeps this far from the walls, m.
WALK_DISTANCE_RANGE_M = (0.8, 1.2)
#: A walk looks along the inward normals of the walls within this arc length, m,
#: so that it turns smoothly at corners.
WALK_LOOK_WINDOW_M = 0.6
#: A turn stands this far from the walls and from furniture, m (half of it where
#: no spot is that free).
TURN_WALL_MARGIN_M = 1.0
TURN_OBJECT_GAP_M = 0.4
#: A camera keeps this far (horizontally) from anything that reaches up to
#: ``SEQUENCE_CLEARANCE_BELOW_M`` under it, m: it is carried through the room,
#: not through the furniture.
SEQUENCE_OBJECT_GAP_M = 0.25
SEQUENCE_CLEARANCE_BELOW_M = 0.5
#: Default pose noise per frame: (translation sigma m, rotation sigma deg), the issue's
#: "1-2 cm and 1 degree per frame".
SEQUENCE_POSE_NOISE = (0.015, 1.0)
#: The random world frame of the poses moves the room this far at most per axis, m.
SEQUENCE_WORLD_SHIFT_M = 5.0
#: Spots a turn chooses among, and how many tries it makes to find them.
_TURN_CANDIDATES = 24
_TURN_TRIES = 600
_WALK_TRIES = 12


@dataclass(frozen=True, eq=False, slots=True)
class SequenceTruth:
    """What a perfect map of a posed sequence would say, and how the sequence was made.

    Attributes
    ----------
    truth : GroundTruth
        The room in its own aligned frame (the generator's axes: z up, floor at
        z = 0; ``aligned_from_input`` the identity). ``labels`` and
        ``element_index`` are every frame's pixels, flattened and joined in
        frame order (n_frames * H * W,); ``visible_walls`` the walls some
        frame sees.
    world_from_room : (4, 4) float64
        The rigid transform from the room's frame to the world frame of the
        poses (any rotation, so the world's up is not +z, and a shift).
    world_from_camera : (n_frames, 4, 4) float64
        The true camera-to-world poses, world frame; the sequence's poses are
        these perturbed by the pose noise.
    frames : tuple of GroundTruth
        Each frame's own truth (:func:`render_depth`'s, camera input frame,
        labels (H, W)): what that frame alone could see.
    names : tuple of str
        The frames' names, ``frame-000000`` ...
    path : "turn" or "walk"
    """

    truth: GroundTruth
    world_from_room: FloatArray
    world_from_camera: FloatArray
    frames: tuple[GroundTruth, ...]
    names: tuple[str, ...]
    path: str

    def __post_init__(self) -> None:
        for name in ("world_from_room", "world_from_camera"):
            array = np.array(getattr(self, name), dtype=np.float64, copy=True)
            array.setflags(write=False)
            object.__setattr__(self, name, array)

    @property
    def frame_labels(self) -> tuple[NDArray[np.uint8], ...]:
        """Each frame's per-pixel truth labels, (H, W) uint8, 0 for invalid pixels."""
        return tuple(f.labels for f in self.frames)

    def in_world(self) -> GroundTruth:
        """The room's truth for a reconstruction whose input frame is the world (a fused map).

        Its aligned frame is the contract's for a world input: ``p_aligned =
        room_from_world @ p_world`` with no translation, i.e. the room's
        axes, shifted by ``R.T @ t`` (``world_from_room = [R | t]``).
        """
        r = self.world_from_room[:3, :3]
        shift = r.T @ self.world_from_room[:3, 3]
        return _shifted_truth(self.truth, r.T, shift)


def _shifted_truth(truth: GroundTruth, aligned_from_input: FloatArray,
                   shift: FloatArray) -> GroundTruth:
    """``truth`` (aligned frame = the room's) with every position moved by ``shift`` (3,), m."""
    sx, sy, sz = (float(v) for v in shift)
    walls = tuple(
        WallTruth(w.axis, w.offset + float(shift[w.axis_index]), w.inward,
                  w.start + float(shift[1 - w.axis_index]), w.end + float(shift[1 - w.axis_index]))
        for w in truth.walls
    )

    def move(polygon: tuple[Vec2, ...]) -> tuple[Vec2, ...]:
        return tuple((x + sx, y + sy) for x, y in polygon)

    return GroundTruth(
        aligned_from_input=aligned_from_input,
        floor_height=truth.floor_height + sz,
        ceiling_height=truth.ceiling_height + sz,
        walls=walls,
        footprint=move(truth.footprint),
        objects=tuple(ObjectTruth(_vec3(np.asarray(o.center) + shift), o.size, o.kind)
                      for o in truth.objects),
        labels=truth.labels,
        element_index=truth.element_index,
        visible_walls=truth.visible_walls,
        rooms=tuple(move(r) for r in truth.rooms),
        oblique_walls=tuple(ObliqueWallTruth((w.p0[0] + sx, w.p0[1] + sy),
                                             (w.p1[0] + sx, w.p1[1] + sy), w.normal)
                            for w in truth.oblique_walls),
        ceiling_observed_fraction=truth.ceiling_observed_fraction,
        floor_visible=truth.floor_visible,
        missing_walls=truth.missing_walls,
    )


def _pose_matrix(rotation: FloatArray, position: FloatArray) -> FloatArray:
    out = np.eye(4)
    out[:3, :3] = rotation
    out[:3, 3] = position
    return out


def _camera_clear(geom: _Geometry, position: FloatArray) -> bool:
    """Whether a carried camera may stand at ``position`` (3,): in free space, and
    ``SEQUENCE_OBJECT_GAP_M`` from anything that reaches within
    ``SEQUENCE_CLEARANCE_BELOW_M`` under it (or above it)."""
    if not geom.free(position[None])[0]:
        return False
    xy, z = position[:2], float(position[2])
    tall = [(np.asarray(o.center[:2]) - np.asarray(o.size[:2]) / 2,
             np.asarray(o.center[:2]) + np.asarray(o.size[:2]) / 2)
            for o in geom.room.objects
            if o.center[2] + o.size[2] / 2 > z - SEQUENCE_CLEARANCE_BELOW_M]
    return not _overlaps(xy, xy, tall + geom.strips(), SEQUENCE_OBJECT_GAP_M)


def _turn_poses(geom: _Geometry, intrinsics: Intrinsics, n_frames: int,
                gen: np.random.Generator) -> list[CameraPose]:
    """A camera turning 360 degrees on the spot, from the free spot that sees most walls."""
    lo, hi = geom.poly.min(axis=0), geom.poly.max(axis=0)
    keepouts = _keepouts(geom)
    z = float(gen.uniform(SEQUENCE_HEIGHT_RANGE_M[0],
                          min(SEQUENCE_HEIGHT_RANGE_M[1], geom.height - 0.3)))
    pitch = float(gen.uniform(*SEQUENCE_PITCH_RANGE_DEG))
    yaw0 = float(gen.uniform(0.0, 360.0))
    spots: list[FloatArray] = []
    for slack in (1.0, 0.5):
        for _ in range(_TURN_TRIES):
            xy = gen.uniform(lo, hi)
            if _free_spot(geom, xy, keepouts, slack * TURN_WALL_MARGIN_M,
                          slack * TURN_OBJECT_GAP_M) and \
                    _camera_clear(geom, np.array([xy[0], xy[1], z])):
                spots.append(xy)
                if len(spots) == _TURN_CANDIDATES:
                    break
        if spots:
            break
    if not spots:
        raise InvalidInput(f"no free spot for a turning camera in this {geom.room.kind} room")
    # Score each spot by a coarse ring of views: the walls it sees, then the views that
    # see floor, then how much it sees.
    backdrops: list[_Backdrop] = []
    h, w = _image_size(intrinsics)
    rays = _pixel_rays(intrinsics, h, w, stride=max(h // 20, 1)).reshape(-1, 3)
    best: tuple[float, FloatArray] | None = None
    for xy in spots:
        origin = np.array([xy[0], xy[1], z])
        hits = np.zeros(geom.n_walls)
        valid = floor = 0.0
        for k in range(12):
            pose = CameraPose(_vec3(origin), yaw0 + 30.0 * k, pitch)
            t, label, element = _raycast(geom, backdrops, origin,
                                         rays @ pose.world_from_cam().T)
            ok = _valid(t)
            valid += float(ok.mean()) / 12
            floor += float(np.any(ok & (label == LABEL_FLOOR))) / 12
            wall = element[ok] - 2
            wall = wall[(wall >= 0) & (wall < geom.n_walls)]
            hits += np.bincount(wall, minlength=geom.n_walls)
        score = float(np.count_nonzero(hits >= 3)) + floor + 0.1 * valid
        if best is None or score > best[0]:
            best = (score, xy)
    assert best is not None
    xy = best[1]
    return [CameraPose((float(xy[0]), float(xy[1]), z), yaw0 + 360.0 * k / n_frames, pitch)
            for k in range(n_frames)]


def _inset_loop(poly: FloatArray, distance: float) -> FloatArray | None:
    """The rectilinear footprint moved inwards by ``distance``, m, or None where it collapses.

    Each corner moves along the sum of its two edges' inward normals (the
    polygon is counter-clockwise, so inward is the left); the loop is valid
    when every edge keeps its direction and the result is simple.
    """
    p = _clean_polygon(poly)
    n = len(p)
    edges = np.roll(p, -1, axis=0) - p
    if np.any(np.abs(edges).min(axis=1) > 1e-9):
        return None  # an oblique edge: no walk along it
    unit = edges / np.linalg.norm(edges, axis=1, keepdims=True)
    inward = np.stack([-unit[:, 1], unit[:, 0]], axis=1)
    moved = p + distance * (inward + np.roll(inward, 1, axis=0))
    new_edges = np.roll(moved, -1, axis=0) - moved
    if np.any(np.sum(new_edges * unit, axis=1) <= 0.05) or not _is_simple(moved):
        return None
    if _signed_area(moved) <= 0 or n < 4:
        return None
    return moved


def _walk_poses(geom: _Geometry, n_frames: int,
                gen: np.random.Generator) -> list[CameraPose]:
    """A camera walking the loop ``WALK_DISTANCE_RANGE_M`` from the walls, looking into the room."""
    for _ in range(_WALK_TRIES):
        distance = float(gen.uniform(*WALK_DISTANCE_RANGE_M))
        z = float(gen.uniform(SEQUENCE_HEIGHT_RANGE_M[0],
                              min(SEQUENCE_HEIGHT_RANGE_M[1], geom.height - 0.3)))
        pitch = float(gen.uniform(*SEQUENCE_PITCH_RANGE_DEG))
        start = float(gen.uniform())
        loop = _inset_loop(geom.poly, distance)
        if loop is None:
            continue
        edges = np.roll(loop, -1, axis=0) - loop
        lengths = np.linalg.norm(edges, axis=1)
        total = float(lengths.sum())
        begin = np.concatenate([[0.0], np.cumsum(lengths)[:-1]])
        unit = edges / lengths[:, None]
        inward = np.stack([-unit[:, 1], unit[:, 0]], axis=1)
        poses = []
        for k in range(n_frames):
            s = (start + k / n_frames) * total % total
            e = int(np.searchsorted(begin, s, side="right") - 1)
            xy = loop[e] + (s - begin[e]) * unit[e]
            # Look along the inward normals of the edges within the window (wrapping).
            look = np.zeros(2)
            for shift in (-total, 0.0, total):
                a, b = begin + shift, begin + lengths + shift
                overlap = np.clip(np.minimum(b, s + WALK_LOOK_WINDOW_M)
                                  - np.maximum(a, s - WALK_LOOK_WINDOW_M), 0.0, None)
                look += overlap @ inward
            position = np.array([xy[0], xy[1], z])
            if not _camera_clear(geom, position):
                break
            poses.append(CameraPose(_vec3(position),
                                    float(np.degrees(np.arctan2(look[1], look[0]))), pitch))
        if len(poses) == n_frames:
            return poses
    raise InvalidInput(f"no free walk {WALK_DISTANCE_RANGE_M[0]:g}-{WALK_DISTANCE_RANGE_M[1]:g} m "
                       f"from the walls of this {geom.room.kind} room (a part narrower than "
                       "twice that, or furniture in the way)")


def _random_rigid(gen: np.random.Generator) -> FloatArray:
    """A random rigid transform: a uniform rotation (a tilt too) and a shift, (4, 4)."""
    rotation = Rotation.random(rng=gen).as_matrix()
    return _pose_matrix(rotation, gen.uniform(-SEQUENCE_WORLD_SHIFT_M, SEQUENCE_WORLD_SHIFT_M, 3))


def _pose_noise(gen: np.random.Generator, sigma_t: float, sigma_r_deg: float) -> FloatArray:
    """A rigid perturbation about the camera centre: rotation about a random axis by
    N(0, sigma_r) degrees, translation N(0, sigma_t) per axis; (4, 4)."""
    axis = gen.standard_normal(3)
    axis /= max(float(np.linalg.norm(axis)), _TINY)
    angle = math.radians(float(gen.normal(0.0, sigma_r_deg)))
    out = np.eye(4)
    out[:3, :3] = Rotation.from_rotvec(angle * axis).as_matrix()
    out[:3, 3] = gen.normal(0.0, sigma_t, 3)
    return out


def posed_sequence(
    room: Room,
    path: Literal["turn", "walk"],
    n_frames: int,
    *,
    rng: RngLike,
    pose_noise: tuple[float, float] = SEQUENCE_POSE_NOISE,
    intrinsics: Intrinsics | None = None,
    noise: bool = True,
) -> tuple[DepthSequence, SequenceTruth]:
    """A posed depth sequence through a room, as a SLAM system would deliver it.

    Parameters
    ----------
    room : Room
    path : "turn" or "walk"
        "turn": the camera stands at a free spot (``TURN_WALL_MARGIN_M`` from
        the walls, ``TURN_OBJECT_GAP_M`` from furniture, half that in a tight
        room; of a few such spots the one that sees most walls, then floor
        in most views) at 1.0-1.6 m, pitched down 10-25
        degrees, and turns 360 degrees about the vertical in ``n_frames``
        equal steps. "walk": it walks the whole loop 0.8-1.2 m from the walls
        (the footprint moved inwards), ``n_frames`` equal steps, looking into
        the room (along the walls' inward normals, smoothed over
        ``WALK_LOOK_WINDOW_M`` at corners), at one height and pitch as above.
    n_frames : int
    rng : numpy Generator, int or None
        Every random choice (path, world frame, pose noise, sensor noise) comes
        from it, each from its own child stream: ``noise=False`` or another
        ``pose_noise`` leaves the path and the world frame as they were.
    pose_noise : (translation sigma m, rotation sigma deg)
        The poses given are the true ones perturbed, independently per frame,
        about the camera centre: a translation N(0, sigma_t) per axis and a
        rotation about a uniformly random axis by N(0, sigma_r) degrees.
    intrinsics : Intrinsics, optional
        Defaults to ``KINECT_INTRINSICS``.
    noise : bool
        The sensor model of :func:`render_depth`.

    Returns
    -------
    sequence : DepthSequence
        Frames ``frame-000000`` ...: each ``render_depth(room, camera=...)``
        with its (perturbed) camera-to-world pose. The world frame is not the
        room's: one random rigid transform ``world_from_room`` (any rotation,
        so the world's up is not +z, and a shift up to
        ``SEQUENCE_WORLD_SHIFT_M`` per axis) is applied to every pose.
    truth : SequenceTruth

    Raises
    ------
    InvalidInput
        An unknown path, fewer than one frame, or a room with no free spot
        (turn) or no free loop (walk: a part narrower than twice the distance
        to the walls, a partition or furniture in the way).
    """
    if path not in SEQUENCE_PATHS:
        raise InvalidInput(f"unknown camera path {path!r}; known: {', '.join(SEQUENCE_PATHS)}")
    if n_frames < 1:
        raise InvalidInput(f"a sequence needs at least one frame, got {n_frames}")
    sigma_t, sigma_r = (float(v) for v in pose_noise)
    if not (sigma_t >= 0 and sigma_r >= 0):
        raise InvalidInput(f"pose noise must be >= 0, got {pose_noise}")
    intr = intrinsics or KINECT_INTRINSICS
    gen = _generator(rng)
    gen_path, gen_world, gen_pose, gen_render = (
        np.random.default_rng(int(s)) for s in gen.integers(0, 2**63 - 1, size=4))
    geom = _Geometry(room)
    cameras = (_turn_poses(geom, intr, n_frames, gen_path) if path == "turn"
               else _walk_poses(geom, n_frames, gen_path))
    world_from_room = _random_rigid(gen_world)
    posed: list[PosedFrame] = []
    truths: list[GroundTruth] = []
    true_poses: list[FloatArray] = []
    names = tuple(f"frame-{k:06d}" for k in range(n_frames))
    for name, camera in zip(names, cameras, strict=True):
        frame, truth = render_depth(room, gen_render, camera=camera, noise=noise, intrinsics=intr)
        room_from_camera = _pose_matrix(camera.world_from_cam(), np.asarray(camera.position))
        reported = world_from_room @ room_from_camera @ _pose_noise(gen_pose, sigma_t, sigma_r)
        posed.append(PosedFrame(name, frame, reported))
        truths.append(truth)
        true_poses.append(world_from_room @ room_from_camera)
    visible = tuple(sorted({i for t in truths for i in t.visible_walls}))
    labels = np.concatenate([t.labels.ravel() for t in truths])
    elements = np.concatenate([t.element_index.ravel() for t in truths])
    room_truth = _truth(room, np.eye(3), np.zeros(3), labels, elements, visible)
    sequence = DepthSequence.of(posed, source=f"synthetic {room.kind} {path}")
    return sequence, SequenceTruth(room_truth, world_from_room, np.array(true_poses),
                                   tuple(truths), names, path)


# --------------------------------------------------------------------------- benchmark set

#: Whole-room clouds: (kind, n_points, noise m, windows, outliers, uneven).
_CLOUD_PLAN: tuple[tuple[str, int, float, int, bool, bool], ...] = (
    ("rectangular", 200_000, 0.005, 1, True, True),
    ("l_shaped", 300_000, 0.005, 2, True, True),
    ("alcove", 150_000, 0.003, 1, True, True),
    ("rectangular", 100_000, 0.008, 0, False, False),
    ("l_shaped", 400_000, 0.005, 1, True, True),
    ("alcove", 250_000, 0.005, 2, False, True),
    ("rectangular", 300_000, 0.003, 2, True, False),
    ("l_shaped", 150_000, 0.008, 1, True, True),
    ("alcove", 400_000, 0.005, 1, True, True),
    ("rectangular", 120_000, 0.005, 2, True, True),
    ("l_shaped", 200_000, 0.003, 0, False, False),
    ("alcove", 300_000, 0.008, 2, True, True),
)
_DEPTH_KINDS = ("rectangular", "l_shaped", "alcove")
_SHORT = {"rectangular": "rect", "l_shaped": "L", "alcove": "alcove"}


def benchmark_cases(seed: int = 0, quick: bool = False, *,
                    limit: int | None = None) -> list[Case]:
    """The benchmark's inputs: whole-room clouds, then depth frames.

    Parameters
    ----------
    seed : int
        Every case is seeded from ``(seed, index)``, so a case does not
        depend on which others are made.
    quick : bool
        Three small clouds (30k points) and three half-resolution frames, for tests.
        Cloud names carry their options: ``w`` windows, ``o`` outliers behind
        them, ``u`` uneven density (``c05-L-wou``).
    limit : int, optional
        Make only the first ``limit`` cases of each kind.

    Returns
    -------
    list of Case
    """
    cases: list[Case] = []
    plan = _CLOUD_PLAN[:3] if quick else _CLOUD_PLAN
    plan = plan[:limit] if limit is not None else plan
    for i, (kind, n, noise, windows, outliers, uneven) in enumerate(plan):
        gen = np.random.default_rng((seed, i))
        room = make_room(kind, gen, windows=windows)
        cloud, truth = sample_cloud(room, gen, n_points=30_000 if quick else n, noise=noise,
                                    uneven=uneven, outliers=outliers)
        flags = ("w" if windows else "") + ("o" if outliers and windows else "") + \
            ("u" if uneven else "")
        name = f"c{i + 1:02d}-{_SHORT[kind]}" + (f"-{flags}" if flags else "")
        cases.append(Case(name, "cloud", cloud, truth, room))
    n_depth = 3 if quick else 12
    n_depth = min(n_depth, limit) if limit is not None else n_depth
    for i in range(n_depth):
        gen = np.random.default_rng((seed, 100 + i))
        kind = _DEPTH_KINDS[i % 3]
        room = make_room(kind, gen)
        frame, truth = render_depth(room, gen,
                                    intrinsics=QUICK_INTRINSICS if quick else KINECT_INTRINSICS)
        cases.append(Case(f"d{i + 1:02d}-{_SHORT[kind]}", "depth", frame, truth, room))
    return cases


# --------------------------------------------------------------------------- the family

#: Version of the family's generator: bump it when a case's bytes change (cache key).
FAMILY_VERSION = 3
FAMILY_ROOM_KINDS = ROOM_KINDS
FAMILY_POSES = ("upright", "tilted", "arbitrary", "permuted")
#: Second element of a family case's seed: ``default_rng((seed, offset, index))``.
_FAMILY_OFFSET = {"cloud": 1, "depth": 2}
#: Rooms of floor_only frames: big ones, half of them halls.
_FLOOR_ONLY_KINDS = ("hall", "rectangular", "hall", "t_shaped", "hall", "u_shaped", "hall",
                     "three_rooms")

_Drawn = tuple[tuple[str, tuple[str, ...], tuple[float, ...]], ...]
#: Attributes drawn at random (name, values, probabilities); the room kind
#: and the pose (clouds) or camera family (frames) are cycled instead.
_ROOM_ATTRIBUTES: _Drawn = (
    ("height", ("default", "2.1", "4.5"), (0.8, 0.1, 0.1)),
    ("chamfer", ("no", "yes"), (0.8, 0.2)),
    ("inset", ("none", "recess", "pillar"), (0.7, 0.15, 0.15)),
    # "living" takes most of what was "normal"'s share, so that the other
    # levels' cases are the same as before it came.
    ("furniture", FURNITURE_LEVELS, (0.1, 0.15, 0.05, 0.2, 0.2, 0.15, 0.15)),
    ("windows", ("0", "1", "2"), (0.2, 0.4, 0.4)),
    ("doors", ("none", "door", "open"), (0.4, 0.3, 0.3)),
)
_CLOUD_ATTRIBUTES: _Drawn = (
    *_ROOM_ATTRIBUTES,
    ("ceiling", ("whole", "partial", "missing"), (0.6, 0.2, 0.2)),
    ("outliers", ("no", "yes"), (0.7, 0.3)),
    ("missing_wall", ("no", "yes"), (0.75, 0.25)),
    ("duplicates", ("no", "yes"), (0.7, 0.3)),
    ("bending", ("no", "yes"), (0.7, 0.3)),
    ("noise", ("0-5mm", "5-10mm", "10-20mm"), (0.4, 0.3, 0.3)),
    ("density", ("even", "x10-30", "x30-50"), (0.2, 0.4, 0.4)),
    ("points", ("100-200k", "200-300k", "300-400k"), (1 / 3, 1 / 3, 1 / 3)),
)
_DEPTH_ATTRIBUTES: _Drawn = (
    *_ROOM_ATTRIBUTES,
    ("delivery", ("depth", "organised"), (0.75, 0.25)),
    ("bending", ("no", "yes"), (0.7, 0.3)),
)
#: Continuous ranges inside an attribute value: noise sigma (m), points, the
#: dense regions' factor, the scattered outlier fraction, the bending amplitude (m).
_NOISE_M = {"0-5mm": (0.0, 0.005), "5-10mm": (0.005, 0.01), "10-20mm": (0.01, 0.02)}
_POINTS = {"100-200k": (100_000, 200_000), "200-300k": (200_000, 300_000),
           "300-400k": (300_000, 400_000)}
_DENSE = {"x10-30": (10.0, 30.0), "x30-50": (30.0, 50.0)}
_SCATTER_RANGE = (0.01, 0.10)
_BEND_RANGE_M = (0.005, 0.03)
_SHORT_KIND = {"rectangular": "rect", "l_shaped": "L", "alcove": "alcove", "t_shaped": "T",
               "u_shaped": "U", "corridor": "corridor", "hall": "hall", "two_rooms": "2rooms",
               "three_rooms": "3rooms", "corridor_rooms": "corr+rooms", "l_split": "Lsplit"}


def family_values(kind: Literal["cloud", "depth"]) -> dict[str, tuple[str, ...]]:
    """Every attribute of the family's ``kind`` cases and its possible values."""
    out: dict[str, tuple[str, ...]] = {"room": ROOM_KINDS}
    if kind == "cloud":
        out["pose"] = FAMILY_POSES
        drawn = _CLOUD_ATTRIBUTES
    else:
        out["camera"] = CAMERA_FAMILIES
        drawn = _DEPTH_ATTRIBUTES
    out.update({name: values for name, values, _ in drawn})
    return out


def _draw_family(kind: str, index: int, gen: np.random.Generator
                 ) -> tuple[dict[str, str], FloatArray]:
    """The attribute values of case ``index`` and one uniform per attribute for its ranges.

    Always the same number of draws, so the rest of the case does not depend
    on the values.
    """
    drawn = _CLOUD_ATTRIBUTES if kind == "cloud" else _DEPTH_ATTRIBUTES
    pick, within = gen.random(len(drawn)), gen.random(len(drawn))
    family: dict[str, str] = {}
    if kind == "cloud":
        family["room"] = ROOM_KINDS[index % len(ROOM_KINDS)]
        family["pose"] = FAMILY_POSES[index % len(FAMILY_POSES)]
    else:
        camera = CAMERA_FAMILIES[index % len(CAMERA_FAMILIES)]
        q = index // len(CAMERA_FAMILIES)
        kinds = {"through_door": MULTI_ROOM_KINDS, "floor_only": _FLOOR_ONLY_KINDS}.get(
            camera, ROOM_KINDS)
        family["room"] = kinds[q % len(kinds)]
        family["camera"] = camera
    for (name, values, probs), u in zip(drawn, pick, strict=True):
        family[name] = values[min(int(np.searchsorted(np.cumsum(probs), u, side="right")),
                                  len(values) - 1)]
    if family.get("camera") == "no_floor" and family["height"] == "4.5":
        family["furniture"] = "wardrobes"  # a tall room, looking at its wardrobes
    return family, within


def family_attributes(seed: int, kind: Literal["cloud", "depth"], index: int) -> dict[str, str]:
    """The attribute values of one family case, without making it (cheap)."""
    gen = np.random.default_rng((seed, _FAMILY_OFFSET[kind], index))
    return _draw_family(kind, index, gen)[0]


def _family_name(kind: str, index: int, f: dict[str, str]) -> str:
    parts = [f"{'fc' if kind == 'cloud' else 'fd'}{index:03d}", _SHORT_KIND[f["room"]],
             f["pose"] if kind == "cloud" else f["camera"], f["furniture"]]
    if f["height"] != "default":
        parts.append(f"h{f['height']}")
    flags = {"chamfer": "cham", "duplicates": "dup", "bending": "bend", "outliers": "out",
             "missing_wall": "nowall"}
    parts += [short for key, short in flags.items() if f.get(key) == "yes"]
    if f["inset"] != "none":
        parts.append(f["inset"])
    if f["doors"] == "open":
        parts.append("opendoor")
    if f.get("ceiling", "whole") != "whole":
        parts.append(f"ceil-{f['ceiling']}")
    if f.get("delivery") == "organised":
        parts.append("org")
    return "-".join(parts)


def _within(bounds: tuple[float, float], u: float) -> float:
    return float(bounds[0] + u * (bounds[1] - bounds[0]))


def family_case(seed: int, kind: Literal["cloud", "depth"], index: int, *,
                points_scale: float = 1.0, half_res: bool = False) -> Case:
    """Case ``index`` of the family's clouds or depth frames.

    It comes from ``np.random.default_rng((seed, 1 or 2, index))`` alone, so
    any case can be made on its own: ``family_case(0, "cloud", 17)``.

    Parameters
    ----------
    seed : int
    kind : "cloud" or "depth"
    index : int
    points_scale : float
        Scale the cloud's 100k-400k points (small clouds for tests).
    half_res : bool
        Render depth frames at 320x240 (``QUICK_INTRINSICS``) instead of 640x480.

    Returns
    -------
    Case
        ``family`` holds the attribute values (see :func:`family_values`).
    """
    if kind not in _FAMILY_OFFSET:
        raise InvalidInput(f"kind must be 'cloud' or 'depth', got {kind!r}")
    gen = np.random.default_rng((seed, _FAMILY_OFFSET[kind], index))
    family, within = _draw_family(kind, index, gen)
    drawn = _CLOUD_ATTRIBUTES if kind == "cloud" else _DEPTH_ATTRIBUTES
    u = {name: float(v) for (name, _, _), v in zip(drawn, within, strict=True)}
    height = {"default": None, "2.1": 2.1, "4.5": 4.5}[family["height"]]
    room = make_room(family["room"], gen, height=height, windows=int(family["windows"]),
                     doors=0 if family["doors"] == "none" else 1, furniture=family["furniture"],
                     chamfer=family["chamfer"] == "yes",
                     inset=None if family["inset"] == "none" else family["inset"])
    name = _family_name(kind, index, family)
    if kind == "cloud":
        n_points = round(_within(_POINTS[family["points"]], u["points"]) * points_scale)
        cloud, truth = sample_cloud(
            room, gen, n_points=max(n_points, 2_000), noise=_within(_NOISE_M[family["noise"]],
                                                                    u["noise"]),
            uneven=family["density"] != "even", outliers=True, pose=family["pose"],
            dense_factor=_DENSE.get(family["density"], DENSE_FACTOR_RANGE),
            ceiling=family["ceiling"], missing_walls=int(family["missing_wall"] == "yes"),
            duplicates=family["duplicates"] == "yes",
            scattered=_within(_SCATTER_RANGE, u["outliers"]) if family["outliers"] == "yes"
            else 0.0,
            bend=_within(_BEND_RANGE_M, u["bending"]) if family["bending"] == "yes" else 0.0,
            adjacent=family["doors"] == "open")
        return Case(name, "cloud", cloud, truth, room, family)
    frame, truth = render_depth(room, gen, intrinsics=QUICK_INTRINSICS if half_res
                                else KINECT_INTRINSICS, camera_family=family["camera"],
                                bend=family["bending"] == "yes",
                                adjacent=family["doors"] == "open")
    data: DepthFrame | PointCloud = organised_cloud(frame) if family["delivery"] == "organised" \
        else frame
    return Case(name, "depth", data, truth, room, family)


def _matches(family: Mapping[str, str], kind: str, index: int,
             only: Mapping[str, str | Collection[str]]) -> bool:
    """Whether a case passes the filter: every key matches one of its values."""
    have = {**family, "kind": kind, "index": str(index)}
    for key, wanted in only.items():
        values = {wanted} if isinstance(wanted, str) else {str(v) for v in wanted}
        if have.get(key) not in values:
            return False
    return True


def family_cases(seed: int = 0, n_clouds: int = 200, n_frames: int = 200, *,
                 only: Mapping[str, str | Collection[str]] | None = None,
                 points_scale: float = 1.0, half_res: bool = False) -> Iterator[Case]:
    """The randomised benchmark family: ``n_clouds`` clouds, then ``n_frames`` depth frames.

    Cases are made lazily, one at a time, each from its own seed
    (:func:`family_case`). Clouds cycle through the room kinds (period 11)
    and the poses (period 4); frames through the camera families (period 5)
    and, within each, the room kinds (multi-room plans for through_door, big
    rooms for floor_only). Every other attribute is drawn with fixed
    probabilities (:func:`family_values` lists them).

    Parameters
    ----------
    seed : int
    n_clouds, n_frames : int
    only : mapping, optional
        Keep the cases whose attributes match: ``{"pose": "tilted"}``,
        ``{"room": ["hall", "corridor"], "kind": "cloud"}``; the keys "kind"
        and "index" match those too.
    points_scale, half_res
        As in :func:`family_case`.

    Yields
    ------
    Case
    """
    plan: tuple[tuple[Literal["cloud", "depth"], int], ...] = (("cloud", n_clouds),
                                                               ("depth", n_frames))
    for kind, count in plan:
        for i in range(count):
            if only and not _matches(family_attributes(seed, kind, i), kind, i, only):
                continue
            yield family_case(seed, kind, i, points_scale=points_scale, half_res=half_res)
