"""Which Manhattan axis is up, with a confidence (METHOD.md step 7: *up*, not just the vertical).

The frame gives three perpendicular directions; gravity picks one of the six
signed axes. No single score decides: each piece of gravity evidence the
scene holds is a *cue* that rates the six candidates on its own bounded
scale, and the cues are added:

- **support**: things rest on the floor. The room's contents (what is off
  every large plane) fall into connected clusters; under the true up almost
  every cluster reaches down to the floor plane, and few touch a wall or the
  ceiling without touching the floor (nothing hangs from a wall). Under a
  wrong up the free-standing furniture "hangs" from a wall.
- **mass**: the contents sit low between floor and ceiling.
- **tops**: horizontal surfaces of the contents at table and seat heights.
- **pair**: floor and ceiling are the widest pair of parallel planes.
- **height**: a room is 2-5 m high (whole-room clouds only; a corridor is
  narrower, a hall longer).
- **beyond**: nothing lies below the floor; what is seen through a window or
  a door lies beyond a wall.
- **camera**: a depth camera (a depth map, or an organised cloud, which is
  in its camera's frame) is held roughly upright, its -y up; it sees
  horizontal surfaces from above (**facing**), and the floor under it
  (**floor_view**).
- **axes**: a cloud whose own axes are nearly Manhattan usually has +z (or
  +y, the graphics convention) up.
- **openings**: doors, passages and the shadows of furniture leave the
  walls' band along the floor empty, not the band along the ceiling
  (whole-room clouds; it only ranks the two signs of an axis).

The contents cues (support, mass, tops) count as much as there are
contents: a few stray samples in an empty room say little. Pieces of an
inner plane that run from one end of the scene to the other (an alcove's
back wall from floor to ceiling, a second room's lower ceiling from wall to
wall) are structure, never a table top.

The sum (in nats) is turned into a distribution over the six candidates by a softmax;
the winner's probability is ``confidence``, the second best is the
runner-up. The priors (camera, axes) are bounded like every other cue, so
evidence can overrule them.
"""

from __future__ import annotations

from dataclasses import dataclass, field

import numpy as np
from numpy.typing import NDArray
from scipy import ndimage

from manhattan_mesh.core.pipeline.planes import PlaneHypothesis

#: Camera "up" in the camera frame (x right, y down, z forward).
UP_CAM = np.array([0.0, -1.0, 0.0])
#: Distance from the room's bounds inside which samples count as contents, m.
SHELL_MARGIN = 0.15
#: Voxel of the contents' connected clusters, m.
CLUSTER_VOXEL = 0.1
#: A cluster whose extent comes this close to a bounding plane touches it, m.
TOUCH_DISTANCE = 0.2
#: A cluster is a thing (not the fringe of a plane, not scattered noise) when it
#: is this thick along every axis, m, and covers this much surface, m^2.
MIN_THING_EXTENT = 0.15
MIN_THING_AREA = 0.05
#: Heights of table tops and seats above the floor, m.
TOP_HEIGHTS = (0.35, 1.15)
#: Floor-to-ceiling heights of rooms, m, and the soft margin beyond them.
ROOM_HEIGHTS = (2.0, 5.0)
ROOM_HEIGHT_MARGIN = 0.5
#: Share of the scene beyond a floor that rules it out.
BEYOND_SHARE = 0.05
#: A bound is at least this share of the largest plane across its axis: a
#: patch of outliers whose normals happen to agree is nobody's floor.
BOUND_MIN_SHARE = 0.02
#: Grid of a plane's connected pieces, m: a piece of a plane that runs from
#: one bound of the scene to the opposite one (an alcove's back wall from floor
#: to ceiling, a partition from wall to wall) is structure, not a top.
PIECE_CELL = 0.1
#: In a whole-room cloud the contents cues (support, mass) count in full from
#: this much contents, m^2 (a chair); less is weak evidence, and none is none.
CONTENT_FULL_AREA = 1.0
#: The tops cue counts in full from this much top surface, m^2 (a small table).
TOPS_FULL_AREA = 0.5
#: Angular scale of the input-axes prior, degrees.
AXES_PRIOR_DEG = 12.0
#: Normals within this angle of an axis count for the facing cue, degrees.
FACING_DEG = 20.0
#: Below this confidence the evidence for up is weak and the user is told.
WEAK_CONFIDENCE = 0.9
#: Spread of a camera's tilt from upright (pitch, roll), degrees: the camera
#: prior's log-likelihood is -(angle / CAMERA_TILT_DEG)^2 / 2.
CAMERA_TILT_DEG = 25.0
#: Share of camera poses that are anyhow, not near upright (the prior's tail).
CAMERA_ANY_POSE = 0.1
#: A floor below a depth camera lies at least this far below it, m.
MIN_CAMERA_HEIGHT = 0.25

#: Weight of the posed cameras' cue (a fused sequence): the mean over its
#: cameras of the camera prior's log-likelihood, so many frames weigh as one
#: camera's pose does in a depth frame (4 nats there), a little more, as the
#: mean of many poses is steadier than one. Zero for every other input.
POSES_WEIGHT = 6.0

#: Weight of each cue, in nats per unit of the cue (a cue's values are in
#: [-1, 1] or [0, 1]; the camera prior is a log-likelihood already). The
#: whole-room cues describe a room a scan went all around; a depth frame's
#: view cuts the room, so there they count little, and the camera's pose
#: and the floor under it count most. The clouds' weights minimise the
#: log-loss of the true up on 200 family clouds of seed 1 (the axes prior
#: held at 1.5 or less, every weight at most 6). The openings cue weighs 0.5:
#: at 1.0 the log-loss is a little lower on seeds 0 and 1, but seed 2 gets a
#: wrong answer at 0.9 confidence. With it and the contents cues scaled by the
#: contents' amount, the family's clouds of seeds 0/1/2 give 7/8/8 wrong of 200
#: each (12/10/14 before), none at 0.9 confidence or more.
CUE_WEIGHTS: dict[str, dict[str, float]] = {
    "points": {
        "support": 6.0, "mass": 1.0, "tops": 1.3, "pair": 3.4, "height": 6.0,
        "beyond": 6.0, "axes": 1.5, "openings": 0.5, "poses": POSES_WEIGHT,
    },
    "depth": {
        "mass": 2.0, "pair": 4.0, "beyond": 4.0, "camera": 4.0, "facing": 1.0,
        "floor_view": 0.5,
    },
}
CUE_NAMES = ("support", "mass", "tops", "pair", "height", "beyond", "camera", "facing",
             "floor_view", "axes", "openings", "poses")


@dataclass(frozen=True, slots=True)
class UpDecision:
    """Which signed axis of the frame is up, how sure, and why.

    ``scores`` are the combined cue scores of the six candidates in the
    order (axis 0 +, axis 0 -, axis 1 +, axis 1 -, axis 2 +, axis 2 -);
    ``cues`` the per-cue values in the same order.
    """

    axis: int
    sign: int
    scores: tuple[float, ...]
    source: str
    warning: str | None = None
    confidence: float = 1.0
    runner_up: tuple[int, int] | None = None
    runner_up_confidence: float | None = None
    cues: dict[str, tuple[float, ...]] = field(default_factory=dict)
    #: The frame whose rows ``axis`` and ``runner_up`` index (input frame).
    candidate_frame: NDArray[np.float64] | None = None


def _bounds(
    coords: NDArray[np.float64],
    weights: NDArray[np.float64],
    axis_planes: list[PlaneHypothesis],
    min_support: float,
) -> tuple[PlaneHypothesis | None, PlaneHypothesis | None]:
    """The planes that bound the scene along one axis, at its low and high ends.

    A bound is the outermost big plane on its side with (almost) nothing
    beyond it: floor, ceiling and walls are; a table top, with the room
    above it, is not.
    """
    largest = max((p.support for p in axis_planes), default=0.0)
    big = [p for p in axis_planes
           if p.support >= max(min_support, BOUND_MIN_SHARE * largest)]
    total = max(float(weights.sum()), 1e-12)

    def beyond_share(plane: PlaneHypothesis, sign: int) -> float:
        beyond = (coords - plane.offset) * sign < -2 * plane.tolerance
        return float(weights[beyond].sum()) / total

    lo = big[0] if big and beyond_share(big[0], 1) <= BEYOND_SHARE else None
    hi = big[-1] if big and beyond_share(big[-1], -1) <= BEYOND_SHARE else None
    if lo is not None and lo is hi:
        # One plane with nothing on either side of it: the side the samples are not on.
        above = float(weights[coords > lo.offset].sum())
        if above >= 0.5 * float(weights.sum()):
            hi = None
        else:
            lo = None
    return lo, hi


def _on_big_planes(
    aligned: NDArray[np.float64],
    planes: list[list[PlaneHypothesis]],
    min_support: float,
) -> NDArray[np.bool_]:
    """Samples within tolerance of any big hypothesis plane (walls, floor, ceiling, ...)."""
    on = np.zeros(len(aligned), dtype=bool)
    for axis, axis_planes in enumerate(planes):
        for plane in axis_planes:
            if plane.support >= min_support:
                on |= np.abs(aligned[:, axis] - plane.offset) <= plane.tolerance
    return on


def _clusters(
    aligned: NDArray[np.float64], weights: NDArray[np.float64]
) -> tuple[NDArray[np.float64], NDArray[np.float64], NDArray[np.float64], NDArray[np.int64]]:
    """Connected clusters of samples on a ``CLUSTER_VOXEL`` grid (26-connected).

    Returns
    -------
    lo, hi : (C, 3) float64, aligned frame, m: each cluster's extent
    weight : (C,) float64, m^2
    label : (M,) int64: the cluster of each sample
    """
    if len(aligned) == 0:
        return np.zeros((0, 3)), np.zeros((0, 3)), np.zeros(0), np.zeros(0, dtype=np.int64)
    origin = aligned.min(axis=0)
    cells = np.floor((aligned - origin) / CLUSTER_VOXEL).astype(np.int64)
    shape = tuple(int(n) for n in cells.max(axis=0) + 1)
    grid = np.zeros(shape, dtype=bool)
    grid[cells[:, 0], cells[:, 1], cells[:, 2]] = True
    labelled, count = ndimage.label(grid, structure=np.ones((3, 3, 3), dtype=bool))
    label: NDArray[np.int64] = (labelled[cells[:, 0], cells[:, 1], cells[:, 2]] - 1).astype(
        np.int64
    )
    weight = np.bincount(label, weights=weights, minlength=int(count)).astype(np.float64)
    lo, hi = _extents(label, aligned, int(count))
    return lo, hi, weight, label


def _extents(label: NDArray[np.int64], coords: NDArray[np.float64],
             count: int) -> tuple[NDArray[np.float64], NDArray[np.float64]]:
    """(count, k) lowest and highest ``coords`` (M, k) of the samples of each label 0..count-1."""
    lo = np.full((count, coords.shape[1]), np.inf)
    hi = np.full((count, coords.shape[1]), -np.inf)
    for k in range(coords.shape[1]):
        np.minimum.at(lo[:, k], label, coords[:, k])
        np.maximum.at(hi[:, k], label, coords[:, k])
    return lo, hi


def up_cues(
    aligned_from_input: NDArray[np.float64],
    points: NDArray[np.float64],
    weights: NDArray[np.float64],
    planes: list[list[PlaneHypothesis]],
    *,
    min_support: float,
    whole_room: bool,
    camera: bool,
    normals: NDArray[np.float64] | None = None,
    planar: NDArray[np.bool_] | None = None,
    cameras_up: NDArray[np.float64] | None = None,
    coverage: float = 1.0,
) -> dict[str, NDArray[np.float64]]:
    """Every cue's rating of the six signed axes (see the module docstring).

    Parameters
    ----------
    aligned_from_input : (3, 3) float64, rows the candidate axes, input frame
    points : (M, 3) float64, input frame, m
    weights : (M,) float64, m^2
    planes : per-axis hypothesis planes in the frame ``aligned_from_input``
    whole_room : the samples are a whole-room scan (an unorganised cloud)
    camera : the input frame is a camera's (depth maps, organised clouds)
    normals : (M, 3) float64, input frame, optional; oriented toward the sensor when
        ``camera``
    planar : (M,) bool, optional: the sample's normal is reliable; scattered
        samples (outliers seen through a window, noise) are no one's contents
    cameras_up : (V, 3) float64, input frame, optional: the up (-y) of each
        camera that saw the samples (a fused posed sequence), unit vectors
    coverage : float, 0-1: how far round the room the samples' views looked
        (a fused sequence's, ``ViewEvidence.coverage``); the contents' cues
        (support, mass) describe a whole room and weigh by it

    Returns
    -------
    dict of (6,) float64, candidates ordered (0+, 0-, 1+, 1-, 2+, 2-)
    """
    r = aligned_from_input
    aligned = points @ r.T
    normals_aligned = None if normals is None else normals @ r.T
    # What lies beyond a plane counts when it is a surface; scattered samples
    # (outliers in the air, noise) are nobody's floor or wall.
    surface_w = weights if planar is None else np.where(planar, weights, 0.0)
    total_w = max(float(surface_w.sum()), 1e-12)
    bounds = [_bounds(aligned[:, a], surface_w, planes[a], min_support) for a in range(3)]
    extents = []
    for a in range(3):
        lo_p, hi_p = bounds[a]
        coords = aligned[:, a] if planar is None or not planar.any() else aligned[planar, a]
        lo_q, hi_q = np.percentile(coords, [2, 98])
        extents.append((lo_p.offset if lo_p else float(lo_q), hi_p.offset if hi_p else float(hi_q)))

    interior = np.ones(len(aligned), dtype=bool)
    for a, (lo, hi) in enumerate(extents):
        interior &= (aligned[:, a] > lo + SHELL_MARGIN) & (aligned[:, a] < hi - SHELL_MARGIN)
    # The contents: off the scene's bounding planes (floor, ceiling, outer
    # walls). Other big planes stay: a cabinet's front is a big plane too. The
    # pieces of inner planes that run from bound to bound are structure: they
    # are nobody's top.
    bounding = [[p for p in bounds[a] if p is not None] for a in range(3)]
    content = interior & ~_on_big_planes(aligned, bounding, min_support)
    # (Only whole-room clouds weigh tops.)
    spanning = (_spanning_pieces(aligned, planes, bounding, extents, min_support) if whole_room
                else np.zeros(len(aligned), dtype=bool))
    if planar is not None:
        content &= planar
    c_lo, c_hi, c_w, c_label = _clusters(aligned[content], weights[content])
    # Things, not the fringe of a plane or scattered noise.
    things = ((c_hi - c_lo).min(axis=1) >= MIN_THING_EXTENT) & (c_w >= MIN_THING_AREA)
    content[np.flatnonzero(content)[~things[c_label]]] = False
    c_lo, c_hi, c_w = c_lo[things], c_hi[things], c_w[things]
    content_w = max(float(c_w.sum()), 1e-12)
    # In a whole room, evidence from the contents is as strong as there are
    # contents (a depth frame's view holds little of them by nature).
    # A fused map of a few views looking one way is no whole room either: what
    # touches its bounds is what those views cut (a cabinet against the only
    # wall they saw, with little floor), as in a depth frame.
    content_trust = (min(1.0, float(c_w.sum()) / CONTENT_FULL_AREA) * coverage if whole_room
                     else 1.0)

    # touches[a, side]: each cluster comes within TOUCH_DISTANCE of that bound.
    touches = np.zeros((3, 2, len(c_w)), dtype=bool)
    for a in range(3):
        lo_p, hi_p = bounds[a]
        if lo_p is not None:
            touches[a, 0] = c_lo[:, a] <= lo_p.offset + TOUCH_DISTANCE
        if hi_p is not None:
            touches[a, 1] = c_hi[:, a] >= hi_p.offset - TOUCH_DISTANCE
    any_touch = touches.reshape(6, -1).any(axis=0)

    cues = {name: np.zeros(6) for name in CUE_NAMES}
    pair = np.array([sum(p.support for p in bounds[a] if p is not None) for a in range(3)])
    pair = pair / max(float(pair.max()), 1e-12)
    content_z = aligned[content]
    content_spanning = spanning[content]
    content_n = None if normals_aligned is None else normals_aligned[content]
    for a in range(3):
        lo, hi = extents[a]
        span = max(hi - lo, 1e-6)
        height = hi - lo
        height_cue = 0.0
        if whole_room and bounds[a][0] is not None and bounds[a][1] is not None:
            below = max(ROOM_HEIGHTS[0] - height, 0.0)
            above = max(height - ROOM_HEIGHTS[1], 0.0)
            height_cue = -min(1.0, max(below, above) / ROOM_HEIGHT_MARGIN)
        t = (content_z[:, a] - lo) / span
        low_minus_high = float(
            weights[content][t < 0.5].sum() - weights[content][t >= 0.5].sum()
        ) / content_w
        for side, sign in ((0, 1), (1, -1)):
            k = 2 * a + side
            floor_touch = touches[a, side]
            support = float(c_w[floor_touch].sum()) / content_w
            hanging = float(c_w[any_touch & ~floor_touch].sum()) / content_w
            cues["support"][k] = content_trust * (support - hanging)
            cues["mass"][k] = content_trust * sign * low_minus_high
            cues["pair"][k] = pair[a]
            cues["height"][k] = height_cue
            floor_plane = bounds[a][side]
            if floor_plane is not None:
                beyond = (aligned[:, a] - floor_plane.offset) * sign < -2 * floor_plane.tolerance
                share = float(surface_w[beyond].sum()) / total_w
                cues["beyond"][k] = -min(1.0, share / BEYOND_SHARE)
                # Tops: content surfaces across this axis at table and seat heights.
                rise = (content_z[:, a] - floor_plane.offset) * sign
                tops = (rise >= TOP_HEIGHTS[0]) & (rise <= TOP_HEIGHTS[1])
                if content_n is not None:
                    tops &= _across(content_n, a)
                tops &= ~content_spanning
                cues["tops"][k] = float(weights[content][tops].sum())
            if camera:
                tilt = float(np.degrees(np.arccos(np.clip((sign * r[a]) @ UP_CAM, -1.0, 1.0))))
                # Mostly within a few tens of degrees of upright, sometimes
                # anyhow (a camera looking down at the floor): a heavy tail.
                cues["camera"][k] = float(np.log(
                    (1.0 - CAMERA_ANY_POSE) * np.exp(-0.5 * (tilt / CAMERA_TILT_DEG) ** 2)
                    + CAMERA_ANY_POSE))
                # A floor under the camera: a large plane below it with nothing beyond.
                cues["floor_view"][k] = float(
                    floor_plane is not None and floor_plane.offset * sign < -MIN_CAMERA_HEIGHT
                )
            else:
                cues["axes"][k] = _axes_prior(sign * r[a])
    cues["tops"] = cues["tops"] / max(float(cues["tops"].max()), TOPS_FULL_AREA)
    if normals_aligned is not None and camera:
        dots = normals_aligned
        for a in range(3):
            along = np.abs(dots[:, a]) >= np.cos(np.radians(FACING_DEG))
            w_along = weights[along]
            if w_along.sum() > 0:
                facing = float(np.sign(dots[along, a]) @ w_along / w_along.sum())
                cues["facing"][2 * a] = facing
                cues["facing"][2 * a + 1] = -facing
    if cameras_up is not None and len(cameras_up):
        cues["poses"] = _poses_cue(r, cameras_up)
    if whole_room:
        cues["openings"] = _openings_cue(aligned, surface_w > 0, normals_aligned, bounding,
                                         extents)
    return cues


#: Cells of a wall's occupancy grid, m, and the bands along its bottom and top edges, m.
OPENING_CELL = 0.1
OPENING_BAND = 0.3
#: A wall is dense enough to show an opening when this share of the cells
#: between its bands is occupied (an empty band is then no accident of sampling).
OPENING_MIN_FILL = 0.7
#: Columns of empty band that make the cue half-sure (0.5 m of door).
OPENING_HALF = 5.0
#: A wall's samples for its occupancy: within this many plane tolerances (a
#: bent wall leaves its plane's band near its ends).
OPENING_REACH = 3.0


def _openings_cue(
    aligned: NDArray[np.float64],
    planar: NDArray[np.bool_],
    normals_aligned: NDArray[np.float64] | None,
    bounding: list[list[PlaneHypothesis]],
    extents: list[tuple[float, float]],
) -> NDArray[np.float64]:
    """Openings in the walls reach the floor, not the ceiling (sign only).

    For each candidate up axis ``a``, every bounding plane across another axis
    is a wall; on its occupancy grid (along the wall x along ``a``), a column
    whose band next to one end of ``a`` is empty while the wall is there
    above it is an opening at that end: a door, a passage, the shadow of
    furniture against the wall. Doors and shadows are at the floor; windows
    reach neither band. The cue only ranks the two signs of an axis: the
    side with fewer openings at its floor loses ``2 |g|``, the other keeps 0,
    so it never lifts an axis over another.

    Parameters
    ----------
    aligned : (M, 3) float64, candidate frame, m
    planar : (M,) bool: samples of surfaces
    normals_aligned : (M, 3) float64, candidate frame, optional: a wall's samples
        face across it (the floor under a door is no part of the wall)
    extents : per axis (low, high) end of the scene, m
    """
    # Each wall's samples (they serve the two candidate axes along the wall).
    walls = []
    for b in range(3):
        facing = planar if normals_aligned is None else planar & _across(normals_aligned, b)
        for wall in bounding[b]:
            on = facing & (np.abs(aligned[:, b] - wall.offset) <= OPENING_REACH * wall.tolerance)
            walls.append((b, aligned[on]))
    cue = np.zeros(6)
    for a in range(3):
        low = high = 0.0
        lo_a, hi_a = extents[a]
        if hi_a - lo_a < 3 * OPENING_BAND:
            continue
        n_rows = int(np.ceil((hi_a - lo_a - 2 * OPENING_BAND) / OPENING_CELL))
        for b, samples in walls:
            if b == a:
                continue
            c = 3 - a - b
            n_cols = int(np.ceil((extents[c][1] - extents[c][0]) / OPENING_CELL))
            if n_cols < 1:
                continue
            col = np.floor((samples[:, c] - extents[c][0]) / OPENING_CELL).astype(np.int64)
            height = samples[:, a] - lo_a
            ok = (col >= 0) & (col < n_cols)
            col, height = col[ok], height[ok]
            # Each column's band along each end of the axis, and the cells between.
            in_low = height < OPENING_BAND
            in_high = (hi_a - lo_a) - height < OPENING_BAND
            row = np.floor((height - OPENING_BAND) / OPENING_CELL).astype(np.int64)
            middle = ~in_low & ~in_high & (row >= 0) & (row < n_rows)
            grid = np.zeros((n_cols, n_rows), dtype=bool)
            grid[col[middle], row[middle]] = True
            present = grid.any(axis=1)
            if not present.any() or grid[present].mean() < OPENING_MIN_FILL:
                continue
            low_seen = np.bincount(col[in_low], minlength=n_cols) > 0
            high_seen = np.bincount(col[in_high], minlength=n_cols) > 0
            low += float((present & ~low_seen).sum())
            high += float((present & ~high_seen).sum())
        g = (low - high) / (low + high + OPENING_HALF)
        cue[2 * a] = 2 * min(g, 0.0)
        cue[2 * a + 1] = -2 * max(g, 0.0)
    return cue


def _spanning_pieces(
    aligned: NDArray[np.float64],
    planes: list[list[PlaneHypothesis]],
    bounding: list[list[PlaneHypothesis]],
    extents: list[tuple[float, float]],
    min_support: float,
) -> NDArray[np.bool_]:
    """Samples of big inner planes' pieces that run from one bound of the scene to the other.

    Each big plane that is not a bound is cut into connected pieces on a
    ``PIECE_CELL`` grid in the plane; a piece whose extent along an in-plane
    axis reaches both ends of the scene on that axis (``extents``, within
    ``TOUCH_DISTANCE``) is structure whichever axis is up: a wall of an
    alcove or a partition (floor to ceiling), or a second room's lower
    ceiling (wall to wall).

    Parameters
    ----------
    aligned : (M, 3) float64, candidate frame, m
    extents : per axis (low, high) end of the scene, m, candidate frame
    """
    out = np.zeros(len(aligned), dtype=bool)
    for a, axis_planes in enumerate(planes):
        for plane in axis_planes:
            if plane.support < min_support or any(plane is b for b in bounding[a]):
                continue
            on = np.flatnonzero(np.abs(aligned[:, a] - plane.offset) <= plane.tolerance)
            if len(on) == 0:
                continue
            uv_axes = [b for b in range(3) if b != a]
            uv = aligned[on][:, uv_axes]
            origin = uv.min(axis=0)
            cells = np.floor((uv - origin) / PIECE_CELL).astype(np.int64)
            grid = np.zeros(tuple(int(n) for n in cells.max(axis=0) + 1), dtype=bool)
            grid[cells[:, 0], cells[:, 1]] = True
            labelled, count = ndimage.label(grid, structure=np.ones((3, 3), dtype=bool))
            piece = (labelled[cells[:, 0], cells[:, 1]] - 1).astype(np.int64)
            lo, hi = _extents(piece, uv, int(count))
            spans = np.zeros(count, dtype=bool)
            for j, b in enumerate(uv_axes):
                spans |= ((lo[:, j] <= extents[b][0] + TOUCH_DISTANCE)
                          & (hi[:, j] >= extents[b][1] - TOUCH_DISTANCE))
            out[on[spans[piece]]] = True
    return out


def _poses_cue(r: NDArray[np.float64], cameras_up: NDArray[np.float64]) -> NDArray[np.float64]:
    """The camera prior averaged over a sequence's cameras, per candidate (0+ ... 2-).

    Each camera is mostly within a few tens of degrees of upright, sometimes
    anyhow, as in a depth frame; the mean log-likelihood over the cameras
    weighs the whole sequence as one steady camera.
    """
    dots = np.clip(np.asarray(cameras_up, dtype=np.float64) @ r.T, -1.0, 1.0)  # (V, 3)
    out = np.zeros(6)
    for k in range(6):
        sign = 1.0 if k % 2 == 0 else -1.0
        tilt = np.degrees(np.arccos(sign * dots[:, k // 2]))
        out[k] = float(np.mean(np.log((1.0 - CAMERA_ANY_POSE)
                                      * np.exp(-0.5 * (tilt / CAMERA_TILT_DEG) ** 2)
                                      + CAMERA_ANY_POSE)))
    return out


def _across(normals_aligned: NDArray[np.float64], axis: int) -> NDArray[np.bool_]:
    return np.abs(normals_aligned[:, axis]) >= np.cos(np.radians(FACING_DEG))


def _axes_prior(up_input: NDArray[np.float64]) -> float:
    """How well a candidate up matches the input's +z (or, half as much, +y)."""
    scale = np.radians(AXES_PRIOR_DEG)
    angle_z = float(np.arccos(np.clip(up_input[2], -1.0, 1.0)))
    angle_y = float(np.arccos(np.clip(up_input[1], -1.0, 1.0)))
    return float(np.exp(-((angle_z / scale) ** 2)) + 0.5 * np.exp(-((angle_y / scale) ** 2)))


def combine(
    cues: dict[str, NDArray[np.float64]], kind: str
) -> tuple[NDArray[np.float64], NDArray[np.float64]]:
    """Weighted sum of the cues (nats), and its softmax over the six candidates."""
    weights = CUE_WEIGHTS["depth" if kind == "depth" else "points"]
    scores = sum((w * cues[name] for name, w in weights.items()), np.zeros(6))
    p = np.exp(scores - scores.max())
    return scores, p / p.sum()


#: A gravity hint further than this from every axis is reported.
GRAVITY_WARN_DEG = 15.0
AXIS_WORDS = ("x", "y", "z")


def _candidate(aligned_from_input: NDArray[np.float64], k: int) -> NDArray[np.float64]:
    """Candidate ``k`` (0+, 0-, 1+, 1-, 2+, 2-) as an up vector in the input frame."""
    return (1.0 if k % 2 == 0 else -1.0) * aligned_from_input[k // 2]


def _describe(up_input: NDArray[np.float64]) -> str:
    """An up vector for a message: the input axis it is (``+z``) or its components."""
    k = int(np.argmax(np.abs(up_input)))
    if abs(up_input[k]) > np.cos(np.radians(5.0)):
        return f"{'+' if up_input[k] > 0 else '-'}{AXIS_WORDS[k]}"
    return "(" + ", ".join(f"{v:.2f}" for v in up_input) + ")"


def decide_up(
    aligned_from_input: NDArray[np.float64],
    points: NDArray[np.float64],
    weights: NDArray[np.float64],
    planes: list[list[PlaneHypothesis]],
    *,
    kind: str,
    gravity: NDArray[np.float64] | None,
    min_support: float,
    normals: NDArray[np.float64] | None = None,
    planar: NDArray[np.bool_] | None = None,
    cameras_up: NDArray[np.float64] | None = None,
    coverage: float = 1.0,
) -> UpDecision:
    """Decide which signed axis is up, how sure that is, and what came second.

    With a gravity hint, the axis nearest to it (confidence 1). Otherwise the
    cues of :func:`up_cues` are weighed (:func:`combine`); a confidence under
    ``WEAK_CONFIDENCE`` is reported in the decision's warning.

    Parameters
    ----------
    points, normals : (M, 3) float64, input frame (normals oriented toward the
        sensor for depth frames, of arbitrary sign for clouds)
    kind : "depth" (a camera's frame: depth maps, organised clouds) or "points"
    cameras_up : (V, 3) float64, input frame, optional: a fused sequence's
        cameras' up vectors (its poses' -y), for the ``poses`` cue
    """
    if gravity is not None:
        g = gravity / np.linalg.norm(gravity)
        dots = aligned_from_input @ g
        axis = int(np.argmax(np.abs(dots)))
        angle = float(np.degrees(np.arccos(min(1.0, abs(float(dots[axis]))))))
        warning = None
        if angle > GRAVITY_WARN_DEG:
            warning = (
                f"gravity hint is {angle:.1f} deg from the nearest Manhattan axis; "
                "used that axis as up"
            )
        return UpDecision(axis, int(np.sign(dots[axis])), (), "gravity_hint", warning)

    cues = up_cues(
        aligned_from_input, points, weights, planes, min_support=min_support,
        whole_room=kind != "depth", camera=kind == "depth", normals=normals, planar=planar,
        cameras_up=cameras_up, coverage=coverage,
    )
    scores, probability = combine(cues, kind)
    order = np.argsort(-probability, kind="stable")
    best, second = int(order[0]), int(order[1])
    confidence = float(probability[best])
    warning = None
    if confidence < WEAK_CONFIDENCE:
        warning = (
            f"weak evidence for up: {_describe(_candidate(aligned_from_input, best))} "
            f"(input frame) at {confidence:.0%}, then "
            f"{_describe(_candidate(aligned_from_input, second))} at "
            f"{float(probability[second]):.0%}; give the gravity direction (--gravity x,y,z) "
            "if you know it"
        )
    return UpDecision(
        best // 2, 1 if best % 2 == 0 else -1, tuple(scores.tolist()), "estimated", warning,
        confidence=confidence, runner_up=(second // 2, 1 if second % 2 == 0 else -1),
        runner_up_confidence=float(probability[second]),
        cues={name: tuple(float(v) for v in values) for name, values in cues.items()},
        candidate_frame=aligned_from_input.copy(),
    )
