"""The Manhattan core: frames, structure and labels from depth maps and point clouds.

Pure numpy/scipy. This package imports nothing from ``exporters`` or
``service`` (a test holds it to that).

The names below are loaded on first use (PEP 562, as SciPy's SPEC 1 lazy
loading does), so ``import manhattan_mesh.core.errors`` or
``manhattan_mesh.core.params`` costs no numpy: the command line answers
``--version`` and ``--help`` without it.
"""

from __future__ import annotations

import importlib
from typing import TYPE_CHECKING, Any

if TYPE_CHECKING:
    from manhattan_mesh.core.camera import CAMERA_PRESETS, Intrinsics, get_camera_preset
    from manhattan_mesh.core.errors import (
        InputTooLarge,
        InvalidInput,
        ReconError,
        ReconstructionFailed,
        UnknownExporter,
        UnsupportedFormat,
    )
    from manhattan_mesh.core.inputs import DepthFrame, InputData, PointCloud
    from manhattan_mesh.core.params import Parameters
    from manhattan_mesh.core.scene import Reconstruction, Scene

#: Public name -> the module that defines it.
_LAZY: dict[str, str] = {
    "CAMERA_PRESETS": "manhattan_mesh.core.camera",
    "Intrinsics": "manhattan_mesh.core.camera",
    "get_camera_preset": "manhattan_mesh.core.camera",
    "InputTooLarge": "manhattan_mesh.core.errors",
    "InvalidInput": "manhattan_mesh.core.errors",
    "ReconError": "manhattan_mesh.core.errors",
    "ReconstructionFailed": "manhattan_mesh.core.errors",
    "UnknownExporter": "manhattan_mesh.core.errors",
    "UnsupportedFormat": "manhattan_mesh.core.errors",
    "DepthFrame": "manhattan_mesh.core.inputs",
    "InputData": "manhattan_mesh.core.inputs",
    "PointCloud": "manhattan_mesh.core.inputs",
    "Parameters": "manhattan_mesh.core.params",
    "Reconstruction": "manhattan_mesh.core.scene",
    "Scene": "manhattan_mesh.core.scene",
}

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


def __getattr__(name: str) -> Any:
    module = _LAZY.get(name)
    if module is None:
        raise AttributeError(f"module 'manhattan_mesh.core' has no attribute {name!r}")
    value = getattr(importlib.import_module(module), name)
    globals()[name] = value  # once loaded, an ordinary attribute
    return value


def __dir__() -> list[str]:
    return sorted({*globals(), *_LAZY})
