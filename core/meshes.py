"""Closed triangle meshes and the solids made of them: plain values, numpy only.

What :mod:`core.solids` builds with manifold3d and what the exporters read.
They live apart from the builder so that reading them (every exporter, and
``render`` for formats that never look at solids) does not load manifold3d
or scipy. :mod:`core.solids` re-exports them.
"""

from __future__ import annotations

from dataclasses import dataclass
from typing import Literal

import numpy as np
from numpy.typing import NDArray

from manhattan_mesh.core.errors import InvalidInput
from manhattan_mesh.core.options import DEFAULT_THICKNESS

#: Default wall and slab thickness, m (issue 4).

SolidKind = Literal["slab", "wall", "cuboid", "detail"]


@dataclass(frozen=True, slots=True, eq=False)
class TriangleMesh:
    """A closed triangle mesh.

    Parameters
    ----------
    vertices_aligned : (V, 3) float64, aligned frame, m
    triangles : (F, 3) int32
        Vertex indices, counter-clockwise seen from outside (normals out).
    """

    vertices_aligned: NDArray[np.float64]
    triangles: NDArray[np.int32]

    def __post_init__(self) -> None:
        v = np.array(self.vertices_aligned, dtype=np.float64, copy=True)
        f = np.array(self.triangles, dtype=np.int32, copy=True)
        if v.ndim != 2 or v.shape[1] != 3 or f.ndim != 2 or f.shape[1] != 3:
            raise InvalidInput(
                f"a mesh needs (V, 3) vertices and (F, 3) triangles, got {v.shape} and {f.shape}"
            )
        if len(f) and (f.min() < 0 or f.max() >= len(v)):
            raise InvalidInput("triangle indices must refer to the mesh's vertices")
        v.setflags(write=False)
        f.setflags(write=False)
        object.__setattr__(self, "vertices_aligned", v)
        object.__setattr__(self, "triangles", f)

    @property
    def volume(self) -> float:
        """Enclosed volume (divergence theorem), m^3; positive when the normals point out."""
        a, b, c = (self.vertices_aligned[self.triangles[:, k]] for k in range(3))
        return float(np.einsum("ij,ij->i", a, np.cross(b, c)).sum() / 6.0)

    def is_watertight(self) -> bool:
        """Every directed edge appears once and its reverse once: closed and oriented."""
        if not len(self.triangles):
            return False
        f = self.triangles.astype(np.int64)
        directed = np.concatenate([f[:, [0, 1]], f[:, [1, 2]], f[:, [2, 0]]])
        n = int(f.max()) + 1
        keys = directed[:, 0] * n + directed[:, 1]
        reverse = directed[:, 1] * n + directed[:, 0]
        unique, counts = np.unique(keys, return_counts=True)
        return bool((counts == 1).all() and np.isin(reverse, unique).all())

    def vertices(
        self, frame: Literal["input", "aligned", "world"], aligned_from_input: NDArray[np.float64]
    ) -> NDArray[np.float64]:
        """The vertices in the input frame (``R.T @ p_aligned``) or the aligned frame, m.

        ``"world"`` is a posed sequence's input frame (its scene is in the world
        frame of the poses), so it gives the input frame's vertices.
        """
        if frame == "aligned":
            return self.vertices_aligned
        if frame in ("input", "world"):
            return self.vertices_aligned @ np.asarray(aligned_from_input, dtype=np.float64)
        raise InvalidInput(f"frame must be 'input', 'aligned' or 'world', got {frame!r}")


@dataclass(frozen=True, slots=True, eq=False)
class Solid:
    """The closed solid of one scene element.

    ``element_id`` is the element's id in ``scene.json``; ``label`` its class
    (``floor``, ``ceiling``, ``wall`` or ``object``).
    """

    element_id: str
    label: str
    kind: SolidKind
    mesh: TriangleMesh
    volume: float  # m^3, checked against the expected volume


@dataclass(frozen=True, slots=True, eq=False)
class Solids:
    """Every solid of a scene.

    Parameters
    ----------
    structure : tuple of Solid
        Floor, ceiling (if any), walls and oblique walls, in scene order.
    cuboids : tuple of Solid
        One per object, in scene order.
    details : tuple of Solid
        Detail meshes of the objects that have one (``build_solids(detail=True)``).
    thickness : float
        Wall and slab thickness, m.
    top : float
        Aligned z of the walls' top (the ceiling height, or measured), m.
    """

    structure: tuple[Solid, ...]
    cuboids: tuple[Solid, ...]
    details: tuple[Solid, ...] = ()
    thickness: float = DEFAULT_THICKNESS
    top: float = 0.0

    def objects(self, detail: bool) -> tuple[Solid, ...]:
        """The object solids: the detail mesh where there is one and ``detail``, else the cuboid."""
        if not detail:
            return self.cuboids
        by_id = {s.element_id: s for s in self.details}
        return tuple(by_id.get(c.element_id, c) for c in self.cuboids)


__all__ = ["DEFAULT_THICKNESS", "Solid", "SolidKind", "Solids", "TriangleMesh"]
