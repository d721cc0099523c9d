"""Real frames and scans (``../shared/data/real``, MANIFEST.md): what the poses and sizes say.

No file carries a room layout; the Redwood frame's pose gives up and the
floor height, the PCL robot scan its room height and its z-up frame.
"""

from __future__ import annotations

import math
from pathlib import Path
from typing import Any

import numpy as np
import pytest

from manhattan_mesh.core.contract import scene_to_dict, validate_scene_dict
from manhattan_mesh.core.pipeline import reconstruct
from manhattan_mesh.core.readers import read_input
from manhattan_mesh.core.scene import LABEL_FLOOR, Reconstruction

REAL = Path(__file__).resolve().parents[3].parent / "shared" / "data" / "real"

pytestmark = pytest.mark.skipif(not REAL.is_dir(), reason=f"no real data at {REAL}")

REDWOOD = "redwood_iclnuim_livingroom1_depth_00000.png"
PCL = "pcl_room_scan1.pcd"
FILES: dict[str, dict[str, Any]] = {
    "7scenes_redkitchen_frame-000008.depth.png": {
        "intrinsics": "585,585,320,240", "depth_scale": 1000},
    "sun_corridor_depth.png": {"intrinsics": "570.34,570.34,320,240", "depth_encoding": "sun"},
    "nyu_basement_rawdepth.pgm": {
        "intrinsics": "582.624,582.691,313.045,238.444", "depth_encoding": "nyu_disparity"},
    REDWOOD: {"intrinsics": "525,525,319.5,239.5", "depth_scale": 1000},
    PCL: {},
}
#: MANIFEST.md: Redwood's world +y is up, its floor at world y = 0.13 m.
REDWOOD_FLOOR_Y = 0.13


@pytest.fixture(scope="module")
def results() -> dict[str, Reconstruction]:
    return {name: reconstruct(read_input(REAL / name, **options))
            for name, options in FILES.items()}


def _angle_deg(a: np.ndarray, b: np.ndarray) -> float:
    a, b = a / np.linalg.norm(a), b / np.linalg.norm(b)
    return float(np.degrees(np.arctan2(np.linalg.norm(np.cross(a, b)), a @ b)))


def _first_pose(path: Path) -> np.ndarray:
    """The first 4x4 camera-to-world pose of a Redwood ``.log`` ("0 0 1" header, 4 rows)."""
    lines = path.read_text().splitlines()
    assert lines[0].split() == ["0", "0", "1"]
    pose = np.array([[float(v) for v in line.split()] for line in lines[1:5]])
    assert pose.shape == (4, 4)
    return pose


@pytest.mark.parametrize("name", list(FILES))
def test_every_real_file_reconstructs_with_a_floor(
    results: dict[str, Reconstruction], name: str
) -> None:
    rec = results[name]
    validate_scene_dict(scene_to_dict(rec.scene))
    assert math.isfinite(rec.scene.floor.height)
    assert (rec.labels == LABEL_FLOOR).sum() > 1000


def test_redwood_up_and_floor_agree_with_the_pose(results: dict[str, Reconstruction]) -> None:
    pose = _first_pose(REAL / "redwood_iclnuim_livingroom1_trajectory.log")
    world_from_cam, camera_in_world = pose[:3, :3], pose[:3, 3]
    up_cam = world_from_cam.T @ np.array([0.0, 1.0, 0.0])
    camera_height = camera_in_world[1] - REDWOOD_FLOOR_Y  # about 0.44 m (MANIFEST.md)
    assert 0.3 < camera_height < 0.6

    scene = results[REDWOOD].scene

    assert _angle_deg(scene.frame.up_input, up_cam) < 1.5
    # The camera is the aligned origin: the floor lies camera_height below it.
    assert scene.floor.height == pytest.approx(-camera_height, abs=0.03)


def test_pcl_room_scan_height_and_up(results: dict[str, Reconstruction]) -> None:
    scene = results[PCL].scene
    assert _angle_deg(scene.frame.up_input, np.array([0.0, 0.0, 1.0])) < 2.0
    assert scene.room_height == pytest.approx(2.9, abs=0.1)  # floor -1.27, ceiling +1.66
