"""Real frames and scans: the furniture a person sees comes out as standing cuboids.

The files live in ``../shared/data/real/`` (see its MANIFEST.md); none carries
a box annotation, so the references are found in the data itself: the
7-Scenes kitchen's wooden table top is the most sampled horizontal layer
0.6-0.9 m above the floor; the PCL robot scan's own robot is the dense patch
the manifest describes at the origin.
"""

from __future__ import annotations

from pathlib import Path

import numpy as np
import pytest
from numpy.typing import NDArray

from manhattan_mesh.core.pipeline import reconstruct
from manhattan_mesh.core.readers import read_input
from manhattan_mesh.core.scene import LABEL_CLUTTER, LABEL_OBJECT, Cuboid, Reconstruction

REAL = Path(__file__).resolve().parents[2].parent / "shared" / "data" / "real"

pytestmark = pytest.mark.skipif(not REAL.is_dir(), reason=f"no real data at {REAL}")

#: A bottom this close to the floor or to its support's top stands on it, m.
STAND_TOLERANCE = 0.02


@pytest.fixture(scope="module")
def kitchen() -> Reconstruction:
    return reconstruct(read_input(REAL / "7scenes_redkitchen_frame-000008.depth.png",
                                  intrinsics="585,585,320,240"))


@pytest.fixture(scope="module")
def pcl() -> Reconstruction:
    return reconstruct(read_input(REAL / "pcl_room_scan1.pcd"))


def aligned_samples(rec: Reconstruction) -> tuple[NDArray[np.float64], NDArray[np.uint8]]:
    """The valid samples in the aligned frame, with their labels."""
    points = rec.points_input.reshape(-1, 3)
    labels = rec.labels.reshape(-1)
    valid = np.isfinite(points[:, 0])
    return points[valid] @ rec.scene.frame.matrix.T, labels[valid]


def inside(points: NDArray[np.float64], cuboid: Cuboid, margin: float) -> NDArray[np.bool_]:
    return np.all((points >= cuboid.lo - margin) & (points <= cuboid.hi + margin), axis=1)


# --------------------------------------------------------------------------- 7-Scenes kitchen


@pytest.fixture(scope="module")
def table_top(kitchen: Reconstruction) -> tuple[float, NDArray[np.float64]]:
    """Height above the floor of the table top and its samples (aligned frame).

    The most sampled 1 cm layer of non-structure samples 0.6-0.9 m above the
    floor; its samples are those within 1 cm of it.
    """
    aligned, labels = aligned_samples(kitchen)
    height = aligned[:, 2] - kitchen.scene.floor.height
    loose = np.isin(labels, (LABEL_OBJECT, LABEL_CLUTTER)) & (height >= 0.6) & (height < 0.9)
    edges = np.arange(60, 91) / 100.0
    counts, _ = np.histogram(height[loose], edges)
    k = int(np.argmax(counts))
    peak = 0.5 * (edges[k] + edges[k + 1])
    on_top = loose & (np.abs(height - peak) <= 0.01)
    assert on_top.sum() > 5000, "the table top is the densest layer of the frame"
    return float(peak), aligned[on_top]


def table(kitchen: Reconstruction, top: NDArray[np.float64]) -> tuple[Cuboid, float]:
    """The cuboid holding most table-top samples and the share it holds."""
    shares = [float(np.mean(inside(top, c, 0.01))) for c in kitchen.scene.objects]
    assert shares, "the kitchen has objects"
    k = int(np.argmax(shares))
    return kitchen.scene.objects[k], shares[k]


def test_kitchen_table_top_is_one_object(
    kitchen: Reconstruction, table_top: tuple[float, NDArray[np.float64]]
) -> None:
    _, top = table_top
    _, share = table(kitchen, top)

    assert share >= 0.8


def test_kitchen_table_top_face_is_on_its_samples(
    kitchen: Reconstruction, table_top: tuple[float, NDArray[np.float64]]
) -> None:
    peak, top = table_top
    cuboid, _ = table(kitchen, top)

    assert cuboid.hi[2] - kitchen.scene.floor.height == pytest.approx(peak, abs=0.03)


def test_kitchen_table_stands_on_the_floor(
    kitchen: Reconstruction, table_top: tuple[float, NDArray[np.float64]]
) -> None:
    _, top = table_top
    cuboid, _ = table(kitchen, top)

    assert cuboid.supported_by == "floor"
    assert cuboid.lo[2] == pytest.approx(kitchen.scene.floor.height, abs=STAND_TOLERANCE)


# --------------------------------------------------------------------------- PCL room scan


def test_pcl_room_has_furniture(pcl: Reconstruction) -> None:
    assert len(pcl.scene.objects) >= 3


def test_pcl_objects_stand_on_the_floor_or_on_another_object(pcl: Reconstruction) -> None:
    scene = pcl.scene
    by_id = {c.id: c for c in scene.objects}
    wrong = []
    for c in scene.objects:
        if c.supported_by == "floor":
            gap = c.lo[2] - scene.floor.height
        elif c.supported_by in by_id:
            gap = c.lo[2] - by_id[c.supported_by].hi[2]
        else:
            wrong.append(f"{c.id} supported_by {c.supported_by!r}")
            continue
        if abs(gap) > STAND_TOLERANCE:
            wrong.append(f"{c.id} is {gap:+.3f} m off its support {c.supported_by}")

    assert wrong == []


def _inside_polygon(xy: NDArray[np.float64], polygon: NDArray[np.float64],
                    margin: float) -> NDArray[np.bool_]:
    """Inside the polygon (even-odd) or within ``margin`` of its boundary."""
    x, y = xy[:, 0], xy[:, 1]
    odd = np.zeros(len(xy), dtype=bool)
    near = np.zeros(len(xy), dtype=bool)
    for (x0, y0), (x1, y1) in zip(polygon, np.roll(polygon, -1, axis=0), strict=True):
        with np.errstate(divide="ignore", invalid="ignore"):
            crosses = ((y0 > y) != (y1 > y)) & (x < x0 + (y - y0) * (x1 - x0) / (y1 - y0))
        odd ^= crosses
        d = np.array([x1 - x0, y1 - y0])
        t = np.clip(((x - x0) * d[0] + (y - y0) * d[1]) / max(float(d @ d), 1e-12), 0.0, 1.0)
        near |= np.hypot(x - (x0 + t * d[0]), y - (y0 + t * d[1])) <= margin
    return odd | near


def test_pcl_objects_stay_inside_the_room(pcl: Reconstruction) -> None:
    scene = pcl.scene
    polygon = np.asarray(scene.footprint)
    assert scene.ceiling is not None
    outside = []
    for c in scene.objects:
        # The cuboid's outline, every centimetre: a rectilinear room is not convex.
        edge = np.linspace(0.0, 1.0, max(2, int(np.ceil(max(c.size[:2]) / 0.01)) + 1))
        (x0, y0), (x1, y1) = c.lo[:2], c.hi[:2]
        outline = np.vstack([
            np.column_stack([x0 + (x1 - x0) * edge, np.full_like(edge, y0)]),
            np.column_stack([x0 + (x1 - x0) * edge, np.full_like(edge, y1)]),
            np.column_stack([np.full_like(edge, x0), y0 + (y1 - y0) * edge]),
            np.column_stack([np.full_like(edge, x1), y0 + (y1 - y0) * edge]),
        ])
        if not _inside_polygon(outline, polygon, 0.02).all():
            outside.append(f"{c.id} leaves the footprint")
        if c.hi[2] > scene.ceiling.height + 0.001:
            outside.append(f"{c.id} is {c.hi[2] - scene.ceiling.height:.3f} m above the ceiling")
        if c.lo[2] < scene.floor.height - 0.001:
            outside.append(f"{c.id} is {scene.floor.height - c.lo[2]:.3f} m below the floor")

    assert outside == []


@pytest.mark.xfail(
    strict=True,
    reason="12,064 of the robot patch's 19,998 samples (|xy| < 0.1 m, z -0.17..-0.09 m) lie "
    "in a 'round' cuboid 0.9 x 1.12 x 0.64 m (z -0.75..-0.12 m) standing on another one; "
    "with 4,000 samples below the patch (most at z -0.43..-0.30 m) it is an object-like blob",
)
def test_pcl_robot_patch_is_not_furniture(pcl: Reconstruction) -> None:
    points = pcl.points_input.reshape(-1, 3)
    valid = np.isfinite(points[:, 0])
    robot = valid & (np.hypot(points[:, 0], points[:, 1]) < 0.1) & (
        np.abs(points[:, 2] + 0.12) <= 0.05
    )
    assert robot.sum() > 1000, "the manifest's dense patch at the origin"
    patch = points[robot] @ pcl.scene.frame.matrix.T

    holders = [
        (c.id, int(inside(patch, c, 0.0).sum()), round(float(c.size[2]), 3))
        for c in pcl.scene.objects
        if c.size[2] > 0.5 and inside(patch, c, 0.0).any()
    ]

    assert holders == []
