"""Posed depth sequences from a folder or a zip, in the 7-Scenes and TUM RGB-D layouts.

Two layouts are read (either in a folder, or in a zip at its root or inside
one top folder):

``7scenes`` (Microsoft 7-Scenes, https://www.microsoft.com/en-us/research/project/rgb-d-dataset-7-scenes/)
    ``frame-NNNNNN.depth.png`` (16-bit depth) and ``frame-NNNNNN.pose.txt``
    (a 4x4 camera-to-world matrix, whitespace separated, metres), one pair
    per frame, in the order of the frame numbers. Colour images and other
    files are ignored. The layout implies no camera: intrinsics come from
    the caller (``intrinsics`` or ``camera``, e.g. the ``7scenes`` preset).
``tum`` (TUM RGB-D, https://cvg.cit.tum.de/data/datasets/rgbd-dataset/file_formats)
    ``depth.txt`` (``timestamp filename`` lines, ``#`` comments), the depth
    PNGs it names (``depth/...``), and ``groundtruth.txt`` (``timestamp tx
    ty tz qx qy qz qw``: the camera's position and orientation in the world,
    a unit quaternion, scalar last). Each depth frame takes the pose nearest
    in time, within :data:`TUM_MAX_TIME_DIFFERENCE_S` (the ``max_difference``
    default of TUM's ``associate.py``); frames before or after the
    trajectory are skipped and counted in a warning. Depth is x5000: the
    ``tum`` camera preset applies unless the caller gives a camera (its
    intrinsics lose to explicit ``intrinsics``, as always).

Depth goes through :func:`core.readers.read_input`, so depth scale, encoding
and camera presets behave as for one frame. Frames are read lazily
(:class:`core.sequence.FrameRef`); poses are read and checked
(:func:`core.sequence.check_pose`) at once, so a malformed pose is an error
naming its frame before anything is reconstructed.

A zip is untrusted input: its directory is checked before anything is
inflated (member count, the sum of the declared uncompressed sizes against
``ReadLimits.max_unpacked_bytes``, names that are absolute or climb out with
``..``), each member is inflated no further than its declared size, and each
depth image's size comes from its PNG header, against ``max_pixels``, before
it is decoded.
"""

from __future__ import annotations

import io
import logging
import os
import re
import struct
import zipfile
import zlib
from collections.abc import Callable, Sequence
from dataclasses import dataclass
from pathlib import Path
from typing import TYPE_CHECKING, BinaryIO

import numpy as np
from numpy.typing import NDArray

from manhattan_mesh.core.errors import InputTooLarge, InvalidInput, ReconError, UnsupportedFormat
from manhattan_mesh.core.inputs import DepthFrame
from manhattan_mesh.core.readers._base import ReadLimits, is_number
from manhattan_mesh.core.sequence import DepthSequence, FrameRef, Layout, check_pose

if TYPE_CHECKING:
    from manhattan_mesh.core.camera import Intrinsics

logger = logging.getLogger(__name__)

#: A zip's local file header and its end-of-central-directory record (an empty zip).
ZIP_SIGNATURES = (b"PK\x03\x04", b"PK\x05\x06")
#: Furthest a TUM depth frame may be from its pose in time, s (``associate.py``'s default).
TUM_MAX_TIME_DIFFERENCE_S = 0.02
#: The camera preset a TUM RGB-D sequence is read with when the caller names none.
TUM_CAMERA = "tum"
#: A quaternion's length may differ from 1 by this much: TUM prints four decimals.
QUATERNION_NORM_TOLERANCE = 1e-3
#: Largest pose file, bytes: a 4x4 matrix as text is a few hundred.
MAX_POSE_BYTES = 4096
#: Largest ``depth.txt`` or ``groundtruth.txt``, bytes (a long recording's is a few MB).
MAX_LIST_BYTES = 64 * 1024 * 1024
#: Members a zip may have per frame allowed (depth, pose or colour, ...), plus a few.
ZIP_MEMBERS_PER_FRAME = 4
ZIP_MEMBERS_EXTRA = 64
#: Folders of archivers' metadata, ignored in a zip (macOS's resource forks).
_IGNORED_TOP_FOLDERS = ("__MACOSX",)

_SEVEN_DEPTH = re.compile(r"frame-(\d+)\.depth\.png")
_SEVEN_POSE = re.compile(r"frame-(\d+)\.pose\.txt")
_TUM_DEPTH_LIST = "depth.txt"
_TUM_GROUNDTRUTH = "groundtruth.txt"
_TUM_HINT = "'timestamp tx ty tz qx qy qz qw'"
#: What a sequence looks like, for the messages that found none.
LAYOUTS_EXPECTED = (
    "a posed depth sequence: the 7-Scenes layout (frame-NNNNNN.depth.png with "
    "frame-NNNNNN.pose.txt) or the TUM RGB-D layout (depth.txt, depth/ and groundtruth.txt), "
    "at the top or inside one top folder"
)
#: PNG signature, and where the IHDR's width and height end (signature 8 + length and
#: type 8 + width and height 8).
_PNG_SIGNATURE = b"\x89PNG\r\n\x1a\n"
_PNG_IHDR_END = 24
#: Errors of inflating a member: a corrupt stream, a bad CRC, an unsupported
#: compression method or an encrypted member.
_INFLATE_ERRORS = (zipfile.BadZipFile, zlib.error, EOFError, OSError, NotImplementedError,
                   RuntimeError, ValueError)


# --- the files of a folder or a zip --------------------------------------------------------


class _Files:
    """Files by relative, '/'-separated name: a folder's or a zip's (one top folder's)."""

    label: str

    def top_names(self) -> tuple[str, ...]:
        """The files at the top (no folder in the name), sorted."""
        raise NotImplementedError

    def size(self, name: str) -> int | None:
        """The size of file ``name``, bytes (uncompressed); None when there is none."""
        raise NotImplementedError

    def read(self, name: str, limit: int | None) -> bytes:
        """The bytes of ``name`` (which exists), at most ``limit`` of them."""
        raise NotImplementedError

    def head(self, name: str, n: int) -> bytes:
        """The first ``n`` bytes of ``name`` (which exists)."""
        raise NotImplementedError

    def where(self, name: str) -> str:
        """``name`` as messages say it."""
        return f"{self.label}/{name}"

    def read_checked(self, name: str, limit: int | None) -> bytes:
        size = self.size(name)
        if size is None:
            raise InvalidInput(f"{self.where(name)} does not exist")
        if limit is not None and size > limit:
            raise InputTooLarge(
                f"{self.where(name)} is {size} bytes; at most {limit} are accepted")
        return self.read(name, limit)


def _unsafe_name(name: str) -> bool:
    """Whether ``name`` is absolute, names a drive, or climbs out with ``..``."""
    parts = name.replace("\\", "/").split("/")
    return (name.startswith(("/", "\\")) or bool(re.match(r"[A-Za-z]:", name))
            or ".." in parts or "\0" in name)


class _FolderFiles(_Files):
    def __init__(self, root: Path, label: str) -> None:
        self.root = root
        self.label = label

    def top_names(self) -> tuple[str, ...]:
        try:
            with os.scandir(self.root) as entries:
                return tuple(sorted(e.name for e in entries if e.is_file()))
        except OSError as exc:
            raise InvalidInput(f"cannot list folder {self.label}: {exc.strerror or exc}") from exc

    def _path(self, name: str) -> Path:
        if _unsafe_name(name):
            raise InvalidInput(f"{self.label}: {name!r} is not a relative path inside the folder")
        return self.root / name

    def size(self, name: str) -> int | None:
        path = self._path(name)
        try:
            return path.stat().st_size if path.is_file() else None
        except OSError:
            return None

    def read(self, name: str, limit: int | None) -> bytes:
        try:
            with open(self._path(name), "rb") as f:
                return f.read() if limit is None else f.read(limit + 1)
        except OSError as exc:
            raise InvalidInput(f"cannot read {self.where(name)}: {exc.strerror or exc}") from exc

    def head(self, name: str, n: int) -> bytes:
        return self.read(name, n)[:n]


class _ZipFiles(_Files):
    def __init__(self, archive: zipfile.ZipFile, infos: dict[str, zipfile.ZipInfo],
                 label: str) -> None:
        self.archive = archive
        self.infos = infos  # relative name (the top folder stripped) -> member
        self.label = label

    def top_names(self) -> tuple[str, ...]:
        return tuple(sorted(n for n in self.infos if "/" not in n))

    def size(self, name: str) -> int | None:
        info = self.infos.get(name)
        return None if info is None else info.file_size

    def _open(self, name: str) -> BinaryIO:
        info = self.infos[name]
        if info.flag_bits & 0x1:
            raise InvalidInput(f"{self.where(name)} is encrypted; expected a plain zip")
        try:
            return self.archive.open(info)  # type: ignore[return-value]
        except _INFLATE_ERRORS as exc:
            raise InvalidInput(f"cannot read {self.where(name)} from the zip: {exc}") from exc

    def read(self, name: str, limit: int | None) -> bytes:
        try:
            with self._open(name) as member:
                # Inflated no further than its declared size (zipfile stops there), nor
                # the limit; the CRC is checked at its end.
                return member.read() if limit is None else member.read(limit + 1)
        except InvalidInput:
            raise
        except _INFLATE_ERRORS as exc:
            raise InvalidInput(f"cannot read {self.where(name)} from the zip: {exc}") from exc

    def head(self, name: str, n: int) -> bytes:
        try:
            with self._open(name) as member:
                return member.read(n)
        except InvalidInput:
            raise
        except _INFLATE_ERRORS as exc:
            raise InvalidInput(f"cannot read {self.where(name)} from the zip: {exc}") from exc


def is_zip(head: bytes) -> bool:
    """Whether ``head`` (a file's first bytes) starts like a zip archive."""
    return bytes(head[:4]) in ZIP_SIGNATURES


def _declared_members(tail: bytes) -> int | None:
    """The member count a zip's end-of-central-directory record declares (``tail``: the
    file's last 64 KiB and 22 bytes), or None when it cannot be found (zipfile judges)."""
    at = tail.rfind(b"PK\x05\x06")
    if at < 0 or len(tail) < at + 22:
        return None
    (count,) = struct.unpack("<H", tail[at + 10 : at + 12])
    if count != 0xFFFF:
        return int(count)
    # ZIP64 (APPNOTE 4.3.14-15): the locator just before points to the ZIP64 record,
    # whose total entry count is a 64-bit field 32 bytes in.
    locator = tail.rfind(b"PK\x06\x07", 0, at)
    record = tail.rfind(b"PK\x06\x06", 0, locator if locator >= 0 else at)
    if record < 0 or len(tail) < record + 40:
        return None
    (count64,) = struct.unpack("<Q", tail[record + 32 : record + 40])
    return int(count64)


def _open_zip(source: bytes | Path, label: str, limits: ReadLimits) -> _ZipFiles:
    """The files of a zip (its bytes, or a path), its directory checked before anything
    is inflated."""
    stream: BinaryIO = io.BytesIO(source) if isinstance(source, bytes) else open(source, "rb")
    with stream:
        size = stream.seek(0, io.SEEK_END)
        _check_size(label, size, limits)
        if not is_zip(_read_at(stream, 0, 4)):
            raise UnsupportedFormat(
                f"{label} is neither a folder nor a zip archive; a sequence is read from a "
                f"folder or a zip of {LAYOUTS_EXPECTED}")
        if limits.max_frames is not None:
            # Counted from the end record, before zipfile lists every member in memory.
            most = ZIP_MEMBERS_PER_FRAME * limits.max_frames + ZIP_MEMBERS_EXTRA
            declared = _declared_members(_read_at(stream, max(0, size - (65536 + 22)), None))
            if declared is not None and declared > most:
                raise InputTooLarge(
                    f"{label} is a zip of {declared} members; at most {most} are accepted "
                    f"({limits.max_frames} frames)")
    try:
        # A path is opened again by zipfile, which then owns (and closes) the file.
        archive = zipfile.ZipFile(io.BytesIO(source) if isinstance(source, bytes) else source)
        members = archive.infolist()
    except (zipfile.BadZipFile, zipfile.LargeZipFile, OSError, EOFError, ValueError,
            struct.error, NotImplementedError) as exc:
        raise UnsupportedFormat(
            f"{label} is not a readable zip archive ({exc}); a zip is read as "
            f"{LAYOUTS_EXPECTED}") from exc
    seen: set[str] = set()
    total = 0
    for info in members:
        if _unsafe_name(info.filename):
            raise InvalidInput(
                f"{label}: zip member {info.filename!r} is not a relative path inside the "
                "archive (it is absolute or climbs out with '..'); refusing the archive")
        if info.filename in seen:
            raise InvalidInput(f"{label}: zip member {info.filename!r} appears twice")
        seen.add(info.filename)
        total += info.file_size
    if limits.max_unpacked_bytes is not None and total > limits.max_unpacked_bytes:
        raise InputTooLarge(
            f"{label} is a zip whose members declare {total} bytes uncompressed; at most "
            f"{limits.max_unpacked_bytes} are accepted")
    files = [i for i in members if not i.is_dir()
             and i.filename.split("/")[0] not in _IGNORED_TOP_FOLDERS]
    # The layout at the top, or inside the one top folder that holds one.
    prefix = ""
    if _detect({i.filename for i in files if "/" not in i.filename}) is None:
        tops = sorted({i.filename.split("/")[0] for i in files if "/" in i.filename})
        found = [t for t in tops if _detect({
            i.filename[len(t) + 1:] for i in files
            if i.filename.startswith(t + "/") and "/" not in i.filename[len(t) + 1:]})]
        if len(found) > 1:
            raise InvalidInput(
                f"{label} holds {len(found)} sequences ({', '.join(t + '/' for t in found)}); "
                "expected one: zip each on its own")
        if found:
            prefix = found[0] + "/"
    infos = {i.filename[len(prefix):]: i for i in files if i.filename.startswith(prefix)}
    where = f"{label}:{prefix.rstrip('/')}" if prefix else label
    return _ZipFiles(archive, infos, where)


def _read_at(stream: BinaryIO, offset: int, n: int | None) -> bytes:
    stream.seek(offset)
    return stream.read() if n is None else stream.read(n)


def _open_files(source: str | os.PathLike[str] | bytes, name: str | None,
                limits: ReadLimits) -> _Files:
    if isinstance(source, bytes | bytearray | memoryview):
        return _open_zip(bytes(source), name or "<bytes>", limits)
    if not isinstance(source, str | os.PathLike):
        raise InvalidInput(f"source must be a path or bytes, got {type(source).__name__}")
    path = Path(source)
    label = name or str(path)
    if path.is_dir():
        return _FolderFiles(path, label)
    try:
        return _open_zip(path, label, limits)
    except FileNotFoundError as exc:
        raise InvalidInput(f"input {path} does not exist") from exc
    except OSError as exc:
        raise InvalidInput(f"cannot read input {path}: {exc.strerror or exc}") from exc


def _check_size(label: str, size: int, limits: ReadLimits) -> None:
    if limits.max_bytes is not None and size > limits.max_bytes:
        raise InputTooLarge(f"{label} is {size} bytes; at most {limits.max_bytes} are accepted")


def _detect(top_names: set[str] | Sequence[str]) -> Layout | None:
    """The layout that file names at a sequence's top show, or None."""
    names = set(top_names)
    seven = any(_SEVEN_DEPTH.fullmatch(n) or _SEVEN_POSE.fullmatch(n) for n in names)
    tum = _TUM_DEPTH_LIST in names or _TUM_GROUNDTRUTH in names
    if seven and tum:
        raise InvalidInput(
            "the sequence holds both a 7-Scenes layout (frame-NNNNNN.depth.png) and a TUM "
            "RGB-D one (depth.txt, groundtruth.txt); expected one")
    return "7scenes" if seven else "tum" if tum else None


# --- the two layouts ------------------------------------------------------------------------


@dataclass(frozen=True, slots=True)
class _Frame:
    """One frame found in a layout: its name, its depth file and its pose."""

    name: str
    depth: str
    world_from_camera: NDArray[np.float64]


def _text(files: _Files, name: str, limit: int, what: str) -> str:
    size = files.size(name)
    if size is None:
        raise InvalidInput(f"{what}: {files.where(name)} does not exist")
    if size > limit:
        raise InvalidInput(f"{what}: {files.where(name)} is {size} bytes, more than the "
                           f"{limit} such a file can need")
    data = files.read(name, limit)
    try:
        return data.decode("utf-8-sig")
    except UnicodeDecodeError as exc:
        raise InvalidInput(f"{what}: {files.where(name)} is not text ({exc})") from exc


def _numbers(tokens: Sequence[str], what: str, expected: str) -> list[float]:
    try:
        return [float(t) for t in tokens]
    except ValueError:
        bad = next(t for t in tokens if not is_number(t))
        raise InvalidInput(f"{what}: {bad[:40]!r} is not a number; expected {expected}") from None


def _check_frames(count: int, label: str, limits: ReadLimits) -> None:
    if limits.max_frames is not None and count > limits.max_frames:
        raise InputTooLarge(
            f"{label} holds {count} frames; at most {limits.max_frames} are accepted")


def _seven_scenes(files: _Files, limits: ReadLimits) -> list[_Frame]:
    depth: dict[int, str] = {}
    pose: dict[int, str] = {}
    for name in files.top_names():
        for pattern, table in ((_SEVEN_DEPTH, depth), (_SEVEN_POSE, pose)):
            match = pattern.fullmatch(name)
            if match is None:
                continue
            number = int(match.group(1))
            if number in table:
                raise InvalidInput(f"{files.label}: frame number {number} appears twice "
                                   f"({table[number]}, {name})")
            table[number] = name
    no_pose = [depth[n].removesuffix(".depth.png") for n in sorted(set(depth) - set(pose))]
    no_depth = [pose[n].removesuffix(".pose.txt") for n in sorted(set(pose) - set(depth))]
    if no_pose:
        raise InvalidInput(
            f"{files.label}: {_few(no_pose)} {'has' if len(no_pose) == 1 else 'have'} a depth "
            f"map but no pose (expected {no_pose[0]}.pose.txt beside {no_pose[0]}.depth.png)")
    if no_depth:
        raise InvalidInput(
            f"{files.label}: {_few(no_depth)} {'has' if len(no_depth) == 1 else 'have'} a pose "
            f"but no depth map (expected {no_depth[0]}.depth.png beside "
            f"{no_depth[0]}.pose.txt)")
    if not depth:
        raise InvalidInput(f"{files.label}: no frame-NNNNNN.depth.png in the 7-Scenes layout")
    _check_frames(len(depth), files.label, limits)
    frames = []
    for number in sorted(depth):
        name = depth[number].removesuffix(".depth.png")
        what = f"pose of {name}"
        text = _text(files, pose[number], MAX_POSE_BYTES, what)
        values = _numbers(text.split(), f"{what} ({pose[number]})",
                          "16 numbers, a 4x4 camera-to-world matrix")
        frames.append(_Frame(name, depth[number], check_pose(values, name)))
    return frames


def _lines(text: str) -> list[tuple[int, list[str]]]:
    """Numbered, split lines of a TUM list, without comments and blank lines."""
    out = []
    for number, line in enumerate(text.splitlines(), start=1):
        stripped = line.strip()
        if stripped and not stripped.startswith("#"):
            out.append((number, stripped.split()))
    return out


def _tum_pose(values: list[float], frame: str, where: str) -> NDArray[np.float64]:
    """The camera-to-world matrix of ``tx ty tz qx qy qz qw``, checked."""
    from scipy.spatial.transform import Rotation

    t = np.asarray(values[:3], dtype=np.float64)
    q = np.asarray(values[3:], dtype=np.float64)
    pose = np.full((4, 4), np.nan)
    if np.isfinite(q).all() and np.isfinite(t).all():
        norm = float(np.linalg.norm(q))
        if abs(norm - 1.0) > QUATERNION_NORM_TOLERANCE:
            raise InvalidInput(
                f"pose of {frame} ({where}): the quaternion qx qy qz qw = "
                f"{' '.join(f'{v:g}' for v in q)} has length {norm:.4g}; expected a unit "
                "quaternion (a rotation)")
        pose = np.eye(4)
        pose[:3, :3] = Rotation.from_quat(q).as_matrix()  # scalar last, as TUM writes it
        pose[:3, 3] = t
    return check_pose(pose, frame)  # NaN and infinities: its message, naming the frame


def _tum(files: _Files, limits: ReadLimits) -> list[_Frame]:
    for name, role in ((_TUM_DEPTH_LIST, "lists the depth frames"),
                       (_TUM_GROUNDTRUTH, "gives the camera's poses")):
        if files.size(name) is None:
            raise InvalidInput(
                f"{files.label} is a TUM RGB-D sequence without {name}, which {role}; "
                f"expected {_TUM_DEPTH_LIST}, depth/ and {_TUM_GROUNDTRUTH}")
    depth_lines = _lines(_text(files, _TUM_DEPTH_LIST, MAX_LIST_BYTES, "depth frames"))
    _check_frames(len(depth_lines), files.label, limits)
    frames: list[tuple[float, str, str]] = []  # timestamp, name, file
    for number, tokens in depth_lines:
        where = f"{_TUM_DEPTH_LIST} line {number}"
        if len(tokens) != 2:
            raise InvalidInput(f"{files.label}: {where} has {len(tokens)} fields; expected "
                               "'timestamp filename'")
        (stamp,) = _numbers(tokens[:1], f"{files.label}: {where}", "a timestamp in seconds")
        if _unsafe_name(tokens[1]):
            raise InvalidInput(f"frame {tokens[0]} ({where}): {tokens[1]!r} is not a relative "
                               "path inside the sequence")
        frames.append((stamp, tokens[0], tokens[1]))
    if not frames:
        raise InvalidInput(f"{files.label}: {_TUM_DEPTH_LIST} lists no depth frame")
    frames.sort(key=lambda f: f[0])

    truth: list[tuple[float, int, list[str]]] = []  # timestamp, line, the 7 values
    for number, tokens in _lines(_text(files, _TUM_GROUNDTRUTH, MAX_LIST_BYTES, "poses")):
        where = f"{_TUM_GROUNDTRUTH} line {number}"
        (stamp,) = _numbers(tokens[:1], f"{files.label}: {where}", f"{_TUM_HINT}")
        truth.append((stamp, number, tokens[1:]))
    if not truth:
        raise InvalidInput(f"{files.label}: {_TUM_GROUNDTRUTH} holds no pose; expected "
                           f"{_TUM_HINT} lines")
    truth.sort(key=lambda t: t[0])
    times = np.array([t[0] for t in truth])
    first, last = float(times[0]), float(times[-1])

    out = []
    skipped = 0
    for stamp, name, depth_file in frames:
        if (stamp < first - TUM_MAX_TIME_DIFFERENCE_S
                or stamp > last + TUM_MAX_TIME_DIFFERENCE_S):
            skipped += 1
            continue
        at = int(np.searchsorted(times, stamp))
        nearest = min((i for i in (at - 1, at) if 0 <= i < len(times)),
                      key=lambda i: abs(times[i] - stamp))
        gap = abs(float(times[nearest]) - stamp)
        _, line, tokens = truth[nearest]
        where = f"{_TUM_GROUNDTRUTH} line {line}"
        if gap > TUM_MAX_TIME_DIFFERENCE_S:
            raise InvalidInput(
                f"frame {name} ({depth_file}): the nearest pose in {_TUM_GROUNDTRUTH} ({where}) "
                f"is {gap:.3f} s away; at most {TUM_MAX_TIME_DIFFERENCE_S} s is accepted "
                "(associate.py's max_difference)")
        if len(tokens) != 7:
            raise InvalidInput(f"pose of {name} ({where}): {len(tokens) + 1} fields; expected "
                               f"8, {_TUM_HINT}")
        values = _numbers(tokens, f"pose of {name} ({where})", _TUM_HINT)
        if files.size(depth_file) is None:
            raise InvalidInput(f"frame {name}: its depth map {files.where(depth_file)} "
                               f"(named in {_TUM_DEPTH_LIST}) does not exist")
        out.append(_Frame(name, depth_file, _tum_pose(values, name, where)))
    if skipped:
        logger.warning(
            "%s: %d of %d depth frames lie outside the trajectory's time span (%.3f-%.3f s, "
            "%s) and were skipped", files.label, skipped, len(frames), first, last,
            _TUM_GROUNDTRUTH)
    if not out:
        raise InvalidInput(
            f"{files.label}: none of the {len(frames)} depth frames lies within the time span "
            f"of {_TUM_GROUNDTRUTH} ({first:.3f}-{last:.3f} s), so none has a pose")
    return out


def _few(names: Sequence[str], most: int = 5) -> str:
    shown = ", ".join(names[:most])
    return shown + (f" and {len(names) - most} more" if len(names) > most else "")


def _check_header(files: _Files, frame: _Frame, limits: ReadLimits) -> None:
    """A frame's depth file against the byte and pixel limits, from its header only."""
    size = files.size(frame.depth)
    if size is None:
        raise InvalidInput(f"frame {frame.name}: {files.where(frame.depth)} does not exist")
    if limits.max_bytes is not None and size > limits.max_bytes:
        raise InputTooLarge(f"frame {frame.name}: {files.where(frame.depth)} is {size} bytes; "
                            f"at most {limits.max_bytes} are accepted")
    if limits.max_pixels is None:
        return
    head = files.head(frame.depth, _PNG_IHDR_END)
    if head.startswith(_PNG_SIGNATURE) and head[12:16] == b"IHDR" and len(head) >= 24:
        width, height = struct.unpack(">II", head[16:_PNG_IHDR_END])
        if width * height > limits.max_pixels:
            raise InputTooLarge(
                f"frame {frame.name}: {files.where(frame.depth)} is a {width}x{height} image "
                f"({width * height} pixels); at most {limits.max_pixels} pixels are accepted")


def _loader(files: _Files, frame: _Frame, options: dict[str, object],
            limits: ReadLimits) -> Callable[[], DepthFrame]:
    def load() -> DepthFrame:
        from manhattan_mesh.core.readers import read_input

        data = files.read_checked(frame.depth, limits.max_bytes)
        depth = read_input(data, name=files.where(frame.depth), limits=limits,
                           **options)  # type: ignore[arg-type]
        if not isinstance(depth, DepthFrame):
            raise InvalidInput(f"frame {frame.name}: {files.where(frame.depth)} holds a point "
                               "cloud; expected a depth map")
        return depth

    return load


# --- the entry points ------------------------------------------------------------------------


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
    """Read a posed depth sequence from a folder, a zip file or a zip's bytes.

    Parameters
    ----------
    source : str, os.PathLike or bytes
        A folder, a zip file's path, or a zip's bytes (an upload), holding the
        7-Scenes or the TUM RGB-D layout (see the module docstring).
    name : str or None
        What to call the source in messages; defaults to the path.
    intrinsics, camera, depth_scale, depth_encoding
        As for :func:`core.readers.read_input`, applied to every frame. A
        TUM RGB-D sequence defaults to the ``tum`` preset (depth x5000).
    limits : ReadLimits or None
        ``max_bytes`` for the zip and each depth file, ``max_pixels`` for each
        frame (from its header), ``max_frames`` and ``max_unpacked_bytes``.

    Returns
    -------
    DepthSequence
        Frames in order (frame number, or time), each with its checked
        camera-to-world pose; depth is read when a frame is.

    Raises
    ------
    UnsupportedFormat
        ``source`` is not a folder or a readable zip, or holds neither layout.
    InvalidInput
        A pose is malformed or missing (the message names the frame), a TUM
        frame has no pose within 0.02 s, a zip member's name is unsafe, or the
        depth maps have no intrinsics.
    InputTooLarge
        A limit in ``limits`` is exceeded.
    """
    from manhattan_mesh.core.readers import _resolve_camera

    limits = limits if limits is not None else ReadLimits()
    resolved_intrinsics, preset = _resolve_camera(intrinsics, camera)
    files = _open_files(source, name, limits)
    layout = _detect(files.top_names())
    if layout is None:
        raise UnsupportedFormat(f"{files.label} holds no sequence; expected {LAYOUTS_EXPECTED}")
    frames = _seven_scenes(files, limits) if layout == "7scenes" else _tum(files, limits)
    if layout == "tum" and preset is None:
        camera = TUM_CAMERA
        logger.info("%s: a TUM RGB-D sequence, read with camera preset %r (depth x5000)%s",
                    files.label, TUM_CAMERA,
                    " and the given intrinsics" if resolved_intrinsics is not None else "")
    elif resolved_intrinsics is None and preset is None:
        raise InvalidInput(
            f"{files.label} is a 7-Scenes sequence of depth maps, and depth maps need the "
            "camera's intrinsics, which the layout does not give: give intrinsics fx,fy,cx,cy "
            "(pixels) or a camera preset (--intrinsics / --camera on the command line, form "
            "fields intrinsics / camera over HTTP), e.g. camera 7scenes (585, 585, 320, 240) "
            "for 7-Scenes itself")
    for frame in frames:
        _check_header(files, frame, limits)
    options: dict[str, object] = {"intrinsics": resolved_intrinsics, "camera": camera,
                                  "depth_scale": depth_scale, "depth_encoding": depth_encoding}
    refs = tuple(FrameRef(f.name, f.world_from_camera, _loader(files, f, options, limits))
                 for f in frames)
    return DepthSequence(refs, source=files.label, layout=layout)


def is_sequence(source: str | os.PathLike[str] | bytes) -> bool:
    """Whether ``source`` is a folder holding a sequence's layout, or a zip holding one.

    Only names are looked at (nothing is inflated or decoded), so a sequence
    found here may still be refused by :func:`read_sequence` (a missing
    pose, a bad frame).
    """
    try:
        if isinstance(source, bytes | bytearray | memoryview):
            if not is_zip(bytes(source[:4])):
                return False
        elif Path(source).is_file():
            with open(source, "rb") as f:
                if not is_zip(f.read(4)):
                    return False
        elif not Path(source).is_dir():
            return False
        files = _open_files(source, None, ReadLimits())
        return _detect(files.top_names()) is not None
    except (ReconError, OSError, TypeError):
        return False


__all__ = [
    "LAYOUTS_EXPECTED",
    "TUM_CAMERA",
    "TUM_MAX_TIME_DIFFERENCE_S",
    "is_sequence",
    "is_zip",
    "read_sequence",
]
