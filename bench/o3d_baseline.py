"""The Open3D baseline: what a user would write instead of this project.

Voxel down-sampling, normals, iterative RANSAC plane segmentation
(``segment_plane``), the largest plane taken as the floor, near-vertical
planes as walls, the frame from the floor normal and the first wall's normal;
then DBSCAN (``cluster_dbscan``) on what the floor, ceiling and walls leave,
each cluster's axis-aligned box in that frame an object.
It returns a ``core.scene.Reconstruction`` so that the benchmark's metric code
serves both methods. Open3D is a benchmark dependency only (the ``bench``
extra); ``core`` never imports it.
"""

from __future__ import annotations

import math
from dataclasses import dataclass
from typing import Any

import numpy as np
from numpy.typing import NDArray

from manhattan_mesh.core.inputs import DepthFrame, PointCloud
from manhattan_mesh.core.scene import (
    LABEL_CEILING,
    LABEL_CLUTTER,
    LABEL_FLOOR,
    LABEL_OBJECT,
    LABEL_UNUSED,
    LABEL_WALL,
    Ceiling,
    Cuboid,
    Floor,
    InputInfo,
    ManhattanFrame,
    Reconstruction,
    Scene,
    Wall,
)

FloatArray = NDArray[np.float64]


@dataclass(frozen=True, slots=True)
class BaselineOptions:
    """Knobs of the baseline, with the values a careful user would pick.

    Attributes
    ----------
    voxel_cloud, voxel_depth : float
        Voxel size of ``voxel_down_sample`` for clouds / depth frames, m.
    distance : float
        RANSAC inlier distance of ``segment_plane``, m.
    ransac_iterations : int
    max_planes : int
        Planes extracted at most.
    min_remaining : float
        Stop when fewer than this fraction of the down-sampled points remain.
    vertical_tolerance_deg : float
        A wall's normal is within this angle of horizontal; a horizontal
        plane's normal within this angle of up.
    ceiling_min_height : float
        A horizontal plane this far above the floor is the ceiling, m.
    depth_max : float
        Depth truncation of ``create_from_depth_image``, m.
    cluster_eps_cloud, cluster_eps_depth : float
        Neighbour distance of ``cluster_dbscan`` for clouds / depth frames, m.
    cluster_min_points : int
        ``min_points`` of ``cluster_dbscan``.
    min_cluster_size : int
        Clusters with fewer down-sampled points are dropped (left clutter).
    cluster_other_planes : bool
        Also cluster the points of RANSAC planes that are neither floor,
        ceiling nor wall (table tops, box faces); else only what no plane took.
    threads : int
        Open3D's thread count during the run. ``segment_plane`` runs its
        RANSAC iterations in parallel, and with more than one thread the
        seeded result still depends on scheduling; 1 makes it reproducible.
    """

    voxel_cloud: float = 0.03
    voxel_depth: float = 0.02
    distance: float = 0.02
    ransac_iterations: int = 1000
    max_planes: int = 8
    min_remaining: float = 0.05
    vertical_tolerance_deg: float = 10.0
    ceiling_min_height: float = 1.8
    depth_max: float = 4.5
    cluster_eps_cloud: float = 0.08
    cluster_eps_depth: float = 0.05
    cluster_min_points: int = 10
    min_cluster_size: int = 50
    cluster_other_planes: bool = True
    threads: int = 1


def _vec3(v: FloatArray) -> tuple[float, float, float]:
    x, y, z = (float(c) for c in v)
    return (x, y, z)


def _input_points(data: PointCloud | DepthFrame, options: BaselineOptions) -> FloatArray:
    """Every input sample as (N, 3) or (H*W, 3) float64 input-frame positions, NaN invalid."""
    import open3d as o3d

    if isinstance(data, DepthFrame):
        k = data.intrinsics
        h, w = data.shape
        intrinsic = o3d.camera.PinholeCameraIntrinsic(w, h, k.fx, k.fy, k.cx, k.cy)
        depth = np.nan_to_num(data.depth_m, nan=0.0).astype(np.float32)
        # project_valid_depth_only=False keeps one point per pixel (NaN where invalid),
        # so plane memberships map back to pixels.
        pcd = o3d.geometry.PointCloud.create_from_depth_image(
            o3d.geometry.Image(depth),  # type: ignore[call-overload]
            intrinsic, np.eye(4), depth_scale=1.0,
            depth_trunc=options.depth_max, project_valid_depth_only=False,
        )
        return np.asarray(pcd.points, dtype=np.float64)
    return np.asarray(data.points_input, dtype=np.float64)


def reconstruct_o3d(data: PointCloud | DepthFrame, seed: int = 0,
                    options: BaselineOptions | None = None) -> Reconstruction:
    """Reconstruct a room the naive Open3D way.

    Parameters
    ----------
    data : PointCloud or DepthFrame
    seed : int
        Seed of Open3D's RANSAC (``o3d.utility.random.seed``).
    options : BaselineOptions, optional

    Returns
    -------
    Reconstruction
        Labels: floor 1, ceiling 2, walls 3, clustered objects 4, every other
        sample 5, invalid 0. ``scene.objects`` holds one cuboid per kept
        cluster (``object_0``, ... largest first), the axis-aligned box of its
        down-sampled points in the baseline's own frame.

    Raises
    ------
    RuntimeError
        When not even a floor plane is found.
    """
    import open3d as o3d

    opt = options or BaselineOptions()
    previous_threads = o3d.utility.get_max_threads()
    o3d.utility.set_max_threads(opt.threads)
    try:
        o3d.utility.random.seed(seed)
        return _reconstruct(o3d, data, opt)
    finally:
        o3d.utility.set_max_threads(previous_threads)


def _reconstruct(o3d: Any, data: PointCloud | DepthFrame, opt: BaselineOptions) -> Reconstruction:
    is_depth = isinstance(data, DepthFrame)
    voxel = opt.voxel_depth if is_depth else opt.voxel_cloud

    points_all = _input_points(data, opt)
    valid = np.flatnonzero(np.isfinite(points_all).all(axis=1))
    pcd = o3d.geometry.PointCloud(o3d.utility.Vector3dVector(points_all[valid]))
    down, _, traces = pcd.voxel_down_sample_and_trace(voxel, pcd.get_min_bound(),
                                                      pcd.get_max_bound())
    down.estimate_normals(o3d.geometry.KDTreeSearchParamHybrid(radius=3 * voxel, max_nn=30))
    pts = np.asarray(down.points)
    n_down = len(pts)

    planes: list[tuple[FloatArray, float, NDArray[np.int64]]] = []  # normal, d, down indices
    remaining = np.arange(n_down)
    while len(planes) < opt.max_planes and len(remaining) >= max(opt.min_remaining * n_down, 50):
        sub = down.select_by_index(remaining.tolist())
        model, inlier_list = sub.segment_plane(opt.distance, 3, opt.ransac_iterations)
        inliers = np.asarray(inlier_list, dtype=np.int64)
        if len(inliers) < 3:
            break
        plane = np.asarray(model, dtype=np.float64).ravel()
        scale = float(np.linalg.norm(plane[:3]))
        planes.append((plane[:3] / scale, float(plane[3]) / scale, remaining[inliers]))
        remaining = np.delete(remaining, inliers)
    if not planes:
        raise RuntimeError("open3d baseline: no plane found")

    # The largest plane is the floor; up is its normal, oriented so most points are above.
    floor_i = int(np.argmax([len(p[2]) for p in planes]))
    up, floor_d, floor_idx = planes[floor_i]
    if np.mean(pts @ up + floor_d > 0) < 0.5:
        up, floor_d = -up, -floor_d
    sin_tol = math.sin(math.radians(opt.vertical_tolerance_deg))
    cos_tol = math.cos(math.radians(opt.vertical_tolerance_deg))
    wall_is = [i for i, (n, _, _) in enumerate(planes) if i != floor_i and abs(n @ up) < sin_tol]
    if wall_is:
        x_axis = planes[wall_is[0]][0] - (planes[wall_is[0]][0] @ up) * up
    else:  # no wall: any horizontal direction
        helper = np.eye(3)[int(np.argmin(np.abs(up)))]
        x_axis = helper - (helper @ up) * up
    x_axis /= np.linalg.norm(x_axis)
    aligned_from_input = np.stack([x_axis, np.cross(up, x_axis), up])

    aligned = pts @ aligned_from_input.T
    floor_height = -floor_d  # up . p + d = 0 on the floor plane
    ceiling_i = None
    for i, (n, _, idx) in enumerate(planes):
        if i == floor_i or abs(n @ up) < cos_tol:
            continue
        if np.median(aligned[idx, 2]) - floor_height > opt.ceiling_min_height and (
            ceiling_i is None or len(idx) > len(planes[ceiling_i][2])
        ):
            ceiling_i = i

    centre = np.median(aligned, axis=0)
    walls = []
    for k, i in enumerate(wall_is):
        n, _, idx = planes[i]
        rn = aligned_from_input @ n
        a = 0 if abs(rn[0]) >= abs(rn[1]) else 1
        coord = aligned[idx, a]
        offset = float(np.median(coord))
        along = aligned[idx, 1 - a]
        start, end = float(np.percentile(along, 1)), float(np.percentile(along, 99))
        if not end > start:
            end = start + voxel
        walls.append(Wall(
            f"wall_{k}", "x" if a == 0 else "y", offset, 1 if centre[a] >= offset else -1,
            start, end, 1.0, float(np.median(np.abs(coord - offset))),
        ))

    # Footprint: the walls' bounding rectangle where walls bound both sides, else the floor's.
    floor_xy = aligned[floor_idx, :2]
    bounds = []
    for a in (0, 1):
        offsets = [w.offset for w in walls if w.axis_index == a]
        sides = {w.inward for w in walls if w.axis_index == a}
        if len(sides) == 2:
            bounds.append((min(offsets), max(offsets)))
        else:
            bounds.append((float(floor_xy[:, a].min()), float(floor_xy[:, a].max())))
    (x0, x1), (y0, y1) = bounds
    footprint = ((x0, y0), (x1, y0), (x1, y1), (x0, y1))

    # Labels: plane memberships of the voxels, traced back to the input samples.
    n_samples = len(points_all)
    labels = np.full(n_samples, LABEL_UNUSED, dtype=np.uint8)
    element = np.full(n_samples, -1, dtype=np.int32)
    labels[valid] = LABEL_CLUTTER
    lengths = np.fromiter((len(t) for t in traces), dtype=np.int64, count=n_down)
    members = valid[np.concatenate([np.asarray(t, dtype=np.int64) for t in traces])]
    owner = np.repeat(np.arange(n_down), lengths)
    down_label = np.full(n_down, LABEL_CLUTTER, dtype=np.uint8)
    down_element = np.full(n_down, -1, dtype=np.int32)
    down_label[floor_idx] = LABEL_FLOOR
    down_element[floor_idx] = 0
    next_element = 1
    ceiling = None
    if ceiling_i is not None:
        idx = planes[ceiling_i][2]
        height = float(np.median(aligned[idx, 2]))
        ceiling = Ceiling(height, True, float(np.median(np.abs(aligned[idx, 2] - height))))
        down_label[idx] = LABEL_CEILING
        down_element[idx] = next_element
        next_element += 1
    for k, i in enumerate(wall_is):
        down_label[planes[i][2]] = LABEL_WALL
        down_element[planes[i][2]] = next_element + k
    # Objects: DBSCAN on what floor, ceiling and walls leave; a box per cluster.
    objects = []
    if opt.cluster_other_planes:
        rest = np.flatnonzero(~np.isin(down_label, (LABEL_FLOOR, LABEL_CEILING, LABEL_WALL)))
    else:
        rest = remaining
    if len(rest) >= opt.cluster_min_points:
        eps = opt.cluster_eps_depth if is_depth else opt.cluster_eps_cloud
        cluster = np.asarray(down.select_by_index(rest.tolist()).cluster_dbscan(
            eps, opt.cluster_min_points, print_progress=False), dtype=np.int64)
        sizes = np.bincount(cluster[cluster >= 0])
        kept = [c for c in np.argsort(-sizes, kind="stable") if sizes[c] >= opt.min_cluster_size]
        first_object = next_element + len(wall_is)
        for k, c in enumerate(kept):
            idx = rest[cluster == c]
            lo, hi = aligned[idx].min(axis=0), aligned[idx].max(axis=0)
            objects.append(Cuboid(id=f"object_{k}", center=_vec3((lo + hi) / 2),
                                  size=_vec3(np.maximum(hi - lo, 1e-3))))
            down_label[idx] = LABEL_OBJECT
            down_element[idx] = first_object + k
    labels[members] = down_label[owner]
    element[members] = down_element[owner]

    floor_res = float(np.median(np.abs(aligned[floor_idx, 2] - floor_height)))
    shape = data.shape if isinstance(data, DepthFrame) else (n_samples,)
    scene = Scene(
        input=InputInfo("depth" if is_depth else "points", n_samples, len(valid),
                        data.shape if isinstance(data, DepthFrame) else None, "open3d baseline"),
        frame=ManhattanFrame(
            (_vec3(aligned_from_input[0]), _vec3(aligned_from_input[1]),
             _vec3(aligned_from_input[2])),
            1.0, False, voxel, "m",
        ),
        floor=Floor(floor_height, 1.0, floor_res),
        ceiling=ceiling,
        walls=tuple(walls),
        footprint=footprint,
        objects=tuple(objects),
    )
    return Reconstruction(scene, labels.reshape(shape), element.reshape(shape),
                          points_all.reshape((*shape, 3)))
