"""``scene.json``: the scene contract, version 1 (``shared/contract/scene-v1.md``).

The contract is published as a JSON Schema (draft 2020-12), packaged as
``core/schema/scene-v1.schema.json``; :func:`load_schema` reads it and
:func:`validate_scene_dict` checks a document against it.

Floats are rounded to a fixed precision before they are written, so the same
scene always gives the same bytes: lengths, fractions and confidences to
``1e-6`` (a micrometre is far below any sensor's noise), rotation entries and
the gravity hint to ``1e-9``, timings to ``1e-3`` ms. A scene whose values are
already at that precision round-trips exactly:
``scene_from_dict(scene_to_dict(s)) == s``; any other scene round-trips to
the same bytes (``scene_to_dict`` is idempotent through ``scene_from_dict``).
"""

from __future__ import annotations

import json
import math
from collections.abc import Mapping, Sequence
from functools import lru_cache
from importlib import resources
from typing import Any

import jsonschema
import numpy as np

from core.errors import InvalidInput
from core.scene import (
    SCHEMA_VERSION,
    Ceiling,
    Cuboid,
    Floor,
    InputInfo,
    ManhattanFrame,
    Scene,
    Wall,
)

#: Decimal places of lengths (m), fractions and confidences: 1e-6.
LENGTH_DECIMALS = 6
#: Decimal places of rotation entries and unit vectors: 1e-9.
ROTATION_DECIMALS = 9
#: Decimal places of stage timings (ms): 1e-3 ms.
TIMING_DECIMALS = 3

#: Packaged file of the JSON Schema, relative to the ``core`` package.
SCHEMA_RESOURCE = "schema/scene-v1.schema.json"

#: Tolerance of the checks the schema cannot express (orthonormality, footprint edges).
_SEMANTIC_TOLERANCE = 1e-6


def _num(value: float, decimals: int = LENGTH_DECIMALS) -> float:
    """A finite float rounded to ``decimals`` places, with -0.0 written as 0.0."""
    number = float(value)
    if not math.isfinite(number):
        raise InvalidInput(f"scene.json values must be finite, got {value!r}")
    return round(number, decimals) + 0.0


def _optional_num(value: float | None, decimals: int = LENGTH_DECIMALS) -> float | None:
    return None if value is None else _num(value, decimals)


def _plain(value: Any) -> Any:
    """A JSON-ready copy of a parameter value (numpy scalars and tuples unwrapped)."""
    if isinstance(value, np.generic):
        return value.item()
    if isinstance(value, Mapping):
        return {str(k): _plain(v) for k, v in value.items()}
    if isinstance(value, tuple | list):
        return [_plain(v) for v in value]
    return value


def _frozen(value: Any) -> Any:
    """The inverse of :func:`_plain` for values read back: lists become tuples."""
    if isinstance(value, list):
        return tuple(_frozen(v) for v in value)
    return value


def scene_to_dict(scene: Scene) -> dict[str, Any]:
    """The contract's ``scene.json`` document for a scene.

    Parameters
    ----------
    scene : Scene
        Positions in the aligned frame, metres.

    Returns
    -------
    dict
        Keys in the contract's order; floats rounded to the contract precision
        (see the module docstring). Validates against :func:`load_schema`.
    """
    frame = scene.frame
    info = scene.input
    ceiling = scene.ceiling
    return {
        "schema_version": scene.schema_version,
        "units": scene.units,
        "input": {
            "kind": info.kind,
            "points_in": int(info.points_in),
            "points_used": int(info.points_used),
            "image_size": None if info.image_size is None else [int(n) for n in info.image_size],
            "source": info.source,
        },
        "frame": {
            "rotation": [
                [_num(x, ROTATION_DECIMALS) for x in row] for row in frame.aligned_from_input
            ],
            "confidence": _num(frame.confidence),
            "validated": bool(frame.validated),
            "downsample_step": _num(frame.downsample_step),
            "downsample_unit": frame.downsample_unit,
            "up_source": frame.up_source,
        },
        "floor": {
            "id": scene.floor.id,
            "height": _num(scene.floor.height),
            "observed_fraction": _num(scene.floor.observed_fraction),
            "residual": _num(scene.floor.residual),
        },
        "ceiling": None
        if ceiling is None
        else {
            "id": ceiling.id,
            "height": _num(ceiling.height),
            "observed": bool(ceiling.observed),
            "residual": _optional_num(ceiling.residual),
        },
        "walls": [
            {
                "id": wall.id,
                "axis": wall.axis,
                "offset": _num(wall.offset),
                "inward": int(wall.inward),
                "start": _num(wall.start),
                "end": _num(wall.end),
                "observed_fraction": _num(wall.observed_fraction),
                "residual": _optional_num(wall.residual),
            }
            for wall in scene.walls
        ],
        "footprint": [[_num(x), _num(y)] for x, y in scene.footprint],
        "objects": [
            {
                "id": cuboid.id,
                "label": cuboid.label,
                "center": [_num(c) for c in cuboid.center],
                "size": [_num(s) for s in cuboid.size],
                "observed_faces": int(cuboid.observed_faces),
                "confidence": _num(cuboid.confidence),
                "attached_to": cuboid.attached_to,
                "faces": {
                    "observed": list(cuboid.faces_observed),
                    "inferred": list(cuboid.faces_inferred),
                },
                "supported_by": cuboid.supported_by,
                "shape": cuboid.shape,
            }
            for cuboid in scene.objects
        ],
        "timings_ms": {str(name): _num(ms, TIMING_DECIMALS) for name, ms in scene.timings_ms},
        "warnings": [str(w) for w in scene.warnings],
        "parameters": {str(name): _plain(value) for name, value in scene.parameters},
        "gravity_hint": None
        if scene.gravity_hint is None
        else [_num(g, ROTATION_DECIMALS) for g in scene.gravity_hint],
    }


def _vec3(values: Sequence[float]) -> tuple[float, float, float]:
    x, y, z = (float(v) for v in values)
    return (x, y, z)


def scene_from_dict(document: Mapping[str, Any]) -> Scene:
    """Read a ``scene.json`` document back into a :class:`Scene`.

    The document is validated first (:func:`validate_scene_dict`); unknown
    extra fields are ignored, as the contract allows fields to be added.

    Raises
    ------
    InvalidInput
        When the document does not match the contract.
    """
    validate_scene_dict(document)
    d = document
    info, fr, fl, ce = d["input"], d["frame"], d["floor"], d["ceiling"]
    rotation = tuple(_vec3(row) for row in fr["rotation"])
    return Scene(
        input=InputInfo(
            kind=info["kind"],
            points_in=int(info["points_in"]),
            points_used=int(info["points_used"]),
            image_size=None
            if info["image_size"] is None
            else (int(info["image_size"][0]), int(info["image_size"][1])),
            source=str(info["source"]),
        ),
        frame=ManhattanFrame(
            aligned_from_input=(rotation[0], rotation[1], rotation[2]),
            confidence=float(fr["confidence"]),
            validated=bool(fr["validated"]),
            downsample_step=float(fr["downsample_step"]),
            downsample_unit=fr["downsample_unit"],
            up_source=fr["up_source"],
        ),
        floor=Floor(
            id=str(fl["id"]),
            height=float(fl["height"]),
            observed_fraction=float(fl["observed_fraction"]),
            residual=float(fl["residual"]),
        ),
        ceiling=None
        if ce is None
        else Ceiling(
            id=str(ce["id"]),
            height=float(ce["height"]),
            observed=bool(ce["observed"]),
            residual=None if ce["residual"] is None else float(ce["residual"]),
        ),
        walls=tuple(
            Wall(
                id=str(w["id"]),
                axis=w["axis"],
                offset=float(w["offset"]),
                inward=int(w["inward"]),
                start=float(w["start"]),
                end=float(w["end"]),
                observed_fraction=float(w["observed_fraction"]),
                residual=None if w["residual"] is None else float(w["residual"]),
            )
            for w in d["walls"]
        ),
        footprint=tuple((float(x), float(y)) for x, y in d["footprint"]),
        objects=tuple(
            Cuboid(
                id=str(o["id"]),
                label=str(o["label"]),
                center=_vec3(o["center"]),
                size=_vec3(o["size"]),
                observed_faces=int(o["observed_faces"]),
                confidence=float(o["confidence"]),
                attached_to=o["attached_to"],
                faces_observed=tuple(o.get("faces", {}).get("observed", ())),
                faces_inferred=tuple(o.get("faces", {}).get("inferred", ())),
                supported_by=o.get("supported_by"),
                shape=o.get("shape", "box"),
            )
            for o in d["objects"]
        ),
        timings_ms=tuple((str(k), float(v)) for k, v in d["timings_ms"].items()),
        warnings=tuple(str(w) for w in d["warnings"]),
        parameters=tuple((str(k), _frozen(v)) for k, v in d["parameters"].items()),
        gravity_hint=None if d["gravity_hint"] is None else _vec3(d["gravity_hint"]),
        schema_version=str(d["schema_version"]),
        units=str(d["units"]),
    )


def scene_to_json(scene: Scene) -> bytes:
    """``scene.json`` bytes: UTF-8, contract key order, indent 2, trailing newline.

    Deterministic: the same scene gives the same bytes. The document is
    validated against the contract's schema first, so no written scene breaks
    the contract silently.
    """
    document = scene_to_dict(scene)
    validate_scene_dict(document)
    try:
        text = json.dumps(document, indent=2, ensure_ascii=False, allow_nan=False)
    except (TypeError, ValueError) as exc:  # a parameter value JSON cannot hold
        raise InvalidInput(f"scene cannot be written as JSON: {exc}") from exc
    return (text + "\n").encode("utf-8")


@lru_cache(maxsize=1)
def _schema_text() -> str:
    return resources.files("core").joinpath(SCHEMA_RESOURCE).read_text(encoding="utf-8")


def load_schema() -> dict[str, Any]:
    """The contract's JSON Schema (draft 2020-12), a fresh copy on every call."""
    schema: dict[str, Any] = json.loads(_schema_text())
    return schema


@lru_cache(maxsize=1)
def _validator() -> Any:
    schema = load_schema()
    jsonschema.Draft202012Validator.check_schema(schema)
    return jsonschema.Draft202012Validator(schema)


def _pointer(path: Sequence[Any]) -> str:
    """A JSON Pointer (RFC 6901) for an error path; ``/`` is the document itself."""
    parts = (str(p).replace("~", "~0").replace("/", "~1") for p in path)
    return "/" + "/".join(parts)


def validate_scene_dict(document: Any) -> None:
    """Check a ``scene.json`` document against the contract.

    The JSON Schema first, then what a schema cannot say: element ids are
    unique, the rotation is proper (orthonormal, det +1), walls have
    ``end > start``, the footprint is rectilinear and counter-clockwise.

    Raises
    ------
    InvalidInput
        With the JSON Pointer of the offending value and what was wrong there,
        e.g. ``scene.json is not valid at /walls/0/inward: 0 is not one of [-1, 1]``.
    """
    validator = _validator()
    error = jsonschema.exceptions.best_match(validator.iter_errors(document))
    if error is not None:
        raise InvalidInput(
            f"scene.json is not valid at {_pointer(list(error.absolute_path))}: {error.message}"
        )
    _check_semantics(document)


def _check_semantics(d: Mapping[str, Any]) -> None:
    def fail(path: str, message: str) -> None:
        raise InvalidInput(f"scene.json is not valid at {path}: {message}")

    ids: dict[str, str] = {}
    elements = [("/floor", d["floor"])]
    if d["ceiling"] is not None:
        elements.append(("/ceiling", d["ceiling"]))
    elements += [(f"/walls/{i}", w) for i, w in enumerate(d["walls"])]
    elements += [(f"/objects/{i}", o) for i, o in enumerate(d["objects"])]
    for path, element in elements:
        if element["id"] in ids:
            fail(f"{path}/id", f"id {element['id']!r} is already used at {ids[element['id']]}")
        ids[element["id"]] = path

    rotation = np.asarray(d["frame"]["rotation"], dtype=np.float64)
    if not np.allclose(rotation @ rotation.T, np.eye(3), atol=_SEMANTIC_TOLERANCE):
        fail("/frame/rotation", "rotation is not orthonormal")
    if np.linalg.det(rotation) < 0:
        fail("/frame/rotation", "rotation has det -1 (a reflection); expected a proper rotation")

    for i, wall in enumerate(d["walls"]):
        if not wall["end"] > wall["start"]:
            fail(f"/walls/{i}", f"end ({wall['end']}) must exceed start ({wall['start']})")

    corners = np.asarray(d["footprint"], dtype=np.float64)
    following = np.roll(corners, -1, axis=0)
    for i, (a, b) in enumerate(zip(corners, following, strict=True)):
        if min(abs(b[0] - a[0]), abs(b[1] - a[1])) > _SEMANTIC_TOLERANCE:
            fail(f"/footprint/{i}", "footprint edges must be parallel to the aligned x or y axis")
    twice_area = float(np.sum(corners[:, 0] * following[:, 1] - following[:, 0] * corners[:, 1]))
    if twice_area <= 0:
        fail("/footprint", "footprint must be counter-clockwise with a positive area")


__all__ = [
    "SCHEMA_VERSION",
    "load_schema",
    "scene_from_dict",
    "scene_to_dict",
    "scene_to_json",
    "validate_scene_dict",
]
