"""The exporter protocol, its options and what every mesh exporter shares (STYLE.md section 3).

An exporter is pure: a reconstruction and its solids in, bytes out. It opens
no file and no socket, and the same input gives the same bytes (no
timestamps, stable order), so golden tests can hold. The caller (CLI,
service) owns the I/O; :func:`render` builds the solids an export needs.

Mesh exporters go through :func:`export_items`: one :class:`ExportItem` per
element the options include, in scene order, with its vertices already in the
requested frame and the metadata every format carries (:func:`element_metadata`).
"""

from __future__ import annotations

from dataclasses import dataclass
from functools import lru_cache
from importlib import metadata
from typing import Any, ClassVar, Protocol, get_args

import numpy as np
from numpy.typing import NDArray

from manhattan_mesh.core.errors import InvalidInput
from manhattan_mesh.core.meshes import Solid, Solids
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
from manhattan_mesh.core.scene import (
    Ceiling,
    Cuboid,
    Element,
    Floor,
    ObliqueWall,
    Reconstruction,
    RoomOutline,
    Scene,
)

#: Display colour of each class (linear RGB in 0-1), shared by every mesh format.
CLASS_COLORS: dict[str, tuple[float, float, float]] = {
    "floor": (0.55, 0.45, 0.35),
    "ceiling": (0.85, 0.85, 0.82),
    "wall": (0.75, 0.75, 0.72),
    "object": (0.20, 0.45, 0.80),
}
@lru_cache(maxsize=1)
def generator() -> str:
    """What wrote a file, for the formats that say so (glTF ``asset.generator``, the IFC
    header's originating system): ``"manhattan-mesh <version>"``, the installed
    distribution's."""
    try:
        return f"manhattan-mesh {metadata.version('manhattan-mesh')}"
    except metadata.PackageNotFoundError:
        return "manhattan-mesh"


#: Colour of a class not in :data:`CLASS_COLORS` (a plugin's own label).
OTHER_COLOR = (0.6, 0.6, 0.6)
#: Id of the one room of a scene that lists no rooms (formats with rooms: scene graph, IFC).
DEFAULT_ROOM_ID = "room_0"


@dataclass(frozen=True, slots=True)
class ExportOptions:
    """What to export, and in which frame.

    Parameters
    ----------
    frame : "input", "aligned" or "world"
        Frame of exported geometry. ``"input"`` (the default) overlays the
        uploaded data; ``"aligned"`` is the Manhattan frame,
        ``p_aligned = R @ p_input`` (contract, "Frames and units"); ``"world"``
        is the world frame of a posed sequence's poses, which is a sequence's
        input frame (the same vertices as ``"input"``), and only a sequence
        has one (:func:`check_frame`; :func:`default_frame` picks it for one).
    include : "structure", "objects" or "both"
        Room structure (floor, ceiling, walls, oblique walls), objects, or both.
    detail : "cuboids" or "mesh"
        Objects as their cuboids, or as their detail meshes where they have one
        (the cuboid otherwise).
    mtl : bool
        OBJ only: write the OBJ and its MTL in a zip (True, the default), or
        the OBJ alone (False).
    wall_thickness : float
        Thickness of the wall solids and of the floor and ceiling slabs, m
        (0.01-1, default 0.1); they lie outside the room's interior.
    physics : bool
        USD only: give the solids collision shapes and the stage a physics
        scene (True, the default), or leave physics out (False).
    map_resolution : float
        Occupancy maps (``nav2``, ``rosbag``): cell size, m (0.005-1, default 0.05).
    robot_min_height, robot_max_height : float
        Occupancy maps: the robot's height band above the floor, m (default
        0.05-1.8); walls and objects reaching into it are obstacles.
    """

    frame: Frame = "input"
    include: Include = "both"
    detail: Detail = "cuboids"
    mtl: bool = True
    wall_thickness: float = DEFAULT_THICKNESS
    physics: bool = True
    map_resolution: float = DEFAULT_MAP_RESOLUTION
    robot_min_height: float = DEFAULT_ROBOT_MIN_HEIGHT
    robot_max_height: float = DEFAULT_ROBOT_MAX_HEIGHT

    def __post_init__(self) -> None:
        for name, kind in (("frame", Frame), ("include", Include), ("detail", Detail)):
            allowed = get_args(kind)
            value = getattr(self, name)
            if value not in allowed:
                raise InvalidInput(
                    f"export option {name} must be one of {', '.join(allowed)}, got {value!r}"
                )
        for name in ("mtl", "physics"):
            if not isinstance(getattr(self, name), bool):
                raise InvalidInput(f"export option {name} must be true or false, "
                                   f"got {getattr(self, name)!r}")
        for name, low, high in (("wall_thickness", MIN_THICKNESS, MAX_THICKNESS),
                                ("map_resolution", MIN_MAP_RESOLUTION, MAX_MAP_RESOLUTION),
                                ("robot_min_height", 0.0, MAX_ROBOT_HEIGHT),
                                ("robot_max_height", 0.0, MAX_ROBOT_HEIGHT)):
            value = getattr(self, name)
            if (isinstance(value, bool) or not isinstance(value, int | float)
                    or not low <= value <= high):
                raise InvalidInput(f"export option {name} must be a number of metres in "
                                   f"{low}-{high}, got {value!r}")
        if self.robot_min_height >= self.robot_max_height:
            raise InvalidInput(
                f"export option robot_min_height must be below robot_max_height, got "
                f"{self.robot_min_height} and {self.robot_max_height}")


class Exporter(Protocol):
    """A format writer: ``export`` returns the file's bytes.

    Attributes
    ----------
    name : str
        Registry key, lower case (``"glb"``).
    media_type : str
        MIME type of the bytes (``"model/gltf-binary"``).
    suffix : str
        File name suffix with its dot (``".glb"``).
    uses_solids : bool, optional
        False for formats that never look at the solids (``json``,
        ``labels``), so :func:`render` does not build them. True when absent.
    stem : str, optional
        Stem of the file name callers save it under (``"labels"`` ->
        ``labels.npy``); ``"scene"`` when absent.

    An exporter whose media type or suffix depends on the options (OBJ alone,
    or zipped with its MTL) also has ``media_type_for(options)`` and
    ``suffix_for(options)``; :func:`media_type` and :func:`file_name` ask it.
    """

    name: ClassVar[str]
    media_type: ClassVar[str]
    suffix: ClassVar[str]

    def export(self, result: Reconstruction, solids: Solids, options: ExportOptions) -> bytes:
        """The exported file's bytes; deterministic for a given input."""
        ...


def media_type(exporter: Exporter, options: ExportOptions) -> str:
    """The media type of ``exporter``'s bytes under ``options``."""
    pick = getattr(exporter, "media_type_for", None)
    return str(pick(options)) if callable(pick) else exporter.media_type


def file_name(exporter: Exporter, options: ExportOptions | None = None) -> str:
    """The file name an export is saved under: ``scene.glb``, ``labels.npy``, ``scene.obj.zip``."""
    pick = getattr(exporter, "suffix_for", None)
    options = options if options is not None else ExportOptions()
    suffix = str(pick(options)) if callable(pick) else exporter.suffix
    return f"{getattr(exporter, 'stem', 'scene')}{suffix}"


def render(
    exporter: Exporter,
    result: Reconstruction,
    options: ExportOptions,
    solids: Solids | None = None,
) -> bytes:
    """``exporter``'s bytes for ``result``, building the solids it needs when not given.

    Raises
    ------
    SolidFailed
        When a solid cannot be built watertight (nothing is written then).
    """
    check_frame(result, options)
    if solids is None:
        solids = solids_for(result, options) if uses_solids(exporter) else Solids((), ())
    return exporter.export(result, solids, options)


def is_sequence_result(result: Reconstruction) -> bool:
    """Whether ``result`` is a map fused from a posed sequence (its input frame is the world)."""
    return result.scene.input.sequence is not None


def single_input(result: Reconstruction) -> str:
    """What a reconstruction that is not a posed sequence's map was made of, for messages:
    ``"depth map"`` or ``"point cloud"``."""
    return "depth map" if result.scene.input.kind == "depth" else "point cloud"


def default_frame(result: Reconstruction) -> Frame:
    """The frame exports are in when none is asked for: ``"world"`` for a posed sequence
    (the frame of its poses), ``"input"`` for anything else."""
    return "world" if is_sequence_result(result) else "input"


def check_frame(result: Reconstruction, options: ExportOptions) -> None:
    """Raise ``InvalidInput`` for ``frame="world"`` on what is not a posed sequence's map."""
    if options.frame == "world" and not is_sequence_result(result):
        source = result.scene.input.source
        raise InvalidInput(
            f"frame=world needs a posed sequence (the world frame is its poses'), but this "
            f"reconstruction is of one {single_input(result)}"
            f"{f' ({source})' if source else ''}, "
            "which has no world frame; use frame=input (its own frame) or frame=aligned")


def uses_solids(exporter: Exporter) -> bool:
    """Whether ``exporter`` looks at the solids (``uses_solids``, True when absent)."""
    return bool(getattr(exporter, "uses_solids", True))


def solids_for(result: Reconstruction, options: ExportOptions) -> Solids:
    """The solids ``options`` call for: their wall thickness, detail meshes for ``detail=mesh``."""
    from manhattan_mesh.core.solids import (
        build_solids,  # manifold3d, only for formats that use solids
    )

    return build_solids(result, thickness=options.wall_thickness,
                        detail=options.detail == "mesh")


@dataclass(frozen=True, slots=True, eq=False)
class ExportItem:
    """One element to write.

    Parameters
    ----------
    element : Floor, Ceiling, Wall, ObliqueWall or Cuboid
    solid : Solid
    vertices : (V, 3) float64, m, in the frame ``options.frame`` names
    triangles : (F, 3) int32, counter-clockwise seen from outside
    metadata : dict
        :func:`element_metadata`: JSON-ready id, class, dimensions, confidence,
        observed and inferred parts.
    """

    element: Element
    solid: Solid
    vertices: NDArray[np.float64]
    triangles: NDArray[np.int32]
    metadata: dict[str, Any]

    @property
    def id(self) -> str:
        return self.solid.element_id

    @property
    def label(self) -> str:
        return self.solid.label


def _dimensions(solid: Solid) -> list[float]:
    v = solid.mesh.vertices_aligned
    return [round(float(d), 6) for d in v.max(axis=0) - v.min(axis=0)]


def element_metadata(element: Element, solid: Solid) -> dict[str, Any]:
    """What every format attaches to an element (glTF extras, USD customData, OBJ comments).

    Keys: ``id``, ``class``, ``kind`` (slab, wall, cuboid or detail),
    ``dimensions`` (aligned x, y, z extent of the solid, m), ``volume`` (m^3),
    ``confidence`` (0-1: an object's cuboid confidence; for the floor, the
    ceiling and the walls the fraction of their surface that was observed),
    ``observed`` (bool) and ``inferred`` (the faces that were completed for an
    object, ``["all"]`` for an unobserved structure element, else ``[]``).
    The floor also carries ``inferred_from`` (what an unobserved floor's
    height was inferred from: ``walls``, ``objects`` or ``samples``; None when
    observed); an oblique wall ``normal`` (aligned (x, y), into the room) and
    ``angle_deg`` (to the nearest aligned axis). Objects also carry
    ``observed_faces``, ``supported_by``, ``attached_to`` and ``shape``.
    """
    meta: dict[str, Any] = {
        "id": solid.element_id,
        "class": solid.label,
        "kind": solid.kind,
        "dimensions": _dimensions(solid),
        "volume": round(solid.volume, 9),
    }
    if isinstance(element, Cuboid):
        meta.update(
            confidence=element.confidence,
            observed=bool(element.observed_faces > 0),
            observed_faces=list(element.faces_observed),
            inferred=list(element.faces_inferred),
            supported_by=element.supported_by,
            attached_to=element.attached_to,
            shape=element.shape,
        )
    elif isinstance(element, Floor | Ceiling):
        observed = bool(element.observed)
        meta.update(
            confidence=element.observed_fraction,
            observed=observed,
            inferred=[] if observed else ["all"],
        )
        if isinstance(element, Floor):
            meta.update(inferred_from=element.inferred_from)
    else:
        fraction = element.observed_fraction
        meta.update(
            confidence=fraction, observed=fraction > 0, inferred=[] if fraction > 0 else ["all"]
        )
        if isinstance(element, ObliqueWall):
            meta.update(
                normal=[round(float(v), 9) for v in element.normal],
                angle_deg=round(element.angle_deg, 6),
            )
    return meta


def export_items(
    result: Reconstruction, solids: Solids, options: ExportOptions
) -> tuple[ExportItem, ...]:
    """The elements ``options`` include, in scene order, geometry in ``options.frame``."""
    check_frame(result, options)
    scene = result.scene
    chosen: list[Solid] = []
    if options.include in ("structure", "both"):
        chosen.extend(solids.structure)
    if options.include in ("objects", "both"):
        chosen.extend(solids.objects(options.detail == "mesh"))
    by_id = {e.id: e for e in scene.elements}
    r = scene.frame.matrix
    items = []
    for solid in chosen:
        element = by_id.get(solid.element_id)
        if element is None:
            raise InvalidInput(f"solid {solid.element_id!r} belongs to no element of the scene")
        items.append(
            ExportItem(
                element, solid, solid.mesh.vertices(options.frame, r), solid.mesh.triangles,
                element_metadata(element, solid),
            )
        )
    return tuple(items)


def aligned_from_export(result: Reconstruction, options: ExportOptions) -> NDArray[np.float64]:
    """The rotation from the frame ``options.frame`` names to the aligned frame (z up), (3, 3).

    ``R`` (``frame.aligned_from_input``, row 2 the estimated up) for
    ``frame="input"`` (and ``"world"``, a sequence's input frame), the identity for
    ``frame="aligned"``. Formats whose
    viewers show world coordinates (glTF, USD) put it on their root, so that
    every export stands upright whatever the input's own axes were (a depth
    frame's camera frame is y down, z forward), while the vertices stay in
    ``options.frame`` and overlay the input.
    """
    if options.frame == "aligned":
        return np.eye(3)
    return result.scene.frame.matrix


def rotation_quaternion(rotation: NDArray[np.float64]) -> tuple[float, float, float, float]:
    """The unit quaternion ``(x, y, z, w)``, ``w >= 0``, of a (3, 3) rotation (column vectors).

    A matrix that is orthonormal only within the contract's 1e-6 gives the
    quaternion of its nearest rotation (scipy's ``Rotation.from_matrix``), so
    the result is always a rigid turn.
    """
    from scipy.spatial.transform import Rotation  # only the exporters that need it pay for it

    x, y, z, w = (float(v) for v in Rotation.from_matrix(rotation).as_quat(canonical=True))
    return x, y, z, w


def scene_metadata(
    result: Reconstruction, solids: Solids, options: ExportOptions
) -> dict[str, Any]:
    """What a format attaches to its root: schema version, frame, rotation, thickness."""
    scene = result.scene
    return {
        "generator": "manhattan-mesh",
        "schema_version": scene.schema_version,
        "units": "m",
        "frame": options.frame,
        "aligned_from_input": [list(row) for row in scene.frame.aligned_from_input],
        "up": [float(v) for v in scene.frame.matrix[2]] if options.frame != "aligned"
        else [0.0, 0.0, 1.0],
        "wall_thickness": solids.thickness,
        "include": options.include,
        "detail": options.detail,
    }


# --- rooms, for the formats that have them (scene graph, IFC) ---------------------------------


def scene_rooms(scene: Scene) -> tuple[RoomOutline, ...]:
    """The scene's rooms; for a scene without rooms, one room :data:`DEFAULT_ROOM_ID` whose
    outline is the footprint, with every wall and oblique wall around it.

    Raises
    ------
    InvalidInput
        When the scene has neither rooms nor a footprint, or an element is
        called :data:`DEFAULT_ROOM_ID`.
    """
    if scene.rooms:
        return scene.rooms
    if len(scene.footprint) < 4:
        raise InvalidInput(
            f"the scene has no rooms and no footprint ({len(scene.footprint)} corners), so "
            "its room has no outline"
        )
    if DEFAULT_ROOM_ID in {e.id for e in scene.elements}:
        raise InvalidInput(f"an element is called {DEFAULT_ROOM_ID!r}, the id of the scene's room")
    walls = tuple(w.id for w in scene.walls) + tuple(w.id for w in scene.oblique_walls)
    return (RoomOutline(DEFAULT_ROOM_ID, scene.footprint, walls),)


def in_polygon(points: NDArray[np.float64], polygon: NDArray[np.float64]) -> NDArray[np.bool_]:
    """Whether each point lies inside a polygon (even-odd rule).

    Parameters
    ----------
    points : (K, 2) float64, aligned x, y, m
    polygon : (P, 2) float64, aligned x, y, m
    """
    x, y = points[:, 0, None], points[:, 1, None]
    x0, y0 = polygon[:, 0], polygon[:, 1]
    x1, y1 = np.roll(x0, -1), np.roll(y0, -1)
    straddles = (y0 > y) != (y1 > y)
    dy = np.where(y1 != y0, y1 - y0, 1.0)
    crossing = x < x0 + (x1 - x0) * (y - y0) / dy
    return np.asarray(np.count_nonzero(straddles & crossing, axis=1) % 2 == 1)


def polygon_distance(
    points: NDArray[np.float64], polygon: NDArray[np.float64]
) -> NDArray[np.float64]:
    """Distance from each point to a polygon's boundary, (K,) float64, m.

    Parameters
    ----------
    points : (K, 2) float64, aligned x, y, m
    polygon : (P, 2) float64, aligned x, y, m
    """
    a = polygon[None, :, :]
    ab = np.roll(polygon, -1, axis=0)[None, :, :] - a
    ap = points[:, None, :] - a
    along = np.clip(np.sum(ap * ab, axis=2) / np.maximum(np.sum(ab * ab, axis=2), 1e-18), 0, 1)
    gap = ap - along[..., None] * ab
    return np.asarray(np.sqrt(np.sum(gap * gap, axis=2)).min(axis=1))


def object_rooms(
    objects: tuple[Cuboid, ...], rooms: tuple[RoomOutline, ...]
) -> NDArray[np.int64]:
    """Index into ``rooms`` of the room holding each object, (M,) int64.

    The first room whose outline holds the object's centre (aligned x, y);
    an object outside every outline goes to the nearest room.
    """
    if not objects:
        return np.zeros(0, dtype=np.int64)
    centres = np.array([c.center for c in objects], dtype=np.float64)[:, :2]
    polygons = [np.asarray(room.polygon, dtype=np.float64) for room in rooms]
    inside = np.stack([in_polygon(centres, p) for p in polygons], axis=1)
    distance = np.stack([polygon_distance(centres, p) for p in polygons], axis=1)
    return np.where(inside.any(axis=1), inside.argmax(axis=1), distance.argmin(axis=1))
