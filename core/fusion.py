"""Posed depth frames fused into one map of a room (issue 14), and the map reconstructed.

Every frame's samples go, through its pose, into one voxel grid in the world
frame of the poses (:class:`VoxelMap`, half the cloud pipeline's
``params.cell_size`` a side, so each of its cells holds eight voxels):
per voxel the sum and count of its samples, how many frames saw a surface
there, and how many saw *through* it. Memory grows with the surface the
frames see, not with their number. Space a ray crossed is free in every
frame: a voxel more frames saw through than saw (a person who walked by, a
flying pixel) is no surface, and the free space a coarser grid keeps counts
for the footprint and for objects (``pipeline.evidence.ViewEvidence``).

The map is reconstructed as a point cloud in the world frame (the voxels'
means), so the scene's input frame *is* the world frame of the poses and
its ``frame.rotation`` is aligned_from_world. Labels go back to each frame's
pixels through the voxel they fall in.

:class:`MapState` is the incremental form: frames come one at a time (a
robot streaming), the Manhattan frame found once is refined as they come,
and element ids are stable across updates (:func:`stable_ids`).
"""

from __future__ import annotations

import io
import json
import logging
import math
import time
from collections.abc import Callable, Iterable, Sequence
from dataclasses import dataclass, field, replace
from functools import lru_cache
from typing import Any

import numpy as np
from numpy.typing import NDArray

from manhattan_mesh.core.camera import Intrinsics
from manhattan_mesh.core.contract import scene_from_dict, scene_to_json
from manhattan_mesh.core.errors import InvalidInput, ReconstructionFailed
from manhattan_mesh.core.inputs import DepthFrame, PointCloud, up_vector
from manhattan_mesh.core.params import Parameters
from manhattan_mesh.core.pipeline.evidence import (
    ViewEvidence,
    contains,
    locate,
    voxel_centres,
    voxel_keys,
)
from manhattan_mesh.core.pipeline.preprocess import axial_noise, consistent_with_neighbours
from manhattan_mesh.core.pipeline.reconstruct import reconstruct
from manhattan_mesh.core.scene import (
    LABEL_UNUSED,
    Cuboid,
    Element,
    Reconstruction,
    Scene,
    SequenceInfo,
    Wall,
)
from manhattan_mesh.core.sequence import DepthSequence, camera_up_world, check_pose

log = logging.getLogger(__name__)

Progress = Callable[[str, float], None]

#: Pixels of a frame fused at most: a larger frame is taken every k-th pixel
#: in both directions (a 640x480 frame every second one).
FUSION_PIXELS = 80_000
#: The free-space grid's voxel, m; rays traced per frame; the step along a
#: ray, m; a ray counts as free from this far from the camera to this far
#: short of what it hit, m (a surface's noise and the poses' error).
FREE_CELL = 0.1
FREE_RAYS = 1_500
FREE_STEP = 0.1
FREE_START = 0.2
FREE_STOP = 0.15
#: A surface voxel is seen through in a frame when it lies this much in front
#: of the depth that frame measured along its line of sight, m, plus three
#: sigmas of the sensor's noise there: pose errors of 1-2 cm and a degree
#: move a surface 5-7 cm at 3 m, and must not carve it.
SEE_THROUGH_MARGIN = 0.1
#: A voxel seen through by at least this many frames, and by as many as saw
#: it, is free.
CARVE_MIN_PASSES = 2
#: A fused sample is the mean of the depths within this many pixels of its
#: own (full resolution, a 5x5 window) that lie on its surface: within this
#: many sigmas of the sensor's noise of its depth (KinectFusion's bilateral
#: filter, with a box for the spatial kernel). Averaging many frames' samples
#: in a voxel does not thin a surface; a noisy far wall (2 cm sigma at 3.5 m)
#: would be a slab 15 cm thick, too thick and too rough to be a plane.
SMOOTH_RADIUS = 2
SMOOTH_GATE = 3.0
#: A map session derives its scene again when its surface grew by this share
#: since the last time, or after this many frames.
MAP_UPDATE_SHARE = 0.02
MAP_UPDATE_EVERY = 10
#: Version of the bytes :meth:`MapState.to_bytes` writes.
STATE_VERSION = 1


def fusion_cell(params: Parameters) -> float:
    """The side of a map's voxels, m: half the cloud pipeline's cell."""
    return params.cell_size / 2.0


def _stride(shape: tuple[int, int]) -> int:
    return max(1, math.ceil(math.sqrt(shape[0] * shape[1] / FUSION_PIXELS)))


def filtered_depth(depth_m: NDArray[np.float64], stride: int, params: Parameters
                   ) -> NDArray[np.float64]:
    """Every ``stride``-th pixel's depth, m, cleaned and smoothed on its surface; NaN: none.

    A pixel is kept when it is in range and agrees with enough of its 8
    neighbours (``preprocess.consistent_with_neighbours``, the test of a
    depth frame's own ``clean_depth``: flying pixels at depth edges and
    speckle fail). Its depth is then the mean of the valid depths within
    ``SMOOTH_RADIUS`` pixels that lie within ``SMOOTH_GATE`` sigmas of the
    sensor's noise of its own: a plane's depth varies linearly across the
    window, so the mean stays on it, and a surface behind an edge does not
    enter. Only the strided pixels are computed: every window tap is a
    contiguous slice of one of the frame's ``stride**2`` phases (float32,
    summed as differences from the centre, so rounding stays far below the
    noise).

    Parameters
    ----------
    depth_m : (H, W) float64, m, camera frame z, NaN where invalid

    Returns
    -------
    depth : (ceil(H / stride), ceil(W / stride)) float64, m
    """
    h, w = depth_m.shape
    hs, ws = -(-h // stride), -(-w // stride)
    pad = -(-SMOOTH_RADIUS // stride)  # strided pixels of padding
    padded = np.zeros(((hs + 2 * pad + 1) * stride, (ws + 2 * pad + 1) * stride), np.float32)
    inner = padded[pad * stride: pad * stride + h, pad * stride: pad * stride + w]
    np.copyto(inner, depth_m, where=np.isfinite(depth_m), casting="same_kind")
    phases = {(a, b): np.ascontiguousarray(padded[a::stride, b::stride])
              for a in range(stride) for b in range(stride)}

    def at(dv: int, du: int) -> NDArray[np.float32]:
        a, b = dv % stride, du % stride
        i, j = pad + (dv - a) // stride, pad + (du - b) // stride
        return phases[a, b][i: i + hs, j: j + ws]

    centre = at(0, 0)
    gate = (SMOOTH_GATE * axial_noise(centre.astype(np.float64), params)).astype(np.float32)
    total = np.zeros(centre.shape, dtype=np.float32)
    count = np.zeros(centre.shape, dtype=np.float32)
    same = np.empty(centre.shape, dtype=bool)
    for dv in range(-SMOOTH_RADIUS, SMOOTH_RADIUS + 1):
        for du in range(-SMOOTH_RADIUS, SMOOTH_RADIUS + 1):
            near = at(dv, du)
            gap = near - centre
            np.less_equal(np.abs(gap), gate, out=same)
            same &= near > 0
            total += gap * same
            count += same
    valid = ((centre >= params.depth_min) & (centre <= params.depth_max)
             & consistent_with_neighbours(at, centre, params))
    out = np.full(centre.shape, np.nan)
    out[valid] = centre[valid] + total[valid] / count[valid]
    return out


@lru_cache(maxsize=8)
def _rays(intrinsics: Intrinsics, shape: tuple[int, int], stride: int) -> NDArray[np.float64]:
    """Camera-frame rays ``(x/z, y/z, 1)`` of every ``stride``-th pixel, (h, w, 3), read-only."""
    v, u = np.mgrid[0:shape[0]:stride, 0:shape[1]:stride]
    rays = np.empty((*u.shape, 3))
    rays[..., 0] = (u - intrinsics.cx) / intrinsics.fx
    rays[..., 1] = (v - intrinsics.cy) / intrinsics.fy
    rays[..., 2] = 1.0
    rays.setflags(write=False)
    return rays


def _merge(keys: NDArray[np.int64], new: NDArray[np.int64]
           ) -> tuple[NDArray[np.int64], NDArray[np.int64], NDArray[np.int64]]:
    """Sorted unique ``keys`` with sorted unique ``new`` added.

    Returns the merged keys, where each old key went and where each new one is.
    """
    fresh = new[~contains(keys, new)]
    merged = np.concatenate([keys, fresh])
    order = np.argsort(merged, kind="stable")
    merged = merged[order]
    place = np.empty(len(order), dtype=np.int64)
    place[order] = np.arange(len(order))
    return merged, place[: len(keys)], np.searchsorted(merged, new)


@dataclass(eq=False)
class VoxelMap:
    """The fused samples of many posed frames, world frame, m.

    Attributes
    ----------
    cell : float, m: the surface voxels' side
    keys : (M,) int64, ascending: surface voxels (``evidence.voxel_keys``)
    sums : (M, 3) float64, world frame, m: the sum of each voxel's samples
    hits : (M,) int64: samples per voxel
    views : (M,) int64: frames that saw a surface in the voxel
    passes : (M,) int64: frames that saw through it
    free_keys : (F,) int64, ascending: free-space voxels (side ``FREE_CELL``)
    sight_keys : (S,) int64, ascending: the voxels (side ``FREE_CELL``, map
        frame) holding samples
    sight_sums : (S, 3) float64, map frame: the sum of the unit vectors from
        each of their samples to the camera that saw it (a surface was seen
        from the side it faces)
    up_sum : (3,) float64, map frame: the sum of the cameras' up vectors
    forward_sum : (3,) float64, map frame: the sum of their optical axes
    forward_moments : (3, 3) float64, map frame: the sum of the optical axes'
        outer products (with ``forward_sum``, how far round the cameras looked)
    frames : int
    """

    cell: float
    keys: NDArray[np.int64] = field(default_factory=lambda: np.zeros(0, np.int64))
    sums: NDArray[np.float64] = field(default_factory=lambda: np.zeros((0, 3)))
    hits: NDArray[np.int64] = field(default_factory=lambda: np.zeros(0, np.int64))
    views: NDArray[np.int64] = field(default_factory=lambda: np.zeros(0, np.int64))
    passes: NDArray[np.int64] = field(default_factory=lambda: np.zeros(0, np.int64))
    free_keys: NDArray[np.int64] = field(default_factory=lambda: np.zeros(0, np.int64))
    sight_keys: NDArray[np.int64] = field(default_factory=lambda: np.zeros(0, np.int64))
    sight_sums: NDArray[np.float64] = field(default_factory=lambda: np.zeros((0, 3)))
    up_sum: NDArray[np.float64] = field(default_factory=lambda: np.zeros(3))
    forward_sum: NDArray[np.float64] = field(default_factory=lambda: np.zeros(3))
    forward_moments: NDArray[np.float64] = field(default_factory=lambda: np.zeros((3, 3)))
    frames: int = 0
    reg: _Moments = field(default_factory=lambda: _Moments(REGISTRATION_CELL))
    rotation_sum: NDArray[np.float64] = field(default_factory=lambda: np.zeros((3, 3)))
    given_shift_sum: NDArray[np.float64] = field(default_factory=lambda: np.zeros(3))
    map_shift_sum: NDArray[np.float64] = field(default_factory=lambda: np.zeros(3))

    def add(self, depth: DepthFrame, world_from_camera: NDArray[np.float64],
            params: Parameters) -> NDArray[np.float64]:
        """Fuse one frame: registered to the map, what it saw through, what it saw,
        and the free space. Returns the frame's pose in the map frame (map_from_camera).
        """
        given = np.asarray(world_from_camera, dtype=np.float64)
        stride = _stride(depth.shape)
        filtered = filtered_depth(depth.depth_m, stride, params)
        valid = np.isfinite(filtered)
        rays = _rays(depth.intrinsics, depth.shape, stride)[valid]
        d = filtered[valid]
        camera = rays * d[:, None]
        pose = self.reg.register(camera, given, self.frames) if len(camera) else given
        r, t = pose[:3, :3], pose[:3, 3]
        self._see_through(depth, r, t, params)
        if len(camera):
            world = _transform(camera, r, t)
            # The planes for registering later frames: a sample in REGISTRATION_THIN.
            self.reg.add(world[::REGISTRATION_THIN])
            keys = voxel_keys(world, self.cell)
            order = np.argsort(keys, kind="stable")
            keys, world = keys[order], world[order]
            unique, start, counts = np.unique(keys, return_index=True, return_counts=True)
            sums = np.add.reduceat(world, start, axis=0)
            merged, old_at, new_at = _merge(self.keys, unique)
            size = len(merged)
            self.sums = _grown(self.sums, old_at, size)
            self.hits = _grown(self.hits, old_at, size)
            self.views = _grown(self.views, old_at, size)
            self.passes = _grown(self.passes, old_at, size)
            self.keys = merged
            self.sums[new_at] += sums
            self.hits[new_at] += counts
            self.views[new_at] += 1
            self._free_rays(rays, d, r, t)
            self._add_sight(camera[order], r, unique, start)
        self.up_sum = self.up_sum + camera_up_world(pose)
        forward = pose[:3, 2]
        self.forward_sum = self.forward_sum + forward
        self.forward_moments = self.forward_moments + np.outer(forward, forward)
        self.rotation_sum = self.rotation_sum + given[:3, :3] @ r.T
        self.given_shift_sum = self.given_shift_sum + given[:3, 3]
        self.map_shift_sum = self.map_shift_sum + t
        self.frames += 1
        return pose

    def world_from_map(self) -> NDArray[np.float64]:
        """The rigid transform that best takes the map frame to the poses' world, (4, 4).

        Registration moves each frame from its given pose; the map is then in
        the frame of the first poses. The mean of ``given @ registered^-1``
        over the frames (rotations averaged by projection, translations by
        mean) brings it back to the world of all the poses, so the map's
        place is the average of the poses', not the first frame's error.
        """
        out = np.eye(4)
        if self.frames == 0:
            return out
        u, _, vt = np.linalg.svd(self.rotation_sum)
        rotation = u @ np.diag([1.0, 1.0, np.sign(np.linalg.det(u @ vt))]) @ vt
        out[:3, :3] = rotation
        out[:3, 3] = (self.given_shift_sum - rotation @ self.map_shift_sum) / self.frames
        return out

    def _see_through(self, depth: DepthFrame, r: NDArray[np.float64], t: NDArray[np.float64],
                     params: Parameters) -> None:
        """Count the surface voxels this frame saw through (before its own samples)."""
        if len(self.keys) == 0:
            return
        k = depth.intrinsics
        centres = self.sums / self.hits[:, None]
        camera = _transform(centres - t, r.T, np.zeros(3))
        z = camera[:, 2]
        front = z > params.depth_min
        u = np.full(len(z), -1, dtype=np.int64)
        v = np.full(len(z), -1, dtype=np.int64)
        u[front] = np.rint(k.fx * camera[front, 0] / z[front] + k.cx).astype(np.int64)
        v[front] = np.rint(k.fy * camera[front, 1] / z[front] + k.cy).astype(np.int64)
        h, w = depth.shape
        inside = front & (u >= 0) & (u < w) & (v >= 0) & (v < h)
        index = np.flatnonzero(inside)
        measured = depth.depth_m[v[index], u[index]]
        ok = np.isfinite(measured) & (measured <= params.depth_max)
        index, measured = index[ok], measured[ok]
        through = z[index] < measured - SEE_THROUGH_MARGIN - 3.0 * axial_noise(measured, params)
        self.passes[index[through]] += 1

    def _free_rays(self, rays: NDArray[np.float64], depth: NDArray[np.float64],
                   r: NDArray[np.float64], t: NDArray[np.float64]) -> None:
        """Add the free space along an even subset of the frame's rays."""
        pick = np.linspace(0, len(depth) - 1, min(FREE_RAYS, len(depth))).astype(np.int64)
        rays, depth = rays[pick], depth[pick]
        length = np.linalg.norm(rays, axis=1)  # metres of ray per metre of depth
        reach = depth * length - FREE_STOP
        steps = np.arange(FREE_START, float(reach.max(initial=0.0)), FREE_STEP)
        if len(steps) == 0:
            return
        along = steps[None, :] <= reach[:, None]  # (R, S)
        ray_index, step_index = np.nonzero(along)
        unit = rays / length[:, None]
        camera = unit[ray_index] * steps[step_index, None]
        keys = np.unique(voxel_keys(_transform(camera, r, t), FREE_CELL))
        if len(self.free_keys):
            keys = np.union1d(self.free_keys, keys)
        self.free_keys = keys

    def _add_sight(self, camera: NDArray[np.float64], r: NDArray[np.float64],
                   voxels: NDArray[np.int64], start: NDArray[np.intp]) -> None:
        """Add the directions from the frame's samples to its camera.

        ``camera``: the samples in the camera frame, sorted by their surface
        voxel; ``voxels``, ``start``: those voxels' keys and where each one's
        samples start. Summed per surface voxel first, then into the sight
        cell its centre lies in (at the default cell, a sight cell holds 4x4x4
        whole surface voxels).
        """
        toward = -camera / np.maximum(np.linalg.norm(camera, axis=1), 1e-9)[:, None]
        per_voxel = _transform(np.add.reduceat(toward, start, axis=0), r, np.zeros(3))
        unique, inverse = np.unique(voxel_keys(voxel_centres(voxels, self.cell), FREE_CELL),
                                    return_inverse=True)
        sums = np.stack([np.bincount(inverse, weights=per_voxel[:, i], minlength=len(unique))
                         for i in range(3)], axis=1)
        merged, old_at, new_at = _merge(self.sight_keys, unique)
        self.sight_sums = _grown(self.sight_sums, old_at, len(merged))
        self.sight_sums[new_at] += sums
        self.sight_keys = merged

    def kept(self) -> NDArray[np.bool_]:
        """The voxels that are surface: not seen through by as many frames as saw them."""
        free: NDArray[np.bool_] = (self.passes >= CARVE_MIN_PASSES) & (self.passes >= self.views)
        return ~free

    def points(self) -> tuple[NDArray[np.float64], NDArray[np.int64]]:
        """The kept voxels' means (world frame, m) and their keys (map frame)."""
        keep = self.kept()
        means: NDArray[np.float64] = self.sums[keep] / self.hits[keep, None]
        world = self.world_from_map()
        return means @ world[:3, :3].T + world[:3, 3], self.keys[keep]

    def evidence(self, initial_frame: NDArray[np.float64] | None = None) -> ViewEvidence:
        world = self.world_from_map()
        norm = float(np.linalg.norm(self.up_sum))
        up_map = self.up_sum / norm if norm > 1e-9 else np.array([0.0, 0.0, 1.0])
        map_from_world = np.asarray(np.linalg.inv(world), dtype=np.float64)
        return ViewEvidence(world[:3, :3] @ up_map, self.free_keys, FREE_CELL, initial_frame,
                            map_from_world, self.sight_keys, self.sight_sums,
                            self.coverage(up_map))

    def coverage(self, up: NDArray[np.float64]) -> float:
        """How far round the cameras looked, 0-1: one less the resultant length of their
        optical axes across ``up`` (map frame, unit), against their root mean square
        length (a turn or a walk round a room: about 1; frames looking one way: 0).
        """
        across = self.forward_sum - (self.forward_sum @ up) * up
        square = self.frames - float(up @ self.forward_moments @ up)  # sum of |across_k|^2
        if self.frames == 0 or square <= 1e-12:
            return 1.0
        resultant = float(np.linalg.norm(across)) / math.sqrt(self.frames * square)
        return float(np.clip(1.0 - resultant, 0.0, 1.0))

    #: The arrays :meth:`arrays` gives, in order.
    ARRAYS = ("keys", "sums", "hits", "views", "passes", "free_keys", "sight_keys",
              "sight_sums", "up_sum", "forward_sum", "forward_moments", "rotation_sum",
              "given_shift_sum", "map_shift_sum")
    #: Arrays a state saved before they were kept lacks: its sightlines and
    #: headings are not known (walls judged as before, the views all round).
    OPTIONAL = ("sight_keys", "sight_sums", "forward_sum", "forward_moments")

    def arrays(self) -> dict[str, NDArray[Any]]:
        out = {name: getattr(self, name) for name in self.ARRAYS}
        out.update({f"reg_{k}": v for k, v in self.reg.arrays().items()})
        return out

    @classmethod
    def from_arrays(cls, cell: float, frames: int, arrays: dict[str, NDArray[Any]]) -> VoxelMap:
        voxels = cls(cell, frames=frames)
        for name in cls.ARRAYS:
            if name in cls.OPTIONAL and name not in arrays:
                continue
            setattr(voxels, name, np.array(arrays[name]))
        voxels.reg = _Moments.from_arrays(REGISTRATION_CELL, {
            k[4:]: v for k, v in arrays.items() if k.startswith("reg_")})
        return voxels


#: The registration grid's cell, m: a frame's samples are matched to the
#: plane through the samples of a map cell near them (or one of its 26
#: neighbours), within this distance, m.
REGISTRATION_CELL = 0.08
REGISTRATION_REACH = 0.12
#: Samples of a frame used to register it, and Gauss-Newton iterations.
REGISTRATION_SAMPLES = 1_200
#: Every this many of a frame's samples go into the registration planes.
REGISTRATION_THIN = 4
REGISTRATION_ITERATIONS = 8
#: Matched samples count as at most this many independent ones against the
#: pose prior.
REGISTRATION_EFFECTIVE = 200
#: Fewer matched samples than this leave a frame at its given pose.
REGISTRATION_MIN_MATCHES = 30
#: A map cell is a plane to match when its smallest spread is this share of
#: the middle one, at most, and it holds this many samples.
REGISTRATION_FLATNESS = 0.15
REGISTRATION_MIN_SAMPLES = 8
#: The poses' expected error, the prior that holds the directions the scene
#: does not fix (one wall seen: sliding along it): rad and m, 1 sigma; and
#: the samples' noise about their plane, m (Huber scale).
POSE_PRIOR_ROTATION = math.radians(1.0)
POSE_PRIOR_TRANSLATION = 0.02
REGISTRATION_SIGMA = 0.01
#: The 8 cells whose centres surround a point (from the cell below its position
#: less half a cell).
_NEIGHBOURS = np.array([(i, j, k) for i in (0, 1) for j in (0, 1) for k in (0, 1)],
                       dtype=np.int64)


def _transform(points: NDArray[np.float64], r: NDArray[np.float64],
               t: NDArray[np.float64]) -> NDArray[np.float64]:
    """``points @ r.T + t`` for (N, 3) points, column by column: numpy's (N, 3) @
    (3, 3) is several times slower, and BLAS threads fight over a busy host."""
    out = np.empty((len(points), 3))
    x, y, z = points[:, 0], points[:, 1], points[:, 2]
    for i in range(3):
        np.multiply(x, r[i, 0], out=out[:, i])
        out[:, i] += y * r[i, 1]
        out[:, i] += z * r[i, 2]
        out[:, i] += t[i]
    return out


def _skew(v: NDArray[np.float64]) -> NDArray[np.float64]:
    return np.array([[0.0, -v[2], v[1]], [v[2], 0.0, -v[0]], [-v[1], v[0], 0.0]])


def _exp_so3(w: NDArray[np.float64]) -> NDArray[np.float64]:
    angle = float(np.linalg.norm(w))
    k = _skew(w)
    if angle < 1e-12:
        return np.eye(3) + k
    out: NDArray[np.float64] = (np.eye(3) + math.sin(angle) / angle * k
                                + (1.0 - math.cos(angle)) / angle**2 * (k @ k))
    return out


@dataclass(eq=False)
class _Moments:
    """A coarse grid of the map's samples' first and second moments, map frame:
    each cell's plane, for registering frames (point-to-plane ICP)."""

    cell: float
    keys: NDArray[np.int64] = field(default_factory=lambda: np.zeros(0, np.int64))
    count: NDArray[np.float64] = field(default_factory=lambda: np.zeros(0))
    first: NDArray[np.float64] = field(default_factory=lambda: np.zeros((0, 3)))
    second: NDArray[np.float64] = field(default_factory=lambda: np.zeros((0, 6)))
    _planes: tuple[NDArray[np.float64], NDArray[np.float64], NDArray[np.bool_]] | None = None
    _index: tuple[NDArray[np.int64], NDArray[np.int64], NDArray[np.int32]] | None = None

    def add(self, world: NDArray[np.float64]) -> None:
        keys = voxel_keys(world, self.cell)
        order = np.argsort(keys, kind="stable")
        keys, world = keys[order], world[order]
        unique, start, counts = np.unique(keys, return_index=True, return_counts=True)
        # Moments about the cell's centre: small numbers, no cancellation.
        local = world - voxel_centres(keys, self.cell)
        x, y, z = local[:, 0], local[:, 1], local[:, 2]
        products = np.stack([x * x, y * y, z * z, x * y, x * z, y * z], axis=1)
        merged, old_at, new_at = _merge(self.keys, unique)
        size = len(merged)
        self.count = _grown(self.count, old_at, size)
        self.first = _grown(self.first, old_at, size)
        self.second = _grown(self.second, old_at, size)
        self.keys = merged
        self.count[new_at] += counts
        self.first[new_at] += np.add.reduceat(local, start, axis=0)
        self.second[new_at] += np.add.reduceat(products, start, axis=0)
        self._planes = None
        self._index = None

    def planes(self) -> tuple[NDArray[np.float64], NDArray[np.float64], NDArray[np.bool_]]:
        """Each cell's mean (map frame), unit normal and whether it is a plane."""
        if self._planes is None:
            n = np.maximum(self.count, 1.0)[:, None]
            mean = self.first / n
            s = self.second / n
            cov = np.empty((len(n), 3, 3))
            cov[:, 0, 0], cov[:, 1, 1], cov[:, 2, 2] = s[:, 0], s[:, 1], s[:, 2]
            cov[:, 0, 1] = cov[:, 1, 0] = s[:, 3]
            cov[:, 0, 2] = cov[:, 2, 0] = s[:, 4]
            cov[:, 1, 2] = cov[:, 2, 1] = s[:, 5]
            cov -= mean[:, :, None] * mean[:, None, :]
            values, vectors = np.linalg.eigh(cov)
            flat = ((values[:, 0] <= REGISTRATION_FLATNESS * np.maximum(values[:, 1], 1e-12))
                    & (self.count >= REGISTRATION_MIN_SAMPLES))
            self._planes = (mean + voxel_centres(self.keys, self.cell), vectors[:, :, 0], flat)
        return self._planes

    def register(self, camera: NDArray[np.float64], given: NDArray[np.float64],
                 frames: int) -> NDArray[np.float64]:
        """The pose that best lays a frame's samples on the map's planes, near ``given``.

        Point-to-plane Gauss-Newton (Huber-weighted) with the poses' expected
        error as a prior (``POSE_PRIOR_*``): the directions the planes seen
        do not fix keep the given pose. The first frame keeps its pose.
        """
        if frames == 0 or len(self.keys) == 0:
            return given
        centres, normals, flat = self.planes()
        lo, dims, dense = self._dense()
        pick = np.linspace(0, len(camera) - 1, min(REGISTRATION_SAMPLES, len(camera)))
        source = camera[pick.astype(np.int64)]
        r0, t0 = given[:3, :3], given[:3, 3]
        # The correction: a rotation about the camera's centre (rad), then a
        # shift (m), map frame: world = exp(w) R0 x + t0 + v.
        delta = np.zeros(6)
        prior = np.diag([1.0 / POSE_PRIOR_ROTATION**2] * 3 + [1.0 / POSE_PRIOR_TRANSLATION**2] * 3)
        prior *= REGISTRATION_SIGMA**2  # in units of a sample's full weight
        for _ in range(REGISTRATION_ITERATIONS):
            rotation = _exp_so3(delta[:3])
            centred = _transform(source, rotation @ r0, np.zeros(3))
            world = centred + t0 + delta[3:]
            # The 8 cells around each sample: the plane nearest it.
            cells = ((np.floor(world / self.cell - 0.5).astype(np.int64) - lo)[:, None, :]
                     + _NEIGHBOURS)
            inside = np.all((cells >= 0) & (cells < dims), axis=2)
            flat_index = (cells[..., 0] * dims[1] + cells[..., 1]) * dims[2] + cells[..., 2]
            cell = np.where(inside, dense[np.where(inside, flat_index, 0)], -1)
            ok = cell >= 0
            cell = np.where(ok, cell, 0)
            ok &= flat[cell]
            diff = world[:, None, :] - centres[cell]
            residual = np.abs(np.einsum("ijk,ijk->ij", diff, normals[cell]))
            ok &= np.einsum("ijk,ijk->ij", diff, diff) <= REGISTRATION_REACH**2
            residual = np.where(ok, residual, np.inf)
            best = np.argmin(residual, axis=1)
            rows = np.arange(len(world))
            matched = np.isfinite(residual[rows, best])
            if matched.sum() < REGISTRATION_MIN_MATCHES:
                break
            p = world[matched]
            chosen = cell[rows[matched], best[matched]]
            qm, nm = centres[chosen], normals[chosen]
            r = np.einsum("ij,ij->i", p - qm, nm)
            jacobian = np.hstack([np.cross(centred[matched], nm), nm])
            # Huber weights at a robust scale of the residuals (not below the noise).
            scale = max(2.0 * REGISTRATION_SIGMA, 3.0 * float(np.median(np.abs(r))))
            weight = np.minimum(1.0, scale / np.maximum(np.abs(r), 1e-12))
            # The samples' errors are not independent (the map's own error is
            # common to them): they count as REGISTRATION_EFFECTIVE samples.
            weight *= min(1.0, REGISTRATION_EFFECTIVE / len(r))
            a = (jacobian * weight[:, None]).T @ jacobian + prior
            b = (jacobian * weight[:, None]).T @ r + prior @ delta
            step = np.linalg.solve(a, -b)
            rotation = _exp_so3(step[:3]) @ _exp_so3(delta[:3])
            delta = np.concatenate([_log_so3(rotation), delta[3:] + step[3:]])
            if np.linalg.norm(step[:3]) < 2e-4 and np.linalg.norm(step[3:]) < 2e-4:
                break
        out = np.eye(4)
        out[:3, :3] = _exp_so3(delta[:3]) @ r0
        out[:3, 3] = t0 + delta[3:]
        return out

    def _dense(self) -> tuple[NDArray[np.int64], NDArray[np.int64], NDArray[np.int32]]:
        """The cells as a dense index over their bounding box: lowest cell, size, index."""
        if self._index is None:
            centres = voxel_centres(self.keys, self.cell)
            cells = np.floor(centres / self.cell).astype(np.int64)
            lo = cells.min(axis=0)
            dims = cells.max(axis=0) - lo + 1
            if int(np.prod(dims)) > MAX_DENSE_LOOKUP:  # a huge map: its central part
                mid = np.median(cells, axis=0).astype(np.int64)
                half = round(MAX_DENSE_LOOKUP ** (1 / 3)) // 2
                lo = np.maximum(lo, mid - half)
                dims = np.minimum(dims, 2 * half)
            dense = np.full(int(np.prod(dims)), -1, dtype=np.int32)
            local = cells - lo
            inside = np.all((local >= 0) & (local < dims), axis=1)
            flat = (local[:, 0] * dims[1] + local[:, 1]) * dims[2] + local[:, 2]
            dense[flat[inside]] = np.flatnonzero(inside).astype(np.int32)
            self._index = (lo, dims, dense)
        return self._index

    def arrays(self) -> dict[str, NDArray[Any]]:
        return {"keys": self.keys, "count": self.count, "first": self.first,
                "second": self.second}

    @classmethod
    def from_arrays(cls, cell: float, arrays: dict[str, NDArray[Any]]) -> _Moments:
        if not arrays:
            return cls(cell)
        return cls(cell, np.array(arrays["keys"]), np.array(arrays["count"]),
                   np.array(arrays["first"]), np.array(arrays["second"]))


def _log_so3(r: NDArray[np.float64]) -> NDArray[np.float64]:
    angle = math.acos(max(-1.0, min(1.0, (float(np.trace(r)) - 1.0) / 2.0)))
    w = np.array([r[2, 1] - r[1, 2], r[0, 2] - r[2, 0], r[1, 0] - r[0, 1]])
    if angle < 1e-9:
        return 0.5 * w
    return angle / (2.0 * math.sin(angle)) * w


def _grown(values: NDArray[Any], old_at: NDArray[np.int64], size: int) -> NDArray[Any]:
    out = np.zeros((size, *values.shape[1:]), dtype=values.dtype)
    out[old_at] = values
    return out


@dataclass(frozen=True, slots=True, eq=False)
class SequenceReconstruction:
    """A posed sequence's fused map, reconstructed.

    Attributes
    ----------
    reconstruction : Reconstruction
        The map as a cloud: its scene in the world frame of the poses (the
        input frame; ``frame.rotation`` is aligned_from_world), one label per
        fused point, ``points_input`` the points (world frame, m).
    frame_labels : dict of frame name -> (H, W) uint8
        Each frame's pixels' contract label codes (0: invalid, or removed).
    frame_elements : dict of frame name -> (H, W) int32
        Each pixel's element index into ``scene.elements``, -1 for none.
    """

    reconstruction: Reconstruction
    frame_labels: dict[str, NDArray[np.uint8]]
    frame_elements: dict[str, NDArray[np.int32]]

    @property
    def scene(self) -> Scene:
        return self.reconstruction.scene


def _map_reconstruction(voxels: VoxelMap, params: Parameters, source: str,
                        sequence: SequenceInfo, gravity: NDArray[np.float64] | None,
                        initial_frame: NDArray[np.float64] | None,
                        progress: Progress | None) -> tuple[Reconstruction, NDArray[np.int64]]:
    """The fused map reconstructed as a cloud in the world frame; and its points' keys."""
    points, keys = voxels.points()
    if len(points) == 0:
        raise ReconstructionFailed(
            f"{source}: no valid depth in {voxels.frames} frames (expected depths "
            f"{params.depth_min}-{params.depth_max} m)")
    cloud = PointCloud(points, source=source)
    rec = reconstruct(cloud, params, gravity=gravity, progress=progress,
                      views=voxels.evidence(initial_frame))
    scene = rec.scene
    scene = replace(scene, input=replace(scene.input, sequence=sequence))
    return replace(rec, scene=scene), keys


#: A pixel not in a map voxel is looked for these many voxels along its ray
#: (nearest first), within three sigmas of the sensor's noise.
LABEL_STEPS = (-1, 1, -2, 2, -3, 3)
#: Voxels of the dense index of a map's labels at most (int32 each); a map
#: larger than that is looked up by binary search.
MAX_DENSE_LOOKUP = 32_000_000


class _VoxelLookup:
    """Which map point each pixel's voxel is (-1: none), world frame."""

    def __init__(self, keys: NDArray[np.int64], cell: float) -> None:
        self.keys, self.cell = keys, cell
        self.dense: NDArray[np.int32] | None = None
        self.lo = np.zeros(3, dtype=np.int64)
        self.dims = np.zeros(3, dtype=np.int64)
        if len(keys) == 0:
            return
        centres = voxel_centres(keys, cell)
        self.lo = np.floor(centres.min(axis=0) / cell).astype(np.int64)
        self.dims = np.floor(centres.max(axis=0) / cell).astype(np.int64) - self.lo + 1
        if int(np.prod(self.dims)) <= MAX_DENSE_LOOKUP:
            index = np.floor(centres / cell).astype(np.int64) - self.lo
            flat = (index[:, 0] * self.dims[1] + index[:, 1]) * self.dims[2] + index[:, 2]
            self.dense = np.full(int(np.prod(self.dims)), -1, dtype=np.int32)
            self.dense[flat] = np.arange(len(keys), dtype=np.int32)

    def pixels(self, depth: DepthFrame, pose: NDArray[np.float64], valid: NDArray[np.int64],
               params: Parameters) -> NDArray[np.int64]:
        """The map point of each ``valid`` pixel (flat indices) of a posed frame.

        The map holds the frames' filtered depths (:func:`filtered_depth`): a
        raw pixel whose voxel is not in the map is the nearest map voxel along
        its ray, within three sigmas of the sensor's noise.
        """
        if len(self.keys) == 0 or len(valid) == 0:
            return np.full(len(valid), -1, dtype=np.int64)
        rays = _rays(depth.intrinsics, depth.shape, 1)
        d = depth.depth_m.reshape(-1)[valid]
        rx, ry = rays[..., 0].reshape(-1)[valid], rays[..., 1].reshape(-1)[valid]
        r, t = pose[:3, :3], pose[:3, 3]
        out = self._find(rx * d, ry * d, d, r, t)
        todo = np.flatnonzero(out < 0)
        reach = 3.0 * axial_noise(d[todo], params) + 0.5 * self.cell
        for k in LABEL_STEPS:
            near = (out[todo] < 0) & (abs(k) * self.cell <= reach)
            todo, reach = todo[near], reach[near]
            if len(todo) == 0:
                break
            dk = d[todo] + k * self.cell
            out[todo] = self._find(rx[todo] * dk, ry[todo] * dk, dk, r, t)
        return out

    def _find(self, x: NDArray[np.float64], y: NDArray[np.float64], z: NDArray[np.float64],
              r: NDArray[np.float64], t: NDArray[np.float64]) -> NDArray[np.int64]:
        """The map point of each camera-frame point ``(x, y, z)`` of a frame at ``(r, t)``."""
        out = np.full(len(z), -1, dtype=np.int64)
        if self.dense is None:
            world = np.stack([x, y, z], axis=1) @ r.T + t
            at, found = locate(self.keys, voxel_keys(world, self.cell))
            out[found] = at[found]
            return out
        # Column by column, in voxel units: (N, 3) temporaries cost more than the sums.
        inside = np.ones(len(z), dtype=bool)
        flat = np.zeros(len(z), dtype=np.int64)
        for axis in range(3):
            a = r[axis] / self.cell
            index = np.floor(a[0] * x + a[1] * y + a[2] * z + t[axis] / self.cell
                             ).astype(np.int64) - self.lo[axis]
            inside &= (index >= 0) & (index < self.dims[axis])
            flat = flat * self.dims[axis] + index
        out[inside] = self.dense[flat[inside]]
        return out


def _frame_labels(depth: DepthFrame, pose: NDArray[np.float64], lookup: _VoxelLookup,
                  labels: NDArray[np.uint8], element: NDArray[np.int32], params: Parameters
                  ) -> tuple[NDArray[np.uint8], NDArray[np.int32]]:
    """A frame's pixels labelled as the map voxel each falls in."""
    h, w = depth.shape
    out = np.full(h * w, LABEL_UNUSED, dtype=np.uint8)
    out_element = np.full(h * w, -1, dtype=np.int32)
    d = depth.depth_m.reshape(-1)
    valid = np.flatnonzero((d >= params.depth_min) & (d <= params.depth_max))
    at = lookup.pixels(depth, pose, valid, params)
    found = at >= 0
    out[valid[found]] = labels[at[found]]
    out_element[valid[found]] = element[at[found]]
    return out.reshape(h, w), out_element.reshape(h, w)


def reconstruct_sequence(
    sequence: DepthSequence,
    params: Parameters | None = None,
    *,
    gravity: tuple[float, float, float] | NDArray[np.float64] | None = None,
    progress: Progress | None = None,
) -> SequenceReconstruction:
    """Fuse a posed depth sequence into one map and reconstruct the room.

    Parameters
    ----------
    sequence : DepthSequence
    params : Parameters, optional
    gravity : (3,) float, world frame, optional
        A vector pointing up in the world frame of the poses.
    progress : callable(stage, fraction), optional

    Returns
    -------
    SequenceReconstruction
        The scene in the world frame, and labels per frame.
    """
    params = params or Parameters()
    gravity_up = None if gravity is None else up_vector(gravity)
    start = time.perf_counter()
    voxels = VoxelMap(fusion_cell(params))
    registered: list[NDArray[np.float64]] = []  # map_from_camera, 16 numbers a frame
    for k, frame in enumerate(sequence):
        if progress is not None:
            progress("fuse", 0.5 * k / len(sequence))
        registered.append(voxels.add(frame.depth, frame.world_from_camera, params))
    fused_ms = (time.perf_counter() - start) * 1000.0
    names = tuple(ref.name for ref in sequence.frames)
    info = SequenceInfo(frames=len(names), layout=sequence.layout, names=names)
    rec, keys = _map_reconstruction(voxels, params, sequence.source, info, gravity_up, None,
                                    None if progress is None else
                                    (lambda s, f: progress(s, 0.5 + 0.4 * f)))
    start = time.perf_counter()
    frame_labels: dict[str, NDArray[np.uint8]] = {}
    frame_elements: dict[str, NDArray[np.int32]] = {}
    lookup = _VoxelLookup(keys, voxels.cell)
    for frame, pose in zip(sequence, registered, strict=True):
        labels, element = _frame_labels(frame.depth, pose, lookup, rec.labels,
                                        rec.element_index, params)
        frame_labels[frame.name] = labels
        frame_elements[frame.name] = element
    labels_ms = (time.perf_counter() - start) * 1000.0
    scene = rec.scene
    timings = (("fuse", round(fused_ms, 2)), *scene.timings_ms,
               ("frame_labels", round(labels_ms, 2)))
    rec = replace(rec, scene=replace(scene, timings_ms=timings))
    if progress is not None:
        progress("done", 1.0)
    return SequenceReconstruction(rec, frame_labels, frame_elements)


# ---------------------------------------------------------------------- stable ids


#: A wall of an update is the same wall as before when it lies on the same
#: axis this close (m) and their spans overlap; an object when their boxes
#: overlap by this share of the smaller one, or their centres are this close (m).
SAME_WALL_OFFSET = 0.15
#: Of the walls a grown wall overlaps, the one in its plane keeps its id: an
#: overlap counts for less the farther the planes, halved at this distance (m).
SAME_PLANE_OFFSET = 0.05
SAME_OBJECT_SHARE = 0.3
SAME_OBJECT_CENTRE = 0.3


def _box_iou(a: Cuboid, b: Cuboid) -> float:
    lo = np.maximum(a.lo, b.lo)
    hi = np.minimum(a.hi, b.hi)
    inter = float(np.prod(np.clip(hi - lo, 0.0, None)))
    union = float(np.prod(a.size)) + float(np.prod(b.size)) - inter
    return inter / union if union > 0 else 0.0


def _match(new: Iterable[Any], old: list[Any], score: Callable[[Any, Any], float]
           ) -> dict[str, str]:
    """Greedy one-to-one matching, best score first; new id -> old id."""
    pairs = sorted(((score(n, o), i, j) for i, n in enumerate(new) for j, o in enumerate(old)),
                   key=lambda p: -p[0])
    new_list = list(new)
    out: dict[str, str] = {}
    used: set[int] = set()
    for value, i, j in pairs:
        if value <= 0 or new_list[i].id in out or j in used:
            continue
        out[new_list[i].id] = old[j].id
        used.add(j)
    return out


def _wall_score(a: Wall, b: Wall) -> float:
    if a.axis != b.axis or abs(a.offset - b.offset) > SAME_WALL_OFFSET:
        return 0.0
    overlap = min(a.end, b.end) - max(a.start, b.start)
    if overlap <= 0:
        return 0.0
    return overlap / (1.0 + ((a.offset - b.offset) / SAME_PLANE_OFFSET) ** 2)


def _object_score(a: Cuboid, b: Cuboid) -> float:
    """How much two boxes are one object: overlap, as a share of the smaller
    (an object grows as more of it is seen), else the nearness of centres."""
    lo = np.maximum(a.lo, b.lo)
    hi = np.minimum(a.hi, b.hi)
    inter = float(np.prod(np.clip(hi - lo, 0.0, None)))
    smaller = min(float(np.prod(a.size)), float(np.prod(b.size)))
    share = inter / smaller if smaller > 0 else 0.0
    if share >= SAME_OBJECT_SHARE:
        return 1.0 + share + _box_iou(a, b)
    gap = float(np.linalg.norm(np.subtract(a.center, b.center)))
    return 1.0 - gap / SAME_OBJECT_CENTRE if gap < SAME_OBJECT_CENTRE else 0.0


def _number(identifier: str, prefix: str) -> int:
    tail = identifier[len(prefix):]
    return int(tail) if identifier.startswith(prefix) and tail.isdigit() else -1


def stable_ids(previous: Scene | None, scene: Scene, next_ids: dict[str, int],
               retired: Sequence[Element] = ()) -> tuple[Scene, dict[str, int]]:
    """``scene`` with its walls and objects named as in ``previous`` where they match.

    A wall keeps its id while it stays on its line (``SAME_WALL_OFFSET``) and
    overlaps what it was; an object while its box overlaps (``SAME_OBJECT_SHARE``
    of the smaller) or its centre stays near. An element of ``retired`` (in
    an earlier scene, not in ``previous``) that matches gets its id back.
    Everything new takes the next unused number of its kind (``next_ids``:
    prefix -> number), so an id is never reused for another element. References
    (rooms' walls, objects' wall and support) follow.
    """
    mapping: dict[str, str] = {}
    counters = dict(next_ids)
    old_walls = ([] if previous is None else list(previous.walls)) + [
        e for e in retired if isinstance(e, Wall)]
    old_objects = ([] if previous is None else list(previous.objects)) + [
        e for e in retired if isinstance(e, Cuboid)]
    groups = (("wall_", scene.walls, old_walls, _wall_score),
              ("oblique_wall_", scene.oblique_walls,
               [] if previous is None else list(previous.oblique_walls),
               lambda a, b: 1.0 if abs(a.offset - b.offset) < SAME_WALL_OFFSET
               and np.dot(a.normal, b.normal) > 0.99 else 0.0),
              ("object_", scene.objects, old_objects, _object_score))
    for prefix, new, old, score in groups:
        matched = _match(new, old, score)
        counters[prefix] = max([counters.get(prefix, 0)]
                               + [_number(e.id, prefix) + 1 for e in old])
        for element in new:
            if element.id in matched:
                mapping[element.id] = matched[element.id]
            else:
                mapping[element.id] = f"{prefix}{counters[prefix]}"
                counters[prefix] += 1

    def rename(identifier: str | None) -> str | None:
        return None if identifier is None else mapping.get(identifier, identifier)

    walls = tuple(replace(w, id=mapping[w.id]) for w in scene.walls)
    obliques = tuple(replace(w, id=mapping[w.id]) for w in scene.oblique_walls)
    objects = tuple(replace(o, id=mapping[o.id], attached_to=rename(o.attached_to),
                            supported_by=rename(o.supported_by)) for o in scene.objects)
    rooms = tuple(replace(room, walls=tuple(mapping.get(w, w) for w in room.walls))
                  for room in scene.rooms)
    return (replace(scene, walls=walls, oblique_walls=obliques, objects=objects, rooms=rooms),
            counters)


# ---------------------------------------------------------------------- map sessions


@dataclass(frozen=True, slots=True)
class MapUpdate:
    """What an append did: the frames so far, whether the scene changed, and the map."""

    frames: int
    changed: bool
    reconstruction: Reconstruction | None
    warning: str | None = None
    #: Whether the scene was derived again from the map (else the frame was
    #: fused and the scene kept: the map changed too little, ``MAP_UPDATE_*``).
    updated: bool = True


class MapState:
    """A map that grows a frame at a time, element ids stable across updates.

    The Manhattan frame is estimated once, when the map first holds a room,
    and refined with every update after (``ViewEvidence.initial_frame``).
    """

    def __init__(self, intrinsics: Intrinsics, params: Parameters, voxels: VoxelMap,
                 frame: NDArray[np.float64] | None = None,
                 next_ids: dict[str, int] | None = None,
                 current: Reconstruction | None = None) -> None:
        self.intrinsics = intrinsics
        self.params = params
        self.voxels = voxels
        self.frame = frame
        self.next_ids = dict(next_ids or {})
        self._current = current
        #: The frame the current scene was refined from (None: searched for).
        self._refined_from: NDArray[np.float64] | None = None
        #: Walls and objects of earlier scenes that the current one lacks (most
        #: recent last): one that comes back gets its id back.
        self._retired: list[Element] = []
        #: Voxels added, and frames fused, since the scene was derived.
        self._grown = 0
        self._stale = 0

    @classmethod
    def create(cls, intrinsics: Intrinsics, params: Parameters | None = None) -> MapState:
        params = params or Parameters()
        return cls(intrinsics, params, VoxelMap(fusion_cell(params)))

    @property
    def frames(self) -> int:
        return self.voxels.frames

    def reconstruction(self) -> Reconstruction | None:
        return self._current

    def append(self, depth: DepthFrame, world_from_camera: object,
               name: str | None = None, update: bool | None = None) -> MapUpdate:
        """Fuse one frame (camera frame depth, camera-to-world pose) and update the scene.

        The frame is always fused. The scene is derived again from the map
        when ``update`` is True; when it is None (the default), when the map
        has no scene yet, or its surface grew by ``MAP_UPDATE_SHARE`` since
        the scene was derived, or ``MAP_UPDATE_EVERY`` frames came since: a
        robot's stream of frames of what the map already holds changes
        nothing a client sees, and costs no update.

        Raises InvalidInput for a malformed pose (naming the frame) or a frame
        whose size differs from the map's intrinsics'. When the map does not
        hold a room yet, the update says why and the map keeps the frame.
        """
        label = name or f"frame {self.frames}"
        pose = check_pose(world_from_camera, label)
        self.intrinsics.check_image(*depth.shape)
        frame = depth if depth.intrinsics == self.intrinsics else DepthFrame(
            depth.depth_m, self.intrinsics, source=depth.source)
        before = len(self.voxels.keys)
        self.voxels.add(frame, pose, self.params)
        self._grown += len(self.voxels.keys) - before
        self._stale += 1
        if update is None:
            update = (self._current is None or self._stale >= MAP_UPDATE_EVERY
                      or self._grown >= MAP_UPDATE_SHARE * len(self.voxels.keys))
        if not update:
            return MapUpdate(self.frames, False, self._current, None, updated=False)
        self._grown = self._stale = 0
        info = SequenceInfo(frames=self.frames, layout="frames", names=())
        initial = self.frame
        try:
            rec, _ = _map_reconstruction(self.voxels, self.params, "map", info, None,
                                         initial, None)
        except (ReconstructionFailed, InvalidInput) as exc:
            return MapUpdate(self.frames, False, self._current, str(exc))
        previous = None if self._current is None else self._current.scene
        scene, self.next_ids = stable_ids(previous, rec.scene, self.next_ids, self._retired)
        self._retire(previous, scene)
        self._refined_from = initial
        self.frame = np.asarray(scene.frame.aligned_from_input, dtype=np.float64)
        rec = replace(rec, scene=scene)
        changed = previous is None or _content(previous) != _content(scene)
        self._current = rec
        return MapUpdate(self.frames, changed, rec)

    def _retire(self, previous: Scene | None, scene: Scene) -> None:
        now = {e.id for e in scene.walls} | {e.id for e in scene.objects}
        gone: list[Element] = []
        if previous is not None:
            gone += [w for w in previous.walls if w.id not in now]
            gone += [o for o in previous.objects if o.id not in now]
        kept = [e for e in self._retired if e.id not in now]
        self._retired = (kept + gone)[-MAX_RETIRED:]

    def to_bytes(self) -> bytes:
        """The map as an ``.npz`` (no pickle): the voxels, the frame, the ids; bounded."""
        meta = {"version": STATE_VERSION, "cell": self.voxels.cell, "frames": self.frames,
                "intrinsics": [self.intrinsics.fx, self.intrinsics.fy, self.intrinsics.cx,
                               self.intrinsics.cy, self.intrinsics.width,
                               self.intrinsics.height],
                "params": self.params.to_dict(), "next_ids": self.next_ids,
                "since_update": [self._grown, self._stale]}
        arrays = dict(self.voxels.arrays())
        arrays["meta"] = np.frombuffer(json.dumps(meta).encode(), dtype=np.uint8)
        if self.frame is not None:
            arrays["frame"] = self.frame
        if self._refined_from is not None:
            arrays["refined_from"] = self._refined_from
        arrays.update(_retired_arrays(self._retired))
        if self._current is not None:
            # The ids of the current scene, to name the rebuilt scene's elements alike.
            arrays["scene"] = np.frombuffer(scene_to_json(self._current.scene), dtype=np.uint8)
        buffer = io.BytesIO()
        np.savez(buffer, **arrays)  # type: ignore[arg-type]
        return buffer.getvalue()

    @classmethod
    def from_bytes(cls, data: bytes) -> MapState:
        """A map written by :meth:`to_bytes`; its scene is rebuilt from the voxels."""
        try:
            with np.load(io.BytesIO(data), allow_pickle=False) as npz:
                arrays = {name: npz[name] for name in npz.files}
            meta = json.loads(arrays.pop("meta").tobytes())
        except (ValueError, KeyError, OSError) as exc:
            raise InvalidInput(f"not a map state: {exc}") from exc
        if meta.get("version") != STATE_VERSION:
            raise InvalidInput(f"map state version {meta.get('version')!r}; expected "
                               f"{STATE_VERSION}")
        fx, fy, cx, cy, width, height = meta["intrinsics"]
        intrinsics = Intrinsics(fx, fy, cx, cy, width, height)
        params = Parameters(**meta["params"])
        frame = arrays.pop("frame", None)
        refined_from = arrays.pop("refined_from", None)
        saved = arrays.pop("scene", None)
        retired = _retired_from(arrays)
        voxels = VoxelMap.from_arrays(float(meta["cell"]), int(meta["frames"]), arrays)
        state = cls(intrinsics, params, voxels, frame, meta["next_ids"])
        state._retired = retired
        state._grown, state._stale = meta.get("since_update", [0, 0])
        if saved is not None:
            # The same voxels refined from the same frame give the same scene
            # (the pipeline is deterministic); the saved one gives the ids.
            previous = scene_from_dict(json.loads(saved.tobytes()))
            rec, _ = _map_reconstruction(voxels, params, "map", SequenceInfo(
                frames=voxels.frames, layout="frames", names=()), None, refined_from, None)
            scene, state.next_ids = stable_ids(previous, rec.scene, state.next_ids, retired)
            state._current = replace(rec, scene=scene)
            state._refined_from = refined_from
        return state


#: Retired elements a map remembers.
MAX_RETIRED = 128


def _retired_arrays(retired: Sequence[Element]) -> dict[str, NDArray[Any]]:
    """Retired walls and objects as plain arrays: what matching needs of them."""
    walls = [e for e in retired if isinstance(e, Wall)]
    objects = [e for e in retired if isinstance(e, Cuboid)]
    return {
        "retired_walls": np.array([[_number(w.id, "wall_"), "xy".index(w.axis), w.offset,
                                    w.start, w.end, w.inward] for w in walls],
                                  dtype=np.float64).reshape(-1, 6),
        "retired_objects": np.array([[_number(o.id, "object_"), *o.center, *o.size]
                                     for o in objects], dtype=np.float64).reshape(-1, 7),
    }


def _retired_from(arrays: dict[str, NDArray[Any]]) -> list[Element]:
    out: list[Element] = []
    for n, axis, offset, start, end, inward in arrays.pop("retired_walls", np.zeros((0, 6))):
        out.append(Wall(f"wall_{int(n)}", "x" if int(axis) == 0 else "y", float(offset),
                        int(inward), float(start), float(end), 0.0, None))
    for n, x, y, z, sx, sy, sz in arrays.pop("retired_objects", np.zeros((0, 7))):
        out.append(Cuboid(f"object_{int(n)}", (float(x), float(y), float(z)),
                          (float(sx), float(sy), float(sz))))
    return out


def _content(scene: Scene) -> tuple[Any, ...]:
    """What a client sees of a scene, without its timings."""
    return (scene.floor, scene.ceiling, scene.walls, scene.oblique_walls, scene.objects,
            scene.footprint, scene.rooms, scene.frame.aligned_from_input)


__all__ = [
    "MapState",
    "MapUpdate",
    "SequenceReconstruction",
    "VoxelMap",
    "reconstruct_sequence",
    "stable_ids",
]
