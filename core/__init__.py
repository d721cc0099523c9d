"""The Manhattan core: frames, structure and labels from depth maps and point clouds.

Pure numpy/scipy. This package imports nothing from ``exporters`` or
``service`` (a test holds it to that).
"""

from core.camera import CAMERA_PRESETS, Intrinsics, get_camera_preset
from core.errors import (
    InputTooLarge,
    InvalidInput,
    ReconError,
    ReconstructionFailed,
    UnknownExporter,
    UnsupportedFormat,
)
from core.inputs import DepthFrame, InputData, PointCloud
from core.params import Parameters
from core.scene import Reconstruction, Scene

__all__ = [
    "CAMERA_PRESETS",
    "DepthFrame",
    "InputData",
    "InputTooLarge",
    "Intrinsics",
    "InvalidInput",
    "Parameters",
    "PointCloud",
    "ReconError",
    "Reconstruction",
    "ReconstructionFailed",
    "Scene",
    "UnknownExporter",
    "UnsupportedFormat",
    "get_camera_preset",
]
