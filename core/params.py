"""Every tunable of the pipeline, in one validated, frozen value.

Lengths are metres, angles degrees (the names say ``_deg``), counts are
counts. The scene records the value it was built with.
"""

from __future__ import annotations

import dataclasses
import inspect
import math
import re
from collections.abc import Mapping
from dataclasses import dataclass, fields
from typing import Any

from manhattan_mesh.core.errors import InvalidInput

_DOC_ENTRY = re.compile(r"^(?P<name>\w+) : (?P<type>.+)$")


@dataclass(frozen=True, slots=True)
class Parameters:
    """Parameters of the Manhattan pipeline (METHOD.md steps 1-10).

    Attributes
    ----------
    depth_min : float
        Nearest valid depth, m (thesis 3.2.1; Kinect v2's range starts at 0.5 m).
    depth_max : float
        Farthest valid depth, m (thesis 3.2.1 uses 4 m; 4.5 m keeps the far
        wall of a normal room).
    consistency_tolerance : float
        8-neighbour consistency filter: a pixel survives when at least
        ``consistency_min_neighbours`` neighbours lie within this fraction of
        its depth (thesis 3.2.1, "inconsistent with their neighbours").
    consistency_min_neighbours : int
        How many of the 8 neighbours must agree, 1-8.
    downsample_step : int
        Initial pixel stride for depth maps (thesis 3.2.3); 0 chooses it from
        the image size (about 1/160 of the width, at least 2).
    max_downsample_step : int
        The validation feedback loop (thesis Fig. 3.14) stops enlarging the
        stride here.
    cell_size : float
        Density-control cell for point clouds, m (thesis 4.1.2).
    max_cell_size : float
        Largest cell the feedback loop may choose, m.
    normal_neighbours : int
        k of the k-nearest-neighbour PCA normals for point clouds.
    max_points_for_frame : int
        Cap on the samples used to estimate the frame (a seeded subset).
    dense_cloud_points : int
        A cloud of at least this many points is worked on as the means of its
        ``dense_cloud_cell`` cells: every point takes the label and element of
        its cell (a dense scan's millions of points then cost what a few
        hundred thousand do). 0 never does.
    dense_cloud_cell : float
        That cell, m.
    axis_inlier_angle_deg : float
        A normal within this angle of an axis belongs to it (clustering and
        plane hypotheses).
    refine_inlier_angle_deg : float
        Tighter inlier angle for the final rotation refinement.
    validation_patches : int
        Random patches grown to validate the frame (thesis 3.4).
    validation_patch_size : int
        Points per patch (the thesis uses 10).
    validation_angle_deg : float
        A patch agrees with the frame when its normal is within this angle of
        an axis.
    validation_min_agreement : float
        Fraction of planar patches that must agree for the frame to count as
        validated.
    plane_bandwidth : float
        Bandwidth of the 1-D mean shift over plane offsets, m (thesis 3.6).
    plane_tolerance : float
        Base distance from a structure plane for a sample to belong to it, m;
        depth frames add the sensor's axial noise at that depth.
    min_plane_area : float
        Least observed area for a plane to be a structure candidate, m^2.
    wall_min_height : float
        How far above the floor a wall must rise, m (thesis 4.2.1, threshold
        ``ht``); its lower part may hide behind furniture. A depth frame's
        border may cut a wall lower (at least 0.6 m above the floor).
    min_room_height : float
        Least floor-to-ceiling distance for a ceiling, m.
    footprint_resolution : float
        Raster cell for the footprint's occupancy evidence, m.
    outlier_margin : float
        A sample farther than this beyond a wall, below the floor or above the
        ceiling is an outlier (label 6), m.
    depth_noise_base : float
        Axial depth noise at 0.4 m, m: ``sigma(z) = base + quadratic (z - 0.4)^2``
        (Kinect model of Nguyen et al. 2012); widens plane tolerances with depth.
    depth_noise_quadratic : float
        Quadratic coefficient of the axial noise model, 1/m.
    object_voxel : float
        Voxel of the object grid: connected components, splits, completion
        (thesis 5.1, 5.3), m.
    min_object_voxels : int
        Least occupied voxels for a group of samples to be an object.
    split_jump : float
        Two side-by-side objects are split where their top or front steps by
        at least this much (a stove beside a sink; thesis 5.4), m.
    edge_gamma : float
        Eq. 5.1: a cuboid face sits where the density histogram along an axis
        changes by more than this fraction of its peak.
    attach_distance : float
        A face this close to a wall is put against it (``attached_to``), m.
    max_attach_depth : float
        When only an object's front is seen, its back goes to the wall behind
        it if that wall is at most this far (thesis Fig. 5.2), m.
    round_fraction : float
        Below this fraction of samples with Manhattan normals an object is
        round or free-form: a low-confidence cuboid with ``shape="round"``.
    min_round_volume : float
        Round things smaller than this stay clutter (label 5), m^3.
    seed : int
        Seed of every random choice (patches, subsets, k-means).
    """

    depth_min: float = 0.5
    depth_max: float = 4.5
    consistency_tolerance: float = 0.04
    consistency_min_neighbours: int = 4
    downsample_step: int = 0
    max_downsample_step: int = 16
    cell_size: float = 0.05
    max_cell_size: float = 0.2
    normal_neighbours: int = 16
    max_points_for_frame: int = 60_000
    dense_cloud_points: int = 1_000_000
    dense_cloud_cell: float = 0.02
    axis_inlier_angle_deg: float = 15.0
    refine_inlier_angle_deg: float = 6.0
    validation_patches: int = 60
    validation_patch_size: int = 10
    validation_angle_deg: float = 10.0
    validation_min_agreement: float = 0.5
    plane_bandwidth: float = 0.03
    plane_tolerance: float = 0.03
    min_plane_area: float = 0.4
    wall_min_height: float = 1.0
    min_room_height: float = 1.8
    footprint_resolution: float = 0.05
    outlier_margin: float = 0.08
    depth_noise_base: float = 0.0012
    depth_noise_quadratic: float = 0.0019
    object_voxel: float = 0.05
    min_object_voxels: int = 6
    split_jump: float = 0.1
    edge_gamma: float = 0.1
    attach_distance: float = 0.15
    max_attach_depth: float = 1.2
    round_fraction: float = 0.6
    min_round_volume: float = 0.1
    seed: int = 0

    def __post_init__(self) -> None:
        for f in fields(self):
            value = getattr(self, f.name)
            if isinstance(value, bool) or not isinstance(value, int | float):
                raise InvalidInput(f"parameter {f.name} must be a number, got {value!r}")
            if not math.isfinite(value):
                raise InvalidInput(f"parameter {f.name} must be finite, got {value!r}")
            if value < 0:
                raise InvalidInput(f"parameter {f.name} must be >= 0, got {value!r}")
            if f.type == "int" and not float(value).is_integer():
                raise InvalidInput(f"parameter {f.name} must be a whole number, got {value!r}")
        positive = [
            "depth_max", "consistency_tolerance", "max_downsample_step", "cell_size",
            "max_cell_size", "normal_neighbours", "max_points_for_frame", "dense_cloud_cell",
            "axis_inlier_angle_deg", "refine_inlier_angle_deg", "validation_patches",
            "validation_patch_size", "validation_angle_deg", "plane_bandwidth",
            "plane_tolerance", "min_plane_area", "wall_min_height", "min_room_height",
            "footprint_resolution", "outlier_margin", "object_voxel", "min_object_voxels",
            "split_jump", "edge_gamma", "attach_distance", "max_attach_depth",
        ]
        for name in positive:
            if getattr(self, name) <= 0:
                raise InvalidInput(f"parameter {name} must be > 0, got {getattr(self, name)!r}")
        if not 0 <= self.depth_min < self.depth_max:
            raise InvalidInput(
                f"need 0 <= depth_min < depth_max (m), got {self.depth_min} and {self.depth_max}"
            )
        if not 1 <= self.consistency_min_neighbours <= 8:
            raise InvalidInput(
                "consistency_min_neighbours must be 1-8, got "
                f"{self.consistency_min_neighbours}"
            )
        if self.downsample_step < 0 or self.downsample_step > self.max_downsample_step:
            raise InvalidInput(
                f"downsample_step must be 0 (auto) or 1-{self.max_downsample_step}, "
                f"got {self.downsample_step}"
            )
        if self.cell_size > self.max_cell_size:
            raise InvalidInput(
                f"cell_size ({self.cell_size} m) exceeds max_cell_size ({self.max_cell_size} m)"
            )
        if self.normal_neighbours < 5:
            raise InvalidInput(f"normal_neighbours must be >= 5, got {self.normal_neighbours}")
        if not 0 < self.validation_min_agreement <= 1:
            raise InvalidInput(
                "validation_min_agreement must be in (0, 1], got "
                f"{self.validation_min_agreement}"
            )
        if self.refine_inlier_angle_deg > self.axis_inlier_angle_deg:
            raise InvalidInput("refine_inlier_angle_deg must not exceed axis_inlier_angle_deg")
        if not 0 < self.edge_gamma < 1 or not 0 < self.round_fraction < 1:
            raise InvalidInput(
                f"edge_gamma and round_fraction must be in (0, 1), got {self.edge_gamma} "
                f"and {self.round_fraction}"
            )
        if self.axis_inlier_angle_deg >= 45:
            raise InvalidInput(
                f"axis_inlier_angle_deg must be < 45, got {self.axis_inlier_angle_deg}"
            )

    @classmethod
    def names(cls) -> tuple[str, ...]:
        """The parameter names, in declaration order."""
        return tuple(f.name for f in fields(cls))

    @classmethod
    def from_mapping(cls, values: Mapping[str, Any]) -> Parameters:
        """Build from a mapping (CLI options, form fields, JSON), rejecting unknown keys.

        String values are converted to the field's type.
        """
        known = {f.name: f for f in fields(cls)}
        unknown = sorted(set(values) - set(known))
        if unknown:
            raise InvalidInput(
                f"unknown parameter(s) {', '.join(unknown)}; known: {', '.join(known)}"
            )
        converted: dict[str, Any] = {}
        for name, raw in values.items():
            kind = int if known[name].type == "int" else float
            if isinstance(raw, str):
                try:
                    raw = kind(float(raw)) if kind is int and float(raw).is_integer() else kind(raw)
                except ValueError as exc:
                    expected = "a whole number" if kind is int else "a number"
                    raise InvalidInput(
                        f"parameter {name} must be {expected}, got {raw!r}"
                    ) from exc
            converted[name] = raw
        return cls(**converted)

    @classmethod
    def docs(cls) -> dict[str, str]:
        """``name -> description`` from the numpydoc ``Attributes`` section above.

        The README's table and the service's OpenAPI document are made from it.
        """
        doc = inspect.getdoc(cls) or ""
        section = doc.split("Attributes\n----------\n", 1)[1]
        entries: dict[str, list[str]] = {}
        current = None
        for line in section.splitlines():
            match = _DOC_ENTRY.match(line)
            if match:
                current = match["name"]
                entries[current] = []
            elif current is not None and line.strip():
                entries[current].append(line.strip())
        return {name: " ".join(words) for name, words in entries.items()}

    @classmethod
    def types(cls) -> dict[str, type]:
        """``name -> int or float`` of every parameter."""
        return {f.name: int if f.type in ("int", int) else float for f in fields(cls)}

    def to_dict(self) -> dict[str, float | int]:
        """Plain mapping, as recorded in ``scene.json``."""
        return dataclasses.asdict(self)
