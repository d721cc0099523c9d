"""Input readers: bytes or a path in, a ``DepthFrame`` or ``PointCloud`` out.

One module per format, one registry (:mod:`core.readers._registry`), one entry
point for callers, :func:`read_input`. The format comes from ``input_format``
when given, else from the file signature, else from the file name's suffix.

The formats are whatever the registry holds: the built-ins in
``_registry.BUILTIN_READERS`` (PLY, PCD, NPY, 16-bit PNG, 16-bit PGM, TIFF,
XYZ/CSV/TXT text, one module each) plus ``manhattan_mesh.readers`` plugins;
:func:`list_formats` describes them.

Depth maps need intrinsics (``intrinsics`` or a ``camera`` preset) and are
converted to metres here, once (see :mod:`core.readers._depth`).

A posed depth *sequence* (a folder or a zip in the 7-Scenes or TUM RGB-D
layout) is not one file: :func:`read_sequence` reads it into a
:class:`core.sequence.DepthSequence`, each frame's depth through
:func:`read_input`; :func:`is_sequence` tells one.
"""

from __future__ import annotations

import os
from pathlib import Path
from typing import TYPE_CHECKING, Any

from manhattan_mesh.core.errors import InputTooLarge, InvalidInput, UnsupportedFormat
from manhattan_mesh.core.readers._base import (
    DEPTH_ENCODINGS,
    Reader,
    ReaderKind,
    ReadLimits,
    ReadRequest,
    check_pixels,
    check_points,
)
from manhattan_mesh.core.readers._registry import (
    ENTRY_POINT_GROUP,
    SNIFF_BYTES,
    ReaderInfo,
    describe_formats,
    find_reader,
    list_formats,
    refresh_readers,
    sniff_format,
)

if TYPE_CHECKING:
    from manhattan_mesh.core.camera import CameraPreset, Intrinsics
    from manhattan_mesh.core.inputs import DepthFrame, PointCloud
    from manhattan_mesh.core.readers._depth import depth_frame_from_raw
    from manhattan_mesh.core.sequence import DepthSequence

__all__ = [
    "DEPTH_ENCODINGS",
    "ENTRY_POINT_GROUP",
    "ReadLimits",
    "ReadRequest",
    "Reader",
    "ReaderInfo",
    "ReaderKind",
    "check_pixels",
    "check_points",
    "depth_frame_from_raw",
    "is_sequence",
    "list_formats",
    "read_input",
    "read_sequence",
    "refresh_readers",
    "sniff_format",
]


def __getattr__(name: str) -> Any:
    # Loaded on first use: importing the package (the CLI's --help lists DEPTH_ENCODINGS)
    # costs no numpy; a reader module is imported when its format is read.
    if name == "depth_frame_from_raw":
        from manhattan_mesh.core.readers._depth import depth_frame_from_raw

        return depth_frame_from_raw
    raise AttributeError(f"module 'manhattan_mesh.core.readers' has no attribute {name!r}")


def read_sequence(
    source: str | os.PathLike[str] | bytes,
    *,
    name: str | None = None,
    intrinsics: Intrinsics | str | None = None,
    camera: str | None = None,
    depth_scale: float | None = None,
    depth_encoding: str | None = None,
    limits: ReadLimits | None = None,
) -> DepthSequence:
    """Read a posed depth sequence (a folder, a zip file or a zip's bytes).

    The 7-Scenes and TUM RGB-D layouts; see :func:`core.readers.sequence.read_sequence`.
    """
    from manhattan_mesh.core.readers import sequence

    return sequence.read_sequence(
        source, name=name, intrinsics=intrinsics, camera=camera, depth_scale=depth_scale,
        depth_encoding=depth_encoding, limits=limits)


def is_sequence(source: str | os.PathLike[str] | bytes) -> bool:
    """Whether ``source`` is a folder or a zip holding a posed depth sequence's layout."""
    from manhattan_mesh.core.readers import sequence

    return sequence.is_sequence(source)


def _load_source(
    source: str | os.PathLike[str] | bytes, name: str | None, limits: ReadLimits
) -> tuple[bytes, str, str | None]:
    """The bytes, a label for messages, and the name to take a suffix from."""
    if isinstance(source, bytes | bytearray | memoryview):
        data = bytes(source)
        label = name or "<bytes>"
        suffix_name = name
    elif isinstance(source, str | os.PathLike):
        path = Path(source)
        label = name or str(path)
        suffix_name = name or path.name
        try:
            if path.is_dir():
                raise InvalidInput(f"{path} is a directory; expected a depth map or point cloud")
            # Checked from the file system, before reading a byte.
            _check_bytes(label, path.stat().st_size, limits)
            data = path.read_bytes()
        except FileNotFoundError as exc:
            raise InvalidInput(f"input file {path} does not exist") from exc
        except OSError as exc:
            raise InvalidInput(f"cannot read input file {path}: {exc.strerror or exc}") from exc
    else:
        raise InvalidInput(f"source must be a path or bytes, got {type(source).__name__}")
    _check_bytes(label, len(data), limits)
    if not data:
        raise InvalidInput(f"{label} is empty (0 bytes); expected a depth map or point cloud")
    return data, label, suffix_name


def _check_bytes(label: str, size: int, limits: ReadLimits) -> None:
    if limits.max_bytes is not None and size > limits.max_bytes:
        raise InputTooLarge(f"{label} is {size} bytes; at most {limits.max_bytes} are accepted")


def _resolve_camera(
    intrinsics: Intrinsics | str | None, camera: str | None
) -> tuple[Intrinsics | None, CameraPreset | None]:
    from manhattan_mesh.core.camera import Intrinsics, get_camera_preset

    if isinstance(intrinsics, str):
        intrinsics = Intrinsics.parse(intrinsics)
    elif intrinsics is not None and not isinstance(intrinsics, Intrinsics):
        raise InvalidInput(
            "intrinsics must be an Intrinsics or a 'fx,fy,cx,cy' string (pixels), "
            f"got {type(intrinsics).__name__}"
        )
    preset = get_camera_preset(camera) if camera is not None else None
    return intrinsics, preset


def read_input(
    source: str | os.PathLike[str] | bytes,
    *,
    name: str | None = None,
    input_format: str | None = None,
    intrinsics: Intrinsics | str | None = None,
    camera: str | None = None,
    depth_scale: float | None = None,
    depth_encoding: str | None = None,
    limits: ReadLimits | None = None,
) -> DepthFrame | PointCloud:
    """Read a depth map or a point cloud from a path or from bytes.

    Parameters
    ----------
    source : str, os.PathLike or bytes
        A file path, or the file's bytes (the service passes uploads so).
    name : str or None
        The file name, for the suffix and for messages; defaults to the path.
    input_format : str or None
        A registered format name (``list_formats``) or suffix; overrides
        sniffing.
    intrinsics : Intrinsics, str or None
        Pinhole intrinsics, px, or ``"fx,fy,cx,cy"``; wins over the preset's.
    camera : str or None
        A camera preset name (``core.camera.CAMERA_PRESETS``); also gives the
        default depth scale and encoding of integer depth images.
    depth_scale : float or None
        Raw depth units per metre (1000 for millimetres, 5000 for TUM);
        default from the preset, else 1000.
    depth_encoding : str or None
        One of ``DEPTH_ENCODINGS``; default from the preset for integer
        images, else ``"uint16"`` for integer and ``"metres"`` for float ones.
    limits : ReadLimits or None
        Size limits for untrusted input; checked from headers before decoding.

    Returns
    -------
    DepthFrame or PointCloud
        Depth in metres along the optical axis, camera frame (x right, y down,
        z forward), NaN where invalid; or points, input frame, metres, with
        NaN rows kept.

    Raises
    ------
    UnsupportedFormat
        The format is unknown or cannot be told; the message lists the known ones.
    InvalidInput
        The bytes are not a valid file of that format, or the data or the
        parameters are not usable (missing intrinsics, wrong units, ...).
    InputTooLarge
        A limit in ``limits`` is exceeded.
    """
    from manhattan_mesh.core.inputs import DepthFrame, PointCloud

    limits = limits if limits is not None else ReadLimits()
    resolved_intrinsics, preset = _resolve_camera(intrinsics, camera)
    data, label, suffix_name = _load_source(source, name, limits)

    if input_format is not None:
        reader = find_reader(input_format)
    else:
        format_name = sniff_format(data[:SNIFF_BYTES], suffix_name)
        if format_name is None:
            suffix = Path(suffix_name).suffix if suffix_name else ""
            what = f"suffix {suffix!r} is not registered" if suffix else "there is no suffix"
            raise UnsupportedFormat(
                f"cannot tell the format of {label}: no known file signature and {what}; "
                f"known formats: {describe_formats()}; pass input_format to choose one"
            )
        reader = find_reader(format_name)

    request = ReadRequest(
        source=label,
        intrinsics=resolved_intrinsics,
        camera=preset,
        depth_scale=depth_scale,
        depth_encoding=depth_encoding,
        limits=limits,
    )
    result = reader.read(data, request)
    # Readers check declared sizes before decoding; plugins may not, so check what came out.
    if isinstance(result, PointCloud):
        check_points(result.n_samples, request)
    elif isinstance(result, DepthFrame):
        check_pixels(*result.shape, request)
    else:
        raise TypeError(
            f"reader {reader.name!r} returned {type(result).__name__}, "
            "expected a DepthFrame or a PointCloud"
        )
    return result
