"""Cutting the room's contents into candidate objects (thesis 5.1, 5.4).

Connected components of a voxel grid are split where one object stands on
another (an item on a table), where two stand side by side (a stove beside a
sink, which thesis 5.4 could not separate) and at thin gaps between a small
thing's samples; eq. 5.1 finds where an object's density starts and ends.
What belongs to one piece of furniture stays one part: a seat's back and
arms, a bed's headboard, a shelf unit's boards and books.
All positions are in the aligned frame, metres.

:func:`segment` is the stage; the others are its steps.
"""

from __future__ import annotations

import logging
from collections.abc import Iterator

import numpy as np
from numpy.lib.stride_tricks import sliding_window_view
from numpy.typing import NDArray
from scipy import ndimage
from scipy.sparse import coo_matrix
from scipy.sparse.csgraph import connected_components

from manhattan_mesh.core.params import Parameters
from manhattan_mesh.core.pipeline.objects.candidate import MIN_SIZE, SEAT_SIZED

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
#: An item's columns go on below the support in less than this fraction.
ITEM_CONTINUES = 0.2
#: A piece above a support too big to be an item, which ends at the support
#: and rises at least this high, m, is a thing standing on it (a shelf unit
#: on a desk), not noise on the top: it becomes a part of its own.
STANDING_MIN_HEIGHT = 0.3
#: What stands on a support is at most this wide, m.
ITEM_MAX = 0.8
#: A part of this top-view area, m^2, or more that fills less than this share
#: of its outline is cut into rectangles, where a cut raises the fill by this.
RECT_MIN_AREA = 0.5
RECT_FILL = 0.6
RECT_GAIN = 0.2
#: Least samples of an object.
MIN_OBJECT_SAMPLES = 30
#: Things under this size across are also split at fine gaps between their
#: samples, at least this wide, with this much on both sides, m.
FINE_GAP_MAX_SIZE = 1.0
FINE_GAP = 0.015
FINE_GAP_MIN_SIDE = 0.05
#: ... and under this high, m: a shelf unit's books leave gaps between its boards.
FINE_GAP_MAX_HEIGHT = 0.8
#: A top that things can stand under (a table's, a desk's) covers at least
#: this much, m^2, and has at least this much room under it, m.
UNDER_TOP_MIN_AREA = 0.2
UNDER_MIN_CLEARANCE = 0.3
#: What stands under such a top without touching its underside (a chair
#: tucked under a table) is its own object when it rises this high, m.
UNDER_MIN_HEIGHT = 0.2
#: A piece under a top that touches its underside is still a thing of its
#: own when it has a seat: a flat layer this far under the top, m, of this
#: area, m^2.
SEAT_BELOW_TOP = 0.15
SEAT_MIN_AREA = 0.06
#: A thing cut from a top is tucked under it when this share of its
#: columns lies under the top.
TUCKED_SHARE = 0.3
#: What spans this share of a top's length and depth below it is its body.
SPANS_TOP = 0.9
#: A top's cells are empty in this many layers above its own.
TOP_OPEN_LAYERS = 3
#: How many tops deep a component is cut (a table row, its chairs, theirs).
UNDER_MAX_DEPTH = 4
#: A support no higher than this above the part's bottom, m, is a seat or a
#: mattress: what runs along one of its edges is its back or headboard.
SEAT_MAX_HEIGHT = 0.6
#: A back rises at most this much above its seat, m, is at most this deep,
#: m, and runs along at least this share of the seat's edge.
BACK_MAX_RISE = 0.7
BACK_MAX_DEPTH = 0.3
BACK_MIN_SPAN = 0.7
#: Voxels of the object grid above which no objects are looked for (memory).
MAX_GRID_VOXELS = 50_000_000

log = logging.getLogger(__name__)


def segment(points: NDArray[np.float64], params: Parameters
            ) -> tuple[list[NDArray[np.int64]], NDArray[np.bool_]]:
    """Cut the candidate samples into parts, one per candidate object (thesis 5.1).

    Connected components of the occupied voxels (26-neighbours) with at
    least ``params.min_object_voxels`` voxels are split where something
    stands under a top without touching it (a chair tucked under a table),
    where one thing stands on another and where two stand side by side;
    small parts are then split at fine gaps between their samples.

    Parameters
    ----------
    points : (M, 3) float64, aligned frame, m
        The candidate samples.
    params : Parameters

    Returns
    -------
    parts : list of (n,) int64
        Each part's samples, ascending indices into ``points``: first the
        parts of the voxel grid, then those split off at fine gaps.
    tucked : (len(parts),) bool
        The parts that were cut from under a top: their boxes may reach
        under it (``constraints.separate``).
    """
    if len(points) == 0:
        return [], np.zeros(0, dtype=bool)
    voxel = params.object_voxel
    origin = points.min(axis=0) - voxel
    cells = np.floor((points - origin) / voxel).astype(np.int64)
    dims = cells.max(axis=0) + 2
    if int(np.prod(dims)) > MAX_GRID_VOXELS:
        log.warning("object grid of %s voxels is too large; no objects", dims.tolist())
        return [], np.zeros(0, dtype=bool)
    part_grid, tucked_parts = _part_grid(cells, dims, params)
    part_of = part_grid[cells[:, 0], cells[:, 1], cells[:, 2]]
    parts = [np.flatnonzero(part_of == p) for p in range(1, len(tucked_parts) + 1)]
    return _split_parts_at_fine_gaps(points, parts, tucked_parts)


def _part_grid(
    cells: NDArray[np.int64], dims: NDArray[np.int64], params: Parameters
) -> tuple[NDArray[np.int32], list[bool]]:
    """The occupied voxels numbered by part (0: in no part), and for each part
    (numbers 1, 2, ...) whether it was cut from under a top.

    Parameters
    ----------
    cells : (M, 3) int64: each sample's voxel on the object grid
    dims : (3,) int64: the grid's size in voxels
    """
    occupied = np.zeros(tuple(dims), dtype=bool)
    occupied[cells[:, 0], cells[:, 1], cells[:, 2]] = True
    components, _ = ndimage.label(occupied, structure=np.ones((3, 3, 3)))
    part_grid = np.zeros(tuple(dims), dtype=np.int32)
    tucked: list[bool] = []
    for k, slices in enumerate(ndimage.find_objects(components), start=1):
        if slices is None:
            continue
        mask = components[slices] == k
        if mask.sum() < params.min_object_voxels:
            continue
        for piece, under in _split_component(mask, params):
            tucked.append(under)
            part_grid[slices][piece] = len(tucked)
    return part_grid, tucked


def _split_component(mask: NDArray[np.bool_], params: Parameters
                     ) -> Iterator[tuple[NDArray[np.bool_], bool]]:
    """The parts of one connected component, each large enough to be an
    object, and whether it was cut from under a top.

    Parameters
    ----------
    mask : (nx, ny, nz) bool: the component's voxels, in its bounding box
    """
    voxel = params.object_voxel
    for unit, under in _split_under(mask, voxel, params.min_object_voxels, UNDER_MAX_DEPTH):
        for stacked in _split_stacked(unit, round(ITEM_MAX / voxel), voxel,
                                      params.min_object_voxels):
            for part in _split_side_by_side(stacked, voxel, params.split_jump):
                labelled, n_pieces = ndimage.label(part, structure=np.ones((3, 3, 3)))
                for piece in range(1, n_pieces + 1):
                    piece_mask = labelled == piece
                    if piece_mask.sum() >= params.min_object_voxels:
                        yield piece_mask, under


def _split_under(mask: NDArray[np.bool_], voxel: float, min_voxels: int, depth: int
                 ) -> list[tuple[NDArray[np.bool_], bool]]:
    """Separate what stands under a top without touching its underside.

    The tops are the layer of largest area with much less above it and at
    least ``UNDER_MIN_CLEARANCE`` of room below (``_top_layer``): each of
    its regions of ``UNDER_TOP_MIN_AREA`` or more, once thin attachments
    are opened away, is a top (one table's, or a row of desks'). Below
    them, each connected piece that does not touch a top's underside (legs,
    side panels and pedestals do), rises ``UNDER_MIN_HEIGHT`` and holds
    ``min_voxels`` is a thing of its own: a chair tucked under a table. It
    takes along what goes on above the tops' height from its own columns,
    outside the tops (the chair's back past the table's edge). Those things
    are cut again in turn (a second desk row joined through its chairs),
    ``depth`` deep.

    Parameters
    ----------
    mask : (nx, ny, nz) bool: the voxels of one connected component
    voxel : float, m: the grid's voxel

    Returns
    -------
    list of (mask, tucked)
        What holds the tops first (``tucked`` False), then each thing cut
        from under them (``tucked`` True); ``[(mask, False)]`` when nothing is.
    """
    t = _top_layer(mask, voxel)
    if t < 0 or depth <= 0:
        return [(mask, False)]
    # A top is open above: what goes on up through its height (a sofa's
    # back, a chair's back past a table's edge) is not top. Where something
    # stands on it (a shelf unit on a desk), its columns are empty below.
    layer = mask[:, :, t - 1 : t + 2].any(axis=2)
    covered = mask[:, :, t + 2 : t + 2 + TOP_OPEN_LAYERS].any(axis=2)
    through = covered & mask[:, :, max(0, t - 1 - TOP_OPEN_LAYERS) : t - 1].any(axis=2)
    opened = ndimage.binary_opening(layer & ~covered, structure=np.ones((3, 3), dtype=bool))
    regions, _ = ndimage.label(opened)
    sizes = np.bincount(regions.ravel())
    tops = np.flatnonzero(sizes * voxel**2 >= UNDER_TOP_MIN_AREA)
    tops = tops[tops > 0]
    if len(tops) == 0:
        return [(mask, False)]
    footprint = ndimage.binary_fill_holes(np.isin(regions, tops) | (layer & covered & ~through))
    # The top's edge: its legs and sides stand in the cells around it.
    edge = ndimage.binary_dilation(footprint, structure=np.ones((3, 3), dtype=bool))
    below = mask.copy()
    below[:, :, t - 1 :] = False
    pieces, _ = ndimage.label(below, structure=np.ones((3, 3, 3)))
    voxels = np.bincount(pieces.ravel())
    beside = mask.copy()
    beside[:, :, : t - 1] = False
    beside &= ~footprint[:, :, None]
    host = mask.copy()
    out: list[tuple[NDArray[np.bool_], bool]] = []
    min_layers = max(2, round(UNDER_MIN_HEIGHT / voxel))
    for k, box_slices in enumerate(ndimage.find_objects(pieces), start=1):
        if (box_slices is None or box_slices[2].stop - box_slices[2].start < min_layers
                or voxels[k] < min_voxels):
            continue
        piece = pieces == k
        if _holds_up(piece, edge, footprint, t, voxel):
            continue
        # What rises on from it outside the tops, in its own columns.
        own = piece.any(axis=2)
        columns = ndimage.binary_dilation(own, structure=np.ones((3, 3), bool))
        joined, _ = ndimage.label(piece | (beside & columns[:, :, None]),
                                  structure=np.ones((3, 3, 3)))
        thing = np.isin(joined, np.unique(joined[piece])) & host
        host &= ~thing
        # Tucked when it is under the top, not only beside it.
        tucked = float((own & footprint).sum()) >= TUCKED_SHARE * float(own.sum())
        out.extend((sub, tucked or inner) for sub, inner in
                   _split_under(thing, voxel, min_voxels, depth - 1))
    if not out:
        return [(mask, False)]
    return [(host, False), *out]


def _holds_up(piece: NDArray[np.bool_], edge: NDArray[np.bool_],
              footprint: NDArray[np.bool_], t: int, voxel: float) -> bool:
    """Whether ``piece``, below the tops at layer ``t``, is part of what holds them up.

    It is when it reaches up under the tops (its layer just under them
    meets their ``edge``: legs, side panels, a pedestal) and either spans
    the tops' whole ``footprint`` (a shelf unit's sides and shelves under
    its top board) or has no seat of its own: a flat layer at least
    ``SEAT_BELOW_TOP`` under the top covering ``SEAT_MIN_AREA`` (a chair
    whose arms reach the table's underside has one; side faces and legs
    are not flat).
    """
    if not (piece[:, :, t - 2] & edge).any():
        return False
    px, py = np.nonzero(piece.any(axis=2))
    fx, fy = np.nonzero(footprint)
    if (np.ptp(px) + 1 >= SPANS_TOP * (np.ptp(fx) + 1)
            and np.ptp(py) + 1 >= SPANS_TOP * (np.ptp(fy) + 1)):
        return True
    low = t - 1 - max(1, round(SEAT_BELOW_TOP / voxel))
    if low <= 0:
        return True
    # A flat cell's column holds little within two layers of it (a side
    # face's holds all five).
    # A seat is one connected patch of such cells in a layer (scattered
    # cells of a thinly sampled side are not).
    window = ndimage.uniform_filter1d(piece.astype(np.float64), 5, axis=2, mode="constant")
    flat = piece & (window * 5 <= 2.5)
    in_layer = np.zeros((3, 3, 3), dtype=bool)
    in_layer[:, :, 1] = True
    patches, n_patches = ndimage.label(flat[:, :, :low], structure=in_layer)
    if n_patches == 0:
        return True
    return int(np.bincount(patches.ravel())[1:].max()) * voxel**2 < SEAT_MIN_AREA


def _top_layer(mask: NDArray[np.bool_], voxel: float) -> int:
    """The layer of a top things may stand under in ``mask``, -1 if none.

    It is the layer of largest area (at least ``UNDER_TOP_MIN_AREA``) whose
    next two layers hold much less (``SUPPORT_DROP``), at least
    ``UNDER_MIN_CLEARANCE`` above the component's bottom.
    """
    area = mask.sum(axis=(0, 1))
    bottom = int(np.argmax(area > 0))
    padded = np.r_[area, 0, 0]
    above = 0.5 * (padded[1:-1] + padded[2:])
    ok = (area * voxel**2 >= UNDER_TOP_MIN_AREA) & (above < SUPPORT_DROP * area)
    ok[: bottom + max(2, round(UNDER_MIN_CLEARANCE / voxel))] = False
    if not ok.any():
        return -1
    return int(np.argmax(np.where(ok, area, -1)))


def _split_parts_at_fine_gaps(
    points: NDArray[np.float64], parts: list[NDArray[np.int64]], tucked: list[bool]
) -> tuple[list[NDArray[np.int64]], NDArray[np.bool_]]:
    """Small things touching each other (items side by side on a table) are
    often apart by less than a voxel: split each part at the gaps between its
    samples. A part keeps its first piece; the others follow all the parts,
    and are tucked when their part was.

    Parameters
    ----------
    points : (M, 3) float64, aligned frame, m
    parts : list of (n,) int64: indices into ``points``
    tucked : whether each part was cut from under a top
    """
    kept: list[NDArray[np.int64]] = []
    split_off: list[NDArray[np.int64]] = []
    split_tucked: list[bool] = []
    for members, under in zip(parts, tucked, strict=True):
        if len(members) < 2 * MIN_OBJECT_SAMPLES:
            kept.append(members)
            continue
        first, *others = _split_fine_gaps(points[members])
        kept.append(members[first])
        split_off.extend(members[piece] for piece in others)
        split_tucked.extend([under] * len(others))
    return kept + split_off, np.array(list(tucked) + split_tucked, dtype=bool)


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


def _split_stacked(mask: NDArray[np.bool_], item_max: int, voxel: float,
                   min_voxels: int) -> list[NDArray[np.bool_]]:
    """Separate what stands on a support surface (items on a table top).

    The support is the layer of largest area whose next layers hold much
    less; each connected piece above it whose centre lies inside the
    support's outline, and which is clearly smaller than the support and no
    wider than ``item_max`` voxels, is a separate object; so is a bigger
    thing that stands on it (``_stands_on``). A backrest along a seat's whole
    edge is not, nor a table top above its chairs' seats.

    Parameters
    ----------
    mask : (nx, ny, nz) bool: the voxels of one connected component
    voxel : float, m: the grid's voxel
    min_voxels : int: the fewest voxels of an object

    Returns
    -------
    masks : list of (nx, ny, nz) bool
        What is left of ``mask`` first, then one mask per item; ``[mask]``
        when nothing stands on a support.
    """
    best = _support_layer(mask)
    if best < 0:
        return [mask]
    top = mask[:, :, best]
    xs, ys = np.nonzero(top)
    x0, x1, y0, y1 = outline = (int(xs.min()), int(xs.max()), int(ys.min()), int(ys.max()))
    upper = mask.copy()
    upper[:, :, : best + 2] = False
    pieces, count = ndimage.label(upper, structure=np.ones((3, 3, 3)))
    rest = mask.copy()
    out: list[NDArray[np.bool_]] = []
    in_back, backs = _back_columns(pieces, count, best, outline, voxel)
    for k in range(1, count + 1):
        if in_back[k - 1]:
            continue
        piece = pieces == k
        if (_is_item(piece, mask, best, outline, item_max)
                or _stands_on(piece, mask, best, outline, voxel, min_voxels)):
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
    rest[:, :, best + 1 :] &= ~(inner & ~backs)[:, :, None]
    return [rest, *out]


def _back_columns(pieces: NDArray[np.int32], count: int, best: int,
                  outline: tuple[int, int, int, int], voxel: float
                  ) -> tuple[list[bool], NDArray[np.bool_]]:
    """Which pieces above the support belong to its own back (see
    :func:`_backs`: the back's pieces and any in their columns), and the
    back's columns (all False when it has none).

    Parameters
    ----------
    pieces : (nx, ny, nz) int32: the pieces above the support, numbered 1..count
    outline : x0, x1, y0, y1, voxels: the support layer's bounding rectangle

    Returns
    -------
    in_back : (count,) bool, piece k at index k - 1
    backs : (nx, ny) bool
    """
    flat, tops = [], []
    for k, (sx, sy, sz) in enumerate(ndimage.find_objects(pieces, max_label=count), start=1):
        own = pieces[sx, sy, sz] == k  # within the piece's bounding box only
        columns = np.zeros(pieces.shape[:2], dtype=bool)
        columns[sx, sy] = own.any(axis=2)
        flat.append(columns)
        tops.append(sz.start + int(np.flatnonzero(own.any(axis=(0, 1))).max()))
    backs = np.zeros(pieces.shape[:2], dtype=bool)
    for columns, flag in zip(flat, _backs(flat, tops, best, outline, voxel), strict=True):
        if flag:
            backs |= columns
    # A piece in the back's columns is part of it too (a fringe of its top).
    return [bool((columns & backs).any()) for columns in flat], backs


def _backs(columns: list[NDArray[np.bool_]], tops: list[int], seat: int,
           outline: tuple[int, int, int, int], voxel: float,
           seat_columns: int | None = None) -> list[bool]:
    """Which of the ``columns`` (pieces seen from above) are a seat's own back:
    a sofa's back and arms, a bed's headboard.

    The seat (its top layer ``seat``) is at seat height, ``SEAT_MAX_HEIGHT``
    above the part's bottom. Its back is the pieces that rise at most
    ``BACK_MAX_RISE`` above it and keep to its rim (within
    ``BACK_MAX_DEPTH`` of ``outline``), when together they run along one
    side of it for ``BACK_MIN_SPAN`` of that side's length; a sparsely seen
    back is several pieces. A shelf unit on a desk's back edge is no back: a
    desk is higher than a seat.

    Parameters
    ----------
    columns : (nx, ny) bool each: the pieces' columns
    tops : each piece's top layer
    seat : int: the seat's top layer (the part's bottom is layer 0)
    outline : x0, x1, y0, y1, voxels: the seat's bounding rectangle
    voxel : float, m
    seat_columns : int, optional: the seat's own columns; a back has fewer
    """
    none = [False] * len(columns)
    if not columns:
        return none
    x0, x1, y0, y1 = outline
    # A back is thin beside its seat: at most a third of the seat's depth.
    depth = max(1, min(round(BACK_MAX_DEPTH / voxel), (min(x1 - x0, y1 - y0) + 1) // 3))
    if (seat + 0.5) * voxel > SEAT_MAX_HEIGHT:
        return none
    rise = seat + round(BACK_MAX_RISE / voxel)
    flags = []
    for piece, top in zip(columns, tops, strict=True):
        cx, cy = np.nonzero(piece)
        to_rim = np.minimum.reduce([cx - x0, x1 - cx, cy - y0, y1 - cy])
        flags.append(top <= rise and bool(np.mean(to_rim < depth) >= 0.9))
    backs = np.zeros_like(columns[0])
    for piece, flag in zip(columns, flags, strict=True):
        if flag:
            backs |= piece
    if seat_columns is not None and backs.sum() > seat_columns:
        return none
    cx, cy = np.nonzero(backs)
    for coords, across, (lo, hi), (a0, a1) in ((cx, cy, (x0, x1), (y0, y1)),
                                               (cy, cx, (y0, y1), (x0, x1))):
        for edge in (lo, hi):
            span = len(np.unique(across[np.abs(coords - edge) < depth]))
            if span >= BACK_MIN_SPAN * (a1 - a0 + 1):
                return flags
    return none


def _support_layer(mask: NDArray[np.bool_]) -> int:
    """The layer of a support surface in ``mask`` (a table top), -1 if none.

    It is the layer of largest area, at least half the largest, whose next
    two layers hold much less and with something above them.

    Parameters
    ----------
    mask : (nx, ny, nz) bool: the voxels of one connected component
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
    return best


def _is_item(
    piece: NDArray[np.bool_],
    mask: NDArray[np.bool_],
    best: int,
    outline: tuple[int, int, int, int],
    item_max: int,
) -> bool:
    """Whether ``piece``, above the support layer ``best``, is an item on it.

    Parameters
    ----------
    piece, mask : (nx, ny, nz) bool: the piece, and the whole component
    outline : x0, x1, y0, y1, voxels: the support layer's bounding rectangle
    item_max : int, voxels: the widest an item may be
    """
    x0, x1, y0, y1 = outline
    px, py, _ = np.nonzero(piece)
    cx, cy = 0.5 * (px.min() + px.max()), 0.5 * (py.min() + py.max())
    span_x, span_y = px.max() - px.min(), py.max() - py.min()
    small = max(span_x, span_y) + 1 <= item_max and (
        span_x < 0.6 * (x1 - x0 + 1) or span_y < 0.6 * (y1 - y0 + 1)
    )
    # Something flush with two or more sides of the support's outline
    # is the upper part of a taller neighbour, not an item on it.
    flush = int(px.min() <= x0) + int(px.max() >= x1) + int(py.min() <= y0) + int(py.max() >= y1)
    return bool(
        x0 < cx < x1 and y0 < cy < y1 and small and flush <= 1
        and _continues_below(piece, mask, best) < ITEM_CONTINUES
    )


def _continues_below(piece: NDArray[np.bool_], mask: NDArray[np.bool_], best: int) -> float:
    """Share of ``piece``'s columns that go on below the support layer ``best``.

    An item ends at the support; the upper part of a taller neighbour goes on
    below it in the same columns (its front and sides).
    """
    own_columns = piece.any(axis=2)
    below = mask[:, :, max(0, best - 3) : best].all(axis=2) & (best >= 1)
    return float((below & own_columns).sum()) / max(1, int(own_columns.sum()))


def _stands_on(piece: NDArray[np.bool_], mask: NDArray[np.bool_], best: int,
               outline: tuple[int, int, int, int], voxel: float, min_voxels: int) -> bool:
    """Whether ``piece`` is a thing too big for an item standing on the support ``best``.

    It ends at the support (``_continues_below``), holds ``min_voxels`` or
    more and rises ``STANDING_MIN_HEIGHT`` above it: a shelf unit on a desk.
    What covers the support's whole outline is the same thing going on
    above one of its own boards (a shelf unit's upper shelves).

    Parameters
    ----------
    piece, mask : (nx, ny, nz) bool: the piece, and the whole component
    outline : x0, x1, y0, y1, voxels: the support layer's bounding rectangle
    voxel : float, m: the grid's voxel
    """
    x0, x1, y0, y1 = outline
    px, py = np.nonzero(piece.any(axis=2))
    covers = (px.min() <= x0 + 1 and px.max() >= x1 - 1
              and py.min() <= y0 + 1 and py.max() >= y1 - 1)
    layers = np.flatnonzero(piece.any(axis=(0, 1)))
    return bool(
        not covers
        and int(piece.sum()) >= min_voxels
        and (layers.max() - best) * voxel >= STANDING_MIN_HEIGHT
        and _continues_below(piece, mask, best) < ITEM_CONTINUES
    )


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
    xs, ys = np.nonzero(columns)
    if max(np.ptp(xs), np.ptp(ys)) * voxel <= SEAT_SIZED:
        return _split_gaps(mask, voxel)  # a chair's back above its seat is one chair
    x0, x1, y0, y1 = int(xs.min()), int(xs.max()), int(ys.min()), int(ys.max())
    top = np.where(columns, mask.shape[2] - 1 - np.argmax(mask[..., ::-1], axis=2), -1)
    # Columns a sparse scan left empty inside the outline take their nearest
    # seen column's top, so that one surface stays one region across holes.
    spanned = ndimage.binary_fill_holes(ndimage.binary_closing(columns, iterations=2)) | columns
    _, (nx_, ny_) = ndimage.distance_transform_edt(~columns, return_indices=True)
    top = np.where(spanned, top[nx_, ny_], -1)
    jump_vox = max(1.0, jump / voxel)
    ids = -np.ones(columns.shape, dtype=np.int64)
    ids[spanned] = np.arange(int(spanned.sum()))
    edges = []
    for shift in ((1, 0), (0, 1)):
        a = ids[: columns.shape[0] - shift[0], : columns.shape[1] - shift[1]]
        b = ids[shift[0] :, shift[1] :]
        ta = top[: columns.shape[0] - shift[0], : columns.shape[1] - shift[1]]
        tb = top[shift[0] :, shift[1] :]
        ok = (a >= 0) & (b >= 0) & (np.abs(ta - tb) < jump_vox)
        edges.append(np.stack([a[ok], b[ok]], axis=1))
    pairs = np.vstack(edges)
    n = int(spanned.sum())
    graph = coo_matrix((np.ones(len(pairs)), (pairs[:, 0], pairs[:, 1])), shape=(n, n))
    _, region = connected_components(graph, directed=False)
    region_map = -np.ones(columns.shape, dtype=np.int64)
    region_map[spanned] = region
    region_map[~columns] = -1
    region = _join_backs(region_map, top, (x0, x1, y0, y1), voxel)
    region_map[columns] = region
    sizes = np.bincount(region)
    min_columns = max(4, round((MIN_SPLIT_SIDE / voxel) ** 2 / 4))
    big = sizes >= min_columns
    if big.sum() <= 1:
        return [q for g in _split_gaps(mask, voxel) for q in _split_to_rectangles(g, voxel)]
    # Small regions join the nearest large one.
    large = np.where(columns & big[np.maximum(region_map, 0)], region_map, -1)
    _, (ix, iy) = ndimage.distance_transform_edt(large < 0, return_indices=True)
    nearest = large[ix, iy]
    parts: list[NDArray[np.bool_]] = []
    for r in np.flatnonzero(big):
        own = columns & (nearest == r)
        parts.extend(q for g in _split_gaps(mask & own[:, :, None], voxel)
                     for q in _split_to_rectangles(g, voxel))
    return parts


def _join_backs(region_map: NDArray[np.int64], top: NDArray[np.int64],
                outline: tuple[int, int, int, int], voxel: float) -> NDArray[np.int64]:
    """The regions of the seen columns, a seat's back and arms joined to it.

    The seat is the largest region whose median column is at seat height;
    its back is found as in :func:`_backs`, each region's top taken as its
    highest column. A part too narrow for a seat before a back (a row of
    cabinets along a wall) has none.

    Parameters
    ----------
    region_map : (nx, ny) int64: each seen column's region, -1 elsewhere
    top : (nx, ny) int64: each column's top layer
    outline : x0, x1, y0, y1, voxels: the part's bounding rectangle

    Returns
    -------
    (n_seen,) int64: the region of each seen column, in ``np.nonzero`` order
    """
    seen = region_map >= 0
    region = region_map[seen]
    labels, inverse = np.unique(region, return_inverse=True)
    x0, x1, y0, y1 = outline
    if len(labels) < 2 or (min(x1 - x0, y1 - y0) + 1) * voxel < 2 * BACK_MAX_DEPTH:
        return region  # a row of cabinets is no seat before a back
    sizes = np.bincount(inverse)
    index = np.arange(len(labels))
    tops = ndimage.maximum(top[seen], inverse, index=index).astype(int)
    levels = ndimage.median(top[seen], inverse, index=index)
    low = np.flatnonzero((levels + 0.5) * voxel <= SEAT_MAX_HEIGHT)
    if len(low) == 0:
        return region
    seat = int(low[np.argmax(sizes[low])])
    others = [r for r in range(len(labels)) if r != seat and levels[r] > levels[seat]]
    flat = []
    for r in others:
        piece = np.zeros_like(seen)
        piece[seen] = inverse == r
        flat.append(piece)
    for r, is_back in zip(others, _backs(flat, [int(tops[r]) for r in others],
                                         round(levels[seat]), outline, voxel,
                                         int(sizes[seat])), strict=True):
        if is_back:
            inverse[inverse == r] = seat
    return inverse


def _split_gaps(mask: NDArray[np.bool_], voxel: float) -> list[NDArray[np.bool_]]:
    """Cut where a slice of the object's top view is nearly empty (a density gap)."""
    columns = mask.any(axis=2)
    window = max(1, round(MIN_SPLIT_SIDE / voxel))
    for axis in (0, 1):
        count = columns.sum(axis=1 - axis)
        n = len(count)
        if n < 2 * window:
            continue
        # For each cut i (window..n - window): the medians of the window before
        # it and of the one after it; the first cut in a gap splits.
        medians = np.median(sliding_window_view(count, window), axis=1)
        cut = np.arange(window, n - window + 1)
        sides = np.minimum(medians[cut - window], medians[cut])
        gap = (sides > 0) & (np.minimum(count[cut - 1], count[cut]) < DENSITY_GAP * sides)
        if gap.any():
            i = int(cut[np.argmax(gap)])
            first = np.zeros_like(mask)
            second = np.zeros_like(mask)
            if axis == 0:
                first[:i], second[i:] = mask[:i], mask[i:]
            else:
                first[:, :i], second[:, i:] = mask[:, :i], mask[:, i:]
            return [*_split_gaps(first, voxel), *_split_gaps(second, voxel)]
    return [mask]


def _split_to_rectangles(mask: NDArray[np.bool_], voxel: float) -> list[NDArray[np.bool_]]:
    """Cut a part whose top view fills its outline poorly into rectangles.

    Desks joined into an L or a U, or a deep cabinet beside a shallow one,
    are one part whose columns fill little of their bounding rectangle. It
    is cut, across x or y, where the two sides' bounding rectangles add up
    to the least area, when that raises the fill by ``RECT_GAIN`` and both
    sides are ``MIN_SPLIT_SIDE`` wide; each side is cut again in turn.

    Parameters
    ----------
    mask : (nx, ny, nz) bool: the voxels of one part
    voxel : float, m: the grid's voxel
    """
    columns: NDArray[np.bool_] = np.asarray(mask.any(axis=2), dtype=bool)
    xs, ys = np.nonzero(columns)
    if len(xs) * voxel**2 < RECT_MIN_AREA:
        return [mask]
    x0, x1, y0, y1 = int(xs.min()), int(xs.max()) + 1, int(ys.min()), int(ys.max()) + 1
    cols = columns[x0:x1, y0:y1]
    n_cols = int(cols.sum())
    fill = n_cols / cols.size
    if fill >= RECT_FILL:
        return [mask]
    side = max(1, round(MIN_SPLIT_SIDE / voxel))
    best: tuple[float, int, int] | None = None
    for axis in (0, 1):
        rows = cols if axis == 0 else cols.T  # rows[i]: the columns at index i along the axis
        n = rows.shape[0]
        if n < 2 * side:
            continue
        present = rows.any(axis=1)
        width = rows.shape[1]
        first = np.where(present, np.argmax(rows, axis=1), width)
        last = np.where(present, width - 1 - np.argmax(rows[:, ::-1], axis=1), -1)
        # Extents across the axis of each side, for a cut before index i.
        lo_a, hi_a = np.minimum.accumulate(first), np.maximum.accumulate(last)
        lo_b = np.minimum.accumulate(first[::-1])[::-1]
        hi_b = np.maximum.accumulate(last[::-1])[::-1]
        cut = np.arange(side, n - side + 1)
        area = (cut * np.maximum(hi_a[cut - 1] - lo_a[cut - 1] + 1, 0)
                + (n - cut) * np.maximum(hi_b[cut] - lo_b[cut] + 1, 0))
        k = int(np.argmin(area))
        if best is None or area[k] < best[0]:
            best = (float(area[k]), axis, int(cut[k]))
    if best is None or n_cols / best[0] < fill + RECT_GAIN:
        return [mask]
    _, axis, i = best
    first_side = np.zeros_like(mask)
    second_side = np.zeros_like(mask)
    origin = x0 if axis == 0 else y0
    if axis == 0:
        first_side[: origin + i], second_side[origin + i :] = mask[: origin + i], mask[origin + i :]
    else:
        first_side[:, : origin + i] = mask[:, : origin + i]
        second_side[:, origin + i :] = mask[:, origin + i :]
    return [*_split_to_rectangles(first_side, voxel), *_split_to_rectangles(second_side, voxel)]


def _split_fine_gaps(points: NDArray[np.float64]) -> list[NDArray[np.bool_]]:
    """Split a small object's samples where a thin empty gap runs across them.

    Only for things under ``FINE_GAP_MAX_SIZE`` across: the gap must be at
    least ``FINE_GAP`` wide with ``FINE_GAP_MIN_SIDE`` of samples on both
    sides. Returns masks over ``points``; one mask when nothing splits.
    """
    extent = np.ptp(points, axis=0)
    if float(extent[:2].max()) > FINE_GAP_MAX_SIZE or float(extent[2]) > FINE_GAP_MAX_HEIGHT:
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


__all__ = ["EDGE_BIN_VOXELS", "MIN_OBJECT_SAMPLES", "density_edges", "segment"]
