"""The ``manhattan-mesh`` command line, run in-process through ``main(argv)``.

Tests that need the readers, the pipeline or the synthetic scenes skip until
those modules provide what the CLI calls.
"""

from __future__ import annotations

import json
import subprocess
import sys
from pathlib import Path
from types import ModuleType

import numpy as np
import pytest

from manhattan_mesh.cli import main
from manhattan_mesh.core.camera import CAMERA_PRESETS
from manhattan_mesh.core.contract import scene_from_dict, validate_scene_dict
from manhattan_mesh.core.params import Parameters

#: A small pinhole camera for generated depth maps, px.
WIDTH, HEIGHT = 160, 120
FX = FY = 131.25
INTRINSICS = f"{FX},{FY},{(WIDTH - 1) / 2},{(HEIGHT - 1) / 2}"


def _require(module: str, attribute: str) -> ModuleType:
    """Skip unless ``module`` imports and has ``attribute`` (work in progress elsewhere)."""
    found = pytest.importorskip(module)
    if not hasattr(found, attribute):
        pytest.skip(f"{module}.{attribute} is not there yet")
    return found


def _run(argv: list[str], capsys: pytest.CaptureFixture[str]) -> tuple[int, str, str]:
    status = main(argv)
    captured = capsys.readouterr()
    return status, captured.out, captured.err


def _assert_one_line_error(status: int, err: str, *fragments: str) -> None:
    assert status == 2
    lines = err.strip().splitlines()
    assert len(lines) == 1, f"expected one line on stderr, got:\n{err}"
    assert lines[0].startswith("manhattan-mesh: error: ")
    assert "Traceback" not in err
    for fragment in fragments:
        assert fragment in lines[0]


def _box_room_cloud(path: Path, n_per_face: int = 6000) -> Path:
    """A 4 x 3 x 2.6 m box room as an XYZ file: floor, ceiling and four walls, 5 mm noise."""
    rng = np.random.default_rng(0)
    w, d, h = 4.0, 3.0, 2.6
    faces = []
    for z in (0.0, h):
        xy = rng.uniform((0, 0), (w, d), (n_per_face, 2))
        faces.append(np.c_[xy, np.full(n_per_face, z)])
    for y in (0.0, d):
        xz = rng.uniform((0, 0), (w, h), (n_per_face, 2))
        faces.append(np.c_[xz[:, 0], np.full(n_per_face, y), xz[:, 1]])
    for x in (0.0, w):
        yz = rng.uniform((0, 0), (d, h), (n_per_face, 2))
        faces.append(np.c_[np.full(n_per_face, x), yz])
    points = np.concatenate(faces) + rng.normal(0.0, 0.005, (6 * n_per_face, 3))
    np.savetxt(path, points, fmt="%.5f")
    return path


#: Camera pitch of the generated depth maps, degrees down.
PITCH_DEG = 40.0


def _up_in_camera(pitch_deg: float = PITCH_DEG) -> str:
    """Up (room +z) in the generated camera's frame, as a --gravity value."""
    c, s = np.cos(np.radians(pitch_deg)), np.sin(np.radians(pitch_deg))
    return f"0,{-c:.9f},{-s:.9f}"


def _box_room_depth_png(path: Path, pitch_deg: float = PITCH_DEG) -> Path:
    """A millimetre depth PNG of a box room, ray-cast from a camera inside it.

    Room frame (z up): x in [-2, 2], y in [-1, 3.5], z in [0, 2.6]; the camera
    stands at (0, 0, 1.3), looks along +y, pitched down by ``pitch_deg``.
    Camera frame: x right, y down, z forward.
    """
    from PIL import Image

    lo, hi = np.array([-2.0, -1.0, 0.0]), np.array([2.0, 3.5, 2.6])
    eye_room = np.array([0.0, 0.0, 1.3])
    c, s = np.cos(np.radians(pitch_deg)), np.sin(np.radians(pitch_deg))
    # Columns: the camera's x (right), y (down), z (forward) axes in room coordinates.
    room_from_cam = np.array([[1.0, 0.0, 0.0], [0.0, -s, c], [0.0, -c, -s]])
    v, u = np.mgrid[0:HEIGHT, 0:WIDTH].astype(np.float64)
    rays_cam = np.stack(
        [(u - (WIDTH - 1) / 2) / FX, (v - (HEIGHT - 1) / 2) / FY, np.ones_like(u)], -1
    )
    rays_room = rays_cam @ room_from_cam.T
    with np.errstate(divide="ignore", invalid="ignore"):
        bound = np.where(rays_room > 0, hi, lo)
        t = np.where(rays_room != 0, (bound - eye_room) / rays_room, np.inf)
    depth_m = t.min(axis=-1)  # the camera-frame z of every ray is 1, so t is the depth
    Image.fromarray(np.round(depth_m * 1000).astype(np.uint16)).save(path)
    return path


# --- user mistakes: one line, exit 2 ----------------------------------------------------


def test_missing_input_file(tmp_path: Path, capsys: pytest.CaptureFixture[str]) -> None:
    argv = ["reconstruct", str(tmp_path / "nope.ply"), "--out", str(tmp_path)]
    status, _, err = _run(argv, capsys)
    _assert_one_line_error(status, err, "does not exist", "nope.ply")


def test_input_is_a_directory(tmp_path: Path, capsys: pytest.CaptureFixture[str]) -> None:
    status, _, err = _run(["reconstruct", str(tmp_path), "--out", str(tmp_path / "o")], capsys)
    _assert_one_line_error(status, err, "is a directory")


@pytest.mark.parametrize("text", ["525,525,319.5", "a,b,c,d", "525,-525,319.5,239.5"])
def test_bad_intrinsics(tmp_path: Path, capsys: pytest.CaptureFixture[str], text: str) -> None:
    depth = tmp_path / "depth.png"
    depth.write_bytes(b"\x89PNG")
    argv = ["reconstruct", str(depth), "--out", str(tmp_path / "o"), "--intrinsics", text]
    status, _, err = _run(argv, capsys)
    _assert_one_line_error(status, err)
    assert "intrinsics" in err or "focal" in err


def test_unknown_camera(tmp_path: Path, capsys: pytest.CaptureFixture[str]) -> None:
    depth = tmp_path / "depth.png"
    depth.write_bytes(b"\x89PNG")
    argv = ["reconstruct", str(depth), "--out", str(tmp_path / "o"), "--camera", "kinect_v9"]
    status, _, err = _run(argv, capsys)
    _assert_one_line_error(status, err, "unknown camera preset 'kinect_v9'", "kinect_v1")


def test_unknown_format_lists_the_available_ones_before_reading(
    tmp_path: Path, capsys: pytest.CaptureFixture[str]
) -> None:
    cloud = tmp_path / "room.xyz"
    cloud.write_text("0 0 0\n")
    out = tmp_path / "out"
    argv = ["reconstruct", str(cloud), "--out", str(out), "--format", "labels,step"]
    status, _, err = _run(argv, capsys)
    _assert_one_line_error(status, err, "unknown export format 'step'", "json", "glb", "usdz")
    assert not out.exists(), "nothing may be written when an option is wrong"


@pytest.mark.parametrize(
    ("option", "message"),
    [
        (["--param", "cell_size"], "NAME=VALUE"),
        (["--param", "no_such_thing=1"], "unknown parameter"),
        (["--param", "cell_size=big"], "must be a number"),
        (["--gravity", "0,0"], "--gravity must be three numbers"),
        (["--depth-scale", "much"], "invalid float value"),
    ],
)
def test_bad_options(
    tmp_path: Path, capsys: pytest.CaptureFixture[str], option: list[str], message: str
) -> None:
    cloud = tmp_path / "room.xyz"
    cloud.write_text("0 0 0\n")
    argv = ["reconstruct", str(cloud), "--out", str(tmp_path / "o"), *option]
    status, _, err = _run(argv, capsys)
    _assert_one_line_error(status, err, message)


def test_out_is_a_file(tmp_path: Path, capsys: pytest.CaptureFixture[str]) -> None:
    cloud = tmp_path / "room.xyz"
    cloud.write_text("0 0 0\n")
    status, _, err = _run(["reconstruct", str(cloud), "--out", str(cloud)], capsys)
    _assert_one_line_error(status, err, "is not a directory")
    status, _, err = _run(["sample", "--out", str(cloud)], capsys)
    _assert_one_line_error(status, err, "is not a directory")


def test_depth_map_without_intrinsics(tmp_path: Path, capsys: pytest.CaptureFixture[str]) -> None:
    _require("manhattan_mesh.core.readers", "read_input")
    depth = _box_room_depth_png(tmp_path / "depth.png")
    status, _, err = _run(["reconstruct", str(depth), "--out", str(tmp_path / "o")], capsys)
    _assert_one_line_error(status, err)
    assert "intrinsics" in err


def test_unreadable_input(tmp_path: Path, capsys: pytest.CaptureFixture[str]) -> None:
    _require("manhattan_mesh.core.readers", "read_input")
    junk = tmp_path / "scan.bin"
    junk.write_bytes(b"\x00\x01 not a scan")
    status, _, err = _run(["reconstruct", str(junk), "--out", str(tmp_path / "o")], capsys)
    _assert_one_line_error(status, err, "known formats")


def test_no_command(capsys: pytest.CaptureFixture[str]) -> None:
    status, _, err = _run([], capsys)
    _assert_one_line_error(status, err, "--help")


def test_error_in_a_subprocess(tmp_path: Path) -> None:
    """The real entry point: no traceback, one line, exit 2."""
    done = subprocess.run(
        [sys.executable, "-m", "manhattan_mesh.cli", "reconstruct", str(tmp_path / "x.ply"),
         "--out", str(tmp_path / "o")],
        capture_output=True, text=True, check=False,
    )
    _assert_one_line_error(done.returncode, done.stderr, "does not exist")
    assert done.stdout == ""


# --- listing ----------------------------------------------------------------------------


def test_version(capsys: pytest.CaptureFixture[str]) -> None:
    status, out, _ = _run(["--version"], capsys)
    assert status == 0
    assert out.startswith("manhattan-mesh ")


def test_help(capsys: pytest.CaptureFixture[str]) -> None:
    status, out, _ = _run(["reconstruct", "--help"], capsys)
    assert status == 0
    for option in ("--intrinsics", "--camera", "--depth-scale", "--depth-encoding",
                   "--input-format", "--gravity", "--format", "--param", "--quiet"):
        assert option in out


#: Run in a fresh interpreter: main(argv), then the packages it imported: top-level
#: names, and this project's by layer (``manhattan_mesh.exporters`` -> ``exporters``).
_IMPORTS_PROBE = """
import sys
from manhattan_mesh.cli import main
status = main({argv!r})
print(status, " ".join(sorted({{(n.split(".") + [""])[1] if n.startswith("manhattan_mesh.")
                                else n.split(".")[0] for n in sys.modules}})))
"""


def _imports_of(argv: list[str]) -> tuple[int, set[str]]:
    probe = _IMPORTS_PROBE.format(argv=argv)
    done = subprocess.run([sys.executable, "-c", probe], capture_output=True, text=True,
                          check=True)
    status, *loaded = done.stdout.strip().splitlines()[-1].split()
    return int(status), set(loaded)


@pytest.mark.parametrize("argv", [["--version"], ["reconstruct", "--help"]],
                         ids=["version", "help"])
def test_version_and_help_start_without_numpy(argv: list[str]) -> None:
    status, loaded = _imports_of(argv)
    assert status == 0
    assert not loaded & {"numpy", "scipy", "exporters"}, sorted(loaded)


def test_depth_frame_reconstruct_loads_only_what_it_uses(tmp_path: Path) -> None:
    """The default export (json) needs neither solids, USD, glTF nor the web stack."""
    depth = _box_room_depth_png(tmp_path / "depth.png")
    status, loaded = _imports_of(
        ["reconstruct", str(depth), "--out", str(tmp_path / "out"), "--intrinsics",
         INTRINSICS, "--gravity", _up_in_camera(), "--quiet"])
    assert status == 0
    heavy = {"pxr", "pymeshlab", "manifold3d", "pygltflib", "fastapi", "starlette",
             "uvicorn", "pydantic", "pydantic_settings", "plyfile", "pypcd4"}
    assert not loaded & heavy, sorted(loaded & heavy)
    assert (tmp_path / "out" / "scene.json").is_file()


def test_cameras(capsys: pytest.CaptureFixture[str]) -> None:
    status, out, err = _run(["cameras"], capsys)
    assert status == 0 and err == ""
    header = out.splitlines()[0].split()
    assert header[:6] == ["name", "fx", "fy", "cx", "cy", "size"]
    for name, preset in CAMERA_PRESETS.items():
        line = next(row for row in out.splitlines() if row.split()[0] == name)
        assert f"{preset.intrinsics.fx:g}" in line and preset.depth_encoding in line


def test_formats(capsys: pytest.CaptureFixture[str]) -> None:
    status, out, _ = _run(["formats"], capsys)
    assert status == 0
    assert "scene.json" in out and "labels.npy" in out and "application/json" in out
    assert "Input formats" in out
    try:
        from manhattan_mesh.core.readers import list_formats
    except ImportError:
        return
    for info in list_formats():
        assert any(row.split()[:1] == [info.name] for row in out.splitlines())


# --- reconstructions (need the readers and the pipeline) ---------------------------------


def _check_scene(out: Path) -> dict[str, object]:
    document = json.loads((out / "scene.json").read_text())
    validate_scene_dict(document)
    scene_from_dict(document)
    return document


def test_reconstruct_point_cloud(tmp_path: Path, capsys: pytest.CaptureFixture[str]) -> None:
    _require("manhattan_mesh.core.readers", "read_input")
    _require("manhattan_mesh.core.pipeline", "reconstruct")
    cloud = _box_room_cloud(tmp_path / "room.xyz")
    out = tmp_path / "out"
    argv = ["reconstruct", str(cloud), "--out", str(out), "--format", "labels",
            "--param", "seed=3"]
    status, stdout, err = _run(argv, capsys)
    assert status == 0, err
    assert stdout == ""
    assert " ms" in err and "wrote" in err, "progress and timings go to stderr"
    document = _check_scene(out)
    assert document["input"]["kind"] == "points"  # type: ignore[index]
    assert document["parameters"]["seed"] == 3  # type: ignore[index]
    labels = np.load(out / "labels.npy", allow_pickle=False)
    assert labels.dtype == np.uint8 and labels.shape == (36_000,)
    assert set(np.unique(labels)) <= set(range(7))


def test_reconstruct_depth_map_quietly(tmp_path: Path, capsys: pytest.CaptureFixture[str]) -> None:
    _require("manhattan_mesh.core.readers", "read_input")
    _require("manhattan_mesh.core.pipeline", "reconstruct")
    depth = _box_room_depth_png(tmp_path / "depth.png")
    out = tmp_path / "out"
    argv = ["reconstruct", str(depth), "--out", str(out), "--intrinsics", INTRINSICS,
            "--depth-scale", "1000", "--gravity", _up_in_camera(), "--format", "labels", "--quiet"]
    status, stdout, err = _run(argv, capsys)
    assert status == 0, err
    assert stdout == ""
    assert " ms" not in err, "--quiet keeps progress and timings off stderr"
    document = _check_scene(out)
    assert document["input"]["image_size"] == [HEIGHT, WIDTH]  # type: ignore[index]
    assert document["gravity_hint"] == [float(g) for g in _up_in_camera().split(",")]
    assert document["frame"]["up_source"] == "gravity_hint"  # type: ignore[index]
    labels = np.load(out / "labels.npy", allow_pickle=False)
    assert labels.shape == (HEIGHT, WIDTH) and labels.dtype == np.uint8


def test_reconstruct_is_deterministic(tmp_path: Path, capsys: pytest.CaptureFixture[str]) -> None:
    _require("manhattan_mesh.core.readers", "read_input")
    _require("manhattan_mesh.core.pipeline", "reconstruct")
    cloud = _box_room_cloud(tmp_path / "room.xyz", n_per_face=3000)
    outputs = []
    for run in ("a", "b"):
        status, _, err = _run(["reconstruct", str(cloud), "--out", str(tmp_path / run), "-q",
                               "--format", "labels"], capsys)
        assert status == 0, err
        document = json.loads((tmp_path / run / "scene.json").read_text())
        document.pop("timings_ms")
        outputs.append((document, (tmp_path / run / "labels.npy").read_bytes()))
    assert outputs[0] == outputs[1]


def test_sample(tmp_path: Path, capsys: pytest.CaptureFixture[str]) -> None:
    _require("manhattan_mesh.core.synthetic", "make_room")
    _require("manhattan_mesh.core.pipeline", "reconstruct")
    out = tmp_path / "sample"
    status, _, err = _run(["sample", "--out", str(out), "--quiet"], capsys)
    assert status == 0, err
    document = _check_scene(out)
    assert document["input"]["points_in"] == 150_000  # type: ignore[index]
    assert len(document["footprint"]) >= 4  # type: ignore[arg-type]


def test_every_parameter_can_be_set() -> None:
    """``--param`` goes through Parameters.from_mapping: every field name is accepted."""
    from manhattan_mesh.cli import parse_params

    defaults = Parameters()
    pairs = [f"{name}={getattr(defaults, name)}" for name in Parameters.names()]
    assert parse_params(pairs) == defaults


# --- mesh exports (issue 4) ---------------------------------------------------------------


def test_formats_lists_every_exporter_with_its_file(capsys: pytest.CaptureFixture[str]) -> None:
    from manhattan_mesh.exporters.registry import list_exporters

    status, out, _ = _run(["formats"], capsys)
    assert status == 0
    exports = out.split("Input formats")[0]
    rows = {line.split()[0]: line.split() for line in exports.splitlines() if line.strip()}
    for info in list_exporters():
        assert rows[info.name][1:4] == [info.media_type, info.suffix, rows[info.name][3]]
        assert info.origin.split()[0] in rows[info.name]
    assert rows["glb"][3] == "scene.glb" and rows["usdz"][3] == "scene.usdz"
    assert rows["obj"][3] == "scene.obj.zip" and rows["labels_png"][3] == "labels.png"
    assert rows["frame_labels"][1:4] == ["application/octet-stream", ".npz", "labels.npz"]
    assert rows["floorplan"][1:4] == ["image/svg+xml", ".svg", "floorplan.svg"]
    assert rows["floorplan_png"][3] == "floorplan.png" and rows["preview"][3] == "preview.png"
    assert rows["stl"][4:] == ["plugin", "(mm-stl-plugin", "0.1)"]


def test_reconstruct_writes_the_requested_mesh_formats(
    tmp_path: Path, capsys: pytest.CaptureFixture[str]
) -> None:
    import zipfile

    import trimesh

    cloud = _box_room_cloud(tmp_path / "room.xyz", n_per_face=3000)
    out = tmp_path / "out"
    argv = ["reconstruct", str(cloud), "--out", str(out), "-q", "--format", "glb",
            "--format", "usdz,obj", "--format", "ply"]
    status, _, err = _run(argv, capsys)
    assert status == 0, err
    written = sorted(p.name for p in out.iterdir())
    assert written == ["points.ply", "scene.glb", "scene.json", "scene.obj.zip", "scene.usdz"]
    assert zipfile.ZipFile(out / "scene.obj.zip").namelist() == ["scene.obj", "scene.mtl"]
    glb = trimesh.load(out / "scene.glb", force="scene")
    names = {glb.graph[n][1] for n in glb.graph.nodes_geometry}
    document = json.loads((out / "scene.json").read_text())
    ids = ["floor", "ceiling", *(w["id"] for w in document["walls"])]
    assert set(ids) <= names


def test_reconstruct_writes_the_scene_graph_and_ifc(
    tmp_path: Path, capsys: pytest.CaptureFixture[str]
) -> None:
    import ifcopenshell

    from manhattan_mesh.exporters.scenegraph import validate_graph_dict

    cloud = _box_room_cloud(tmp_path / "room.xyz", n_per_face=3000)
    out = tmp_path / "out"
    argv = ["reconstruct", str(cloud), "--out", str(out), "-q", "--format", "scenegraph,ifc",
            "--frame", "aligned"]
    status, _, err = _run(argv, capsys)
    assert status == 0, err
    written = sorted(p.name for p in out.iterdir())
    assert written == ["scene.graph.json", "scene.ifc", "scene.json"]
    graph = json.loads((out / "scene.graph.json").read_text())
    validate_graph_dict(graph)
    assert graph["frame"]["name"] == "aligned"
    assert [n["id"] for n in graph["nodes"][:2]] == ["building", "room_0"]
    model = ifcopenshell.open(str(out / "scene.ifc"))
    assert len(model.by_type("IfcWall")) == 4 and len(model.by_type("IfcSlab")) == 2
    assert [s.Name for s in model.by_type("IfcSpace")] == ["room_0"]


def test_reconstruct_writes_the_floor_plan_and_the_preview(
    tmp_path: Path, capsys: pytest.CaptureFixture[str]
) -> None:
    """``--format floorplan,floorplan_png,preview``: the pictures beside scene.json."""
    import xml.etree.ElementTree as ET

    from PIL import Image

    cloud = _box_room_cloud(tmp_path / "room.xyz", n_per_face=3000)
    out = tmp_path / "out"
    argv = ["reconstruct", str(cloud), "--out", str(out), "-q",
            "--format", "floorplan,floorplan_png", "--format", "preview"]
    status, _, err = _run(argv, capsys)
    assert status == 0, err
    written = sorted(p.name for p in out.iterdir())
    assert written == ["floorplan.png", "floorplan.svg", "preview.png", "scene.json"]
    document = json.loads((out / "scene.json").read_text())
    svg = ET.parse(out / "floorplan.svg").getroot()
    ns = "{http://www.w3.org/2000/svg}"
    walls = [g.get("id") for g in svg.iter(f"{ns}g") if g.get("class") == "wall"]
    assert walls == [w["id"] for w in document["walls"]]
    lengths = {t.get("data-element"): float(t.text or "nan") for t in svg.iter(f"{ns}text")
               if t.get("class") == "dimension"}
    for wall in document["walls"]:
        assert lengths[wall["id"]] == pytest.approx(wall["end"] - wall["start"], abs=0.005)
    assert Image.open(out / "floorplan.png").size == (1754, 1240)  # the 4 x 3 m room: landscape
    assert Image.open(out / "preview.png").size == (1200, 900)


def test_export_options_from_the_command_line(
    tmp_path: Path, capsys: pytest.CaptureFixture[str]
) -> None:
    cloud = _box_room_cloud(tmp_path / "room.xyz", n_per_face=3000)
    out = tmp_path / "out"
    argv = ["reconstruct", str(cloud), "--out", str(out), "-q", "--format", "obj", "--no-mtl",
            "--frame", "aligned", "--include", "structure", "--wall-thickness", "0.2"]
    status, _, err = _run(argv, capsys)
    assert status == 0, err
    text = (out / "scene.obj").read_text()
    assert "mtllib" not in text and "frame aligned" in text
    groups = [line.split()[1] for line in text.splitlines() if line.startswith("o ")]
    assert groups[:2] == ["floor", "ceiling"] and all(g.startswith("wall_") for g in groups[2:])
    document = json.loads((out / "scene.json").read_text())
    floor_z = document["floor"]["height"]
    z = [float(line.split()[3]) for line in text.split("o ceiling")[0].splitlines()
         if line.startswith("v ")]
    assert min(z) == pytest.approx(floor_z - 0.2, abs=1e-5)
    assert max(z) == pytest.approx(floor_z, abs=1e-5)


def test_no_physics_leaves_the_usd_colliders_out(
    tmp_path: Path, capsys: pytest.CaptureFixture[str]
) -> None:
    """``--no-physics`` reaches the USD exporter: no physics scene, no collider schema."""
    cloud = _box_room_cloud(tmp_path / "room.xyz", n_per_face=500)
    layers = {}
    for flags in ([], ["--no-physics"]):
        out = tmp_path / ("off" if flags else "on")
        status, _, err = _run(["reconstruct", str(cloud), "--out", str(out), "-q",
                               "--format", "usda", *flags], capsys)
        assert status == 0, err
        layers[bool(flags)] = (out / "scene.usda").read_text()
    assert 'def PhysicsScene "PhysicsScene"' in layers[False]
    assert "PhysicsCollisionAPI" in layers[False]
    assert "Physics" not in layers[True] and "physics:" not in layers[True]
    assert 'def Mesh "floor"' in layers[True]


def test_bad_wall_thickness_is_one_line(tmp_path: Path, capsys: pytest.CaptureFixture[str]) -> None:
    cloud = _box_room_cloud(tmp_path / "room.xyz", n_per_face=500)
    status, _, err = _run(["reconstruct", str(cloud), "--out", str(tmp_path / "o"),
                           "--wall-thickness", "5"], capsys)
    _assert_one_line_error(status, err, "wall_thickness", "0.01-1.0", "5.0")


# --- robot maps (issue 13) ------------------------------------------------------------------


def test_reconstruct_writes_the_robot_maps_with_their_options(
    tmp_path: Path, capsys: pytest.CaptureFixture[str]
) -> None:
    """nav2 and rosbag through --format, with --map-resolution and --robot-height."""
    import io
    import zipfile

    import yaml
    from rosbags.highlevel import AnyReader

    cloud = _box_room_cloud(tmp_path / "room.xyz", n_per_face=3000)
    out = tmp_path / "out"
    argv = ["reconstruct", str(cloud), "--out", str(out), "-q", "--format", "nav2,rosbag",
            "--map-resolution", "0.1", "--robot-height", "0.1", "1.2"]
    status, _, err = _run(argv, capsys)
    assert status == 0, err
    assert sorted(p.name for p in out.iterdir()) == ["map.nav2.zip", "scene.json", "scene.mcap"]
    archive = zipfile.ZipFile(io.BytesIO((out / "map.nav2.zip").read_bytes()))
    meta = yaml.safe_load(archive.read("map.yaml"))
    assert meta["resolution"] == 0.1 and meta["image"] == "map.pgm"
    # A 4 m x 3 m room at 10 cm: about 40 x 30 cells inside, walls and margins around.
    width, height = (int(v) for v in archive.read("map.pgm").split(b"\n")[2].split())
    assert (44 <= width <= 48 and 34 <= height <= 38) or (34 <= width <= 38 and 44 <= height <= 48)
    with AnyReader([out / "scene.mcap"]) as reader:
        grids = [reader.deserialize(raw, c.msgtype) for c, _, raw in reader.messages()
                 if c.topic == "/map"]
    # OccupancyGrid.info.resolution is a float32.
    assert [(g.info.width, g.info.height, round(g.info.resolution, 6)) for g in grids] == [
        (width, height, 0.1)]
