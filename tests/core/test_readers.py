"""Readers: round trips through the real libraries, the shared real files, every error path,
the registry and its plugins."""

from __future__ import annotations

import importlib.metadata
import io
import subprocess
import sys
import time
from dataclasses import dataclass
from pathlib import Path
from typing import Any, ClassVar

import numpy as np
import pypcd4
import pytest
import tifffile
from PIL import Image
from plyfile import PlyData, PlyElement

from manhattan_mesh.core.camera import Intrinsics
from manhattan_mesh.core.errors import InputTooLarge, InvalidInput, UnsupportedFormat
from manhattan_mesh.core.inputs import DepthFrame, PointCloud
from manhattan_mesh.core.plugins import PluginWarning
from manhattan_mesh.core.readers import (
    DEPTH_ENCODINGS,
    ENTRY_POINT_GROUP,
    ReadLimits,
    ReadRequest,
    depth_frame_from_raw,
    list_formats,
    read_input,
    refresh_readers,
    sniff_format,
)
from manhattan_mesh.core.readers._registry import BUILTIN_READERS

REAL = Path(__file__).resolve().parents[2].parent / "shared" / "data" / "real"
F32_EPS = float(np.finfo(np.float32).eps)


@pytest.fixture(autouse=True)
def _fresh_registry():
    refresh_readers()
    yield
    refresh_readers()


# ---------------------------------------------------------------------------- data


def _points(n: int = 200, seed: int = 0) -> np.ndarray:
    """(N, 3) float64, metres: a room-sized box of points."""
    rng = np.random.default_rng(seed)
    return rng.uniform([-3.0, -2.0, -1.3], [3.0, 2.0, 1.7], size=(n, 3))


def _depth_m(height: int = 48, width: int = 64) -> np.ndarray:
    """(H, W) float64, metres: a tilted plane 0.8..4 m with a few holes."""
    v, u = np.mgrid[0:height, 0:width]
    depth = 0.8 + 3.2 * (u + v) / (width + height)
    depth[height // 8, width // 9] = depth[height // 2, width // 2] = 0.0
    return depth


def _png_bytes(raw: np.ndarray) -> bytes:
    buffer = io.BytesIO()
    Image.fromarray(raw).save(buffer, format="PNG")
    return buffer.getvalue()


def _pgm_bytes(raw: np.ndarray, byte_order: str = ">", maxval: int = 65535) -> bytes:
    height, width = raw.shape
    header = f"P5\n# written by hand\n{width} {height}\n{maxval}\n".encode()
    return header + raw.astype(f"{byte_order}u2").tobytes()


def _ply_bytes(
    points: np.ndarray, *, text: bool, byte_order: str = "=", dtype: str = "f4", extra: bool = True
) -> bytes:
    fields = [("x", dtype), ("y", dtype), ("z", dtype)]
    if extra:
        fields += [("nx", "f4"), ("red", "u1")]
    vertex = np.zeros(len(points), dtype=fields)
    vertex["x"], vertex["y"], vertex["z"] = points.T
    elements = [PlyElement.describe(vertex, "vertex")]
    if extra:
        faces = np.empty(1, dtype=[("vertex_indices", "O")])
        faces["vertex_indices"][0] = np.array([0, 1, 2], dtype=np.int32)
        elements.append(PlyElement.describe(faces, "face"))
    buffer = io.BytesIO()
    PlyData(elements, text=text, byte_order=byte_order).write(buffer)
    return buffer.getvalue()


def _pcd_bytes(
    points: np.ndarray, encoding: pypcd4.Encoding, *, fields: tuple[str, ...] = ("x", "y", "z", "i")
) -> bytes:
    columns = np.column_stack([points, np.arange(len(points))])[:, : len(fields)]
    cloud = pypcd4.PointCloud.from_points(columns, fields, (np.float32,) * len(fields))
    return _save_pcd(cloud, encoding)


def _save_pcd(cloud: pypcd4.PointCloud, encoding: pypcd4.Encoding) -> bytes:
    """``cloud.save``, but binary_compressed even when LZF does not make the data smaller.

    pypcd4 writes plain binary instead when LZF output is not smaller (random
    floats), which would leave the compressed path untested.
    """
    buffer = io.BytesIO()
    cloud.save(buffer, encoding=encoding)
    if encoding != pypcd4.Encoding.BINARY_COMPRESSED or cloud.metadata.points == 0:
        return buffer.getvalue()
    import lzf  # python-neo-lzf, pypcd4's own dependency

    data = cloud.pc_data
    raw = b"".join(np.ascontiguousarray(data[name]).tobytes() for name in data.dtype.names)
    packed = lzf.compress(raw, 2 * len(raw) + 64)
    header = cloud.metadata.compose_header(data=encoding).encode()
    return header + np.array([len(packed), len(raw)], "<u4").tobytes() + packed


def _npy_bytes(array: np.ndarray) -> bytes:
    buffer = io.BytesIO()
    np.save(buffer, array)
    return buffer.getvalue()


def _npy_header(shape: tuple[int, ...], descr: str) -> bytes:
    """Only the header of a .npy file: the shape is declared, the data is missing."""
    buffer = io.BytesIO()
    np.lib.format.write_array_header_1_0(
        buffer, {"descr": descr, "fortran_order": False, "shape": shape}
    )
    return buffer.getvalue()


def _tiff_bytes(array: np.ndarray, **kwargs: Any) -> bytes:
    buffer = io.BytesIO()
    tifffile.imwrite(buffer, array, **kwargs)
    return buffer.getvalue()


K = "50,50,31.5,23.5"  # fx,fy,cx,cy px for the 64x48 synthetic maps


# ---------------------------------------------------------------------- point clouds


@pytest.mark.parametrize(
    ("text", "byte_order", "dtype"),
    [(True, "=", "f4"), (False, "<", "f4"), (False, ">", "f4"), (False, "<", "f8"),
     (True, "=", "f8")],
    ids=["ascii", "binary_le", "binary_be", "binary_double", "ascii_double"],
)
def test_ply_round_trip(tmp_path, text, byte_order, dtype):
    points = _points()
    path = tmp_path / "cloud.ply"
    path.write_bytes(_ply_bytes(points, text=text, byte_order=byte_order, dtype=dtype))
    cloud = read_input(path)
    assert isinstance(cloud, PointCloud)
    assert cloud.points_input.dtype == np.float64
    rtol = F32_EPS if dtype == "f4" else 1e-12
    np.testing.assert_allclose(cloud.points_input, points, rtol=rtol, atol=rtol)


@pytest.mark.parametrize(
    "encoding",
    [pypcd4.Encoding.ASCII, pypcd4.Encoding.BINARY, pypcd4.Encoding.BINARY_COMPRESSED],
    ids=lambda e: e.value,
)
def test_pcd_round_trip(tmp_path, encoding):
    points = _points()
    path = tmp_path / "cloud.pcd"
    path.write_bytes(_pcd_bytes(points, encoding))
    cloud = read_input(path)
    assert isinstance(cloud, PointCloud)
    np.testing.assert_allclose(cloud.points_input, points, rtol=F32_EPS, atol=1e-9)
    # the same bytes with an upload name, as the service passes them
    from_bytes = read_input(path.read_bytes(), name="upload.pcd")
    np.testing.assert_array_equal(from_bytes.points_input, cloud.points_input)


def test_organised_pcd_keeps_its_image_grid():
    points = _points(48)
    points[5] = np.nan
    unorganised = read_input(_pcd_bytes(points, pypcd4.Encoding.BINARY), name="u.pcd")
    assert unorganised.organised_shape is None
    text = _pcd_bytes(points, pypcd4.Encoding.ASCII).decode()
    organised = text.replace("WIDTH 48", "WIDTH 8").replace("HEIGHT 1", "HEIGHT 6")
    assert organised != text
    cloud = read_input(organised.encode(), name="o.pcd")
    assert cloud.organised_shape == (6, 8)
    assert np.isnan(cloud.points_input[5]).all()
    np.testing.assert_allclose(cloud.points_input[6:], points[6:], rtol=F32_EPS, atol=1e-9)


def test_npy_organised_points():
    grid = _points(48).reshape(6, 8, 3)
    cloud = read_input(_npy_bytes(grid), name="o.npy")
    assert isinstance(cloud, PointCloud)
    assert cloud.organised_shape == (6, 8)
    np.testing.assert_array_equal(cloud.points_input, grid.reshape(48, 3))


def test_organised_shape_must_match_the_points():
    with pytest.raises(InvalidInput, match="6x8 pixels must hold 48 points, got 47"):
        PointCloud(_points(47), organised_shape=(6, 8))


def test_nan_rows_are_kept(tmp_path):
    points = _points(50)
    points[[3, 17]] = np.nan
    for data, suffix in [(_pcd_bytes(points, pypcd4.Encoding.BINARY), ".pcd"),
                         (_ply_bytes(points, text=False), ".ply"),
                         (_npy_bytes(points), ".npy")]:
        cloud = read_input(data, name="organised" + suffix)
        assert cloud.points_input.shape == (50, 3)
        assert np.isnan(cloud.points_input[[3, 17]]).all()
        assert np.isfinite(np.delete(cloud.points_input, [3, 17], axis=0)).all()


@pytest.mark.parametrize(
    ("suffix", "text"),
    [
        (".xyz", "{rows}"),
        (".txt", "# a comment\n\n{rows}\n# trailing comment\n"),
        (".csv", "x,y,z,r,g,b\n{csv_rows}"),
        (".csv", "X, Y, Z\n{csv_spaced}"),
        (".txt", "x\ty\tz\tintensity\n{tab_rows}"),
    ],
    ids=["whitespace", "comments", "csv_header_extra_columns", "csv_spaces", "tsv_header"],
)
def test_text_point_clouds(tmp_path, suffix, text):
    points = _points(30)
    rows = "\n".join(" ".join(f"{v:.17g}" for v in p) for p in points)
    csv_rows = "\n".join(",".join(f"{v:.17g}" for v in p) + ",1,2,3" for p in points)
    csv_spaced = "\n".join(", ".join(f"{v:.17g}" for v in p) for p in points)
    tab_rows = "\n".join("\t".join(f"{v:.17g}" for v in p) + "\t0.5" for p in points)
    path = tmp_path / f"cloud{suffix}"
    path.write_text(text.format(rows=rows, csv_rows=csv_rows, csv_spaced=csv_spaced,
                                tab_rows=tab_rows))
    cloud = read_input(path)
    assert isinstance(cloud, PointCloud)
    np.testing.assert_allclose(cloud.points_input, points, rtol=1e-15)


def test_text_nan_rows_kept():
    cloud = read_input(b"1 2 3\nnan nan nan\n4 5 6\n", name="c.xyz")
    assert cloud.points_input.shape == (3, 3)
    assert np.isnan(cloud.points_input[1]).all()


def test_npy_points(tmp_path):
    points = _points().astype(np.float32)
    cloud = read_input(_npy_bytes(points), name="p.npy")
    assert isinstance(cloud, PointCloud)
    np.testing.assert_array_equal(cloud.points_input, points.astype(np.float64))


# ------------------------------------------------- fast paths against the libraries


def _plyfile_xyz(data: bytes) -> np.ndarray:
    """What plyfile reads from ``data``: the vertices' x, y, z as float64 (the reference)."""
    vertex = PlyData.read(io.BytesIO(data))["vertex"].data
    return np.column_stack([vertex["x"], vertex["y"], vertex["z"]]).astype(np.float64)


def _pypcd4_xyz(data: bytes) -> np.ndarray:
    cloud = pypcd4.PointCloud.from_fileobj(io.BufferedReader(io.BytesIO(data)))
    return np.asarray(cloud.numpy(("x", "y", "z")), dtype=np.float64)


def _ply_custom(
    points: np.ndarray, fields: list[tuple[str, str]], *, text: bool, byte_order: str = "<",
    faces: bool = False, before: np.ndarray | None = None,
) -> bytes:
    """A PLY of ``points`` with the vertex properties ``fields`` (x, y, z among them)."""
    rng = np.random.default_rng(1)
    vertex = np.zeros(len(points), dtype=fields)
    for name, kind in fields:
        if name in ("x", "y", "z"):
            vertex[name] = points[:, "xyz".index(name)]
        else:
            vertex[name] = rng.integers(0, 200, len(points)).astype(kind)
    elements = [] if before is None else [PlyElement.describe(before, "camera")]
    elements.append(PlyElement.describe(vertex, "vertex"))
    if faces:
        face = np.empty(3, dtype=[("vertex_indices", "O")])
        for i in range(3):
            face["vertex_indices"][i] = np.arange(i, i + 3 + i, dtype=np.int32)
        elements.append(PlyElement.describe(face, "face"))
    buffer = io.BytesIO()
    PlyData(elements, text=text, byte_order=byte_order).write(buffer)
    return buffer.getvalue()


def _ply_with_list_in_vertex(points: np.ndarray) -> bytes:
    vertex = np.empty(len(points), dtype=[("x", "f4"), ("y", "f4"), ("z", "f4"), ("ids", "O")])
    vertex["x"], vertex["y"], vertex["z"] = points.T
    for i in range(len(points)):
        vertex["ids"][i] = np.arange(i % 3, dtype=np.int32)
    buffer = io.BytesIO()
    PlyData([PlyElement.describe(vertex, "vertex")], byte_order="<").write(buffer)
    return buffer.getvalue()


XYZ_F4 = [("x", "f4"), ("y", "f4"), ("z", "f4")]
PLY_LAYOUTS = {
    "xyz_float": XYZ_F4,
    "xyz_double": [("x", "f8"), ("y", "f8"), ("z", "f8")],
    "colours_after": [*XYZ_F4, ("red", "u1"), ("green", "u1"), ("blue", "u1")],
    "normals_before": [("nx", "f4"), ("ny", "f4"), ("nz", "f4"), *XYZ_F4],
    "interleaved": [("red", "u1"), ("x", "f8"), ("q", "i2"), ("y", "f8"), ("z", "f4"),
                    ("w", "u4")],
}


@pytest.mark.parametrize("layout", list(PLY_LAYOUTS))
@pytest.mark.parametrize("faces", [False, True], ids=["no_faces", "faces"])
@pytest.mark.parametrize(
    ("text", "byte_order"), [(False, "<"), (False, ">"), (True, "=")],
    ids=["binary_le", "binary_be", "ascii"],
)
def test_ply_fast_path_equals_plyfile(monkeypatch, layout, faces, text, byte_order):
    data = _ply_custom(_points(300), PLY_LAYOUTS[layout], text=text, byte_order=byte_order,
                       faces=faces)
    expected = _plyfile_xyz(data)
    monkeypatch.setitem(sys.modules, "plyfile", None)  # the fast path must not need it
    cloud = read_input(data, name="t.ply")
    assert cloud.points_input.dtype == np.float64
    np.testing.assert_array_equal(cloud.points_input, expected)


@pytest.mark.parametrize("text", [False, True], ids=["binary", "ascii"])
def test_ply_fixed_element_before_the_vertices(monkeypatch, text):
    camera = np.zeros(2, dtype=[("view_px", "f4"), ("view_py", "f4"), ("id", "u1")])
    data = _ply_custom(_points(50), PLY_LAYOUTS["colours_after"], text=text, faces=True,
                       before=camera)
    expected = _plyfile_xyz(data)
    monkeypatch.setitem(sys.modules, "plyfile", None)
    np.testing.assert_array_equal(read_input(data, name="t.ply").points_input, expected)


@pytest.mark.parametrize("text", [False, True], ids=["binary", "ascii"])
def test_ply_lists_before_or_in_the_vertices_go_to_plyfile(text):
    tags = np.empty(2, dtype=[("ids", "O")])
    tags["ids"][0], tags["ids"][1] = np.arange(3, dtype=np.int32), np.arange(1, dtype=np.int32)
    points = _points(40)
    vertex = np.zeros(len(points), dtype=XYZ_F4)
    vertex["x"], vertex["y"], vertex["z"] = points.T
    buffer = io.BytesIO()
    PlyData([PlyElement.describe(tags, "tags"), PlyElement.describe(vertex, "vertex")],
            text=text).write(buffer)
    for data in (buffer.getvalue(), _ply_with_list_in_vertex(points)):
        np.testing.assert_array_equal(read_input(data, name="t.ply").points_input,
                                      _plyfile_xyz(data))


def test_ply_crlf_header_and_lines():
    data = (b"ply\r\nformat ascii 1.0\r\ncomment crlf\r\nelement vertex 2\r\n"
            b"property float x\r\nproperty float y\r\nproperty float z\r\nend_header\r\n"
            b"1 2 3\r\n4 5 6.5\r\n")
    np.testing.assert_array_equal(read_input(data, name="t.ply").points_input,
                                  [[1, 2, 3], [4, 5, 6.5]])
    np.testing.assert_array_equal(read_input(data, name="t.ply").points_input,
                                  _plyfile_xyz(data))


_PCD_LAYOUTS: dict[str, tuple[tuple[str, ...], tuple[Any, ...], tuple[int, ...]]] = {
    "xyz": (("x", "y", "z"), (np.float32,) * 3, (1, 1, 1)),
    "xyz_rgb": (("x", "y", "z", "rgb"), (np.float32,) * 3 + (np.uint32,), (1, 1, 1, 1)),
    "count_before_double": (("normal", "x", "y", "z", "rgb"),
                            (np.float32, np.float64, np.float64, np.float64, np.float32),
                            (3, 1, 1, 1, 1)),
    "count_between": (("i", "x", "hist", "y", "z"),
                      (np.uint8, np.float32, np.float32, np.float32, np.float32),
                      (1, 1, 4, 1, 1)),
}


def _pcd_layout_bytes(layout: str, encoding: pypcd4.Encoding, n: int = 300) -> bytes:
    """A PCD written by pypcd4 with the fields of ``layout`` (COUNT > 1 included)."""
    names, types, counts = _PCD_LAYOUTS[layout]
    points = _points(n)
    rng = np.random.default_rng(2)
    columns = []
    for name, kind, count in zip(names, types, counts, strict=True):
        for _ in range(count):
            value = points[:, "xyz".index(name)] if name in "xyz" else rng.integers(0, 200, n)
            columns.append(np.asarray(value).astype(kind))
    metadata = pypcd4.MetaData(
        fields=names, size=[np.dtype(t).itemsize for t in types],
        type=[np.dtype(t).kind.upper() for t in types], count=counts,
        width=n, points=n,
    )
    cloud = pypcd4.PointCloud(metadata, np.rec.fromarrays(columns, dtype=metadata.build_dtype()))
    return _save_pcd(cloud, encoding)


@pytest.mark.parametrize("layout", list(_PCD_LAYOUTS))
@pytest.mark.parametrize(
    "encoding",
    [pypcd4.Encoding.ASCII, pypcd4.Encoding.BINARY, pypcd4.Encoding.BINARY_COMPRESSED],
    ids=lambda e: e.value,
)
def test_pcd_fast_path_equals_pypcd4(monkeypatch, layout, encoding):
    data = _pcd_layout_bytes(layout, encoding)
    assert f"DATA {encoding.value}\n".encode() in data
    expected = _pypcd4_xyz(data)
    monkeypatch.setitem(sys.modules, "pypcd4", None)  # the fast path must not need it
    cloud = read_input(data, name="t.pcd")
    assert cloud.points_input.dtype == np.float64
    np.testing.assert_array_equal(cloud.points_input, expected)


def test_pcd_count_defaults_to_one_and_padding_fields_are_skipped():
    """The spec: no COUNT line means 1 each; PCL pads rows with fields named ``_``."""
    rows = np.zeros(3, dtype=[("x", "<f4"), ("_", "<u4"), ("y", "<f4"), ("z", "<f4"),
                              ("__", "<u2")])
    rows["x"], rows["y"], rows["z"] = [1, 4, 7], [2, 5, 8], [3, 6, 9]
    header = (b"VERSION 0.7\nFIELDS x _ y z _\nSIZE 4 4 4 4 2\nTYPE F U F F U\n"
              b"WIDTH 3\nHEIGHT 1\nPOINTS 3\nDATA binary\n")
    cloud = read_input(header + rows.tobytes(), name="t.pcd")
    np.testing.assert_array_equal(cloud.points_input, [[1, 2, 3], [4, 5, 6], [7, 8, 9]])


def test_xyz_non_ascii_text_still_reads():
    """Non-ASCII UTF-8 (a BOM, a header in French) takes the decoding path."""
    data = "\ufeffx;y;z;température\n1;2;3;20\n4;5;6;21\n".encode()
    np.testing.assert_array_equal(read_input(data, name="t.csv").points_input,
                                  [[1, 2, 3], [4, 5, 6]])


# ------------------------------------------------------------------------ depth maps


@pytest.mark.parametrize("depth_scale", [1000.0, 5000.0])
def test_png_depth_round_trip(tmp_path, depth_scale):
    depth = _depth_m()
    raw = np.round(depth * depth_scale).astype(np.uint16)
    path = tmp_path / "depth.png"
    path.write_bytes(_png_bytes(raw))
    assert Image.open(path).mode == "I;16"
    frame = read_input(path, intrinsics=K, depth_scale=depth_scale)
    assert isinstance(frame, DepthFrame)
    valid = depth > 0
    np.testing.assert_allclose(frame.depth_m[valid], depth[valid], atol=1 / depth_scale)
    assert np.isnan(frame.depth_m[~valid]).all()
    assert frame.intrinsics == Intrinsics(50, 50, 31.5, 23.5, 64, 48)


def test_png_depth_scale_from_preset():
    """The TUM preset says x5000; its 640x480 intrinsics scale to a 64x48 image."""
    depth = _depth_m()
    raw = np.round(depth * 5000).astype(np.uint16)
    frame = read_input(_png_bytes(raw), name="tum.png", camera="tum")
    np.testing.assert_allclose(frame.depth_m[depth > 0], depth[depth > 0], atol=1 / 5000)
    # 525 px at 640 wide is 52.5 px at 64; the principal point keeps pixel centres
    # at integer coordinates: (319.5 + 0.5) * 0.1 - 0.5 = 31.5.
    k = frame.intrinsics
    assert (k.fx, k.fy, k.width, k.height) == pytest.approx((52.5, 52.5, 64, 48))
    assert (k.cx, k.cy) == pytest.approx((31.5, 23.5))


def test_sun_encoding_round_trip():
    depth = _depth_m()
    depth_mm = np.round(depth * 1000).astype(np.uint16)
    # SUN RGB-D stores millimetres rotated left by 3 bits
    stored = ((depth_mm << 3) | (depth_mm >> 13)).astype(np.uint16)
    frame = read_input(_png_bytes(stored), name="sun.png", intrinsics=K, depth_encoding="sun")
    valid = depth > 0
    np.testing.assert_allclose(frame.depth_m[valid], depth[valid], atol=1e-3)


@pytest.mark.parametrize("dtype", [np.float32, np.float64])
def test_tiff_metres_round_trip(tmp_path, dtype):
    depth = _depth_m().astype(dtype)
    depth[10, 10] = np.nan
    path = tmp_path / "depth.tif"
    path.write_bytes(_tiff_bytes(depth))
    frame = read_input(path, intrinsics=K)
    valid = np.isfinite(depth) & (depth > 0)
    np.testing.assert_allclose(frame.depth_m[valid], depth[valid], rtol=F32_EPS)
    assert np.isnan(frame.depth_m[~valid]).all()


def test_tiff_float_map_ignores_preset_integer_encoding():
    """A float map is metres even with a preset whose sensor writes millimetres."""
    depth = _depth_m().astype(np.float32)
    frame = read_input(_tiff_bytes(depth), name="d.tiff", camera="kinect_v1")
    np.testing.assert_allclose(np.nanmedian(frame.depth_m), np.median(depth[depth > 0]),
                               rtol=1e-6)


def test_npy_depth_float_and_integer():
    depth = _depth_m()
    frame = read_input(_npy_bytes(depth), name="d.npy", intrinsics=K)
    assert isinstance(frame, DepthFrame)
    np.testing.assert_allclose(frame.depth_m[depth > 0], depth[depth > 0])
    raw = np.round(depth * 1000).astype(np.uint16)
    frame = read_input(_npy_bytes(raw), name="d.npy", intrinsics=K)
    np.testing.assert_allclose(frame.depth_m[depth > 0], depth[depth > 0], atol=1e-3)


@pytest.mark.parametrize("byte_order", [">", "<"], ids=["big_endian_spec", "little_endian"])
def test_pgm_depth_either_byte_order(byte_order):
    depth = _depth_m()
    raw = np.round(depth * 1000).astype(np.uint16)
    frame = read_input(_pgm_bytes(raw, byte_order), name="d.pgm", intrinsics=K)
    valid = depth > 0
    np.testing.assert_allclose(frame.depth_m[valid], depth[valid], atol=1e-3)


@pytest.mark.parametrize("byte_order", [">", "<"])
def test_pgm_nyu_disparity_either_byte_order(byte_order):
    depth = _depth_m()
    valid = depth > 0
    disparity = np.full(depth.shape, 2047, dtype=np.uint16)  # 2047: no return
    disparity[valid] = np.round(1092.5 - 351.3 / depth[valid])
    frame = read_input(_pgm_bytes(disparity, byte_order), name="nyu.pgm", intrinsics=K,
                       depth_encoding="nyu_disparity")
    expected = 351.3 / (1092.5 - disparity.astype(np.float64))
    np.testing.assert_allclose(frame.depth_m[valid], expected[valid])
    assert np.isnan(frame.depth_m[~valid]).all()


def test_pgm_ascii_p2():
    depth = _depth_m(12, 16)
    raw = np.round(depth * 1000).astype(np.uint16)
    body = "\n".join(" ".join(str(v) for v in row) for row in raw)
    data = f"P2\n# ascii\n16 12\n65535\n{body}\n".encode()
    frame = read_input(data, name="d.pgm", intrinsics="10,10,7.5,5.5")
    np.testing.assert_allclose(frame.depth_m[depth > 0], depth[depth > 0], atol=1e-3)


def test_depth_frame_from_raw_for_plugins():
    """The helper plugins use applies encoding, scale and intrinsics like the built-ins."""
    raw = np.round(_depth_m() * 1000).astype(np.uint16)
    request = ReadRequest(source="plugin", intrinsics=Intrinsics.parse(K))
    frame = depth_frame_from_raw(raw, request)
    assert np.nanmax(frame.depth_m) == pytest.approx(raw.max() / 1000)


def test_explicit_intrinsics_win_over_preset():
    raw = np.round(_depth_m() * 1000).astype(np.uint16)
    frame = read_input(_png_bytes(raw), name="d.png", intrinsics=K, camera="kinect_v1")
    assert (frame.intrinsics.fx, frame.intrinsics.cx) == (50.0, 31.5)


def test_depth_encodings_are_the_documented_four():
    assert DEPTH_ENCODINGS == ("uint16", "sun", "nyu_disparity", "metres")


# -------------------------------------------------------------------- the real files


def _real(name: str) -> Path:
    path = REAL / name
    if not path.is_file():
        pytest.skip(f"shared real data not available: {path}")
    return path


def test_real_7scenes_kitchen():
    k = np.loadtxt(_real("7scenes_camera-intrinsics.txt"))
    intrinsics = Intrinsics(k[0, 0], k[1, 1], k[0, 2], k[1, 2])
    frame = read_input(_real("7scenes_redkitchen_frame-000008.depth.png"),
                       intrinsics=intrinsics, depth_scale=1000)
    assert frame.shape == (480, 640)
    assert 1.0 < np.nanmedian(frame.depth_m) < 3.0
    assert 0.05 < np.isnan(frame.depth_m).mean() < 0.3  # the zeros became NaN


def test_real_sun_corridor():
    path = _real("sun_corridor_depth.png")
    frame = read_input(path, intrinsics="570.34,570.34,320,240", depth_encoding="sun")
    depth = frame.depth_m
    assert 8.5 < np.nanmax(depth) < 11.0  # the end wall at about 9.9 m
    assert 0.5 < np.nanmin(depth) and 1.5 < np.nanmedian(depth) < 5.0
    preset = read_input(path, camera="sun_rgbd")  # the preset knows the encoding
    np.testing.assert_array_equal(preset.depth_m, depth)


def test_real_nyu_basement_both_byte_orders(tmp_path):
    path = _real("nyu_basement_rawdepth.pgm")
    frame = read_input(path, intrinsics="582.624,582.691,313.045,238.444",
                       depth_encoding="nyu_disparity")
    depth = frame.depth_m
    assert 0.5 <= np.nanmin(depth) and np.nanmax(depth) <= 10.0
    assert 0.03 < np.isnan(depth).mean() < 0.2  # 2047 = no return
    # The shared file is little-endian against the spec; the same data written
    # big-endian, as the spec says, must decode to the same metres.
    data = path.read_bytes()
    header_end = len(data) - 640 * 480 * 2
    swapped = np.frombuffer(data[header_end:], "<u2").astype(">u2").tobytes()
    spec = tmp_path / "nyu_big_endian.pgm"
    spec.write_bytes(data[:header_end] + swapped)
    np.testing.assert_array_equal(read_input(spec, camera="nyu_v2").depth_m, depth)


def test_real_redwood_livingroom():
    frame = read_input(_real("redwood_iclnuim_livingroom1_depth_00000.png"),
                       intrinsics="525,525,319.5,239.5")
    assert 1.0 < np.nanmedian(frame.depth_m) < 3.0


def test_real_pcl_room_scan():
    path = _real("pcl_room_scan1.pcd")
    cloud = read_input(path)
    assert isinstance(cloud, PointCloud)
    assert cloud.points_input.shape == (112586, 3)
    z = cloud.points_input[:, 2]
    assert -1.40 < np.nanmin(z) < -1.30 and 1.65 < np.nanmax(z) < 1.75
    from_bytes = read_input(path.read_bytes(), name="room_scan1.pcd")
    np.testing.assert_array_equal(from_bytes.points_input, cloud.points_input)


# ----------------------------------------------------------------- format detection


@pytest.mark.parametrize(
    ("head", "expected"),
    [
        (b"ply\nformat ascii 1.0\n", "ply"),
        (b"# .PCD v0.7 - Point Cloud Data\n", "pcd"),
        (b"VERSION 0.7\nFIELDS x y z\n", "pcd"),
        (b"\x89PNG\r\n\x1a\n\x00\x00", "png"),
        (b"P5\n640 480\n65535\n", "pgm"),
        (b"P2 4 4 65535\n", "pgm"),
        (b"II*\x00\x08\x00", "tiff"),
        (b"MM\x00*\x00\x00", "tiff"),
        (b"\x93NUMPY\x01\x00", "npy"),
    ],
)
def test_sniff_magic(head, expected):
    assert sniff_format(head, None) == expected
    assert sniff_format(head, "misleading.xyz") == expected  # a signature beats the suffix


@pytest.mark.parametrize(
    ("name", "expected"),
    [("a.xyz", "xyz"), ("b.CSV", "xyz"), ("c.txt", "xyz"), ("d.tif", "tiff"), ("e", None),
     ("f.obj", None), (None, None)],
)
def test_sniff_by_suffix(name, expected):
    assert sniff_format(b"1 2 3\n", name) == expected


def test_sniffing_beats_a_wrong_suffix(tmp_path):
    points = _points(20)
    wrong = tmp_path / "actually_ply.pcd"
    wrong.write_bytes(_ply_bytes(points, text=False))
    np.testing.assert_allclose(read_input(wrong).points_input, points, rtol=F32_EPS)
    raw = np.round(_depth_m() * 1000).astype(np.uint16)
    frame = read_input(_png_bytes(raw), name="upload.tif", intrinsics=K)
    assert isinstance(frame, DepthFrame)


def test_input_format_by_name_or_suffix():
    data = b"1,2,3\n4,5,6\n"
    for input_format in ("xyz", "csv", ".csv", "TXT"):
        assert read_input(data, name="noext", input_format=input_format).n_samples == 2
    depth = _tiff_bytes(_depth_m().astype(np.float32))
    assert read_input(depth, input_format="tif", intrinsics=K).kind == "depth"


# ----------------------------------------------------------------------- error paths


def _raises(exc_type, *fragments, **kwargs):
    """Read and expect ``exc_type`` whose message holds every fragment (case-insensitive)."""
    source = kwargs.pop("source")
    with pytest.raises(exc_type) as info:
        read_input(source, **kwargs)
    message = str(info.value).lower()
    for fragment in fragments:
        assert fragment.lower() in message, message
    return info.value


def test_unknown_format_lists_the_known_ones():
    error = _raises(UnsupportedFormat, "ply", "pcd", "png", ".csv", source=b"\x00\x01garbage",
                    name="thing.obj")
    assert ".obj" in str(error)
    _raises(UnsupportedFormat, "known formats", "ply", source=b"1 2 3", input_format="obj")
    _raises(UnsupportedFormat, "no suffix", source=b"\x00\x01")


def test_empty_missing_and_bad_sources(tmp_path):
    _raises(InvalidInput, "empty", source=b"", name="x.ply")
    (tmp_path / "empty.ply").write_bytes(b"")
    _raises(InvalidInput, "empty", source=tmp_path / "empty.ply")
    _raises(InvalidInput, "does not exist", source=tmp_path / "missing.ply")
    _raises(InvalidInput, "directory", source=tmp_path)
    _raises(InvalidInput, "path or bytes", source=42)


def test_ply_errors():
    good = _ply_bytes(_points(100), text=False, extra=False)
    _raises(InvalidInput, "ply", "vertices", source=good[: len(good) - 50], name="t.ply")
    _raises(InvalidInput, "end_header", source=b"ply\nformat ascii 1.0\n", name="t.ply")
    no_z = np.zeros(5, dtype=[("x", "f4"), ("y", "f4"), ("intensity", "f4")])
    buffer = io.BytesIO()
    PlyData([PlyElement.describe(no_z, "vertex")]).write(buffer)
    _raises(InvalidInput, "x, y, z", "intensity", source=buffer.getvalue(), name="t.ply")
    buffer = io.BytesIO()
    PlyData([PlyElement.describe(np.zeros(3, dtype=[("a", "f4")]), "camera")]).write(buffer)
    _raises(InvalidInput, "vertex", "camera", source=buffer.getvalue(), name="t.ply")
    empty = _ply_bytes(np.zeros((0, 3)), text=True, extra=False)
    _raises(InvalidInput, "empty", source=empty, name="t.ply")


@pytest.mark.parametrize(
    "encoding", [pypcd4.Encoding.ASCII, pypcd4.Encoding.BINARY, pypcd4.Encoding.BINARY_COMPRESSED],
    ids=lambda e: e.value,
)
def test_pcd_truncated(encoding):
    good = _pcd_bytes(_points(300), encoding)
    _raises(InvalidInput, "pcd", source=good[: len(good) * 2 // 3], name="t.pcd")


def test_pcd_errors():
    no_z = _pcd_bytes(_points(10), pypcd4.Encoding.BINARY, fields=("x", "y"))
    _raises(InvalidInput, "x, y, z", source=no_z, name="t.pcd")
    _raises(InvalidInput, "DATA", source=b"# .PCD v0.7\nVERSION 0.7\nFIELDS x y z\n",
            name="t.pcd")
    bad_header = b"VERSION 0.7\nFIELDS x y z\nSIZE 4 4\nTYPE Q Q Q\nPOINTS 1\nDATA ascii\n1 2 3\n"
    _raises(InvalidInput, "pcd", source=bad_header, name="t.pcd")


PLY_XYZ_HEADER = (b"ply\nformat %s 1.0\nelement vertex %s\nproperty float x\n"
                  b"property float y\nproperty float z\n%send_header\n")


@pytest.mark.parametrize("file_format", [b"binary_little_endian", b"ascii"])
def test_ply_huge_declared_counts_are_refused_before_allocating(file_format):
    plus = PLY_XYZ_HEADER % (file_format, b"+1099511627776", b"") + b"1 2 3\n"
    _raises(InvalidInput, "1099511627776 vertices", source=plus, name="t.ply")
    _raises(InputTooLarge, "1099511627776", "1000", source=plus, name="t.ply",
            limits=ReadLimits(max_points=1000))
    faces = b"element face 1099511627776\nproperty list uchar int vertex_indices\n"
    huge_faces = PLY_XYZ_HEADER % (file_format, b"1", faces) + (
        b"1 2 3\n" if file_format == b"ascii" else np.zeros(3, "<f4").tobytes())
    _raises(InvalidInput, "1099511627776 'face' rows", source=huge_faces, name="t.ply")
    negative = PLY_XYZ_HEADER % (file_format, b"-3", b"") + b"1 2 3\n"
    _raises(InvalidInput, "-3", "0 or more", source=negative, name="t.ply")


def test_ply_rows_without_properties_cannot_make_plyfile_loop():
    """A list in the vertex element sends the file to plyfile, which walks rows one by one."""
    data = _ply_with_list_in_vertex(_points(5))
    end = data.index(b"end_header\n")
    data = data[:end] + b"element nothing 1099511627776\n" + data[end:]
    started = time.perf_counter()
    _raises(InvalidInput, "1099511627776", "no properties", source=data, name="t.ply")
    assert time.perf_counter() - started < 0.5


@pytest.mark.parametrize("text", [False, True], ids=["binary", "ascii"])
def test_ply_truncated_names_declared_and_found(text):
    good = _ply_bytes(_points(100), text=text, extra=False)
    body = good.index(b"end_header\n") + len(b"end_header\n")
    if text:
        cut = good[:body] + b"".join(good[body:].splitlines(keepends=True)[:40])
    else:
        cut = good[: body + 40 * 12 + 5]  # 40 vertices and part of one
    _raises(InvalidInput, "declares 100 vertices", "holds 40", source=cut, name="t.ply")


def test_ply_blank_line_in_ascii_vertices_is_refused():
    data = PLY_XYZ_HEADER % (b"ascii", b"2", b"element face 1\nproperty list uchar int v\n")
    _raises(InvalidInput, "ply", source=data + b"1 2 3\n\n4 5 6\n3 0 1 1\n", name="t.ply")


def test_pcd_huge_count_is_refused_cheaply():
    for data_type in (b"ascii", b"binary", b"binary_compressed"):
        header = (b"# .PCD v0.7 - Point Cloud Data file format\nVERSION 0.7\nFIELDS x y z\n"
                  b"SIZE 4 4 4\nTYPE F F F\nCOUNT 1 1 10000000\nWIDTH 1\nHEIGHT 1\n"
                  b"VIEWPOINT 0 0 0 1 0 0 0\nPOINTS 1\nDATA %s\n" % data_type)
        data = header + b"0" * (204 - len(header))
        assert len(data) == 204
        started = time.perf_counter()
        with pytest.raises(InvalidInput):
            read_input(data, name="t.pcd")
        assert time.perf_counter() - started < 0.5, data_type  # no 10 M-field dtype built


def test_pcd_header_must_agree_with_itself():
    base = {"FIELDS": "x y z", "SIZE": "4 4 4", "TYPE": "F F F", "COUNT": "1 1 1",
            "WIDTH": "2", "HEIGHT": "1", "POINTS": "2"}

    def pcd(**changes: str) -> bytes:
        entries = {**base, **changes}
        lines = "".join(f"{key} {value}\n" for key, value in entries.items() if value)
        return f"VERSION 0.7\n{lines}DATA ascii\n1 2 3\n4 5 6\n".encode()

    assert read_input(pcd(), name="t.pcd").n_samples == 2
    _raises(InvalidInput, "COUNT has 2 entries", source=pcd(COUNT="1 1"), name="t.pcd")
    _raises(InvalidInput, "SIZE has 4 entries", source=pcd(SIZE="4 4 4 4"), name="t.pcd")
    _raises(InvalidInput, "2 x 3 = 6 points", "POINTS is 2", source=pcd(HEIGHT="3"),
            name="t.pcd")
    _raises(InvalidInput, "POINTS is 3", source=pcd(POINTS="3"), name="t.pcd")
    _raises(InvalidInput, "COUNT 3", source=pcd(COUNT="1 3 1"), name="t.pcd")
    _raises(InvalidInput, "no POINTS", source=pcd(POINTS=""), name="t.pcd")
    _raises(InvalidInput, "TYPE 'F' and SIZE 2", source=pcd(SIZE="4 2 4"), name="t.pcd")


def test_pcd_truncated_names_declared_and_found():
    good = _pcd_bytes(_points(300), pypcd4.Encoding.BINARY)
    body = good.index(b"DATA binary\n") + 12
    cut = good[: body + 200 * 16]
    _raises(InvalidInput, "truncated", "declares 300 points", "holds 200", source=cut,
            name="t.pcd")
    text = _pcd_bytes(_points(300), pypcd4.Encoding.ASCII)
    lines = text.split(b"\n")
    header_lines = next(i for i, line in enumerate(lines) if line.startswith(b"DATA")) + 1
    cut = b"\n".join(lines[: header_lines + 120]) + b"\n"
    _raises(InvalidInput, "truncated", "declares 300 points", "holds 120", source=cut,
            name="t.pcd")


def test_pcd_compressed_sizes_are_checked_before_decompressing():
    good = _pcd_bytes(_points(300), pypcd4.Encoding.BINARY_COMPRESSED)
    body = good.index(b"DATA binary_compressed\n") + 23
    compressed, uncompressed = np.frombuffer(good, "<u4", count=2, offset=body)
    assert uncompressed == 300 * 16
    wrong = bytearray(good)
    wrong[body + 4 : body + 8] = np.uint32(uncompressed + 4).tobytes()
    _raises(InvalidInput, f"declares {uncompressed + 4} bytes uncompressed",
            source=bytes(wrong), name="t.pcd")
    _raises(InvalidInput, "truncated", f"{compressed} compressed bytes",
            source=good[: body + 8 + compressed // 2], name="t.pcd")
    garbage = good[: body + 8] + b"\xff" * int(compressed)
    _raises(InvalidInput, "LZF", source=garbage, name="t.pcd")


def test_text_errors():
    _raises(InvalidInput, "three", source=b"1 2\n3 4\n", name="t.xyz")
    _raises(InvalidInput, "three", source=b"1 2 3\n4 five 6\n", name="t.xyz")
    _raises(InvalidInput, "no points", source=b"x y z\n", name="t.csv")
    _raises(InvalidInput, "no points", source=b"# only a comment\n\n", name="t.txt")
    _raises(InvalidInput, "text", source=b"\xff\xfe\x00\x81 binary", name="t.xyz")
    _raises(InvalidInput, "infinite", source=b"1 2 3\ninf 0 0\n", name="t.xyz")
    _raises(InvalidInput, "no finite point", source=b"nan nan nan\n", name="t.xyz")


def test_npy_errors():
    _raises(InvalidInput, "(N, 3)", source=_npy_bytes(np.zeros((4, 4, 2))), name="t.npy")
    _raises(InvalidInput, "(N, 3)", source=_npy_bytes(np.zeros((100, 4))), name="t.npy")
    _raises(InvalidInput, "real numbers",
            source=_npy_bytes(np.array([[1, None, 3]], dtype=object)), name="t.npy")
    _raises(InvalidInput, "real numbers", source=_npy_bytes(np.zeros((9, 3), complex)),
            name="t.npy")
    good = _npy_bytes(_points())
    _raises(InvalidInput, "truncated", source=good[:-100], name="t.npy")
    _raises(InvalidInput, ".npy", source=b"\x93NUMPY\x01\x00garbage", name="t.npy")
    _raises(InvalidInput, "no finite point", source=_npy_bytes(np.full((5, 3), np.nan)),
            name="t.npy")
    _raises(InvalidInput, "infinite", source=_npy_bytes(np.array([[0, 0, np.inf]] * 3)),
            name="t.npy")


def test_png_errors():
    raw = np.round(_depth_m() * 1000).astype(np.uint16)
    good = _png_bytes(raw)
    _raises(InvalidInput, "png", source=good[: len(good) // 2], name="t.png", intrinsics=K)
    eight_bit = _png_bytes(np.full((48, 64), 100, np.uint8))
    _raises(InvalidInput, "8 bits", "16-bit", source=eight_bit, name="t.png", intrinsics=K)
    rgb = _png_bytes(np.zeros((48, 64, 3), np.uint8))
    _raises(InvalidInput, "colour", "16-bit", source=rgb, name="t.png", intrinsics=K)
    zeros = _png_bytes(np.zeros((48, 64), np.uint16))
    _raises(InvalidInput, "no valid pixel", source=zeros, name="t.png", intrinsics=K)


def test_pgm_errors():
    raw = np.round(_depth_m() * 1000).astype(np.uint16)
    good = _pgm_bytes(raw)
    _raises(InvalidInput, "truncated", "bytes", source=good[:-10], name="t.pgm", intrinsics=K)
    eight_bit = b"P5\n64 48\n255\n" + bytes(64 * 48)
    _raises(InvalidInput, "8-bit", "16-bit", source=eight_bit, name="t.pgm", intrinsics=K)
    _raises(InvalidInput, "header", source=b"P5\n64 x\n65535\n", name="t.pgm", intrinsics=K)
    _raises(InvalidInput, "maxval", source=_pgm_bytes(raw, maxval=1000), name="t.pgm",
            intrinsics=K)
    _raises(InvalidInput, "truncated", source=b"P2\n16 12\n65535\n1 2 3\n", name="t.pgm",
            intrinsics=K)


def test_tiff_errors():
    rgb = _tiff_bytes(np.zeros((48, 64, 3), np.float32), photometric="rgb")
    _raises(InvalidInput, "single channel", source=rgb, name="t.tif", intrinsics=K)
    good = _tiff_bytes(_depth_m().astype(np.float32))
    _raises(InvalidInput, "tiff", source=good[:200], name="t.tif", intrinsics=K)
    inf = _depth_m().astype(np.float32)
    inf[3, 3] = np.inf
    _raises(InvalidInput, "infinite", source=_tiff_bytes(inf), name="t.tif", intrinsics=K)


def test_depth_needs_intrinsics():
    raw = _png_bytes(np.round(_depth_m() * 1000).astype(np.uint16))
    _raises(InvalidInput, "--intrinsics", "--camera", "kinect_v1", "tum", source=raw,
            name="t.png")
    _raises(InvalidInput, "fx,fy,cx,cy", source=raw, name="t.png", intrinsics="50,50")
    _raises(InvalidInput, "known presets", "kinect_v1", source=raw, name="t.png",
            camera="no_such_camera")


def test_preset_with_another_aspect_ratio_is_refused():
    raw = _png_bytes(np.round(_depth_m(48, 48) * 1000).astype(np.uint16))
    _raises(InvalidInput, "aspect ratio", "640x480", source=raw, name="t.png", camera="kinect_v1")


def test_depth_units_that_make_no_sense():
    depth = _depth_m()
    millimetres = _tiff_bytes((depth * 1000).astype(np.float32))
    _raises(InvalidInput, "raw sensor units", "depth-scale", source=millimetres, name="t.tif",
            intrinsics=K)
    raw = _npy_bytes(np.round(depth * 1000).astype(np.uint16))
    _raises(InvalidInput, "'metres' expects a float", "uint16", source=raw, name="t.npy",
            intrinsics=K, depth_encoding="metres")
    metres_as_ints = _png_bytes(np.round(depth).astype(np.uint16))
    _raises(InvalidInput, "depth scale", source=metres_as_ints, name="t.png", intrinsics=K)
    png = _png_bytes(np.round(depth * 1000).astype(np.uint16))
    _raises(InvalidInput, "known encodings", "nyu_disparity", source=png, name="t.png",
            intrinsics=K, depth_encoding="inches")
    _raises(InvalidInput, "positive", source=png, name="t.png", intrinsics=K, depth_scale=-1)
    _raises(InvalidInput, "does not apply", source=png, name="t.png", intrinsics=K,
            depth_encoding="nyu_disparity", depth_scale=1000)
    metres = _tiff_bytes(depth.astype(np.float32))
    _raises(InvalidInput, "does not apply", source=metres, name="t.tif", intrinsics=K,
            depth_scale=1000)
    _raises(InvalidInput, "integer raw values", source=metres, name="t.tif", intrinsics=K,
            depth_encoding="sun")


# ---------------------------------------------------------------------------- limits


def test_limits_bytes(tmp_path):
    data = _ply_bytes(_points(), text=False)
    path = tmp_path / "c.ply"
    path.write_bytes(data)
    for source in (data, path):
        _raises(InputTooLarge, "bytes", str(len(data) - 1),
                source=source, name="c.ply", limits=ReadLimits(max_bytes=len(data) - 1))
    assert read_input(data, name="c.ply", limits=ReadLimits(max_bytes=len(data))).n_samples == 200


def test_limits_points_checked_from_headers_before_decoding():
    huge = 10**9  # declared, but the data is missing: a decode would fail differently
    limits = ReadLimits(max_points=1000)
    headers = {
        "h.ply": b"ply\nformat binary_little_endian 1.0\nelement vertex %d\n"
                 b"property float x\nproperty float y\nproperty float z\nend_header\n" % huge,
        "h.pcd": b"VERSION 0.7\nFIELDS x y z\nSIZE 4 4 4\nTYPE F F F\nCOUNT 1 1 1\n"
                 b"WIDTH %d\nHEIGHT 1\nPOINTS %d\nDATA binary\n" % (huge, huge),
        "h.npy": _npy_header((huge, 3), "<f8"),
    }
    for name, data in headers.items():
        _raises(InputTooLarge, str(huge), "1000", source=data, name=name, limits=limits)
    rows = "\n".join(["1 2 3"] * 1001).encode()
    _raises(InputTooLarge, "1001", source=b"x y z\n" + rows, name="t.xyz", limits=limits)
    assert read_input(b"x y z\n" + rows[:-6], name="t.xyz", limits=limits).n_samples == 1000


def test_limits_pixels_checked_from_headers_before_decoding():
    limits = ReadLimits(max_pixels=64 * 48 - 1)
    raw = np.round(_depth_m() * 1000).astype(np.uint16)
    png = _png_bytes(raw)
    # Only the PNG signature and IHDR chunk (33 bytes): the size is known, the pixels are not.
    for name, data in [("h.png", png[:33]), ("h.pgm", _pgm_bytes(raw)[:40]),
                       ("h.npy", _npy_header(raw.shape, "<u2")), ("h.tif", _tiff_bytes(raw))]:
        _raises(InputTooLarge, "64x48", str(64 * 48 - 1), source=data, name=name,
                intrinsics=K, limits=limits)
    assert read_input(png, name="d.png", intrinsics=K,
                      limits=ReadLimits(max_pixels=64 * 48)).shape == (48, 64)


def test_limits_are_validated():
    with pytest.raises(InvalidInput, match="positive"):
        ReadLimits(max_points=0)


# -------------------------------------------------------------------------- registry


def test_builtin_table_loads_and_suffixes_are_unique():
    infos = list_formats()
    assert [i.name for i in infos] == list(BUILTIN_READERS)
    assert all(i.origin == "builtin" and i.kind in ("depth", "points") for i in infos)
    suffixes = [s for i in infos for s in i.suffixes]
    assert len(suffixes) == len(set(suffixes))


def test_importing_readers_loads_no_decoder_library():
    probe = ("import sys, core.readers; core.readers.list_formats(); "
             "print(' '.join(m for m in ('PIL', 'plyfile', 'pypcd4', 'tifffile') "
             "if m in sys.modules))")
    loaded = subprocess.check_output([sys.executable, "-c", probe], text=True).split()
    assert loaded == []


def test_missing_dependency_gives_an_install_hint(monkeypatch):
    # A list property in the vertex element: only plyfile reads that.
    data = _ply_with_list_in_vertex(_points(5))
    monkeypatch.setitem(sys.modules, "plyfile", None)  # makes `import plyfile` fail
    _raises(UnsupportedFormat, "pip install plyfile", source=data, name="t.ply")


class _FooReader:
    """A plugin format: ``FOO\\n`` then float64 x y z triples."""

    name: ClassVar[str] = "foo"
    kind: ClassVar[str] = "points"
    suffixes: ClassVar[tuple[str, ...]] = (".foo",)
    description: ClassVar[str] = "test plugin"

    def accept(self, head: bytes) -> bool:
        return head.startswith(b"FOO\n")

    def read(self, data: bytes, request: ReadRequest) -> PointCloud:
        return PointCloud(np.frombuffer(data[4:], "<f8").reshape(-1, 3), source=request.source)


class _ClashingPly(_FooReader):
    name: ClassVar[str] = "ply"

    def accept(self, head: bytes) -> bool:
        return True


@dataclass
class _Dist:
    name: str


@dataclass
class _FakeEntryPoint:
    name: str
    value: str
    target: Any
    dist: _Dist | None = None
    group: str = ENTRY_POINT_GROUP

    def load(self) -> Any:
        if isinstance(self.target, BaseException):
            raise self.target
        return self.target


@pytest.fixture
def install_plugins(monkeypatch):
    def install(*entry_points: _FakeEntryPoint) -> None:
        def fake_entry_points(**params: Any) -> list[_FakeEntryPoint]:
            assert params == {"group": ENTRY_POINT_GROUP}
            return list(entry_points)

        monkeypatch.setattr(importlib.metadata, "entry_points", fake_entry_points)
        refresh_readers()

    return install


def test_plugin_registers_a_new_format(install_plugins):
    install_plugins(_FakeEntryPoint("foo", "foo_pkg:FooReader", _FooReader, _Dist("foo-pkg")))
    info = {i.name: i for i in list_formats()}["foo"]
    assert (info.origin, info.suffixes, info.kind) == ("plugin (foo-pkg)", (".foo",), "points")
    points = _points(4)
    data = b"FOO\n" + points.astype("<f8").tobytes()
    np.testing.assert_array_equal(read_input(data, name="x.bin").points_input, points)
    np.testing.assert_array_equal(read_input(data, input_format="foo").points_input, points)
    assert sniff_format(b"????", "scan.foo") == "foo"


def test_broken_plugins_are_skipped_with_a_warning(install_plugins):
    class NoKind(_FooReader):
        name: ClassVar[str] = "nokind"
        kind: ClassVar[str] = "mesh"

    install_plugins(
        _FakeEntryPoint("bad", "bad_pkg:Reader", ImportError("No module named 'bad_pkg'")),
        _FakeEntryPoint("nokind", "nk:Reader", NoKind),
        _FakeEntryPoint("foo", "foo_pkg:FooReader", _FooReader),
    )
    with pytest.warns(RuntimeWarning) as record:
        names = [i.name for i in list_formats()]
    messages = " | ".join(str(w.message) for w in record)
    assert "bad_pkg" in messages and "No module named" in messages
    assert "'kind' must be" in messages
    assert names == [*BUILTIN_READERS, "foo"]


def test_plugin_name_clash_keeps_the_builtin(install_plugins):
    install_plugins(_FakeEntryPoint("ply", "evil:Ply", _ClashingPly, _Dist("evil")))
    with pytest.warns(PluginWarning, match="keeping the built-in"):
        infos = {i.name: i for i in list_formats()}
    assert infos["ply"].origin == "builtin"
    points = _points(10)
    cloud = read_input(_ply_bytes(points, text=True), name="c.ply")
    np.testing.assert_allclose(cloud.points_input, points, rtol=F32_EPS)


def test_discovery_is_cached_until_refreshed(install_plugins, monkeypatch):
    install_plugins()
    calls = []
    original = importlib.metadata.entry_points

    def counting(**params: Any) -> Any:
        calls.append(params)
        return original(**params)

    monkeypatch.setattr(importlib.metadata, "entry_points", counting)
    refresh_readers()
    list_formats()
    list_formats()
    sniff_format(b"ply\n", None)
    assert len(calls) == 1
    refresh_readers()
    list_formats()
    assert len(calls) == 2
