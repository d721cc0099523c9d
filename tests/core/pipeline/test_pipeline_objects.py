"""Step 11 (METHOD.md): objects as completed cuboids (thesis chapter 5).

Small scenes are built by hand in the aligned frame of a 4 x 3 m room (floor
at z = 0, ceiling at 2.6 m): samples on the visible faces of axis-aligned
boxes, with their outward normals and 3 mm of Gaussian noise, seeded. One test
per rule of chapter 5 (gravity, items on tables, walls behind, splits,
clutter, eq. 5.1, voxel completion), then the rules no result may break (no
intersections, nothing through the room's shell), then the labels
``reconstruct`` gives the object samples of a synthetic cloud.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np
import pytest
from numpy.typing import NDArray

from manhattan_mesh.core.params import Parameters
from manhattan_mesh.core.pipeline import reconstruct
from manhattan_mesh.core.pipeline.objects import (
    EDGE_BIN_VOXELS,
    RoomBounds,
    density_edges,
    find_objects,
)
from manhattan_mesh.core.scene import FACE_NAMES, LABEL_OBJECT, Cuboid, Reconstruction, Wall
from manhattan_mesh.core.solids import complete_object
from manhattan_mesh.core.synthetic import Case, benchmark_cases

NOISE_M = 0.003
#: Samples per square metre of a seen face (about 1.8 cm apart).
DENSITY = 3000.0
FLOOR_Z = 0.0
TOP_Z = 2.6
#: The room: x in [0, 4], y in [0, 3]; ``inward`` points into it.
WALLS = (
    Wall("wall_0", "y", 0.0, 1, 0.0, 4.0, 1.0),
    Wall("wall_1", "x", 4.0, -1, 0.0, 3.0, 1.0),
    Wall("wall_2", "y", 3.0, -1, 0.0, 4.0, 1.0),
    Wall("wall_3", "x", 0.0, 1, 0.0, 3.0, 1.0),
)
WALL = {w.id: w for w in WALLS}
#: What a free-standing box shows a sensor that goes round it.
AROUND = ("x-", "x+", "y-", "y+", "z+")
#: Overlap volumes below this are touching, not intersecting, m^3.
TOUCH_VOLUME = 1e-6
#: How far a cuboid may poke through the floor, the ceiling or a wall, m.
SHELL_TOLERANCE = 0.001

Samples = tuple[NDArray[np.float64], NDArray[np.float64]]


def box_samples(
    rng: np.random.Generator,
    lo: tuple[float, float, float],
    hi: tuple[float, float, float],
    faces: tuple[str, ...],
    z_from: float | None = None,
    density: float = DENSITY,
) -> Samples:
    """Noisy samples on ``faces`` of the box ``lo``-``hi``, with outward normals.

    ``z_from`` keeps only what lies above that height (the rest was hidden).
    """
    lo_a, hi_a = np.asarray(lo, dtype=float), np.asarray(hi, dtype=float)
    start = lo_a.copy()
    if z_from is not None:
        start[2] = max(start[2], z_from)
    points, normals = [], []
    for face in faces:
        axis, side = "xyz".index(face[0]), 1 if face[1] == "+" else -1
        others = [k for k in range(3) if k != axis]
        n = max(1, round(float(np.prod(hi_a[others] - start[others])) * density))
        p = np.empty((n, 3))
        p[:, axis] = hi_a[axis] if side > 0 else lo_a[axis]
        for k in others:
            p[:, k] = rng.uniform(start[k], hi_a[k], n)
        normal = np.zeros(3)
        normal[axis] = side
        points.append(p)
        normals.append(np.tile(normal, (n, 1)))
    p = np.vstack(points)
    return p + rng.normal(0.0, NOISE_M, p.shape), np.vstack(normals)


def ball_samples(
    rng: np.random.Generator, center: tuple[float, float, float], radius: float
) -> Samples:
    """Noisy samples on a sphere with radial normals (the part above the floor)."""
    n = round(4 * np.pi * radius**2 * DENSITY)
    d = rng.normal(size=(n, 3))
    d /= np.linalg.norm(d, axis=1, keepdims=True)
    p = np.asarray(center) + radius * d
    keep = p[:, 2] > FLOOR_Z + 0.02
    return p[keep] + rng.normal(0.0, NOISE_M, (int(keep.sum()), 3)), d[keep]


def cylinder_samples(
    rng: np.random.Generator, center: tuple[float, float], radius: float, height: float
) -> Samples:
    """Noisy samples on a vertical cylinder's side and top standing on the floor."""
    n_side = round(2 * np.pi * radius * height * DENSITY)
    t = rng.uniform(0.0, 2 * np.pi, n_side)
    side = np.column_stack([center[0] + radius * np.cos(t), center[1] + radius * np.sin(t),
                            rng.uniform(FLOOR_Z, height, n_side)])
    side_normals = np.column_stack([np.cos(t), np.sin(t), np.zeros(n_side)])
    n_top = round(np.pi * radius**2 * DENSITY)
    r, u = radius * np.sqrt(rng.uniform(0.0, 1.0, n_top)), rng.uniform(0.0, 2 * np.pi, n_top)
    top = np.column_stack([center[0] + r * np.cos(u), center[1] + r * np.sin(u),
                           np.full(n_top, height)])
    p = np.vstack([side, top])
    normals = np.vstack([side_normals, np.tile([0.0, 0.0, 1.0], (n_top, 1))])
    return p + rng.normal(0.0, NOISE_M, p.shape), normals


@dataclass(frozen=True)
class Result:
    """A hand-built scene and what ``find_objects`` made of it."""

    points: NDArray[np.float64]
    room: RoomBounds
    cuboids: tuple[Cuboid, ...]
    object_of_sample: NDArray[np.int32]


def run(parts: list[Samples], viewpoint: tuple[float, float, float] | None = None) -> Result:
    points = np.vstack([p for p, _ in parts])
    normals = np.vstack([n for _, n in parts])
    room = RoomBounds(floor_z=FLOOR_Z, top_z=TOP_Z, walls=WALLS, viewpoint=viewpoint,
                      ceiling=True)
    cuboids, inside = find_objects(
        points, normals, np.zeros(len(points)), np.ones(len(points), dtype=bool), room,
        Parameters(),
    )
    return Result(points, room, cuboids, inside)


def _gravity(rng: np.random.Generator) -> list[Samples]:
    # A 0.7 m box whose lower 30 cm were hidden (by a sofa, say).
    return [box_samples(rng, (1.5, 1.0, 0.0), (2.1, 1.5, 0.7), AROUND, z_from=0.3)]


def _stacked(rng: np.random.Generator) -> list[Samples]:
    table = box_samples(rng, (1.5, 1.0, 0.0), (2.5, 1.6, 0.75), AROUND)
    item_lo, item_hi = (1.9, 1.2, 0.75), (2.1, 1.4, 0.90)
    under = (
        (np.abs(table[0][:, 2] - 0.75) < 0.02)
        & (table[0][:, 0] > item_lo[0]) & (table[0][:, 0] < item_hi[0])
        & (table[0][:, 1] > item_lo[1]) & (table[0][:, 1] < item_hi[1])
    )  # the top under the item is hidden
    table = (table[0][~under], table[1][~under])
    return [table, box_samples(rng, item_lo, item_hi, AROUND)]


def _hutch(rng: np.random.Generator) -> list[Samples]:
    # A desk with a shelf unit standing on its back half (as S3DIS's office
    # desks) and a small item in front: the shelf is too wide for an item,
    # and it is not noise on the top either.
    desk = box_samples(rng, (0.8, 1.0, 0.0), (2.6, 1.9, 0.75), AROUND)
    on_top = [((0.9, 1.5, 0.75), (2.5, 1.85, 1.7)), ((1.6, 1.1, 0.75), (1.8, 1.3, 0.9))]
    hidden = np.zeros(len(desk[0]), dtype=bool)
    for lo, hi in on_top:
        hidden |= ((np.abs(desk[0][:, 2] - 0.75) < 0.02)
                   & (desk[0][:, 0] > lo[0]) & (desk[0][:, 0] < hi[0])
                   & (desk[0][:, 1] > lo[1]) & (desk[0][:, 1] < hi[1]))
    desk = (desk[0][~hidden], desk[1][~hidden])
    return [desk, *(box_samples(rng, lo, hi, AROUND) for lo, hi in on_top)]


def _near_wall(rng: np.random.Generator) -> list[Samples]:
    # 2 cm in front of wall_0 (y = 0); its back, facing the wall, is not seen.
    return [box_samples(rng, (1.5, 0.02, 0.0), (2.1, 0.52, 0.8), ("x-", "x+", "y+", "z+"))]


def _front_only(rng: np.random.Generator) -> list[Samples]:
    # Seen from (1.8, 0.5): only the front, 0.5 m before wall_2 (y = 3).
    return [box_samples(rng, (1.5, 2.5, 0.0), (2.1, 3.0, 0.8), ("y-",))]


def _side_by_side(rng: np.random.Generator) -> list[Samples]:
    # A 0.9 m cabinet beside a 0.6 m one, touching at x = 1.6; the taller
    # one's side shows above the lower one.
    tall = box_samples(rng, (1.0, 1.2, 0.0), (1.6, 1.7, 0.9), ("x-", "y-", "y+", "z+"))
    tall_side = box_samples(rng, (1.0, 1.2, 0.6), (1.6, 1.7, 0.9), ("x+",))
    low = box_samples(rng, (1.6, 1.2, 0.0), (2.2, 1.7, 0.6), ("x+", "y-", "y+", "z+"))
    return [(np.vstack([tall[0], tall_side[0]]), np.vstack([tall[1], tall_side[1]])), low]


def _apart(rng: np.random.Generator) -> list[Samples]:
    # Two 0.4 m boxes 3 cm apart along x.
    return [
        box_samples(rng, (1.0, 1.0, 0.0), (1.4, 1.4, 0.5), AROUND),
        box_samples(rng, (1.43, 1.0, 0.0), (1.83, 1.4, 0.5), AROUND),
    ]


def _ball(rng: np.random.Generator) -> list[Samples]:
    return [ball_samples(rng, (2.0, 1.5, 0.12), 0.12)]


def _round_table(rng: np.random.Generator) -> list[Samples]:
    return [cylinder_samples(rng, (2.0, 1.5), 0.5, 0.75)]


def _box(rng: np.random.Generator) -> list[Samples]:
    return [box_samples(rng, (1.5, 1.0, 0.0), (2.1, 1.5, 0.7), AROUND)]


def _furnished(rng: np.random.Generator) -> list[Samples]:
    """Several of the above in one room, some close to each other and to walls."""
    shift = np.array([-1.2, 0.6, 0.0])
    parts = [
        box_samples(rng, (0.5, 0.03, 0.0), (1.3, 0.6, 0.9), ("x-", "x+", "y+", "z+")),
        box_samples(rng, (1.3, 0.03, 0.0), (1.9, 0.6, 0.7), ("x+", "y+", "z+")),
        cylinder_samples(rng, (3.2, 2.3), 0.45, 0.72),
        ball_samples(rng, (0.4, 2.5, 0.15), 0.15),
    ]
    parts += [(p + shift, n) for p, n in _stacked(rng)]
    parts += [(p + np.array([1.6, 0.0, 0.0]), n) for p, n in _side_by_side(rng)]
    return parts


def _legs(lo: tuple[float, float], hi: tuple[float, float], top: float,
          rng: np.random.Generator, side: float = 0.04) -> list[Samples]:
    """Four square legs, ``side`` wide, at the corners of ``lo``-``hi``, up to ``top``."""
    return [box_samples(rng, (x, y, 0.0), (x + side, y + side, top), AROUND[:4])
            for x in (lo[0], hi[0] - side) for y in (lo[1], hi[1] - side)]


def _tucked(rng: np.random.Generator) -> list[Samples]:
    # A table on four legs and an office chair pushed under it: its seat
    # reaches 0.2 m under the top, its arms up to 2 cm under the top's
    # underside (one component on the object grid), its back stands past
    # the table's edge.
    table = [box_samples(rng, (1.0, 1.0, 0.72), (2.2, 1.8, 0.75), AROUND),
             *_legs((1.0, 1.0), (2.2, 1.8), 0.72, rng)]
    chair = [box_samples(rng, (1.4, 1.6, 0.42), (1.85, 2.05, 0.46), AROUND),
             box_samples(rng, (1.4, 2.01, 0.46), (1.85, 2.05, 0.95), AROUND),
             *(box_samples(rng, (x, 1.62, 0.46), (x + 0.04, 2.01, 0.70), AROUND)
               for x in (1.4, 1.81)),
             *_legs((1.4, 1.6), (1.85, 2.05), 0.42, rng, 0.03)]
    return table + chair


def _door_leaf(rng: np.random.Generator) -> list[Samples]:
    # An open door's leaf, 4 cm thick and 2 m tall, 15 cm in front of
    # wall_0 and parallel to it: close enough to be put against the wall.
    return [box_samples(rng, (2.0, 0.15, 0.0), (2.9, 0.19, 2.0), AROUND)]


def _column(rng: np.random.Generator) -> list[Samples]:
    # A column from the floor to the ceiling, and a cabinet beside it.
    return [box_samples(rng, (3.0, 2.0, 0.0), (3.3, 2.3, TOP_Z), AROUND[:4]),
            box_samples(rng, (2.2, 2.0, 0.0), (2.9, 2.5, 0.8), AROUND)]


def _sofa(rng: np.random.Generator) -> list[Samples]:
    # A sofa of four parts: a base to seat height, a back along its y+ edge
    # and two arms; one piece of furniture.
    return [box_samples(rng, (1.0, 1.0, 0.0), (3.0, 1.9, 0.42), AROUND),
            box_samples(rng, (1.0, 1.7, 0.42), (3.0, 1.9, 0.9), AROUND),
            box_samples(rng, (1.0, 1.0, 0.42), (1.18, 1.7, 0.62), AROUND),
            box_samples(rng, (2.82, 1.0, 0.42), (3.0, 1.7, 0.62), AROUND)]


def _bed(rng: np.random.Generator) -> list[Samples]:
    # A bed: a frame, a mattress on it and a thin headboard along its y+ end.
    return [box_samples(rng, (0.5, 0.6, 0.0), (2.1, 2.6, 0.25), AROUND),
            box_samples(rng, (0.53, 0.63, 0.25), (2.07, 2.54, 0.5), AROUND),
            box_samples(rng, (0.5, 2.54, 0.25), (2.1, 2.6, 1.0), AROUND)]


def _bookcase(rng: np.random.Generator) -> list[Samples]:
    # An open shelf unit: two sides, a top, a back, four shelves, a row of books on
    # each shelf (seen from the front and above) with gaps between them,
    # 2 cm back from the shelves' edges.
    lo, hi, board = (1.5, 1.2), (2.5, 1.55), 0.02
    parts = [box_samples(rng, (x, lo[1], 0.0), (x + board, hi[1], 1.6), AROUND)
             for x in (lo[0], hi[0] - board)]
    parts.append(box_samples(rng, (lo[0], lo[1], 1.58), (hi[0], hi[1], 1.6), AROUND))
    parts.append(box_samples(rng, (lo[0], hi[1] - board, 0.0), (hi[0], hi[1], 1.6), AROUND))
    for z in (0.0, 0.4, 0.8, 1.2):
        parts.append(box_samples(rng, (lo[0] + board, lo[1], z), (hi[0] - board, hi[1], z + board),
                                 AROUND))
        x = lo[0] + board
        while x < hi[0] - board - 0.06:
            width = float(rng.uniform(0.04, 0.12))
            top = z + board + float(rng.uniform(0.2, 0.33))
            parts.append(box_samples(rng, (x, lo[1] + 0.02, z + board),
                                     (min(x + width, hi[0] - board), hi[1], top), ("y-", "z+")))
            x += width + float(rng.uniform(0.0, 0.03))
    return parts


SCENES = {
    "gravity": (_gravity, None),
    "stacked": (_stacked, None),
    "near_wall": (_near_wall, None),
    "front_only": (_front_only, (1.8, 0.5, 1.5)),
    "side_by_side": (_side_by_side, None),
    "apart": (_apart, None),
    "ball": (_ball, None),
    "round_table": (_round_table, None),
    "box": (_box, None),
    "furnished": (_furnished, None),
    "hutch": (_hutch, None),
    "tucked": (_tucked, None),
    "door_leaf": (_door_leaf, None),
    "column": (_column, None),
    "sofa": (_sofa, None),
    "bed": (_bed, None),
    "bookcase": (_bookcase, None),
}
#: Scenes whose objects may overlap: a chair's box reaches under the table top.
OVERLAPPING = ("tucked",)


@pytest.fixture(scope="module")
def scenes() -> dict[str, Result]:
    return {
        name: run(build(np.random.default_rng(k)), viewpoint)
        for k, (name, (build, viewpoint)) in enumerate(SCENES.items())
    }


def only(result: Result) -> Cuboid:
    assert len(result.cuboids) == 1, [(c.lo, c.hi) for c in result.cuboids]
    return result.cuboids[0]


# --------------------------------------------------------------------------- completion rules


def test_gravity_puts_a_half_seen_box_on_the_floor(scenes: dict[str, Result]) -> None:
    box = only(scenes["gravity"])

    assert box.lo[2] == pytest.approx(FLOOR_Z, abs=0.01)
    assert box.hi[2] == pytest.approx(0.7, abs=0.01)
    np.testing.assert_allclose(box.lo[:2], [1.5, 1.0], atol=0.01)
    np.testing.assert_allclose(box.hi[:2], [2.1, 1.5], atol=0.01)
    assert "z-" in box.faces_inferred and "z-" not in box.faces_observed
    assert box.supported_by == "floor"


def test_an_item_on_a_table_is_its_own_object_standing_on_it(
    scenes: dict[str, Result],
) -> None:
    cuboids = scenes["stacked"].cuboids
    assert len(cuboids) == 2, [(c.lo, c.hi) for c in cuboids]
    table, item = sorted(cuboids, key=lambda c: -float(np.prod(c.size)))

    assert table.hi[2] == pytest.approx(0.75, abs=0.02)
    assert table.supported_by == "floor"
    assert item.supported_by == table.id
    assert item.lo[2] == pytest.approx(table.hi[2], abs=0.02)
    np.testing.assert_allclose(item.lo[:2], [1.9, 1.2], atol=0.02)
    np.testing.assert_allclose(item.hi, [2.1, 1.4, 0.9], atol=0.02)


def test_a_shelf_unit_on_a_desk_is_its_own_object_standing_on_it(
    scenes: dict[str, Result],
) -> None:
    cuboids = scenes["hutch"].cuboids
    assert len(cuboids) == 3, [(c.lo, c.hi) for c in cuboids]
    desk, shelf, item = sorted(cuboids, key=lambda c: -float(np.prod(c.size)))

    np.testing.assert_allclose(desk.lo, [0.8, 1.0, 0.0], atol=0.02)
    np.testing.assert_allclose(desk.hi, [2.6, 1.9, 0.75], atol=0.02)
    np.testing.assert_allclose(shelf.lo, [0.9, 1.5, 0.75], atol=0.02)
    np.testing.assert_allclose(shelf.hi, [2.5, 1.85, 1.7], atol=0.02)
    np.testing.assert_allclose(item.hi, [1.8, 1.3, 0.9], atol=0.02)
    assert shelf.supported_by == desk.id and item.supported_by == desk.id


def test_a_chair_tucked_under_a_table_is_its_own_object(scenes: dict[str, Result]) -> None:
    cuboids = scenes["tucked"].cuboids
    assert len(cuboids) == 2, [(c.lo, c.hi) for c in cuboids]
    table, chair = sorted(cuboids, key=lambda c: -float(c.size[0] * c.size[1]))

    np.testing.assert_allclose(table.lo, [1.0, 1.0, 0.0], atol=0.03)
    np.testing.assert_allclose(table.hi, [2.2, 1.8, 0.75], atol=0.03)
    np.testing.assert_allclose(chair.lo, [1.4, 1.6, 0.0], atol=0.03)
    np.testing.assert_allclose(chair.hi, [1.85, 2.05, 0.95], atol=0.03)
    assert chair.supported_by == "floor" and table.supported_by == "floor"
    # The only overlap is the chair's seat under the table top.
    assert shell_violations(cuboids, FLOOR_Z, TOP_Z, WALLS)[0].startswith(
        f"{table.id} and {chair.id} overlap")


@pytest.mark.parametrize(("scene", "lo", "hi"), [
    ("sofa", (1.0, 1.0, 0.0), (3.0, 1.9, 0.9)),
    ("bed", (0.5, 0.6, 0.0), (2.1, 2.6, 1.0)),
    ("bookcase", (1.5, 1.2, 0.0), (2.5, 1.55, 1.6)),
])
def test_furniture_of_parts_is_one_object(scenes: dict[str, Result], scene: str,
                                          lo: tuple[float, float, float],
                                          hi: tuple[float, float, float]) -> None:
    """A sofa's back and arms, a bed's headboard, a shelf unit's boards and
    books are parts of one piece of furniture, not objects of their own."""
    cuboid = only(scenes[scene])

    np.testing.assert_allclose(cuboid.lo, lo, atol=0.03)
    np.testing.assert_allclose(cuboid.hi, hi, atol=0.03)
    assert cuboid.supported_by == "floor"


def test_an_open_door_leaf_and_a_column_are_no_objects(scenes: dict[str, Result]) -> None:
    assert scenes["door_leaf"].cuboids == ()
    (cabinet,) = scenes["column"].cuboids

    np.testing.assert_allclose(cabinet.lo, [2.2, 2.0, 0.0], atol=0.02)
    np.testing.assert_allclose(cabinet.hi, [2.9, 2.5, 0.8], atol=0.02)
    column = scenes["column"].points[:, 0] >= 2.95
    assert np.all(scenes["column"].object_of_sample[column] == -1)


def test_a_box_near_a_wall_gets_its_back_on_the_wall(scenes: dict[str, Result]) -> None:
    cabinet = only(scenes["near_wall"])

    assert cabinet.lo[1] == pytest.approx(WALL["wall_0"].offset, abs=0.001)
    assert cabinet.attached_to == "wall_0"
    assert "y-" in cabinet.faces_inferred
    assert cabinet.hi[1] == pytest.approx(0.52, abs=0.01)  # the front stays where it was seen


def test_a_box_seen_only_from_the_front_reaches_back_to_the_wall(
    scenes: dict[str, Result],
) -> None:
    """Thesis Fig. 5.2: one face seen, the wall behind it bounds the object."""
    cabinet = only(scenes["front_only"])

    assert cabinet.hi[1] == pytest.approx(WALL["wall_2"].offset, abs=0.001)
    assert cabinet.lo[1] == pytest.approx(2.5, abs=0.01)
    assert cabinet.attached_to == "wall_2"
    assert "y+" in cabinet.faces_inferred
    assert cabinet.lo[2] == pytest.approx(FLOOR_Z, abs=0.01)
    np.testing.assert_allclose([cabinet.lo[0], cabinet.hi[0]], [1.5, 2.1], atol=0.02)


# --------------------------------------------------------------------------- splits


@pytest.mark.xfail(
    strict=True,
    reason=(
        "two objects now, but the lower cabinet's hidden side (against the taller one) stops "
        "one voxel short: widths 0.600 and 0.559 m instead of 0.6 and 0.6 (atol 3 cm)"
    ),
)
def test_cabinets_side_by_side_are_two_objects(scenes: dict[str, Result]) -> None:
    cuboids = sorted(scenes["side_by_side"].cuboids, key=lambda c: float(c.lo[0]))
    assert len(cuboids) == 2, [(c.lo.round(3), c.hi.round(3)) for c in cuboids]
    widths = [float(c.size[0]) for c in cuboids]

    np.testing.assert_allclose(widths, [0.6, 0.6], atol=0.03)
    np.testing.assert_allclose([c.hi[2] for c in cuboids], [0.9, 0.6], atol=0.02)
    assert all(c.supported_by == "floor" for c in cuboids)


@pytest.mark.xfail(
    strict=True,
    reason="two 0.4 m boxes 3 cm apart come out as one object x in [1.0, 1.83]: with 3 mm "
    "noise the largest gap between their sorted samples is about 0.8 cm < FINE_GAP 1.5 cm "
    "(they split at 2 mm of noise; 0.5 m boxes never split, being over FINE_GAP_MAX_SIZE)",
)
def test_boxes_a_few_centimetres_apart_are_two_objects(scenes: dict[str, Result]) -> None:
    cuboids = sorted(scenes["apart"].cuboids, key=lambda c: float(c.lo[0]))
    assert len(cuboids) == 2, [(c.lo.round(3), c.hi.round(3)) for c in cuboids]

    np.testing.assert_allclose([cuboids[0].lo[0], cuboids[0].hi[0]], [1.0, 1.4], atol=0.03)
    np.testing.assert_allclose([cuboids[1].lo[0], cuboids[1].hi[0]], [1.43, 1.83], atol=0.03)


# --------------------------------------------------------------------------- shape and clutter


@pytest.mark.xfail(
    strict=True,
    reason="a 0.12 m-radius ball becomes a box-shaped cuboid 0.24 x 0.24 x 0.24 m "
    "(confidence 0.18) holding all its samples: under ROUND_MIN_SIZE 0.3 m its shape is "
    "not judged, so it is never round and never dropped as clutter",
)
def test_a_small_ball_is_clutter_not_an_object(scenes: dict[str, Result]) -> None:
    ball = scenes["ball"]

    assert ball.cuboids == ()
    assert np.all(ball.object_of_sample == -1)


def test_a_round_table_is_a_tight_round_low_confidence_cuboid(
    scenes: dict[str, Result],
) -> None:
    table = only(scenes["round_table"])

    assert table.shape == "round"
    assert table.confidence <= 0.4
    np.testing.assert_allclose(table.lo, [1.5, 1.0, 0.0], atol=0.03)
    np.testing.assert_allclose(table.hi, [2.5, 2.0, 0.75], atol=0.03)


def test_a_box_is_a_box(scenes: dict[str, Result]) -> None:
    box = only(scenes["box"])

    assert box.shape == "box"
    np.testing.assert_allclose(box.lo, [1.5, 1.0, 0.0], atol=0.01)
    np.testing.assert_allclose(box.hi, [2.1, 1.5, 0.7], atol=0.01)
    assert set(AROUND) <= set(box.faces_observed)
    assert box.confidence > 0.6


# --------------------------------------------------------------------------- no intersections


def shell_violations(
    cuboids: tuple[Cuboid, ...], floor_z: float, top_z: float | None, walls: tuple[Wall, ...]
) -> list[str]:
    """Every overlap between cuboids and every crossing of floor, ceiling or a wall."""
    found = []
    for i, a in enumerate(cuboids):
        if a.lo[2] < floor_z - SHELL_TOLERANCE:
            found.append(f"{a.id} is {floor_z - a.lo[2]:.4f} m below the floor")
        if top_z is not None and a.hi[2] > top_z + SHELL_TOLERANCE:
            found.append(f"{a.id} is {a.hi[2] - top_z:.4f} m above the ceiling")
        for w in walls:
            axis, along = w.axis_index, 1 - w.axis_index
            in_span = min(a.hi[along], w.end) - max(a.lo[along], w.start) > SHELL_TOLERANCE
            if (
                in_span
                and a.lo[axis] < w.offset - SHELL_TOLERANCE
                and a.hi[axis] > w.offset + SHELL_TOLERANCE
            ):
                found.append(f"{a.id} [{a.lo[axis]:.3f}, {a.hi[axis]:.3f}] crosses {w.id}")
        for b in cuboids[i + 1 :]:
            overlap = np.clip(np.minimum(a.hi, b.hi) - np.maximum(a.lo, b.lo), 0.0, None)
            if float(np.prod(overlap)) > TOUCH_VOLUME:
                found.append(f"{a.id} and {b.id} overlap by {np.prod(overlap):.2e} m^3")
    return found


@pytest.mark.parametrize("name", [n for n in SCENES if n not in OVERLAPPING])
def test_objects_never_intersect_nor_leave_the_room(
    scenes: dict[str, Result], name: str
) -> None:
    result = scenes[name]

    assert shell_violations(result.cuboids, FLOOR_Z, TOP_Z, WALLS) == []
    assert all(c.label == "object" and c.id == f"object_{k}"
               for k, c in enumerate(result.cuboids))


@pytest.fixture(scope="module")
def quick_cases() -> list[Case]:
    return benchmark_cases(seed=0, quick=True)


@pytest.fixture(scope="module")
def quick_runs(quick_cases: list[Case]) -> dict[str, Reconstruction]:
    return {case.name: reconstruct(case.data) for case in quick_cases}


@pytest.mark.parametrize("index", range(6))
def test_reconstructed_objects_never_intersect_nor_leave_the_room(
    quick_cases: list[Case], quick_runs: dict[str, Reconstruction], index: int
) -> None:
    scene = quick_runs[quick_cases[index].name].scene
    top = scene.ceiling.height if scene.ceiling is not None else None

    assert scene.objects, "a furnished room has objects"
    assert shell_violations(scene.objects, scene.floor.height, top, scene.walls) == []


# --------------------------------------------------------------------------- eq. 5.1, thesis 5.3


@pytest.mark.xfail(
    strict=True,
    reason="20 strays spread over the x+ face 0.3 m beyond it (20 distinct cells) exceed "
    "gamma x the median slice (0.1 x 52 cells): density_edges returns x+ = 2.111 m for a "
    "face at 1.8 m; y and z are within 1.1 cm",
)
def test_density_edges_ignore_stray_samples_beyond_a_face() -> None:
    rng = np.random.default_rng(5)
    lo, hi = (1.0, 1.0, 0.2), (1.8, 1.6, 0.9)
    shell, _ = box_samples(rng, lo, hi, FACE_NAMES)
    strays = np.column_stack(
        [np.full(20, hi[0] + 0.3), rng.uniform(lo[1], hi[1], 20), rng.uniform(lo[2], hi[2], 20)]
    )
    points = np.vstack([shell, strays])
    params = Parameters()

    edges = [
        density_edges(points, axis, params.object_voxel * EDGE_BIN_VOXELS,
                      params.object_voxel, params.edge_gamma)
        for axis in range(3)
    ]

    np.testing.assert_allclose(np.asarray(edges), np.column_stack([lo, hi]), atol=0.03)


def test_completion_keeps_what_was_seen_and_fills_only_unseen_voxels() -> None:
    """Thesis 5.3: the observed samples stay as they are, every face gets samples,
    and none is added where the sensor already saw something."""
    # Binary-exact corners and voxel: a voxel boundary is never a rounding matter.
    voxel = 0.0625
    cuboid = Cuboid("object_0", (1.375, 0.75, 0.3125), (0.75, 0.5, 0.625))
    lo, hi = cuboid.lo, cuboid.hi
    rng = np.random.default_rng(9)
    front, _ = box_samples(rng, tuple(lo), tuple(hi), ("y-", "z+"), density=6000.0)
    handle, _ = box_samples(rng, (1.3, 0.47, 0.3), (1.45, 0.5, 0.35), ("y-",))  # 3 cm proud
    observed = np.vstack([front, handle])

    completed = complete_object(observed, cuboid, voxel)

    np.testing.assert_array_equal(completed[: len(observed)], observed)
    added = completed[len(observed) :]
    assert len(added) > 0
    on_plane = (np.abs(added - lo) < 1e-9) | (np.abs(added - hi) < 1e-9)
    assert np.all(on_plane.any(axis=1)), "added samples lie on the cuboid's faces"
    assert np.all((added >= lo - 1e-9) & (added <= hi + 1e-9))

    def cells(p: NDArray[np.float64]) -> set[tuple[int, ...]]:
        return set(map(tuple, np.floor((p - lo) / voxel).astype(np.int64).tolist()))

    assert not cells(added) & cells(observed), "a voxel already seen got samples added"
    for face in FACE_NAMES:
        axis, side = "xyz".index(face[0]), face[1]
        plane = hi[axis] if side == "+" else lo[axis]
        others = [k for k in range(3) if k != axis]
        near = np.abs(completed[:, axis] - plane) <= 0.5 * voxel
        inside = np.all(
            (completed[:, others] >= lo[others]) & (completed[:, others] <= hi[others]), axis=1
        )
        n = np.ceil((hi[others] - lo[others]) / voxel).astype(np.int64)
        uv = np.clip(np.floor((completed[near & inside][:, others] - lo[others]) / voxel),
                     0, n - 1).astype(np.int64)
        covered = len(np.unique(uv[:, 0] * n[1] + uv[:, 1]))
        assert covered == n[0] * n[1], f"face {face}: {covered} of {n[0] * n[1]} cells"
    front_cells = np.ceil(cuboid.size[0] / voxel) * np.ceil(cuboid.size[2] / voxel)
    on_front = np.abs(added[:, 1] - lo[1]) < 1e-9
    assert on_front.sum() <= 0.1 * front_cells, "the seen front is not filled again"


# --------------------------------------------------------------------------- labels


def _object_samples(rec: Reconstruction) -> tuple[NDArray[np.float64], NDArray[np.int32]]:
    labels = rec.labels.reshape(-1)
    points = rec.points_input.reshape(-1, 3)[labels == LABEL_OBJECT]
    return points @ rec.scene.frame.matrix.T, rec.element_index.reshape(-1)[
        labels == LABEL_OBJECT
    ]


def test_object_labels_point_at_the_cuboid_they_lie_in(
    quick_cases: list[Case], quick_runs: dict[str, Reconstruction]
) -> None:
    case = next(c for c in quick_cases if c.kind == "cloud")
    rec = quick_runs[case.name]
    aligned, element = _object_samples(rec)
    elements = rec.scene.elements
    assert len(aligned) > 0

    assert np.all((element >= 0) & (element < len(elements)))
    first = len(elements) - len(rec.scene.objects)
    assert np.all(element >= first), "object samples point at object elements"
    for k, cuboid in enumerate(rec.scene.objects):
        mine = aligned[element == first + k]
        assert isinstance(elements[first + k], Cuboid)
        assert np.all((mine >= cuboid.lo - 0.03) & (mine <= cuboid.hi + 0.03)), cuboid.id


@pytest.mark.xfail(
    strict=True,
    reason="c01-rect-wou: object F1 0.74 (precision 0.85, recall 0.65): the 0.8 x 1.5 m "
    "table is cut into slivers and a 0.55 m box in a corner is lost; 1066 true object "
    "samples stay clutter",
)
def test_object_labels_match_the_truth(
    quick_cases: list[Case], quick_runs: dict[str, Reconstruction]
) -> None:
    case = next(c for c in quick_cases if c.kind == "cloud")
    predicted = quick_runs[case.name].labels.reshape(-1) == LABEL_OBJECT
    true = case.truth.labels.reshape(-1) == LABEL_OBJECT
    hits = int(np.count_nonzero(predicted & true))
    f1 = 2 * hits / (int(predicted.sum()) + int(true.sum()))

    assert f1 >= 0.85, f"object F1 {f1:.3f}"
