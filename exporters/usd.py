"""USD: ``.usda`` (text), ``.usdc`` (binary crate) and ``.usdz`` (zip package), via usd-core.

References: the USD documentation (https://openusd.org/release/index.html), the
``UsdGeomMesh`` schema (https://openusd.org/release/api/class_usd_geom_mesh.html),
stage metrics (https://openusd.org/release/api/group___usd_geom_up_axis__group.html,
https://openusd.org/release/api/group___usd_geom_linear_units__group.html),
``UsdSemanticsLabelsAPI`` (https://openusd.org/release/api/usd_semantics_page_front.html),
``UsdPreviewSurface`` (https://openusd.org/release/spec_usdpreviewsurface.html),
``UsdPhysics`` (https://openusd.org/release/api/usd_physics_page_front.html) and the
usdz specification (https://openusd.org/release/spec_usdz.html).

Frames and units. Points are written exactly as :func:`exporters.base.export_items`
gives them, in the frame ``options.frame`` names, so they overlay the input by
default. The stage declares ``metersPerUnit = 1`` (metres, as everywhere in
the project) and ``upAxis = "Z"``, and the default prim ``/Room`` carries the
turn that makes that true in world coordinates: for ``frame="input"`` one
``xformOp:orient`` (double precision) with the rotation ``R`` of the scene's
``frame.rotation`` (``p_aligned = R @ p_input``, row 2 the estimated up), so
``p_world = R @ p_input`` and world +Z is up whatever the input's own axes
were (a depth frame's camera frame is x right, y down, z forward); for
``frame="aligned"`` no transform at all, the points being upright already.
Either way the world coordinates are the aligned frame's, and a client that
reads points relative to ``/Room`` gets the exported frame's back. No other
prim carries a transform. ``customData`` on the default prim records the
scene metadata of :func:`exporters.base.scene_metadata`, ``aligned_from_input``
(``R``, row by row as in the contract) and ``up`` in the exported frame among it.

Physics (``options.physics``, the default; ``--no-physics`` or ``physics=false``
leave all of it out). Every element's Mesh is a static collider:
``UsdPhysics.CollisionAPI`` and ``UsdPhysics.MeshCollisionAPI`` with
``physics:approximation`` by solid kind (:data:`COLLIDER_APPROXIMATION`):
``none`` (its own triangles) for the floor and ceiling slabs, the walls and
the detail meshes, ``boundingCube`` for a cuboid. No prim has a
``RigidBodyAPI``: a reconstruction is a map, and a collider without a body is
static (a user who wants an object to move adds the body, and for a detail
mesh a convex approximation, which dynamic bodies need). The stage gets
``kilogramsPerUnit = 1`` and a ``UsdPhysics.Scene`` at ``/PhysicsScene`` with
gravity direction (0, 0, -1), world -Z, and magnitude 9.81 (m/s^2, stage
units). That prim sits beside ``/Room``, not under it: opening the file gives
a simulator its scene, while referencing the asset (which follows the default
prim) into a world that has its own physics scene brings no second one.

The stage::

    /Room                     Xform, default prim, kind "component", customData: scene metadata,
                              xformOp:orient = R (frame "input"), none (frame "aligned")
        Structure             Xform: floor, ceiling, walls, oblique walls, in scene order
            floor             Mesh, named by the element id; a collider with physics
            wall_0 ...
        Objects               Xform: the objects, in scene order
            object_0 ...
        Looks                 Scope: one UsdPreviewSurface material per class
    /PhysicsScene             PhysicsScene: gravity -Z, 9.81 m/s^2 (only with physics)

Every element is a ``UsdGeom.Mesh`` named by its id (contract: "the same
string in every export"): triangles counter-clockwise seen from outside
(``orientation = "rightHanded"``), ``subdivisionScheme = "none"``,
``doubleSided = false``, one normal per triangle (``uniform``), the class
colour as ``primvars:displayColor``, the class material bound through
``UsdShade.MaterialBindingAPI``, and ``customData`` =
:func:`exporters.base.element_metadata` (USD has no null: keys whose value is
None are left out). The class is written twice: ``UsdSemantics.LabelsAPI``
with the instance (taxonomy) ``"class"``, which Isaac Sim 4.5 and later read
(``isaacsim.core.utils.semantics.add_labels``), and the older Isaac Sim
``SemanticsAPI:Semantics`` (``omni.isaac.core.utils.semantics.add_update_semantics``):
``semantic:Semantics:params:semanticType = "class"`` and
``semantic:Semantics:params:semanticData = <class>``, both strings. That
schema ships with Isaac Sim, not with usd-core, so its attributes are authored
by name and its name is listed in ``apiSchemas`` the way ``SemanticsAPI.Apply``
lists it (usd-core ignores a schema it does not know).

Media types: ``model/vnd.usdz+zip`` and ``model/vnd.usda`` are registered with
IANA (by Pixar); the binary crate has no registration, so ``.usdc`` is served
as ``model/vnd.usd``, the subtype of the format's generic ``.usd`` name.

The bytes are deterministic: the text layer is rendered by Sdf in sorted
order; the crate and the package are written in a temporary directory that is
removed before returning, and the zip entries' DOS timestamps (which Sdf
takes from the file's modification time) are set to 1980-01-01 00:00.
"""

from __future__ import annotations

import struct
import tempfile
from collections.abc import Iterable, Mapping
from pathlib import Path
from typing import Any, ClassVar

import numpy as np
from numpy.typing import NDArray
from pxr import Gf, Kind, Sdf, Tf, Usd, UsdGeom, UsdPhysics, UsdSemantics, UsdShade, Vt

from manhattan_mesh.core.errors import InvalidInput
from manhattan_mesh.core.meshes import Solids
from manhattan_mesh.core.scene import Cuboid, Reconstruction
from manhattan_mesh.exporters.base import (
    CLASS_COLORS,
    OTHER_COLOR,
    ExportItem,
    ExportOptions,
    aligned_from_export,
    export_items,
    rotation_quaternion,
    scene_metadata,
)

#: Name of the default prim, the room's root.
ROOT_NAME = "Room"
#: Groups under the root: floor, ceiling and walls; objects; materials.
STRUCTURE_NAME = "Structure"
OBJECTS_NAME = "Objects"
LOOKS_NAME = "Looks"
#: The physics scene, a root prim beside ``/Room`` (not under it: see the module docstring).
PHYSICS_SCENE_PATH = Sdf.Path("/PhysicsScene")
#: Gravity: along -Z (the stage's up axis, which the root's orient makes the estimated
#: up), standard gravity in m/s^2, i.e. stage units with ``metersPerUnit = 1``.
GRAVITY_DIRECTION = (0.0, 0.0, -1.0)
GRAVITY_MAGNITUDE = 9.81
#: ``physics:approximation`` of each solid kind (``Solid.kind``): the floor and ceiling
#: slabs, the walls and the detail meshes collide as their own triangles ("none": exact,
#: for static colliders), a cuboid as its bounding box, which it is.
COLLIDER_APPROXIMATION: dict[str, str] = {
    "slab": UsdPhysics.Tokens.none,
    "wall": UsdPhysics.Tokens.none,
    "detail": UsdPhysics.Tokens.none,
    "cuboid": UsdPhysics.Tokens.boundingCube,
}
#: Instance name (taxonomy) of the ``UsdSemantics.LabelsAPI`` holding the class.
LABELS_TAXONOMY = "class"
#: Isaac Sim's older semantics: schema instance, and its two string attributes.
ISAAC_SEMANTICS_SCHEMA = "SemanticsAPI:Semantics"
ISAAC_SEMANTIC_TYPE = "semantic:Semantics:params:semanticType"
ISAAC_SEMANTIC_DATA = "semantic:Semantics:params:semanticData"
#: Name of the root layer inside a usdz package (its first entry).
PACKAGE_ROOT_LAYER = "room.usdc"
#: UsdPreviewSurface roughness and metallic of every class material (matte, dielectric).
MATERIAL_ROUGHNESS = 0.8
MATERIAL_METALLIC = 0.0
#: Fixed DOS time and date of every usdz entry: 1980-01-01 00:00:00, the DOS epoch
#: (date bits: years since 1980 << 9 | month << 5 | day; time 0 is midnight).
_ZIP_DOS_TIME = 0
_ZIP_DOS_DATE = (0 << 9) | (1 << 5) | 1
_INT32 = (-(2**31), 2**31 - 1)


def _usd_value(value: Any, where: str) -> Any:
    """``value`` (JSON-like metadata) as a value USD stores in a dictionary; None is not allowed.

    Lists become typed arrays (string, bool, int or double); a list of three
    rows of three numbers (a rotation) becomes a ``Gf.Matrix3d``, row by row;
    an empty list becomes an empty string array.
    """
    if isinstance(value, np.generic):
        value = value.item()
    if isinstance(value, bool | str | float):
        return value
    if isinstance(value, int):
        if not _INT32[0] <= value <= _INT32[1]:
            return float(value)
        return value
    if isinstance(value, Mapping):
        return _usd_dict(value, where)
    if isinstance(value, list | tuple | np.ndarray):
        items = [v.item() if isinstance(v, np.generic) else v for v in value]
        if not items or all(isinstance(v, str) for v in items):
            return Vt.StringArray(items)
        if all(isinstance(v, bool) for v in items):
            return Vt.BoolArray(items)
        if all(isinstance(v, int) and not isinstance(v, bool) for v in items) and all(
            _INT32[0] <= v <= _INT32[1] for v in items
        ):
            return Vt.IntArray(items)
        if all(isinstance(v, int | float) and not isinstance(v, bool) for v in items):
            return Vt.DoubleArray([float(v) for v in items])
        if len(items) == 3 and all(
            isinstance(row, list | tuple)
            and len(row) == 3
            and all(isinstance(v, int | float) and not isinstance(v, bool) for v in row)
            for row in items
        ):
            return Gf.Matrix3d(*(float(v) for row in items for v in row))
    raise InvalidInput(f"{where}: {value!r} has no USD value type")


def _usd_dict(metadata: Mapping[str, Any], where: str) -> dict[str, Any]:
    """``metadata`` for ``customData``: values converted, None values left out (USD has no null)."""
    return {
        str(key): _usd_value(value, f"{where}[{key!r}]")
        for key, value in metadata.items()
        if value is not None
    }


def _prim_name(element_id: str) -> str:
    """``element_id`` itself, which the contract makes the prim name; it must be one."""
    if not Sdf.Path.IsValidIdentifier(element_id):
        raise InvalidInput(
            f"element id {element_id!r} is not a valid USD prim name (letters, digits and "
            "underscores, not starting with a digit), so it cannot name its prim"
        )
    return element_id


def _define_materials(
    stage: Usd.Stage, looks: Sdf.Path, labels: Iterable[str]
) -> dict[str, UsdShade.Material]:
    """One UsdPreviewSurface material per class, in order of first use, under ``looks``."""
    materials: dict[str, UsdShade.Material] = {}
    used: set[str] = set()
    for label in labels:
        if label in materials:
            continue
        name = Tf.MakeValidIdentifier(label)
        while name in used:  # two plugin labels that sanitise alike
            name += "_"
        used.add(name)
        material = UsdShade.Material.Define(stage, looks.AppendChild(name))
        shader = UsdShade.Shader.Define(stage, material.GetPath().AppendChild("PreviewSurface"))
        shader.CreateIdAttr("UsdPreviewSurface")
        color = CLASS_COLORS.get(label, OTHER_COLOR)
        shader.CreateInput("diffuseColor", Sdf.ValueTypeNames.Color3f).Set(Gf.Vec3f(*color))
        shader.CreateInput("roughness", Sdf.ValueTypeNames.Float).Set(MATERIAL_ROUGHNESS)
        shader.CreateInput("metallic", Sdf.ValueTypeNames.Float).Set(MATERIAL_METALLIC)
        surface = shader.CreateOutput("surface", Sdf.ValueTypeNames.Token)
        material.CreateSurfaceOutput().ConnectToSource(surface)
        material.GetPrim().SetCustomData({"class": label})
        materials[label] = material
    return materials


def _triangle_normals(
    vertices: NDArray[np.float32], triangles: NDArray[np.int32]
) -> NDArray[np.float32]:
    """Unit normal of every triangle, (F, 3) float32, outward (counter-clockwise from outside)."""
    a, b, c = (vertices[triangles[:, k]].astype(np.float64) for k in range(3))
    n = np.cross(b - a, c - a)
    length = np.linalg.norm(n, axis=1, keepdims=True)
    return (n / np.where(length > 0, length, 1.0)).astype(np.float32)


def _define_mesh(
    stage: Usd.Stage, path: Sdf.Path, item: ExportItem, material: UsdShade.Material,
    physics: bool,
) -> None:
    """The element's Mesh prim at ``path``: geometry, semantics, material, metadata and,
    with ``physics``, its static collider."""
    points = np.ascontiguousarray(item.vertices, dtype=np.float32)
    triangles = np.ascontiguousarray(item.triangles, dtype=np.int32)
    mesh = UsdGeom.Mesh.Define(stage, path)
    usd_points = Vt.Vec3fArray.FromNumpy(points)
    mesh.CreatePointsAttr(usd_points)
    mesh.CreateFaceVertexCountsAttr(Vt.IntArray.FromNumpy(np.full(len(triangles), 3, np.int32)))
    mesh.CreateFaceVertexIndicesAttr(Vt.IntArray.FromNumpy(triangles.ravel()))
    mesh.CreateExtentAttr(UsdGeom.PointBased.ComputeExtent(usd_points))
    mesh.CreateOrientationAttr(UsdGeom.Tokens.rightHanded)
    mesh.CreateSubdivisionSchemeAttr(UsdGeom.Tokens.none)
    mesh.CreateDoubleSidedAttr(False)
    mesh.CreateNormalsAttr(Vt.Vec3fArray.FromNumpy(_triangle_normals(points, triangles)))
    mesh.SetNormalsInterpolation(UsdGeom.Tokens.uniform)
    color = CLASS_COLORS.get(item.label, OTHER_COLOR)
    mesh.CreateDisplayColorPrimvar(UsdGeom.Tokens.constant).Set(Vt.Vec3fArray([Gf.Vec3f(*color)]))

    prim = mesh.GetPrim()
    UsdSemantics.LabelsAPI.Apply(prim, LABELS_TAXONOMY).CreateLabelsAttr(
        Vt.TokenArray([item.label])
    )
    # Isaac Sim's SemanticsAPI.Apply(prim, "Semantics") + its two string attributes.
    prim.AddAppliedSchema(ISAAC_SEMANTICS_SCHEMA)
    prim.CreateAttribute(ISAAC_SEMANTIC_TYPE, Sdf.ValueTypeNames.String, custom=False).Set(
        LABELS_TAXONOMY
    )
    prim.CreateAttribute(ISAAC_SEMANTIC_DATA, Sdf.ValueTypeNames.String, custom=False).Set(
        item.label
    )
    UsdShade.MaterialBindingAPI.Apply(prim).Bind(material)
    prim.SetCustomData(_usd_dict(item.metadata, item.id))
    if physics:
        # A collider with no rigid body is static: what a map of a room is.
        UsdPhysics.CollisionAPI.Apply(prim).CreateCollisionEnabledAttr(True)
        UsdPhysics.MeshCollisionAPI.Apply(prim).CreateApproximationAttr(
            COLLIDER_APPROXIMATION[item.solid.kind]
        )


def _define_physics_scene(stage: Usd.Stage) -> None:
    """``/PhysicsScene``: gravity along -Z at 9.81 m/s^2, masses in kilograms."""
    UsdPhysics.SetStageKilogramsPerUnit(stage, UsdPhysics.MassUnits.kilograms)
    scene = UsdPhysics.Scene.Define(stage, PHYSICS_SCENE_PATH)
    scene.CreateGravityDirectionAttr(Gf.Vec3f(*GRAVITY_DIRECTION))
    scene.CreateGravityMagnitudeAttr(GRAVITY_MAGNITUDE)


def build_stage(result: Reconstruction, solids: Solids, options: ExportOptions) -> Usd.Stage:
    """The in-memory stage every USD flavour writes (see the module docstring).

    Parameters
    ----------
    result : Reconstruction
    solids : Solids
    options : ExportOptions
        ``frame``, ``include`` and ``detail`` select the geometry; ``physics``
        adds the colliders and the physics scene; ``mtl`` does not apply.

    Returns
    -------
    Usd.Stage
        Z up, metres, default prim ``/Room``; points in ``options.frame``, which
        the root's orient turns to the aligned frame (world +Z up).

    Raises
    ------
    InvalidInput
        When an element id is not a valid prim name.
    """
    items = export_items(result, solids, options)
    stage = Usd.Stage.CreateInMemory()
    UsdGeom.SetStageUpAxis(stage, UsdGeom.Tokens.z)
    UsdGeom.SetStageMetersPerUnit(stage, UsdGeom.LinearUnits.meters)
    root = UsdGeom.Xform.Define(stage, Sdf.Path.absoluteRootPath.AppendChild(ROOT_NAME))
    stage.SetDefaultPrim(root.GetPrim())
    # One referenceable asset with no models inside it: a component.
    Usd.ModelAPI(root.GetPrim()).SetKind(Kind.Tokens.component)
    root.GetPrim().SetCustomData(_usd_dict(scene_metadata(result, solids, options), ROOT_NAME))
    if options.frame != "aligned":  # input, or a sequence's world (its input frame)
        # World = R @ input: the estimated up becomes the stage's +Z (module docstring).
        x, y, z, w = rotation_quaternion(aligned_from_export(result, options))
        root.AddOrientOp(UsdGeom.XformOp.PrecisionDouble).Set(Gf.Quatd(w, x, y, z))
    if options.physics:
        _define_physics_scene(stage)
    if not items:
        return stage

    def group_of(item: ExportItem) -> str:
        return OBJECTS_NAME if isinstance(item.element, Cuboid) else STRUCTURE_NAME

    # Groups first, then Looks: traversal meets the meshes in scene order.
    groups = {
        name: UsdGeom.Xform.Define(stage, root.GetPath().AppendChild(name)).GetPath()
        for name in dict.fromkeys(group_of(item) for item in items)
    }
    looks = UsdGeom.Scope.Define(stage, root.GetPath().AppendChild(LOOKS_NAME)).GetPath()
    materials = _define_materials(stage, looks, (item.label for item in items))
    for item in items:
        path = groups[group_of(item)].AppendChild(_prim_name(item.id))
        _define_mesh(stage, path, item, materials[item.label], options.physics)
    return stage


def _with_fixed_zip_times(data: bytes) -> bytes:
    """The zip ``data`` with every entry's DOS time and date set to 1980-01-01 00:00.

    Sdf's zip writer stamps each entry with its file's modification time (in
    local time); nothing else in the package varies between runs.
    """
    patched = bytearray(data)
    stamp = struct.pack("<HH", _ZIP_DOS_TIME, _ZIP_DOS_DATE)
    end = patched.rfind(b"PK\x05\x06")  # end of central directory record
    if end < 0:
        raise RuntimeError("the usdz package has no end of central directory record")
    n_entries, _, directory = struct.unpack_from("<HII", patched, end + 10)
    offset = directory
    for _ in range(n_entries):
        if patched[offset : offset + 4] != b"PK\x01\x02":
            raise RuntimeError(f"the usdz central directory is malformed at byte {offset}")
        patched[offset + 12 : offset + 16] = stamp
        n_name, n_extra, n_comment = struct.unpack_from("<HHH", patched, offset + 28)
        (local,) = struct.unpack_from("<I", patched, offset + 42)
        if patched[local : local + 4] != b"PK\x03\x04":
            raise RuntimeError(f"the usdz entry at byte {local} has no local header")
        patched[local + 10 : local + 14] = stamp
        offset += 46 + n_name + n_extra + n_comment
    return bytes(patched)


def _crate_and_package(stage: Usd.Stage, package: bool) -> bytes:
    """The stage's root layer as usdc bytes, or as a usdz package holding that usdc."""
    with tempfile.TemporaryDirectory(prefix="manhattan-mesh-usd-") as tmp:
        layer_path = Path(tmp) / PACKAGE_ROOT_LAYER
        if not stage.GetRootLayer().Export(str(layer_path)):
            raise OSError(f"usd-core could not write {layer_path}")
        if not package:
            return layer_path.read_bytes()
        package_path = Path(tmp) / "room.usdz"
        writer = Sdf.ZipFileWriter.CreateNew(str(package_path))
        # The first (here the only) file of a usdz is its root layer (usdz spec).
        if not writer.AddFile(str(layer_path), PACKAGE_ROOT_LAYER):
            raise OSError(f"usd-core could not add {layer_path} to {package_path}")
        if not writer.Save():
            raise OSError(f"usd-core could not write {package_path}")
        return _with_fixed_zip_times(package_path.read_bytes())


class UsdaExporter:
    """USD text layer (``#usda 1.0``), UTF-8."""

    name: ClassVar[str] = "usda"
    media_type: ClassVar[str] = "model/vnd.usda"
    suffix: ClassVar[str] = ".usda"

    def export(self, result: Reconstruction, solids: Solids, options: ExportOptions) -> bytes:
        stage = build_stage(result, solids, options)  # keep it: the layer dies with it
        text: str = stage.GetRootLayer().ExportToString()
        return text.encode("utf-8")


class UsdcExporter:
    """USD binary crate layer (``PXR-USDC``)."""

    name: ClassVar[str] = "usdc"
    media_type: ClassVar[str] = "model/vnd.usd"
    suffix: ClassVar[str] = ".usdc"

    def export(self, result: Reconstruction, solids: Solids, options: ExportOptions) -> bytes:
        return _crate_and_package(build_stage(result, solids, options), package=False)


class UsdzExporter:
    """usdz package: an uncompressed zip, 64-byte aligned, whose one entry is the usdc layer."""

    name: ClassVar[str] = "usdz"
    media_type: ClassVar[str] = "model/vnd.usdz+zip"
    suffix: ClassVar[str] = ".usdz"

    def export(self, result: Reconstruction, solids: Solids, options: ExportOptions) -> bytes:
        return _crate_and_package(build_stage(result, solids, options), package=True)


__all__ = [
    "COLLIDER_APPROXIMATION",
    "GRAVITY_DIRECTION",
    "GRAVITY_MAGNITUDE",
    "ISAAC_SEMANTIC_DATA",
    "ISAAC_SEMANTIC_TYPE",
    "LABELS_TAXONOMY",
    "PHYSICS_SCENE_PATH",
    "ROOT_NAME",
    "UsdaExporter",
    "UsdcExporter",
    "UsdzExporter",
    "build_stage",
]
