"""Watertight solids (core.solids): the room shell without gaps or overlaps, cuboids, details."""

from __future__ import annotations

import dataclasses

import manifold3d as m3
import numpy as np
import pytest

from manhattan_mesh.core.errors import SolidFailed
from manhattan_mesh.core.scene import LABEL_WALL, Cuboid, ObliqueWall, Reconstruction, Scene, Wall
from manhattan_mesh.core.solids import (
    Solid,
    TriangleMesh,
    build_solids,
    cuboid_solid,
    detail_solid,
    outline_gap,
    structure_solids,
    wall_top,
)
from tests.conftest import (
    HALF_SQRT2,
    make_depth_reconstruction,
    make_l_shaped_scene,
    make_no_walls_scene,
    make_oblique_scene,
    make_open_top_scene,
    make_rectangle_scene,
)

T = 0.1


def _manifold(solid: Solid) -> m3.Manifold:
    mesh = m3.Mesh64(
        vert_properties=np.array(solid.mesh.vertices_aligned, order="C"),
        tri_verts=np.array(solid.mesh.triangles, dtype=np.uint64, order="C"),
    )
    return m3.Manifold(mesh)


def _area(footprint: tuple[tuple[float, float], ...]) -> float:
    p = np.asarray(footprint)
    return float(0.5 * (p[:, 0] @ np.roll(p[:, 1], -1) - p[:, 1] @ np.roll(p[:, 0], -1)))


@pytest.mark.parametrize("make", [make_rectangle_scene, make_l_shaped_scene])
def test_room_shell_has_no_gaps_and_no_overlaps(make) -> None:  # type: ignore[no-untyped-def]
    scene: Scene = make()
    assert scene.ceiling is not None
    top, floor = scene.ceiling.height, scene.floor.height
    solids = structure_solids(scene, top, T)
    assert [s.element_id for s in solids] == [e.id for e in scene.elements[: len(solids)]]
    # The shell is the footprint grown by T, from floor - T to top + T, minus the room.
    outline = m3.CrossSection([np.asarray(scene.footprint)])
    grown = outline.offset(T, m3.JoinType.Miter, 2.0)
    shell = grown.extrude(top - floor + 2 * T).translate((0, 0, floor - T)) - outline.extrude(
        top - floor
    ).translate((0, 0, floor))
    parts = [_manifold(s) for s in solids]
    union = m3.Manifold.batch_boolean(parts, m3.OpType.Add)
    # (Clipper offsets at about 1e-8 m: volumes agree to 1e-6.)
    assert sum(p.volume() for p in parts) == pytest.approx(union.volume(), rel=1e-6)  # disjoint
    assert union.volume() == pytest.approx(shell.volume(), rel=1e-6)
    assert (shell - union).volume() == pytest.approx(0.0, abs=1e-6)  # no gaps
    assert outline_gap(scene, T) == pytest.approx(0.0, abs=1e-9)
    for solid in solids:
        assert solid.mesh.is_watertight()
        assert _manifold(solid).status() == m3.Error.NoError


def test_floor_and_ceiling_slabs() -> None:
    scene = make_l_shaped_scene()
    solids = {s.element_id: s for s in structure_solids(scene, 2.6, T)}
    area = _area(scene.footprint)
    for name, z0, z1 in (("floor", -T, 0.0), ("ceiling", 2.6, 2.6 + T)):
        v = solids[name].mesh.vertices_aligned
        assert solids[name].volume == pytest.approx(area * T, rel=1e-9)
        assert (v[:, 2].min(), v[:, 2].max()) == pytest.approx((z0, z1), abs=1e-12)
        # The slab's outline is the footprint: no part reaches under the walls.
        assert v[:, 0].min() == pytest.approx(0.0) and v[:, 0].max() == pytest.approx(4.0)


@pytest.mark.parametrize("make", [make_rectangle_scene, make_l_shaped_scene])
def test_each_wall_lies_behind_its_plane(make) -> None:  # type: ignore[no-untyped-def]
    scene: Scene = make()
    top = 2.5
    walls = {s.element_id: s for s in structure_solids(scene, top, T) if s.kind == "wall"}
    for wall in scene.walls:
        v = walls[wall.id].mesh.vertices_aligned
        across = v[:, wall.axis_index] - wall.offset
        outward = -wall.inward
        # (Clipper offsets at 1e-8 m precision.)
        assert (across * outward).min() == pytest.approx(0.0, abs=1e-7), "inner face on the plane"
        assert (across * outward).max() == pytest.approx(T, abs=1e-7), "thickness outside"
        along = v[:, 1 - wall.axis_index]
        # At an inner corner the square behind both walls belongs to the first one.
        assert along.min() <= wall.start + T + 1e-7 and along.max() >= wall.end - T - 1e-7
        assert along.min() >= wall.start - T - 1e-7 and along.max() <= wall.end + T + 1e-7
        z = v[:, 2]
        assert (z.min(), z.max()) == pytest.approx((scene.floor.height - T, top + T))


def test_thicker_walls() -> None:
    scene = make_rectangle_scene()
    thin = sum(s.volume for s in structure_solids(scene, 1.43, 0.1) if s.kind == "wall")
    thick = sum(s.volume for s in structure_solids(scene, 1.43, 0.3) if s.kind == "wall")
    assert thick > 3 * thin


def test_missing_walls_leave_a_measured_gap_not_an_error() -> None:
    scene = make_open_top_scene()  # two of the four walls
    solids = structure_solids(scene, 1.0, T)
    assert [s.element_id for s in solids] == ["floor", "wall_0", "wall_1"]
    assert outline_gap(scene, T) > 0.5


def test_a_wall_off_the_footprint_is_an_error() -> None:
    scene = make_rectangle_scene()
    stray = Wall("wall_9", "x", 10.0, -1, 0.0, 1.0, 0.5)
    scene = dataclasses.replace(scene, walls=(*scene.walls, stray))
    with pytest.raises(SolidFailed, match="wall_9 lies on no edge of the footprint"):
        structure_solids(scene, 1.43, T)


def test_no_footprint_is_an_error() -> None:
    scene = dataclasses.replace(make_rectangle_scene(), footprint=(), walls=())
    with pytest.raises(SolidFailed, match=r"no footprint \(0 corners; a footprint needs at least "
                                          r"4\).* no structure solid can be built"):
        structure_solids(scene, 1.43, T)
    with pytest.raises(SolidFailed, match="no footprint"):
        build_solids(make_depth_reconstruction(scene=scene))


# --- oblique walls --------------------------------------------------------------------


def _union_is_disjoint(solids: tuple[Solid, ...]) -> m3.Manifold:
    parts = [_manifold(s) for s in solids]
    union = m3.Manifold.batch_boolean(parts, m3.OpType.Add)
    # Disjoint: the parts' volumes add up to the union's (Clipper's 1e-8 m precision).
    assert sum(p.volume() for p in parts) == pytest.approx(union.volume(), rel=1e-6)
    return union


def test_oblique_wall_solid_stands_behind_its_face_inside_the_room() -> None:
    scene = make_oblique_scene()
    assert scene.ceiling is not None
    top, floor = scene.ceiling.height, scene.floor.height
    solids = structure_solids(scene, top, T)
    assert [s.element_id for s in solids] == [e.id for e in scene.elements[: len(solids)]]
    (oblique,) = scene.oblique_walls
    solid = solids[-1]
    assert (solid.element_id, solid.label, solid.kind) == (oblique.id, "wall", "wall")
    assert solid.mesh.is_watertight() and _manifold(solid).status() == m3.Error.NoError
    v = solid.mesh.vertices_aligned
    # Inside the footprint prism, between the floor slab's top and the ceiling slab's bottom.
    lo, hi = np.min(scene.footprint, axis=0), np.max(scene.footprint, axis=0)
    assert (v[:, :2] >= lo - 1e-7).all() and (v[:, :2] <= hi + 1e-7).all()
    assert (v[:, 2].min(), v[:, 2].max()) == pytest.approx((floor, top), abs=1e-12)
    # Behind its face: from the plane to t against the normal.
    across = v[:, :2] @ np.asarray(oblique.normal) - oblique.offset
    assert across.max() == pytest.approx(0.0, abs=1e-6), "the face is on the plane"
    assert across.min() == pytest.approx(-T, abs=1e-6), "t behind it"
    # The slab L x t, less the two corners of side t cut off by the footprint (45 degrees).
    unclipped = oblique.length * T * (top - floor)
    assert solid.volume == pytest.approx((oblique.length * T - T * T) * (top - floor), rel=1e-6)
    assert 0 < solid.volume <= unclipped * (1 + 1e-6)
    # The rest of the shell is unchanged, and the oblique wall overlaps none of it.
    plain = structure_solids(dataclasses.replace(scene, oblique_walls=(), rooms=()), top, T)
    for a, b in zip(plain, solids, strict=False):
        assert a.element_id == b.element_id and a.volume == pytest.approx(b.volume, rel=1e-12)
    _union_is_disjoint(solids)


def test_oblique_wall_without_a_ceiling_ends_at_the_top() -> None:
    scene = dataclasses.replace(make_oblique_scene(), ceiling=None)
    solid = structure_solids(scene, 2.0, T)[-1]
    z = solid.mesh.vertices_aligned[:, 2]
    assert (z.min(), z.max()) == pytest.approx((scene.floor.height, 2.0))


def test_crossing_oblique_walls_share_nothing() -> None:
    """Two oblique walls meeting at a point: the first keeps the overlap of their slabs."""
    scene = make_oblique_scene()
    (first,) = scene.oblique_walls
    x, y = first.end
    # A second wall at 135 degrees from the first's end, towards (x - 1, y - 1).
    second = ObliqueWall("oblique_wall_1", (HALF_SQRT2, -HALF_SQRT2),
                         round(HALF_SQRT2 * x - HALF_SQRT2 * y, 6), (x, y),
                         (round(x - 1.0, 6), round(y - 1.0, 6)), -1.21, 1.43, 0.2)
    scene = dataclasses.replace(scene, oblique_walls=(first, second))
    solids = structure_solids(scene, 1.43, T)
    assert [s.element_id for s in solids[-2:]] == ["oblique_wall_0", "oblique_wall_1"]
    _union_is_disjoint(solids)
    for solid in solids[-2:]:
        assert solid.mesh.is_watertight() and solid.volume > 0


def test_an_oblique_wall_outside_the_footprint_is_an_error() -> None:
    scene = make_oblique_scene()
    stray = ObliqueWall("oblique_wall_9", (HALF_SQRT2, HALF_SQRT2), round(HALF_SQRT2 * 20.0, 6),
                        (10.0, 10.0), (11.0, 9.0), -1.21, 1.43, 0.5)
    scene = dataclasses.replace(scene, oblique_walls=(stray,), rooms=())
    with pytest.raises(SolidFailed, match=r"oblique_wall_9: the slab behind it .* lies outside "
                                          r"the footprint .* so it has no solid"):
        structure_solids(scene, 1.43, T)


# --- scenes without walls -------------------------------------------------------------


def test_a_scene_without_walls_has_slabs_and_objects() -> None:
    """A frame that sees only the floor and objects: the floor slab, the cuboids, no walls."""
    result = make_depth_reconstruction(scene=make_no_walls_scene())
    scene = result.scene
    assert scene.walls == () and scene.ceiling is None
    solids = build_solids(result, detail=True)
    assert [s.element_id for s in solids.structure] == ["floor"]
    assert [s.element_id for s in solids.cuboids] == [c.id for c in scene.objects]
    area = _area(scene.footprint)
    assert solids.structure[0].volume == pytest.approx(area * T, rel=1e-9)
    # No walls to measure: the top is 1 m above the floor (above the objects' tops).
    assert solids.top == pytest.approx(scene.floor.height + 1.0)
    for solid in solids.structure + solids.cuboids:
        assert solid.mesh.is_watertight() and solid.volume > 0
    # With a ceiling as well: both slabs, still no wall.
    with_ceiling = dataclasses.replace(scene, ceiling=make_rectangle_scene().ceiling)
    assert [s.element_id for s in structure_solids(with_ceiling, 1.43, T)] == ["floor", "ceiling"]
    assert outline_gap(scene, T) == pytest.approx(
        _area(tuple(map(tuple, np.asarray(_grown(scene.footprint))))) - area, rel=1e-6)


def _grown(footprint: tuple[tuple[float, float], ...]) -> np.ndarray:
    grown = m3.CrossSection([np.asarray(footprint)]).offset(T, m3.JoinType.Miter, 2.0)
    (polygon,) = grown.to_polygons()
    return np.asarray(polygon)


def test_walls_must_rise_above_the_floor() -> None:
    with pytest.raises(SolidFailed, match="must lie above the floor"):
        structure_solids(make_rectangle_scene(), -2.0, T)


def test_cuboid_solid() -> None:
    cuboid = Cuboid("object_0", (0.4, 1.1, -0.83), (0.6, 0.5, 0.76))
    solid = cuboid_solid(cuboid)
    v = solid.mesh.vertices_aligned
    np.testing.assert_allclose(v.min(axis=0), cuboid.lo, atol=1e-12)
    np.testing.assert_allclose(v.max(axis=0), cuboid.hi, atol=1e-12)
    assert solid.volume == pytest.approx(0.6 * 0.5 * 0.76, rel=1e-12)
    assert solid.mesh.is_watertight() and solid.mesh.volume > 0


def test_watertight_check_catches_holes_and_flips() -> None:
    mesh = cuboid_solid(Cuboid("object_0", (0, 0, 0), (1, 1, 1))).mesh
    assert mesh.is_watertight()
    holed = TriangleMesh(mesh.vertices_aligned, mesh.triangles[1:])
    assert not holed.is_watertight()
    flipped = mesh.triangles.copy()
    flipped[0] = flipped[0, ::-1]
    assert not TriangleMesh(mesh.vertices_aligned, flipped).is_watertight()
    inside_out = TriangleMesh(mesh.vertices_aligned, mesh.triangles[:, ::-1])
    assert inside_out.is_watertight() and inside_out.volume == pytest.approx(-1.0)


def _cylinder_samples(radius: float, height: float, n: int = 6000) -> np.ndarray:
    rng = np.random.default_rng(1)
    a = rng.uniform(0, 2 * np.pi, n)
    z = rng.uniform(0, height, n)
    side = np.c_[radius * np.cos(a), radius * np.sin(a), z]
    r = radius * np.sqrt(rng.uniform(0, 1, n // 4))
    b = rng.uniform(0, 2 * np.pi, n // 4)
    cap = np.c_[r * np.cos(b), r * np.sin(b), np.full(n // 4, height)]
    return np.vstack([side, cap])


def test_detail_mesh_of_a_round_object_is_round_and_inside_its_cuboid() -> None:
    radius, height = 0.4, 0.7
    points = _cylinder_samples(radius, height)
    cuboid = Cuboid("object_0", (0.0, 0.0, height / 2), (2 * radius, 2 * radius, height),
                    shape="round", faces_observed=("x-", "x+", "y-", "y+", "z+"),
                    observed_faces=5, faces_inferred=("z-",), confidence=0.4)
    solid = detail_solid(cuboid, points)
    assert solid is not None and solid.kind == "detail"
    v = solid.mesh.vertices_aligned
    assert (v >= cuboid.lo - 1e-9).all() and (v <= cuboid.hi + 1e-9).all()
    assert solid.mesh.is_watertight()
    # A cylinder fills pi/4 of its box; the wrap sits within a few cm of the surface.
    ratio = solid.volume / float(np.prod(cuboid.size))
    assert 0.72 < ratio < 0.9, ratio
    # Above its inferred (square) bottom, its cross-section is a disc: no box corners.
    middle = v[(v[:, 2] > 0.1) & (v[:, 2] < height - 0.1)]
    assert len(middle) > 50
    assert np.linalg.norm(middle[:, :2], axis=1).max() < radius + 0.03


def test_detail_needs_samples() -> None:
    cuboid = Cuboid("object_0", (0, 0, 0.5), (1, 1, 1))
    assert detail_solid(cuboid, np.zeros((5, 3))) is None


def test_build_solids_on_a_pipeline_result(room_case: Reconstruction) -> None:
    solids = build_solids(room_case, detail=True)
    scene = room_case.scene
    assert [s.element_id for s in solids.structure] == [
        e.id for e in scene.elements[: scene.first_object_index]
    ]
    assert [s.element_id for s in solids.cuboids] == [c.id for c in scene.objects]
    assert outline_gap(scene) == pytest.approx(0.0, abs=1e-9)
    # Every object with samples enough to wrap (20) gets its detail mesh.
    index = room_case.element_index.ravel()
    finite = np.isfinite(room_case.points_input.reshape(-1, 3)).all(axis=1)
    wrappable = [c.id for k, c in enumerate(scene.objects)
                 if (finite & (index == scene.first_object_index + k)).sum() >= 20]
    assert len(wrappable) >= len(scene.objects) // 2
    assert [s.element_id for s in solids.details] == wrappable
    for solid in solids.structure + solids.cuboids + solids.details:
        assert solid.mesh.is_watertight(), solid.element_id
    again = build_solids(room_case, detail=True)
    for a, b in zip(solids.structure + solids.details, again.structure + again.details,
                    strict=True):
        np.testing.assert_array_equal(a.mesh.vertices_aligned, b.mesh.vertices_aligned)
        np.testing.assert_array_equal(a.mesh.triangles, b.mesh.triangles)


def test_wall_top_without_a_ceiling_is_measured(room_case: Reconstruction) -> None:
    scene = room_case.scene
    assert scene.ceiling is not None
    open_top = Reconstruction(
        dataclasses.replace(scene, ceiling=None), room_case.labels, room_case.element_index,
        room_case.points_input,
    )
    z = room_case.points_input.reshape(-1, 3)[room_case.labels.ravel() == LABEL_WALL]
    z = z @ scene.frame.matrix[2]
    top = wall_top(open_top)
    assert top == pytest.approx(float(np.percentile(z, 99.5)), abs=1e-9)
    assert abs(top - scene.ceiling.height) < 0.05


@pytest.fixture(scope="module")
def room_case() -> Reconstruction:
    from manhattan_mesh.core.pipeline import reconstruct
    from manhattan_mesh.core.synthetic import make_room, sample_cloud

    cloud, _ = sample_cloud(make_room("rectangular", 4), 4, n_points=40_000)
    return reconstruct(cloud)


def test_detail_without_pymeshlab_is_a_clear_error(monkeypatch: pytest.MonkeyPatch) -> None:
    import sys

    monkeypatch.setitem(sys.modules, "pymeshlab", None)  # import fails like a missing libGL
    points = _cylinder_samples(0.3, 0.5, 500)
    cuboid = Cuboid("object_0", (0.0, 0.0, 0.25), (0.6, 0.6, 0.5))
    with pytest.raises(SolidFailed, match="detail meshes need pymeshlab"):
        detail_solid(cuboid, points)
