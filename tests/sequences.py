"""Posed depth sequences for the tests: tiny synthetic ones written to a folder, zips of
folders, and the real 7-Scenes kitchen sequence of ``../shared`` (never copied into the
project: read in place, linked, or zipped in memory).
"""

from __future__ import annotations

import io
import math
import zipfile
from collections.abc import Iterable, Sequence
from pathlib import Path

import numpy as np
import pytest
from PIL import Image

REAL = Path(__file__).resolve().parents[1].parent / "shared" / "data" / "real"
#: 49 consecutive frames of the 7-Scenes kitchen, frame-000151 to frame-000199.
KITCHEN_SEQ = REAL / "7scenes_redkitchen_seq"
KITCHEN_INTRINSICS = "585,585,320,240"

#: The tiny synthetic frames: 40 x 30 px, with intrinsics that fit them.
WIDTH, HEIGHT = 40, 30
INTRINSICS = "30,30,20,15"


def require_kitchen() -> Path:
    """The real kitchen sequence's folder, or skip the test saying what is missing."""
    if not KITCHEN_SEQ.is_dir() or not any(KITCHEN_SEQ.glob("frame-*.depth.png")):
        pytest.skip(f"the real 7-Scenes kitchen sequence is not here ({KITCHEN_SEQ}; it comes "
                    "with ../shared/data/real)")
    return KITCHEN_SEQ


def pose(angle_deg: float = 0.0, shift: Sequence[float] = (0.0, 0.0, 0.0)) -> np.ndarray:
    """A camera-to-world pose: a turn about world y by ``angle_deg``, then ``shift`` (m)."""
    a = math.radians(angle_deg)
    out = np.eye(4)
    out[:3, :3] = [[math.cos(a), 0.0, math.sin(a)], [0.0, 1.0, 0.0],
                   [-math.sin(a), 0.0, math.cos(a)]]
    out[:3, 3] = shift
    return out


def depth_raw(value: float, scale: float = 1000.0, seed: int = 0) -> np.ndarray:
    """(HEIGHT, WIDTH) uint16 raw depth near ``value`` m, a ramp plus a hole."""
    ramp = value + 0.01 * np.arange(WIDTH)[None, :] + 0.005 * np.arange(HEIGHT)[:, None]
    raw = np.round(ramp * scale).astype(np.uint16)
    raw[0, 0] = 0  # no return
    return raw


def png(raw: np.ndarray) -> bytes:
    buffer = io.BytesIO()
    Image.fromarray(raw).save(buffer, format="PNG")
    return buffer.getvalue()


def pose_text(matrix: np.ndarray) -> str:
    """A 7-Scenes pose file: four rows of tab-separated numbers, CRLF, as the dataset's."""
    return "".join("\t".join(f"{v: .7e}" for v in row) + "\t\r\n" for row in matrix)


def write_seven_scenes(folder: Path, numbers: Iterable[int] = (1, 2, 10),
                       poses: dict[int, str] | None = None) -> Path:
    """A 7-Scenes folder: frame-NNNNNN.depth.png (mm) and .pose.txt per number, plus colour
    images to ignore. ``poses`` replaces a frame's pose file text."""
    folder.mkdir(parents=True, exist_ok=True)
    for i, number in enumerate(numbers):
        stem = folder / f"frame-{number:06d}"
        Path(f"{stem}.depth.png").write_bytes(png(depth_raw(1.0 + 0.1 * number)))
        Path(f"{stem}.color.png").write_bytes(b"not read")
        text = (poses or {}).get(number, pose_text(pose(10.0 * i, (0.1 * i, 0.0, 0.0))))
        Path(f"{stem}.pose.txt").write_text(text, newline="")
    return folder


def quaternion_of_y_turn(angle_deg: float) -> tuple[float, float, float, float]:
    """(qx, qy, qz, qw) of a turn about y, as TUM writes them."""
    half = math.radians(angle_deg) / 2
    return (0.0, math.sin(half), 0.0, math.cos(half))


def write_tum(folder: Path, depth_times: Sequence[float] = (1.0, 1.1, 1.2),
              pose_times: Sequence[float] = (0.99, 1.09, 1.21),
              truth_lines: dict[int, str] | None = None, scale: float = 5000.0) -> Path:
    """A TUM RGB-D folder: depth/<t>.png (x ``scale``), depth.txt and groundtruth.txt.

    Pose ``k`` is a turn of 10 k degrees about y and a shift of 0.1 k m along x;
    ``truth_lines`` replaces line ``k``'s text (without its timestamp).
    """
    (folder / "depth").mkdir(parents=True, exist_ok=True)
    lines = ["# depth maps", "# file: 'tiny.bag'", "# timestamp filename"]
    for k, t in enumerate(depth_times):
        name = f"depth/{t:.6f}.png"
        (folder / name).write_bytes(png(depth_raw(1.5 + 0.1 * k, scale)))
        lines.append(f"{t:.6f} {name}")
    (folder / "depth.txt").write_text("\n".join(lines) + "\n")
    truth = ["# ground truth trajectory", "# timestamp tx ty tz qx qy qz qw"]
    for k, t in enumerate(pose_times):
        qx, qy, qz, qw = quaternion_of_y_turn(10.0 * k)
        values = (truth_lines or {}).get(k, f"{0.1 * k:.4f} 0.0000 0.0000 {qx:.4f} {qy:.4f} "
                                            f"{qz:.4f} {qw:.4f}")
        truth.append(f"{t:.4f} {values}")
    (folder / "groundtruth.txt").write_text("\n".join(truth) + "\n")
    (folder / "rgb.txt").write_text("# not read\n")
    return folder


def zip_folder(folder: Path, top: str | None = None, *,
               files: Iterable[Path] | None = None) -> bytes:
    """The zip of ``folder``'s files (or of ``files``), at the root or under ``top/``."""
    buffer = io.BytesIO()
    with zipfile.ZipFile(buffer, "w", zipfile.ZIP_DEFLATED) as archive:
        chosen = sorted(files) if files is not None else sorted(
            p for p in folder.rglob("*") if p.is_file())
        for path in chosen:
            name = path.relative_to(folder).as_posix() if files is None else path.name
            archive.write(path, f"{top}/{name}" if top else name)
    return buffer.getvalue()


def kitchen_files(count: int, step: int = 1) -> list[Path]:
    """The depth and pose files of ``count`` kitchen frames, every ``step``-th from the first."""
    folder = require_kitchen()
    depth = sorted(folder.glob("frame-*.depth.png"))[::step][:count]
    return [p for d in depth for p in (d, d.with_name(d.name.replace(".depth.png",
                                                                       ".pose.txt")))]


def link_kitchen(target: Path, count: int, step: int = 1) -> Path:
    """A folder of symbolic links to ``count`` kitchen frames (nothing copied)."""
    target.mkdir(parents=True, exist_ok=True)
    for path in kitchen_files(count, step):
        (target / path.name).symlink_to(path)
    return target


def kitchen_zip(count: int, step: int = 1, top: str | None = None) -> bytes:
    """The zip, in memory, of ``count`` kitchen frames."""
    return zip_folder(require_kitchen(), top, files=kitchen_files(count, step))
