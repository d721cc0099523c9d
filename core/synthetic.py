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
"""

from __future__ import annotations

import math
from dataclasses import dataclass, field
from typing import Literal, NamedTuple

import numpy as np
from numpy.typing import NDArray
from scipy.spatial.transform import Rotation

from core.camera import Intrinsics
from core.errors import InvalidInput
from core.inputs import DepthFrame, PointCloud
from core.scene import (
    LABEL_CEILING,
    LABEL_CLUTTER,
    LABEL_FLOOR,
    LABEL_OBJECT,
    LABEL_OUTLIER,
    LABEL_UNUSED,
    LABEL_WALL,
)

__all__ = [
    "KINECT_INTRINSICS",
    "QUICK_INTRINSICS",
    "Blob",
    "Box",
    "CameraPose",
    "Case",
    "Cylinder",
    "GroundTruth",
    "ObjectTruth",
    "Opening",
    "Room",
    "WallTruth",
    "axial_noise_sigma",
    "benchmark_cases",
    "make_room",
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


class ObjectTruth(NamedTuple):
    """An axis-aligned box: ``center`` and full ``size`` along x, y, z, metres."""

    center: Vec3
    size: Vec3
    kind: ObjectKind


@dataclass(frozen=True, slots=True)
class Box:
    """A furniture box (``kind="box"``) or an item on a table (``kind="item"``).

    ``lo``/``hi`` are its corners in the world frame, metres.
    """

    lo: Vec3
    hi: Vec3
    kind: Literal["box", "item"] = "box"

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


def _walls_from_footprint(footprint: tuple[Vec2, ...]) -> tuple[WallTruth, ...]:
    walls = []
    n = len(footprint)
    for i in range(n):
        (x0, y0), (x1, y1) = footprint[i], footprint[(i + 1) % n]
        # CCW polygon: the interior is on the left of each edge.
        if y0 == y1:
            walls.append(WallTruth("y", y0, 1 if x1 > x0 else -1, min(x0, x1), max(x0, x1)))
        else:
            walls.append(WallTruth("x", x0, -1 if y1 > y0 else 1, min(y0, y1), max(y0, y1)))
    return tuple(walls)


@dataclass(frozen=True, slots=True)
class Room:
    """Room geometry in the generator's world frame (z up, floor at z = 0).

    Parameters
    ----------
    kind : str
        "rectangular", "l_shaped", "alcove" or anything else for hand-made rooms.
    footprint : tuple of (x, y), metres
        Counter-clockwise, rectilinear polygon; wall ``i`` runs from corner
        ``i`` to corner ``i + 1``.
    height : float
        Floor-to-ceiling height, m.
    openings, boxes, cylinders, blobs : tuples
        Windows/doors, furniture and items, round clutter.
    """

    kind: str
    footprint: tuple[Vec2, ...]
    height: float
    openings: tuple[Opening, ...] = ()
    boxes: tuple[Box, ...] = ()
    cylinders: tuple[Cylinder, ...] = ()
    blobs: tuple[Blob, ...] = ()
    walls: tuple[WallTruth, ...] = field(init=False)

    def __post_init__(self) -> None:
        fp = tuple((float(x), float(y)) for x, y in self.footprint)
        if len(fp) < 4:
            raise InvalidInput(f"a footprint needs >= 4 corners, got {len(fp)}")
        for i in range(len(fp)):
            (x0, y0), (x1, y1) = fp[i], fp[(i + 1) % len(fp)]
            if (x0 == x1) == (y0 == y1):
                raise InvalidInput(
                    f"footprint edge {i} is not axis-parallel: {fp[i]} to {fp[(i + 1) % len(fp)]}"
                )
        if _signed_area(np.asarray(fp)) <= 0:
            raise InvalidInput("footprint must be counter-clockwise")
        if not self.height > 0:
            raise InvalidInput(f"room height must be > 0 m, got {self.height}")
        object.__setattr__(self, "footprint", fp)
        object.__setattr__(self, "walls", _walls_from_footprint(fp))

    @property
    def objects(self) -> tuple[ObjectTruth, ...]:
        """Every object's bounding box in the world frame: boxes, cylinders, blobs."""
        out: list[ObjectTruth] = []
        for b in self.boxes:
            lo, hi = np.asarray(b.lo), np.asarray(b.hi)
            out.append(ObjectTruth(_vec3((lo + hi) / 2), _vec3(hi - lo), b.kind))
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
        Walls with at least ``VISIBLE_WALL_AREA_M2`` observed (every wall for
        a whole-room cloud).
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
    """One benchmark input with its truth."""

    name: str
    kind: Literal["cloud", "depth"]
    data: PointCloud | DepthFrame
    truth: GroundTruth
    room: Room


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
        raise InvalidInput(
            f"unknown room kind {kind!r}; known kinds: rectangular, l_shaped, alcove"
        )
    poly = np.asarray(pts, dtype=np.float64)
    for _ in range(int(gen.integers(4))):  # a quarter turn keeps the polygon rectilinear and CCW
        poly = np.stack([-poly[:, 1], poly[:, 0]], axis=1)
    centre = (poly.min(axis=0) + poly.max(axis=0)) / 2
    return poly - centre + gen.uniform(-1.0, 1.0, 2)


def _place_openings(walls: tuple[WallTruth, ...], height: float, gen: np.random.Generator,
                    n_windows: int, n_doors: int) -> tuple[Opening, ...]:
    lengths = np.array([w.end - w.start for w in walls])
    taken: dict[int, list[tuple[float, float]]] = {i: [] for i in range(len(walls))}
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
) -> Room:
    """Make a furnished room in the world frame (z up, floor at z = 0).

    Parameters
    ----------
    kind : {"rectangular", "l_shaped", "alcove"}
    rng : numpy Generator, int or None
        Seed or generator of every random choice.
    width, depth : float, optional
        Size of the main rectangle, m (random when None).
    height : float, optional
        Floor-to-ceiling height, m (uniform in 2.4-3.2 when None).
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

    Returns
    -------
    Room
    """
    gen = _generator(rng)
    poly = _footprint(kind, gen, width, depth)
    h = float(height if height is not None else gen.uniform(2.4, 3.2))
    footprint = tuple((float(x), float(y)) for x, y in poly)
    walls = _walls_from_footprint(footprint)
    n_windows = int(gen.integers(1, 3)) if windows is None else windows
    n_doors = int(gen.integers(0, 2)) if doors is None else doors
    openings = _place_openings(walls, h, gen, n_windows, n_doors)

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
            on_top: list[tuple[FloatArray, FloatArray]] = []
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
                    boxes.append(Box((lo[0], lo[1], top), (hi[0], hi[1], top + item_h), "item"))
                    break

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
        boxes=tuple(Box(_vec3(clean(b.lo)), _vec3(clean(b.hi)), b.kind) for b in boxes),
        cylinders=tuple(
            Cylinder((float(c.center[0]), float(c.center[1])), float(c.radius), c.bottom,
                     float(c.top))
            for c in cylinders
        ),
        blobs=tuple(Blob(_vec3(clean(s.center)), _vec3(clean(s.radii))) for s in blobs),
    )


# --------------------------------------------------------------------------- shared geometry


class _Geometry:
    """Arrays of a room for vectorised tests, and the element numbering of the truth."""

    def __init__(self, room: Room) -> None:
        self.room = room
        self.poly = np.asarray(room.footprint, dtype=np.float64)
        self.height = room.height
        self.walls = room.walls
        self.n_walls = len(room.walls)
        self.openings = [[o for o in room.openings if o.wall == i] for i in range(self.n_walls)]
        self.box_lo = np.array([b.lo for b in room.boxes], dtype=np.float64).reshape(-1, 3)
        self.box_hi = np.array([b.hi for b in room.boxes], dtype=np.float64).reshape(-1, 3)
        self.box_label = [LABEL_OBJECT for _ in room.boxes]
        self.first_box = 2 + self.n_walls
        self.first_cylinder = self.first_box + len(room.boxes)
        self.first_blob = self.first_cylinder + len(room.cylinders)

    def free(self, q: FloatArray) -> BoolArray:
        """Whether points (M, 3) lie in the room's free space (inside, outside every solid)."""
        x, y, z = q[:, 0], q[:, 1], q[:, 2]
        ok = (z > 0) & (z < self.height) & _inside_polygon(x, y, self.poly)
        for lo, hi in zip(self.box_lo, self.box_hi, strict=True):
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
           visible: tuple[int, ...]) -> GroundTruth:
    """Ground truth whose aligned frame is the world frame shifted by ``shift`` (3,), m."""
    walls = tuple(
        WallTruth(w.axis, w.offset + float(shift[w.axis_index]), w.inward,
                  w.start + float(shift[1 - w.axis_index]), w.end + float(shift[1 - w.axis_index]))
        for w in room.walls
    )
    footprint = tuple((x + float(shift[0]), y + float(shift[1])) for x, y in room.footprint)
    objects = tuple(
        ObjectTruth(_vec3(np.asarray(o.center) + shift), o.size, o.kind) for o in room.objects
    )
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
    for i, w in enumerate(room.walls):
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
                            geom.first_box + j, -1)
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


def _sample_surfaces(geom: _Geometry, patches: list[_Planar], density: float,
                     regions: list[_Region], gen: np.random.Generator
                     ) -> tuple[FloatArray, NDArray[np.uint8], NDArray[np.int32]]:
    """Visible surface samples at ``density`` per m^2, denser by each region's factor."""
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

    pts, normals, labels, elements, walls = chunks.concat()
    keep = geom.free(pts + _PROBE_M * normals)
    for i, w in enumerate(geom.walls):
        on = np.flatnonzero(walls == i)
        s = pts[on, 1 - w.axis_index]
        keep[on[geom.in_opening(i, s, pts[on, 2])]] = False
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


def sample_cloud(
    room: Room,
    rng: RngLike = None,
    n_points: int = 200_000,
    noise: float = 0.005,
    uneven: bool = True,
    outliers: bool = True,
    pose: bool = True,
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
    pose : bool
        Apply a uniformly random rotation and a translation (up to 5 m per
        axis); otherwise the input frame is the world frame.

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
    gen = _generator(rng)
    geom = _Geometry(room)
    patches = _planar_patches(geom)
    has_windows = any(o.kind == "window" for o in room.openings)
    n_out = round(gen.uniform(0.005, 0.02) * n_points) if outliers and has_windows else 0
    n_surface = n_points - n_out

    # Pilot: a sparse uniform sample sets the density and seeds the dense regions.
    nominal = sum(float(np.prod(np.subtract(p.hi, p.lo))) for p in patches)
    pilot_density = 20_000.0 / nominal
    pilot, _, _ = _sample_surfaces(geom, patches, pilot_density, [], gen)
    regions: list[_Region] = []
    weight = np.ones(len(pilot))
    if uneven:
        for _ in range(int(gen.integers(2, 5))):
            centre = pilot[int(gen.integers(len(pilot)))]
            half = gen.uniform(0.25, 0.6)
            factor = gen.uniform(*DENSE_FACTOR_RANGE)
            regions.append((centre - half, centre + half, factor))
            inside = np.all(np.abs(pilot - centre) <= half, axis=1)
            weight += (factor - 1) * inside
    density = pilot_density * n_surface / weight.sum() * 1.05
    for _ in range(8):
        pts, labels, elements = _sample_surfaces(geom, patches, density, regions, gen)
        if len(pts) >= n_surface:
            break
        density *= 1.1 * n_surface / max(len(pts), 1)
    else:  # pragma: no cover - the density estimate is never this far off
        raise RuntimeError("could not reach the requested number of points")
    pick = np.sort(gen.choice(len(pts), n_surface, replace=False))
    pts, labels, elements = pts[pick], labels[pick], elements[pick]

    out_pts = _sample_outliers(geom, n_out, gen)
    pts_world = np.concatenate([pts, out_pts])
    labels = np.concatenate([labels, np.full(len(out_pts), LABEL_OUTLIER, np.uint8)])
    elements = np.concatenate([elements, np.full(len(out_pts), -1, np.int32)])
    if noise > 0:
        pts_world = pts_world + gen.normal(0.0, noise, pts_world.shape)
    order = gen.permutation(len(pts_world))
    pts_world, labels, elements = pts_world[order], labels[order], elements[order]

    if pose:
        input_from_world, translation = _random_pose(gen)
    else:
        input_from_world, translation = np.eye(3), np.zeros(3)
    points_input = pts_world @ input_from_world.T + translation
    aligned_from_input = input_from_world.T
    # aligned = R p_input = p_world + R t: the truth's positions shift by R t.
    shift = aligned_from_input @ translation
    truth = _truth(room, aligned_from_input, shift, labels, elements,
                   tuple(range(len(room.walls))))
    return PointCloud(points_input, source=f"synthetic {room.kind} cloud"), truth


# --------------------------------------------------------------------------- depth frames


class _Backdrop(NamedTuple):
    """An outside surface seen through an opening: plane p[axis] == offset."""

    axis: int
    offset: float
    start: float
    end: float


def _make_backdrops(room: Room, gen: np.random.Generator) -> list[_Backdrop]:
    out = []
    for o in room.openings:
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
                offer(t, hit & ~inside, LABEL_OUTLIER, -1)
        for i, w in enumerate(geom.walls):
            a, b = w.axis_index, 1 - w.axis_index
            t = (w.offset - origin[a]) / d[:, a]
            ps = origin[b] + t * d[:, b]
            pz = origin[2] + t * d[:, 2]
            hit = (t > 0) & (ps >= w.start) & (ps <= w.end) & (pz >= 0) & (pz <= h)
            hit &= ~geom.in_opening(i, ps, pz)
            front = d[:, a] * w.inward < 0  # travelling against inward: the room side
            offer(t, hit & front, LABEL_WALL, 2 + i)
            offer(t, hit & ~front, LABEL_OUTLIER, -1)  # a wall's outer face, through an opening
        inv = 1.0 / d
        for j, (lo, hi) in enumerate(zip(geom.box_lo, geom.box_hi, strict=True)):
            t1 = (lo - origin) * inv
            t2 = (hi - origin) * inv
            t_near = np.minimum(t1, t2).max(axis=1)
            t_far = np.maximum(t1, t2).min(axis=1)
            offer(t_near, t_near <= t_far, geom.box_label[j], geom.first_box + j)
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
            hit &= pz <= h + 1.0
            idx = np.flatnonzero(hit)
            p = origin + t[idx, None] * d[idx]
            hit[idx] = ~_inside_polygon(p[:, 0], p[:, 1], geom.poly)
            offer(t, hit, LABEL_OUTLIER, -1)
    return t_best, label, element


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
                   gen: np.random.Generator) -> CameraPose:
    """A camera inside the room that sees floor, walls and mostly valid range."""
    h, w = _image_size(intrinsics)
    rays = _pixel_rays(intrinsics, h, w, stride=max(h // 30, 1)).reshape(-1, 3)
    lo, hi = geom.poly.min(axis=0), geom.poly.max(axis=0)
    objects = [(np.asarray(o.center[:2]) - np.asarray(o.size[:2]) / 2,
                np.asarray(o.center[:2]) + np.asarray(o.size[:2]) / 2) for o in geom.room.objects]
    best: tuple[float, CameraPose] | None = None
    for _ in range(400):
        xy = gen.uniform(lo, hi)
        if not _rect_inside(xy, xy, geom.poly, 0.5) or _overlaps(xy, xy, objects, 0.4):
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
        raise InvalidInput("no free camera position in this room")
    return best[1]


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
    backdrops = _make_backdrops(room, gen)
    pose = camera or _random_camera(geom, backdrops, intr, gen)
    world_from_cam = pose.world_from_cam()
    origin = np.asarray(pose.position, dtype=np.float64)
    rays_cam = _pixel_rays(intr, h, w).reshape(-1, 3)
    rays_world = rays_cam @ world_from_cam.T
    t, label, element = _raycast(geom, backdrops, origin, rays_world)

    depth_true = t.reshape(h, w)
    finite = np.isfinite(depth_true)
    z = np.where(finite, depth_true, 0.0)
    keep = finite.copy()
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
