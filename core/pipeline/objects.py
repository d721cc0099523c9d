"""Step 11 of METHOD.md: objects as completed cuboids (thesis chapter 5).

Once floor, walls and ceiling are known, what is left inside the room is
objects. They are found as connected components on a voxel grid (thesis
5.1), split where two objects stand side by side (a stove beside a sink,
which thesis 5.4 could not separate) and where one stands on another (an
item on a table), and fitted with cuboids aligned with the Manhattan frame:
faces where the density along an axis changes sharply (eq. 5.1), completed by
the thesis's rules (5.2): gravity (an object stands on the floor or on the
object below it) and, when only the front is seen, the wall behind it. Curved
things get a tight, low-confidence cuboid flagged ``round``, or stay clutter
when small; objects never cut into walls, floor, ceiling or each other.

All positions here are in the aligned frame, metres.
"""

from __future__ import annotations

import logging
from dataclasses import dataclass

import numpy as np
from numpy.typing import NDArray
from scipy import ndimage
from scipy.sparse import coo_matrix
from scipy.sparse.csgraph import connected_components
from scipy.spatial import cKDTree

from core.params import Parameters
from core.scene import FACE_NAMES, Cuboid, Wall

log = logging.getLogger(__name__)

#: Bin of the density histograms of eq. 5.1, in voxels.
EDGE_BIN_VOXELS = 0.4
#: Least width of each side of a split between two side-by-side objects, m.
MIN_SPLIT_SIDE = 0.25
#: A slice this much emptier than the object's median is a density gap.
DENSITY_GAP = 0.3
#: A support surface (a table top) has at least this many voxels of area...
MIN_SUPPORT_AREA_VOXELS = 8
#: ...and the layers above it hold less than this fraction of its area.
SUPPORT_DROP = 0.4
#: A face is observed when samples cover this fraction of it.
MIN_FACE_COVERAGE = 0.12
#: Normals within this angle of an axis count as Manhattan (shape test), deg.
MANHATTAN_NORMAL_DEG = 20.0
#: Least horizontal size for the shape (box or round) to be judged, m; the
#: confidence of a smaller object is capped here.
ROUND_MIN_SIZE = 0.3
SMALL_OBJECT_CONFIDENCE = 0.6
#: A face snaps to the samples within this far outside / inside its density
#: edge whose normals face along its axis, when there are this many, m.
FACE_SNAP_OUT = 0.03
FACE_SNAP_IN = 0.1
FACE_SNAP_MIN_SAMPLES = 10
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
#: Rays traced for the free space of a depth frame; a slab of a box's growth
#: that is more than this fraction seen-free stops it.
FREE_SPACE_RAYS = 8_000
CARVE_FREE_FRACTION = 0.1
CARVE_MAX_RAY_COS = 0.6
#: A nearer sample within this angle of a line of sight hides what is behind, deg.
OCCLUDER_ANGLE_DEG = 2.0
#: Depth given to an object seen only from the front with no wall behind, m.
DEFAULT_DEPTH = 0.5
#: A box thinner than this in both horizontal directions is a sliver (a door
#: frame's edge, a wall's fringe), not an object, m.
SLIVER = 0.08
#: Parts one above the other whose footprints overlap this much (IoU) are
#: one object.
MERGE_FOOTPRINT_IOU = 0.5
#: An item's columns go on below the support in less than this fraction.
ITEM_CONTINUES = 0.2
#: What stands on a support is at most this wide, m.
ITEM_MAX = 0.8
#: Below this confidence a group of samples is clutter, not an object (a
#: round one below the second).
MIN_OBJECT_CONFIDENCE = 0.1
MIN_ROUND_CONFIDENCE = 0.2
#: Least samples of an object.
MIN_OBJECT_SAMPLES = 30
#: Things under this size across are also split at fine gaps between their
#: samples, at least this wide, with this much on both sides, m.
FINE_GAP_MAX_SIZE = 1.0
FINE_GAP = 0.015
FINE_GAP_MIN_SIDE = 0.05
#: An object's bottom within this of a support's top stands on it, m.
SUPPORT_GAP = 0.25
#: Least size of a cuboid along any axis, m.
MIN_SIZE = 0.02
#: Overlap volumes below this are touching, not intersecting, m^3.
TOUCH_VOLUME = 1e-6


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


def density_edges(
    points: NDArray[np.float64], axis: int, bin_width: float, cell: float, gamma: float
) -> tuple[float, float]:
    """Where an object's density along one axis starts and ends (thesis eq. 5.1).

    The density ``D(x)`` of a slice of width ``bin_width`` is the area the
    object occupies in it (distinct cells of size ``cell`` across the other
    two axes), so a face across the axis and the faces along it weigh by
    their extent, not by how densely they were sampled. From each end, the
    face is the first slice edge where ``|D(x) - D(x + g)|`` exceeds
    ``gamma`` of the typical (median) slice: stray samples beyond a face do
    not move it, and a hollow shell is not mistaken for its densest face.

    Parameters
    ----------
    points : (K, 3) float64, aligned frame, m

    Returns
    -------
    lo, hi : float, m
    """
    coords = points[:, axis]
    lo, hi = float(coords.min()), float(coords.max())
    n_bins = max(1, int(np.ceil((hi - lo) / bin_width)))
    if n_bins < 3:
        return lo, max(hi, lo + MIN_SIZE)
    others = [k for k in range(3) if k != axis]
    slice_index = np.minimum(((coords - lo) / bin_width).astype(np.int64), n_bins - 1)
    uv = np.floor((points[:, others] - points[:, others].min(axis=0)) / cell).astype(np.int64)
    width = int(uv[:, 1].max()) + 1
    keys = np.unique((slice_index * (int(uv[:, 0].max()) + 1) + uv[:, 0]) * width + uv[:, 1])
    density = np.bincount(keys // ((int(uv[:, 0].max()) + 1) * width), minlength=n_bins)
    typical = float(np.median(density[density > 0]))
    threshold = max(1.0, gamma * typical)
    jumps = np.abs(np.diff(np.r_[0, density, 0])) > threshold  # jump k at lo + k * bin_width
    k_lo = int(np.argmax(jumps))
    k_hi = len(jumps) - 1 - int(np.argmax(jumps[::-1]))
    start, end = lo + k_lo * bin_width, lo + k_hi * bin_width
    if end - start < MIN_SIZE:
        return lo, max(hi, lo + MIN_SIZE)
    return start, min(end, hi + bin_width)


def _snap_faces(
    coords: NDArray[np.float64],
    normals: NDArray[np.float64],
    lo: NDArray[np.float64],
    hi: NDArray[np.float64],
) -> None:
    """Put each observed face on its samples: the median of the samples near
    the density edge whose normals face along the axis (in place).

    Eq. 5.1 finds where the density starts, which is the outer tail of the
    noise; the face itself is where its samples are.
    """
    cos = np.cos(np.radians(MANHATTAN_NORMAL_DEG))
    with np.errstate(invalid="ignore"):
        along = np.abs(normals) >= cos
    for axis in range(3):
        c = coords[:, axis]
        for side, edge in ((-1, lo[axis]), (1, hi[axis])):
            inward = (edge - c) * side
            near = along[:, axis] & (inward >= -FACE_SNAP_OUT) & (inward <= FACE_SNAP_IN)
            if near.sum() >= FACE_SNAP_MIN_SAMPLES:
                value = float(np.median(c[near]))
                if side < 0:
                    lo[axis] = min(value, hi[axis] - MIN_SIZE)
                else:
                    hi[axis] = max(value, lo[axis] + MIN_SIZE)


def _split_stacked(mask: NDArray[np.bool_], item_max: int) -> list[NDArray[np.bool_]]:
    """Separate what stands on a support surface (items on a table top).

    The support is the layer of largest area whose next layers hold much
    less; each connected piece above it whose centre lies inside the
    support's outline, and which is clearly smaller than the support and no
    wider than ``item_max`` voxels, is a separate object. A backrest along a
    seat's whole edge is not, nor a table top above its chairs' seats.
    """
    area = mask.sum(axis=(0, 1))
    nz = len(area)
    best = -1
    for z in range(nz - 2):
        above = area[z + 1 : z + 3]
        if (
            area[z] >= MIN_SUPPORT_AREA_VOXELS
            and area[z] >= 0.5 * area.max()
            and above.mean() < SUPPORT_DROP * area[z]
            and mask[:, :, z + 2 :].any()
        ) and (best < 0 or area[z] >= area[best]):
            best = z
    if best < 0:
        return [mask]
    top = mask[:, :, best]
    xs, ys = np.nonzero(top)
    x0, x1, y0, y1 = xs.min(), xs.max(), ys.min(), ys.max()
    upper = mask.copy()
    upper[:, :, : best + 2] = False
    pieces, count = ndimage.label(upper, structure=np.ones((3, 3, 3)))
    rest = mask.copy()
    out: list[NDArray[np.bool_]] = []
    for k in range(1, count + 1):
        piece = pieces == k
        px, py, _ = np.nonzero(piece)
        cx, cy = 0.5 * (px.min() + px.max()), 0.5 * (py.min() + py.max())
        span_x, span_y = px.max() - px.min(), py.max() - py.min()
        small = max(span_x, span_y) + 1 <= item_max and (
            span_x < 0.6 * (x1 - x0 + 1) or span_y < 0.6 * (y1 - y0 + 1)
        )
        # Something flush with two or more sides of the support's outline
        # is the upper part of a taller neighbour, not an item on it.
        flush = (px.min() <= x0) + (px.max() >= x1) + (py.min() <= y0) + (py.max() >= y1)
        # An item ends at the support; the upper part of a taller neighbour
        # goes on below it in the same columns (its front and sides).
        own_columns = piece.any(axis=2)
        below = mask[:, :, max(0, best - 3) : best].all(axis=2) & (best >= 1)
        continues = float((below & own_columns).sum()) / max(1, int(own_columns.sum()))
        if (
            x0 < cx < x1 and y0 < cy < y1 and small and flush <= 1
            and continues < ITEM_CONTINUES
        ):
            # The item's own bottom layer rests in the support's top layer
            # plus one: take its columns down to just above the support.
            columns = piece.any(axis=2)
            above = np.zeros_like(mask)
            above[:, :, best + 1 :] = mask[:, :, best + 1 :] & columns[:, :, None]
            out.append(above)
            rest &= ~above
    if not out:
        return [mask]
    # Above the support, inside its outline, what is not an item is noise on
    # the top or an item's fringe: it must not lift the support's top face.
    inner = np.zeros_like(top)
    inner[x0 + 1 : x1, y0 + 1 : y1] = True
    rest[:, :, best + 1 :] &= ~inner[:, :, None]
    return [rest, *out]


def _split_side_by_side(
    mask: NDArray[np.bool_], voxel: float, jump: float
) -> list[NDArray[np.bool_]]:
    """Split at internal vertical planes and density gaps (thesis 5.4's failure).

    Seen from above, an object is a region of columns of about one top
    height; where the top steps by ``jump`` or more between neighbouring
    columns (a stove beside a taller cabinet: the internal vertical plane),
    the columns fall into separate regions. A region too small to be an
    object (an edge, a handle) joins its nearest large neighbour. Then each
    part is cut again where a slice of it is nearly empty (a density gap).

    Parameters
    ----------
    mask : (nx, ny, nz) bool: the voxels of one connected component
    """
    columns = mask.any(axis=2)
    top = np.where(columns, mask.shape[2] - 1 - np.argmax(mask[..., ::-1], axis=2), -1)
    jump_vox = max(1.0, jump / voxel)
    ids = -np.ones(columns.shape, dtype=np.int64)
    ids[columns] = np.arange(int(columns.sum()))
    edges = []
    for shift in ((1, 0), (0, 1)):
        a = ids[: columns.shape[0] - shift[0], : columns.shape[1] - shift[1]]
        b = ids[shift[0] :, shift[1] :]
        ta = top[: columns.shape[0] - shift[0], : columns.shape[1] - shift[1]]
        tb = top[shift[0] :, shift[1] :]
        ok = (a >= 0) & (b >= 0) & (np.abs(ta - tb) < jump_vox)
        edges.append(np.stack([a[ok], b[ok]], axis=1))
    pairs = np.vstack(edges)
    n = int(columns.sum())
    graph = coo_matrix((np.ones(len(pairs)), (pairs[:, 0], pairs[:, 1])), shape=(n, n))
    _, region = connected_components(graph, directed=False)
    region_map = -np.ones(columns.shape, dtype=np.int64)
    region_map[columns] = region
    sizes = np.bincount(region)
    min_columns = max(4, round((MIN_SPLIT_SIDE / voxel) ** 2 / 4))
    big = sizes >= min_columns
    if big.sum() <= 1:
        return _split_gaps(mask, voxel)
    # Small regions join the nearest large one.
    large = np.where(columns & big[np.maximum(region_map, 0)], region_map, -1)
    _, (ix, iy) = ndimage.distance_transform_edt(large < 0, return_indices=True)
    nearest = large[ix, iy]
    parts: list[NDArray[np.bool_]] = []
    for r in np.flatnonzero(big):
        own = columns & (nearest == r)
        parts.extend(_split_gaps(mask & own[:, :, None], voxel))
    return parts


def _split_gaps(mask: NDArray[np.bool_], voxel: float) -> list[NDArray[np.bool_]]:
    """Cut where a slice of the object's top view is nearly empty (a density gap)."""
    columns = mask.any(axis=2)
    window = max(1, round(MIN_SPLIT_SIDE / voxel))
    for axis in (0, 1):
        count = columns.sum(axis=1 - axis)
        n = len(count)
        for i in range(window, n - window + 1):
            sides = min(np.median(count[i - window : i]), np.median(count[i : i + window]))
            if sides > 0 and min(count[i - 1], count[i]) < DENSITY_GAP * sides:
                first = np.zeros_like(mask)
                second = np.zeros_like(mask)
                if axis == 0:
                    first[:i], second[i:] = mask[:i], mask[i:]
                else:
                    first[:, :i], second[:, i:] = mask[:, :i], mask[:, i:]
                return [*_split_gaps(first, voxel), *_split_gaps(second, voxel)]
    return [mask]


def _split_fine_gaps(points: NDArray[np.float64]) -> list[NDArray[np.bool_]]:
    """Split a small object's samples where a thin empty gap runs across them.

    Only for things under ``FINE_GAP_MAX_SIZE`` across: the gap must be at
    least ``FINE_GAP`` wide with ``FINE_GAP_MIN_SIDE`` of samples on both
    sides. Returns masks over ``points``; one mask when nothing splits.
    """
    extent = np.ptp(points[:, :2], axis=0)
    if float(extent.max()) > FINE_GAP_MAX_SIZE:
        return [np.ones(len(points), dtype=bool)]
    for axis in (0, 1):
        coords = points[:, axis]
        order = np.sort(coords)
        gaps = np.diff(order)
        k = int(np.argmax(gaps))
        if (
            gaps[k] >= FINE_GAP
            and order[k] - order[0] >= FINE_GAP_MIN_SIDE
            and order[-1] - order[k + 1] >= FINE_GAP_MIN_SIDE
        ):
            cut = 0.5 * (order[k] + order[k + 1])
            left = coords < cut
            out: list[NDArray[np.bool_]] = []
            for side in (left, ~left):
                index = np.flatnonzero(side)
                for piece in _split_fine_gaps(points[side]):
                    mask = np.zeros(len(points), dtype=bool)
                    mask[index[piece]] = True
                    out.append(mask)
            return out
    return [np.ones(len(points), dtype=bool)]


def _faces_observed(
    points: NDArray[np.float64], lo: NDArray[np.float64], hi: NDArray[np.float64],
    tolerance: float, cell: float,
) -> list[str]:
    """Faces of the box ``[lo, hi]`` that samples cover (thesis 5.3: observed vs unseen)."""
    observed: list[str] = []
    for axis in range(3):
        others = [k for k in range(3) if k != axis]
        n_cells = np.maximum(1, np.ceil((hi[others] - lo[others]) / cell)).astype(np.int64)
        for side, plane in (("-", lo[axis]), ("+", hi[axis])):
            near = np.abs(points[:, axis] - plane) <= tolerance
            if not near.any():
                continue
            uv = np.floor((points[near][:, others] - lo[others]) / cell).astype(np.int64)
            uv = np.clip(uv, 0, n_cells - 1)
            covered = len(np.unique(uv[:, 0] * n_cells[1] + uv[:, 1]))
            if covered >= MIN_FACE_COVERAGE * n_cells[0] * n_cells[1]:
                observed.append(f"{'xyz'[axis]}{side}")
    return observed


def _wall_behind(
    box: _Box, walls: tuple[Wall, ...], axis: int, side: int, reach: float
) -> Wall | None:
    """The nearest wall facing the box's ``side`` face along ``axis`` within ``reach``."""
    face = box.hi[axis] if side > 0 else box.lo[axis]
    other = 1 - axis
    best: Wall | None = None
    for wall in walls:
        if wall.axis_index != axis or wall.inward != -side:
            continue
        gap = (wall.offset - face) * side
        if -reach * 0.25 <= gap <= reach and min(box.hi[other], wall.end) - max(
            box.lo[other], wall.start
        ) > 0.5 * (box.hi[other] - box.lo[other]) and (
            best is None or abs(wall.offset - face) < abs(best.offset - face)
        ):
            best = wall
    return best


def _carries(support: _Box, box: _Box, points: NDArray[np.float64]) -> bool:
    """Whether ``support``'s top is really under ``box``: its samples at its top
    height cover enough of ``box``'s footprint and a ring around it (the
    footprint itself is hidden under what stands there). Chairs' seats
    half under a table top do not carry it; the table carries the cup.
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


def _merge_stacked_halves(
    boxes: list[_Box], shapes: list[str], manhattan: list[float], params: Parameters
) -> tuple[list[_Box], list[str], list[float]]:
    """One object seen in two parts one above the other (a table top above its
    legs and the chairs' seats, when the legs are hidden) is merged: the upper
    part starts where the lower ends and their footprints mostly coincide.
    An item on a table is far smaller than the table, so it stays apart."""
    merged = True
    while merged:
        merged = False
        for i, upper in enumerate(boxes):
            for j, lower in enumerate(boxes):
                if i == j or abs(upper.lo[2] - lower.hi[2]) > params.object_voxel * 1.5:
                    continue
                overlap = np.maximum(
                    np.minimum(upper.hi[:2], lower.hi[:2]) - np.maximum(upper.lo[:2], lower.lo[:2]),
                    0.0,
                )
                inter = float(np.prod(overlap))
                union = float(np.prod(upper.hi[:2] - upper.lo[:2])) + float(
                    np.prod(lower.hi[:2] - lower.lo[:2])
                ) - inter
                if union <= 0 or inter / union < MERGE_FOOTPRINT_IOU:
                    continue
                lower.lo = np.minimum(lower.lo, upper.lo)
                lower.hi = np.maximum(lower.hi, upper.hi)
                lower.index = np.concatenate([lower.index, upper.index])
                manhattan[j] = max(manhattan[j], manhattan[i])
                if shapes[i] == "box":
                    shapes[j] = "box"
                del boxes[i], shapes[i], manhattan[i]
                merged = True
                break
            if merged:
                break
    return boxes, shapes, manhattan


def _complete(
    boxes: list[_Box], room: RoomBounds, params: Parameters, points: NDArray[np.float64]
) -> None:
    """Thesis 5.2: gravity and walls complete what the sensor did not see."""
    order = sorted(range(len(boxes)), key=lambda i: boxes[i].lo[2])
    for rank, i in enumerate(order):
        box = boxes[i]
        # Gravity: stand on the highest object top below, else on the floor.
        support_z, support = room.floor_z, "floor"
        for j in order[:rank]:
            other = boxes[j]
            overlap = np.minimum(box.hi[:2], other.hi[:2]) - np.maximum(box.lo[:2], other.lo[:2])
            area = float(np.prod(np.maximum(overlap, 0.0)))
            own = float(np.prod(box.hi[:2] - box.lo[:2]))
            if (
                area > 0.3 * own
                and other.hi[2] <= box.lo[2] + params.attach_distance
                and other.hi[2] >= box.lo[2] - SUPPORT_GAP
                and other.hi[2] > support_z
                and _carries(other, box, points)
            ):
                support_z, support = float(other.hi[2]), f"#{j}"
        if support == "floor" and box.lo[2] - room.floor_z > FLOATING:
            # Nothing found under a raised object: the top it rests on may be
            # partly hidden (behind what stands on it). Take the nearest top
            # at its bottom's height and extend that support under it.
            best_gap, best_j = NEAR_SUPPORT, -1
            for j in order[:rank]:
                other = boxes[j]
                if abs(other.hi[2] - box.lo[2]) > params.attach_distance:
                    continue
                # Only a smaller thing rests on a partly hidden top (a cup on
                # a table); a table top does not rest on a chair beside it.
                if np.prod(box.hi[:2] - box.lo[:2]) > 0.5 * np.prod(other.hi[:2] - other.lo[:2]):
                    continue
                gap = np.maximum(np.maximum(other.lo[:2] - box.hi[:2], box.lo[:2] - other.hi[:2]),
                                 0.0)
                if float(gap.max()) < best_gap:
                    best_gap, best_j = float(gap.max()), j
            if best_j >= 0:
                other = boxes[best_j]
                other.lo[:2] = np.minimum(other.lo[:2], box.lo[:2])
                other.hi[:2] = np.maximum(other.hi[:2], box.hi[:2])
                support_z, support = float(other.hi[2]), f"#{best_j}"
        if box.lo[2] - support_z > 1e-9:
            box.inferred.add("z-")
        box.lo[2] = support_z
        box.supported_by = support
        # Walls: a face close to a wall goes against it; an object seen only
        # from the front (thin along an axis) reaches back to the wall behind.
        for axis in (0, 1):
            thin = box.hi[axis] - box.lo[axis] < 2 * params.object_voxel
            for side in (-1, 1):
                face = f"{'xyz'[axis]}{'+' if side > 0 else '-'}"
                back = _is_back(box, axis, side, room)
                near = _wall_behind(box, room.walls, axis, side, params.attach_distance)
                if near is None and thin and back:
                    near = _wall_behind(box, room.walls, axis, side, params.max_attach_depth)
                if near is not None:
                    if side > 0:
                        box.hi[axis] = near.offset
                    else:
                        box.lo[axis] = near.offset
                    box.inferred.add(face)
                    box.attached_to = box.attached_to or near.id
                elif thin and back and room.viewpoint is not None:
                    # Only the front was seen and no wall stands behind it:
                    # give it a furniture's depth, no more than its width.
                    width = box.hi[1 - axis] - box.lo[1 - axis]
                    depth = float(np.clip(width, params.object_voxel * 2, DEFAULT_DEPTH))
                    if side > 0:
                        box.hi[axis] = box.lo[axis] + depth
                    else:
                        box.lo[axis] = box.hi[axis] - depth
                    box.inferred.add(face)
                    box.guessed = True
                    thin = False


def _is_back(box: _Box, axis: int, side: int, room: RoomBounds) -> bool:
    """Whether the ``side`` face along ``axis`` faces away from the sensor (its back)."""
    if room.viewpoint is None:
        return True
    center = 0.5 * (box.lo[axis] + box.hi[axis])
    return bool((center - room.viewpoint[axis]) * side > 0)


def _free_space(
    points: NDArray[np.float64], viewpoint: NDArray[np.float64], voxel: float,
    origin: NDArray[np.float64], dims: NDArray[np.int64],
) -> NDArray[np.bool_]:
    """Voxels the sensor saw through: every ray from the camera to a sample
    crossed free space up to (nearly) the sample (thesis 5.3's voxels)."""
    stride = max(1, len(points) // FREE_SPACE_RAYS)
    targets = points[::stride]
    lengths = np.linalg.norm(targets - viewpoint, axis=1)
    steps = int(np.ceil(float(lengths.max()) / voxel))
    free = np.zeros(tuple(dims), dtype=bool)
    fractions = (np.arange(steps) + 0.5) / steps
    for chunk in np.array_split(fractions, max(1, steps // 16)):
        # Stop a voxel and a half short of each surface.
        along = viewpoint + chunk[:, None, None] * (targets - viewpoint)[None, :, :]
        short = chunk[:, None] * lengths[None, :] < lengths[None, :] - 1.5 * voxel
        cells = np.floor((along[short] - origin) / voxel).astype(np.int64)
        ok = np.all((cells >= 0) & (cells < dims), axis=1)
        free[cells[ok, 0], cells[ok, 1], cells[ok, 2]] = True
    return free


def _carve_into_unseen(
    boxes: list[_Box],
    points: NDArray[np.float64],
    room: RoomBounds,
    params: Parameters,
    at_border: NDArray[np.bool_] | None,
) -> None:
    """A box partly hidden behind something nearer goes on into space the
    camera did not see: its unobserved side faces move outward, a voxel at a
    time, while the space there is hidden behind a nearer sample and not
    seen through (free voxels), at most doubling the box and at most
    ``max_attach_depth``. An occluder's silhouette is not the box's face."""
    if not boxes:
        return
    voxel = params.object_voxel
    viewpoint = np.asarray(room.viewpoint, dtype=np.float64)
    valid = np.isfinite(points).all(axis=1)
    pts = points[valid]
    lo_all = np.minimum(pts.min(axis=0), viewpoint) - voxel
    hi_all = np.maximum(pts.max(axis=0), viewpoint) + voxel
    dims = np.ceil((hi_all - lo_all) / voxel).astype(np.int64) + 1
    if int(np.prod(dims)) > 30_000_000:
        return
    free = _free_space(pts, viewpoint, voxel, lo_all, dims)
    # Directions of the samples from the camera, to ask what lies nearer
    # along a line of sight.
    stride = max(1, len(pts) // FREE_SPACE_RAYS)
    sub = pts[::stride]
    owner = np.full(len(points), -1, dtype=np.int64)
    for k, b in enumerate(boxes):
        owner[b.index] = k
    sub_owner = owner[valid][::stride]
    offsets = sub - viewpoint
    ranges = np.linalg.norm(offsets, axis=1)
    sight = cKDTree(offsets / ranges[:, None])
    chord = 2.0 * np.sin(np.radians(OCCLUDER_ANGLE_DEG) / 2.0)

    def hidden(point: NDArray[np.float64], own: int) -> bool:
        """Whether something else nearer stands on the line of sight to ``point``."""
        ray = point - viewpoint
        distance = float(np.linalg.norm(ray))
        near = np.asarray(sight.query_ball_point(ray / distance, chord), dtype=np.int64)
        if len(near) == 0:
            return False
        others = near[sub_owner[near] != own]
        return bool(np.any(ranges[others] < distance - 2.0 * voxel))

    tolerance = params.plane_tolerance
    max_steps = int(params.max_attach_depth / voxel)
    for number, box in enumerate(boxes):
        observed = set(_faces_observed(points[box.index], box.lo, box.hi, tolerance, voxel))
        # A box the border of the view cuts goes on outside the view.
        cut_by_view = at_border is not None and bool(at_border[box.index].any())
        ray = 0.5 * (box.lo + box.hi) - viewpoint
        ray[2] = 0.0
        ray /= max(float(np.linalg.norm(ray)), 1e-9)
        for axis in (0, 1):
            other = 1 - axis
            for side in (-1, 1):
                face = f"{'xyz'[axis]}{'+' if side > 0 else '-'}"
                if face in observed or face in box.inferred:
                    continue
                # Only the sides, across the line of sight, can be cut by a
                # nearer object's silhouette; the back is always unseen.
                if abs(ray[axis]) > CARVE_MAX_RAY_COS:
                    continue
                lo_c = np.floor((box.lo - lo_all) / voxel).astype(np.int64)
                hi_c = np.ceil((box.hi - lo_all) / voxel).astype(np.int64)
                lo_c = np.clip(lo_c, 0, dims - 1)
                hi_c = np.clip(hi_c, 1, dims)
                moved = 0
                # At most double what was seen: the hidden part is a guess.
                limit = min(max_steps, round((box.hi[axis] - box.lo[axis]) / voxel))
                for step in range(1, limit + 1):
                    layer = (hi_c[axis] - 1 + step) if side > 0 else (lo_c[axis] - step)
                    if not 0 <= layer < dims[axis]:
                        break
                    index: list[slice | int] = [slice(None)] * 3
                    index[axis] = layer
                    index[other] = slice(lo_c[other], hi_c[other])
                    index[2] = slice(lo_c[2], hi_c[2])
                    slab = free[tuple(index)]
                    if slab.size == 0 or slab.mean() > CARVE_FREE_FRACTION:
                        break
                    probes = []
                    for t in (0.1, 0.5, 0.9):
                        for h in (0.1, 0.5, 0.9):
                            probe = box.lo + np.array([t, t, h]) * (box.hi - box.lo)
                            probe[axis] = lo_all[axis] + (layer + 0.5) * voxel
                            probes.append(probe)
                    if not cut_by_view and not any(hidden(probe, number) for probe in probes):
                        break  # not seen, but not hidden either: no evidence
                    moved = step
                if moved:
                    if side > 0:
                        box.hi[axis] += moved * voxel
                    else:
                        box.lo[axis] -= moved * voxel
                    box.inferred.add(face)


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


def find_objects(
    points_aligned: NDArray[np.float64],
    normals_aligned: NDArray[np.float64],
    sigma: NDArray[np.float64],
    candidate: NDArray[np.bool_],
    room: RoomBounds,
    params: Parameters,
    at_border: NDArray[np.bool_] | None = None,
) -> tuple[tuple[Cuboid, ...], NDArray[np.int32]]:
    """Objects among the candidate samples, as completed cuboids (thesis chapter 5).

    Parameters
    ----------
    points_aligned : (K, 3) float64, aligned frame, m: every valid sample
    normals_aligned : (K, 3) float64, aligned frame (NaN where unknown)
    sigma : (K,) float64, m: each sample's expected noise
    candidate : (K,) bool: samples that are not structure nor outliers
    room : RoomBounds
    at_border : (K,) bool, optional: samples at the edge of a depth frame's view

    Returns
    -------
    cuboids : tuple of Cuboid, ids ``object_0``, ...
    object_of_sample : (K,) int32: index into ``cuboids`` of the cuboid each
        sample lies in (samples inside a cuboid, candidate or not), -1 if none
    """
    none = np.full(len(points_aligned), -1, dtype=np.int32)
    index = np.flatnonzero(candidate)
    voxel = params.object_voxel
    if len(index) == 0:
        return (), none
    pts = points_aligned[index]
    origin = pts.min(axis=0) - voxel
    cells = np.floor((pts - origin) / voxel).astype(np.int64)
    dims = cells.max(axis=0) + 2
    if int(np.prod(dims)) > 50_000_000:
        log.warning("object grid of %s voxels is too large; no objects", dims.tolist())
        return (), none
    occupied = np.zeros(tuple(dims), dtype=bool)
    occupied[cells[:, 0], cells[:, 1], cells[:, 2]] = True
    components, _ = ndimage.label(occupied, structure=np.ones((3, 3, 3)))
    part_grid = np.zeros(tuple(dims), dtype=np.int32)
    n_parts = 0
    for k, slices in enumerate(ndimage.find_objects(components), start=1):
        if slices is None:
            continue
        mask = components[slices] == k
        if mask.sum() < params.min_object_voxels:
            continue
        for stacked in _split_stacked(mask, round(ITEM_MAX / voxel)):
            for part in _split_side_by_side(stacked, voxel, params.split_jump):
                labelled, n_pieces = ndimage.label(part, structure=np.ones((3, 3, 3)))
                for piece in range(1, n_pieces + 1):
                    piece_mask = labelled == piece
                    if piece_mask.sum() < params.min_object_voxels:
                        continue
                    n_parts += 1
                    part_grid[slices][piece_mask] = n_parts
    part_of = part_grid[cells[:, 0], cells[:, 1], cells[:, 2]]
    # Small things touching each other (items side by side on a table) are
    # often apart by less than a voxel: look for gaps between their samples.
    for p in range(1, n_parts + 1):
        members = np.flatnonzero(part_of == p)
        if len(members) < 2 * MIN_OBJECT_SAMPLES:
            continue
        for fine in _split_fine_gaps(pts[members])[1:]:
            n_parts += 1
            part_of[members[fine]] = n_parts
    boxes: list[_Box] = []
    shapes: list[str] = []
    manhattan: list[float] = []
    cos_m = np.cos(np.radians(MANHATTAN_NORMAL_DEG))
    bin_width = voxel * EDGE_BIN_VOXELS
    for p in range(1, n_parts + 1):
        members = index[part_of == p]
        if len(members) < MIN_OBJECT_SAMPLES:
            continue
        coords = points_aligned[members]
        lo = np.empty(3)
        hi = np.empty(3)
        for axis in range(3):
            lo[axis], hi[axis] = density_edges(
                coords, axis, bin_width, voxel, params.edge_gamma
            )
        normals = normals_aligned[members]
        _snap_faces(coords, normals, lo, hi)
        if hi[0] - lo[0] < SLIVER and hi[1] - lo[1] < SLIVER:
            continue  # what was seen is a sliver, not an object
        known = np.isfinite(normals[:, 0])
        fraction = (
            float(np.mean(np.abs(normals[known]).max(axis=1) >= cos_m)) if known.any() else 1.0
        )
        # Normals at the sampling scale say little about a small thing's
        # shape: only an object a few cells wide is judged round.
        judged = float(np.min(hi[:2] - lo[:2])) >= ROUND_MIN_SIZE
        shape = "round" if judged and fraction < params.round_fraction else "box"
        if not judged:
            fraction = min(fraction, SMALL_OBJECT_CONFIDENCE)
        if shape == "round" and float(np.prod(hi - lo)) < params.min_round_volume:
            continue  # small and curved: clutter, not forced into a box
        boxes.append(_Box(lo, hi, members, set()))
        shapes.append(shape)
        manhattan.append(fraction)

    boxes, shapes, manhattan = _merge_stacked_halves(boxes, shapes, manhattan, params)
    _complete(boxes, room, params, points_aligned)
    if room.viewpoint is not None:
        _carve_into_unseen(boxes, points_aligned, room, params, at_border)
    for box in boxes:
        _clip_to_room(box, room)
    strength = [float(np.prod(b.hi - b.lo)) * m for b, m in zip(boxes, manhattan, strict=True)]
    _separate(boxes, strength)

    cuboids: list[Cuboid] = []
    kept: list[int] = []
    tolerance = params.plane_tolerance

    def faces_and_confidence(i: int) -> tuple[list[str], float]:
        box = boxes[i]
        band = tolerance + 2.0 * float(np.median(sigma[box.index]))
        seen = _faces_observed(points_aligned[box.index], box.lo, box.hi, band, voxel)
        seen = [f for f in seen if f not in box.inferred]
        confidence = manhattan[i] * (0.5 + 0.5 * min(1.0, len(seen) / 3.0))
        if shapes[i] == "round":
            confidence = min(confidence, 0.4)
        if box.guessed:
            confidence *= 0.5
        return seen, float(np.clip(confidence, 0.0, 1.0))

    for i, box in enumerate(boxes):
        size = box.hi - box.lo
        if np.any(size < MIN_SIZE):
            continue
        thin = min(size[0], size[1]) < 2 * voxel
        if thin and size[2] >= params.wall_min_height and box.attached_to is None:
            continue  # a tall, thin, free-standing surface: a wall fragment
        floor_confidence = MIN_ROUND_CONFIDENCE if shapes[i] == "round" else MIN_OBJECT_CONFIDENCE
        if faces_and_confidence(i)[1] < floor_confidence:
            continue  # too little of a box in it: clutter
        kept.append(i)
    rename = {f"#{i}": f"object_{k}" for k, i in enumerate(kept)}

    def resolve(support: str | None) -> str | None:
        # A dropped support hands its object down to what it stood on.
        seen: set[str] = set()
        while support is not None and support.startswith("#") and support not in rename:
            if support in seen:
                return None
            seen.add(support)
            support = boxes[int(support[1:])].supported_by
        return rename.get(support, support) if support else None

    for k, i in enumerate(kept):
        box = boxes[i]
        supported = resolve(box.supported_by)
        # It stands on its support as that finally is (a dropped support
        # hands it down; separation may have lowered a support's top).
        if supported is None or supported == "floor":
            box.lo[2] = room.floor_z
        else:
            box.lo[2] = min(boxes[kept[int(supported.split("_")[1])]].hi[2], box.hi[2] - MIN_SIZE)
        observed, confidence = faces_and_confidence(i)
        inferred = [f for f in FACE_NAMES if f not in observed]
        cuboids.append(
            Cuboid(
                id=f"object_{k}",
                center=tuple(float(v) for v in 0.5 * (box.lo + box.hi)),  # type: ignore[arg-type]
                size=tuple(float(v) for v in box.hi - box.lo),  # type: ignore[arg-type]
                label="object",
                observed_faces=len(observed),
                confidence=round(confidence, 4),
                attached_to=box.attached_to,
                faces_observed=tuple(observed),
                faces_inferred=tuple(inferred),
                supported_by=supported,
                shape=shapes[i],  # type: ignore[arg-type]
            )
        )
    object_of_sample = none.copy()
    margin = tolerance
    for k, cuboid in enumerate(cuboids):
        lo = cuboid.lo - margin
        hi = cuboid.hi + margin
        inside = np.all((points_aligned >= lo) & (points_aligned <= hi), axis=1)
        object_of_sample[inside & (object_of_sample < 0)] = k
    return tuple(cuboids), object_of_sample
