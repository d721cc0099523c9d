"""A corpus of hostile uploads and parameters, each with the answer it must get.

Every case is one request to ``POST /v1/reconstructions`` (or, for the
``query`` cases, a GET) and the status and problem type the service must
answer with: a specific 4xx problem+json, never a 5xx, never a job accepted
that can only fail later. ``tests/service/test_hostile.py`` sends them all.

The files are built here, small: a header that declares more than its bytes
hold is the attack, not a large body.
"""

from __future__ import annotations

import io
import os
import signal
import struct
import zipfile
import zlib
from dataclasses import dataclass, field

import numpy as np
from PIL import Image

#: Form fields a depth image needs to be read.
K = {"intrinsics": "525,525,160,120", "depth_scale": "1000"}


@dataclass(frozen=True)
class Case:
    """One hostile request and the problem it must get."""

    name: str
    status: int
    code: str
    file_name: str = "upload.bin"
    content: bytes = b""
    fields: dict[str, str] = field(default_factory=dict)
    #: Instead of an upload: a GET of this path (query cases).
    get: str | None = None


def _room(n: int = 2000, seed: int = 0) -> np.ndarray:
    """``n`` points in a 4 x 3 x 2.5 m box: a valid cloud to hang bad parameters on."""
    return np.random.default_rng(seed).uniform((0, 0, 0), (4, 3, 2.5), size=(n, 3))


def _xyz(points: np.ndarray) -> bytes:
    return "\n".join(" ".join(f"{v:.4f}" for v in p) for p in points).encode() + b"\n"


def _ply(header_lines: list[str], body: bytes = b"", fmt: str = "binary_little_endian") -> bytes:
    header = ["ply", f"format {fmt} 1.0", *header_lines, "end_header"]
    return ("\n".join(header) + "\n").encode() + body


XYZ_F4 = ["property float x", "property float y", "property float z"]


def _ply_points(points: np.ndarray) -> bytes:
    body = points.astype("<f4").tobytes()
    return _ply([f"element vertex {len(points)}", *XYZ_F4], body)


def _pcd(lines: list[str], body: bytes = b"") -> bytes:
    return ("\n".join(["# .PCD v0.7", "VERSION 0.7", *lines]) + "\n").encode() + body


PCD_XYZ = ["FIELDS x y z", "SIZE 4 4 4", "TYPE F F F", "COUNT 1 1 1"]


def _npy(array: np.ndarray) -> bytes:
    buffer = io.BytesIO()
    np.save(buffer, array, allow_pickle=True)
    return buffer.getvalue()


def _npy_header(shape: tuple[int, ...], descr: str = "<f8") -> bytes:
    """An .npy header declaring ``shape`` with only 64 bytes of data after it."""
    text = f"{{'descr': '{descr}', 'fortran_order': False, 'shape': {shape}, }}"
    text += " " * (-(len(text) + 11) % 64) + "\n"
    return b"\x93NUMPY\x01\x00" + struct.pack("<H", len(text)) + text.encode() + b"\0" * 64


def _png(depth: np.ndarray) -> bytes:
    buffer = io.BytesIO()
    Image.fromarray(depth).save(buffer, format="PNG")
    return buffer.getvalue()


def _png_declaring(width: int, height: int) -> bytes:
    """A PNG whose IHDR declares ``width`` x ``height`` 16-bit pixels, with a tiny IDAT."""

    def chunk(kind: bytes, data: bytes) -> bytes:
        return (struct.pack(">I", len(data)) + kind + data
                + struct.pack(">I", zlib.crc32(kind + data) & 0xFFFFFFFF))

    ihdr = struct.pack(">IIBBBBB", width, height, 16, 0, 0, 0, 0)
    return (b"\x89PNG\r\n\x1a\n" + chunk(b"IHDR", ihdr)
            + chunk(b"IDAT", zlib.compress(b"\0" * 1024)) + chunk(b"IEND", b""))


def _png_zip_bomb() -> bytes:
    """A 16-bit 4000x4000 PNG of zeros (32 MB of pixels) that compresses to ~30 kB."""
    return _png(np.zeros((4000, 4000), dtype=np.uint16))


def _zip(members: dict[str, bytes]) -> bytes:
    buffer = io.BytesIO()
    with zipfile.ZipFile(buffer, "w", zipfile.ZIP_STORED) as archive:
        for name, data in members.items():
            archive.writestr(name, data)
    return buffer.getvalue()


_IDENTITY_POSE = b"1 0 0 0\n0 1 0 0\n0 0 1 0\n0 0 0 1\n"


def _seven_scenes(frames: int = 2, pose: bytes = _IDENTITY_POSE) -> dict[str, bytes]:
    """The members of a small 7-Scenes sequence: 320x240 ramps of millimetres."""
    depth = _png((np.arange(240 * 320) % 3000 + 500).astype(np.uint16).reshape(240, 320))
    members = {}
    for k in range(frames):
        members[f"seq/frame-{k:06d}.depth.png"] = depth
        members[f"seq/frame-{k:06d}.pose.txt"] = pose if k == frames - 1 else _IDENTITY_POSE
    return members


def _zip_declaring(members: dict[str, bytes], member: str, size: int) -> bytes:
    """A stored zip whose directory says ``member`` inflates to ``size`` bytes."""
    data = bytearray(_zip(members))
    at = data.find(b"PK\x01\x02")
    while at >= 0:
        name_length = struct.unpack("<H", data[at + 28 : at + 30])[0]
        if data[at + 46 : at + 46 + name_length].decode() == member:
            data[at + 24 : at + 28] = struct.pack("<I", size)
            break
        at = data.find(b"PK\x01\x02", at + 4)
    return bytes(data)


def _zip_counting(members: dict[str, bytes], count: int) -> bytes:
    """A zip whose end record declares ``count`` members."""
    data = bytearray(_zip(members))
    end = data.rfind(b"PK\x05\x06")
    data[end + 8 : end + 12] = struct.pack("<HH", count, count)
    return bytes(data)


def cases() -> list[Case]:
    """The corpus, in a stable order."""
    room = _room()
    good_xyz = _xyz(room)
    flat_png = _png(np.full((240, 320), 1500, dtype=np.uint16))  # one depth everywhere
    ramp_png = _png((np.arange(240 * 320) % 3000 + 500).astype(np.uint16).reshape(240, 320))
    ten = _room(10)
    c: list[Case] = []
    add = c.append

    # --- PLY headers and bodies -----------------------------------------------------
    add(Case("ply vertex count with a plus sign", 413, "input_too_large", "a.ply",
             _ply(["element vertex +1099511627776", *XYZ_F4], b"\0" * 24)))
    add(Case("ply vertex count padded with zeros past the limit", 413, "input_too_large",
             "a.ply", _ply(["element vertex 000000099999999999", *XYZ_F4], b"\0" * 24)))
    add(Case("ply face count of 2^40 after two vertices", 422, "invalid_input", "a.ply",
             _ply(["element vertex 2", *XYZ_F4, "element face 1099511627776",
                   "property list uchar int vertex_indices"], b"\0" * 24)))
    add(Case("ply element before the vertices with 2^40 rows", 422, "invalid_input", "a.ply",
             _ply(["element camera 1099511627776", "property float k", "element vertex 2",
                   *XYZ_F4], b"\0" * 24)))
    add(Case("ply vertex count larger than the body", 422, "invalid_input", "a.ply",
             _ply(["element vertex 5000000", *XYZ_F4], b"\0" * 1200)))
    add(Case("ply negative vertex count", 422, "invalid_input", "a.ply",
             _ply(["element vertex -5", *XYZ_F4], b"\0" * 24)))
    add(Case("ply list property in the vertex with a huge length", 422, "invalid_input",
             "a.ply", _ply(["element vertex 300", *XYZ_F4,
                            "property list uint float extra"],
                           (b"\0" * 12 + struct.pack("<I", 2**31)) * 3)))
    add(Case("ply with no end_header", 422, "invalid_input", "a.ply",
             b"ply\nformat binary_little_endian 1.0\nelement vertex 3\n" + b"\0" * 36))
    add(Case("ply unknown property type", 422, "invalid_input", "a.ply",
             _ply(["element vertex 300", "property quad x", "property float y",
                   "property float z"], b"\0" * 3600)))
    add(Case("ply without a z property", 422, "invalid_input", "a.ply",
             _ply(["element vertex 300", "property float x", "property float y"],
                  b"\0" * 2400)))
    add(Case("ply format 2.0", 422, "invalid_input", "a.ply",
             b"ply\nformat binary_little_endian 2.0\nelement vertex 1\n"
             + "\n".join(XYZ_F4).encode() + b"\nend_header\n" + b"\0" * 12))
    add(Case("ply ascii with words for numbers", 422, "invalid_input", "a.ply",
             _ply(["element vertex 300", *XYZ_F4], b"one two three\n" * 300, fmt="ascii")))
    add(Case("ply of 10 points", 422, "invalid_input", "a.ply", _ply_points(ten)))
    add(Case("ply of 5000 identical points", 422, "invalid_input", "a.ply",
             _ply_points(np.ones((5000, 3)))))
    add(Case("ply of NaN points only", 422, "invalid_input", "a.ply",
             _ply_points(np.full((500, 3), np.nan))))
    add(Case("ply in millimetres (spans 4000 m)", 422, "invalid_input", "a.ply",
             _ply_points(room * 1000)))
    add(Case("ply in kilometres (spans 4 mm)", 422, "invalid_input", "a.ply",
             _ply_points(room / 1000)))

    # --- PCD --------------------------------------------------------------------------
    add(Case("pcd COUNT of 10 million for z", 422, "invalid_input", "a.pcd",
             _pcd(["FIELDS x y z", "SIZE 4 4 4", "TYPE F F F", "COUNT 1 1 10000000",
                   "WIDTH 1", "HEIGHT 1", "POINTS 1", "DATA binary"], b"\0" * 64)))
    add(Case("pcd extra field with COUNT 10 million", 422, "invalid_input", "a.pcd",
             _pcd(["FIELDS x y z w", "SIZE 4 4 4 4", "TYPE F F F F", "COUNT 1 1 1 10000000",
                   "WIDTH 300", "HEIGHT 1", "POINTS 300", "DATA binary"], b"\0" * 3600)))
    add(Case("pcd WIDTH x HEIGHT not POINTS", 422, "invalid_input", "a.pcd",
             _pcd([*PCD_XYZ, "WIDTH 300", "HEIGHT 1", "POINTS 299", "DATA binary"],
                  b"\0" * 3600)))
    add(Case("pcd POINTS past the limit", 413, "input_too_large", "a.pcd",
             _pcd([*PCD_XYZ, "WIDTH 4000000000", "HEIGHT 1", "POINTS 4000000000",
                   "DATA binary"], b"\0" * 64)))
    add(Case("pcd WIDTH x HEIGHT overflowing 64 bits", 422, "invalid_input", "a.pcd",
             _pcd([*PCD_XYZ, "WIDTH 18446744073709551615", "HEIGHT 18446744073709551615",
                   "POINTS 1", "DATA binary"], b"\0" * 64)))
    add(Case("pcd negative POINTS", 422, "invalid_input", "a.pcd",
             _pcd([*PCD_XYZ, "WIDTH -1", "HEIGHT 1", "POINTS -1", "DATA binary"])))
    add(Case("pcd SIZE and TYPE of different lengths", 422, "invalid_input", "a.pcd",
             _pcd(["FIELDS x y z", "SIZE 4 4", "TYPE F F F", "WIDTH 300", "HEIGHT 1",
                   "POINTS 300", "DATA binary"], b"\0" * 3600)))
    add(Case("pcd TYPE F with SIZE 2", 422, "invalid_input", "a.pcd",
             _pcd(["FIELDS x y z", "SIZE 2 2 2", "TYPE F F F", "WIDTH 300", "HEIGHT 1",
                   "POINTS 300", "DATA binary"], b"\0" * 1800)))
    add(Case("pcd without FIELDS", 422, "invalid_input", "a.pcd",
             _pcd(["SIZE 4 4 4", "TYPE F F F", "WIDTH 300", "HEIGHT 1", "POINTS 300",
                   "DATA binary"], b"\0" * 3600)))
    add(Case("pcd without a z field", 422, "invalid_input", "a.pcd",
             _pcd(["FIELDS x y", "SIZE 4 4", "TYPE F F", "WIDTH 300", "HEIGHT 1",
                   "POINTS 300", "DATA binary"], b"\0" * 2400)))
    add(Case("pcd DATA of an unknown encoding", 422, "invalid_input", "a.pcd",
             _pcd([*PCD_XYZ, "WIDTH 300", "HEIGHT 1", "POINTS 300", "DATA zstd"],
                  b"\0" * 3600)))
    add(Case("pcd binary body shorter than declared", 422, "invalid_input", "a.pcd",
             _pcd([*PCD_XYZ, "WIDTH 3000", "HEIGHT 1", "POINTS 3000", "DATA binary"],
                  b"\0" * 3600)))
    add(Case("pcd compressed size claiming a 10^4 ratio", 422, "invalid_input", "a.pcd",
             _pcd([*PCD_XYZ, "WIDTH 300", "HEIGHT 1", "POINTS 300", "DATA binary_compressed"],
                  struct.pack("<II", 8, 3600) + b"\0" * 8)))
    add(Case("pcd compressed garbage", 422, "invalid_input", "a.pcd",
             _pcd([*PCD_XYZ, "WIDTH 300", "HEIGHT 1", "POINTS 300", "DATA binary_compressed"],
                  struct.pack("<II", 64, 3600) + bytes(range(64)))))
    add(Case("pcd ascii with too few values", 422, "invalid_input", "a.pcd",
             _pcd([*PCD_XYZ, "WIDTH 300", "HEIGHT 1", "POINTS 300", "DATA ascii"],
                  b"1 2\n" * 300)))

    # --- NPY --------------------------------------------------------------------------
    add(Case("npy of pickled objects", 422, "invalid_input", "a.npy",
             _npy(np.array([{"x": 1}] * 300, dtype=object))))
    add(Case("npy header declaring 10^12 points", 413, "input_too_large", "a.npy",
             _npy_header((10**12, 3))))
    add(Case("npy header declaring 10^6 x 10^6 pixels", 413, "input_too_large", "a.npy",
             _npy_header((10**6, 10**6))))
    add(Case("npy header larger than its data", 422, "invalid_input", "a.npy",
             _npy_header((5000, 3))))
    add(Case("npy of complex numbers", 422, "invalid_input", "a.npy",
             _npy(np.zeros((300, 3), dtype=np.complex128))))
    add(Case("npy of (N, 2) points", 422, "invalid_input", "a.npy", _npy(room[:, :2].copy())))
    add(Case("npy of 10 points", 422, "invalid_input", "a.npy", _npy(ten)))
    add(Case("npy depth map of 4 x 4 pixels", 422, "invalid_input", "a.npy",
             _npy(np.full((4, 4), 2.0)), dict(K)))
    add(Case("npy with a truncated header", 422, "invalid_input", "a.npy",
             b"\x93NUMPY\x01\x00\xff\x00{'descr'"))

    # --- depth images -----------------------------------------------------------------
    add(Case("png of one constant depth", 422, "invalid_input", "a.png",
             flat_png, dict(K)))
    add(Case("png of zeros (no valid pixel)", 422, "invalid_input", "a.png",
             _png(np.zeros((240, 320), dtype=np.uint16)), dict(K)))
    add(Case("png 16-bit zip bomb of zeros", 422, "invalid_input", "a.png",
             _png_zip_bomb(), dict(K)))
    add(Case("png declaring 100000 x 100000 pixels", 413, "input_too_large", "a.png",
             _png_declaring(100_000, 100_000), dict(K)))
    add(Case("png truncated after its header", 422, "invalid_input", "a.png",
             flat_png[:80], dict(K)))
    add(Case("png depth without intrinsics", 422, "invalid_input", "a.png",
             ramp_png, {"depth_scale": "1000"}))
    add(Case("png depth with a depth scale of 1e-9 (all beyond range)", 422, "invalid_input",
             "a.png", ramp_png, {**K, "depth_scale": "1e-9"}))

    # --- text and other bytes ---------------------------------------------------------
    add(Case("xyz with letters", 422, "invalid_input", "a.xyz", b"a b c\n" * 300))
    add(Case("xyz with two columns", 422, "invalid_input", "a.xyz", b"1 2\n" * 300))
    add(Case("xyz of 10 points", 422, "invalid_input", "a.xyz", _xyz(ten)))
    add(Case("xyz with infinities", 422, "invalid_input", "a.xyz",
             _xyz(room) + b"inf inf inf\n"))
    add(Case("empty file", 422, "invalid_input", "a.ply", b""))
    add(Case("random bytes", 415, "unsupported_format", "a.bin",
             np.random.default_rng(1).bytes(4096)))
    # A zip is read as a posed depth sequence: one with no sequence's layout inside stays
    # a 415 (no reader for it), saying which layouts were expected.
    add(Case("a zip archive", 415, "unsupported_format", "a.zip",
             b"PK\x03\x04" + b"\0" * 200))

    # --- zips of posed depth sequences --------------------------------------------------
    add(Case("zip holding no sequence", 415, "unsupported_format", "a.zip",
             _zip({"scan/room.ply": _ply_points(room), "readme.txt": b"hello"}), dict(K)))
    add(Case("zip member climbing out with ..", 422, "invalid_input", "a.zip",
             _zip({**_seven_scenes(), "seq/../../etc/cron.d/x": b"* * * * * root true"}),
             dict(K)))
    add(Case("zip member with an absolute path", 422, "invalid_input", "a.zip",
             _zip({**_seven_scenes(), "/etc/passwd": b"root::0:0::/:/bin/sh"}), dict(K)))
    add(Case("zip member declaring 4 GB uncompressed", 413, "input_too_large", "a.zip",
             _zip_declaring({**_seven_scenes(), "seq/pad.bin": b"\0" * 64}, "seq/pad.bin",
                            0xFFFFFFF0), dict(K)))
    add(Case("zip declaring 65000 members", 413, "input_too_large", "a.zip",
             _zip_counting(_seven_scenes(), 65000), dict(K)))
    add(Case("zip frame declaring 100000 x 100000 pixels", 413, "input_too_large", "a.zip",
             _zip({**_seven_scenes(), "seq/frame-000000.depth.png":
                   _png_declaring(100_000, 100_000)}), dict(K)))
    add(Case("zip of two sequences", 422, "invalid_input", "a.zip",
             _zip({**_seven_scenes(), **{k.replace("seq/", "other/"): v
                                         for k, v in _seven_scenes().items()}}), dict(K)))
    add(Case("zip sequence without intrinsics", 422, "invalid_input", "a.zip",
             _zip(_seven_scenes()), {"depth_scale": "1000"}))
    add(Case("zip sequence with a NaN pose", 422, "invalid_input", "a.zip",
             _zip(_seven_scenes(pose=_IDENTITY_POSE.replace(b"1 0 0 0", b"nan 0 0 0", 1))),
             dict(K)))
    add(Case("zip sequence with a scaled pose", 422, "invalid_input", "a.zip",
             _zip(_seven_scenes(pose=b"2 0 0 0 0 2 0 0 0 0 2 0 0 0 0 1")), dict(K)))
    add(Case("zip sequence with a depth map but no pose", 422, "invalid_input", "a.zip",
             _zip({k: v for k, v in _seven_scenes(3).items()
                   if k != "seq/frame-000001.pose.txt"}), dict(K)))
    add(Case("zip tum sequence without groundtruth.txt", 422, "invalid_input", "a.zip",
             _zip({"depth.txt": b"1.0 depth/1.0.png\n", "depth/1.0.png": flat_png}), dict(K)))
    add(Case("zip sequence whose first frame is not a png", 422, "invalid_input", "a.zip",
             _zip({**_seven_scenes(), "seq/frame-000000.depth.png": b"\x89PNG\r\n\x1a\n"
                   + b"\0" * 64}), dict(K)))
    add(Case("png bytes named and forced as npy", 422, "invalid_input", "a.npy",
             flat_png, {**K, "input_format": "npy"}))

    # --- parameters -------------------------------------------------------------------
    add(Case("params of 5000 nested brackets", 422, "invalid_input", "a.xyz", good_xyz,
             {"params": "[" * 5000 + "]" * 5000}))
    add(Case("params that are a list", 422, "invalid_input", "a.xyz", good_xyz,
             {"params": "[1, 2]"}))
    add(Case("params that are not JSON", 422, "invalid_input", "a.xyz", good_xyz,
             {"params": "{cell_size: 0.1"}))
    add(Case("an unknown parameter", 422, "invalid_input", "a.xyz", good_xyz,
             {"no_such_parameter": "1"}))
    add(Case("a NaN parameter", 422, "invalid_input", "a.xyz", good_xyz,
             {"cell_size": "nan"}))
    add(Case("a negative cell size", 422, "invalid_input", "a.xyz", good_xyz,
             {"cell_size": "-0.05"}))
    add(Case("a parameter of a nested object", 422, "invalid_input", "a.xyz", good_xyz,
             {"params": '{"cell_size": {"a": [1]}}'}))
    add(Case("a form field over 64 KiB", 413, "input_too_large", "a.xyz", good_xyz,
             {"params": '{"seed": 1' + " " * 70_000 + "}"}))
    add(Case("gravity of zeros", 422, "invalid_input", "a.xyz", good_xyz,
             {"gravity": "0,0,0"}))
    add(Case("gravity of NaN", 422, "invalid_input", "a.xyz", good_xyz,
             {"gravity": "nan,0,1"}))
    add(Case("gravity of two numbers", 422, "invalid_input", "a.xyz", good_xyz,
             {"gravity": "0,1"}))
    add(Case("gravity overflowing to infinity", 422, "invalid_input", "a.xyz", good_xyz,
             {"gravity": "1e309,0,0"}))
    add(Case("intrinsics of three numbers", 422, "invalid_input", "a.png",
             flat_png,
             {"intrinsics": "525,525,160"}))
    add(Case("intrinsics with a negative focal length", 422, "invalid_input", "a.png",
             flat_png,
             {"intrinsics": "-525,525,160,120"}))
    add(Case("an unknown camera preset", 422, "invalid_input", "a.png",
             flat_png, {"camera": "hubble"}))
    add(Case("a depth scale of zero", 422, "invalid_input", "a.png",
             flat_png,
             {**K, "depth_scale": "0"}))
    add(Case("a depth scale of NaN", 422, "invalid_input", "a.png",
             flat_png,
             {**K, "depth_scale": "nan"}))
    add(Case("an unknown input format", 415, "unsupported_format", "a.xyz", good_xyz,
             {"input_format": "las"}))
    add(Case("an unknown depth encoding", 422, "invalid_input", "a.png",
             flat_png,
             {**K, "depth_encoding": "float128"}))

    # --- queries ----------------------------------------------------------------------
    add(Case("a list cursor past 2^64", 422, "invalid_request",
             get="/v1/reconstructions?cursor=32465875857085177856"))
    add(Case("a negative list cursor", 422, "invalid_request",
             get="/v1/reconstructions?cursor=-1"))
    add(Case("a page size of zero", 422, "invalid_request", get="/v1/reconstructions?limit=0"))
    add(Case("a job id of 10 kB", 404, "job_not_found",
             get="/v1/reconstructions/" + "a" * 10_000))
    return c


def crash(*args: object) -> None:
    """A decoder that dies of a segmentation fault (runs in a decoding child)."""
    os.kill(os.getpid(), signal.SIGSEGV)
