"""What a request says, parsed once: the upload's form and an export's query.

- :func:`parse_upload_form` turns the form fields of ``POST /v1/reconstructions``
  (reading options, ``gravity``, core parameters, or one JSON ``params``
  part) into the job request a worker runs. Names, types and bounds are the
  command line's: intrinsics and cameras from ``core.camera``, parameters
  from ``core.params``.
- :class:`ExportQuery` is the query of ``GET .../exports/{format}``, one
  Pydantic model whose choices, defaults and bounds come from
  ``core.options``, the same table the command line's ``--frame``,
  ``--include``, ``--detail`` and ``--wall-thickness`` use.
"""

from __future__ import annotations

import json
import math
from typing import Any

from pydantic import BaseModel, Field

from manhattan_mesh.core.camera import Intrinsics, get_camera_preset
from manhattan_mesh.core.errors import InvalidInput
from manhattan_mesh.core.inputs import parse_vector3, up_vector
from manhattan_mesh.core.options import (
    DEFAULT_MAP_RESOLUTION,
    DEFAULT_ROBOT_MAX_HEIGHT,
    DEFAULT_ROBOT_MIN_HEIGHT,
    DEFAULT_THICKNESS,
    MAX_MAP_RESOLUTION,
    MAX_ROBOT_HEIGHT,
    MAX_THICKNESS,
    MIN_MAP_RESOLUTION,
    MIN_THICKNESS,
    Detail,
    Frame,
    Include,
)
from manhattan_mesh.core.params import Parameters
from manhattan_mesh.exporters.base import ExportOptions

#: Form fields that are reading options (the rest of the form is core parameters).
READ_FIELDS = ("input_format", "intrinsics", "camera", "depth_scale", "depth_encoding")
#: Largest non-file form part, bytes (a params JSON, a number).
MAX_FIELD_BYTES = 64 * 1024
#: Most non-file form parts.
MAX_FIELDS = 200


def _text(value: Any) -> str:
    """A reading option as text; a JSON list (``[fx, fy, cx, cy]``) joined with commas."""
    if isinstance(value, list):
        return ",".join(str(v) for v in value)
    return str(value)


def _vector3(text: str, what: str) -> list[float]:
    values = parse_vector3(text, what)  # the command line's parser, the same message
    up_vector(values, what)  # checked now, as the pipeline would: a 422, not a failed job
    return list(values)


def _depth_scale(value: Any) -> float:
    try:
        if isinstance(value, bool):
            raise TypeError("a boolean is not a depth scale")
        scale = float(value)
    except (TypeError, ValueError) as exc:
        raise InvalidInput(f"depth_scale must be a positive number, got {value!r}") from exc
    if not math.isfinite(scale) or scale <= 0:
        raise InvalidInput(f"depth_scale must be a positive number, got {scale!r}")
    return scale


def parse_upload_form(fields: dict[str, str]) -> dict[str, Any]:
    """Form fields (and the ``params`` JSON part) as a validated job request.

    Returns ``{"read": {reading options}, "params": {non-default parameters},
    "gravity": [x, y, z]?}``. Raises InvalidInput (422) with what was
    expected and what came.
    """
    merged: dict[str, Any] = {}
    if "params" in fields:
        try:
            document = json.loads(fields["params"])
        except json.JSONDecodeError as exc:
            raise InvalidInput(f"params must be a JSON object, got invalid JSON: {exc}") from exc
        except RecursionError:
            raise InvalidInput(
                "params must be a JSON object of parameter names and values, got JSON nested "
                "too deeply to read") from None
        if not isinstance(document, dict):
            raise InvalidInput(f"params must be a JSON object, got {type(document).__name__}")
        merged.update(document)
    merged.update({k: v for k, v in fields.items() if k != "params"})
    read: dict[str, Any] = {}
    for name in READ_FIELDS:
        if merged.get(name) not in (None, ""):
            read[name] = merged.pop(name)
        else:
            merged.pop(name, None)
    # A JSON ``params`` part may hold any JSON value: the readers take text.
    for name in ("input_format", "intrinsics", "camera", "depth_encoding"):
        if name in read:
            read[name] = _text(read[name])
    if "intrinsics" in read:
        Intrinsics.parse(read["intrinsics"])  # checked now: a 422, not a failed job
    if "camera" in read:
        read["camera"] = get_camera_preset(read["camera"]).name
    if "depth_scale" in read:
        read["depth_scale"] = _depth_scale(read["depth_scale"])
    gravity = merged.pop("gravity", None)
    if isinstance(gravity, list):
        gravity = ",".join(str(v) for v in gravity)
    request: dict[str, Any] = {"read": read}
    if gravity not in (None, ""):
        request["gravity"] = _vector3(str(gravity), "gravity")
    params = Parameters.from_mapping(merged)
    request["params"] = {k: v for k, v in params.to_dict().items()
                         if v != getattr(Parameters(), k) or k in merged}
    return request


class ExportQuery(BaseModel):
    """The query of an export: what to export, in which frame (``ExportOptions``)."""

    frame: Frame | None = Field(
        None, description="input (overlays the upload), aligned (z up), or world (the frame of "
        "a posed sequence's poses, which is its input frame); default: world for a sequence, "
        "input otherwise")
    include: Include = Field("both", description="structure, objects or both")
    detail: Detail = Field("cuboids", description="objects as cuboids or as detail meshes")
    mtl: bool = Field(True, description="obj: zip the OBJ with its MTL")
    wall_thickness: float = Field(
        DEFAULT_THICKNESS, ge=MIN_THICKNESS, le=MAX_THICKNESS, allow_inf_nan=False,
        description="Thickness of wall solids and floor and ceiling slabs, m")
    physics: bool = Field(True, description="usda, usdc, usdz: collision shapes on the "
                          "solids and a physics scene (false: leave physics out)")
    map_resolution: float = Field(
        DEFAULT_MAP_RESOLUTION, ge=MIN_MAP_RESOLUTION, le=MAX_MAP_RESOLUTION,
        allow_inf_nan=False, description="nav2, rosbag: occupancy map cell size, m")
    robot_min_height: float = Field(
        DEFAULT_ROBOT_MIN_HEIGHT, ge=0, le=MAX_ROBOT_HEIGHT, allow_inf_nan=False,
        description="nav2, rosbag: bottom of the robot's height band above the floor, m")
    robot_max_height: float = Field(
        DEFAULT_ROBOT_MAX_HEIGHT, ge=0, le=MAX_ROBOT_HEIGHT, allow_inf_nan=False,
        description="nav2, rosbag: top of the robot's height band above the floor, m "
        "(above robot_min_height)")

    def options(self, default_frame: Frame = "input") -> ExportOptions:
        """The export options; ``default_frame`` when the query names no frame (``world``
        for a posed sequence's job, so that both spellings share one cached export)."""
        values = self.model_dump()
        values["frame"] = self.frame or default_frame
        return ExportOptions(**values)
