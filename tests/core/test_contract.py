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

from core.contract import (
    load_schema,
    scene_from_dict,
    scene_to_dict,
    scene_to_json,
    validate_scene_dict,
)
from core.errors import InvalidInput
from core.scene import Ceiling, Cuboid, Floor, InputInfo, ManhattanFrame, Scene, Wall

SCENES = ["rectangle_scene", "l_shaped_scene", "open_top_scene"]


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
        "footprint", "objects", "timings_ms", "warnings", "parameters", "gravity_hint",
    ]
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
    return Scene(
        input=InputInfo(kind, 1000, draw(st.integers(0, 1000)),
                        (480, 640) if kind == "depth" else None, "x"),
        frame=ManhattanFrame(draw(rotations()), draw(_fraction), draw(st.booleans()),
                             draw(st.floats(0.01, 16.0)), "px" if kind == "depth" else "m"),
        floor=Floor(floor_z, draw(_fraction), draw(st.floats(0.0, 0.1))),
        ceiling=ceiling,
        walls=walls,
        footprint=((x0, y0), (x1, y0), (x1, y1), (x0, y1)),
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
