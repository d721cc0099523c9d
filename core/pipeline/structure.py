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
from dataclasses import dataclass

import numpy as np
from numpy.typing import NDArray
from scipy import ndimage

from core.errors import ReconstructionFailed
from core.params import Parameters
from core.pipeline.planes import PlaneHypothesis

log = logging.getLogger(__name__)

#: Least fraction of all sample area allowed below a floor (or above a
#: ceiling) before it is not the floor: the floor is below almost everything.
MAX_BEYOND_FRACTION = 0.05
#: A wall candidate with more area behind its observed parts than this
#: fraction of its own does not bound the free space.
MAX_BEYOND_RATIO = 0.25
#: How far past a nearer wall's end a ray may pass and still be "through" it, m.
SEEN_THROUGH_MARGIN = 0.3
#: A perpendicular wall this close to a wall's end makes a corner, m.
CORNER_TOLERANCE = 0.3
#: Walls close a side of the footprint when they cover this much of it.
CLOSING_COVERAGE = 0.8
#: Bin and least gap of a wall's observed stretches, m.
SEGMENT_BIN = 0.05
SEGMENT_GAP = 0.3
MIN_SEGMENT = 0.25
#: Bin of the occlusion test behind a wall (along it, and height), m.
OCCLUSION_BIN = 0.1
#: Least wall width, m.
MIN_WALL_WIDTH = 0.3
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
#: Least evidence coverage of a footprint cell for it to be inside the room.
MIN_CELL_COVERAGE = 0.15
#: Raster cell for a wall's observed fraction, m.
WALL_RASTER = 0.1


@dataclass(frozen=True, slots=True)
class WallLine:
    """A wall candidate that bounds the free space: ``aligned[axis] == offset``."""

    axis: int
    offset: float
    inward: int
    span: tuple[float, float]
    tolerance: float
    segments: tuple[tuple[float, float], ...] = ()  # observed stretches along it, m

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

    def contains(self, xy: NDArray[np.float64], margin: float = 0.0) -> NDArray[np.bool_]:
        """Whether aligned (x, y) points lie inside, grown by ``margin`` m. (K, 2) -> (K,)."""
        result = np.zeros(len(xy), dtype=bool)
        for dx in (-margin, margin) if margin else (0.0,):
            for dy in (-margin, margin) if margin else (0.0,):
                i = np.searchsorted(self.xs, xy[:, 0] + dx) - 1
                j = np.searchsorted(self.ys, xy[:, 1] + dy) - 1
                ok = (i >= 0) & (i < self.inside.shape[0]) & (j >= 0) & (j < self.inside.shape[1])
                hit = np.zeros(len(xy), dtype=bool)
                hit[ok] = self.inside[i[ok], j[ok]]
                result |= hit
        return result

    @property
    def area(self) -> float:
        return polygon_area(self.polygon)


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
) -> PlaneHypothesis:
    """The floor: the lowest large horizontal plane with almost nothing below it.

    Parameters
    ----------
    planes_z : hypothesis planes along aligned z
    z : (M,) float64, aligned z of the samples, m
    """
    total = max(float(weights.sum()), 1e-12)
    for plane in planes_z:
        if plane.support < params.min_plane_area:
            continue
        below = float(weights[z < plane.offset - params.outlier_margin].sum()) / total
        if below <= MAX_BEYOND_FRACTION:
            return plane
    sizes = ", ".join(f"{p.support:.2f}" for p in planes_z) or "none"
    raise ReconstructionFailed(
        "no floor found: expected a horizontal plane of at least "
        f"{params.min_plane_area} m^2 below almost every point; horizontal planes seen "
        f"(m^2): {sizes}"
    )


def find_ceiling(
    planes_z: list[PlaneHypothesis],
    z: NDArray[np.float64],
    weights: NDArray[np.float64],
    floor: PlaneHypothesis,
    params: Parameters,
) -> PlaneHypothesis | None:
    """The ceiling: the highest large horizontal plane, a room height above the floor."""
    total = max(float(weights.sum()), 1e-12)
    for plane in reversed(planes_z):
        if plane.support < params.min_plane_area:
            continue
        if plane.offset - floor.offset < params.min_room_height:
            return None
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
    segments = near.segments or (near.span,)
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


def _drop_seen_through(
    candidates: list[WallLine],
    along: list[NDArray[np.float64]],
    viewpoint: tuple[float, float],
) -> list[WallLine]:
    """Drop planes a depth camera saw through an opening of a nearer wall.

    ``along[i]`` holds the coordinates along candidate ``i`` of its samples.
    """
    kept: list[WallLine] = []
    for far, far_along in zip(candidates, along, strict=True):
        samples = np.zeros((len(far_along), 2))
        samples[:, far.axis] = far.offset
        samples[:, 1 - far.axis] = far_along
        through = any(
            seen_through(samples, near, candidates, viewpoint).mean() >= 0.5
            for near in candidates
            if near is not far and near.axis == far.axis and near.inward == far.inward
        )
        if through:
            log.debug("plane %s=%.3f: seen through a nearer wall", "xy"[far.axis], far.offset)
        else:
            kept.append(far)
    return kept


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
) -> list[WallLine]:
    """Tall vertical planes that bound the free space (thesis 4.2.1, 4.4).

    A candidate must rise ``wall_min_height`` above the floor and have
    ``MIN_WALL_WIDTH`` of width; its inward side is the side where the room's
    contents are (the sensor's side, when ``viewpoint``, aligned (x, y), is
    known); it is rejected when another tall parallel candidate stands behind
    most of it, or when much of the scene lies beyond it.
    """
    cos_in = np.cos(np.radians(params.axis_inlier_angle_deg))
    z = aligned[:, 2]
    body = (z > floor_z + 0.1) & (z < top_z - 0.05)
    # Scattered samples (reflections, noise) are not surfaces behind a wall.
    structured_w = weights if planar is None else np.where(planar, weights, 0.0)
    candidates: list[WallLine] = []
    candidate_along: list[NDArray[np.float64]] = []
    for axis in (0, 1):
        other = 1 - axis
        along = np.abs(normals_aligned[:, axis]) >= cos_in
        for plane in planes[axis]:
            if plane.support < params.min_plane_area * 0.5:
                continue
            sel = along & (np.abs(aligned[:, axis] - plane.offset) <= plane.tolerance)
            if sel.sum() < 10:
                continue
            z_lo, z_hi = np.percentile(z[sel], [2, 98])
            t_lo, t_hi = np.percentile(aligned[sel, other], [1, 99])
            # Tall: it rises at least wall_min_height above the floor (what is
            # below may hide behind furniture, what is above may be out of view).
            # A depth frame cuts walls at its border: a plane that leaves the
            # view at its top (or side) may be taller (wider) than seen.
            z_sel, t_sel = z[sel], aligned[sel, other]
            border = at_border[sel] if at_border is not None else np.zeros(len(z_sel), bool)
            top_cut = bool(border[z_sel >= z_hi - CLIP_BAND].any())
            side_cut = bool(border[(t_sel <= t_lo + CLIP_BAND) | (t_sel >= t_hi - CLIP_BAND)].any())
            tall = z_hi - floor_z >= params.wall_min_height or (
                top_cut
                and z_hi - floor_z >= MIN_CLIPPED_WALL_RISE
                and t_hi - t_lo >= MIN_CLIPPED_WALL_WIDTH
            )
            wide = t_hi - t_lo >= MIN_WALL_WIDTH or (side_cut and t_hi - t_lo >= MIN_CLIPPED_WIDTH)
            if not tall or z_hi - z_lo < MIN_WALL_VISIBLE_HEIGHT or not wide:
                log.debug("plane %s=%.3f: not a wall, z %.2f-%.2f, width %.2f", "xy"[axis],
                          plane.offset, z_lo - floor_z, z_hi - floor_z, t_hi - t_lo)
                continue
            in_span = (aligned[:, other] >= t_lo) & (aligned[:, other] <= t_hi) & body
            d = aligned[:, axis] - plane.offset
            pos = float(weights[in_span & (d > 2 * plane.tolerance)].sum())
            neg = float(weights[in_span & (d < -2 * plane.tolerance)].sum())
            if viewpoint is not None:
                # A depth camera stands inside the room: inward is its side.
                inward = 1 if viewpoint[axis] > plane.offset else -1
            else:
                inward = 1 if pos >= neg else -1
            # Nothing can lie behind a wall where the wall itself is: count
            # what lies beyond it behind its observed parts only (what is seen
            # through doors, windows and alcove mouths does not count).
            beyond_side = in_span & (d * inward < -2 * plane.tolerance)
            beyond = _behind_observed(
                aligned[sel][:, [other, 2]], aligned[beyond_side][:, [other, 2]],
                structured_w[beyond_side],
            )
            if beyond > MAX_BEYOND_RATIO * plane.support:
                log.debug("plane %s=%.3f: %.2f m^2 behind its %.2f m^2", "xy"[axis],
                          plane.offset, beyond, plane.support)
                continue
            candidates.append(
                WallLine(axis, plane.offset, inward, (float(t_lo), float(t_hi)), plane.tolerance,
                         _segments(aligned[sel, other]))
            )
            candidate_along.append(aligned[sel, other])
    if viewpoint is not None:
        candidates = _drop_seen_through(candidates, candidate_along, viewpoint)
    walls: list[WallLine] = []
    for wall in candidates:
        shadowed = False
        for other_wall in candidates:
            if other_wall is wall or other_wall.axis != wall.axis:
                continue
            if other_wall.inward != wall.inward:
                continue
            behind = (other_wall.offset - wall.offset) * -wall.inward > 2 * wall.tolerance
            overlap = min(wall.span[1], other_wall.span[1]) - max(wall.span[0], other_wall.span[0])
            # A plane behind most of this one (a wall behind a wardrobe front)
            # shadows it; a niche behind part of a wall does not.
            if behind and overlap > 0.5 * (wall.span[1] - wall.span[0]):
                shadowed = True
                break
        if shadowed:
            log.debug("plane %s=%.3f: shadowed by a plane behind it", "xy"[wall.axis],
                      wall.offset)
        else:
            log.debug("wall line %s=%.3f inward %+d span %.2f..%.2f", "xy"[wall.axis],
                      wall.offset, wall.inward, *wall.span)
            walls.append(wall)
    return walls


def _closes(walls: list[WallLine], t_lo: float, t_hi: float) -> bool:
    """Whether the walls' observed stretches cover most of [t_lo, t_hi]."""
    if t_hi <= t_lo:
        return bool(walls)
    grid = np.linspace(t_lo, t_hi, 200)
    covered = np.zeros(len(grid), dtype=bool)
    for w in walls:
        covered |= w.covers(grid)
    return bool(covered.mean() >= CLOSING_COVERAGE)


def _grid_lines(
    walls: list[WallLine],
    axis: int,
    lo: float,
    hi: float,
    t_range: tuple[float, float],
    gap_edges: bool,
) -> NDArray[np.float64]:
    """Sorted grid lines along ``axis``: the wall offsets, plus the evidence
    extent [lo, hi] on each side that the walls do not close (their observed
    stretches cover less than ``CLOSING_COVERAGE`` of the extent ``t_range``
    along the other axis)."""
    # Of two walls closer than a cell (a pillar before its wall), the one seen
    # over the longer stretch makes the line.
    observed = sorted(
        ((sum(b - a for a, b in w.segments or (w.span,)), w.offset)
         for w in walls if w.axis == axis),
        reverse=True,
    )
    merged: list[float] = []
    for _, value in observed:
        if all(abs(value - v) >= MIN_CELL for v in merged):
            merged.append(value)
    # The edges of the gaps in perpendicular walls (alcove mouths, passages)
    # are where the floor plan may change too.
    if gap_edges:
        edges = sorted(
            {end for w in walls if w.axis != axis
             for (_, a), (b, _) in itertools.pairwise(w.segments) for end in (a, b)}
        )
        merged += [e for e in edges if all(abs(e - v) >= MIN_CELL for v in merged)]
    merged.sort()
    middle = 0.5 * (lo + hi)
    closed_low = _closes(
        [w for w in walls if w.axis == axis and w.inward == 1 and w.offset <= middle], *t_range
    )
    closed_high = _closes(
        [w for w in walls if w.axis == axis and w.inward == -1 and w.offset >= middle], *t_range
    )
    for bound, closed in ((lo, closed_low), (hi, closed_high)):
        if not closed and all(abs(bound - v) >= MIN_CELL for v in merged):
            merged.append(bound)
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


def _behind(wall: WallLine, box: tuple[float, float, float, float]) -> bool:
    """Whether a grid cell lies wholly on the outer side of ``wall`` within its span."""
    x0, x1, y0, y1 = box
    lo, hi = (x0, x1) if wall.axis == 0 else (y0, y1)
    t0, t1 = (y0, y1) if wall.axis == 0 else (x0, x1)
    eps = 1e-9
    beyond = hi <= wall.offset + eps if wall.inward == 1 else lo >= wall.offset - eps
    segments = wall.segments or (wall.span,)
    covered = sum(max(0.0, min(t1, b) - max(t0, a)) for a, b in segments)
    return beyond and covered >= 0.5 * (t1 - t0)


def _through_gap(wall: WallLine, box: tuple[float, float, float, float]) -> bool:
    """Whether a cell lies on the outer side of ``wall`` within its overall extent:
    seen, if at all, through an opening in it."""
    x0, x1, y0, y1 = box
    lo, hi = (x0, x1) if wall.axis == 0 else (y0, y1)
    t0, t1 = (y0, y1) if wall.axis == 0 else (x0, x1)
    eps = 1e-9
    beyond = hi <= wall.offset + eps if wall.inward == 1 else lo >= wall.offset - eps
    covered = min(t1, wall.span[1]) - max(t0, wall.span[0])
    return beyond and covered >= 0.5 * (t1 - t0)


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


def build_footprint(
    walls: list[WallLine],
    evidence_xy: NDArray[np.float64],
    params: Parameters,
    viewpoint: tuple[float, float] | None = None,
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
    # Depth frames split cells at the edges of gaps in walls (what lies beyond
    # a gap was filtered by the camera's rays); clouds judge gaps by _enclosed.
    split = viewpoint is not None
    xs = _grid_lines(walls, 0, float(lo[0]), float(hi[0]), (float(lo[1]), float(hi[1])), split)
    ys = _grid_lines(walls, 1, float(lo[1]), float(hi[1]), (float(lo[0]), float(hi[0])), split)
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
    cx = np.clip(np.round((xs - x0) / res).astype(np.int64), 0, nx)
    cy = np.clip(np.round((ys - y0) / res).astype(np.int64), 0, ny)
    inside = np.zeros((len(xs) - 1, len(ys) - 1), dtype=bool)
    for i in range(len(xs) - 1):
        for j in range(len(ys) - 1):
            block = raster[cx[i] : cx[i + 1], cy[j] : cy[j + 1]]
            covered = block.size > 0 and block.mean() >= MIN_CELL_COVERAGE
            box = (xs[i], xs[i + 1], ys[j], ys[j + 1])
            has_viewpoint = viewpoint is not None and (
                box[0] <= viewpoint[0] <= box[1] and box[2] <= viewpoint[1] <= box[3]
            )
            # Depth frames filtered what was seen through openings already.
            blocked = any(
                _behind(w, box)
                or (viewpoint is None and _through_gap(w, box)
                    and not _enclosed(box, 1 - w.axis, walls))
                for w in walls
            )
            inside[i, j] = (covered or has_viewpoint) and not blocked
    labelled, count = ndimage.label(inside)
    if count == 0:
        raise ReconstructionFailed("no part of the floor plan is covered by floor evidence")
    areas = np.diff(xs)[:, None] * np.diff(ys)[None, :]
    cell_area = ndimage.sum_labels(areas, labelled, index=np.arange(1, count + 1))
    keep = int(np.argmax(cell_area)) + 1
    inside = ndimage.binary_fill_holes(labelled == keep)
    polygon = trace_cells(xs, ys, inside)
    return Footprint(polygon, xs, ys, inside)
