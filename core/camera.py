"""Pinhole intrinsics, named sensor presets and back-projection (thesis 3.2.1).

The camera frame is the contract's depth input frame: x right, y down,
z forward, metres.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np
from numpy.typing import NDArray

from manhattan_mesh.core.errors import InvalidInput


@dataclass(frozen=True, slots=True)
class Intrinsics:
    """Pinhole intrinsics in pixels.

    Parameters
    ----------
    fx, fy : float
        Focal lengths, px.
    cx, cy : float
        Principal point, px (pixel centres at integer coordinates).
    width, height : int or None
        Image size the intrinsics were calibrated for, px, when known.
    """

    fx: float
    fy: float
    cx: float
    cy: float
    width: int | None = None
    height: int | None = None

    def __post_init__(self) -> None:
        for name in ("fx", "fy", "cx", "cy"):
            value = getattr(self, name)
            if not math.isfinite(value):
                raise InvalidInput(f"intrinsics {name} must be finite, got {value!r}")
        if self.fx <= 0 or self.fy <= 0:
            raise InvalidInput(
                f"focal lengths must be positive pixels, got fx={self.fx}, fy={self.fy}"
            )

    @classmethod
    def parse(cls, text: str) -> Intrinsics:
        """Parse ``"fx,fy,cx,cy"`` (pixels), as the CLI and the service take it."""
        parts = [p for p in text.replace(" ", "").split(",") if p]
        if len(parts) != 4:
            raise InvalidInput(
                f"intrinsics must be four numbers fx,fy,cx,cy in pixels, got {text!r}"
            )
        try:
            fx, fy, cx, cy = (float(p) for p in parts)
        except ValueError as exc:
            raise InvalidInput(
                f"intrinsics must be four numbers fx,fy,cx,cy in pixels, got {text!r}"
            ) from exc
        return cls(fx, fy, cx, cy)

    def check_image(self, height: int, width: int) -> None:
        """Raise when the principal point lies outside an image of this size."""
        if not (0 <= self.cx < width and 0 <= self.cy < height):
            raise InvalidInput(
                f"principal point ({self.cx}, {self.cy}) px lies outside the "
                f"{width}x{height} depth image; check the intrinsics or the preset"
            )


@dataclass(frozen=True, slots=True)
class CameraPreset:
    """A named depth sensor: intrinsics plus the usual depth encoding."""

    name: str
    description: str
    intrinsics: Intrinsics
    depth_scale: float  # raw units per metre
    depth_encoding: str = "uint16"


CAMERA_PRESETS: dict[str, CameraPreset] = {
    p.name: p
    for p in (
        CameraPreset(
            "kinect_v1",
            "Microsoft Kinect v1 / Xbox 360, 640x480 depth, ROS/OpenNI default calibration",
            Intrinsics(525.0, 525.0, 319.5, 239.5, 640, 480),
            1000.0,
        ),
        CameraPreset(
            "kinect_v2",
            "Microsoft Kinect v2 / Xbox One, native 512x424 depth (libfreenect2 factory values)",
            Intrinsics(365.456, 365.456, 254.878, 205.395, 512, 424),
            1000.0,
        ),
        CameraPreset(
            "tum",
            "TUM RGB-D benchmark, 640x480, ROS default calibration, depth x5000",
            Intrinsics(525.0, 525.0, 319.5, 239.5, 640, 480),
            5000.0,
        ),
        CameraPreset(
            "tum_fr1",
            "TUM RGB-D freiburg1 sequences, 640x480, depth x5000",
            Intrinsics(517.3, 516.5, 318.6, 255.3, 640, 480),
            5000.0,
        ),
        CameraPreset(
            "tum_fr2",
            "TUM RGB-D freiburg2 sequences, 640x480, depth x5000",
            Intrinsics(520.9, 521.0, 325.1, 249.7, 640, 480),
            5000.0,
        ),
        CameraPreset(
            "tum_fr3",
            "TUM RGB-D freiburg3 sequences, 640x480, depth x5000",
            Intrinsics(535.4, 539.2, 320.1, 247.6, 640, 480),
            5000.0,
        ),
        CameraPreset(
            "primesense",
            "PrimeSense Carmine / Asus Xtion, 640x480, OpenNI default",
            Intrinsics(570.3422, 570.3422, 319.5, 239.5, 640, 480),
            1000.0,
        ),
        CameraPreset(
            "realsense_d435",
            "Intel RealSense D435 depth stream at 640x480 (nominal; calibrate for accuracy)",
            Intrinsics(382.6, 382.6, 320.5, 237.6, 640, 480),
            1000.0,
        ),
        CameraPreset(
            "nyu_v2",
            "NYU Depth v2 raw Kinect v1 depth camera, 640x480, raw disparity",
            Intrinsics(582.624, 582.691, 313.045, 238.444, 640, 480),
            1000.0,
            "nyu_disparity",
        ),
        CameraPreset(
            "sun_rgbd",
            "SUN RGB-D Kinect v1 frames, 640x480, bit-rotated millimetres",
            Intrinsics(570.34, 570.34, 320.0, 240.0, 640, 480),
            1000.0,
            "sun",
        ),
        CameraPreset(
            "7scenes",
            "Microsoft 7-Scenes, Kinect v1, 640x480, millimetres",
            Intrinsics(585.0, 585.0, 320.0, 240.0, 640, 480),
            1000.0,
        ),
    )
}


def get_camera_preset(name: str) -> CameraPreset:
    """Look a preset up by name; the error lists the known names."""
    try:
        return CAMERA_PRESETS[name.lower()]
    except KeyError:
        known = ", ".join(sorted(CAMERA_PRESETS))
        raise InvalidInput(f"unknown camera preset {name!r}; known presets: {known}") from None


def backproject(depth_m: NDArray[np.floating], intrinsics: Intrinsics) -> NDArray[np.float64]:
    """Back-project a depth map with the pinhole model (thesis 3.2.1).

    Parameters
    ----------
    depth_m : (H, W) float, metres
        Depth along the optical axis; invalid pixels may hold NaN or 0.
    intrinsics : Intrinsics

    Returns
    -------
    points_cam : (H, W, 3) float64, camera frame, metres
        Invalid pixels come out as NaN or zeros, as their depth.
    """
    height, width = depth_m.shape
    u = np.arange(width, dtype=np.float64)
    v = np.arange(height, dtype=np.float64)
    z = depth_m.astype(np.float64, copy=False)
    x = (u[None, :] - intrinsics.cx) / intrinsics.fx * z
    y = (v[:, None] - intrinsics.cy) / intrinsics.fy * z
    return np.stack([x, y, z], axis=-1)


def project(points_cam: NDArray[np.floating], intrinsics: Intrinsics) -> NDArray[np.float64]:
    """Project camera-frame points to pixel coordinates (u, v).

    Parameters
    ----------
    points_cam : (..., 3) float, camera frame, metres, z > 0

    Returns
    -------
    uv : (..., 2) float64, pixels
    """
    p = np.asarray(points_cam, dtype=np.float64)
    u = p[..., 0] / p[..., 2] * intrinsics.fx + intrinsics.cx
    v = p[..., 1] / p[..., 2] * intrinsics.fy + intrinsics.cy
    return np.stack([u, v], axis=-1)


#: An organised cloud is a pinhole camera's when its points reproject onto
#: their own pixels within this many pixels (the worst 1 % excepted).
PINHOLE_FIT_PX = 0.5
#: Least valid points to fit the intrinsics of an organised cloud.
PINHOLE_MIN_POINTS = 100


def fit_pinhole(
    points_cam: NDArray[np.floating], shape: tuple[int, int]
) -> Intrinsics | None:
    """The pinhole intrinsics of an organised cloud, or None when it is not a camera's.

    An organised cloud (a PCD with HEIGHT > 1) lists a camera's pixels row by
    row. When it is in that camera's frame (x right, y down, z forward), each
    pixel's column is ``u = fx x / z + cx`` and its row ``v = fy y / z + cy``:
    two straight-line fits. A cloud in another frame (already registered, or
    a spinning lidar's rings) does not fit and gives None.

    Parameters
    ----------
    points_cam : (H * W, 3) float, metres, NaN for missing pixels
    shape : (H, W)

    Returns
    -------
    Intrinsics or None
        With the image size set; None when fewer than ``PINHOLE_MIN_POINTS``
        points are valid or the fit misses by more than ``PINHOLE_FIT_PX``.
    """
    height, width = shape
    p = np.asarray(points_cam, dtype=np.float64).reshape(height * width, 3)
    index = np.arange(height * width)
    ok = np.isfinite(p).all(axis=1) & (p[:, 2] > 1e-6)
    if int(ok.sum()) < PINHOLE_MIN_POINTS:
        return None
    u = (index % width)[ok].astype(np.float64)
    v = (index // width)[ok].astype(np.float64)
    x, y = p[ok, 0] / p[ok, 2], p[ok, 1] / p[ok, 2]
    fits = []
    for ratio, pixel in ((x, u), (y, v)):
        if float(np.ptp(ratio)) <= 0:
            return None
        slope, intercept = np.polyfit(ratio, pixel, 1)
        residual = np.abs(slope * ratio + intercept - pixel)
        if slope <= 0 or float(np.percentile(residual, 99)) > PINHOLE_FIT_PX:
            return None
        fits.append((float(slope), float(intercept)))
    (fx, cx), (fy, cy) = fits
    if not (0 <= cx < width and 0 <= cy < height):
        return None
    return Intrinsics(fx, fy, cx, cy, width, height)
