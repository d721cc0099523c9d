"""``scene.graph.json``: the scene as a layered 3-D scene graph (JSON).

The layers are those of Armeni et al., "3D Scene Graph: A Structure for
Unified Semantics, 3D Space, and Camera" (ICCV 2019) and of Hydra (Hughes et
al., RSS 2022): one **building**, its **rooms**, the **structure** (floor,
ceiling, walls, oblique walls) and the **objects**. The document follows the
published JSON Schema ``core/schema/scene-graph-v1.schema.json`` (draft
2020-12, ``$id`` :data:`SCHEMA_ID`, named by the document's ``"$schema"``);
:func:`validate_graph_dict` checks a document against it and against what a
schema cannot say (unique ids, edges between nodes of the right layers, one
parent per node). Every graph is checked before its bytes are returned.

Nodes. Every node has the ``id`` of its element in ``scene.json`` (the
building is ``building``; rooms keep the scene's room ids, and a scene without
rooms has one, ``room_0``, whose outline is the footprint), its ``layer``,
``class``, a box (``position``: centre; ``size``: full lengths along the
aligned axes, m) and a ``confidence`` (0-1). The boxes are the elements
themselves, not their meshes: a wall is the slab of thickness ``t``
(``options.wall_thickness``) behind its plane, along its extent, from the
floor to the walls' top (:func:`core.solids.wall_top`); an oblique wall the
box around its slab; the floor the footprint's box from ``floor - t`` to the
floor, the ceiling from the ceiling to ``ceiling + t``; an object its cuboid;
a room its outline's box from the floor to the walls' top; the building the
box around everything.

Frames. Positions, sizes, directions and outlines are in the frame
``options.frame`` names. The aligned frame is z up; in the input frame a
position is ``R.T @ p_aligned`` (``R`` = ``frame.aligned_from_input``, as in
``scene.json``) and the boxes' axes are the aligned axes, i.e. the rows of
``R``: the document's ``frame`` block writes ``R``, ``up`` and ``box_axes``
in that frame, so nothing has to be guessed.

Edges (``source`` -> ``target``, ``type``):

- ``contains``: building -> each room and each structure element; room ->
  each object whose centre lies in its outline (an object outside every
  outline goes to the nearest room). Every node but the building has exactly
  one parent, so the hierarchy is a tree.
- ``bounds``: floor, ceiling and each wall -> the rooms it encloses (a room's
  ``walls`` in ``scene.json``; every wall for the one room of a scene without
  rooms).
- ``adjacent``: room -> room joined by an opening (``rooms[].neighbours``),
  once per pair, from the room that comes first.
- ``supported_by``: object -> the floor or the object it stands on. The
  scene's own ``supported_by`` where it names one; otherwise by geometry: the
  support whose top is within :data:`SUPPORT_TOLERANCE` of the object's bottom
  and, for an object, overlaps it in plan by at least :data:`MIN_SUPPORT_OVERLAP`
  (the closest, an object before the floor on a tie).
- ``attached_to``: object -> each wall it stands against: the scene's own
  ``attached_to``, and every wall whose inner face is within
  :data:`ATTACH_TOLERANCE` of a face of the object, along at least
  :data:`MIN_ATTACH_OVERLAP` of the wall and within its height (an object in
  a corner is attached to both walls).

``options.include`` selects the structure and object nodes (the building and
the rooms are always there); edges join only nodes that are present.
``options.detail`` and ``options.mtl`` do not apply. Floats are rounded like
``scene.json``'s (lengths 1e-6 m, directions and the rotation 1e-9), keys and
elements come in a fixed order, so the same scene gives the same bytes.
"""

from __future__ import annotations

import json
from collections.abc import Sequence
from functools import lru_cache
from importlib import resources
from typing import Any, ClassVar

import jsonschema
import numpy as np
from numpy.typing import NDArray

from manhattan_mesh.core.errors import InvalidInput
from manhattan_mesh.core.meshes import Solids
from manhattan_mesh.core.scene import (
    Ceiling,
    Cuboid,
    Element,
    Floor,
    ObliqueWall,
    Reconstruction,
    Scene,
    Wall,
    polygon_area,
)
from manhattan_mesh.exporters.base import DEFAULT_ROOM_ID, ExportOptions, object_rooms, scene_rooms

#: ``$id`` of the published schema, which every document names as its ``"$schema"``.
SCHEMA_ID = "urn:manhattan-mesh:schema:scene-graph-v1"
#: Packaged file of the schema, relative to the ``manhattan_mesh.core`` package.
SCHEMA_RESOURCE = "schema/scene-graph-v1.schema.json"
#: The ``format`` and ``version`` a document declares.
FORMAT_NAME = "manhattan-mesh scene graph"
FORMAT_VERSION = "1"
#: Layers from the top of the hierarchy down, and the edge types.
LAYERS = ("building", "room", "structure", "object")
EDGE_TYPES = ("contains", "bounds", "adjacent", "supported_by", "attached_to")
#: Id of the building node (rooms keep the scene's ids; a scene without rooms has one,
#: :data:`~exporters.base.DEFAULT_ROOM_ID`).
BUILDING_ID = "building"
#: An object stands on a support whose top is this close to its bottom, m: a few
#: centimetres, the depth noise of a Kinect-class sensor at 2-3 m.
SUPPORT_TOLERANCE = 0.03
#: ... and which it overlaps in plan by at least this much, m^2 (one square centimetre).
MIN_SUPPORT_OVERLAP = 1e-4
#: An object's face this close to a wall's inner face stands against it, m (noise,
#: a skirting board).
ATTACH_TOLERANCE = 0.05
#: ... along at least this much of the wall, m.
MIN_ATTACH_OVERLAP = 0.01
#: Decimal places of lengths (1e-6 m) and of unit vectors and the rotation (1e-9),
#: as in ``scene.json``.
LENGTH_DECIMALS = 6
DIRECTION_DECIMALS = 9

Box = tuple[NDArray[np.float64], NDArray[np.float64]]  # (lo, hi), each (3,), aligned frame, m


# --- the schema -------------------------------------------------------------------------------


@lru_cache(maxsize=1)
def _schema_text() -> str:
    return resources.files("manhattan_mesh.core").joinpath(SCHEMA_RESOURCE).read_text("utf-8")


def load_schema() -> dict[str, Any]:
    """The scene graph's JSON Schema (draft 2020-12), a fresh copy on every call."""
    schema: dict[str, Any] = json.loads(_schema_text())
    return schema


def _inline(node: Any, defs: dict[str, Any]) -> Any:
    """``node`` with every ``{"$ref": "#/$defs/name"}`` replaced by that definition.

    The same schema (it has no recursive definition), which jsonschema checks
    in about half the time: resolving a reference costs more than the check.
    """
    if isinstance(node, dict):
        ref = node.get("$ref")
        if isinstance(ref, str) and ref.startswith("#/$defs/") and len(node) == 1:
            return _inline(defs[ref.removeprefix("#/$defs/")], defs)
        return {key: _inline(value, defs) for key, value in node.items()}
    if isinstance(node, list):
        return [_inline(value, defs) for value in node]
    return node


@lru_cache(maxsize=1)
def _validator() -> jsonschema.Draft202012Validator:
    schema = load_schema()
    jsonschema.Draft202012Validator.check_schema(schema)
    return jsonschema.Draft202012Validator(_inline(schema, schema["$defs"]))


def _pointer(path: Sequence[Any]) -> str:
    """A JSON Pointer (RFC 6901) for an error path; ``/`` is the document itself."""
    return "/" + "/".join(str(p).replace("~", "~0").replace("/", "~1") for p in path)


#: Edge type -> the layers (or, for targets, classes) its source and target may have.
_EDGE_ENDS: dict[str, tuple[set[str], set[str]]] = {
    "contains": ({"building", "room"}, {"room", "structure", "object"}),
    "bounds": ({"structure"}, {"room"}),
    "adjacent": ({"room"}, {"room"}),
    "supported_by": ({"object"}, {"object", "floor"}),
    "attached_to": ({"object"}, {"wall"}),
}
#: Layer of the parent of a node of each layer, through ``contains``.
_PARENT_LAYER = {"room": "building", "structure": "building", "object": "room"}


def validate_graph_dict(document: Any) -> None:
    """Check a scene graph document against its schema and what a schema cannot say.

    After the JSON Schema: node ids are unique; there is one building node,
    and it comes first; every edge joins two nodes of the document, of the
    layers its type allows (``supported_by`` ends at an object or the floor,
    ``attached_to`` at a wall); no edge is repeated and none joins a node to
    itself; every node but the building has exactly one parent through
    ``contains``, of the layer above it; the rotation is proper.

    Raises
    ------
    InvalidInput
        With the JSON Pointer of the offending value and what was wrong there,
        e.g. ``scene graph is not valid at /edges/3: target 'wall_9' is no node``.
    """
    error = jsonschema.exceptions.best_match(_validator().iter_errors(document))
    if error is not None:
        raise InvalidInput(
            f"scene graph is not valid at {_pointer(list(error.absolute_path))}: {error.message}"
        )

    def fail(where: str, what: str) -> None:
        raise InvalidInput(f"scene graph is not valid at {where}: {what}")

    r = np.asarray(document["frame"]["aligned_from_input"], dtype=np.float64)
    if not np.allclose(r @ r.T, np.eye(3), atol=1e-6) or np.linalg.det(r) < 0:
        fail("/frame/aligned_from_input", "must be a proper rotation (orthonormal, det +1)")
    nodes = document["nodes"]
    layer: dict[str, str] = {}
    kind: dict[str, str] = {}
    for k, node in enumerate(nodes):
        if node["id"] in layer:
            fail(f"/nodes/{k}/id", f"{node['id']!r} is the id of an earlier node")
        layer[node["id"]] = node["layer"]
        kind[node["id"]] = node["class"]
    buildings = [n["id"] for n in nodes if n["layer"] == "building"]
    if len(buildings) != 1 or nodes[0]["layer"] != "building":
        fail("/nodes", f"needs exactly one building node, first; got {buildings}")
    parents: dict[str, list[str]] = {node["id"]: [] for node in nodes}
    seen: set[tuple[str, str, str]] = set()
    for k, edge in enumerate(document["edges"]):
        source, target, type_ = edge["source"], edge["target"], edge["type"]
        for end, name in (("source", source), ("target", target)):
            if name not in layer:
                fail(f"/edges/{k}", f"{end} {name!r} is no node")
        if source == target:
            fail(f"/edges/{k}", f"joins {source!r} to itself")
        key = (source, target, type_)
        reverse = (target, source, type_)
        if key in seen or (type_ == "adjacent" and reverse in seen):
            fail(f"/edges/{k}", f"repeats the {type_} edge {source!r} -> {target!r}")
        seen.add(key)
        sources, targets = _EDGE_ENDS[type_]
        if layer[source] not in sources:
            fail(f"/edges/{k}", f"a {type_} edge cannot start at the {layer[source]} {source!r}")
        if layer[target] not in targets and kind[target] not in targets:
            fail(f"/edges/{k}", f"a {type_} edge cannot end at the {kind[target]} {target!r}")
        if type_ == "contains":
            parents[target].append(source)
    for k, node in enumerate(nodes):
        up = parents[node["id"]]
        if node["layer"] == "building":
            if up:
                fail(f"/nodes/{k}", f"the building is contained in {up}")
            continue
        if len(up) != 1 or layer[up[0]] != _PARENT_LAYER[node["layer"]]:
            fail(f"/nodes/{k}", f"{node['id']!r} must be contained in exactly one "
                 f"{_PARENT_LAYER[node['layer']]}, got {up}")


# --- geometry ---------------------------------------------------------------------------------


def _round(values: Any, decimals: int = LENGTH_DECIMALS) -> Any:
    """``values`` (a number or an array) rounded, -0.0 written as 0.0, as JSON-ready floats."""
    array = np.round(np.asarray(values, dtype=np.float64), decimals) + 0.0
    if not np.isfinite(array).all():
        raise InvalidInput(f"scene graph values must be finite, got {values!r}")
    return array.tolist()


def _bbox(points: NDArray[np.float64], z0: float, z1: float) -> Box:
    """The box around ``points`` ((K, 2), aligned x, y) from aligned z ``z0`` to ``z1``."""
    lo, hi = points.min(axis=0), points.max(axis=0)
    return np.array([lo[0], lo[1], z0]), np.array([hi[0], hi[1], z1])


def _wall_box(wall: Wall, floor: float, top: float, t: float) -> Box:
    """The slab behind ``wall`` (``t`` outward from its plane), along its extent."""
    a = wall.axis_index
    across = sorted((wall.offset, wall.offset - wall.inward * t))
    lo, hi = np.array([0.0, 0.0, floor]), np.array([0.0, 0.0, top])
    lo[a], hi[a] = across
    lo[1 - a], hi[1 - a] = wall.start, wall.end
    return lo, hi


def _oblique_corners(wall: ObliqueWall, t: float) -> NDArray[np.float64]:
    """Corners of the slab behind an oblique wall, (4, 2) aligned x, y, m."""
    start, end = np.asarray(wall.start), np.asarray(wall.end)
    back = -t * np.asarray(wall.normal)
    return np.array([start, end, end + back, start + back])


def _supports(
    objects: tuple[Cuboid, ...], floor: float, ids: set[str]
) -> list[str | None]:
    """What each object stands on: the scene's ``supported_by``, else by geometry (docstring)."""
    if not objects:
        return []
    lo = np.array([c.lo for c in objects])
    hi = np.array([c.hi for c in objects])
    plan = np.clip(np.minimum(hi[:, None, :2], hi[None, :, :2])
                   - np.maximum(lo[:, None, :2], lo[None, :, :2]), 0.0, None).prod(axis=2)
    gap = np.abs(lo[:, None, 2] - hi[None, :, 2])  # [i, j]: i's bottom to j's top
    centre = 0.5 * (lo[:, 2] + hi[:, 2])
    below = centre[None, :] < centre[:, None]
    out: list[str | None] = []
    for i, cuboid in enumerate(objects):
        if cuboid.supported_by is not None:
            if cuboid.supported_by not in ids:
                raise InvalidInput(
                    f"{cuboid.id} is supported_by {cuboid.supported_by!r}, which is no element "
                    "of the scene"
                )
            out.append(cuboid.supported_by)
            continue
        on = (gap[i] <= SUPPORT_TOLERANCE) & (plan[i] >= MIN_SUPPORT_OVERLAP) & below[i]
        on[i] = False
        choices = [(float(gap[i, j]), 0, int(j)) for j in np.flatnonzero(on)]
        floor_gap = abs(float(lo[i, 2]) - floor)
        if floor_gap <= SUPPORT_TOLERANCE:
            choices.append((floor_gap, 1, -1))
        if not choices:
            out.append(None)
            continue
        _, _, j = min(choices)
        out.append("floor" if j < 0 else objects[j].id)
    return out


def _touches(
    objects: tuple[Cuboid, ...], wall: Wall | ObliqueWall, floor: float, top: float
) -> NDArray[np.bool_]:
    """Which objects have a face within :data:`ATTACH_TOLERANCE` of ``wall``'s inner face."""
    lo = np.array([c.lo for c in objects])
    hi = np.array([c.hi for c in objects])
    if isinstance(wall, Wall):
        a = wall.axis_index
        gap = lo[:, a] - wall.offset if wall.inward > 0 else wall.offset - hi[:, a]
        along = np.minimum(hi[:, 1 - a], wall.end) - np.maximum(lo[:, 1 - a], wall.start)
        bottom = floor
    else:
        # The four plan corners of each box: their heights above the wall's plane
        # and their positions along it.
        corners = np.stack([lo[:, :2], np.c_[hi[:, 0], lo[:, 1]], hi[:, :2],
                            np.c_[lo[:, 0], hi[:, 1]]], axis=1)
        normal, start = np.asarray(wall.normal), np.asarray(wall.start)
        direction = (np.asarray(wall.end) - start) / wall.length
        gap = (corners @ normal - wall.offset).min(axis=1)
        t = (corners - start) @ direction
        along = np.minimum(t.max(axis=1), wall.length) - np.maximum(t.min(axis=1), 0.0)
        bottom, top = wall.bottom, wall.top
    rises = np.minimum(hi[:, 2], top) - np.maximum(lo[:, 2], bottom) > 0
    return np.asarray((np.abs(gap) <= ATTACH_TOLERANCE) & (along >= MIN_ATTACH_OVERLAP) & rises)


# --- the graph --------------------------------------------------------------------------------


def _confidence(element: Element) -> float:
    """As ``element_metadata``: an object's confidence, else the observed fraction."""
    if isinstance(element, Cuboid):
        return element.confidence
    return element.observed_fraction


def _observed(element: Element) -> tuple[bool, list[str]]:
    """Whether ``element`` was seen, and what was inferred (as ``element_metadata``)."""
    if isinstance(element, Cuboid):
        return element.observed_faces > 0, list(element.faces_inferred)
    observed = (bool(element.observed) if isinstance(element, Floor | Ceiling)
                else element.observed_fraction > 0)
    return observed, [] if observed else ["all"]


class _Writer:
    """Positions, directions and boxes in the frame of ``options.frame``, rounded."""

    def __init__(self, scene: Scene, options: ExportOptions) -> None:
        self.r = scene.frame.matrix
        self.aligned = options.frame == "aligned"

    def point(self, p_aligned: NDArray[np.float64]) -> Any:
        """Position(s) ``(..., 3)`` aligned -> the export frame, m (``R.T @ p``)."""
        p = np.asarray(p_aligned, dtype=np.float64)
        return _round(p if self.aligned else p @ self.r)

    def direction(self, d_aligned: NDArray[np.float64]) -> Any:
        d = np.asarray(d_aligned, dtype=np.float64)
        return _round(d if self.aligned else d @ self.r, DIRECTION_DECIMALS)

    def node(self, id_: str, layer: str, cls: str, box: Box, confidence: float,
             attributes: dict[str, Any], element: Element | None = None) -> dict[str, Any]:
        lo, hi = box
        size = hi - lo
        if not (size > 0).all():
            raise InvalidInput(f"{id_}: its box must have a positive size, got {size.tolist()} m")
        node: dict[str, Any] = {
            "id": id_, "layer": layer, "class": cls,
            "position": self.point(0.5 * (lo + hi)),
            "size": _round(size),
            "confidence": _round(confidence),
        }
        if element is not None:
            node["observed"], node["inferred"] = _observed(element)
        node["attributes"] = attributes
        return node


def build_graph(result: Reconstruction, options: ExportOptions) -> dict[str, Any]:
    """The scene graph document of ``result`` (see the module docstring).

    Parameters
    ----------
    result : Reconstruction
    options : ExportOptions
        ``frame`` (of every position) and ``include`` (which structure and
        object nodes) apply; ``wall_thickness`` is the walls' and slabs'.

    Returns
    -------
    dict
        JSON-ready, keys in a fixed order; valid by :func:`validate_graph_dict`.

    Raises
    ------
    InvalidInput
        When the scene has neither rooms nor a footprint, the walls' top is not
        above the floor, or an object's support is no element of the scene.
    """
    from manhattan_mesh.core.solids import wall_top  # reads the samples, no solid is built

    scene = result.scene
    t = float(options.wall_thickness)
    floor = scene.floor.height
    top = float(wall_top(result))
    if not top > floor:
        raise InvalidInput(f"the walls' top ({top:.3f} m) must lie above the floor ({floor:.3f} m)")
    write = _Writer(scene, options)
    rooms = scene_rooms(scene)
    footprint = np.asarray(scene.footprint if len(scene.footprint) >= 4
                           else [c for room in rooms for c in room.polygon], dtype=np.float64)

    # Structure and objects, whatever ``include`` says: they make the building's box
    # and the rooms' confidences.
    structure: list[tuple[Element, str, Box, dict[str, Any]]] = [
        (scene.floor, "floor", _bbox(footprint, floor - t, floor),
         {"inferred_from": scene.floor.inferred_from}),
    ]
    if scene.ceiling is not None:
        height = scene.ceiling.height
        structure.append((scene.ceiling, "ceiling", _bbox(footprint, height, height + t), {}))
    for wall in scene.walls:
        normal = np.zeros(3)
        normal[wall.axis_index] = wall.inward
        structure.append((wall, "wall", _wall_box(wall, floor, top, t), {
            "normal": write.direction(normal), "length": _round(wall.length),
            "height": _round(top - floor), "thickness": _round(t), "oblique": False,
        }))
    for oblique in scene.oblique_walls:
        structure.append((oblique, "wall",
                          _bbox(_oblique_corners(oblique, t), oblique.bottom, oblique.top), {
            "normal": write.direction(np.array([*oblique.normal, 0.0])),
            "length": _round(oblique.length), "height": _round(oblique.top - oblique.bottom),
            "thickness": _round(t), "oblique": True, "angle_deg": _round(oblique.angle_deg),
        }))
    confidence = {element.id: _confidence(element) for element, *_ in structure}

    room_boxes = [_bbox(np.asarray(room.polygon, dtype=np.float64), floor, top) for room in rooms]
    boxes = room_boxes + [box for _, _, box, _ in structure] + [(c.lo, c.hi) for c in scene.objects]
    building_box = (np.min([lo for lo, _ in boxes], axis=0),
                    np.max([hi for _, hi in boxes], axis=0))

    slabs = [scene.floor.id] + ([scene.ceiling.id] if scene.ceiling is not None else [])
    wall_ids = [w.id for w in scene.walls] + [w.id for w in scene.oblique_walls]
    bounded_by = {room.id: slabs + [w for w in wall_ids if w in set(room.walls)]
                  for room in rooms}

    nodes = [write.node(BUILDING_ID, "building", "building", building_box,
                        scene.frame.confidence, {})]
    for room, box in zip(rooms, room_boxes, strict=True):
        polygon = np.asarray(room.polygon, dtype=np.float64)
        outline = np.c_[polygon, np.full(len(polygon), floor)]
        around = [confidence[i] for i in bounded_by[room.id]]
        nodes.append(write.node(room.id, "room", "room", box, float(np.mean(around)), {
            "area": _round(polygon_area(tuple(room.polygon))), "outline": write.point(outline),
        }))
    with_structure = options.include in ("structure", "both")
    with_objects = options.include in ("objects", "both")
    if with_structure:
        for element, cls, box, attributes in structure:
            nodes.append(write.node(element.id, "structure", cls, box, confidence[element.id],
                                    attributes, element))
    objects = scene.objects
    if with_objects:
        for cuboid in objects:
            nodes.append(write.node(cuboid.id, "object", cuboid.label, (cuboid.lo, cuboid.hi),
                                    cuboid.confidence,
                                    {"shape": cuboid.shape,
                                     "observed_faces": list(cuboid.faces_observed)},
                                    cuboid))
    present = {node["id"] for node in nodes}

    edges: list[dict[str, str]] = []

    def edge(source: str, target: str, type_: str) -> None:
        if source in present and target in present:
            edges.append({"source": source, "target": target, "type": type_})

    for room in rooms:
        edge(BUILDING_ID, room.id, "contains")
    for element, *_ in structure:
        edge(BUILDING_ID, element.id, "contains")
    for cuboid, k in zip(objects, object_rooms(objects, rooms), strict=True):
        edge(rooms[int(k)].id, cuboid.id, "contains")
    for element, *_ in structure:
        for room in rooms:
            if element.id in bounded_by[room.id]:
                edge(element.id, room.id, "bounds")
    order = {room.id: k for k, room in enumerate(rooms)}
    for room in rooms:
        for other in room.neighbours:
            if order[other] > order[room.id]:
                edge(room.id, other, "adjacent")
    if objects:
        ids = {e.id for e in scene.elements}
        for cuboid, support in zip(objects, _supports(objects, floor, ids), strict=True):
            if support is not None:
                edge(cuboid.id, support, "supported_by")
        walls: list[Wall | ObliqueWall] = [*scene.walls, *scene.oblique_walls]
        touching = (np.stack([_touches(objects, w, floor, top) for w in walls], axis=1)
                    if walls else np.zeros((len(objects), 0), dtype=bool))
        for i, cuboid in enumerate(objects):
            for j, against in enumerate(walls):
                if touching[i, j] or cuboid.attached_to == against.id:
                    edge(cuboid.id, against.id, "attached_to")

    r = scene.frame.matrix
    return {
        "$schema": SCHEMA_ID,
        "format": FORMAT_NAME,
        "version": FORMAT_VERSION,
        "generator": "manhattan-mesh",
        "scene_schema_version": scene.schema_version,
        "units": "m",
        "frame": {
            "name": options.frame,
            "aligned_from_input": _round(r, DIRECTION_DECIMALS),
            "up": _round(r[2] if options.frame != "aligned" else np.eye(3)[2],
                         DIRECTION_DECIMALS),
            "box_axes": _round(r if options.frame != "aligned" else np.eye(3),
                               DIRECTION_DECIMALS),
        },
        "wall_thickness": _round(t),
        "tolerances": {"supported_by": SUPPORT_TOLERANCE, "attached_to": ATTACH_TOLERANCE},
        "layers": list(LAYERS),
        "nodes": nodes,
        "edges": edges,
    }


class SceneGraphExporter:
    """The layered 3-D scene graph, ``scene.graph.json`` (UTF-8, indent 2, deterministic)."""

    name: ClassVar[str] = "scenegraph"
    media_type: ClassVar[str] = "application/json"
    suffix: ClassVar[str] = ".graph.json"
    #: Boxes come from the scene and ``options.wall_thickness``: no solid is built.
    uses_solids: ClassVar[bool] = False

    def export(self, result: Reconstruction, solids: Solids, options: ExportOptions) -> bytes:
        document = build_graph(result, options)
        validate_graph_dict(document)
        text = json.dumps(document, indent=2, ensure_ascii=False, allow_nan=False)
        return (text + "\n").encode("utf-8")


__all__ = [
    "ATTACH_TOLERANCE",
    "BUILDING_ID",
    "DEFAULT_ROOM_ID",
    "EDGE_TYPES",
    "LAYERS",
    "SCHEMA_ID",
    "SUPPORT_TOLERANCE",
    "SceneGraphExporter",
    "build_graph",
    "load_schema",
    "validate_graph_dict",
]
