"""Step 11 of METHOD.md: objects as completed cuboids (thesis chapter 5).

Once floor, walls and ceiling are known, what is left inside the room is
objects. They are found as connected components on a voxel grid (thesis
5.1), split where something stands under a top without holding it up (a
chair pushed under a table), where two objects stand side by side (a stove
beside a sink, which thesis 5.4 could not separate), where one stands on
another (an item on a table) and where a part fills its outline poorly
(desks joined into an L), and fitted with cuboids aligned with the Manhattan
frame: faces where the density along an axis changes sharply (eq. 5.1), completed by
the thesis's rules (5.2): gravity (an object stands on the floor or on the
object below it) and, when only the front is seen, the wall behind it. Curved
things get a tight, low-confidence cuboid flagged ``round``, or stay clutter
when small; so do columns, open door leaves and slivers. Objects never cut
into walls, floor, ceiling or each other (a chair under a table reaches
under its top). Each cuboid's confidence is the probability that it is a
true object, from a logistic map fitted on the benchmark family.

The stages live in their own modules, in the order :func:`find_objects`
runs them: :mod:`.segmentation` (the contents cut into parts), :mod:`.faces`
(a box fitted to each part), :mod:`.completion` (halves merged, gravity and
walls), :mod:`.occlusion` (a depth frame's boxes grown into the unseen, a
fused map's kept out of the space its rays crossed) and
:mod:`.constraints` (the room's shell, no overlaps, clutter dropped, the
scene's cuboids). They pass :class:`~.candidate.Candidate` values along;
only the last stage turns them into :class:`~core.scene.Cuboid`.

All positions here are in the aligned frame, metres.
"""

from __future__ import annotations

from collections.abc import Callable

import numpy as np
from numpy.typing import NDArray

from manhattan_mesh.core.params import Parameters
from manhattan_mesh.core.pipeline.objects.candidate import RoomBounds
from manhattan_mesh.core.pipeline.objects.completion import complete, merge_stacked_halves
from manhattan_mesh.core.pipeline.objects.constraints import (
    clip_to_room,
    drop_clutter,
    label_samples,
    rate,
    separate,
    stand_on_supports,
    to_cuboids,
)
from manhattan_mesh.core.pipeline.objects.faces import fit_candidates
from manhattan_mesh.core.pipeline.objects.occlusion import carve_into_unseen, trim_free_space
from manhattan_mesh.core.pipeline.objects.segmentation import (
    EDGE_BIN_VOXELS,
    density_edges,
    segment,
)
from manhattan_mesh.core.scene import Cuboid


def find_objects(
    points_aligned: NDArray[np.float64],
    normals_aligned: NDArray[np.float64],
    sigma: NDArray[np.float64],
    candidate: NDArray[np.bool_],
    room: RoomBounds,
    params: Parameters,
    at_border: NDArray[np.bool_] | None = None,
    is_free: Callable[[NDArray[np.float64]], NDArray[np.bool_]] | None = None,
    free_cell: float | None = None,
) -> tuple[tuple[Cuboid, ...], NDArray[np.int32]]:
    """Objects among the candidate samples, as completed cuboids (thesis chapter 5).

    Parameters
    ----------
    points_aligned : (K, 3) float64, aligned frame, m: every valid sample
    normals_aligned : (K, 3) float64, aligned frame (NaN where unknown)
    sigma : (K,) float64, m: each sample's expected noise
    candidate : (K,) bool: samples that are not structure nor outliers
    room : RoomBounds
    params : Parameters
    at_border : (K,) bool, optional: samples at the edge of a depth frame's view
    is_free : callable((P, 3) aligned points) -> (P,) bool, optional
        Whether space was passed through by a ray (a fused map's views);
        a completed box gives up what is free (``trim_free_space``)
    free_cell : float, m: the free space's voxel, with ``is_free``

    Returns
    -------
    cuboids : tuple of Cuboid, ids ``object_0``, ...
    object_of_sample : (K,) int32: index into ``cuboids`` of the cuboid each
        sample lies in (samples inside a cuboid, candidate or not), -1 if none
    """
    index = np.flatnonzero(candidate)
    parts, tucked = segment(points_aligned[index], params)
    objects = fit_candidates(points_aligned, normals_aligned,
                             [index[part] for part in parts], params, tucked)
    objects = merge_stacked_halves(objects, params)
    complete(objects, room, params, points_aligned)
    if room.viewpoint is not None:
        carve_into_unseen(objects, points_aligned, room, params, at_border)
    if is_free is not None and free_cell is not None:
        trim_free_space(objects, points_aligned, is_free, free_cell)
    for box in objects:
        clip_to_room(box, room)
    separate(objects, points_aligned)
    kept = drop_clutter(objects, points_aligned, sigma, params, room)
    stand_on_supports(kept, room)
    rate(kept, points_aligned, sigma, params, depth_frame=room.viewpoint is not None)
    cuboids = to_cuboids(kept)
    return cuboids, label_samples(points_aligned, cuboids, params.plane_tolerance)


__all__ = ["EDGE_BIN_VOXELS", "RoomBounds", "density_edges", "find_objects"]
