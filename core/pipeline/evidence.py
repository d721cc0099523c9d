"""What many posed views of a scene add to its fused cloud: where the cameras
were held up, and the space their rays passed through.

A fused map (``core.fusion``) is reconstructed as a point cloud in the world
frame of its poses; :class:`ViewEvidence` goes with it into the pipeline:
the cameras' mean up weighs in the up decision (``up.decide_up``'s ``poses``
cue), and the free space counts for the footprint (floor seen through is
inside the room) and for objects (a box does not fill space a ray crossed).
"""

from __future__ import annotations

from dataclasses import dataclass, field

import numpy as np
from numpy.typing import NDArray

#: Bits per axis of a voxel key, and the offset that makes indices non-negative.
KEY_BITS = 21
KEY_OFFSET = 1 << (KEY_BITS - 1)
_KEY_MASK = (1 << KEY_BITS) - 1


def voxel_keys(points: NDArray[np.float64], cell: float) -> NDArray[np.int64]:
    """One int64 per point: its voxel of side ``cell`` (any frame, m).

    Each axis' voxel index takes ``KEY_BITS`` bits (about +-1 million voxels:
    +-20 km at 2 cm).
    """
    index = np.floor(points / cell).astype(np.int64) + KEY_OFFSET
    np.clip(index, 0, _KEY_MASK, out=index)
    keys: NDArray[np.int64] = ((index[:, 0] << (2 * KEY_BITS)) | (index[:, 1] << KEY_BITS)
                               | index[:, 2])
    return keys


def voxel_centres(keys: NDArray[np.int64], cell: float) -> NDArray[np.float64]:
    """The centres of the voxels ``keys`` name, (N, 3), the keys' frame, m."""
    index = np.stack([(keys >> (2 * KEY_BITS)) & _KEY_MASK, (keys >> KEY_BITS) & _KEY_MASK,
                      keys & _KEY_MASK], axis=1) - KEY_OFFSET
    centres: NDArray[np.float64] = (index.astype(np.float64) + 0.5) * cell
    return centres


def locate(sorted_keys: NDArray[np.int64], keys: NDArray[np.int64]
           ) -> tuple[NDArray[np.intp], NDArray[np.bool_]]:
    """Where each of ``keys`` is in ``sorted_keys`` (ascending, unique), and whether it is
    there at all: (N,) indices (meaningful where found) and (N,) bool."""
    if len(sorted_keys) == 0:
        return np.zeros(len(keys), dtype=np.intp), np.zeros(len(keys), dtype=bool)
    at = np.minimum(np.searchsorted(sorted_keys, keys), len(sorted_keys) - 1)
    found: NDArray[np.bool_] = sorted_keys[at] == keys
    return at, found


def contains(sorted_keys: NDArray[np.int64], keys: NDArray[np.int64]) -> NDArray[np.bool_]:
    """Whether each of ``keys`` is in ``sorted_keys`` (ascending, unique)."""
    return locate(sorted_keys, keys)[1]


@dataclass(frozen=True, slots=True, eq=False)
class ViewEvidence:
    """The views of a fused map, for its reconstruction.

    Attributes
    ----------
    cameras_up : (3,) float64, input (world) frame, unit
        The mean of the cameras' up (-y) vectors.
    free_keys : (F,) int64, ascending
        Voxels (side ``free_cell``, input frame) a ray passed through in some
        frame, short of what it hit: free in every frame.
    free_cell : float, m
    initial_frame : (3, 3) float64 or None
        The map's frame so far (aligned_from_input): refined, not searched
        again.
    map_from_input : (4, 4) float64 or None
        The rigid transform from the input (world) frame to the frame the
        free voxels are keyed in (the map's own, before its registration is
        brought back to the poses' world); None: the same frame.
    sight_keys : (S,) int64, ascending
        The voxels (side ``free_cell``, the free voxels' frame) that hold
        samples; empty when not known.
    sight_sums : (S, 3) float64, the free voxels' frame
        For each, the sum of the unit vectors from its samples to the cameras
        that saw them: the side its surfaces were seen from.
    coverage : float, 0-1
        How far round the cameras looked: one less the resultant length of
        their headings (optical axes across up; 0: all one way, 1: all round
        or not known).
    """

    cameras_up: NDArray[np.float64]
    free_keys: NDArray[np.int64]
    free_cell: float
    initial_frame: NDArray[np.float64] | None = None
    map_from_input: NDArray[np.float64] | None = None
    sight_keys: NDArray[np.int64] = field(default_factory=lambda: np.zeros(0, np.int64))
    sight_sums: NDArray[np.float64] = field(default_factory=lambda: np.zeros((0, 3)))
    coverage: float = 1.0

    def free_at(self, points_aligned: NDArray[np.float64],
                aligned_from_input: NDArray[np.float64]) -> NDArray[np.bool_]:
        """Whether each aligned point lies in space a ray passed through, (N,) bool."""
        points = points_aligned @ aligned_from_input  # r.T @ p, row-wise: input frame
        if self.map_from_input is not None:
            points = points @ self.map_from_input[:3, :3].T + self.map_from_input[:3, 3]
        return contains(self.free_keys, voxel_keys(points, self.free_cell))

    def free_points(self, aligned_from_input: NDArray[np.float64]) -> NDArray[np.float64]:
        """The free voxels' centres in the aligned frame, (F, 3), m."""
        centres = voxel_centres(self.free_keys, self.free_cell)
        if self.map_from_input is not None:
            inverse = np.linalg.inv(self.map_from_input)
            centres = centres @ inverse[:3, :3].T + inverse[:3, 3]
        out: NDArray[np.float64] = centres @ aligned_from_input.T
        return out

    def seen_from(self, points_input: NDArray[np.float64]) -> NDArray[np.float64]:
        """Toward the cameras that saw each point's surroundings, input frame, (N, 3).

        The direction of the sum of the unit vectors from the samples of the
        point's voxel to their cameras; zero where unknown.
        """
        out = np.zeros((len(points_input), 3))
        points = points_input
        rotation = np.eye(3)
        if self.map_from_input is not None:
            rotation = self.map_from_input[:3, :3]
            points = points @ rotation.T + self.map_from_input[:3, 3]
        at, found = locate(self.sight_keys, voxel_keys(points, self.free_cell))
        sums = self.sight_sums[at[found]]
        # Back from the map frame to the input frame: rotation.T @ v, row-wise.
        out[found] = (sums / np.maximum(np.linalg.norm(sums, axis=1), 1e-9)[:, None]) @ rotation
        return out


__all__ = ["ViewEvidence", "contains", "locate", "voxel_centres", "voxel_keys"]
