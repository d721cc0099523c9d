"""The Manhattan core: frames, structure and labels from depth maps and point clouds.

Pure numpy/scipy. This package imports nothing from ``exporters`` or
``service`` (a test holds it to that).

The names below are loaded on first use (PEP 562, as SciPy's SPEC 1 lazy
loading does), so ``import core.errors`` or ``core.params`` costs no numpy:
the command line answers ``--version`` and ``--help`` without it.
"""

from __future__ import annotations

import importlib
from typing import TYPE_CHECKING, Any

if TYPE_CHECKING:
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

#: Public name -> the module that defines it.
_LAZY: dict[str, str] = {
    "CAMERA_PRESETS": "core.camera",
    "Intrinsics": "core.camera",
    "get_camera_preset": "core.camera",
    "InputTooLarge": "core.errors",
    "InvalidInput": "core.errors",
    "ReconError": "core.errors",
    "ReconstructionFailed": "core.errors",
    "UnknownExporter": "core.errors",
    "UnsupportedFormat": "core.errors",
    "DepthFrame": "core.inputs",
    "InputData": "core.inputs",
    "PointCloud": "core.inputs",
    "Parameters": "core.params",
    "Reconstruction": "core.scene",
    "Scene": "core.scene",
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
        raise AttributeError(f"module 'core' has no attribute {name!r}")
    value = getattr(importlib.import_module(module), name)
    globals()[name] = value  # once loaded, an ordinary attribute
    return value


def __dir__() -> list[str]:
    return sorted({*globals(), *_LAZY})
