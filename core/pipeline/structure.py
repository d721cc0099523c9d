"""Step 10 of METHOD.md: floor, ceiling, walls and the rectilinear footprint.

Structure is rebuilt as ideal planes (thesis 3.6, 4.2.1). Walls are the
tall vertical planes that bound the free space: a tall plane with another
tall parallel plane behind it (a wardrobe front before its wall) is not a
wall, and points scattered beyond a wall (window reflections, views through
openings; thesis 4.4) neither move it nor make it less of a wall.
"""

from __future__ import annotations

import itertools
import logging
from collections.abc import Callable
from dataclasses import dataclass, replace
from typing import Literal

import numpy as np
from numpy.typing import NDArray
from scipy import ndimage

from manhattan_mesh.core.errors import ReconstructionFailed
from manhattan_mesh.core.params import Parameters
from manhattan_mesh.core.pipeline.planes import PlaneHypothesis, offset_modes, refine_offset

log = logging.getLogger(__name__)

#: What an unobserved floor's height was inferred from (``core.scene.Floor``).
FloorInference = Literal["walls", "objects", "samples"]

#: Least fraction of all sample area allowed below a floor (or above a
#: ceiling) before it is not the floor: the floor is below almost everything.
MAX_BEYOND_FRACTION = 0.05
#: The walls reach the ceiling: their highest top lies within this of it, m.
CEILING_WALL_GAP = 0.25
#: A wall candidate with more area behind its observed parts than this
#: fraction of its own does not bound the free space.
MAX_BEYOND_RATIO = 0.25
#: How far past a nearer wall's end a ray may pass and still be "through" it, m.
SEEN_THROUGH_MARGIN = 0.3
#: A perpendicular wall this close to a wall's end makes a corner, m.
CORNER_TOLERANCE = 0.3
#: Walls close a side of the footprint when they cover this much of it, within
#: this distance of the floor evidence's edge, m.
CLOSING_COVERAGE = 0.8
CLOSE_MARGIN = 0.5
#: Bin and least gap of a wall's observed stretches, m.
SEGMENT_BIN = 0.05
SEGMENT_GAP = 0.3
MIN_SEGMENT = 0.25
#: Bin of the occlusion test behind a wall (along it, and height), m.
OCCLUSION_BIN = 0.1
#: A wall that stops short of the room's top has less floor than this behind
#: it, m^2 (more, and it is a tall cabinet in the room).
MAX_FLOOR_BEHIND = 0.2
#: Doors are lower than this, m: below it a wall's gaps are openings.
DOOR_HEIGHT = 1.9
#: Least wall width, m; a wall narrower than the second (the side of an
#: inset, a pillar) must reach the top of the room, within the third, m.
MIN_WALL_WIDTH = 0.3
MIN_FREE_WALL_WIDTH = 1.0
TOP_REACH = 0.2
#: Least observed vertical extent of a wall, m.
MIN_WALL_VISIBLE_HEIGHT = 0.3
#: A wall cut by the top of a depth frame's view must still rise this much
#: above the floor (more than any counter or table), m; one cut at the side
#: must be this wide, m; "at the cut" means within this band of its extent, m.
MIN_CLIPPED_WALL_RISE = 0.6
MIN_CLIPPED_WIDTH = 0.15
CLIP_BAND = 0.1
#: ... and a wall cut at the top must be this wide (a cut-off box is not), m.
MIN_CLIPPED_WALL_WIDTH = 1.0
#: Grid lines of the footprint closer than this are merged, m.
MIN_CELL = 0.15
#: Two parallel walls facing away from each other this far apart are the two
#: faces of one partition, m.
MIN_SLAB = 0.03
MAX_SLAB = 0.4
#: Least evidence coverage of a footprint cell for it to be inside the room;
#: of a scan's cell beyond a gap in its nearest wall.
MIN_CELL_COVERAGE = 0.15
GAP_CELL_COVERAGE = 0.5
#: Half the widest gap in the floor evidence (floor hidden by furniture) that
#: the footprint closes, m.
OCCLUSION_CLOSING = 0.3
#: Raster cell for a wall's observed fraction, m.
WALL_RASTER = 0.1
#: How far from a wall, and how high above the floor, the floor and things
#: that tell its room side are looked for, m.
INWARD_BAND = 0.3
INWARD_HEIGHT = 0.25
#: ... and, when nothing lies at its foot, how far things beside it are looked for, m.
INWARD_BULK = 1.0
#: The room side is clear when it holds this many times the other side's
#: evidence, and at least this much, m^2.
CLEAR_SIDE_RATIO = 3.0
CLEAR_SIDE_AREA = 0.02
#: A plane behind a wall candidate, facing the same way, shadows it (it is the
#: front of something standing against that plane) when at most this far, m.
SHADOW_DEPTH = 1.2
#: A fused map's plane faces the side its samples were seen from when this
#: share of their weight (among those whose sightline is known and crosses
#: the plane at more than ``SIGHT_MIN_COSINE``) was seen from that side.
SIGHT_SHARE = 0.8
SIGHT_MIN_COSINE = 0.1
#: A gap between two pieces of one wall a fused map's cameras saw through at
#: most this wide is a door or a window, m: what lies beyond is not the room.
DOOR_MAX_WIDTH = 1.2
#: A fused map's plane may go on above what was seen of it when no view saw
#: the space before it there: the share of free cells in the probe (heights
#: above its top, depths before it, m) at most.
UNSEEN_ABOVE_HEIGHTS = (0.15, 0.25, 0.35)
UNSEEN_ABOVE_DEPTHS = (0.15, 0.25, 0.35)
UNSEEN_ABOVE_SHARE = 0.05


@dataclass(frozen=True, slots=True)
class WallLine:
    """A wall candidate that bounds the free space: ``aligned[axis] == offset``."""

    axis: int
    offset: float
    inward: int
    span: tuple[float, float]
    tolerance: float
    segments: tuple[tuple[float, float], ...] = ()  # observed stretches along it, m
    heights: tuple[float, float] = (0.0, 0.0)  # aligned z its samples span (2-98 %), m
    #: Where it was seen below door height: a door's gap shows here, not in
    #: ``segments`` (the wall above the door closes it there), m.
    low_segments: tuple[tuple[float, float], ...] | None = None

    @property
    def solid(self) -> tuple[tuple[float, float], ...]:
        """Where one cannot walk through it: its stretches seen below door height."""
        if self.low_segments is not None:
            return self.low_segments
        return self.segments or (self.span,)

    def blocks(self, along: NDArray[np.float64]) -> NDArray[np.bool_]:
        """Whether coordinates along the wall fall where it was seen below door height."""
        hit = np.zeros(along.shape, dtype=bool)
        for a, b in self.solid:
            hit |= (along >= a) & (along <= b)
        return hit

    def covers(self, along: NDArray[np.float64]) -> NDArray[np.bool_]:
        """Whether coordinates along the wall fall on one of its observed stretches."""
        hit = np.zeros(along.shape, dtype=bool)
        for a, b in self.segments or (self.span,):
            hit |= (along >= a) & (along <= b)
        return hit


@dataclass(frozen=True, slots=True)
class Footprint:
    """The room's floor polygon and the cell grid it was built from."""

    polygon: tuple[tuple[float, float], ...]  # CCW, aligned (x, y), m
    xs: NDArray[np.float64]
    ys: NDArray[np.float64]
    inside: NDArray[np.bool_]  # (len(xs) - 1, len(ys) - 1)
    #: Inside cells that are openings between rooms: a partition's door.
    opening: NDArray[np.bool_] | None = None

    def contains(self, xy: NDArray[np.float64], margin: float = 0.0) -> NDArray[np.bool_]:
        """Whether aligned (x, y) points lie inside, grown by ``margin`` m. (K, 2) -> (K,).

        A point is inside when one of the corners of its ``margin`` square is:
        four lookups in the cell raster, padded with outside cells so that no
        index needs a bounds check.
        """
        padded = np.pad(self.inside, 1).ravel()
        width = self.inside.shape[1] + 2
        shifts = (-margin, margin) if margin else (0.0,)
        # searchsorted - 1 is the cell, -1 and len - 1 are outside: +1 lands in the padding.
        cols = [_count_below(self.xs, xy[:, 0] + d) * width for d in shifts]
        rows = [_count_below(self.ys, xy[:, 1] + d) for d in shifts]
        result = np.zeros(len(xy), dtype=bool)
        for i in cols:
            for j in rows:
                result |= padded[i + j]
        return result

    @property
    def area(self) -> float:
        return polygon_area(self.polygon)


#: Up to this many edges, counting comparisons beats a binary search per value.
FEW_EDGES = 64


def _count_below(edges: NDArray[np.float64], values: NDArray[np.float64]) -> NDArray[np.intp]:
    """``np.searchsorted(edges, values)`` (how many edges lie below each value).

    A room's grid has a few dozen edges at most; one comparison pass per edge
    is branch-free and several times faster than a binary search per value
    for hundreds of thousands of values.
    """
    if len(edges) > FEW_EDGES:
        return np.searchsorted(edges, values)
    count = np.zeros(len(values), dtype=np.intp)
    for edge in edges:
        count += edge < values
    return count


def polygon_area(polygon: tuple[tuple[float, float], ...]) -> float:
    """Signed area (positive when counter-clockwise), m^2."""
    p = np.asarray(polygon, dtype=np.float64)
    x, y = p[:, 0], p[:, 1]
    return float(0.5 * (x @ np.roll(y, -1) - y @ np.roll(x, -1)))


def find_floor(
    planes_z: list[PlaneHypothesis],
    z: NDArray[np.float64],
    weights: NDArray[np.float64],
    params: Parameters,
) -> PlaneHypothesis | None:
    """The floor: the lowest large horizontal plane with almost nothing below it.

    Parameters
    ----------
    planes_z : hypothesis planes along aligned z
    z : (M,) float64, aligned z of the samples, m

    Returns
    -------
    PlaneHypothesis or None
        None when no such plane was seen (a depth frame that looks at
        cabinets from close by): :func:`infer_floor` then bounds it.
    """
    total = max(float(weights.sum()), 1e-12)
    for plane in planes_z:
        if plane.support < params.min_plane_area:
            continue
        below = float(weights[z < plane.offset - params.outlier_margin].sum()) / total
        if below <= MAX_BEYOND_FRACTION:
            return plane
    return None


#: The lowest samples: this percentile of their heights, and the band above it, m.
LOWEST_PERCENTILE = 0.1
LOWEST_BAND = 0.03


def infer_floor(
    z: NDArray[np.float64],
    on_walls: NDArray[np.bool_],
    at_border: NDArray[np.bool_],
    z_all: NDArray[np.float64] | None = None,
) -> tuple[float, FloorInference]:
    """Height of a floor that was not seen, and what it rests on.

    Everything stands on the floor, so it lies at or below the lowest thing
    seen: that height is returned. Its source says how good a bound it is:
    ``"walls"`` when the lowest samples are the bottoms of walls,
    ``"objects"`` when they are the bottoms of things standing in the room
    (their feet, a cabinet's plinth), ``"samples"`` when they were cut by the
    border of the view (the floor is lower still, by an unknown amount).

    Parameters
    ----------
    z : (M,) float64, aligned z of the samples, m
    on_walls, at_border : (M,) bool: samples on a wall plane; at the view's border
    z_all : (K,) float64, aligned z of every valid sample, optional: the floor
        lies below them all (the samples above may be a subset)
    """
    height = float(np.percentile(z, LOWEST_PERCENTILE))
    if z_all is not None and len(z_all):
        height = min(height, float(np.percentile(z_all, LOWEST_PERCENTILE)))
    lowest = z <= height + LOWEST_BAND
    if float(np.mean(at_border[lowest])) > 0.25:
        return height, "samples"
    if float(np.mean(on_walls[lowest])) >= 0.5:
        return height, "walls"
    return height, "objects"


def find_ceiling(
    planes_z: list[PlaneHypothesis],
    z: NDArray[np.float64],
    weights: NDArray[np.float64],
    floor_z: float,
    wall_top: float | None,
    params: Parameters,
) -> PlaneHypothesis | None:
    """The ceiling: a horizontal plane above all the structure, seen in patches.

    The highest horizontal plane at least ``min_room_height`` above the floor
    with (almost) nothing above it. When walls were found they must reach
    it (their tops within ``CEILING_WALL_GAP`` of it, none far above): then
    patches of any size will do, for ceilings are often scanned only in
    parts. Without walls, it must be a large plane (``min_plane_area``).

    Parameters
    ----------
    wall_top : float or None, aligned z of the highest wall top, m
    """
    total = max(float(weights.sum()), 1e-12)
    for plane in reversed(planes_z):
        if plane.offset - floor_z < params.min_room_height:
            return None
        if wall_top is not None and wall_top > plane.offset + CEILING_WALL_GAP:
            # Walls rise above it (and above every lower plane): a wardrobe's
            # top, a bulkhead, but not the ceiling.
            return None
        reached = wall_top is not None and plane.offset <= wall_top + CEILING_WALL_GAP
        if plane.support < (0.0 if reached else params.min_plane_area):
            continue
        above = float(weights[z > plane.offset + params.outlier_margin].sum()) / total
        if above <= MAX_BEYOND_FRACTION:
            return plane
    return None


def _segments(along: NDArray[np.float64]) -> tuple[tuple[float, float], ...]:
    """Stretches of a wall where it was observed: occupied bins, gaps below
    ``SEGMENT_GAP`` closed (a real gap is an alcove mouth or a passage).

    Parameters
    ----------
    along : (K,) float64, m: the wall samples' coordinate along the wall
    """
    origin = float(along.min())
    bins = np.unique(np.floor((along - origin) / SEGMENT_BIN).astype(np.int64))
    breaks = np.flatnonzero(np.diff(bins) * SEGMENT_BIN > SEGMENT_GAP)
    starts = np.r_[bins[0], bins[breaks + 1]]
    ends = np.r_[bins[breaks], bins[-1]] + 1
    segments = [
        (origin + float(a) * SEGMENT_BIN, origin + float(b) * SEGMENT_BIN)
        for a, b in zip(starts, ends, strict=True)
    ]
    # Slivers (a few stray samples in an opening) are not stretches of wall.
    solid = [seg for seg in segments if seg[1] - seg[0] >= MIN_SEGMENT]
    return tuple(solid or [max(segments, key=lambda seg: seg[1] - seg[0])])


#: Bins along a wall for its height profile, m.
PROFILE_BIN = 0.1


def _split_low_ends(
    along: NDArray[np.float64], z: NDArray[np.float64], a: float, b: float, floor_z: float
) -> list[tuple[float, float]]:
    """A stretch ``[a, b]`` of a plane, its low ends split off.

    A cabinet's side flush with a wall's plane continues the wall's stretch
    at cabinet height. Where the stretch's height drops in one step, at an
    end, from the wall's (at least 0.8 of its tallest) to under half of it
    for ``MIN_SEGMENT`` or more, the low end is a piece of its own, judged on
    its own. A wall cut gradually by a camera's field of view is not split.

    Parameters
    ----------
    along, z : (K,) float64, aligned: the plane's samples' coordinate along it and height, m
    """
    inside = (along >= a) & (along <= b)
    n_bins = max(1, int(np.ceil((b - a) / PROFILE_BIN)))
    index = np.clip(((along[inside] - a) / PROFILE_BIN).astype(np.int64), 0, n_bins - 1)
    top = np.full(n_bins, np.nan)
    np.fmax.at(top, index, z[inside] - floor_z)
    height = float(np.nanmax(top))
    low = top < 0.5 * height  # NaN (no samples) is neither low nor tall
    tall = top >= 0.8 * height
    least = int(np.ceil(MIN_SEGMENT / PROFILE_BIN))
    pieces = [(a, b)]
    # Leading low bins, then a tall one.
    run = int(np.argmin(low)) if not low.all() else n_bins
    if least <= run < n_bins and tall[run]:
        cut = a + run * PROFILE_BIN
        pieces = [(a, cut), (cut, b)]
    run_end = int(np.argmin(low[::-1])) if not low.all() else n_bins
    if least <= run_end < n_bins and tall[n_bins - 1 - run_end]:
        cut = a + (n_bins - run_end) * PROFILE_BIN
        last_a = pieces[-1][0]
        if cut > last_a:
            pieces[-1:] = [(last_a, cut), (cut, b)]
    return pieces


def _behind_observed(
    wall_tz: NDArray[np.float64], beyond_tz: NDArray[np.float64], beyond_w: NDArray[np.float64]
) -> float:
    """Area of the samples beyond a wall whose (along, height) bin the wall occupies.

    Parameters
    ----------
    wall_tz, beyond_tz : (K, 2) float64, aligned (coordinate along the wall, z), m
    beyond_w : (K,) float64, m^2
    """
    if len(beyond_tz) == 0 or len(wall_tz) == 0:
        return 0.0
    origin = np.minimum(wall_tz.min(axis=0), beyond_tz.min(axis=0))
    wall_bins = np.floor((wall_tz - origin) / OCCLUSION_BIN).astype(np.int64)
    beyond_bins = np.floor((beyond_tz - origin) / OCCLUSION_BIN).astype(np.int64)
    width = int(max(wall_bins[:, 1].max(), beyond_bins[:, 1].max())) + 3
    occupied = np.unique(wall_bins[:, 0] * width + wall_bins[:, 1])
    # Erode along the wall by one bin: what stands at the edge of an opening
    # (an alcove's side wall) is not behind the wall.
    interior = occupied[np.isin(occupied - width, occupied) & np.isin(occupied + width, occupied)]
    hit = np.isin(beyond_bins[:, 0] * width + beyond_bins[:, 1], interior)
    return float(beyond_w[hit].sum())


def _end_margin(end: float, axis: int, lines: list[WallLine]) -> float:
    """How far past a stretch's end a ray still counts as through the wall.

    ``SEEN_THROUGH_MARGIN`` past a free end (a window or a glass door may
    continue the wall unseen); zero at a corner, where a perpendicular wall
    starts and the room really goes on (an inner corner of an L, an alcove).
    """
    corner = any(w.axis != axis and abs(w.offset - end) <= CORNER_TOLERANCE for w in lines)
    return 0.0 if corner else SEEN_THROUGH_MARGIN


def seen_through(
    xy: NDArray[np.float64],
    near: WallLine,
    lines: list[WallLine],
    viewpoint: tuple[float, float],
) -> NDArray[np.bool_]:
    """Which aligned (x, y) points a camera at ``viewpoint`` saw through ``near``.

    A point is seen through a wall when it lies beyond the wall's plane and
    the ray to it crosses that plane where the wall was observed (or just past
    a free end of an observed stretch): it is outside, seen through an opening
    (thesis 4.4's windows).

    Parameters
    ----------
    xy : (K, 2) float64, aligned (x, y), m
    """
    axis = near.axis
    depth_near = (near.offset - viewpoint[axis]) * -near.inward
    depth = (xy[:, axis] - viewpoint[axis]) * -near.inward
    beyond = depth > depth_near + 2 * near.tolerance
    if depth_near <= 0:
        return np.zeros(len(xy), dtype=bool)
    t_view = viewpoint[1 - axis]
    with np.errstate(divide="ignore", invalid="ignore"):
        crossing = t_view + (xy[:, 1 - axis] - t_view) * depth_near / depth
    # The stretches of one plane may have been judged as separate lines (an
    # alcove's mouth between them): they are one wall here.
    segments = tuple(sorted(
        s for w in [near, *(w for w in lines if w is not near)]
        if w is near or (w.axis == axis and w.inward == near.inward
                         and abs(w.offset - near.offset) <= near.tolerance + w.tolerance)
        for s in (w.segments or (w.span,))
    )) or near.segments or (near.span,)
    margins = [[_end_margin(a, axis, lines), _end_margin(b, axis, lines)] for a, b in segments]
    # A gap between two stretches with a corner at either side is an alcove
    # mouth (its other side wall may be hidden): no margin on either side.
    for k in range(len(segments) - 1):
        if margins[k][1] == 0.0 or margins[k + 1][0] == 0.0:
            margins[k][1] = margins[k + 1][0] = 0.0
    through = np.zeros(len(xy), dtype=bool)
    for (a, b), (m_a, m_b) in zip(segments, margins, strict=True):
        through |= (crossing >= a - m_a) & (crossing <= b + m_b)
    return beyond & through


def _floor_continues(
    near: WallLine,
    far: WallLine,
    floor_xy: NDArray[np.float64],
    viewpoint: tuple[float, float],
    lines: list[WallLine],
) -> bool:
    """Whether the floor seen through ``near``'s opening reaches toward ``far``.

    A plane seen through a door is a wall of the next room when the floor
    runs on through the door (a window shows no floor at floor height).
    ``floor_xy`` are the aligned (x, y) of the floor samples.
    """
    through = seen_through(floor_xy, near, lines, viewpoint)
    if not through.any():
        return False
    depth_near = abs(near.offset - viewpoint[near.axis])
    depth_far = abs(far.offset - viewpoint[near.axis])
    reach = np.abs(floor_xy[through, near.axis] - viewpoint[near.axis])
    # The floor beyond the opening covers a good part of the way to the far plane.
    return bool(float(np.percentile(reach, 90)) >= depth_near + 0.4 * (depth_far - depth_near))


def _drop_seen_through(
    candidates: list[WallLine],
    along: list[NDArray[np.float64]],
    viewpoint: tuple[float, float],
    floor_xy: NDArray[np.float64],
) -> list[WallLine]:
    """Drop planes a depth camera saw through a window of a nearer wall.

    ``along[i]`` holds the coordinates along candidate ``i`` of its samples. A
    plane seen through an opening with the floor running on through it is the
    wall of a second room (a door, a passage) and stays.
    """
    kept: list[WallLine] = []
    for far, far_along in zip(candidates, along, strict=True):
        samples = np.zeros((len(far_along), 2))
        samples[:, far.axis] = far.offset
        samples[:, 1 - far.axis] = far_along
        nearer = [
            near for near in candidates
            if near is not far and near.axis == far.axis and near.inward == far.inward
            and seen_through(samples, near, candidates, viewpoint).mean() >= 0.5
        ]
        if nearer and not any(
            _floor_continues(near, far, floor_xy, viewpoint, candidates) for near in nearer
        ):
            log.debug("plane %s=%.3f: seen through a window of a nearer wall", "xy"[far.axis],
                      far.offset)
        else:
            kept.append(far)
    return kept


def _inward_by_evidence(
    aligned: NDArray[np.float64],
    normals_aligned: NDArray[np.float64],
    weights: NDArray[np.float64],
    axis: int,
    offset: float,
    tolerance: float,
    segments: tuple[tuple[float, float], ...],
    floor_z: float,
    top_z: float,
    usable: NDArray[np.bool_],
) -> tuple[int, bool, bool]:
    """Which side of a wall is the room, from what lies close to it on each side.

    The room side holds floor within ``INWARD_BAND`` of the wall; the other
    side holds nothing (outside), or only the wall's own other face (a
    partition: the slab between its faces is solid), and then the next room.
    Where no floor was seen beside it, the feet of things (less than
    ``INWARD_HEIGHT`` above the floor), then anything within
    ``INWARD_BULK``, decide. Samples facing along the wall's axis (its faces,
    parallel faces) are not counted, nor scattered samples.

    Returns
    -------
    inward : +1 or -1
    clear : bool: floor was seen beside it, on one side ``CLEAR_SIDE_RATIO``
        times as much as on the other
    anything : bool: anything at all was found on either side
    """
    d = aligned[:, axis] - offset
    t = aligned[:, 1 - axis]
    z = aligned[:, 2]
    on = np.zeros(len(t), dtype=bool)
    for a, b in segments:
        on |= (t >= a) & (t <= b)
    near = usable & on & (np.abs(d) > 2 * tolerance)
    band = near & (np.abs(d) <= 2 * tolerance + INWARD_BAND)
    across = np.abs(normals_aligned[:, axis]) < np.cos(np.radians(45.0))
    tests = (
        # The floor tells: the top and the sides of a cabinet against a wall
        # lie on the far side of its front, the floor on its near side. Floor
        # samples in the corner count though their normals bend toward the
        # wall (not planar by curvature): nothing else lies at floor height.
        on & (np.abs(d) > 2 * tolerance) & (np.abs(d) <= 2 * tolerance + INWARD_BAND)
        & (np.abs(z - floor_z) <= tolerance)
        & (np.abs(normals_aligned[:, 2]) >= np.cos(np.radians(60.0))),
        band & across & (z >= floor_z - tolerance) & (z <= floor_z + INWARD_HEIGHT),
        near & (np.abs(d) <= INWARD_BULK) & (z > floor_z + tolerance) & (z < top_z - tolerance),
    )
    anything = False
    for evidence in tests:
        positive = float(weights[evidence & (d > 0)].sum())
        negative = float(weights[evidence & (d < 0)].sum())
        if positive + negative <= 0:
            continue
        anything = True
        big, small = max(positive, negative), min(positive, negative)
        best = 1 if positive >= negative else -1
        if evidence is tests[0]:
            # Only the floor beside it is clear evidence.
            return best, big >= CLEAR_SIDE_AREA and big >= CLEAR_SIDE_RATIO * small, True
        return best, False, True
    return 1, False, anything


@dataclass(frozen=True, slots=True)
class _WallScene:
    """What every wall candidate of one scene is judged against (aligned frame)."""

    aligned: NDArray[np.float64]
    normals: NDArray[np.float64]
    weights: NDArray[np.float64]
    usable: NDArray[np.bool_]
    at_border: NDArray[np.bool_]
    floor_z: float
    top_z: float
    params: Parameters
    viewpoint: tuple[float, float] | None
    seen_from: NDArray[np.float64] | None = None
    free_at: Callable[[NDArray[np.float64]], NDArray[np.bool_]] | None = None


def _sight_side(scene: _WallScene, sel: NDArray[np.bool_], axis: int) -> int | None:
    """The side (+1/-1 along ``axis``) a fused map's plane was seen from, or None.

    A depth camera sees a surface from the side it faces: the room side of a
    wall is where the cameras that saw it stood, whatever lies before it.
    """
    if scene.seen_from is None:
        return None
    toward = scene.seen_from[sel, axis]
    weights = scene.weights[sel]
    known = np.abs(toward) >= SIGHT_MIN_COSINE
    total = float(weights[known].sum())
    if known.sum() < 10 or total <= 0:
        return None
    positive = float(weights[known & (toward > 0)].sum()) / total
    if positive >= SIGHT_SHARE:
        return 1
    if positive <= 1 - SIGHT_SHARE:
        return -1
    return None


def _unseen_above(scene: _WallScene, plane: PlaneHypothesis, inward: int,
                  t_lo: float, t_hi: float, z_hi: float) -> bool:
    """Whether no view of a fused map saw the space before a plane above its top.

    Rays that passed over a cabinet's top left free space before it; a wall
    that the views cut at their top edge has none (its top may be higher).
    """
    if scene.free_at is None or z_hi + UNSEEN_ABOVE_HEIGHTS[0] >= scene.top_z:
        return False
    axis = plane.axis
    t = np.arange(t_lo + 0.05, t_hi, 0.1)
    depth = plane.offset + inward * np.asarray(UNSEEN_ABOVE_DEPTHS)
    heights = z_hi + np.asarray(UNSEEN_ABOVE_HEIGHTS)
    grid = np.stack(np.meshgrid(depth, t, heights, indexing="ij"), axis=-1).reshape(-1, 3)
    probe = grid[:, [0, 1, 2] if axis == 0 else [1, 0, 2]]
    return bool(scene.free_at(probe).mean() <= UNSEEN_ABOVE_SHARE)


def _slab_sides(
    scene: _WallScene, planes_axis: list[PlaneHypothesis], axis: int
) -> dict[int, list[tuple[float, float, int]]]:
    """The partitions among parallel planes: a room side forced on each face.

    Two parallel planes ``MIN_SLAB``-``MAX_SLAB`` apart, both reaching the
    room's top where they overlap, with (almost) no floor between them and
    floor beyond each, are the two faces of one partition: each faces away
    from the other. (A misregistered copy of a wall has floor between the
    two; a shelf against a wall has no floor behind the wall.)

    Returns
    -------
    dict: plane index -> [(start, end, inward)] where that face is forced
    """
    aligned, normals, weights = scene.aligned, scene.normals, scene.weights
    z = aligned[:, 2]
    tol = scene.params.plane_tolerance
    cos_in = np.cos(np.radians(scene.params.axis_inlier_angle_deg))
    floor = scene.usable & (np.abs(z - scene.floor_z) <= 2 * tol) & (
        np.abs(normals[:, 2]) >= cos_in)
    coord, along = aligned[:, axis], aligned[:, 1 - axis]
    facing = np.abs(normals[:, axis]) >= cos_in
    high = z >= scene.top_z - TOP_REACH - 0.1
    out: dict[int, list[tuple[float, float, int]]] = {}
    for i, low in enumerate(planes_axis):
        for j in range(i + 1, len(planes_axis)):
            up = planes_axis[j]
            gap = up.offset - low.offset
            if gap > MAX_SLAB:
                break
            if gap < MIN_SLAB:
                continue
            tops = []
            for p in (low, up):
                on = facing & high & (np.abs(coord - p.offset) <= p.tolerance)
                tops.append(_segments(along[on]) if on.sum() >= 3 else ())
            shared = [(max(a, c), min(b, d)) for a, b in tops[0] for c, d in tops[1]
                      if min(b, d) - max(a, c) >= MIN_WALL_WIDTH]
            for a, b in shared:
                stretch = floor & (along >= a) & (along <= b)
                between = stretch & (coord > low.offset + low.tolerance) & (
                    coord < up.offset - up.tolerance)
                below = stretch & (coord < low.offset - 2 * low.tolerance) & (
                    coord > low.offset - 2 * low.tolerance - INWARD_BAND)
                above = stretch & (coord > up.offset + 2 * up.tolerance) & (
                    coord < up.offset + 2 * up.tolerance + INWARD_BAND)
                w_between = float(weights[between].sum())
                w_out = min(float(weights[below].sum()), float(weights[above].sum()))
                if w_out >= CLEAR_SIDE_AREA and w_between * CLEAR_SIDE_RATIO <= w_out:
                    out.setdefault(i, []).append((a, b, -1))
                    out.setdefault(j, []).append((a, b, 1))
                    log.debug("partition %s=%.3f..%.3f at %.2f..%.2f", "xy"[axis], low.offset,
                              up.offset, a, b)
    return out


def _judge_piece(
    scene: _WallScene, plane: PlaneHypothesis, sel: NDArray[np.bool_],
    forced: list[tuple[float, float, int]] | None = None,
) -> WallLine | None:
    """A continuous stretch of a vertical plane as a wall, or None (and why, logged).

    It must rise ``wall_min_height`` above the floor (what is below may hide
    behind furniture, what is above may be out of view; a depth frame cuts
    walls at its border, so a plane leaving the view at its top or side may
    be taller or wider than seen), have ``MIN_WALL_WIDTH`` of width, and
    reach the room's top when narrower than ``MIN_FREE_WALL_WIDTH`` (an
    inset's side, a pillar's face; a cabinet's side does not). Its inward
    side is the camera's, or the side with floor beside it. In a depth frame
    little of what the camera saw may lie behind it where it was seen; a
    plane that stops short of the top may have no floor behind it.
    """
    axis, other = plane.axis, 1 - plane.axis
    aligned, params, floor_z, top_z = scene.aligned, scene.params, scene.floor_z, scene.top_z
    z = aligned[:, 2]
    t_all = aligned[:, other]
    z_sel, t_sel = z[sel], t_all[sel]
    z_lo, z_hi = np.percentile(z_sel, [2, 98])
    segments = _segments(t_sel)
    t_lo, t_hi = segments[0][0], segments[-1][1]
    border = scene.at_border[sel]
    top_cut = bool(border[z_sel >= z_hi - CLIP_BAND].any())
    sight = _sight_side(scene, sel, axis)
    if sight is not None and not top_cut:
        top_cut = _unseen_above(scene, plane, sight, t_lo, t_hi, z_hi)
    side_cut = bool(border[(t_sel <= t_lo + CLIP_BAND) | (t_sel >= t_hi - CLIP_BAND)].any())
    tall = z_hi - floor_z >= params.wall_min_height or (
        top_cut and z_hi - floor_z >= MIN_CLIPPED_WALL_RISE
        and t_hi - t_lo >= MIN_CLIPPED_WALL_WIDTH
    )
    seen = max(b - a for a, b in segments)
    wide = seen >= MIN_WALL_WIDTH or (side_cut and seen >= MIN_CLIPPED_WIDTH)
    narrow = seen < MIN_FREE_WALL_WIDTH and not side_cut
    short = not (top_cut or z_hi >= top_z - TOP_REACH)
    name = f"plane {'xy'[axis]}={plane.offset:.3f} at {t_lo:.2f}..{t_hi:.2f}"
    if not tall or z_hi - z_lo < MIN_WALL_VISIBLE_HEIGHT or not wide or (narrow and short):
        log.debug("%s: not a wall, z %.2f-%.2f, width %.2f", name, z_lo - floor_z,
                  z_hi - floor_z, seen)
        return None
    cos_in = np.cos(np.radians(params.axis_inlier_angle_deg))
    body = (z > floor_z + 0.1) & (z < top_z - 0.05)
    in_span = (t_all >= t_lo) & (t_all <= t_hi) & body
    d = aligned[:, axis] - plane.offset
    if scene.viewpoint is not None:
        # A depth camera stands inside the room: inward is its side. Nothing can
        # lie behind a wall where the wall itself is: count what lies beyond it
        # behind its observed parts only, where the camera's ray crossed the
        # wall (what is seen through doors, windows and alcove mouths does not).
        inward = 1 if scene.viewpoint[axis] > plane.offset else -1
        beyond_side = in_span & (d * inward < -2 * plane.tolerance)
        crossing = _crossings(aligned[beyond_side], axis, plane.offset, scene.viewpoint)
        beyond_w = np.where(scene.usable, scene.weights, 0.0)[beyond_side]
        wall_tz = aligned[sel][:, [other, 2]]
        beyond = _behind_observed(wall_tz, crossing, beyond_w)
        # What the camera saw over its top, standing behind where it was seen
        # (the room's wall behind a cabinet's front), makes it a thing in the
        # room; a wall reaches the top, and nothing is seen over it.
        over = crossing[:, 1] > z_hi + plane.tolerance
        beyond = max(beyond, _behind_observed(
            wall_tz, aligned[beyond_side][over][:, [other, 2]], beyond_w[over]))
        if beyond > MAX_BEYOND_RATIO * float(scene.weights[sel].sum()):
            log.debug("%s: %.2f m^2 behind it", name, beyond)
            return None
    elif sight is not None:
        # A fused map's wall faces the cameras that saw it.
        inward = sight
    elif forced and any(min(b, t_hi) - max(a, t_lo) >= 0.5 * (t_hi - t_lo)
                        for a, b, _ in forced):
        # A partition's face: its room side is away from the other face.
        inward = next(side for a, b, side in forced
                      if min(b, t_hi) - max(a, t_lo) >= 0.5 * (t_hi - t_lo))
    else:
        inward, clear, anything = _inward_by_evidence(
            aligned, scene.normals, scene.weights, axis, plane.offset, plane.tolerance,
            segments, floor_z, top_z, scene.usable,
        )
        if not anything:
            # Neither side holds floor or things: a surface outside the room.
            log.debug("%s: no room on either side", name)
            return None
        if narrow and not clear:
            # A pillar's face among furniture: which side is the room is a guess,
            # and a wrong guess would shut the room out behind it.
            log.debug("%s: narrow, and its room side unclear", name)
            return None
    low = z_sel < floor_z + DOOR_HEIGHT
    low_segments = _segments(t_sel[low]) if low.sum() >= 3 else ()
    if short:
        # It stops short of the top: a wall, if nothing of the room lies behind
        # it (a scan that missed the walls' tops); else a tall cabinet standing
        # in the room (a bookcase row).
        seen_low = np.zeros(len(z), dtype=bool)
        for a, b in low_segments:
            seen_low |= (t_all >= a) & (t_all <= b)
        behind = (seen_low & (d * inward < -2 * plane.tolerance) & scene.usable
                  & (np.abs(z - floor_z) <= 2 * plane.tolerance)
                  & (np.abs(scene.normals[:, 2]) >= cos_in))
        if float(scene.weights[behind].sum()) > MAX_FLOOR_BEHIND:
            log.debug("%s: floor behind it, and it stops short of the top", name)
            return None
    return WallLine(axis, plane.offset, inward, (float(t_lo), float(t_hi)), plane.tolerance,
                    segments, (float(z_lo), float(z_hi)), low_segments)


def find_walls(
    planes: list[list[PlaneHypothesis]],
    aligned: NDArray[np.float64],
    normals_aligned: NDArray[np.float64],
    weights: NDArray[np.float64],
    floor_z: float,
    top_z: float,
    params: Parameters,
    viewpoint: tuple[float, float] | None = None,
    planar: NDArray[np.bool_] | None = None,
    at_border: NDArray[np.bool_] | None = None,
    seen_from: NDArray[np.float64] | None = None,
    free_at: Callable[[NDArray[np.float64]], NDArray[np.bool_]] | None = None,
) -> list[WallLine]:
    """Tall vertical planes that bound the free space (thesis 4.2.1, 4.4).

    Every continuous stretch of a vertical plane is judged on its own
    (:func:`_judge_piece`: a column's face, a sofa's back and a wall may
    share a plane). Both faces of a partition are walls, each facing its own
    room. A candidate is rejected when another tall parallel plane facing
    the same way stands close behind most of it where both were seen (a
    wardrobe front before its wall), and in a depth frame when it was seen
    through a window of a nearer wall (a plane seen through a door, with the
    floor running on, is a second room's wall and stays). In a fused map
    (``seen_from``: (N, 3) aligned, toward the cameras that saw each sample,
    zero where unknown) a wall's room side is the side it was seen from, and
    a plane goes on above its top where no view saw the space before it
    (``free_at``: whether aligned points lie in space a ray crossed).
    """
    cos_in = np.cos(np.radians(params.axis_inlier_angle_deg))
    z = aligned[:, 2]
    # Scattered samples (reflections, noise) are not surfaces.
    usable = np.ones(len(z), dtype=bool) if planar is None else planar
    scene = _WallScene(aligned, normals_aligned, weights, usable,
                       at_border if at_border is not None else np.zeros(len(z), dtype=bool),
                       floor_z, top_z, params, viewpoint, seen_from, free_at)
    candidates: list[WallLine] = []
    candidate_along: list[NDArray[np.float64]] = []
    candidate_sel: list[NDArray[np.bool_]] = []
    for axis in (0, 1):
        along = np.abs(normals_aligned[:, axis]) >= cos_in
        t_all = aligned[:, 1 - axis]
        slabs = _slab_sides(scene, planes[axis], axis) if viewpoint is None else {}
        for k, plane in enumerate(planes[axis]):
            if plane.support < params.min_plane_area * 0.5:
                continue
            on_plane = along & usable & (np.abs(aligned[:, axis] - plane.offset)
                                         <= plane.tolerance)
            if on_plane.sum() < 10:
                continue
            t_on, z_on = t_all[on_plane], z[on_plane]
            pieces = [piece for a, b in _segments(t_on)
                      for piece in _split_low_ends(t_on, z_on, a, b, floor_z)]
            for a, b in pieces:
                sel = on_plane & (t_all >= a - SEGMENT_BIN) & (t_all <= b + SEGMENT_BIN)
                if sel.sum() < 10:
                    continue
                line = _judge_piece(scene, plane, sel, slabs.get(k))
                if line is not None:
                    candidates.append(line)
                    candidate_along.append(t_all[sel])
                    candidate_sel.append(sel)
    if viewpoint is not None:
        on_floor = (np.abs(z - floor_z) <= 2 * params.plane_tolerance) & (
            np.abs(normals_aligned[:, 2]) >= cos_in
        )
        kept = _drop_seen_through(candidates, candidate_along, viewpoint, aligned[on_floor, :2])
        candidate_sel = [sel for line, sel in zip(candidates, candidate_sel, strict=True)
                         if any(line is k for k in kept)]
        candidates = kept
    if seen_from is not None:
        candidates, candidate_sel = _drop_seen_through_gaps(scene, candidates, candidate_sel)
    walls: list[WallLine] = []
    for wall in candidates:
        shadowed = False
        for other_wall, other_sel in zip(candidates, candidate_sel, strict=True):
            if other_wall is wall or other_wall.axis != wall.axis:
                continue
            if other_wall.inward != wall.inward:
                continue
            depth = (other_wall.offset - wall.offset) * -wall.inward
            if not 2 * wall.tolerance < depth <= SHADOW_DEPTH:
                continue
            # Where both were seen, not their overall extents: an alcove's back
            # wall is not behind its mouth's wall, the outer wall of a U not
            # behind the U's inner wall. In a fused map, where the far plane
            # was seen past this one along the sightlines.
            past = _seen_past(scene, other_sel, wall)
            overlap = _overlap(wall.segments or (wall.span,), past or other_wall.segments or
                               (other_wall.span,))
            seen = sum(b - a for a, b in wall.segments or (wall.span,))
            # A plane behind most of this one (a wall behind a wardrobe front)
            # shadows it; a niche behind part of a wall does not.
            if overlap > 0.5 * seen:
                shadowed = True
                break
        if shadowed:
            log.debug("plane %s=%.3f: shadowed by a plane behind it", "xy"[wall.axis],
                      wall.offset)
        else:
            log.debug("wall line %s=%.3f inward %+d span %.2f..%.2f", "xy"[wall.axis],
                      wall.offset, wall.inward, *wall.span)
            walls.append(wall)
    if seen_from is not None:
        walls = join_collinear(walls)
    return walls


def _crossing(scene: _WallScene, sel: NDArray[np.bool_], axis: int, offset: float
              ) -> tuple[NDArray[np.float64], NDArray[np.float64], NDArray[np.float64]]:
    """Where the sightlines of a fused map's samples ``sel`` cross the plane
    ``aligned[axis] == offset`` on their way to the cameras: (along, z) of
    those that do, and their weights."""
    assert scene.seen_from is not None
    points, toward = scene.aligned[sel], scene.seen_from[sel]
    gap = offset - points[:, axis]
    ahead = toward[:, axis] * gap > 0
    scale = gap[ahead] / toward[ahead, axis]
    crossing = points[ahead] + scale[:, None] * toward[ahead]
    return crossing[:, 1 - axis], crossing[:, 2], scene.weights[sel][ahead]


def _drop_seen_through_gaps(scene: _WallScene, candidates: list[WallLine],
                            selections: list[NDArray[np.bool_]]
                            ) -> tuple[list[WallLine], list[NDArray[np.bool_]]]:
    """A fused map's candidates seen through the gap (``DOOR_MAX_WIDTH`` at most)
    between two pieces of a nearer wall (a door, a window), dropped: the space
    beyond is not the room.

    Most of the far plane's sightlines cross the nearer wall's plane between
    its first and last piece, below its top.
    """
    gapped = [g for g in join_collinear(candidates, max_gap=DOOR_MAX_WIDTH)
              if len(g.segments) > 1]
    kept: list[WallLine] = []
    kept_sel: list[NDArray[np.bool_]] = []
    for line, sel in zip(candidates, selections, strict=True):
        through = False
        for near in gapped:
            # The nearer wall stands between this plane and the room it faces.
            if near.axis != line.axis or near.inward != line.inward or (
                    near.offset - line.offset) * line.inward <= 2 * near.tolerance:
                continue
            t, z, w = _crossing(scene, sel, near.axis, near.offset)
            within = (t >= near.span[0]) & (t <= near.span[1]) & (z <= near.heights[1])
            if float(w[within].sum()) >= 0.5 * float(scene.weights[sel].sum()):
                through = True
                log.debug("plane %s=%.3f: seen through a gap of %s=%.3f", "xy"[line.axis],
                          line.offset, "xy"[near.axis], near.offset)
                break
        if not through:
            kept.append(line)
            kept_sel.append(sel)
    return kept, kept_sel


def close_doorways(lines: list[WallLine]) -> list[WallLine]:
    """The wall lines with the pieces of one plane facing one way joined across
    gaps up to ``DOOR_MAX_WIDTH``, solid from end to end: what a fused map's
    views saw through a door or a window they did not pass lies behind them."""
    return [replace(line, low_segments=(line.span,), segments=(line.span,))
            if len(line.segments) > 1 else line
            for line in join_collinear(lines, max_gap=DOOR_MAX_WIDTH)]


def _union(first: tuple[tuple[float, float], ...], second: tuple[tuple[float, float], ...]
           ) -> tuple[tuple[float, float], ...]:
    """The union of two sets of stretches, as disjoint sorted stretches."""
    out: list[tuple[float, float]] = []
    for a, b in sorted(first + second):
        if out and a <= out[-1][1]:
            out[-1] = (out[-1][0], max(out[-1][1], b))
        else:
            out.append((a, b))
    return tuple(out)


def join_collinear(walls: list[WallLine], max_gap: float = SEGMENT_BIN) -> list[WallLine]:
    """Wall lines of a fused map facing one way on one line (offsets within their
    tolerance) whose stretches are at most ``max_gap`` apart, joined into one.

    Registration leaves a wall's pieces a few mm apart, and each would be a
    wall of its own.
    """
    out: list[WallLine] = []
    for wall in sorted(walls, key=lambda w: (w.axis, w.inward, w.offset, w.span)):
        match = next((i for i, o in enumerate(out)
                      if o.axis == wall.axis and o.inward == wall.inward
                      and abs(o.offset - wall.offset) <= max(o.tolerance, wall.tolerance)
                      and wall.span[0] <= o.span[1] + max_gap
                      and o.span[0] <= wall.span[1] + max_gap), None)
        if match is None:
            out.append(wall)
            continue
        o = out[match]
        lengths = (o.span[1] - o.span[0], wall.span[1] - wall.span[0])
        low = (None if o.low_segments is None and wall.low_segments is None
               else _union(o.low_segments or (), wall.low_segments or ()))
        out[match] = WallLine(
            o.axis, (o.offset * lengths[0] + wall.offset * lengths[1]) / max(sum(lengths), 1e-9),
            o.inward, (min(o.span[0], wall.span[0]), max(o.span[1], wall.span[1])),
            max(o.tolerance, wall.tolerance),
            _union(o.segments or (o.span,), wall.segments or (wall.span,)),
            (min(o.heights[0], wall.heights[0]), max(o.heights[1], wall.heights[1])), low)
        log.debug("wall line %s=%.3f joined to %s=%.3f", "xy"[wall.axis], wall.offset,
                  "xy"[o.axis], o.offset)
    return out


def _seen_past(scene: _WallScene, sel: NDArray[np.bool_], near: WallLine
               ) -> tuple[tuple[float, float], ...] | None:
    """Where along ``near`` a fused map's plane behind it was seen past it.

    Each of the far plane's samples is taken back along its sightline to
    ``near``'s plane: its stretches there (None: not a fused map, or no
    sightline reaches it). A wall behind a cabinet's front is seen over the
    front, so along it; a plane seen through a window beside what was seen of
    a wall is not behind that wall at all.
    """
    if scene.seen_from is None:
        return None
    t, _, _ = _crossing(scene, sel, near.axis, near.offset)
    return _segments(t) if len(t) >= 3 else None


def _overlap(
    first: tuple[tuple[float, float], ...], second: tuple[tuple[float, float], ...]
) -> float:
    """Total length shared by two sets of disjoint stretches, m."""
    return sum(max(0.0, min(b, d) - max(a, c)) for a, b in first for c, d in second)


def _crossings(
    points: NDArray[np.float64], axis: int, offset: float, viewpoint: tuple[float, float]
) -> NDArray[np.float64]:
    """Where the rays from a camera at the aligned origin's (x, y) ``viewpoint``
    (height 0) to ``points`` cross the plane ``aligned[axis] == offset``:
    (coordinate along the plane, z), (K, 2), m."""
    depth = points[:, axis] - viewpoint[axis]
    with np.errstate(divide="ignore", invalid="ignore"):
        scale = np.where(np.abs(depth) > 1e-9, (offset - viewpoint[axis]) / depth, 0.0)
    t = viewpoint[1 - axis] + (points[:, 1 - axis] - viewpoint[1 - axis]) * scale
    return np.stack([t, points[:, 2] * scale], axis=1)


def _closes(walls: list[WallLine], t_lo: float, t_hi: float) -> bool:
    """Whether the walls' observed stretches cover most of [t_lo, t_hi]."""
    if t_hi <= t_lo:
        return bool(walls)
    grid = np.linspace(t_lo, t_hi, 200)
    covered = np.zeros(len(grid), dtype=bool)
    for w in walls:
        covered |= w.covers(grid)
    return bool(covered.mean() >= CLOSING_COVERAGE)


def _faces_away(offset_a: float, inward_a: int, offset_b: float, inward_b: int) -> bool:
    """Whether two parallel walls are the two faces of one slab (a partition)."""
    if inward_a == inward_b:
        return False
    gap = (offset_b - offset_a) * -inward_a  # from a, away from a's room
    return MIN_SLAB <= gap <= MAX_SLAB


def _grid_lines(
    walls: list[WallLine],
    axis: int,
    lo: float,
    hi: float,
    t_range: tuple[float, float],
    gap_edges: bool,
    extra: tuple[float, ...] = (),
) -> NDArray[np.float64]:
    """Sorted grid lines along ``axis``: the wall offsets, plus the evidence
    extent [lo, hi] on each side that the walls do not close (their observed
    stretches cover less than ``CLOSING_COVERAGE`` of the extent ``t_range``
    along the other axis)."""
    # Of two walls closer than a cell (a pillar before its wall), the one seen
    # over the longer stretch makes the line; the two faces of a partition
    # (facing away from each other) both do.
    observed = sorted(
        ((sum(b - a for a, b in w.segments or (w.span,)), w.offset, w.inward)
         for w in walls if w.axis == axis),
        reverse=True,
    )
    kept: list[tuple[float, int]] = []
    for _, value, inward in observed:
        if all(abs(value - v) >= MIN_CELL or _faces_away(value, inward, v, side)
               for v, side in kept):
            kept.append((value, inward))
    merged = [v for v, _ in kept]
    # Where an oblique wall's staircase steps (its ends and middle).
    for e in extra:
        if all(abs(e - v) >= MIN_CELL for v in merged):
            merged.append(e)
    # The edges of the gaps in perpendicular walls (alcove mouths, passages)
    # are where the floor plan may change too.
    if gap_edges:
        # ... and so are the ends of the perpendicular walls (a wall seen only
        # along part of the room, its end the edge of an opening or a recess).
        edges = sorted(
            {end for w in walls if w.axis != axis
             for (_, a), (b, _) in itertools.pairwise(w.solid) for end in (a, b)}
            | {end for w in walls if w.axis != axis and w.solid
               for end in (w.solid[0][0], w.solid[-1][1])}
        )
        for e in edges:
            if all(abs(e - v) >= MIN_CELL for v in merged):
                merged.append(e)
    merged.sort()
    # A side is closed by walls facing the room at its edge, not by a wall
    # inside it (a partition, with a corridor beyond whose outer wall is missing).
    closed_low = _closes(
        [w for w in walls if w.axis == axis and w.inward == 1 and w.offset <= lo + CLOSE_MARGIN],
        *t_range,
    )
    closed_high = _closes(
        [w for w in walls if w.axis == axis and w.inward == -1 and w.offset >= hi - CLOSE_MARGIN],
        *t_range,
    )
    walls_at = {v for v, _ in kept}
    for bound, closed in ((lo, closed_low), (hi, closed_high)):
        if closed:
            continue
        close = [v for v in merged if abs(bound - v) < MIN_CELL]
        if not close:
            merged.append(bound)
        elif not walls_at.intersection(close):
            # The evidence's edge, not the end of a wall or an opening's edge
            # a sliver away, bounds the plan on an open side.
            merged = [v for v in merged if v not in close] + [bound]
    return np.asarray(sorted(merged), dtype=np.float64)


def trace_cells(
    xs: NDArray[np.float64], ys: NDArray[np.float64], inside: NDArray[np.bool_]
) -> tuple[tuple[float, float], ...]:
    """Counter-clockwise outline of a simply connected set of grid cells.

    Boundary edges are directed with the interior on their left, chained
    into a loop, and collinear vertices dropped.
    """
    nx, ny = inside.shape
    padded = np.zeros((nx + 2, ny + 2), dtype=bool)
    padded[1:-1, 1:-1] = inside
    edges: dict[tuple[int, int], tuple[int, int]] = {}
    for i, j in zip(*np.nonzero(inside), strict=True):
        pi, pj = i + 1, j + 1
        if not padded[pi, pj - 1]:  # bottom side, walk +x
            edges[(i, j)] = (i + 1, j)
        if not padded[pi + 1, pj]:  # right side, walk +y
            edges[(i + 1, j)] = (i + 1, j + 1)
        if not padded[pi, pj + 1]:  # top side, walk -x
            edges[(i + 1, j + 1)] = (i, j + 1)
        if not padded[pi - 1, pj]:  # left side, walk -y
            edges[(i, j + 1)] = (i, j)
    if not edges:
        return ()
    start = min(edges)
    loop = [start]
    current = edges[start]
    while current != start and len(loop) <= len(edges):
        loop.append(current)
        current = edges[current]
    corners: list[tuple[int, int]] = []
    n = len(loop)
    for k in range(n):
        a, b, c = loop[k - 1], loop[k], loop[(k + 1) % n]
        if (b[0] - a[0]) * (c[1] - b[1]) - (b[1] - a[1]) * (c[0] - b[0]) != 0:
            corners.append(b)
    return tuple((float(xs[i]), float(ys[j])) for i, j in corners)


def _dense_extent(
    evidence_xy: NDArray[np.float64], res: float
) -> tuple[NDArray[np.float64], NDArray[np.float64]]:
    """Bounding box of the largest connected dense region of the evidence raster.

    Sparse evidence seen through openings (a terrace, the next room) is not
    part of the room and must not stretch its extent.
    """
    origin = evidence_xy.min(axis=0)
    cells = np.floor((evidence_xy - origin) / res).astype(np.int64)
    shape = cells.max(axis=0) + 1
    raster = np.zeros(tuple(shape), dtype=bool)
    raster[cells[:, 0], cells[:, 1]] = True
    closed = ndimage.binary_closing(raster, structure=np.ones((3, 3)), iterations=2)
    dense = ndimage.binary_opening(closed, structure=np.ones((3, 3)))
    labelled, count = ndimage.label(dense)
    if count == 0:
        return evidence_xy.min(axis=0), evidence_xy.max(axis=0)
    sizes = np.bincount(labelled.ravel())[1:]
    ii, jj = np.nonzero(labelled == int(np.argmax(sizes)) + 1)
    lo = origin + np.array([ii.min(), jj.min()]) * res
    hi = origin + (np.array([ii.max(), jj.max()]) + 1) * res
    return lo, hi


def _enclosed(box: tuple[float, float, float, float], side_axis: int,
              walls: list[WallLine]) -> bool:
    """Whether walls along ``side_axis`` stand on both of the cell's sides (an alcove)."""
    x0, x1, y0, y1 = box
    edges = (x0, x1) if side_axis == 0 else (y0, y1)
    d0, d1 = (y0, y1) if side_axis == 0 else (x0, x1)
    for edge in edges:
        side = [w for w in walls if w.axis == side_axis and abs(w.offset - edge) < 1e-9]
        depth = d1 - d0
        if not any(
            sum(max(0.0, min(d1, b) - max(d0, a)) for a, b in w.segments or (w.span,))
            >= 0.5 * depth
            for w in side
        ):
            return False
    return True


def _nearest_walls(
    box: tuple[float, float, float, float], axis: int, walls: list[WallLine]
) -> tuple[WallLine | None, WallLine | None]:
    """The walls along ``axis`` nearest to a cell below and above it, among
    those whose extent runs along at least half of the cell's side."""
    lo, hi = (box[0], box[1]) if axis == 0 else (box[2], box[3])
    t0, t1 = (box[2], box[3]) if axis == 0 else (box[0], box[1])
    need = 0.5 * (t1 - t0)
    margin = 0.5 * MIN_CELL
    below = [w for w in walls if w.axis == axis and w.offset <= lo + margin
             and min(t1, w.span[1]) - max(t0, w.span[0]) >= need]
    above = [w for w in walls if w.axis == axis and w.offset >= hi - margin
             and min(t1, w.span[1]) - max(t0, w.span[0]) >= need]
    return (max(below, key=lambda w: w.offset, default=None),
            min(above, key=lambda w: w.offset, default=None))


def behind_walls(xy: NDArray[np.float64], walls: list[WallLine]) -> NDArray[np.bool_]:
    """Which aligned (x, y) points lie behind a wall that was seen there.

    Along each axis the nearest wall on either side of a point, among those
    seen where the point lies along them, decides (as for the plan's cells):
    the point is behind it when that wall faces away from it. A point on a
    wall's plane (within twice its tolerance) is not behind it.

    Parameters
    ----------
    xy : (K, 2) float64, aligned (x, y), m
    """
    out = np.zeros(len(xy), dtype=bool)
    for axis in (0, 1):
        lines = [w for w in walls if w.axis == axis]
        if not lines:
            continue
        coord, along = xy[:, axis], xy[:, 1 - axis]
        best_below = np.full(len(xy), -np.inf)
        best_above = np.full(len(xy), np.inf)
        facing_below = np.zeros(len(xy), dtype=np.int8)
        facing_above = np.zeros(len(xy), dtype=np.int8)
        for w in lines:
            seen = w.blocks(along)
            d = coord - w.offset
            below = seen & (d > 2 * w.tolerance) & (w.offset > best_below)
            above = seen & (d < -2 * w.tolerance) & (w.offset < best_above)
            best_below[below] = w.offset
            facing_below[below] = w.inward
            best_above[above] = w.offset
            facing_above[above] = w.inward
        out |= (facing_below == -1) | (facing_above == 1)
    return out


def _cell_blocked(
    box: tuple[float, float, float, float], walls: list[WallLine]
) -> tuple[bool, bool]:
    """Whether a cell of the plan lies outside the walls, or beyond a gap in one.

    Along each axis, the nearest wall on either side of the cell decides (so
    a U's far arm is not "behind" its near inner wall): when it faces away
    from the cell, the cell is behind it where that wall was seen (outside),
    or beyond a gap in it (a door, a window, or just a stretch the scan did
    not see: the floor seen there decides). The strip between the two faces
    of a partition is solid where the faces were seen and an opening (a door)
    where they were not.

    Returns
    -------
    blocked, beyond_gap : bool
    """
    beyond_gap = False
    for axis in (0, 1):
        t0, t1 = (box[2], box[3]) if axis == 0 else (box[0], box[1])
        below, above = _nearest_walls(box, axis, walls)
        away = [w for w, facing in ((below, 1), (above, -1))
                if w is not None and w.inward != facing]
        if not away:
            continue
        if any(_overlap(w.solid, ((t0, t1),)) >= 0.5 * (t1 - t0) for w in away):
            return True, False
        slab = (len(away) == 2 and below is not None and above is not None
                and above.offset - below.offset <= MAX_SLAB + 1e-9)
        if not slab and not _enclosed(box, 1 - axis, walls):
            beyond_gap = True
    return False, beyond_gap


def _in_slab(box: tuple[float, float, float, float], walls: list[WallLine]) -> bool:
    """Whether a cell is the strip between the two faces of a partition."""
    for axis in (0, 1):
        below, above = _nearest_walls(box, axis, walls)
        if (below is not None and above is not None and below.inward == -1
                and above.inward == 1 and above.offset - below.offset <= MAX_SLAB + 1e-9):
            return True
    return False


#: Floor between a wall and the seen floor is hidden by what stands against
#: the wall; up to this deep it is floor, m.
AGAINST_WALL_DEPTH = 1.2


def _fill_against_walls(
    inside: NDArray[np.bool_],
    blocked: NDArray[np.bool_],
    xs: NDArray[np.float64],
    ys: NDArray[np.float64],
    walls: list[WallLine],
) -> None:
    """Cells between an observed wall and an inside cell are inside (in place).

    Furniture against a wall hides the floor in front of it, so a strip of
    cells with no floor evidence may lie between the seen floor and the
    wall that bounds it. A cell up to ``AGAINST_WALL_DEPTH`` deep, with an
    inside neighbour on one side and, on the other, the wall facing it
    where the wall was seen, is inside.
    """
    changed = True
    while changed:
        changed = False
        for i, j in zip(*np.nonzero(~inside & ~blocked), strict=True):
            box = (xs[i], xs[i + 1], ys[j], ys[j + 1])
            for axis, size, near in ((0, xs[i + 1] - xs[i], ((i - 1, j), (i + 1, j))),
                                     (1, ys[j + 1] - ys[j], ((i, j - 1), (i, j + 1)))):
                if size > AGAINST_WALL_DEPTH:
                    continue
                t0, t1 = (box[2], box[3]) if axis == 0 else (box[0], box[1])
                below, above = _nearest_walls(box, axis, walls)
                for wall, facing, (ni, nj) in ((below, 1, near[1]), (above, -1, near[0])):
                    if wall is None or wall.inward != facing:
                        continue
                    lo, hi = (box[0], box[1]) if axis == 0 else (box[2], box[3])
                    touching = abs((lo if facing == 1 else hi) - wall.offset) <= 0.5 * MIN_CELL
                    seen = _overlap(wall.segments or (wall.span,), ((t0, t1),)) >= 0.5 * (t1 - t0)
                    ok = 0 <= ni < inside.shape[0] and 0 <= nj < inside.shape[1]
                    if touching and seen and ok and inside[ni, nj]:
                        inside[i, j] = True
                        changed = True
                        break
                if inside[i, j]:
                    break


def build_footprint(
    walls: list[WallLine],
    evidence_xy: NDArray[np.float64],
    params: Parameters,
    viewpoint: tuple[float, float] | None = None,
    obliques: list[ObliqueLine] | None = None,
) -> Footprint:
    """The rectilinear footprint (thesis 4.2.1: rooms are not all boxes).

    The wall lines and the extent of the evidence cut the plane into a grid
    of rectangles; a rectangle is inside when the floor-level evidence
    (floor samples, and the footprints of what stands on the floor) covers
    enough of it. The largest connected set of inside cells, holes filled,
    is traced into a counter-clockwise polygon: rectangles, L-shapes and
    alcoves alike.

    Parameters
    ----------
    evidence_xy : (K, 2) float64, aligned (x, y), m: where the room's interior was seen
    """
    if len(evidence_xy) == 0:
        raise ReconstructionFailed("no floor-level evidence to build a footprint from")
    res = params.footprint_resolution
    lo, hi = _dense_extent(evidence_xy, res)
    if viewpoint is not None:
        # The sensor stands in the room, above floor it could not see.
        lo = np.minimum(lo, np.asarray(viewpoint))
        hi = np.maximum(hi, np.asarray(viewpoint))
    # Cells are split at the edges of gaps in walls: doors and passages.
    # An oblique wall cuts cells diagonally: the plan follows it in two steps.
    steps = [np.asarray([line.start, 0.5 * np.add(line.start, line.end), line.end])
             for line in obliques or []]
    extra = [tuple(float(v) for p in steps for v in p[:, axis]) for axis in (0, 1)]
    xs = _grid_lines(walls, 0, float(lo[0]), float(hi[0]), (float(lo[1]), float(hi[1])), True,
                     extra[0])
    ys = _grid_lines(walls, 1, float(lo[1]), float(hi[1]), (float(lo[0]), float(hi[0])), True,
                     extra[1])
    if len(xs) < 2 or len(ys) < 2:
        raise ReconstructionFailed("the walls and the floor evidence enclose no area")
    # Raster of evidence over the grid's extent, gaps from occlusion closed.
    x0, y0 = xs[0], ys[0]
    nx = max(1, int(np.ceil((xs[-1] - x0) / res)))
    ny = max(1, int(np.ceil((ys[-1] - y0) / res)))
    ix = np.clip(((evidence_xy[:, 0] - x0) / res).astype(np.int64), -1, nx)
    iy = np.clip(((evidence_xy[:, 1] - y0) / res).astype(np.int64), -1, ny)
    ok = (ix >= 0) & (ix < nx) & (iy >= 0) & (iy < ny)
    raster = np.zeros((nx, ny), dtype=bool)
    raster[ix[ok], iy[ok]] = True
    # Floor hidden under furniture between stretches of seen floor is floor:
    # close gaps narrower than 2 OCCLUSION_CLOSING (padded, so that the
    # closing does not eat the raster's border).
    radius = max(1, round(OCCLUSION_CLOSING / res))
    disk = np.add.outer(np.arange(-radius, radius + 1) ** 2,
                        np.arange(-radius, radius + 1) ** 2) <= radius**2
    padded = np.pad(raster, radius)
    raster = ndimage.binary_closing(padded, structure=disk)[radius:-radius, radius:-radius]
    cx = np.clip(np.round((xs - x0) / res).astype(np.int64), 0, nx)
    cy = np.clip(np.round((ys - y0) / res).astype(np.int64), 0, ny)
    inside = np.zeros((len(xs) - 1, len(ys) - 1), dtype=bool)
    opening = np.zeros_like(inside)
    blocked_cells = np.zeros_like(inside)
    for i in range(len(xs) - 1):
        for j in range(len(ys) - 1):
            block = raster[cx[i] : cx[i + 1], cy[j] : cy[j + 1]]
            coverage = float(block.mean()) if block.size else 0.0
            box = (xs[i], xs[i + 1], ys[j], ys[j + 1])
            has_viewpoint = viewpoint is not None and (
                box[0] <= viewpoint[0] <= box[1] and box[2] <= viewpoint[1] <= box[3]
            )
            blocked, beyond_gap = _cell_blocked(box, walls)
            # Beyond a gap a scan's floor must cover most of a cell (what is
            # seen through a door is a glimpse, not a room); a depth frame's
            # rays have filtered what was seen through openings already.
            least = (GAP_CELL_COVERAGE if beyond_gap and viewpoint is None
                     else MIN_CELL_COVERAGE)
            covered = coverage >= least
            opening[i, j] = _in_slab(box, walls)
            blocked_cells[i, j] = blocked
            inside[i, j] = (covered or has_viewpoint) and not blocked
            log.debug("cell x %.2f..%.2f y %.2f..%.2f: coverage %.2f%s%s", *box, coverage,
                      " blocked" if blocked else "", " beyond a gap" if beyond_gap else "")
    _fill_against_walls(inside, blocked_cells, xs, ys, walls)
    labelled, count = ndimage.label(inside)
    if count == 0:
        raise ReconstructionFailed("no part of the floor plan is covered by floor evidence")
    areas = np.diff(xs)[:, None] * np.diff(ys)[None, :]
    cell_area = ndimage.sum_labels(areas, labelled, index=np.arange(1, count + 1))
    keep = int(np.argmax(cell_area)) + 1
    inside = ndimage.binary_fill_holes(labelled == keep)
    polygon = trace_cells(xs, ys, inside)
    return Footprint(polygon, xs, ys, inside, opening & inside)


@dataclass(frozen=True, slots=True)
class RoomCells:
    """One room of a footprint: its cells, outline and the rooms it opens onto."""

    polygon: tuple[tuple[float, float], ...]  # CCW, aligned (x, y), m
    cells: NDArray[np.bool_]  # footprint cell grid
    neighbours: tuple[int, ...]


#: Least floor area of a room, m^2: a smaller pocket is part of its neighbour.
MIN_ROOM_AREA = 1.0


def split_rooms(footprint: Footprint) -> list[RoomCells]:
    """The rooms of a footprint: its inside cells, cut apart at the openings.

    A partition's door (an inside cell of the strip between its two faces)
    joins two rooms; without the openings the inside cells fall apart into
    the rooms, each traced like the footprint. A pocket smaller than
    ``MIN_ROOM_AREA`` belongs to the room it touches.
    """
    inside = footprint.inside
    opening = footprint.opening if footprint.opening is not None else np.zeros_like(inside)
    areas = np.diff(footprint.xs)[:, None] * np.diff(footprint.ys)[None, :]
    labelled, count = ndimage.label(inside & ~opening)
    sizes = ndimage.sum_labels(areas, labelled, index=np.arange(1, count + 1))
    # Pockets join the neighbouring room they share most border with.
    for k in np.argsort(sizes):
        label = int(k) + 1
        if sizes[k] >= MIN_ROOM_AREA or not (labelled == label).any():
            continue
        grown = ndimage.binary_dilation(labelled == label)
        touching = labelled[grown & (labelled != label) & (labelled > 0)]
        if len(touching):
            target = int(np.bincount(touching).argmax())
            labelled[labelled == label] = target
            sizes[target - 1] += sizes[k]
            sizes[k] = 0.0
    labels = [lab for lab in range(1, count + 1) if (labelled == lab).any()]
    if not labels:
        return [RoomCells(footprint.polygon, inside.copy(), ())]
    rooms_cells = [ndimage.binary_fill_holes(labelled == lab) & inside for lab in labels]
    openings, n_open = ndimage.label(opening)
    neighbours: list[set[int]] = [set() for _ in labels]
    for o in range(1, n_open + 1):
        grown = ndimage.binary_dilation(openings == o)
        touched = [k for k, cells in enumerate(rooms_cells) if (cells & grown).any()]
        for k in touched:
            neighbours[k].update(j for j in touched if j != k)
    polygons = [trace_cells(footprint.xs, footprint.ys, cells) for cells in rooms_cells]
    kept = [k for k, polygon in enumerate(polygons) if len(polygon) >= 4]
    index = {k: n for n, k in enumerate(kept)}
    out = [RoomCells(polygons[k], rooms_cells[k],
                     tuple(sorted(index[j] for j in neighbours[k] if j in index)))
           for k in kept]
    return out or [RoomCells(footprint.polygon, inside.copy(), ())]


#: A vertical plane at least this far from both horizontal axes is oblique, degrees.
OBLIQUE_MIN_DEG = 20.0
#: Bin and smoothing of the histogram of oblique normals' azimuths, degrees;
#: normals within the third of a peak belong to it.
OBLIQUE_BIN_DEG = 1.0
OBLIQUE_SMOOTH_DEG = 2.0
OBLIQUE_INLIER_DEG = 10.0
#: Least width of an oblique wall, m.
MIN_OBLIQUE_WIDTH = 0.5


@dataclass(frozen=True, slots=True)
class ObliqueLine:
    """A vertical plane off the Manhattan axes: ``normal . (x, y) == offset``.

    ``normal`` (aligned, unit, horizontal) points into the room; ``start`` and
    ``end`` are its extent's ends on the plane, aligned (x, y), m.
    """

    normal: tuple[float, float]
    offset: float
    start: tuple[float, float]
    end: tuple[float, float]
    tolerance: float
    heights: tuple[float, float]

    @property
    def angle_deg(self) -> float:
        """Angle to the nearest aligned axis, degrees (0-45)."""
        a = float(np.degrees(np.arctan2(abs(self.normal[1]), abs(self.normal[0]))))
        return min(a, 90.0 - a)

    def distance(self, xy: NDArray[np.float64]) -> NDArray[np.float64]:
        """Signed distance of aligned (x, y) points from the plane, + on the room side, m."""
        return xy @ np.asarray(self.normal) - self.offset

    def along(self, xy: NDArray[np.float64]) -> NDArray[np.float64]:
        """Coordinate along the plane from ``start``, m."""
        start = np.asarray(self.start)
        direction = np.asarray(self.end) - start
        return (xy - start) @ (direction / np.linalg.norm(direction))

    @property
    def length(self) -> float:
        return float(np.linalg.norm(np.subtract(self.end, self.start)))


def find_oblique_walls(
    aligned: NDArray[np.float64],
    normals_aligned: NDArray[np.float64],
    weights: NDArray[np.float64],
    usable: NDArray[np.bool_],
    floor_z: float,
    top_z: float,
    tolerance: float,
    params: Parameters,
    viewpoint: tuple[float, float] | None = None,
) -> list[ObliqueLine]:
    """Tall vertical planes off the Manhattan axes (a 45-degree wall across a corner).

    Horizontal normals more than ``OBLIQUE_MIN_DEG`` from both horizontal
    axes vote for their azimuth (an axial histogram, smoothed); each peak's
    inliers are projected on its direction and their offsets' modes (the
    same 1-D mean shift as the axis planes) are candidate planes, each
    fitted by PCA. A candidate is a wall by the tests of :func:`find_walls`:
    tall enough, wide enough (one continuous stretch), and reaching the top
    of the room when narrow. Its room side is the sensor's, or the side
    with floor beside it.
    """
    z = aligned[:, 2]
    horizontal = np.abs(normals_aligned[:, 2]) < np.sin(np.radians(params.axis_inlier_angle_deg))
    azimuth = np.degrees(np.arctan2(normals_aligned[:, 1], normals_aligned[:, 0])) % 180.0
    off_axis = np.minimum(azimuth % 90.0, 90.0 - azimuth % 90.0) >= OBLIQUE_MIN_DEG
    voters = usable & horizontal & off_axis & np.isfinite(azimuth)
    if float(weights[voters].sum()) < params.min_plane_area:
        return []
    n_bins = round(180.0 / OBLIQUE_BIN_DEG)
    hist = np.bincount((azimuth[voters] / OBLIQUE_BIN_DEG).astype(np.int64) % n_bins,
                       weights=weights[voters], minlength=n_bins)
    density = ndimage.gaussian_filter1d(hist, OBLIQUE_SMOOTH_DEG / OBLIQUE_BIN_DEG, mode="wrap")
    peaks = [k for k in range(n_bins)
             if density[k] >= density[k - 1] and density[k] > density[(k + 1) % n_bins]]
    lines: list[ObliqueLine] = []
    for k in peaks:
        theta = (k + 0.5) * OBLIQUE_BIN_DEG
        gap = np.abs((azimuth - theta + 90.0) % 180.0 - 90.0)
        members = voters & (gap <= OBLIQUE_INLIER_DEG)
        if float(weights[members].sum()) < params.min_plane_area:
            continue
        direction = np.array([np.cos(np.radians(theta)), np.sin(np.radians(theta))])
        offsets = aligned[members, :2] @ direction
        w = weights[members]
        for mode in offset_modes(offsets, w, max(params.plane_bandwidth, tolerance / 2),
                                 params.min_plane_area * 0.5):
            _, inliers = refine_offset(offsets, float(mode), tolerance)
            if float(w[inliers].sum()) < params.min_plane_area:
                continue
            line = _oblique_line(aligned[members][inliers], tolerance)
            if line is None:
                continue
            index = np.flatnonzero(members)[inliers]
            along = line.along(aligned[index, :2])
            segments = _segments(along)
            z_lo, z_hi = np.percentile(z[index], [2, 98])
            seen = max(b - a for a, b in segments)
            tall = (z_hi - floor_z >= params.wall_min_height
                    and z_hi - z_lo >= MIN_WALL_VISIBLE_HEIGHT)
            narrow = seen < MIN_FREE_WALL_WIDTH and z_hi < top_z - TOP_REACH
            if not tall or seen < MIN_OBLIQUE_WIDTH or narrow:
                log.debug("oblique plane at %.1f deg: not a wall, z %.2f-%.2f, width %.2f",
                          theta, z_lo - floor_z, z_hi - floor_z, seen)
                continue
            # Its extent: the longest stretch where it was seen.
            a, b = max(segments, key=lambda seg: seg[1] - seg[0])
            start = np.asarray(line.start)
            unit = (np.asarray(line.end) - start) / line.length
            ends = (start + a * unit, start + b * unit)
            normal = np.asarray(line.normal)
            mid = 0.5 * (ends[0] + ends[1])
            if viewpoint is not None:
                inward = 1.0 if (np.asarray(viewpoint) - mid) @ normal > 0 else -1.0
            else:
                d = aligned[:, :2] @ normal - line.offset
                t = (aligned[:, :2] - start) @ unit
                floor = (usable & (np.abs(z - floor_z) <= tolerance)
                         & (np.abs(normals_aligned[:, 2]) >= np.cos(np.radians(35.0)))
                         & (t >= a) & (t <= b) & (np.abs(d) > 2 * tolerance)
                         & (np.abs(d) <= 2 * tolerance + INWARD_BAND))
                inward = 1.0 if float(weights[floor & (d > 0)].sum()) >= float(
                    weights[floor & (d < 0)].sum()) else -1.0
            normal = inward * normal
            offset = float(mid @ normal)
            lines.append(ObliqueLine(
                (float(normal[0]), float(normal[1])), offset,
                (float(ends[0][0]), float(ends[0][1])), (float(ends[1][0]), float(ends[1][1])),
                tolerance, (float(z_lo), float(z_hi)),
            ))
            log.debug("oblique wall at %.1f deg, width %.2f m", lines[-1].angle_deg, b - a)
    return lines


def _oblique_line(points: NDArray[np.float64], tolerance: float) -> ObliqueLine | None:
    """The vertical plane through ``points`` (aligned, (K, 3)) by PCA of their (x, y)."""
    xy = points[:, :2]
    if len(xy) < 10:
        return None
    centre = xy.mean(axis=0)
    _, vectors = np.linalg.eigh(np.cov((xy - centre).T))
    direction, normal = vectors[:, 1], vectors[:, 0]
    t = (xy - centre) @ direction
    start, end = centre + t.min() * direction, centre + t.max() * direction
    if np.linalg.norm(end - start) <= 0:
        return None
    return ObliqueLine((float(normal[0]), float(normal[1])), float(centre @ normal),
                       (float(start[0]), float(start[1])), (float(end[0]), float(end[1])),
                       tolerance, (0.0, 0.0))
