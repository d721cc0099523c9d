"""Posed depth sequences: depth frames, each with the camera's pose in a world frame.

A SLAM system or a recording (7-Scenes, TUM RGB-D) gives, per frame, the
rigid transform ``world_from_camera`` (4x4, row-major): ``p_world =
R @ p_camera + t`` with ``R = world_from_camera[:3, :3]`` and ``t =
world_from_camera[:3, 3]``, metres. The camera frame is the contract's depth
input frame (x right, y down, z forward). The *world* frame is the poses'
own; a sequence's scene is reconstructed in it (its input frame).

Frames are read lazily (:class:`FrameRef`), so a long sequence is never in
memory at once.
"""

from __future__ import annotations

import math
from collections.abc import Callable, Iterator, Sequence
from dataclasses import dataclass, field
from typing import Literal

import numpy as np
from numpy.typing import NDArray

from manhattan_mesh.core.errors import InvalidInput
from manhattan_mesh.core.inputs import DepthFrame

#: A pose's rotation block may differ from a rotation by this much
#: (``max |R^T R - I|``): text files print 7-8 digits.
POSE_ORTHONORMAL_TOLERANCE = 1e-3
#: Its determinant within this of +1.
POSE_DET_TOLERANCE = 1e-3
#: Translations beyond this are not a room's (m): a pose in millimetres.
MAX_POSE_TRANSLATION_M = 1000.0

Layout = Literal["7scenes", "tum", "frames"]


def check_pose(matrix: object, frame: str) -> NDArray[np.float64]:
    """A camera-to-world pose as a validated (4, 4) float64 rigid transform.

    Parameters
    ----------
    matrix : array-like of 16 numbers (row-major) or (4, 4)
    frame : str
        The frame the pose belongs to, named in every error.

    Raises
    ------
    InvalidInput
        Not 16 finite numbers; a last row other than ``0 0 0 1``; a rotation
        block that is not orthonormal with determinant +1 (a scaled, sheared
        or mirrored matrix); a translation beyond ``MAX_POSE_TRANSLATION_M``.
    """
    try:
        pose = np.asarray(matrix, dtype=np.float64)
    except (TypeError, ValueError) as exc:
        raise InvalidInput(f"pose of {frame}: expected 16 numbers, got {matrix!r:.80}") from exc
    if pose.size != 16:
        raise InvalidInput(
            f"pose of {frame}: expected a 4x4 matrix (16 numbers, row-major), got {pose.size}"
        )
    pose = pose.reshape(4, 4)
    if not np.isfinite(pose).all():
        raise InvalidInput(f"pose of {frame}: has NaN or infinite values; expected a rigid "
                           "transform (camera to world, metres)")
    if not np.allclose(pose[3], (0.0, 0.0, 0.0, 1.0), atol=1e-6):
        raise InvalidInput(f"pose of {frame}: last row is {pose[3].tolist()}, expected "
                           "[0, 0, 0, 1] (a rigid transform)")
    r = pose[:3, :3]
    error = float(np.abs(r.T @ r - np.eye(3)).max())
    det = float(np.linalg.det(r))
    if error > POSE_ORTHONORMAL_TOLERANCE or abs(det - 1.0) > POSE_DET_TOLERANCE:
        raise InvalidInput(
            f"pose of {frame}: the rotation block is not a rotation (max |R^T R - I| = "
            f"{error:.2g}, det = {det:.4g}); expected a rigid camera-to-world transform"
        )
    shift = float(np.abs(pose[:3, 3]).max())
    if shift > MAX_POSE_TRANSLATION_M:
        raise InvalidInput(
            f"pose of {frame}: translation {shift:g} m is not a room's; expected metres"
        )
    # Re-orthonormalised (SVD), so text rounding never scales the samples.
    u, _, vt = np.linalg.svd(r)
    out = pose.copy()
    out[:3, :3] = u @ vt
    out.setflags(write=False)
    return out


@dataclass(frozen=True, slots=True)
class PosedFrame:
    """One depth frame and where its camera was.

    Parameters
    ----------
    name : str
        The frame's name in its sequence (``frame-000151``, a TUM timestamp),
        used for messages and for per-frame labels.
    depth : DepthFrame
        Depth in the camera frame.
    world_from_camera : (4, 4) float64
        Rigid camera-to-world transform (``check_pose``), metres.
    """

    name: str
    depth: DepthFrame
    world_from_camera: NDArray[np.float64]


@dataclass(frozen=True, slots=True)
class FrameRef:
    """A frame of a sequence, read when needed: its name, pose and a loader."""

    name: str
    world_from_camera: NDArray[np.float64]
    load: Callable[[], DepthFrame] = field(repr=False)

    def read(self) -> PosedFrame:
        return PosedFrame(self.name, self.load(), self.world_from_camera)


@dataclass(frozen=True, slots=True)
class DepthSequence:
    """A posed depth sequence, frames in order.

    Parameters
    ----------
    frames : sequence of FrameRef
    source : str
        What it was read from, for messages.
    layout : "7scenes", "tum" or "frames"
        The layout it was read in ("frames": built in memory).
    """

    frames: Sequence[FrameRef]
    source: str = "<frames>"
    layout: Layout = "frames"
    kind: str = field(default="sequence", init=False)

    def __post_init__(self) -> None:
        if len(self.frames) == 0:
            raise InvalidInput(f"sequence {self.source} has no frame")
        names = [f.name for f in self.frames]
        if len(set(names)) != len(names):
            raise InvalidInput(f"sequence {self.source}: frame names repeat")

    @classmethod
    def of(cls, frames: Sequence[PosedFrame], source: str = "<frames>") -> DepthSequence:
        """A sequence of frames already in memory."""
        refs = [FrameRef(f.name, check_pose(f.world_from_camera, f.name), _constant(f.depth))
                for f in frames]
        return cls(tuple(refs), source, "frames")

    def __iter__(self) -> Iterator[PosedFrame]:
        for ref in self.frames:
            yield ref.read()

    def __len__(self) -> int:
        return len(self.frames)


def _constant(depth: DepthFrame) -> Callable[[], DepthFrame]:
    def load() -> DepthFrame:
        return depth

    return load


def camera_up_world(world_from_camera: NDArray[np.float64]) -> NDArray[np.float64]:
    """The camera's up (its -y axis) in the world frame, unit (3,)."""
    up: NDArray[np.float64] = -np.asarray(world_from_camera, dtype=np.float64)[:3, 1]
    return up / max(float(np.linalg.norm(up)), 1e-12)


def rotation_angle_deg(r: NDArray[np.float64]) -> float:
    """The angle of a (3, 3) rotation, degrees."""
    c = (float(np.trace(r)) - 1.0) / 2.0
    return math.degrees(math.acos(max(-1.0, min(1.0, c))))


__all__ = [
    "DepthSequence",
    "FrameRef",
    "PosedFrame",
    "camera_up_world",
    "check_pose",
    "rotation_angle_deg",
]
