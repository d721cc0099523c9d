"""``scene.json``: the scene contract, version 1 (``shared/contract/scene-v1.md``).

The contract is published as a JSON Schema (draft 2020-12), packaged as
``core/schema/scene-v1.schema.json``; :func:`load_schema` reads it and
:func:`validate_scene_dict` checks a document against it.

Floats are rounded to a fixed precision before they are written, so the same
scene always gives the same bytes: lengths, fractions and confidences to
``1e-6`` (a micrometre is far below any sensor's noise), rotation entries and
the gravity hint to ``1e-9``, timings to ``1e-3`` ms. Unit vectors (the
runner-up up, oblique wall normals) are rotation-like: ``1e-9``; areas
(``rooms[].area``) and angles (``oblique_walls[].angle_deg``) ``1e-6``, computed
from the rounded polygon and normal. A scene whose values are already at that
precision round-trips exactly: ``scene_from_dict(scene_to_dict(s)) == s``; any
other scene round-trips to the same bytes (``scene_to_dict`` is idempotent
through ``scene_from_dict``). The one value not rounded on its own: when
rounding would move an oblique wall's endpoint more than 1e-6 m off its
plane, the plane written is the one through the rounded endpoints (same
side), so every document written reads back.

Fields added to version 1 after its first release (``frame.up_confidence``,
``frame.up_runner_up``, ``floor.observed``, ``floor.inferred_from``,
``ceiling.observed_fraction``, ``oblique_walls``, ``rooms``, and the objects'
``faces``, ``supported_by`` and ``shape``) are always written but not
required on reading: a document without them loads with the defaults of
:mod:`core.scene`. Two are written only for a map fused from a posed
sequence: ``input.sequence`` (its frames, layout and frame names) and
``frame.aligned_from_world`` (the rotation from the poses' world frame to
the aligned frame: ``frame.rotation`` again, the world frame being the
sequence's input frame, named for readers who look for it); every other
scene's bytes stay as they were.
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

from manhattan_mesh.core.errors import InvalidInput
from manhattan_mesh.core.scene import (
    GEOMETRY_TOLERANCE,
    SCHEMA_VERSION,
    Ceiling,
    Cuboid,
    Floor,
    InputInfo,
    ManhattanFrame,
    ObliqueWall,
    RoomOutline,
    Scene,
    SequenceInfo,
    Wall,
    polygon_area,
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


def _on_plane(normal: Sequence[float], offset: float, point: Sequence[float]) -> bool:
    """``point`` lies on ``normal . (x, y) == offset`` within the scene's tolerance."""
    return abs(normal[0] * point[0] + normal[1] * point[1] - offset) <= GEOMETRY_TOLERANCE


def _oblique_wall_dict(wall: ObliqueWall) -> dict[str, Any]:
    """An oblique wall's object, its endpoints on its plane after rounding (module docstring)."""
    normal = [_num(v, ROTATION_DECIMALS) for v in wall.normal]
    start = [_num(v) for v in wall.start]
    end = [_num(v) for v in wall.end]
    offset = _num(wall.offset)
    if not (_on_plane(normal, offset, start) and _on_plane(normal, offset, end)):
        # Rounding each value on its own can move an endpoint ~1.2e-6 m off the plane:
        # take the plane through the rounded endpoints, facing the same side.
        dx, dy = end[0] - start[0], end[1] - start[1]
        length = math.hypot(dx, dy)
        nx, ny = -dy / length, dx / length
        if nx * wall.normal[0] + ny * wall.normal[1] < 0:
            nx, ny = -nx, -ny
        normal = [_num(nx, ROTATION_DECIMALS), _num(ny, ROTATION_DECIMALS)]
        offset = _num(normal[0] * 0.5 * (start[0] + end[0]) + normal[1] * 0.5 * (start[1] + end[1]))
    a, b = sorted((abs(normal[0]), abs(normal[1])))
    return {
        "id": wall.id,
        "normal": normal,
        "offset": offset,
        "start": start,
        "end": end,
        "bottom": _num(wall.bottom),
        "top": _num(wall.top),
        "angle_deg": _num(math.degrees(math.atan2(a, b))),
        "observed_fraction": _num(wall.observed_fraction),
        "residual": _optional_num(wall.residual),
    }


def _room_dict(room: RoomOutline) -> dict[str, Any]:
    polygon = [[_num(x), _num(y)] for x, y in room.polygon]
    return {
        "id": room.id,
        "polygon": polygon,
        # From the rounded polygon, so that writing again gives the same bytes.
        "area": _num(polygon_area(tuple((x, y) for x, y in polygon))),
        "walls": [str(w) for w in room.walls],
        "neighbours": [str(r) for r in room.neighbours],
    }


def _sequence_dict(sequence: SequenceInfo) -> dict[str, Any]:
    return {"frames": int(sequence.frames), "layout": str(sequence.layout),
            "names": [str(n) for n in sequence.names]}


def _sequence_from(d: Mapping[str, Any] | None) -> SequenceInfo | None:
    if d is None:
        return None
    return SequenceInfo(frames=int(d["frames"]), layout=str(d["layout"]),
                        names=tuple(str(n) for n in d["names"]))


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
    rotation = [[_num(x, ROTATION_DECIMALS) for x in row] for row in frame.aligned_from_input]
    return {
        "schema_version": scene.schema_version,
        "units": scene.units,
        "input": {
            "kind": info.kind,
            "points_in": int(info.points_in),
            "points_used": int(info.points_used),
            "image_size": None if info.image_size is None else [int(n) for n in info.image_size],
            "source": info.source,
            **({} if info.sequence is None else {"sequence": _sequence_dict(info.sequence)}),
        },
        "frame": {
            "rotation": rotation,
            "confidence": _num(frame.confidence),
            "validated": bool(frame.validated),
            "downsample_step": _num(frame.downsample_step),
            "downsample_unit": frame.downsample_unit,
            "up_source": frame.up_source,
            "up_confidence": _num(frame.up_confidence),
            "up_runner_up": None
            if frame.up_runner_up is None or frame.up_runner_up_confidence is None
            else {
                "up": [_num(v, ROTATION_DECIMALS) for v in frame.up_runner_up],
                "confidence": _num(frame.up_runner_up_confidence),
            },
            # A sequence's input frame is the world frame of its poses.
            **({} if info.sequence is None else {"aligned_from_world": rotation}),
        },
        "floor": {
            "id": scene.floor.id,
            "height": _num(scene.floor.height),
            "observed_fraction": _num(scene.floor.observed_fraction),
            "residual": _num(scene.floor.residual),
            "observed": bool(scene.floor.observed),
            "inferred_from": scene.floor.inferred_from,
        },
        "ceiling": None
        if ceiling is None
        else {
            "id": ceiling.id,
            "height": _num(ceiling.height),
            "observed": bool(ceiling.observed),
            "residual": _optional_num(ceiling.residual),
            "observed_fraction": _num(ceiling.observed_fraction),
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
        "oblique_walls": [_oblique_wall_dict(wall) for wall in scene.oblique_walls],
        "footprint": [[_num(x), _num(y)] for x, y in scene.footprint],
        "rooms": [_room_dict(room) for room in scene.rooms],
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


def _vec2(values: Sequence[float]) -> tuple[float, float]:
    x, y = (float(v) for v in values)
    return (x, y)


def _optional_float(value: Any) -> float | None:
    return None if value is None else float(value)


def _frame_from(fr: Mapping[str, Any]) -> ManhattanFrame:
    rotation = tuple(_vec3(row) for row in fr["rotation"])
    runner_up = fr.get("up_runner_up")
    return ManhattanFrame(
        aligned_from_input=(rotation[0], rotation[1], rotation[2]),
        confidence=float(fr["confidence"]),
        validated=bool(fr["validated"]),
        downsample_step=float(fr["downsample_step"]),
        downsample_unit=fr["downsample_unit"],
        up_source=fr["up_source"],
        up_confidence=float(fr.get("up_confidence", 1.0)),
        up_runner_up=None if runner_up is None else _vec3(runner_up["up"]),
        up_runner_up_confidence=None if runner_up is None else float(runner_up["confidence"]),
    )


def _floor_from(fl: Mapping[str, Any]) -> Floor:
    return Floor(
        id=str(fl["id"]),
        height=float(fl["height"]),
        observed_fraction=float(fl["observed_fraction"]),
        residual=float(fl["residual"]),
        observed=bool(fl.get("observed", True)),
        inferred_from=fl.get("inferred_from"),
    )


def _ceiling_from(ce: Mapping[str, Any] | None) -> Ceiling | None:
    if ce is None:
        return None
    return Ceiling(
        id=str(ce["id"]),
        height=float(ce["height"]),
        observed=bool(ce["observed"]),
        residual=_optional_float(ce["residual"]),
        observed_fraction=float(ce.get("observed_fraction", 0.0)),
    )


def _wall_from(w: Mapping[str, Any]) -> Wall:
    return Wall(
        id=str(w["id"]),
        axis=w["axis"],
        offset=float(w["offset"]),
        inward=int(w["inward"]),
        start=float(w["start"]),
        end=float(w["end"]),
        observed_fraction=float(w["observed_fraction"]),
        residual=_optional_float(w["residual"]),
    )


def _oblique_wall_from(w: Mapping[str, Any]) -> ObliqueWall:
    """An oblique wall; ``angle_deg`` is derived from the normal, so it is not read."""
    return ObliqueWall(
        id=str(w["id"]),
        normal=_vec2(w["normal"]),
        offset=float(w["offset"]),
        start=_vec2(w["start"]),
        end=_vec2(w["end"]),
        bottom=float(w["bottom"]),
        top=float(w["top"]),
        observed_fraction=float(w["observed_fraction"]),
        residual=_optional_float(w["residual"]),
    )


def _room_from(r: Mapping[str, Any]) -> RoomOutline:
    """A room; ``area`` is derived from the polygon, so it is not read."""
    return RoomOutline(
        id=str(r["id"]),
        polygon=tuple(_vec2(p) for p in r["polygon"]),
        walls=tuple(str(w) for w in r["walls"]),
        neighbours=tuple(str(n) for n in r["neighbours"]),
    )


def _cuboid_from(o: Mapping[str, Any]) -> Cuboid:
    return Cuboid(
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


def scene_from_dict(document: Mapping[str, Any]) -> Scene:
    """Read a ``scene.json`` document back into a :class:`Scene`.

    The document is validated first (:func:`validate_scene_dict`); unknown
    extra fields are ignored, as the contract allows fields to be added, and
    fields added to version 1 later (see the module docstring) take their
    defaults when absent, so older documents load.

    Raises
    ------
    InvalidInput
        When the document does not match the contract.
    """
    validate_scene_dict(document)
    d = document
    info = d["input"]
    return Scene(
        input=InputInfo(
            kind=info["kind"],
            points_in=int(info["points_in"]),
            points_used=int(info["points_used"]),
            image_size=None
            if info["image_size"] is None
            else (int(info["image_size"][0]), int(info["image_size"][1])),
            source=str(info["source"]),
            sequence=_sequence_from(info.get("sequence")),
        ),
        frame=_frame_from(d["frame"]),
        floor=_floor_from(d["floor"]),
        ceiling=_ceiling_from(d["ceiling"]),
        walls=tuple(_wall_from(w) for w in d["walls"]),
        oblique_walls=tuple(_oblique_wall_from(w) for w in d.get("oblique_walls", ())),
        footprint=tuple((float(x), float(y)) for x, y in d["footprint"]),
        rooms=tuple(_room_from(r) for r in d.get("rooms", ())),
        objects=tuple(_cuboid_from(o) for o in d["objects"]),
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
    package = resources.files("manhattan_mesh.core")
    return package.joinpath(SCHEMA_RESOURCE).read_text(encoding="utf-8")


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
    ``end > start``, the footprint is rectilinear and counter-clockwise; the
    frame's runner-up up is a unit vector, an unobserved floor says what it
    was inferred from (and only then), oblique walls have unit normals and
    their endpoints on their planes, rooms have contract polygons, unique ids
    that are no element's, walls that exist and neighbours that list them back.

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

    def built(path: str, read: Any, value: Any) -> None:
        """``read(value)`` builds the core value, or the document fails at ``path``."""
        try:
            read(value)
        except InvalidInput as exc:
            fail(path, str(exc))

    oblique_walls = d.get("oblique_walls", [])
    rooms = d.get("rooms", [])
    ids: dict[str, str] = {}
    elements = [("/floor", d["floor"])]
    if d["ceiling"] is not None:
        elements.append(("/ceiling", d["ceiling"]))
    elements += [(f"/walls/{i}", w) for i, w in enumerate(d["walls"])]
    elements += [(f"/oblique_walls/{i}", w) for i, w in enumerate(oblique_walls)]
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
    built("/frame", _frame_from, d["frame"])
    built("/floor", _floor_from, d["floor"])
    built("/ceiling", _ceiling_from, d["ceiling"])
    for i, wall in enumerate(oblique_walls):
        built(f"/oblique_walls/{i}", _oblique_wall_from, wall)

    wall_ids = {w["id"] for w in d["walls"]} | {w["id"] for w in oblique_walls}
    room_at: dict[str, int] = {}
    for i, room in enumerate(rooms):
        built(f"/rooms/{i}", _room_from, room)
        if room["id"] in room_at:
            fail(f"/rooms/{i}/id", f"room id {room['id']!r} is already used at "
                                   f"/rooms/{room_at[room['id']]}")
        if room["id"] in ids:
            fail(f"/rooms/{i}/id", f"room id {room['id']!r} is the id of the element at "
                                   f"{ids[room['id']]}; rooms are not elements")
        room_at[room["id"]] = i
    for i, room in enumerate(rooms):
        for j, wall_id in enumerate(room["walls"]):
            if wall_id not in wall_ids:
                fail(f"/rooms/{i}/walls/{j}", f"expected the id of a wall or an oblique wall, "
                                              f"got {wall_id!r}")
        for j, other in enumerate(room["neighbours"]):
            if other not in room_at:
                fail(f"/rooms/{i}/neighbours/{j}", f"expected the id of a room, got {other!r}")
            if room["id"] not in rooms[room_at[other]]["neighbours"]:
                fail(f"/rooms/{i}/neighbours/{j}",
                     f"{other!r} does not list {room['id']!r} among its neighbours")

    for i, wall in enumerate(d["walls"]):
        if not wall["end"] > wall["start"]:
            fail(f"/walls/{i}", f"end ({wall['end']}) must exceed start ({wall['start']})")

    corners = np.asarray(d["footprint"], dtype=np.float64)
    following = np.roll(corners, -1, axis=0)
    for i, (a, b) in enumerate(zip(corners, following, strict=True)):
        if min(abs(b[0] - a[0]), abs(b[1] - a[1])) > _SEMANTIC_TOLERANCE:
            fail(f"/footprint/{i}", "footprint edges must be parallel to the aligned x or y axis")
    if polygon_area(tuple((float(x), float(y)) for x, y in corners)) <= 0:
        fail("/footprint", "footprint must be counter-clockwise with a positive area")


__all__ = [
    "SCHEMA_VERSION",
    "load_schema",
    "scene_from_dict",
    "scene_to_dict",
    "scene_to_json",
    "validate_scene_dict",
]
