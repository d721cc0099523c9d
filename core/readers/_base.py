"""What every reader shares: the protocol, the request, size limits, install hints.

A reader turns the bytes of one file into a :class:`~core.inputs.DepthFrame` or
a :class:`~core.inputs.PointCloud`. It sees the whole input as ``bytes`` (the
HTTP service has nothing else), checks the sizes its header declares against
:class:`ReadLimits` *before* decoding (as Pillow checks ``MAX_IMAGE_PIXELS``),
and raises only :mod:`core.errors` exceptions for anything a user can get
wrong.
"""

from __future__ import annotations

import importlib
import struct
import zlib
from dataclasses import dataclass
from types import ModuleType
from typing import TYPE_CHECKING, ClassVar, Literal, Protocol

from manhattan_mesh.core.errors import InputTooLarge, InvalidInput, UnsupportedFormat

if TYPE_CHECKING:  # annotations only: importing the readers' registry costs no numpy
    from manhattan_mesh.core.camera import CameraPreset, Intrinsics
    from manhattan_mesh.core.inputs import DepthFrame, PointCloud

ReaderKind = Literal["depth", "points"]

#: How raw depth values encode distance (:mod:`core.readers._depth` decodes them).
DEPTH_ENCODINGS: tuple[str, ...] = ("uint16", "sun", "nyu_disparity", "metres")

#: Exceptions third-party decoders raise on malformed or truncated bytes. A
#: reader catches these around its library call and re-raises them as
#: ``InvalidInput`` saying what was expected (``raise ... from exc``).
DECODE_ERRORS: tuple[type[BaseException], ...] = (
    ValueError,  # also UnicodeDecodeError, pydantic.ValidationError, TiffFileError
    TypeError,
    KeyError,
    IndexError,
    EOFError,
    OSError,  # also PIL.UnidentifiedImageError
    SyntaxError,  # Pillow's "broken PNG file"
    RuntimeError,
    struct.error,
    zlib.error,
)


@dataclass(frozen=True, slots=True)
class ReadLimits:
    """Size limits for untrusted input; ``None`` means no limit.

    Parameters
    ----------
    max_bytes : int or None
        Largest accepted file, bytes.
    max_points : int or None
        Most points a point cloud may declare (header) or hold.
    max_pixels : int or None
        Most pixels (H x W) a depth map may declare (header) or hold; in a
        sequence, each frame.
    max_frames : int or None
        Most frames a posed sequence (:func:`core.readers.read_sequence`) may hold.
    max_unpacked_bytes : int or None
        Most bytes the members of a zip may declare in all, uncompressed
        (checked from the zip's directory before anything is inflated).

    Exceeding a limit raises :class:`~core.errors.InputTooLarge`.
    """

    max_bytes: int | None = None
    max_points: int | None = None
    max_pixels: int | None = None
    max_frames: int | None = None
    max_unpacked_bytes: int | None = None

    def __post_init__(self) -> None:
        for name in ("max_bytes", "max_points", "max_pixels", "max_frames",
                     "max_unpacked_bytes"):
            value = getattr(self, name)
            if value is not None and (isinstance(value, bool) or value < 1):
                raise InvalidInput(
                    f"ReadLimits.{name} must be a positive count or None, got {value!r}"
                )


@dataclass(frozen=True, slots=True)
class ReadRequest:
    """Everything a reader needs besides the bytes, already validated.

    Parameters
    ----------
    source : str
        What is being read (path or upload name), for messages.
    intrinsics : Intrinsics or None
        Explicit intrinsics, px; they win over the camera preset's.
    camera : CameraPreset or None
        Named sensor: intrinsics, default depth scale and encoding.
    depth_scale : float or None
        Raw units per metre, when given explicitly by the caller.
    depth_encoding : str or None
        One of ``DEPTH_ENCODINGS``, when given explicitly by the caller.
    limits : ReadLimits
    """

    source: str
    intrinsics: Intrinsics | None = None
    camera: CameraPreset | None = None
    depth_scale: float | None = None
    depth_encoding: str | None = None
    limits: ReadLimits = ReadLimits()


class Reader(Protocol):
    """One input format. Built-ins and ``manhattan_mesh.readers`` plugins alike.

    A plugin's entry point names a class with this interface (instantiated
    with no arguments) or an instance of one. Depth readers should hand their
    raw 2-D array to :func:`core.readers.depth_frame_from_raw`, which applies
    the encoding, the depth scale and the intrinsics the same way for every
    format.
    """

    name: ClassVar[str]  # registry key, lower case: "ply"
    kind: ClassVar[ReaderKind]  # what it usually produces
    suffixes: ClassVar[tuple[str, ...]]  # (".ply",), lower case, with the dot
    description: ClassVar[str]

    def accept(self, head: bytes) -> bool:
        """Whether ``head`` (the first bytes) carries this format's signature."""
        ...

    def read(self, data: bytes, request: ReadRequest) -> DepthFrame | PointCloud:
        """Decode one whole file."""
        ...


def check_points(n_points: int, request: ReadRequest) -> None:
    """Raise ``InputTooLarge`` when ``n_points`` exceeds ``request.limits``."""
    limit = request.limits.max_points
    if limit is not None and n_points > limit:
        raise InputTooLarge(
            f"{request.source} holds {n_points} points; at most {limit} are accepted"
        )


def check_pixels(height: int, width: int, request: ReadRequest) -> None:
    """Raise ``InputTooLarge`` when ``height * width`` exceeds ``request.limits``."""
    limit = request.limits.max_pixels
    if limit is not None and height * width > limit:
        raise InputTooLarge(
            f"{request.source} is a {width}x{height} image ({height * width} pixels); "
            f"at most {limit} pixels are accepted"
        )


def require(module: str, package: str, what: str) -> ModuleType:
    """Import an optional dependency, or say how to install it.

    Parameters
    ----------
    module : str
        Module to import, e.g. ``"plyfile"``.
    package : str
        Distribution that provides it, for the hint.
    what : str
        What needs it, e.g. ``"reading PLY"``.
    """
    try:
        return importlib.import_module(module)
    except ImportError as exc:
        raise UnsupportedFormat(
            f"{what} needs the {package!r} package, which is not installed: "
            f"pip install {package}"
        ) from exc


def is_number(token: str) -> bool:
    """Whether a text token reads as a float (``"1e-3"``, ``"nan"``, ``"-2"``)."""
    try:
        float(token)
    except ValueError:
        return False
    return True
