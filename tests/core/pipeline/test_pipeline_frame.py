"""Steps 5-8 (METHOD.md): the Manhattan frame, up, the gravity hint, equivariance."""

from __future__ import annotations

from typing import TYPE_CHECKING

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st
from scipy.spatial.transform import Rotation

from bench.metrics import Z_QUARTER_TURNS, frame_errors, snap_to_group, worst_axis_deg
from manhattan_mesh.core.inputs import PointCloud
from manhattan_mesh.core.pipeline import reconstruct

if TYPE_CHECKING:
    from tests.core.pipeline.conftest import Runs

#: The frame is accurate to a small fraction of a degree (METHOD step 8).
FRAME_TOLERANCE_DEG = 0.1
KINDS = ("rectangular", "l_shaped", "alcove")


def _angle_deg(a: np.ndarray, b: np.ndarray) -> float:
    a, b = a / np.linalg.norm(a), b / np.linalg.norm(b)
    return float(np.degrees(np.arctan2(np.linalg.norm(np.cross(a, b)), a @ b)))


def _assert_proper_rotation(r: np.ndarray) -> None:
    np.testing.assert_allclose(r @ r.T, np.eye(3), atol=1e-9)
    assert np.linalg.det(r) == pytest.approx(1.0, abs=1e-9)


@pytest.mark.parametrize("kind", KINDS)
def test_cloud_frame_is_recovered_under_a_random_pose(runs: Runs, kind: str) -> None:
    run = runs.cloud(kind)
    frame = run.rec.scene.frame
    _assert_proper_rotation(frame.matrix)

    errors = frame_errors(frame.matrix, run.truth.aligned_from_input)

    assert errors.frame_deg < FRAME_TOLERANCE_DEG
    assert errors.up_correct and errors.up_deg < FRAME_TOLERANCE_DEG
    assert frame.up_source == "estimated" and frame.validated
    # The only warning a clean room may get is weak evidence for up, and only
    # when the confidence says so (up_confidence is calibrated on the family).
    assert frame.up_confidence is not None and frame.up_confidence > 0.5
    expected = 1 if frame.up_confidence < 0.9 else 0
    assert len(run.rec.scene.warnings) == expected
    assert all(w.startswith("weak evidence for up") for w in run.rec.scene.warnings)


@pytest.mark.parametrize("kind", KINDS)
def test_depth_frame_is_recovered(runs: Runs, kind: str) -> None:
    run = runs.depth(kind)
    errors = frame_errors(run.rec.scene.frame.matrix, run.truth.aligned_from_input)
    assert errors.frame_deg < FRAME_TOLERANCE_DEG
    assert errors.up_correct


def test_gravity_hint_decides_up(runs: Runs) -> None:
    run = runs.cloud("l_shaped")
    hint = tuple(float(v) for v in run.truth.aligned_from_input[2])

    rec = reconstruct(run.data, gravity=hint)

    scene = rec.scene
    assert scene.frame.up_source == "gravity_hint"
    assert scene.gravity_hint == pytest.approx(hint)
    assert scene.warnings == ()
    errors = frame_errors(scene.frame.matrix, run.truth.aligned_from_input)
    assert errors.frame_deg < FRAME_TOLERANCE_DEG and errors.up_deg < FRAME_TOLERANCE_DEG
    # The same room as without the hint.
    assert scene.floor.height == pytest.approx(run.rec.scene.floor.height, abs=1e-3)


@pytest.mark.parametrize("near_row", [2, 0], ids=["near_up", "near_horizontal"])
def test_gravity_hint_30_degrees_off_an_axis_picks_that_axis_and_warns(
    runs: Runs, near_row: int
) -> None:
    """A tilted IMU (near up) or a hint along a wall (near a horizontal axis):
    the hint wins over the scene's evidence, and the user is told."""
    run = runs.cloud("l_shaped")
    truth = run.truth.aligned_from_input
    other = 0 if near_row == 2 else 2
    tilt = np.radians(30.0)
    hint = np.cos(tilt) * truth[near_row] + np.sin(tilt) * truth[other]

    rec = reconstruct(run.data, gravity=tuple(hint))

    scene = rec.scene
    assert scene.frame.up_source == "gravity_hint"
    up = scene.frame.matrix[2]
    assert _angle_deg(up, truth[near_row]) < FRAME_TOLERANCE_DEG  # that axis, with the hint's sign
    assert len(scene.warnings) == 1
    assert "gravity" in scene.warnings[0] and "30.0 deg" in scene.warnings[0]
    # Still the Manhattan frame, up to which axis is up.
    assert frame_errors(scene.frame.matrix, truth).axes_deg < FRAME_TOLERANCE_DEG


@settings(max_examples=5, deadline=None)
@given(
    quaternion=st.tuples(*[st.floats(-1.0, 1.0)] * 4).filter(
        lambda q: float(np.linalg.norm(q)) > 0.2
    ),
    translation=st.tuples(*[st.floats(-5.0, 5.0)] * 3),
)
def test_frame_commutes_with_a_rigid_motion_of_the_input(
    runs: Runs, quaternion: tuple[float, ...], translation: tuple[float, float, float]
) -> None:
    """R(Q p + t) @ Q == R(p), up to a quarter turn about up; heights shift by up . t."""
    base = runs.cloud("rectangular")
    q = Rotation.from_quat(quaternion).as_matrix()
    t = np.asarray(translation)
    moved = PointCloud(np.asarray(base.data.points_input) @ q.T + t)

    rec = reconstruct(moved)

    r_base = base.rec.scene.frame.matrix
    r_moved = rec.scene.frame.matrix @ q
    snap = snap_to_group(r_moved @ r_base.T, Z_QUARTER_TURNS)
    assert worst_axis_deg(r_moved, snap @ r_base) < FRAME_TOLERANCE_DEG
    up_moved = rec.scene.frame.matrix[2]
    expected_floor = base.rec.scene.floor.height + float(up_moved @ t)
    assert rec.scene.floor.height == pytest.approx(expected_floor, abs=0.002)
    assert rec.scene.room_height == pytest.approx(base.rec.scene.room_height, abs=0.002)
