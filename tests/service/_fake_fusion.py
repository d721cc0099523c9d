"""A stand-in for ``core.fusion.MapState`` (the interface only) until the real one lands.

Fuses frames as a set of 5 cm voxels (bounded) and reconstructs the fused
cloud with the core's pipeline after each append. Its ids are the pipeline's
(not kept stable); only the service's plumbing is tested against it.
"""

from __future__ import annotations

import io
import json
from dataclasses import dataclass
from typing import Any

import numpy as np

from manhattan_mesh.core.camera import Intrinsics
from manhattan_mesh.core.errors import ReconError
from manhattan_mesh.core.inputs import DepthFrame, PointCloud
from manhattan_mesh.core.params import Parameters
from manhattan_mesh.core.scene import Reconstruction

CELL_M = 0.05
STRIDE = 4


@dataclass
class MapUpdate:
    frames: int
    changed: bool
    reconstruction: Reconstruction | None


class FakeMapState:
    def __init__(self, intrinsics: Intrinsics, params: Parameters, points: np.ndarray,
                 frames: int) -> None:
        self.intrinsics, self.params, self.points, self._frames = (
            intrinsics, params, points, frames)
        self._result: Reconstruction | None = None
        self._dirty = True

    @classmethod
    def create(cls, intrinsics: Intrinsics, params: Parameters | None = None) -> FakeMapState:
        return cls(intrinsics, params or Parameters(), np.zeros((0, 3)), 0)

    @property
    def frames(self) -> int:
        return self._frames

    def append(self, depth: DepthFrame, world_from_camera: Any) -> MapUpdate:
        pose = np.asarray(world_from_camera, dtype=np.float64)
        d = depth.depth_m[::STRIDE, ::STRIDE]
        k = depth.intrinsics
        v, u = np.mgrid[0:depth.depth_m.shape[0]:STRIDE, 0:depth.depth_m.shape[1]:STRIDE]
        ok = np.isfinite(d)
        cam = np.stack([(u[ok] - k.cx) / k.fx * d[ok], (v[ok] - k.cy) / k.fy * d[ok], d[ok]], 1)
        world = cam @ pose[:3, :3].T + pose[:3, 3]
        both = np.concatenate([self.points, world])
        _, first = np.unique(np.floor(both / CELL_M).astype(np.int64), axis=0,
                             return_index=True)
        self.points = both[np.sort(first)]
        self._frames += 1
        before = None if self._result is None else self._result.scene
        self._dirty = True
        result = self.reconstruction()
        changed = result is not None and (before is None or result.scene != before)
        return MapUpdate(self._frames, changed, result if changed else None)

    def reconstruction(self) -> Reconstruction | None:
        if self._dirty:
            from manhattan_mesh.core.pipeline import reconstruct

            self._dirty = False
            try:
                self._result = reconstruct(PointCloud(self.points), self.params)
            except ReconError:
                self._result = None
        return self._result

    def to_bytes(self) -> bytes:
        buffer = io.BytesIO()
        k = self.intrinsics
        meta = {"k": [k.fx, k.fy, k.cx, k.cy], "params": self.params.to_dict(),
                "frames": self._frames}
        np.savez(buffer, points=self.points, meta=np.frombuffer(json.dumps(meta).encode(),
                                                                dtype=np.uint8))
        return buffer.getvalue()

    @classmethod
    def from_bytes(cls, data: bytes) -> FakeMapState:
        with np.load(io.BytesIO(data), allow_pickle=False) as arrays:
            meta = json.loads(arrays["meta"].tobytes())
            return cls(Intrinsics(*meta["k"]), Parameters.from_mapping(meta["params"]),
                       arrays["points"], meta["frames"])
