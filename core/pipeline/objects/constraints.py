"""What no object may break, and the objects as the scene gives them, aligned frame, m.

An object stays inside the room (:func:`clip_to_room`) and out of the others
(:func:`separate`); what is too little of a box is clutter
(:func:`drop_clutter`). What is kept stands on its support as that finally
is (:func:`stand_on_supports`), is rated (:func:`rate`) and only then becomes
the scene's :class:`~core.scene.Cuboid` (:func:`to_cuboids`): ids
``object_0``, ... in order, a support named by its id or ``"floor"``.
"""

from __future__ import annotations

import math
from itertools import combinations

import numpy as np
from numpy.typing import NDArray

from manhattan_mesh.core.params import Parameters
from manhattan_mesh.core.pipeline.objects.candidate import MIN_SIZE, Candidate, Ground, RoomBounds
from manhattan_mesh.core.pipeline.objects.faces import faces_observed
from manhattan_mesh.core.scene import FACE_NAMES, Cuboid, Vec3

#: Below this confidence a group of samples is clutter, not an object (a
#: round one below the second).
MIN_OBJECT_CONFIDENCE = 0.1
MIN_ROUND_CONFIDENCE = 0.2
#: Overlap volumes below this are touching, not intersecting, m^3.
TOUCH_VOLUME = 1e-6
#: Under this band below its top face, a box that holds less than this
#: share of its samples where another reaches in is open there (a table), m.
OPEN_UNDER_BAND = 0.1
OPEN_UNDER_SHARE = 0.1
#: Structure without an element of its own: a column reaches within this of
#: the ceiling and is at most this wide; a panel (a door's leaf) is a slab
#: of samples this thin; both are at least this tall, m. Extents of samples
#: are taken between these percentiles.
CEILING_REACH = 0.15
COLUMN_MAX_WIDTH = 0.8
PANEL_MAX_THICKNESS = 0.15
PANEL_MIN_HEIGHT = 1.5
EXTENT_PERCENTILE = 2.0
#: A box thinner than this across, against no wall, is a fragment of a
#: surface, m; one that holds less than this share of its own samples
#: once clipped and separated is what is left of something else.
SLIVER_THIN = 0.05
MIN_OWN_INSIDE = 0.5
#: Rounds of pairwise separation; most scenes need one or two.
SEPARATE_ROUNDS = 4
#: The confidence of a round object is at most this; a guessed depth halves it.
ROUND_MAX_CONFIDENCE = 0.4
GUESSED_FACTOR = 0.5
#: Decimal places of a cuboid's confidence.
CONFIDENCE_DECIMALS = 4


def clip_to_room(box: Candidate, room: RoomBounds) -> None:
    """No object cuts into floor, ceiling or a wall: clip it on the room's side (in place)."""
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


def separate(candidates: list[Candidate], points_aligned: NDArray[np.float64]) -> None:
    """No two objects intersect: the weaker gives way along its shallowest overlap (in place).

    An object's strength is its volume times its Manhattan fraction, as it
    is when separation starts. The one exception is a thing cut from under
    a top (``tucked``, a chair under a table): its box may reach under an
    untucked box where that box is open (``_open_under``).

    Parameters
    ----------
    points_aligned : (K, 3) float64, aligned frame, m: every sample
    """
    strong_as = [
        (c, float(np.prod(c.hi - c.lo)) * c.manhattan_fraction) for c in candidates
    ]
    for _ in range(SEPARATE_ROUNDS):
        moved = False
        for (a, strength_a), (b, strength_b) in combinations(strong_as, 2):
            overlap = np.minimum(a.hi, b.hi) - np.maximum(a.lo, b.lo)
            if np.any(overlap <= 0) or float(np.prod(overlap)) < TOUCH_VOLUME:
                continue
            if a.tucked != b.tucked and _open_under(b if a.tucked else a,
                                                    a if a.tucked else b, points_aligned):
                continue
            weak, strong = (a, b) if strength_a < strength_b else (b, a)
            axis = int(np.argmin(overlap))
            if weak.lo[axis] + weak.hi[axis] < strong.lo[axis] + strong.hi[axis]:
                weak.hi[axis] = strong.lo[axis]
            else:
                weak.lo[axis] = strong.hi[axis]
            moved = True
        if not moved:
            return


def _open_under(top: Candidate, tucked: Candidate, points_aligned: NDArray[np.float64]) -> bool:
    """Whether ``top``'s box is open where ``tucked``'s reaches into it: under
    its top face (``OPEN_UNDER_BAND`` thick) the overlap holds less than
    ``OPEN_UNDER_SHARE`` of ``top``'s samples (a table's legs, not a cabinet's side).

    Parameters
    ----------
    points_aligned : (K, 3) float64, aligned frame, m: every sample
    """
    lo = np.maximum(top.lo, tucked.lo)
    hi = np.minimum(top.hi, tucked.hi)
    hi[2] = min(hi[2], top.hi[2] - OPEN_UNDER_BAND)
    if hi[2] <= lo[2]:
        return True
    own = points_aligned[top.index]
    inside = np.all((own >= lo) & (own <= hi), axis=1)
    return float(inside.mean()) < OPEN_UNDER_SHARE


def _is_structure(box: Candidate, points_aligned: NDArray[np.float64],
                  room: RoomBounds) -> bool:
    """Whether ``box``'s samples are structure the scene has no element for.

    A column: it rises ``PANEL_MIN_HEIGHT`` or more to within
    ``CEILING_REACH`` of a found ceiling and is at most ``COLUMN_MAX_WIDTH``
    wide. In a cloud, also a panel: a slab of samples thinner than
    ``PANEL_MAX_THICKNESS`` and ``PANEL_MIN_HEIGHT`` tall (an open door's
    leaf, a partition); a depth frame may see furniture only from the
    front, so there a thin slab can be a cabinet's front (its depth comes
    from the wall behind).

    Parameters
    ----------
    points_aligned : (K, 3) float64, aligned frame, m: every sample
    """
    own = points_aligned[box.index]
    lo, hi = np.percentile(own, [EXTENT_PERCENTILE, 100 - EXTENT_PERCENTILE], axis=0)
    size = hi - lo
    if size[2] < PANEL_MIN_HEIGHT:
        return False
    if (room.ceiling and room.top_z - hi[2] < CEILING_REACH
            and max(size[0], size[1]) <= COLUMN_MAX_WIDTH):
        return True
    return room.viewpoint is None and min(size[0], size[1]) < PANEL_MAX_THICKNESS


def drop_clutter(
    candidates: list[Candidate],
    points_aligned: NDArray[np.float64],
    sigma: NDArray[np.float64],
    params: Parameters,
    room: RoomBounds,
) -> list[Candidate]:
    """The candidates that are objects: not flat, not a wall fragment, not
    structure (``_is_structure``), not too little of a box (their
    confidence, as they are now).

    Parameters
    ----------
    points_aligned : (K, 3) float64, aligned frame, m: every sample
    sigma : (K,) float64, m: each sample's expected noise
    """
    voxel = params.object_voxel
    kept: list[Candidate] = []
    for box in candidates:
        size = box.hi - box.lo
        if np.any(size < MIN_SIZE):
            continue
        thinnest = min(size[0], size[1])
        if box.attached_to is None and (
            thinnest < SLIVER_THIN
            or (thinnest < 2 * voxel and size[2] >= params.wall_min_height)
        ):
            continue  # a free-standing sliver, or a tall thin one: a wall fragment
        if _is_structure(box, points_aligned, room):
            continue
        own = points_aligned[box.index]
        if np.mean(np.all((own >= box.lo - MIN_SIZE) & (own <= box.hi + MIN_SIZE), axis=1)) \
                < MIN_OWN_INSIDE:
            continue  # the room's shell or its neighbours took most of it
        least = MIN_ROUND_CONFIDENCE if box.shape == "round" else MIN_OBJECT_CONFIDENCE
        if _rating(box, points_aligned, sigma, params)[1] < least:
            continue  # too little of a box in it: clutter
        kept.append(box)
    return kept


def stand_on_supports(kept: list[Candidate], room: RoomBounds) -> None:
    """Each kept object stands on its support as that finally is (in place).

    A dropped support hands its object down to what it stood on; separation
    may have lowered a support's top. ``support`` becomes a kept candidate,
    the floor, or None.
    """
    is_kept = set(kept)
    for box in kept:
        box.support = _kept_support(box, is_kept)
        if isinstance(box.support, Candidate):
            box.lo[2] = min(box.support.hi[2], box.hi[2] - MIN_SIZE)
        else:
            box.lo[2] = room.floor_z


def _kept_support(box: Candidate, kept: set[Candidate]) -> Candidate | Ground | None:
    """The first of the supports down from ``box`` that was kept, or the floor;
    None for none (or a loop of dropped supports)."""
    support = box.support
    passed: set[Candidate] = set()
    while isinstance(support, Candidate) and support not in kept:
        if support in passed:
            return None
        passed.add(support)
        support = support.support
    return support


def rate(
    kept: list[Candidate],
    points_aligned: NDArray[np.float64],
    sigma: NDArray[np.float64],
    params: Parameters,
    depth_frame: bool = False,
) -> None:
    """Set each object's observed faces and confidence, for its final box (in place).

    The confidence is the probability that the box is a true object (its
    IoU with one is 0.25 or more), from its ``evidence`` by the logistic
    map ``CALIBRATION`` fitted on the benchmark family (``bench/calibrate.py``);
    a round object's is at most ``ROUND_MAX_CONFIDENCE``.

    Parameters
    ----------
    points_aligned : (K, 3) float64, aligned frame, m: every sample
    sigma : (K,) float64, m: each sample's expected noise
    depth_frame : whether the samples are one depth frame's
    """
    for box in kept:
        box.observed, score = _rating(box, points_aligned, sigma, params)
        box.evidence = evidence(box, score, depth_frame)
        logit = CALIBRATION[0] + float(np.dot(CALIBRATION[1:], box.evidence))
        box.confidence = 1.0 / (1.0 + math.exp(-logit))
        if box.shape == "round":
            box.confidence = min(box.confidence, ROUND_MAX_CONFIDENCE)


#: What a box's confidence is computed from, in this order (``evidence``).
EVIDENCE = ("score", "faces_seen", "log10_samples", "log10_volume", "thinnest_m",
            "height_m", "round", "guessed", "tucked", "on_object", "on_wall", "depth_frame")
#: The logistic map from evidence to confidence: intercept, then one weight
#: per ``EVIDENCE`` entry. Fitted by ``bench/calibrate.py --seed 1`` on the
#: benchmark family's seed 1 (generator v3: 200 clouds and 200 depth frames,
#: 1663 cuboids, 1325 of them true objects); expected calibration error 0.017
#: there. The seed-0 family and the real S3DIS room are held out to check it.
CALIBRATION = (-2.0708, 0.3972, 7.7534, 0.6117, 2.1039, 2.0967, -2.0786, -1.0841, -1.1601,
               0.2371, 0.4924, -0.2106, -0.5336)


def evidence(box: Candidate, score: float, depth_frame: bool) -> NDArray[np.float64]:
    """The evidence of ``box`` (``EVIDENCE``), for its confidence.

    Parameters
    ----------
    box : a rated candidate (``observed`` set)
    score : its rating (``_rating``): Manhattan fraction by faces seen
    depth_frame : whether the samples are one depth frame's
    """
    size = box.hi - box.lo
    return np.array([
        score,
        len(box.observed) / 6.0,
        math.log10(max(1, len(box.index))),
        math.log10(max(float(np.prod(size)), 1e-6)),
        min(float(min(size[0], size[1])), 1.0),
        min(float(size[2]), 2.5),
        float(box.shape == "round"),
        float(box.guessed),
        float(box.tucked),
        float(isinstance(box.support, Candidate)),
        float(box.attached_to is not None),
        float(depth_frame),
    ])


def _rating(
    box: Candidate,
    points_aligned: NDArray[np.float64],
    sigma: NDArray[np.float64],
    params: Parameters,
) -> tuple[tuple[str, ...], float]:
    """The faces its samples cover (and no rule completed), and its confidence.

    The confidence is its Manhattan fraction, worth half with no face seen
    and all of it with three; capped for a round thing, halved for a
    guessed depth.
    """
    band = params.plane_tolerance + 2.0 * float(np.median(sigma[box.index]))
    seen = faces_observed(points_aligned[box.index], box.lo, box.hi, band, params.object_voxel)
    seen = [f for f in seen if f not in box.inferred]
    confidence = box.manhattan_fraction * (0.5 + 0.5 * min(1.0, len(seen) / 3.0))
    if box.shape == "round":
        confidence = min(confidence, ROUND_MAX_CONFIDENCE)
    if box.guessed:
        confidence *= GUESSED_FACTOR
    return tuple(seen), float(np.clip(confidence, 0.0, 1.0))


def to_cuboids(kept: list[Candidate]) -> tuple[Cuboid, ...]:
    """The scene's cuboids, ids ``object_0``, ... in the order of ``kept``.

    ``attached_to`` is the wall's id; ``supported_by`` is the support's id,
    ``"floor"`` or None, as the contract writes them.
    """
    ids = {box: f"object_{k}" for k, box in enumerate(kept)}
    cuboids: list[Cuboid] = []
    for box in kept:
        cuboids.append(
            Cuboid(
                id=ids[box],
                center=_vec3(0.5 * (box.lo + box.hi)),
                size=_vec3(box.hi - box.lo),
                label="object",
                observed_faces=len(box.observed),
                confidence=round(box.confidence, CONFIDENCE_DECIMALS),
                attached_to=None if box.attached_to is None else box.attached_to.id,
                faces_observed=box.observed,
                faces_inferred=tuple(f for f in FACE_NAMES if f not in box.observed),
                supported_by=_support_id(box.support, ids),
                shape=box.shape,
            )
        )
    return tuple(cuboids)


def _support_id(support: Candidate | Ground | None, ids: dict[Candidate, str]) -> str | None:
    """A support as the contract names it: an object's id, ``"floor"``, or None."""
    if isinstance(support, Candidate):
        return ids[support]
    return None if support is None else support.value


def _vec3(values: NDArray[np.float64]) -> Vec3:
    """A (3,) array as a tuple of Python floats."""
    return (float(values[0]), float(values[1]), float(values[2]))


def label_samples(
    points_aligned: NDArray[np.float64], cuboids: tuple[Cuboid, ...], margin: float
) -> NDArray[np.int32]:
    """The cuboid each sample lies in, within ``margin`` m: the first one, -1 if none.

    Parameters
    ----------
    points_aligned : (K, 3) float64, aligned frame, m

    Returns
    -------
    object_of_sample : (K,) int32: indices into ``cuboids``
    """
    object_of_sample = np.full(len(points_aligned), -1, dtype=np.int32)
    if not cuboids:
        return object_of_sample
    # Contiguous columns: six comparisons of 1-D arrays per box, not a
    # reduction over rows of a (K, 3) array.
    x, y, z = (np.ascontiguousarray(points_aligned[:, axis]) for axis in range(3))
    free = np.ones(len(points_aligned), dtype=bool)
    for k, cuboid in enumerate(cuboids):
        lo = np.asarray(cuboid.lo) - margin
        hi = np.asarray(cuboid.hi) + margin
        inside = (x >= lo[0]) & (x <= hi[0])
        inside &= y >= lo[1]
        inside &= y <= hi[1]
        inside &= z >= lo[2]
        inside &= z <= hi[2]
        inside &= free
        object_of_sample[inside] = k
        free &= ~inside
    return object_of_sample


__all__ = [
    "clip_to_room",
    "drop_clutter",
    "label_samples",
    "rate",
    "separate",
    "stand_on_supports",
    "to_cuboids",
]
