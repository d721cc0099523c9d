"""Watertight solids of a reconstruction: the room shell and the objects (manifold3d).

The room is a shell with no gaps and no overlaps, in the aligned frame
(``p_aligned = R @ p_input``, metres):

- the **floor slab** is the footprint extruded down by the thickness ``t``,
  so its top face is the footprint at the floor height;
- the **ceiling slab**, when there is a ceiling, is the footprint extruded up
  by ``t`` from the ceiling height;
- the **walls** share the ring between the footprint and the footprint grown
  outward by ``t`` (a miter join, so the corners stay square); each wall takes
  the part of the ring behind it, from ``floor - t`` to ``top + t`` (to
  ``top`` when there is no ceiling slab to meet), and a corner square
  belongs to the first wall (in scene order) that reaches it.
  The inner face of every wall lies on its plane;
- each **oblique wall** (off the Manhattan axes) is the slab of thickness
  ``t`` behind its face (away from its normal), along its extent from
  ``start`` to ``end``, intersected with the footprint prism from the floor
  height to ``top``: inside the room, so it never overlaps the wall ring, the
  floor slab below or the ceiling slab above (which starts at ``top``); where
  two oblique slabs cross, the first in scene order keeps the overlap.

A scene without walls (a frame that sees only floor and objects) has its
slabs and objects only; a scene without a footprint has no structure solids
at all (:class:`SolidFailed`).

Objects are their cuboids; with ``detail=True``, an object also gets a detail
mesh: pymeshlab's alpha wrap (CGAL) of its observed samples together with
samples laid on its inferred faces (thesis 5.3, :func:`complete_object`),
intersected with the cuboid, so it never leaves it.

Every solid is checked before it is returned: manifold3d's ``status()`` is
``NoError``, every edge of the triangle mesh joins exactly two triangles in
opposite directions (watertight and consistently oriented), and the enclosed
volume is the one expected. Any failure raises :class:`SolidFailed`.
"""

from __future__ import annotations

import manifold3d as m3
import numpy as np
from numpy.typing import NDArray
from scipy.sparse import coo_matrix
from scipy.sparse.csgraph import connected_components
from scipy.spatial import cKDTree

from manhattan_mesh.core.errors import InvalidInput, SolidFailed
from manhattan_mesh.core.meshes import DEFAULT_THICKNESS, Solid, SolidKind, Solids, TriangleMesh
from manhattan_mesh.core.scene import LABEL_WALL, Cuboid, ObliqueWall, Reconstruction, Scene, Wall

#: Height of walls above the floor when there is no ceiling and nothing to measure, m.
DEFAULT_WALL_HEIGHT = 2.5
#: Relative tolerance of a solid's volume against the expected one.
VOLUME_RTOL = 1e-6
#: Detail meshes: grid of the completion samples, alpha-wrap radius and offset, m.
DETAIL_VOXEL = 0.02
DETAIL_ALPHA = 0.04
DETAIL_OFFSET = 0.005
#: At most this many samples per object go into the alpha wrap (an even subset).
DETAIL_MAX_SAMPLES = 40_000
#: Vertices of a detail mesh closer than this are one vertex, m.
DETAIL_WELD = 1e-5

def _mesh_of(manifold: m3.Manifold) -> TriangleMesh:
    mesh = manifold.to_mesh64()
    vertices = np.asarray(mesh.vert_properties, dtype=np.float64)[:, :3]
    return TriangleMesh(vertices, np.asarray(mesh.tri_verts, dtype=np.int64).astype(np.int32))


def _checked(
    element_id: str, label: str, kind: SolidKind, manifold: m3.Manifold,
    expected_volume: float | tuple[float, float],
) -> Solid:
    """A :class:`Solid` from ``manifold``, or :class:`SolidFailed` saying what is wrong."""
    status = manifold.status()
    if status != m3.Error.NoError:
        raise SolidFailed(f"solid of {element_id}: manifold3d status is {status.name}, not NoError")
    if manifold.is_empty():
        raise SolidFailed(f"solid of {element_id} is empty")
    mesh = _mesh_of(manifold)
    if not mesh.is_watertight():
        raise SolidFailed(f"solid of {element_id} is not watertight (open or non-manifold edges)")
    volume = mesh.volume
    lo, hi = (
        expected_volume if isinstance(expected_volume, tuple)
        else (expected_volume, expected_volume)
    )
    tol = VOLUME_RTOL * max(hi, 1e-9) + 1e-12
    if not lo - tol <= volume <= hi + tol:
        want = f"{lo:.6g}" if lo == hi else f"{lo:.6g} to {hi:.6g}"
        raise SolidFailed(
            f"solid of {element_id} encloses {volume:.6g} m^3, expected {want} m^3"
        )
    return Solid(element_id, label, kind, mesh, volume)


def _box(lo: NDArray[np.float64], hi: NDArray[np.float64]) -> m3.Manifold:
    return m3.Manifold.cube(tuple(float(v) for v in hi - lo), False).translate(
        tuple(float(v) for v in lo)
    )


def _prism(section: m3.CrossSection, z0: float, z1: float) -> m3.Manifold:
    return section.extrude(z1 - z0).translate((0.0, 0.0, z0))


def _rect(x0: float, y0: float, x1: float, y1: float) -> m3.CrossSection:
    return m3.CrossSection.square((x1 - x0, y1 - y0), False).translate((x0, y0))


def _outline(scene: Scene) -> m3.CrossSection:
    if len(scene.footprint) < 4:
        raise SolidFailed(
            f"the scene has no footprint ({len(scene.footprint)} corners; a footprint needs "
            "at least 4), so its floor, ceiling and walls have no extent and no structure "
            "solid can be built"
        )
    section = m3.CrossSection([np.asarray(scene.footprint, dtype=np.float64)])
    if section.area() <= 0:
        raise SolidFailed("the scene's footprint encloses no area")
    return section


def wall_top(result: Reconstruction) -> float:
    """Aligned z of the walls' top edge, m.

    The ceiling height when there is a ceiling; otherwise the highest wall
    samples (99.5th percentile) or object top, at least 1 m above the floor;
    :data:`DEFAULT_WALL_HEIGHT` above the floor when nothing was measured.
    """
    scene = result.scene
    if scene.ceiling is not None:
        return scene.ceiling.height
    floor = scene.floor.height
    tops = [c.hi[2] for c in scene.objects]
    on_wall = result.labels.ravel() == LABEL_WALL
    if on_wall.any():
        points = result.points_input.reshape(-1, 3)[on_wall]
        z = points @ scene.frame.matrix[2]
        tops.append(float(np.percentile(z[np.isfinite(z)], 99.5)))
    if not tops:
        return floor + DEFAULT_WALL_HEIGHT
    return max(max(tops), floor + 1.0)


def _wall_band(wall: Wall, t: float) -> m3.CrossSection:
    """The strip behind ``wall`` (outward by ``t``), reaching ``t`` past both ends."""
    out = -wall.inward * t
    a0, a1 = sorted((wall.offset, wall.offset + out))
    b0, b1 = wall.start - t, wall.end + t
    return _rect(a0, b0, a1, b1) if wall.axis == "x" else _rect(b0, a0, b1, a1)


def _oblique_band(wall: ObliqueWall, t: float) -> tuple[m3.CrossSection, float]:
    """The rectangle behind ``wall``'s face (``t`` against its normal), and its area, m^2."""
    start, end = np.asarray(wall.start), np.asarray(wall.end)
    back = -t * np.asarray(wall.normal)
    corners = np.array([start, end, end + back, start + back])
    x, y = corners[:, 0], corners[:, 1]
    if np.sum(x * np.roll(y, -1) - np.roll(x, -1) * y) < 0:
        corners = corners[::-1]  # counter-clockwise, as Clipper's positive fill wants
    return m3.CrossSection([np.ascontiguousarray(corners)]), wall.length * t


def structure_solids(scene: Scene, top: float, thickness: float) -> tuple[Solid, ...]:
    """Floor slab, ceiling slab, wall and oblique wall solids, in scene order.

    See the module docstring. Raises :class:`SolidFailed` when the scene has no
    footprint, when a wall lies on no edge of it, or when an oblique wall's
    slab has nothing inside it.
    """
    t = float(thickness)
    if not t > 0:
        raise InvalidInput(f"wall thickness must be positive, got {thickness!r} m")
    floor = scene.floor.height
    if not top > floor:
        raise SolidFailed(f"the walls' top ({top:.3f} m) must lie above the floor ({floor:.3f} m)")
    outline = _outline(scene)
    area = outline.area()
    solids = [_checked("floor", "floor", "slab", _prism(outline, floor - t, floor), area * t)]
    if scene.ceiling is not None:
        solids.append(
            _checked("ceiling", "ceiling", "slab", _prism(outline, top, top + t), area * t)
        )
    ring = outline.offset(t, m3.JoinType.Miter, 2.0) - outline
    claimed = m3.CrossSection()
    # Walls reach the ceiling slab's top; with no ceiling, they end at ``top``.
    wall_hi = top + t if scene.ceiling is not None else top
    height = wall_hi - (floor - t)
    for wall in scene.walls:
        piece = (ring ^ _wall_band(wall, t)) - claimed
        claimed = claimed + piece
        piece_area = piece.area()
        if piece_area <= 0:
            raise SolidFailed(f"{wall.id} lies on no edge of the footprint, so it has no solid")
        solids.append(
            _checked(wall.id, "wall", "wall", _prism(piece, floor - t, wall_hi),
                     piece_area * height)
        )
    # Oblique walls stand inside the footprint, between the floor slab's top and
    # ``top`` (the ceiling slab's bottom, or the walls' top with no ceiling).
    inner = top - floor
    claimed_inside = m3.CrossSection()
    for oblique in scene.oblique_walls:
        band, band_area = _oblique_band(oblique, t)
        piece = (band ^ outline) - claimed_inside
        claimed_inside = claimed_inside + piece
        piece_area = piece.area()
        if piece.is_empty() or piece_area <= 0:
            raise SolidFailed(
                f"{oblique.id}: the slab behind it (from {oblique.start} to {oblique.end}, "
                f"{t:g} m thick) lies outside the footprint or behind an earlier oblique "
                "wall, so it has no solid"
            )
        solids.append(
            _checked(oblique.id, "wall", "wall", _prism(piece, floor, top),
                     (0.0, band_area * inner))
        )
    return tuple(solids)


def outline_gap(scene: Scene, thickness: float = DEFAULT_THICKNESS) -> float:
    """Area of the ring behind the footprint that no wall solid covers, m^2.

    Zero (to Clipper's precision) for every reconstructed scene, whose walls
    are the footprint's edges; a hand-made scene may list fewer walls.
    """
    outline = _outline(scene)
    ring = outline.offset(thickness, m3.JoinType.Miter, 2.0) - outline
    claimed = m3.CrossSection()
    for wall in scene.walls:
        claimed = claimed + (ring ^ _wall_band(wall, thickness))
    return max(0.0, ring.area() - claimed.area())


def cuboid_solid(cuboid: Cuboid) -> Solid:
    """The cuboid's box (aligned frame)."""
    return _checked(
        cuboid.id, cuboid.label, "cuboid", _box(cuboid.lo, cuboid.hi),
        float(np.prod(cuboid.size)),
    )


def detail_solid(cuboid: Cuboid, points_aligned: NDArray[np.float64]) -> Solid | None:
    """The object's detail mesh, or None when it has too few samples to wrap (< 20).

    Parameters
    ----------
    points_aligned : (K, 3) float64, aligned frame, m
        The object's observed samples.
    """
    points_aligned = points_aligned[np.isfinite(points_aligned).all(axis=1)]
    if len(points_aligned) < 20:
        return None
    completed = complete_object(points_aligned, cuboid, DETAIL_VOXEL)
    synthetic = completed[len(points_aligned):]
    if cuboid.faces_observed or cuboid.faces_inferred:
        # Fill only the faces that were inferred: an observed face's shape
        # (a round side, a recess) is what the detail mesh is for.
        on_inferred = np.zeros(len(synthetic), dtype=bool)
        for face in cuboid.faces_inferred:
            axis, side = "xyz".index(face[0]), face[1]
            plane = cuboid.hi[axis] if side == "+" else cuboid.lo[axis]
            on_inferred |= synthetic[:, axis] == plane
        completed = np.vstack([points_aligned, synthetic[on_inferred]])
    # One sample per centimetre cell, in input order: enough for a 4 cm wrap.
    cells = np.floor((completed - cuboid.lo) / 0.01).astype(np.int64)
    _, first = np.unique(cells, axis=0, return_index=True)
    completed = completed[np.sort(first)]
    if len(completed) > DETAIL_MAX_SAMPLES:
        completed = completed[:: -(-len(completed) // DETAIL_MAX_SAMPLES)]
    wrap = _alpha_wrap(completed)
    box = _box(cuboid.lo, cuboid.hi)
    clipped = _welded(wrap ^ box, DETAIL_WELD)
    return _checked(
        cuboid.id, cuboid.label, "detail", clipped, (0.0, float(np.prod(cuboid.size)))
    )


def complete_object(
    points_aligned: NDArray[np.float64], cuboid: Cuboid, voxel: float
) -> NDArray[np.float64]:
    """Voxel-based completion (thesis 5.3): observed detail plus the unseen faces.

    Samples are laid on every face of the cuboid on a grid of ``voxel``;
    those whose voxel already holds observed samples are dropped, so the
    observed detail (a handle, a recess) is kept and only what the sensor did
    not see is filled.

    Parameters
    ----------
    points_aligned : (K, 3) float64, aligned frame, m: the object's observed samples
    cuboid : Cuboid
    voxel : float, m: the grid of the laid samples and of the observed voxels

    Returns
    -------
    completed : (K + F, 3) float64, aligned frame, m
    """
    lo, hi = cuboid.lo, cuboid.hi
    filled: list[NDArray[np.float64]] = []
    for axis in range(3):
        others = [k for k in range(3) if k != axis]
        n = np.maximum(1, np.ceil((hi[others] - lo[others]) / voxel)).astype(np.int64)
        u = lo[others[0]] + (np.arange(n[0]) + 0.5) * (hi[others[0]] - lo[others[0]]) / n[0]
        v = lo[others[1]] + (np.arange(n[1]) + 0.5) * (hi[others[1]] - lo[others[1]]) / n[1]
        uu, vv = np.meshgrid(u, v, indexing="ij")
        for plane in (lo[axis], hi[axis]):
            face = np.empty((uu.size, 3))
            face[:, axis] = plane
            face[:, others[0]] = uu.ravel()
            face[:, others[1]] = vv.ravel()
            filled.append(face)
    synthetic = np.vstack(filled)
    origin = lo - voxel
    observed_keys = np.unique(
        _voxel_keys(points_aligned, origin, voxel, hi + voxel)
    ) if len(points_aligned) else np.empty(0, dtype=np.int64)
    synthetic_keys = _voxel_keys(synthetic, origin, voxel, hi + voxel)
    keep = ~np.isin(synthetic_keys, observed_keys)
    return np.vstack([points_aligned, synthetic[keep]])


def _voxel_keys(
    points: NDArray[np.float64], origin: NDArray[np.float64], voxel: float,
    top: NDArray[np.float64],
) -> NDArray[np.int64]:
    """Flat index of each point's voxel on the grid of ``voxel`` from ``origin``
    to ``top``; points beyond the grid fall in its border voxels.

    Parameters
    ----------
    points : (N, 3) float64, aligned frame, m
    origin, top : (3,) float64, aligned frame, m: the grid's lowest and highest corners

    Returns
    -------
    keys : (N,) int64
    """
    dims = np.floor((top - origin) / voxel).astype(np.int64) + 2
    cells = np.clip(np.floor((points - origin) / voxel).astype(np.int64), 0, dims - 1)
    return (cells[:, 0] * dims[1] + cells[:, 1]) * dims[2] + cells[:, 2]


def _welded(manifold: m3.Manifold, tolerance: float) -> m3.Manifold:
    """``manifold`` with vertices closer than ``tolerance`` merged.

    A clip leaves slivers (vertices a micron apart) that a float32 format, or
    a reader that welds by position, would turn into non-manifold edges.
    When merging would break the manifold, it is returned as it was.
    """
    mesh = manifold.to_mesh64()
    vertices = np.asarray(mesh.vert_properties, dtype=np.float64)[:, :3]
    pairs = cKDTree(vertices).query_pairs(tolerance, output_type="ndarray")
    if len(pairs) == 0:
        return manifold
    graph = coo_matrix((np.ones(len(pairs)), (pairs[:, 0], pairs[:, 1])),
                       shape=(len(vertices), len(vertices)))
    _, group = connected_components(graph, directed=False)
    _, first = np.unique(group, return_index=True)
    triangles = group[np.asarray(mesh.tri_verts, dtype=np.int64)]
    a, b, c = triangles.T
    triangles = triangles[(a != b) & (b != c) & (a != c)]
    try:
        merged = m3.Manifold(m3.Mesh64(
            vert_properties=np.ascontiguousarray(vertices[first]),
            tri_verts=np.ascontiguousarray(triangles, dtype=np.uint64),
        ))
    except m3.ManifoldError:  # merging broke the manifold
        return manifold
    return merged if merged.status() == m3.Error.NoError else manifold


#: A small equilateral triangle (unit circumradius) in the plane z = 0.
_SPLAT = np.array([[1.0, 0.0, 0.0], [-0.5, 0.8660254, 0.0], [-0.5, -0.8660254, 0.0]])


def _alpha_wrap(points_aligned: NDArray[np.float64]) -> m3.Manifold:
    """pymeshlab's alpha wrap of the samples, as a manifold.

    pymeshlab's binding of CGAL's alpha wrap crashes on a mesh without faces,
    so each sample is given as a tiny triangle (4 mm), well inside the wrap's
    offset.
    """
    try:
        import pymeshlab
    except ImportError as exc:  # e.g. no libGL.so.1 on a minimal system
        raise SolidFailed(
            f"detail meshes need pymeshlab, which does not load here ({exc}); on Debian "
            "install libgl1, or export the objects as cuboids (detail=cuboids)"
        ) from exc

    vertices = (points_aligned[:, None, :] + 0.004 * _SPLAT[None]).reshape(-1, 3)
    faces = np.arange(len(vertices), dtype=np.int32).reshape(-1, 3)
    meshes = pymeshlab.MeshSet()
    meshes.add_mesh(pymeshlab.Mesh(vertex_matrix=vertices, face_matrix=faces))
    meshes.generate_alpha_wrap(
        alpha=pymeshlab.PureValue(DETAIL_ALPHA), offset=pymeshlab.PureValue(DETAIL_OFFSET)
    )
    wrapped = meshes.current_mesh()
    mesh = m3.Mesh64(
        vert_properties=np.ascontiguousarray(wrapped.vertex_matrix(), dtype=np.float64),
        tri_verts=np.ascontiguousarray(wrapped.face_matrix(), dtype=np.uint64),
    )
    manifold = m3.Manifold(mesh)
    if manifold.status() != m3.Error.NoError:
        raise SolidFailed(f"the alpha wrap is not a manifold: {manifold.status().name}")
    return manifold


def build_solids(
    result: Reconstruction, *, thickness: float = DEFAULT_THICKNESS, detail: bool = False
) -> Solids:
    """Every solid of ``result``: the room shell, the cuboids and (``detail``) detail meshes.

    Raises
    ------
    SolidFailed
        When a solid cannot be built closed, watertight and of the expected volume.
    """
    scene = result.scene
    top = wall_top(result)
    structure = structure_solids(scene, top, thickness)
    cuboids = tuple(cuboid_solid(c) for c in scene.objects)
    details: list[Solid] = []
    if detail and scene.objects:
        points_aligned = result.points_input.reshape(-1, 3) @ scene.frame.matrix.T
        index = result.element_index.ravel()
        first_object = scene.first_object_index
        for k, cuboid in enumerate(scene.objects):
            solid = detail_solid(cuboid, points_aligned[index == first_object + k])
            if solid is not None:
                details.append(solid)
    return Solids(structure, cuboids, tuple(details), float(thickness), float(top))


__all__ = [
    "DEFAULT_THICKNESS",
    "Solid",
    "SolidKind",
    "Solids",
    "TriangleMesh",
    "build_solids",
    "complete_object",
    "cuboid_solid",
    "detail_solid",
    "outline_gap",
    "structure_solids",
    "wall_top",
]
