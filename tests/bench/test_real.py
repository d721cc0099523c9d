"""The real-data benchmark: its scoring helpers on hand-made arrays, and a short run on S3DIS."""

from __future__ import annotations

import json
import math
from pathlib import Path
from types import SimpleNamespace
from typing import Literal

import numpy as np
import pytest
from scipy.spatial.transform import Rotation

from bench.real import (
    REAL_DIR,
    S3DIS_CLASSES,
    S3DIS_FILE,
    SEQUENCE_DIR,
    TRUTH_IGNORED,
    Outcome,
    PosedFrame,
    aligned_height,
    angle_deg,
    check_floor_below_camera,
    check_pcl_scan,
    check_sun_corridor,
    compare_to_sequence,
    confusion_counts,
    corridor_side_walls,
    direction_spread,
    failed_label_report,
    floor_offsets_world,
    frame_ranges,
    label_report,
    main,
    offset_spread,
    plane_oracle,
    random_rotations,
    read_trajectory_log,
    robust_mean_direction,
    s3dis_to_contract,
    summarise_sequence,
    up_error_deg,
)
from manhattan_mesh.core.scene import LABEL_CEILING, LABEL_FLOOR, LABEL_WALL, Wall

CEILING, FLOOR, WALL, COLUMN, WINDOW, TABLE, CHAIR = 0, 1, 2, 4, 5, 7, 8


def test_s3dis_classes_map_to_the_contract() -> None:
    mapped = s3dis_to_contract(np.arange(len(S3DIS_CLASSES)))
    assert mapped[[CEILING, FLOOR, WALL]].tolist() == [LABEL_CEILING, LABEL_FLOOR, LABEL_WALL]
    assert (mapped[3:7] == TRUTH_IGNORED).all()  # beam, column, window, door
    assert not np.isin(mapped[7:], (LABEL_FLOOR, LABEL_CEILING, LABEL_WALL, TRUTH_IGNORED)).any()
    with pytest.raises(ValueError, match="0-12"):
        s3dis_to_contract(np.array([13]))


def test_label_report_leaves_ignored_classes_out() -> None:
    s3dis = np.array([FLOOR, FLOOR, WALL, WALL, WALL, TABLE, CHAIR, COLUMN, WINDOW])
    # Floors right; one wall missed (object), the table taken for a wall; what the
    # column and the window get must not count.
    pred = np.array([1, 1, 3, 3, 4, 3, 4, 3, 1])
    report = label_report(pred, s3dis_to_contract(s3dis))
    assert report["n_scored"] == 7 and report["n_ignored"] == 2
    assert report["f1_floor"] == pytest.approx(1.0)
    assert report["precision_wall"] == pytest.approx(2 / 3)
    assert report["recall_wall"] == pytest.approx(2 / 3)
    assert report["f1_wall"] == pytest.approx(2 / 3)
    # Structure: 5 true (2 floor, 3 wall), 5 predicted, 4 right.
    assert report["precision_structure"] == pytest.approx(4 / 5)
    assert report["recall_structure"] == pytest.approx(4 / 5)
    assert report["f1_structure"] == pytest.approx(4 / 5)
    # No ceiling in the truth or the prediction: undefined, not 0 or 1.
    assert math.isnan(report["f1_ceiling"]) and math.isnan(report["recall_ceiling"])
    # A wrong label on an ignored sample changes nothing.
    pred2 = pred.copy()
    pred2[-2:] = [2, 2]
    assert label_report(pred2, s3dis_to_contract(s3dis)) == pytest.approx(report, nan_ok=True)


def test_plane_oracle_counts_what_lies_in_the_floor_band() -> None:
    s3dis = np.array([FLOOR, FLOOR, CHAIR, CHAIR, CEILING, COLUMN])
    z = np.array([0.0, 0.01, 0.02, 0.5, 3.0, 0.0])  # a chair sample at floor level
    points = np.column_stack([np.zeros(6), np.zeros(6), z])
    oracle = plane_oracle(points, s3dis, band_m=0.03)
    assert oracle["near_floor"] == {"chair": 1}  # the column is ignored
    assert oracle["f1_floor"] == pytest.approx(2 * 2 / (2 * 2 + 1))
    assert oracle["f1_ceiling"] == pytest.approx(1.0)


def test_failed_run_scores_zero() -> None:
    report = failed_label_report()
    assert report["f1_wall"] == 0.0 and report["recall_structure"] == 0.0
    assert set(report) >= {"f1_floor", "f1_ceiling", "f1_wall", "f1_structure"}


def test_confusion_counts_by_true_class() -> None:
    counts = confusion_counts(np.array([0, 0, 2, 2, 2]), np.array([2, 2, 3, 4, 0]))
    assert counts.shape == (len(S3DIS_CLASSES), 7)
    assert counts[0].tolist() == [0, 0, 2, 0, 0, 0, 0]
    assert counts[2].tolist() == [1, 0, 0, 1, 1, 0, 0]
    assert counts.sum() == 5


def test_up_error_with_a_known_rotation() -> None:
    r = Rotation.from_euler("x", 30, degrees=True).as_matrix()
    up_true = r @ np.array([0.0, 0.0, 1.0])
    # A frame that undoes the rotation has up = r @ z: no error.
    assert up_error_deg(r.T, up_true) == pytest.approx(0.0, abs=1e-9)
    # The identity frame keeps the input's z: off by the rotation's 30 degrees.
    assert up_error_deg(np.eye(3), up_true) == pytest.approx(30.0)
    assert angle_deg((0, 0, 2), (0, 0, -1)) == pytest.approx(180.0)
    assert angle_deg((1, 0, 0), (0, 1e-7, 0)) == pytest.approx(90.0)


def test_aligned_height_in_the_estimates_frame() -> None:
    r = Rotation.from_euler("y", 40, degrees=True).as_matrix()
    floor_z_up = np.array([[0.0, 0.0, 0.3], [1.0, 2.0, 0.3], [-2.0, 1.0, 0.3]])
    points_input = floor_z_up @ r.T  # rotated input; the estimate's frame is r.T
    assert aligned_height(points_input, r.T) == pytest.approx(0.3)
    assert math.isnan(aligned_height(np.zeros((0, 3)), r.T))


def test_random_rotations_are_seeded_proper_rotations() -> None:
    a, b = random_rotations(3, seed=5), random_rotations(3, seed=5)
    assert a.shape == (3, 3, 3) and np.array_equal(a, b)
    assert not np.allclose(a, random_rotations(3, seed=6))
    for r in a:
        assert np.allclose(r @ r.T, np.eye(3)) and np.linalg.det(r) == pytest.approx(1.0)
    assert random_rotations(0, seed=0).shape == (0, 3, 3)


def test_robust_mean_direction_ignores_a_cluster_of_wrong_ups() -> None:
    rng = np.random.default_rng(0)
    good = np.array([0.0, 0.0, 1.0]) + rng.normal(0, 0.01, (9, 3))
    wrong = np.array([1.0, 0.0, 0.0]) + rng.normal(0, 0.01, (5, 3))  # a wall's normal
    vectors = np.vstack([wrong, good * 3.0])  # lengths do not matter
    mean = robust_mean_direction(vectors)
    assert angle_deg(mean, (0, 0, 1)) < 1.0
    spread = direction_spread(vectors, mean)
    assert spread["n_outliers"] == 5
    assert spread["median_deg"] < 2.0 and spread["max_deg"] > 80.0
    with pytest.raises(ValueError):
        robust_mean_direction(np.full((2, 3), np.nan))


def _camera_aligned_from_cam(world_from_cam: np.ndarray, up_world: np.ndarray) -> np.ndarray:
    """A Manhattan frame of a camera: row 2 its up (world up in the camera), rows 0-1 horizontal."""
    up = world_from_cam.T @ up_world
    x = np.cross([0.0, 0.0, 1.0], up)
    x /= np.linalg.norm(x)
    return np.stack([x, np.cross(up, x), up])


def test_floor_offsets_world_agree_for_synthetic_poses() -> None:
    # World: z up, floor at z = 0.2. Cameras anywhere, any orientation.
    up_world = np.array([0.0, 0.0, 1.0])
    rotations = Rotation.random(6, rng=np.random.default_rng(1)).as_matrix()
    positions = np.array([[0.1 * k, -0.2 * k, 1.3 + 0.05 * k] for k in range(6)])
    frames = np.array([_camera_aligned_from_cam(w, up_world) for w in rotations])
    heights = 0.2 - positions[:, 2]  # floor height in each camera's aligned frame
    heights[4] += 0.03  # one frame's floor 3 cm too high
    ups = np.einsum("nij,nj->ni", rotations, frames[:, 2])
    assert np.allclose(ups, up_world)
    offsets = floor_offsets_world(rotations, positions, frames, heights, up_world)
    assert np.allclose(np.delete(offsets, 4), 0.2)
    assert offsets[4] == pytest.approx(0.23)
    spread = offset_spread(offsets)
    assert spread["median_m"] == pytest.approx(0.2)
    assert spread["mad_cm"] == pytest.approx(0.0, abs=1e-9)
    assert spread["max_dev_cm"] == pytest.approx(3.0)
    assert math.isnan(offset_spread(np.array([]))["mad_cm"])


def _fake_outcome(matrix: np.ndarray, floor_height: float, observed: bool = True) -> Outcome:
    scene = SimpleNamespace(frame=SimpleNamespace(matrix=matrix),
                            floor=SimpleNamespace(height=floor_height, observed=observed),
                            ceiling=None, walls=(), warnings=())
    return Outcome(SimpleNamespace(scene=scene), None, 0.5)


def test_sequence_summary_in_the_world_frame() -> None:
    up_world = np.array([0.0, 0.0, 1.0])
    rotations = Rotation.random(5, rng=np.random.default_rng(2)).as_matrix()
    frames, outcomes = [], []
    for k, w in enumerate(rotations):
        pose = np.eye(4)
        pose[:3, :3], pose[:3, 3] = w, (0.1 * k, 0.0, 1.4)
        frames.append(PosedFrame(f"frame-{k:06d}", Path(f"f{k}.png"), pose))
        matrix = _camera_aligned_from_cam(w, up_world)
        if k == 3:  # a wall's normal taken for up
            matrix = np.stack([matrix[2], matrix[1], -matrix[0]])
        outcomes.append(_fake_outcome(matrix, 0.1 - 1.4, observed=k != 4))
    outcomes[1] = Outcome(None, "ReconstructionFailed: no floor", 0.2)
    summary = summarise_sequence(frames, outcomes)
    assert (summary["ok"], summary["failed"], summary["floor_observed"]) == (4, 1, 3)
    assert angle_deg(summary["mean_up"], up_world) < 1e-6
    assert summary["up"]["n_outliers"] == 1 and summary["up"]["max_deg"] == pytest.approx(90.0)
    assert summary["floor"]["median_m"] == pytest.approx(0.1)
    assert summary["floor_all"]["mad_cm"] == pytest.approx(0.0, abs=1e-9)
    assert "frame-000001" in summary["errors"]
    extra = compare_to_sequence(summary, outcomes[0], frames[0].pose)
    assert extra["pass"] and extra["up_dev_deg"] < 1e-6 and extra["frames_agreeing"] == 3
    assert extra["floor_dev_cm"] == pytest.approx(0.0, abs=1e-6)


def _wall(axis: Literal["x", "y"], offset: float, inward: int, observed: float) -> Wall:
    return Wall(f"wall_{axis}{offset}", axis, offset, inward, -1.0, 5.0, observed)


def test_corridor_walls_and_checks_on_fake_scenes() -> None:
    walls = (_wall("x", -0.6, 1, 0.4), _wall("x", 0.7, -1, 0.2), _wall("y", 9.9, -1, 0.3),
             _wall("y", 0.0, 1, 0.0))  # the last one inferred: not a side
    left, right = corridor_side_walls(walls) or (None, None)
    assert left is walls[0] and right is walls[1]
    scene = SimpleNamespace(walls=walls)
    [(_, measured, ok)] = check_sun_corridor(scene)
    assert ok and measured.startswith("1.300 m")
    assert corridor_side_walls(walls[2:]) is None

    frame = SimpleNamespace(matrix=np.eye(3))
    pcl = SimpleNamespace(frame=frame, floor=SimpleNamespace(height=-1.26),
                          ceiling=SimpleNamespace(height=1.71))
    assert [ok for _, _, ok in check_pcl_scan(pcl)] == [True, True, False]
    unobserved = SimpleNamespace(floor=SimpleNamespace(height=-3.0, observed=False))
    assert check_floor_below_camera(unobserved)[0][2] is None
    assert check_floor_below_camera(SimpleNamespace(floor=SimpleNamespace(height=-3.0)))[0][2] \
        is False


def test_frame_ranges_and_trajectory_log(tmp_path: Path) -> None:
    names = ["frame-000151", "frame-000163", *(f"frame-{k:06d}" for k in range(166, 200))]
    assert frame_ranges(names) == "151, 163, 166-199"
    log = tmp_path / "t.log"
    rows = "\n".join(" ".join(str(v) for v in row) for row in np.eye(4))
    log.write_text(f"0 0 1\n{rows}\n1 1 2\n{rows}\n")
    poses = read_trajectory_log(log)
    assert len(poses) == 2 and np.array_equal(poses[1], np.eye(4))


@pytest.mark.skipif(not (REAL_DIR / S3DIS_FILE).is_file(),
                    reason=f"no S3DIS room at {REAL_DIR / S3DIS_FILE} (../shared/data/real)")
def test_main_scores_s3dis_into_json(tmp_path: Path, capsys: pytest.CaptureFixture[str]) -> None:
    out = tmp_path / "real.json"
    assert main(["--only", "s3dis", "--rotations", "1", "--no-baseline", "--json", str(out)]) == 0
    report = json.loads(out.read_text())
    runs = report["s3dis"]["runs"]["ours"]
    assert [r["run"] for r in runs] == ["given", "rot1"]
    for run in runs:
        for key in ("f1_structure", "f1_floor", "f1_ceiling", "f1_wall",
                    "precision_wall", "recall_wall", "up_correct", "time_s"):
            assert key in run, key
        assert run["up_correct"] and run["up_deg"] < 5.0
        assert sum(run["confusion"]["wall"]) == 32768
        assert 0.0 <= run["f1_structure"] <= 1.0
    # The S3DIS room is axis-aligned; its up should not depend on the rotation.
    assert runs[1]["f1_ceiling"] == pytest.approx(runs[0]["f1_ceiling"], abs=0.05)
    assert set(report["s3dis"]["summary"]["ours"]["f1_wall"]) >= {"mean", "min", "pass"}
    assert "files" not in report
    printed = capsys.readouterr().out
    assert "S3DIS: targets" in printed and "F1 wall >= 0.85" in printed


@pytest.mark.slow
@pytest.mark.skipif(not (REAL_DIR / SEQUENCE_DIR).is_dir(),
                    reason=f"no 7-Scenes sequence at {REAL_DIR / SEQUENCE_DIR}")
def test_main_sequence_into_json(tmp_path: Path) -> None:
    out = tmp_path / "seq.json"
    assert main(["--only", "sequence", "--no-baseline", "--json", str(out)]) == 0
    summary = json.loads(out.read_text())["sequence"]["methods"]["ours"]
    assert summary["frames"] == 49 and summary["ok"] + summary["failed"] == 49
    assert len(summary["per_frame"]) == 49
