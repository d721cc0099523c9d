"""scene.json: the dict, the bytes, the schema (shared/contract/scene-v1.md)."""

from __future__ import annotations

import copy
import dataclasses
import json
import math
from typing import Any

import jsonschema
import numpy as np
import pytest
from hypothesis import assume, given, settings
from hypothesis import strategies as st

from manhattan_mesh.core.contract import (
    load_schema,
    scene_from_dict,
    scene_to_dict,
    scene_to_json,
    validate_scene_dict,
)
from manhattan_mesh.core.errors import InvalidInput
from manhattan_mesh.core.scene import (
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
)
from tests.conftest import ALIGNED_FROM_CAMERA, HALF_SQRT2

SCENES = [
    "rectangle_scene", "l_shaped_scene", "open_top_scene", "oblique_scene", "two_room_scene",
    "no_walls_scene", "inferred_floor_scene",
]
#: Keys added to version 1 after its first release: written always, read when present.
ADDED_KEYS = {
    "": ("oblique_walls", "rooms"),
    "frame": ("up_confidence", "up_runner_up"),
    "floor": ("observed", "inferred_from"),
    "ceiling": ("observed_fraction",),
}


@pytest.fixture(params=SCENES)
def scene(request: pytest.FixtureRequest) -> Scene:
    value: Scene = request.getfixturevalue(request.param)
    return value


def test_schema_is_valid_draft_2020_12() -> None:
    schema = load_schema()
    jsonschema.Draft202012Validator.check_schema(schema)
    assert schema["$schema"] == "https://json-schema.org/draft/2020-12/schema"
    assert schema["$id"] and schema["title"] and schema["description"]
    assert schema["additionalProperties"] is True


def test_load_schema_returns_a_fresh_copy() -> None:
    load_schema()["title"] = "changed"
    assert load_schema()["title"] != "changed"


def test_scene_dict_validates(scene: Scene) -> None:
    document = scene_to_dict(scene)
    validate_scene_dict(document)
    jsonschema.validate(document, load_schema(), cls=jsonschema.Draft202012Validator)


def test_scene_dict_keys_follow_the_contract(rectangle_scene: Scene) -> None:
    document = scene_to_dict(rectangle_scene)
    assert list(document) == [
        "schema_version", "units", "input", "frame", "floor", "ceiling", "walls",
        "oblique_walls", "footprint", "rooms", "objects", "timings_ms", "warnings",
        "parameters", "gravity_hint",
    ]
    # Keys added later follow the existing keys of their object.
    assert list(document["frame"]) == [
        "rotation", "confidence", "validated", "downsample_step", "downsample_unit",
        "up_source", "up_confidence", "up_runner_up",
    ]
    assert list(document["floor"]) == [
        "id", "height", "observed_fraction", "residual", "observed", "inferred_from",
    ]
    assert list(document["ceiling"]) == ["id", "height", "observed", "residual",
                                         "observed_fraction"]
    assert document["schema_version"] == "1" and document["units"] == "m"
    assert document["input"] == {
        "kind": "depth", "points_in": 307_200, "points_used": 41_230,
        "image_size": [480, 640], "source": "frame.png",
    }
    assert document["frame"]["rotation"] == [[1, 0, 0], [0, 0, 1], [0, -1, 0]]
    assert document["frame"]["downsample_unit"] == "px"
    assert document["walls"][0] == {
        "id": "wall_0", "axis": "x", "offset": 2.37, "inward": -1, "start": -1.8,
        "end": 1.6, "observed_fraction": 0.41, "residual": 0.004,
    }
    assert document["footprint"] == [[-2.1, -1.8], [2.37, -1.8], [2.37, 1.6], [-2.1, 1.6]]
    assert document["objects"][0]["attached_to"] == "wall_1"
    assert document["timings_ms"] == {"frame": 21.0, "planes": 8.4, "objects": 12.9}
    assert document["parameters"]["depth_max"] == 4.5
    assert document["gravity_hint"] == [0.0, -1.0, 0.0]


def test_ceiling_none_is_null(open_top_scene: Scene) -> None:
    document = scene_to_dict(open_top_scene)
    assert document["ceiling"] is None
    assert document["frame"]["up_source"] == "gravity_hint"


def test_l_shaped_footprint_is_kept(l_shaped_scene: Scene) -> None:
    document = scene_to_dict(l_shaped_scene)
    assert len(document["footprint"]) == 6
    assert document["input"]["image_size"] is None
    assert document["gravity_hint"] is None
    assert [w["residual"] for w in document["walls"]][-1] is None


def test_round_trip(scene: Scene) -> None:
    assert scene_from_dict(scene_to_dict(scene)) == scene
    assert scene_from_dict(json.loads(scene_to_json(scene))) == scene


def test_defaults_of_the_added_fields_are_written(rectangle_scene: Scene) -> None:
    """A scene built without the added fields writes their defaults, and reads them back."""
    document = scene_to_dict(rectangle_scene)
    assert document["frame"]["up_confidence"] == 1.0
    assert document["frame"]["up_runner_up"] is None
    assert document["floor"]["observed"] is True and document["floor"]["inferred_from"] is None
    assert document["ceiling"]["observed_fraction"] == 0.0
    assert document["oblique_walls"] == [] and document["rooms"] == []
    back = scene_from_dict(document)
    assert back == rectangle_scene
    assert back.frame.up_confidence == 1.0 and back.frame.up_runner_up is None
    assert back.frame.up_runner_up_confidence is None
    assert back.floor.observed and back.floor.inferred_from is None
    assert back.ceiling is not None and back.ceiling.observed_fraction == 0.0
    assert back.oblique_walls == () and back.rooms == ()


def test_every_written_scene_carries_the_added_fields(scene: Scene) -> None:
    document = scene_to_dict(scene)
    for where, keys in ADDED_KEYS.items():
        target = document[where] if where else document
        if target is None:  # no ceiling
            continue
        assert set(keys) <= set(target), (where, keys)


def test_added_fields_in_json(oblique_scene: Scene, inferred_floor_scene: Scene) -> None:
    """The exact JSON shape of every added field."""
    document = scene_to_dict(oblique_scene)
    assert document["frame"]["up_confidence"] == 0.81
    assert document["frame"]["up_runner_up"] == {"up": [0.0, 0.0, -1.0], "confidence": 0.14}
    assert document["ceiling"]["observed_fraction"] == 0.35
    assert document["oblique_walls"] == [{
        "id": "oblique_wall_0", "normal": [-HALF_SQRT2, -HALF_SQRT2], "offset": -2.100107,
        "start": [1.37, 1.6], "end": [2.37, 0.6], "bottom": -1.21, "top": 1.43,
        "angle_deg": 45.0, "observed_fraction": 0.62, "residual": 0.003,
    }]
    assert document["rooms"] == [{
        "id": "room_0", "polygon": [[-2.1, -1.8], [2.37, -1.8], [2.37, 1.6], [-2.1, 1.6]],
        "area": 15.198, "walls": ["wall_0", "wall_1", "wall_2", "wall_3", "oblique_wall_0"],
        "neighbours": [],
    }]
    floor = scene_to_dict(inferred_floor_scene)["floor"]
    assert (floor["observed"], floor["inferred_from"]) == (False, "objects")


def test_two_rooms_are_neighbours(two_room_scene: Scene) -> None:
    rooms = scene_to_dict(two_room_scene)["rooms"]
    assert [(r["id"], r["area"], r["neighbours"]) for r in rooms] == [
        ("room_0", 6.0, ["room_1"]), ("room_1", 4.0, ["room_0"])]
    assert sum(r["area"] for r in rooms) == pytest.approx(10.0)  # the L's footprint
    assert "room_0" not in [e.id for e in two_room_scene.elements], "rooms are not elements"


def test_derived_values_are_not_read(oblique_scene: Scene) -> None:
    """``area`` and ``angle_deg`` are derived: a document's own values do not change the scene."""
    document = scene_to_dict(oblique_scene)
    document["rooms"][0]["area"] = 1.0
    document["oblique_walls"][0]["angle_deg"] = 10.0
    back = scene_from_dict(document)
    assert back == oblique_scene
    assert back.rooms[0].area == pytest.approx(15.198)
    assert back.oblique_walls[0].angle_deg == pytest.approx(45.0)
    assert scene_to_dict(back)["rooms"][0]["area"] == 15.198


@pytest.mark.parametrize("make", ["oblique_scene", "two_room_scene", "inferred_floor_scene"])
def test_old_documents_without_the_added_fields_load(
    make: str, request: pytest.FixtureRequest
) -> None:
    """A version-1 document written before the fields were added validates and loads."""
    scene: Scene = request.getfixturevalue(make)
    document = scene_to_dict(scene)
    if not scene.floor.observed:
        # An old document could not say its floor was inferred: it is observed there.
        document["floor"]["observed"], document["floor"]["inferred_from"] = True, None
    for where, keys in ADDED_KEYS.items():
        target = document[where] if where else document
        for key in keys:
            if target is not None:
                del target[key]
    validate_scene_dict(document)
    jsonschema.validate(document, load_schema(), cls=jsonschema.Draft202012Validator)
    old = scene_from_dict(document)
    assert old.frame.up_confidence == 1.0 and old.frame.up_runner_up is None
    assert old.floor.observed and old.floor.inferred_from is None
    assert old.ceiling is None or old.ceiling.observed_fraction == 0.0
    assert old.oblique_walls == () and old.rooms == ()
    assert [e.id for e in old.elements] == [
        e.id for e in scene.elements if not isinstance(e, ObliqueWall)]
    # Written again, it carries every field, with the defaults.
    assert set(ADDED_KEYS[""]) <= set(scene_to_dict(old))


def test_json_bytes_are_deterministic(scene: Scene) -> None:
    data = scene_to_json(scene)
    assert data == scene_to_json(scene)
    assert data == scene_to_json(scene_from_dict(json.loads(data)))
    assert data.endswith(b"}\n") and not data.endswith(b"\n\n")
    assert data.startswith(b'{\n  "schema_version": "1",\n  "units": "m",\n')


def test_floats_are_rounded_to_contract_precision(rectangle_scene: Scene) -> None:
    angle = math.radians(30.0)
    c, s = math.cos(angle), math.sin(angle)
    turned = dataclasses.replace(
        rectangle_scene,
        frame=ManhattanFrame(((c, -s, 0.0), (s, c, 0.0), (0.0, 0.0, 1.0)), 0.9, True, 2, "px"),
        floor=dataclasses.replace(rectangle_scene.floor, height=-1.2100000004),
    )
    document = scene_to_dict(turned)
    assert document["floor"]["height"] == -1.21
    assert document["frame"]["rotation"][0][0] == round(c, 9)
    # Once rounded, the bytes are a fixed point of the round trip.
    data = scene_to_json(turned)
    assert scene_to_json(scene_from_dict(json.loads(data))) == data


def test_negative_zero_is_written_as_zero(rectangle_scene: Scene) -> None:
    moved = dataclasses.replace(
        rectangle_scene, floor=dataclasses.replace(rectangle_scene.floor, height=-0.0)
    )
    assert b"-0.0" not in scene_to_json(moved)


def test_non_finite_values_are_rejected(rectangle_scene: Scene) -> None:
    floor = dataclasses.replace(rectangle_scene.floor, observed_fraction=math.nan)
    broken = dataclasses.replace(rectangle_scene, floor=floor)
    with pytest.raises(InvalidInput, match="finite"):
        scene_to_json(broken)


def test_extra_fields_are_allowed(rectangle_scene: Scene) -> None:
    document = scene_to_dict(rectangle_scene)
    document["producer"] = "a later version"
    document["walls"][0]["thickness"] = 0.1
    assert scene_from_dict(document) == rectangle_scene


def _broken(document: dict[str, Any], path: str, value: Any) -> dict[str, Any]:
    """A copy of ``document`` with ``value`` at ``path`` (``a/0/b``); ``...`` deletes it."""
    out = copy.deepcopy(document)
    *parents, last = path.split("/")
    target: Any = out
    for key in parents:
        target = target[int(key)] if isinstance(target, list) else target[key]
    key: Any = int(last) if isinstance(target, list) else last
    if value is ...:
        del target[key]
    else:
        target[key] = value
    return out


@pytest.mark.parametrize(
    ("path", "value", "where"),
    [
        ("walls/0/inward", 0, "/walls/0/inward"),
        ("walls/1/axis", "z", "/walls/1/axis"),
        ("frame/rotation", [[1, 0, 0], [0, 1, 0]], "/frame/rotation"),
        ("frame/rotation/1", [0, 1], "/frame/rotation/1"),
        ("floor", ..., "/"),
        ("floor/height", "low", "/floor/height"),
        ("schema_version", "2", "/schema_version"),
        ("units", "mm", "/units"),
        ("input/kind", "mesh", "/input/kind"),
        ("input/points_in", 1.5, "/input/points_in"),
        ("footprint", [[0, 0], [1, 0], [1, 1]], "/footprint"),
        ("footprint/0", [0, 0, 0], "/footprint/0"),
        ("walls/0/id", 7, "/walls/0/id"),
        ("objects/0/size", [0.6, 0.0, 0.76], "/objects/0/size/1"),
        ("objects/0/observed_faces", 7, "/objects/0/observed_faces"),
        ("frame/confidence", 1.5, "/frame/confidence"),
        ("ceiling", "none", "/ceiling"),
        ("gravity_hint", [0, 1], "/gravity_hint"),
        ("timings_ms/frame", "fast", "/timings_ms/frame"),
        ("warnings", ["ok", 3], "/warnings/1"),
    ],
)
def test_schema_rejects(rectangle_scene: Scene, path: str, value: Any, where: str) -> None:
    document = _broken(scene_to_dict(rectangle_scene), path, value)
    with pytest.raises(InvalidInput, match=f"at {where}:") as info:
        validate_scene_dict(document)
    assert "\n" not in str(info.value)
    with pytest.raises(InvalidInput):
        scene_from_dict(document)


@pytest.mark.parametrize(
    ("path", "value", "where"),
    [
        ("frame/up_confidence", 1.5, "/frame/up_confidence"),
        ("frame/up_confidence", "high", "/frame/up_confidence"),
        ("frame/up_runner_up", {"up": [0.0, 0.0, -1.0]}, "/frame/up_runner_up"),
        ("frame/up_runner_up", [0.0, 0.0, -1.0], "/frame/up_runner_up"),
        ("frame/up_runner_up/confidence", -0.1, "/frame/up_runner_up/confidence"),
        ("floor/observed", "yes", "/floor/observed"),
        ("floor/inferred_from", "ceiling", "/floor/inferred_from"),
        ("ceiling/observed_fraction", 1.01, "/ceiling/observed_fraction"),
        ("oblique_walls", {"id": "oblique_wall_0"}, "/oblique_walls"),
        ("oblique_walls/0/normal", [0.0, 0.0, 1.0], "/oblique_walls/0/normal"),
        ("oblique_walls/0/start", ..., "/oblique_walls/0"),
        ("oblique_walls/0/angle_deg", 60.0, "/oblique_walls/0/angle_deg"),
        ("oblique_walls/0/observed_fraction", 2, "/oblique_walls/0/observed_fraction"),
        ("oblique_walls/0/residual", -0.1, "/oblique_walls/0/residual"),
        ("rooms/0/polygon", [[0, 0], [1, 0], [1, 1]], "/rooms/0/polygon"),
        ("rooms/0/area", 0, "/rooms/0/area"),
        ("rooms/0/walls", "wall_0", "/rooms/0/walls"),
        ("rooms/0/neighbours", ..., "/rooms/0"),
        ("rooms/0/id", "", "/rooms/0/id"),
    ],
)
def test_schema_rejects_bad_added_fields(
    oblique_scene: Scene, path: str, value: Any, where: str
) -> None:
    document = _broken(scene_to_dict(oblique_scene), path, value)
    with pytest.raises(InvalidInput, match=f"at {where}:") as info:
        validate_scene_dict(document)
    assert "\n" not in str(info.value)
    with pytest.raises(InvalidInput):
        scene_from_dict(document)


def test_missing_floor_names_the_field(rectangle_scene: Scene) -> None:
    document = _broken(scene_to_dict(rectangle_scene), "floor", ...)
    with pytest.raises(InvalidInput, match="'floor' is a required property"):
        validate_scene_dict(document)


@pytest.mark.parametrize(
    ("path", "value", "message"),
    [
        ("walls/1/id", "wall_0", "already used"),
        ("ceiling/id", "floor", "already used"),
        ("frame/rotation", [[1, 0, 0], [0, 1, 0], [0, 0, -1]], "det -1"),
        ("frame/rotation", [[1, 0, 0], [0, 1, 0], [0, 1, 0]], "orthonormal"),
        ("walls/0/end", -2.0, "must exceed start"),
        ("footprint", [[0, 0], [0, 1], [1, 1], [1, 0]], "counter-clockwise"),
        ("footprint", [[0, 0], [2, 0], [1, 1], [0, 1]], "parallel"),
    ],
)
def test_semantic_checks(rectangle_scene: Scene, path: str, value: Any, message: str) -> None:
    document = _broken(scene_to_dict(rectangle_scene), path, value)
    with pytest.raises(InvalidInput, match=message):
        validate_scene_dict(document)


@pytest.mark.parametrize(
    ("path", "value", "where", "message"),
    [
        ("frame/up_runner_up/up", [0.0, 0.0, -0.5], "/frame",
         r"up_runner_up must be a unit vector .* got \(0.0, 0.0, -0.5\) of length 0.5"),
        ("floor/observed", False, "/floor",
         r"must say what the height of an unobserved floor was inferred from .* got None"),
        ("floor/inferred_from", "walls", "/floor",
         r"inferred_from must be None when the floor was observed, got 'walls'"),
        ("oblique_walls/0/normal", [1.0, 1.0], "/oblique_walls/0",
         r"normal must be a unit vector .* got \(1.0, 1.0\) of length 1.41421356"),
        ("oblique_walls/0/start", [1.37, 1.7], "/oblique_walls/0",
         r"start \(1.37, 1.7\) must lie on the plane .* got -0.0707 m off it"),
        ("oblique_walls/0/end", [1.37, 1.6], "/oblique_walls/0",
         r"start and end must be at least 1e-05 m apart, got \(1.37, 1.6\) and \(1.37, 1.6\)"),
        ("oblique_walls/0/top", -1.21, "/oblique_walls/0",
         r"top \(-1.21\) must exceed bottom \(-1.21\)"),
        ("oblique_walls/0/id", "wall_2", "/oblique_walls/0/id",
         r"id 'wall_2' is already used at /walls/2"),
        ("rooms/0/polygon", [[-2.1, -1.8], [-2.1, 1.6], [2.37, 1.6], [2.37, -1.8]], "/rooms/0",
         r"polygon must be counter-clockwise with a positive area, got signed area -15.198"),
        ("rooms/0/polygon", [[0, 0], [2, 0], [1, 1], [0, 1]], "/rooms/0",
         r"edges must be parallel to the aligned x or y axis, got edge 1 from \(2.0, 0.0\) to "),
        ("rooms/0/id", "object_0", "/rooms/0/id",
         r"room id 'object_0' is the id of the element at /objects/0; rooms are not elements"),
        ("rooms/0/walls/1", "wall_7", "/rooms/0/walls/1",
         r"expected the id of a wall or an oblique wall, got 'wall_7'"),
        ("rooms/0/walls", ["wall_0", "wall_0"], "/rooms/0",
         r"walls lists \['wall_0'\] more than once"),
        ("rooms/0/neighbours", ["room_4"], "/rooms/0/neighbours/0",
         r"expected the id of a room, got 'room_4'"),
        ("rooms/0/neighbours", ["room_0"], "/rooms/0", r"room room_0 cannot be its own neighbour"),
    ],
)
def test_semantic_checks_of_added_fields(
    oblique_scene: Scene, path: str, value: Any, where: str, message: str
) -> None:
    """Each says where (a JSON Pointer), what was expected and what came."""
    document = _broken(scene_to_dict(oblique_scene), path, value)
    with pytest.raises(InvalidInput, match=f"at {where}: .*{message}"):
        validate_scene_dict(document)
    with pytest.raises(InvalidInput, match=message):
        scene_from_dict(document)


def test_rooms_list_each_other(two_room_scene: Scene) -> None:
    document = _broken(scene_to_dict(two_room_scene), "rooms/1/neighbours", [])
    with pytest.raises(InvalidInput, match=r"at /rooms/0/neighbours/0: 'room_1' does not list "
                                           r"'room_0' among its neighbours"):
        validate_scene_dict(document)
    document = scene_to_dict(two_room_scene)
    document["rooms"].append(copy.deepcopy(document["rooms"][0]))
    with pytest.raises(InvalidInput, match=r"at /rooms/2/id: room id 'room_0' is already used "
                                           r"at /rooms/0"):
        validate_scene_dict(document)


# --- the dataclasses refuse what the contract does not allow ------------------------------


def _frame(**changes: Any) -> ManhattanFrame:
    return ManhattanFrame(ALIGNED_FROM_CAMERA, 0.9, True, 3.0, "px", **changes)


def _oblique(**changes: Any) -> ObliqueWall:
    values: dict[str, Any] = {
        "id": "oblique_wall_0", "normal": (HALF_SQRT2, HALF_SQRT2), "offset": HALF_SQRT2,
        "start": (1.0, 0.0), "end": (0.0, 1.0), "bottom": 0.0, "top": 2.5,
        "observed_fraction": 0.5,
    }
    return ObliqueWall(**{**values, **changes})


SQUARE = ((0.0, 0.0), (2.0, 0.0), (2.0, 2.0), (0.0, 2.0))


@pytest.mark.parametrize(
    ("build", "message"),
    [
        (lambda: _frame(up_confidence=1.2), r"frame.up_confidence must be a number in \[0, 1\], "
                                            r"got 1.2"),
        (lambda: _frame(up_confidence=math.nan), r"up_confidence must be a number in \[0, 1\], "
                                                 r"got nan"),
        (lambda: _frame(up_runner_up=(0.0, 0.0, 1.0)),
         r"must be given together or both be None, got up_runner_up=\(0.0, 0.0, 1.0\) and "
         r"up_runner_up_confidence=None"),
        (lambda: _frame(up_runner_up_confidence=0.2), r"must be given together"),
        (lambda: _frame(up_runner_up=(0.0, 0.0, 1.1), up_runner_up_confidence=0.2),
         r"frame.up_runner_up must be a unit vector \(length 1 within 1e-06\), got "
         r"\(0.0, 0.0, 1.1\) of length 1.1"),
        (lambda: _frame(up_runner_up=(0.0, 1.0), up_runner_up_confidence=0.2),
         r"frame.up_runner_up must be 3 finite numbers, got \(0.0, 1.0\)"),
        (lambda: _frame(up_runner_up=(0.0, 0.0, 1.0), up_runner_up_confidence=1.5),
         r"frame.up_runner_up_confidence must be a number in \[0, 1\], got 1.5"),
        (lambda: Floor(0.0, 0.0, 0.0, observed=False),
         r"floor.inferred_from must say what .* \(walls, objects, samples\), got None"),
        (lambda: Floor(0.0, 0.5, 0.0, inferred_from="walls"),
         r"floor.inferred_from must be None when the floor was observed, got 'walls'"),
        (lambda: Floor(0.0, 0.0, 0.0, observed=False, inferred_from="ceiling"),  # type: ignore[arg-type]
         r"floor.inferred_from must be one of walls, objects, samples or None, got 'ceiling'"),
        (lambda: Ceiling(2.5, True, 0.01, observed_fraction=-0.5),
         r"ceiling.observed_fraction must be a number in \[0, 1\], got -0.5"),
        (lambda: _oblique(normal=(1.0, 1.0)),
         r"oblique wall oblique_wall_0.normal must be a unit vector \(length 1 within 1e-06\), "
         r"got \(1.0, 1.0\)"),
        (lambda: _oblique(normal=(1.0, 0.0, 0.0)), r"normal must be 2 finite numbers, got "
                                                   r"\(1.0, 0.0, 0.0\)"),
        (lambda: _oblique(start=(1.0, 0.1)), r"start \(1.0, 0.1\) must lie on the plane normal "
                                             r". \(x, y\) == 0.707106781 within 1e-06 m, got "
                                             r"0.0707 m off it"),
        (lambda: _oblique(end=(1.0, 0.0)), r"start and end must be at least 1e-05 m apart"),
        (lambda: _oblique(top=0.0), r"top \(0.0\) must exceed bottom \(0.0\)"),
        (lambda: _oblique(offset=math.inf), r"oblique_wall_0.offset must be finite, got inf"),
        (lambda: _oblique(observed_fraction=1.5), r"observed_fraction must be a number in "
                                                  r"\[0, 1\], got 1.5"),
        (lambda: RoomOutline("room_0", SQUARE[:3]), r"room room_0: polygon needs >= 4 corners, "
                                                    r"got 3"),
        (lambda: RoomOutline("room_0", SQUARE[::-1]), r"polygon must be counter-clockwise with a "
                                                      r"positive area, got signed area -4"),
        (lambda: RoomOutline("", SQUARE), r"a room id must be a non-empty string, got ''"),
    ],
)
def test_invalid_added_values_are_rejected(build: Any, message: str) -> None:
    with pytest.raises(InvalidInput, match=message):
        build()


@pytest.mark.parametrize(
    ("rooms", "message"),
    [
        ((RoomOutline("room_0", SQUARE, ("wall_9",)),),
         r"room room_0: walls must be ids of walls or oblique walls, got \['wall_9'\]"),
        ((RoomOutline("room_0", SQUARE, (), ("room_1",)),),
         r"room room_0: neighbour 'room_1' is not a room of the scene"),
        ((RoomOutline("room_0", SQUARE, (), ("room_1",)), RoomOutline("room_1", SQUARE)),
         r"room room_0 lists room_1 as a neighbour, but room_1 does not list room_0"),
        ((RoomOutline("room_0", SQUARE), RoomOutline("room_0", SQUARE)),
         r"room ids must be unique, repeated: \['room_0'\]"),
        ((RoomOutline("wall_0", SQUARE),),
         r"room ids must differ from element ids, both: \['wall_0'\]"),
    ],
)
def test_scene_checks_its_rooms(
    rectangle_scene: Scene, rooms: tuple[RoomOutline, ...], message: str
) -> None:
    with pytest.raises(InvalidInput, match=message):
        dataclasses.replace(rectangle_scene, rooms=rooms)


def test_oblique_wall_ids_are_element_ids(rectangle_scene: Scene) -> None:
    with pytest.raises(InvalidInput, match=r"element ids must be unique, repeated: \['wall_0'\]"):
        dataclasses.replace(rectangle_scene, oblique_walls=(_oblique(id="wall_0"),))


@pytest.mark.parametrize(
    ("degrees", "expected"), [(45.0, 45.0), (30.0, 30.0), (60.0, 30.0), (100.0, 10.0),
                              (200.0, 20.0), (-80.0, 10.0)]
)
def test_oblique_wall_angle_is_to_the_nearest_axis(degrees: float, expected: float) -> None:
    a = math.radians(degrees)
    normal = (math.cos(a), math.sin(a))
    wall = ObliqueWall("oblique_wall_0", normal, 0.0, (-normal[1], normal[0]),
                       (normal[1], -normal[0]), 0.0, 2.0, 0.0)
    assert wall.angle_deg == pytest.approx(expected, abs=1e-9)
    assert wall.length == pytest.approx(2.0)


def test_room_area_is_the_polygon_area(l_shaped_scene: Scene) -> None:
    room = RoomOutline("room_0", l_shaped_scene.footprint)
    assert room.area == pytest.approx(10.0)


def test_rounding_never_moves_an_oblique_wall_off_its_plane() -> None:
    """Endpoints rounded on their own can leave the plane by more than 1e-6 m; the plane follows.

    The wall below lies on its plane, but rounding its offset and endpoints
    to 1e-6 m independently puts ``start`` 1.2e-6 m off it; the document
    written must still read back, and be a fixed point.
    """
    normal = (0.6, 0.8)
    start = (2.4341925, 2.3688775)
    offset = normal[0] * start[0] + normal[1] * start[1]
    end = (start[0] - 0.8 * 3.0, start[1] + 0.6 * 3.0)
    wall = ObliqueWall("oblique_wall_0", normal, offset, start, end, 0.0, 2.5, 0.4)
    rounded = [round(v, 6) for v in (*start, offset)]
    assert abs(0.6 * rounded[0] + 0.8 * rounded[1] - rounded[2]) > 1e-6, "a real test case"
    scene = Scene(
        input=InputInfo("points", 10, 10), frame=_frame(), floor=Floor(0.0, 0.5, 0.01),
        ceiling=None, walls=(), footprint=((-5.0, -5.0), (5.0, -5.0), (5.0, 5.0), (-5.0, 5.0)),
        oblique_walls=(wall,),
    )
    data = scene_to_json(scene)
    back = scene_from_dict(json.loads(data))
    (read,) = back.oblique_walls
    assert scene_to_json(back) == data
    np.testing.assert_allclose(read.normal, normal, atol=1e-6)
    np.testing.assert_allclose(read.start, start, atol=1e-6)
    np.testing.assert_allclose(read.end, end, atol=1e-6)
    assert read.offset == pytest.approx(offset, abs=2e-6)


def test_validate_rejects_non_objects() -> None:
    with pytest.raises(InvalidInput, match="at /:"):
        validate_scene_dict([1, 2, 3])


# --- any valid scene: Hypothesis, at room scale -----------------------------------------

_metres = st.floats(-50.0, 50.0, allow_nan=False)
_fraction = st.floats(0.0, 1.0)


@st.composite
def rotations(draw: st.DrawFn) -> tuple[tuple[float, float, float], ...]:
    """A proper rotation from a random unit quaternion."""
    q = np.array(draw(st.lists(st.floats(-1.0, 1.0), min_size=4, max_size=4)))
    assume(np.linalg.norm(q) > 0.1)
    w, x, y, z = q / np.linalg.norm(q)
    r = np.array([
        [1 - 2 * (y * y + z * z), 2 * (x * y - z * w), 2 * (x * z + y * w)],
        [2 * (x * y + z * w), 1 - 2 * (x * x + z * z), 2 * (y * z - x * w)],
        [2 * (x * z - y * w), 2 * (y * z + x * w), 1 - 2 * (x * x + y * y)],
    ])
    return tuple((float(a), float(b), float(c)) for a, b, c in r)


@st.composite
def box_scenes(draw: st.DrawFn) -> Scene:
    """A box room anywhere in a 100 m cube, with or without ceiling and objects."""
    x0, y0 = draw(_metres), draw(_metres)
    x1 = x0 + draw(st.floats(0.5, 30.0))
    y1 = y0 + draw(st.floats(0.5, 30.0))
    floor_z = draw(st.floats(-5.0, 5.0))
    ceiling = draw(st.none() | st.builds(
        Ceiling, st.floats(1.8, 6.0).map(lambda h: floor_z + h), st.booleans(),
        st.none() | st.floats(0.0, 0.1),
    ))
    walls = (
        Wall("wall_0", "y", y0, 1, x0, x1, draw(_fraction), draw(st.none() | _fraction)),
        Wall("wall_1", "x", x1, -1, y0, y1, draw(_fraction), None),
        Wall("wall_2", "y", y1, -1, x0, x1, draw(_fraction), None),
        Wall("wall_3", "x", x0, 1, y0, y1, draw(_fraction), 0.01),
    )
    n_objects = draw(st.integers(0, 3))
    objects = tuple(
        Cuboid(
            f"object_{i}",
            (draw(_metres), draw(_metres), draw(_metres)),
            (draw(st.floats(0.01, 5.0)), draw(st.floats(0.01, 5.0)), draw(st.floats(0.01, 5.0))),
            "object",
            draw(st.integers(0, 6)),
            draw(_fraction),
            draw(st.sampled_from([None, "floor", "wall_0"])),
        )
        for i in range(n_objects)
    )
    kind = draw(st.sampled_from(["points", "depth"]))
    # Sometimes the fields added to version 1: a cut corner, the room, up's doubt, the floor's.
    oblique_walls: tuple[ObliqueWall, ...] = ()
    if draw(st.booleans()):
        angle = math.radians(draw(st.floats(5.0, 85.0)))
        normal = (math.cos(angle), math.sin(angle))  # into the room from the corner (x0, y0)
        depth = draw(st.floats(0.05, 0.3)) * min(x1 - x0, y1 - y0)
        offset = normal[0] * x0 + normal[1] * y0 + depth
        start = ((offset - normal[1] * y0) / normal[0], y0)
        end = (x0, (offset - normal[0] * x0) / normal[1])
        oblique_walls = (ObliqueWall("oblique_wall_0", normal, offset, start, end, floor_z,
                                     floor_z + draw(st.floats(1.0, 4.0)), draw(_fraction),
                                     draw(st.none() | st.floats(0.0, 0.1))),)
    rooms: tuple[RoomOutline, ...] = ()
    if draw(st.booleans()):
        around = tuple(w.id for w in walls + oblique_walls)
        rooms = (RoomOutline("room_0", ((x0, y0), (x1, y0), (x1, y1), (x0, y1)), around),)
    runner_up = None
    if draw(st.booleans()):
        v = np.array(draw(st.lists(st.floats(-1.0, 1.0), min_size=3, max_size=3)))
        assume(np.linalg.norm(v) > 0.1)
        runner_up = tuple(float(c) for c in v / np.linalg.norm(v))
    inferred_from = draw(st.sampled_from([None, "walls", "objects", "samples"]))
    if ceiling is not None:
        ceiling = dataclasses.replace(ceiling, observed_fraction=draw(_fraction))
    return Scene(
        input=InputInfo(kind, 1000, draw(st.integers(0, 1000)),
                        (480, 640) if kind == "depth" else None, "x"),
        frame=ManhattanFrame(draw(rotations()), draw(_fraction), draw(st.booleans()),
                             draw(st.floats(0.01, 16.0)), "px" if kind == "depth" else "m",
                             up_confidence=draw(_fraction), up_runner_up=runner_up,  # type: ignore[arg-type]
                             up_runner_up_confidence=None if runner_up is None
                             else draw(_fraction)),
        floor=Floor(floor_z, draw(_fraction), draw(st.floats(0.0, 0.1)),
                    observed=inferred_from is None, inferred_from=inferred_from),
        ceiling=ceiling,
        walls=walls,
        oblique_walls=oblique_walls,
        footprint=((x0, y0), (x1, y0), (x1, y1), (x0, y1)),
        rooms=rooms,
        objects=objects,
        timings_ms=(("frame", draw(st.floats(0.0, 1e5))),),
        gravity_hint=draw(st.none() | st.tuples(_fraction, _fraction, st.floats(0.1, 1.0))),
    )


@settings(max_examples=60, deadline=None)
@given(box_scenes())
def test_any_valid_scene_writes_valid_stable_bytes(scene: Scene) -> None:
    data = scene_to_json(scene)
    document = json.loads(data)
    validate_scene_dict(document)
    again = scene_from_dict(document)
    assert scene_to_json(again) == data
    assert np.allclose(again.frame.matrix, scene.frame.matrix, atol=1e-9)
    assert abs(again.floor.height - scene.floor.height) <= 1e-6
    assert (again.floor.observed, again.floor.inferred_from) == (
        scene.floor.observed, scene.floor.inferred_from)
    assert [e.id for e in again.elements] == [e.id for e in scene.elements]
    assert [r.id for r in again.rooms] == [r.id for r in scene.rooms]
    for read, written in zip(again.oblique_walls, scene.oblique_walls, strict=True):
        np.testing.assert_allclose(read.start, written.start, atol=1e-6)
        np.testing.assert_allclose(read.end, written.end, atol=1e-6)
        np.testing.assert_allclose(read.normal, written.normal, atol=1e-6)
        assert read.angle_deg == pytest.approx(written.angle_deg, abs=1e-3)


def _sequence_scene(scene: Scene) -> Scene:
    """``scene`` as the map of a posed sequence: its input frame is the poses' world."""
    info = dataclasses.replace(scene.input, kind="points", image_size=None, sequence=SequenceInfo(
        frames=3, layout="7scenes", names=("frame-000151", "frame-000152", "frame-000153")))
    return dataclasses.replace(scene, input=info)


def test_a_sequence_scene_records_its_frames_and_the_rotation_from_world(
        rectangle_scene: Scene) -> None:
    scene = _sequence_scene(rectangle_scene)
    document = scene_to_dict(scene)
    validate_scene_dict(document)
    jsonschema.validate(document, load_schema(), cls=jsonschema.Draft202012Validator)
    assert document["input"]["sequence"] == {
        "frames": 3, "layout": "7scenes",
        "names": ["frame-000151", "frame-000152", "frame-000153"]}
    assert document["frame"]["aligned_from_world"] == document["frame"]["rotation"]
    assert scene_from_dict(document) == scene
    assert scene_to_json(scene_from_dict(json.loads(scene_to_json(scene)))) == scene_to_json(scene)


def test_sequence_fields_are_written_for_sequences_only(scene: Scene) -> None:
    document = scene_to_dict(scene)
    assert "sequence" not in document["input"]
    assert "aligned_from_world" not in document["frame"]
    assert scene_from_dict(document).input.sequence is None


def test_a_map_session_sequence_may_have_no_names(rectangle_scene: Scene) -> None:
    scene = dataclasses.replace(rectangle_scene, input=dataclasses.replace(
        rectangle_scene.input, kind="points", image_size=None,
        sequence=SequenceInfo(frames=12)))
    document = scene_to_dict(scene)
    assert document["input"]["sequence"] == {"frames": 12, "layout": "frames", "names": []}
    assert scene_from_dict(document) == scene


@pytest.mark.parametrize(("where", "value"), [
    ("sequence", {"frames": -1, "layout": "tum", "names": []}),
    ("sequence", {"frames": 2, "layout": "tum"}),
    ("sequence", {"frames": 2, "layout": "tum", "names": [1, 2]}),
    ("aligned_from_world", [[1, 0, 0], [0, 1, 0]]),
])
def test_malformed_sequence_fields_break_the_schema(rectangle_scene: Scene, where: str,
                                                    value: Any) -> None:
    document = scene_to_dict(_sequence_scene(rectangle_scene))
    (document["input"] if where == "sequence" else document["frame"])[where] = value
    with pytest.raises(jsonschema.ValidationError):
        jsonschema.validate(document, load_schema(), cls=jsonschema.Draft202012Validator)
