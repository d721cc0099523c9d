"""Raw depth images to metres, once, for every depth format.

The only place that knows raw depth units. Encodings:

``"uint16"``
    Raw units; metres = raw / ``depth_scale`` (raw units per metre: 1000 for
    millimetre PNGs, 5000 for TUM).
``"sun"``
    SUN RGB-D's PNGs store millimetres rotated left by 3 bits; undo it with
    ``(raw >> 3) | (raw << 13)`` as uint16 (SUN RGB-D toolbox ``read3dPoints.m``;
    Open3D ``RGBDImage::CreateFromSUNFormat``), then divide by ``depth_scale``.
``"nyu_disparity"``
    NYU Depth v2 raw Kinect disparity; 2047 means no return and metres =
    351.3 / (1092.5 - raw) (NYU toolbox ``depth_rel2depth_abs.m``; Open3D
    ``RGBDImage::CreateFromNYUFormat``). ``depth_scale`` does not apply.
``"metres"``
    A float map already in metres.

Zero and NaN always mean "no measurement" and become NaN.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np
from numpy.typing import NDArray

from manhattan_mesh.core.camera import CAMERA_PRESETS, Intrinsics
from manhattan_mesh.core.errors import InvalidInput
from manhattan_mesh.core.inputs import DepthFrame
from manhattan_mesh.core.readers._base import DEPTH_ENCODINGS, ReadRequest

#: Raw units per metre when neither the caller nor a preset says: millimetres.
DEFAULT_DEPTH_SCALE = 1000.0

#: SUN RGB-D bit rotation, bits (read3dPoints.m).
_SUN_ROTATE_BITS = 3
#: NYU Depth v2 raw-disparity model (depth_rel2depth_abs.m): metres = a / (b - raw).
_NYU_NUMERATOR_M = 351.3
_NYU_OFFSET_RAW = 1092.5
#: Kinect v1's 11-bit "no return" code.
_NYU_NO_RETURN_RAW = 2047

#: A decoded median below this, m, means the unit or depth scale is wrong: no
#: depth sensor works at a few centimetres, but metres stored as integers
#: divided by 1000 land there.
_IMPLAUSIBLY_NEAR_MEDIAN_M = 0.05
#: Depths inside this range, m, count as plausible when a reader has to choose
#: between two interpretations of the same bytes (PGM byte order).
PLAUSIBLE_DEPTH_RANGE_M = (0.1, 20.0)
#: Relative tolerance for "the same aspect ratio" when scaling intrinsics.
_ASPECT_RTOL = 1e-3


@dataclass(frozen=True, slots=True)
class DepthDecoding:
    """How raw values become metres: an encoding and, for scaled ones, the scale.

    Parameters
    ----------
    encoding : str
        One of ``DEPTH_ENCODINGS``.
    depth_scale : float
        Raw units per metre; unused by ``"nyu_disparity"`` and ``"metres"``.
    """

    encoding: str
    depth_scale: float = DEFAULT_DEPTH_SCALE


def resolve_decoding(raw: NDArray[np.generic], request: ReadRequest) -> DepthDecoding:
    """Choose the encoding and depth scale for ``raw``, and check they fit its dtype.

    Explicit arguments win, then the camera preset, then the dtype: integer
    images hold raw units (``"uint16"``), float images metres. A preset's
    encoding describes the sensor's raw integer output, so it is not applied
    to a float map, which has already been converted to metres.

    Parameters
    ----------
    raw : (H, W) integer or float array, raw units
    request : ReadRequest

    Returns
    -------
    DepthDecoding
    """
    dtype = raw.dtype
    if np.issubdtype(dtype, np.bool_) or not np.issubdtype(dtype, np.number):
        raise InvalidInput(
            f"depth from {request.source} must be integer raw units or float metres, "
            f"got dtype {dtype}"
        )
    if np.issubdtype(dtype, np.complexfloating):
        raise InvalidInput(f"depth from {request.source} must be real, got dtype {dtype}")
    is_integer = bool(np.issubdtype(dtype, np.integer))
    preset = request.camera

    encoding = request.depth_encoding
    if encoding is None:
        if not is_integer:
            encoding = "metres"
        elif preset is not None:
            encoding = preset.depth_encoding
        else:
            encoding = "uint16"
    encoding = encoding.lower()
    if encoding not in DEPTH_ENCODINGS:
        raise InvalidInput(
            f"unknown depth encoding {request.depth_encoding!r}; "
            f"known encodings: {', '.join(DEPTH_ENCODINGS)}"
        )

    if encoding == "metres" and is_integer:
        raise InvalidInput(
            f"depth from {request.source} holds integers ({dtype}) but depth_encoding "
            "'metres' expects a float map in metres; integer depth images are raw sensor "
            "units: use depth_encoding 'uint16' with depth_scale (raw units per metre, "
            "e.g. 1000 for millimetres)"
        )
    if encoding in ("sun", "nyu_disparity") and not is_integer:
        raise InvalidInput(
            f"depth encoding {encoding!r} expects integer raw values, but {request.source} "
            f"holds {dtype}"
        )
    if request.depth_scale is not None and encoding in ("metres", "nyu_disparity"):
        raise InvalidInput(
            f"depth_scale={request.depth_scale:g} does not apply to depth encoding "
            f"{encoding!r}, which is converted to metres without a scale; give depth_scale "
            "only for raw 'uint16' or 'sun' maps"
        )

    if request.depth_scale is not None:
        depth_scale = float(request.depth_scale)
    elif preset is not None:
        depth_scale = float(preset.depth_scale)
    else:
        depth_scale = DEFAULT_DEPTH_SCALE
    if not (math.isfinite(depth_scale) and depth_scale > 0):
        raise InvalidInput(
            f"depth_scale must be a positive number of raw units per metre, got {depth_scale!r}"
        )
    return DepthDecoding(encoding, depth_scale)


def decode_depth(raw: NDArray[np.generic], decoding: DepthDecoding) -> NDArray[np.float64]:
    """Convert raw depth values to metres.

    Parameters
    ----------
    raw : (H, W) integer or float array, raw units (``decoding.encoding``)
    decoding : DepthDecoding

    Returns
    -------
    depth_m : (H, W) float64, metres
        NaN where there is no measurement (raw 0 or NaN; NYU 2047 or a
        disparity that gives no positive depth). Infinite inputs stay
        infinite, for ``DepthFrame`` to reject.
    """
    encoding = decoding.encoding
    if encoding == "sun":
        bits = raw.astype(np.uint16)
        rotated = (bits >> _SUN_ROTATE_BITS) | (bits << (16 - _SUN_ROTATE_BITS))
        depth_m = rotated.astype(np.float64) / decoding.depth_scale
    elif encoding == "nyu_disparity":
        disparity = raw.astype(np.float64)
        with np.errstate(divide="ignore", invalid="ignore"):
            depth_m = _NYU_NUMERATOR_M / (_NYU_OFFSET_RAW - disparity)
        no_return = (disparity >= _NYU_NO_RETURN_RAW) | (disparity <= 0) | ~(depth_m > 0)
        depth_m[no_return] = np.nan
    elif encoding == "uint16":
        depth_m = raw.astype(np.float64) / decoding.depth_scale
    else:  # metres
        depth_m = raw.astype(np.float64)
    # Zero and negative values are "no return" in every encoding.
    depth_m[depth_m <= 0] = np.nan
    return depth_m


def resolve_intrinsics(request: ReadRequest, height: int, width: int) -> Intrinsics:
    """The intrinsics for an ``height`` x ``width`` image, px.

    Explicit intrinsics win over the preset's. Intrinsics calibrated for
    another resolution are scaled when the aspect ratio matches (a binned or
    upsampled stream), keeping pixel centres at integer coordinates:
    ``c' = (c + 0.5) * s - 0.5``, ``f' = f * s``. Otherwise they do not
    describe this image and the call fails.

    Parameters
    ----------
    request : ReadRequest
    height, width : int
        Image size, px.

    Returns
    -------
    Intrinsics
        With ``width`` and ``height`` set to the image's.
    """
    if request.intrinsics is not None:
        base, what = request.intrinsics, "the given intrinsics"
    elif request.camera is not None:
        base, what = request.camera.intrinsics, f"camera preset {request.camera.name!r}"
    else:
        raise InvalidInput(
            f"{request.source} is a depth map, and a depth map needs the camera's "
            "intrinsics: give intrinsics fx,fy,cx,cy (pixels) or a camera preset "
            "(--intrinsics / --camera on the command line, form fields intrinsics / camera "
            "over HTTP); "
            f"known presets: {', '.join(sorted(CAMERA_PRESETS))}"
        )
    if base.width is None or base.height is None:
        return Intrinsics(base.fx, base.fy, base.cx, base.cy, width, height)
    if (base.width, base.height) == (width, height):
        return base
    scale_x = width / base.width
    scale_y = height / base.height
    if not math.isclose(scale_x, scale_y, rel_tol=_ASPECT_RTOL):
        raise InvalidInput(
            f"{request.source} is {width}x{height} px but {what} are for "
            f"{base.width}x{base.height} px, a different aspect ratio, so they cannot be "
            "scaled to this image; give intrinsics fx,fy,cx,cy for this image"
        )
    return Intrinsics(
        base.fx * scale_x,
        base.fy * scale_y,
        (base.cx + 0.5) * scale_x - 0.5,
        (base.cy + 0.5) * scale_y - 0.5,
        width,
        height,
    )


def build_depth_frame(
    depth_m: NDArray[np.float64], request: ReadRequest, decoding: DepthDecoding
) -> DepthFrame:
    """Wrap decoded metres in a ``DepthFrame`` with the resolved intrinsics.

    Parameters
    ----------
    depth_m : (H, W) float64, metres, NaN where invalid
    request : ReadRequest
    decoding : DepthDecoding
        How ``depth_m`` was decoded, for the unit sanity message.
    """
    if depth_m.ndim != 2:
        raise InvalidInput(
            f"a depth map must be 2-D (H, W), got shape {depth_m.shape} from {request.source}"
        )
    height, width = (int(n) for n in depth_m.shape)
    intrinsics = resolve_intrinsics(request, height, width)
    finite = depth_m[np.isfinite(depth_m)]
    if finite.size and float(np.median(finite)) < _IMPLAUSIBLY_NEAR_MEDIAN_M:
        median = float(np.median(finite))
        raise InvalidInput(
            f"depth from {request.source} decodes to a median of {median:g} m with "
            f"depth_encoding {decoding.encoding!r} and depth_scale {decoding.depth_scale:g} "
            "raw units per metre, closer than any depth sensor measures; check the "
            "encoding and the depth scale"
        )
    return DepthFrame(depth_m, intrinsics, source=request.source)


def depth_frame_from_raw(raw: NDArray[np.generic], request: ReadRequest) -> DepthFrame:
    """Decode a raw depth image into a ``DepthFrame``: the one path for every format.

    Parameters
    ----------
    raw : (H, W) integer or float array, raw units or metres
        As stored in the file; see the module docstring for the encodings.
    request : ReadRequest

    Returns
    -------
    DepthFrame
        ``depth_m`` in metres, camera frame, NaN where invalid.
    """
    if raw.ndim != 2:
        raise InvalidInput(
            f"a depth map must be one channel (H, W), got shape {raw.shape} from "
            f"{request.source}"
        )
    decoding = resolve_decoding(raw, request)
    return build_depth_frame(decode_depth(raw, decoding), request, decoding)
