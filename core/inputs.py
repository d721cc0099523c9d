"""Input values: what the readers produce and the pipeline consumes.

Arrays are copied on construction and made read-only, so an input cannot be
changed behind the pipeline's back.
"""

from __future__ import annotations

import math
from collections.abc import Sequence
from dataclasses import dataclass, field

import numpy as np
from numpy.typing import NDArray

from manhattan_mesh.core.camera import Intrinsics
from manhattan_mesh.core.errors import InvalidInput

#: Depth above which a "metres" map is almost certainly in raw units (mm).
_IMPLAUSIBLE_DEPTH_M = 100.0


def _frozen_copy(array: NDArray[np.generic], dtype: type[np.float64]) -> NDArray[np.float64]:
    out: NDArray[np.float64] = np.array(array, dtype=dtype, copy=True)
    out.setflags(write=False)
    return out


@dataclass(eq=False, slots=True)
class DepthFrame:
    """One organised depth frame (thesis chapter 3).

    Parameters
    ----------
    depth_m : (H, W) float64, metres, along the camera's optical axis
        Invalid pixels are NaN. Zeros from a sensor's "no return" must be
        turned into NaN by the reader.
    intrinsics : Intrinsics
        Pinhole model; the input frame is the camera frame (x right, y down,
        z forward).
    source : str
        What the frame was read from, for messages.
    """

    depth_m: NDArray[np.float64]
    intrinsics: Intrinsics
    source: str = "<array>"
    kind: str = field(default="depth", init=False)

    def __post_init__(self) -> None:
        depth = np.asarray(self.depth_m)
        if depth.ndim != 2:
            raise InvalidInput(f"a depth map must be 2-D (H, W), got shape {depth.shape}")
        if depth.shape[0] < 8 or depth.shape[1] < 8:
            raise InvalidInput(f"a depth map must be at least 8x8 pixels, got {depth.shape}")
        if not np.issubdtype(depth.dtype, np.number) or np.iscomplexobj(depth):
            raise InvalidInput(f"depth must be real numbers, got dtype {depth.dtype}")
        depth = depth.astype(np.float64)
        if np.isinf(depth).any():
            raise InvalidInput(
                f"depth from {self.source} contains {int(np.isinf(depth).sum())} infinite "
                "values; expected metres with NaN or 0 for missing pixels"
            )
        depth = np.where(depth > 0, depth, np.nan)
        valid = np.isfinite(depth)
        if not valid.any():
            raise InvalidInput(f"depth map from {self.source} has no valid pixel (all 0 or NaN)")
        median = float(np.median(depth[valid]))
        if median > _IMPLAUSIBLE_DEPTH_M:
            raise InvalidInput(
                f"depth from {self.source} has median {median:g} 'metres', which is not an "
                "indoor distance; the values look like raw sensor units (millimetres?): "
                "give the raw map with its depth scale (e.g. --depth-scale 1000)"
            )
        self.intrinsics.check_image(*depth.shape)
        self.depth_m = _frozen_copy(depth, np.float64)

    @property
    def shape(self) -> tuple[int, int]:
        h, w = self.depth_m.shape
        return int(h), int(w)

    @property
    def n_samples(self) -> int:
        return int(self.depth_m.size)


@dataclass(eq=False, slots=True)
class PointCloud:
    """An unorganised point cloud (thesis chapter 4).

    Parameters
    ----------
    points_input : (N, 3) float64, input frame, metres
        Rows with a NaN are missing points (organised clouds): they keep their
        place and get label 0. Infinite values are rejected.
    source : str
        What the cloud was read from, for messages.
    organised_shape : (H, W) or None
        The image grid of an *organised* cloud (a PCD with HEIGHT > 1, an
        ``(H, W, 3)`` array): point ``k`` is pixel ``(k // W, k % W)`` of a
        camera, and the input frame is that camera's frame (x right, y down,
        z forward), so its -y is roughly up. None for an unorganised cloud.
    """

    points_input: NDArray[np.float64]
    source: str = "<array>"
    organised_shape: tuple[int, int] | None = None
    kind: str = field(default="points", init=False)

    def __post_init__(self) -> None:
        points = np.asarray(self.points_input)
        if points.ndim != 2 or points.shape[1] != 3:
            raise InvalidInput(f"points must have shape (N, 3), got {points.shape}")
        if not np.issubdtype(points.dtype, np.number) or np.iscomplexobj(points):
            raise InvalidInput(f"points must be real numbers, got dtype {points.dtype}")
        if points.shape[0] == 0:
            raise InvalidInput(f"point cloud from {self.source} is empty")
        # The one copy (and conversion to float64); the checks read it. A reader may pass
        # a strided view of the file's bytes, so this is also where the values are read.
        points = _frozen_copy(points, np.float64)
        if not np.isfinite(points).all():  # some NaN (allowed) or inf: look closer
            n_infinite = int(np.isinf(points).any(axis=1).sum())
            if n_infinite:
                raise InvalidInput(
                    f"point cloud from {self.source} has {n_infinite} points with infinite "
                    "coordinates; expected finite metres (NaN marks a missing point, as in "
                    "organised ROS clouds)"
                )
            if not np.isfinite(points).all(axis=1).any():
                raise InvalidInput(
                    f"point cloud from {self.source} has no finite point (all NaN)"
                )
        if self.organised_shape is not None:
            height, width = (int(n) for n in self.organised_shape)
            if height < 1 or width < 1 or height * width != points.shape[0]:
                raise InvalidInput(
                    f"an organised cloud of {height}x{width} pixels must hold {height * width} "
                    f"points, got {points.shape[0]}"
                )
            self.organised_shape = (height, width)
        self.points_input = points

    @property
    def n_samples(self) -> int:
        return int(self.points_input.shape[0])


InputData = DepthFrame | PointCloud


#: An up vector whose every component is smaller than this is taken for zero.
MIN_UP_COMPONENT = 1e-9


def parse_vector3(text: str, what: str) -> tuple[float, float, float]:
    """``"x,y,z"`` as three finite floats; InvalidInput naming ``what`` otherwise."""
    parts = [p for p in text.replace(" ", "").split(",") if p]
    try:
        values = [float(p) for p in parts]
    except ValueError:
        values = []
    if len(values) != 3 or not all(math.isfinite(v) for v in values):
        raise InvalidInput(f"{what} must be three numbers X,Y,Z, got {text!r}")
    return values[0], values[1], values[2]


def up_vector(values: Sequence[float] | NDArray[np.float64], what: str = "gravity"
              ) -> NDArray[np.float64]:
    """A vector pointing up (an IMU's, say), any frame, as a unit vector of that frame.

    Raises InvalidInput unless it is three finite numbers, one at least
    ``MIN_UP_COMPONENT`` in size (smaller is a zero reading, not a direction). It
    is scaled by its largest component first, so ``1e308,1e308,1e308`` is as
    good an up as ``1,1,1`` (its length alone would overflow).
    """
    vector = np.asarray(values, dtype=np.float64).reshape(-1)
    if vector.shape != (3,) or not np.isfinite(vector).all():
        raise InvalidInput(f"{what} must be three finite numbers, got {values!r}")
    largest = float(np.abs(vector).max())
    if largest < MIN_UP_COMPONENT:
        raise InvalidInput(f"{what} must be a non-zero vector (pointing up), got {values!r}")
    vector = vector / largest
    unit: NDArray[np.float64] = vector / float(np.linalg.norm(vector))
    return unit
