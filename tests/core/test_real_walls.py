"""Real frames and scans: the structure a person sees in them is found.

The files live in ``../shared/data/real/`` (see its MANIFEST.md); nothing
there carries a room-layout annotation, so these tests check what the
manifest and the poses say: the SUN corridor's two walls and its width, the
robot scan's room height and walls, a floor below every depth camera.
"""

from __future__ import annotations

from pathlib import Path

import numpy as np
import pytest

from manhattan_mesh.core.params import Parameters
from manhattan_mesh.core.pipeline import reconstruct
from manhattan_mesh.core.readers import read_input
from manhattan_mesh.core.scene import LABEL_CEILING, LABEL_FLOOR, LABEL_WALL, Reconstruction

REAL = Path(__file__).resolve().parents[2].parent / "shared" / "data" / "real"

pytestmark = pytest.mark.skipif(not REAL.is_dir(), reason=f"no real data at {REAL}")

READ = {
    "kitchen": ("7scenes_redkitchen_frame-000008.depth.png", {"intrinsics": "585,585,320,240"}),
    "sun": (
        "sun_corridor_depth.png",
        {"intrinsics": "570.34,570.34,320,240", "depth_encoding": "sun"},
    ),
    "nyu": (
        "nyu_basement_rawdepth.pgm",
        {"intrinsics": "582.624,582.691,313.045,238.444", "depth_encoding": "nyu_disparity"},
    ),
    "redwood": (
        "redwood_iclnuim_livingroom1_depth_00000.png",
        {"intrinsics": "525,525,319.5,239.5"},
    ),
    "pcl": ("pcl_room_scan1.pcd", {}),
}


@pytest.fixture(scope="module")
def results() -> dict[str, Reconstruction]:
    out = {}
    for name, (file, options) in READ.items():
        out[name] = reconstruct(read_input(REAL / file, **options))
    return out


def observed_walls(rec: Reconstruction) -> list:
    return [w for w in rec.scene.walls if w.observed_fraction > 0]


@pytest.mark.parametrize("name", ["kitchen", "sun", "nyu", "redwood"])
def test_depth_frames_find_the_floor_below_the_camera(
    results: dict[str, Reconstruction], name: str
) -> None:
    rec = results[name]
    # The camera is at the aligned origin, held 0.4-1.6 m above the floor.
    assert -1.6 < rec.scene.floor.height < -0.4
    assert rec.scene.floor.residual < 0.02
    floor_share = float(np.mean(rec.labels[rec.labels > 0] == LABEL_FLOOR))
    assert floor_share > 0.1


def test_sun_corridor_has_both_walls_at_its_width(results: dict[str, Reconstruction]) -> None:
    walls = observed_walls(results["sun"])
    by_side = {(w.axis, w.inward): w for w in walls}
    pairs = [
        (by_side[(axis, 1)], by_side[(axis, -1)])
        for axis in ("x", "y")
        if (axis, 1) in by_side and (axis, -1) in by_side
    ]
    assert pairs, f"expected the corridor's two side walls, got {walls}"
    left, right = pairs[0]
    width = right.offset - left.offset
    # MANIFEST.md: the corridor is about 1.35 m wide (intrinsics +-10 %).
    assert 1.2 < width < 1.5
    # The camera stands between them.
    assert left.offset < 0.0 < right.offset


def test_sun_corridor_ceiling_within_a_longer_range() -> None:
    # The ceiling (about 2.6 m) is only seen beyond 4.5 m, the default range.
    file, options = READ["sun"]
    rec = reconstruct(read_input(REAL / file, **options), Parameters(depth_max=10.0))
    assert rec.scene.ceiling is not None
    assert rec.scene.room_height == pytest.approx(2.6, abs=0.15)
    assert int((rec.labels == LABEL_CEILING).sum()) > 500


@pytest.mark.parametrize("name", ["kitchen", "redwood"])
def test_frames_find_a_wall(results: dict[str, Reconstruction], name: str) -> None:
    rec = results[name]
    assert observed_walls(rec), f"no observed wall in {name}"
    assert int((rec.labels == LABEL_WALL).sum()) > 2000


def test_robot_scan_room(results: dict[str, Reconstruction]) -> None:
    rec = results["pcl"]
    scene = rec.scene
    # MANIFEST.md: floor z = -1.27, ceiling z = +1.66, input z up.
    assert scene.frame.up_input @ np.array([0.0, 0.0, 1.0]) > np.cos(np.radians(2.0))
    assert scene.floor.height == pytest.approx(-1.27, abs=0.03)
    assert scene.ceiling is not None
    assert scene.ceiling.height == pytest.approx(1.66, abs=0.04)
    assert len(observed_walls(rec)) >= 3
    # The robot's own dense patch near the origin is not floor.
    points = rec.points_input
    robot = (np.linalg.norm(points[:, :2], axis=1) < 0.1) & (np.abs(points[:, 2] + 0.12) < 0.05)
    assert robot.any()
    assert not np.any(rec.labels[robot] == LABEL_FLOOR)
