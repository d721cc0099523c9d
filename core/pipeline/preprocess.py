"""Steps 1-3 of METHOD.md: clean, down-sample, normals.

Depth maps (thesis chapter 3) are organised: normals come from the image
grid. Point clouds (chapter 4) get density control on a cell grid and
k-nearest-neighbour PCA normals.
"""

from __future__ import annotations

from collections.abc import Callable
from dataclasses import dataclass
from typing import Any

import numpy as np
from numpy.typing import NDArray
from scipy import ndimage
from scipy.spatial import cKDTree

from manhattan_mesh.core.camera import backproject
from manhattan_mesh.core.errors import InvalidInput
from manhattan_mesh.core.inputs import DepthFrame, PointCloud
from manhattan_mesh.core.params import Parameters

#: Pixel offsets of the 8-neighbourhood.
_NEIGHBOURS_8 = ((-1, -1), (-1, 0), (-1, 1), (0, -1), (0, 1), (1, -1), (1, 0), (1, 1))

#: Cosine of the most grazing incidence credited when converting pixels to area.
MIN_INCIDENCE_COS = 0.2

#: Least samples left after cleaning for a reconstruction to make sense.
MIN_SAMPLES = 200


@dataclass(eq=False, slots=True)
class Samples:
    """The working set of the pipeline.

    ``*_input`` arrays are in the input frame, metres. The "full" arrays hold
    one row per valid input sample (what gets labelled); the "sample" arrays
    hold the down-sampled set the frame and planes are estimated from.

    Attributes
    ----------
    kind : "depth" or "points"
    points_input : (M, 3) float64, input frame
        Down-sampled positions (full-resolution positions for depth maps,
        cell means for clouds).
    normals_input : (M, 3) float64, input frame, unit
        Oriented toward the sensor for depth maps; arbitrary sign for clouds.
    weights : (M,) float64, m^2
        Approximate surface area each sample stands for.
    planar : (M,) bool
        Normal is reliable (local surface close to a plane).
    full_points_input : (K, 3) float64, input frame
        Every valid input sample.
    full_normals_input : (K, 3) float64, input frame
        A normal for each valid sample at the down-sampled scale; NaN where
        none could be computed.
    full_index : (K,) int64
        Flat index of each valid sample in the input (pixel or point order);
        for a dense cloud's cell means, their row (``full_of_input`` maps).
    full_sigma : (K,) float64, m
        Expected noise of each valid sample (depth: the sensor model; clouds:
        the noise measured in the scan, :func:`cloud_noise`).
    sigma : (M,) float64, m
        Expected noise of each down-sampled sample (the same models).
    at_border : (M,) bool
        The sample lies at the edge of the sensor's view (depth maps: within
        two strides of the image border); a surface there may go on unseen.
    full_at_border : (K,) bool
        The same for every valid sample.
    n_input : int
        Samples in the input (H*W or N).
    step : float
        Pixel stride (depth) or cell size in m (clouds) used.
    full_of_input : (N,) int64 or None
        For a dense cloud (``Parameters.dense_cloud_points``) the full rows are
        cell means: the row each input point is represented by, -1 for a
        non-finite point. None when the full rows are input samples
        themselves (``full_index``).
    """

    kind: str
    points_input: NDArray[np.float64]
    normals_input: NDArray[np.float64]
    weights: NDArray[np.float64]
    planar: NDArray[np.bool_]
    full_points_input: NDArray[np.float64]
    full_normals_input: NDArray[np.float64]
    full_index: NDArray[np.int64]
    full_sigma: NDArray[np.float64]
    sigma: NDArray[np.float64]
    at_border: NDArray[np.bool_]
    full_at_border: NDArray[np.bool_]
    n_input: int
    step: float
    full_of_input: NDArray[np.int64] | None = None


def axial_noise(depth_m: NDArray[np.float64], params: Parameters) -> NDArray[np.float64]:
    """Axial noise of a depth sensor at depth ``depth_m`` (m), Kinect model.

    ``sigma(z) = base + quadratic (z - 0.4)^2`` (Nguyen, Izadi, Lovell 2012).
    """
    return params.depth_noise_base + params.depth_noise_quadratic * (depth_m - 0.4) ** 2


def clean_depth(depth_m: NDArray[np.float64], params: Parameters) -> NDArray[np.bool_]:
    """Valid-pixel mask: range cut and the 8-neighbour consistency filter (thesis 3.2.1).

    Parameters
    ----------
    depth_m : (H, W) float64, metres, NaN where invalid

    Returns
    -------
    valid : (H, W) bool
        In ``[depth_min, depth_max]`` and consistent with at least
        ``consistency_min_neighbours`` of its 8 neighbours (depth within
        ``consistency_tolerance`` of its own, relative). Flying pixels at
        depth edges and isolated speckle fail the test.
    """
    finite = np.isfinite(depth_m)
    in_range = finite & (depth_m >= params.depth_min) & (depth_m <= params.depth_max)
    z = np.where(finite, depth_m, 0.0)
    padded = np.pad(z, 1, mode="constant", constant_values=0.0)
    height, width = z.shape

    def at(dv: int, du: int) -> NDArray[np.float64]:
        window: NDArray[np.float64] = padded[1 + dv : 1 + dv + height, 1 + du : 1 + du + width]
        return window

    return in_range & consistent_with_neighbours(at, z, params)


def consistent_with_neighbours(
    at: Callable[[int, int], NDArray[Any]], z: NDArray[Any], params: Parameters
) -> NDArray[np.bool_]:
    """Whether each pixel's depth agrees with at least ``consistency_min_neighbours``
    of its 8 neighbours (within ``consistency_tolerance`` of its own, relative).

    ``at(dv, du)``: the depths of the neighbours at that offset, shaped as
    ``z`` (0 where none); ``z``: the pixels' own depths, m.
    """
    agree = np.zeros(z.shape, dtype=np.int16)
    tolerance = params.consistency_tolerance * z
    for dv, du in _NEIGHBOURS_8:
        nb = at(dv, du)
        agree += (nb > 0) & (np.abs(nb - z) <= tolerance)
    out: NDArray[np.bool_] = agree >= params.consistency_min_neighbours
    return out


def auto_step(width: int) -> int:
    """Default pixel stride: about 1/160 of the image width, at least 2 (thesis 3.2.3)."""
    return max(2, round(width / 160))


def depth_normals(
    points_cam: NDArray[np.float64], valid: NDArray[np.bool_], step: int
) -> NDArray[np.float64]:
    """Normals from the image grid at the down-sampled scale (thesis 3.2.3).

    Positions are box-averaged over a ``(2 step + 1)`` window of valid pixels
    (texture is smoothed away at the scale of the stride), then the normal is
    the cross product of central differences ``step`` pixels apart. Normals
    point toward the camera.

    Parameters
    ----------
    points_cam : (H, W, 3) float64, camera frame, metres
    valid : (H, W) bool
    step : int, px

    Returns
    -------
    normals_cam : (H, W, 3) float64, camera frame; NaN where undefined
    """
    size = 2 * step + 1
    s = step
    count = ndimage.uniform_filter(valid.astype(np.float64), size=size, mode="constant")
    enough = valid & (count > 0.5)
    ok = np.zeros_like(valid)
    ok[s:-s, s:-s] = (
        enough[s:-s, 2 * s :]
        & enough[s:-s, : -2 * s]
        & enough[2 * s :, s:-s]
        & enough[: -2 * s, s:-s]
    )
    has_count = count > 0
    # Channel by channel (contiguous (H, W) planes): the smoothed position, then
    # its central differences across and down the image.
    dx = np.zeros((3, *valid.shape))
    dy = np.zeros((3, *valid.shape))
    for c in range(3):
        channel = ndimage.uniform_filter(np.where(valid, points_cam[..., c], 0.0), size=size,
                                         mode="constant")
        smooth = np.divide(channel, count, out=np.zeros_like(channel), where=has_count)
        smooth[~np.isfinite(smooth)] = 0.0
        np.subtract(smooth[:, 2 * s :], smooth[:, : -2 * s], out=dx[c][:, s:-s])
        np.subtract(smooth[2 * s :, :], smooth[: -2 * s, :], out=dy[c][s:-s, :])
    # A neighbour across a depth edge would tilt the normal: require the four
    # differences to be short compared with the depth.
    z = points_cam[..., 2]
    limit = 6.0 * s * np.where(valid & np.isfinite(z), z, 0.0) / 500.0 + 0.05
    ok &= (np.sqrt(dx[0] ** 2 + dx[1] ** 2 + dx[2] ** 2) < limit * 2)
    ok &= (np.sqrt(dy[0] ** 2 + dy[1] ** 2 + dy[2] ** 2) < limit * 2)
    normals = np.empty((*valid.shape, 3))
    normals[..., 0] = dx[1] * dy[2] - dx[2] * dy[1]
    normals[..., 1] = dx[2] * dy[0] - dx[0] * dy[2]
    normals[..., 2] = dx[0] * dy[1] - dx[1] * dy[0]
    norm = np.linalg.norm(normals, axis=-1)
    ok &= valid & (norm > 0)
    with np.errstate(invalid="ignore", divide="ignore"):
        normals /= norm[..., None]
    # Invalid pixels (NaN positions) are not ok and end up NaN whichever way they face.
    with np.errstate(invalid="ignore"):
        facing = np.einsum("hwc,hwc->hw", normals, points_cam) > 0
    normals *= np.where(ok, np.where(facing, -1.0, 1.0), np.nan)[..., None]
    return normals


def check_depth(frame: DepthFrame, params: Parameters) -> NDArray[np.bool_]:
    """The valid-pixel mask (:func:`clean_depth`), once the frame is known to be usable.

    Raises InvalidInput when fewer than ``MIN_SAMPLES`` pixels are valid, or
    when every valid pixel holds the same depth: no sensor sees a room as one
    constant value (a flat image, a wrong file or encoding).
    """
    depth = frame.depth_m
    valid = clean_depth(depth, params)
    n_valid = int(valid.sum())
    if n_valid < MIN_SAMPLES:
        raise InvalidInput(
            f"only {n_valid} of {depth.size} depth pixels are valid within "
            f"{params.depth_min}-{params.depth_max} m; expected at least {MIN_SAMPLES} "
            "(wrong depth scale or encoding?)"
        )
    values = depth[valid]
    if float(values.min()) == float(values.max()):
        raise InvalidInput(
            f"every one of the {n_valid} valid depth pixels is {float(values[0]):.6g} m; "
            "expected the varying depth of a room (a constant image: the wrong file or "
            "encoding?)"
        )
    return valid


def check_cloud(cloud: PointCloud) -> tuple[NDArray[np.int64], NDArray[np.float64]]:
    """The finite points' indices and the points, once the cloud is known to be usable.

    Raises InvalidInput when fewer than ``MIN_SAMPLES`` points are finite, or
    when they span less than 0.5 m or more than 1 km (a room in metres spans
    neither: identical points, another unit).
    """
    points = cloud.points_input
    finite = np.isfinite(points[:, 0]) & np.isfinite(points[:, 1]) & np.isfinite(points[:, 2])
    if finite.all():
        full_index = np.arange(len(points), dtype=np.int64)
        full_points = points
    else:
        full_index = np.flatnonzero(finite).astype(np.int64)
        full_points = points[finite]
    if len(full_points) < MIN_SAMPLES:
        raise InvalidInput(
            f"point cloud from {cloud.source} has {len(full_points)} finite points; "
            f"expected at least {MIN_SAMPLES}"
        )
    extent = column_max(full_points) - column_min(full_points)
    if float(extent.max()) < 0.5:
        raise InvalidInput(
            f"point cloud spans only {extent.max():.3g} m; expected a room in metres "
            "(coordinates in another unit?)"
        )
    if float(extent.max()) > 1000.0:
        raise InvalidInput(
            f"point cloud spans {extent.max():.3g} m; expected a room in metres "
            "(coordinates in millimetres?)"
        )
    return full_index, full_points


def check_input(data: DepthFrame | PointCloud, params: Parameters) -> None:
    """The checks a reconstruction makes before its work, alone (the service's upload).

    Raises InvalidInput as :func:`check_depth` or :func:`check_cloud` would.
    """
    if isinstance(data, DepthFrame):
        check_depth(data, params)
    else:
        check_cloud(data)


def prepare_depth(frame: DepthFrame, params: Parameters, step: int) -> Samples:
    """Clean, back-project, compute normals and down-sample a depth frame.

    Samples are every ``step``-th pixel, with positions read from the
    full-resolution map (thesis 3.2.3, Fig. 3.10).
    """
    depth = frame.depth_m
    valid = check_depth(frame, params)
    points_cam = backproject(np.where(valid, depth, np.nan), frame.intrinsics)
    normals_cam = depth_normals(points_cam, valid, step)
    has_normal = np.isfinite(normals_cam[..., 0])

    grid = np.zeros_like(valid)
    grid[::step, ::step] = True
    margin = 2 * step
    border = np.zeros_like(valid)
    border[:margin, :] = border[-margin:, :] = True
    border[:, :margin] = border[:, -margin:] = True
    take = grid & valid & has_normal
    z = depth[take]
    # Area a pixel covers at depth z grows with z^2 (pinhole); a stride of
    # ``step`` multiplies it by step^2.
    normals = normals_cam[take]
    rays = points_cam[take] / np.linalg.norm(points_cam[take], axis=1, keepdims=True)
    # Surface area grows with 1/cos(incidence) on oblique surfaces (floors).
    incidence = np.maximum(np.abs(np.einsum("mc,mc->m", normals, rays)), MIN_INCIDENCE_COS)
    pixel_area = (z / frame.intrinsics.fx) * (z / frame.intrinsics.fy) * step * step / incidence
    flat_full = np.flatnonzero(valid)
    full_points = points_cam.reshape(-1, 3)[flat_full]
    full_normals = normals_cam.reshape(-1, 3)[flat_full]
    return Samples(
        kind="depth",
        points_input=points_cam[take],
        normals_input=normals,
        weights=pixel_area,
        planar=np.ones(len(z), dtype=bool),
        full_points_input=full_points,
        full_normals_input=full_normals,
        full_index=flat_full.astype(np.int64),
        full_sigma=axial_noise(full_points[:, 2], params),
        sigma=axial_noise(z, params),
        at_border=border[take],
        full_at_border=border.reshape(-1)[flat_full],
        n_input=int(depth.size),
        step=float(step),
    )


def column_min(values: NDArray[Any]) -> NDArray[Any]:
    """``values.min(axis=0)`` of an (N, C) array, a column at a time (several times
    faster for millions of rows than numpy's reduction across them)."""
    return np.array([values[:, c].min() for c in range(values.shape[1])])


def column_max(values: NDArray[Any]) -> NDArray[Any]:
    """``values.max(axis=0)`` of an (N, C) array, a column at a time."""
    return np.array([values[:, c].max() for c in range(values.shape[1])])


#: ``cell_grid`` counts on a dense grid up to this many cells per point (or
#: ``MIN_DENSE_CELLS``), and sorts the points' cell keys beyond.
DENSE_CELL_FACTOR = 4
MIN_DENSE_CELLS = 1 << 22


def cell_grid(
    points: NDArray[np.float64], cell_size: float
) -> tuple[NDArray[np.float64], NDArray[np.int64], NDArray[np.int64]]:
    """Density control: one averaged point per occupied cell (thesis 4.1.2).

    Parameters
    ----------
    points : (N, 3) float64, any frame, metres
    cell_size : float, m

    Returns
    -------
    cell_points : (C, 3) float64, same frame: mean of the points in each cell
    cell_of_point : (N,) int64: the cell each point fell into
    counts : (C,) int64: points per cell
    """
    # Offsets from the lowest corner are >= 0, so truncation is the floor; a
    # column at a time, as a room's millions of points make every (N, 3)
    # temporary costly.
    lo = column_min(points)
    keys = []
    for c in range(3):
        column = points[:, c] - lo[c]
        column /= cell_size
        keys.append(column.astype(np.int64))
        del column
    dims = np.array([int(k.max()) + 1 for k in keys])
    # One integer per cell: a 1-D unique is far cheaper than a row-wise one.
    flat = keys[0]
    flat *= dims[1]
    flat += keys[1]
    flat *= dims[2]
    flat += keys[2]
    del keys
    n_cells = int(np.prod(dims))
    if n_cells <= max(DENSE_CELL_FACTOR * len(points), MIN_DENSE_CELLS):
        # A room's grid is small: a dense count and a rank per occupied cell
        # give np.unique's answer (cells in key order) without sorting the points.
        per_cell = np.bincount(flat, minlength=n_cells)
        occupied = per_cell > 0
        rank = np.cumsum(occupied, dtype=np.int64) - 1
        cell_of_point = rank[flat]
        counts = per_cell[occupied]
    else:
        _, cell_of_point, counts = np.unique(flat, return_inverse=True, return_counts=True)
        cell_of_point = cell_of_point.reshape(-1)
    sums = np.stack(
        [np.bincount(cell_of_point, weights=points[:, c], minlength=len(counts)) for c in range(3)],
        axis=1,
    )
    return sums / counts[:, None], cell_of_point, counts


def knn_normals(
    points: NDArray[np.float64], k: int
) -> tuple[NDArray[np.float64], NDArray[np.float64]]:
    """Normals by PCA over the k nearest neighbours (scipy cKDTree), thesis 3.2.3.

    Parameters
    ----------
    points : (M, 3) float64, input frame, metres

    Returns
    -------
    normals : (M, 3) float64, input frame, unit, arbitrary sign
    curvature : (M,) float64: smallest eigenvalue over the eigenvalue sum
        (0 on a perfect plane, 1/3 for isotropic scatter).
    """
    k = min(k, len(points))
    tree = cKDTree(points)
    _, neighbours = tree.query(points, k=k, workers=-1)
    # Coordinates as (3, M, k) planes, centred on each neighbourhood's mean.
    local = np.moveaxis(points[neighbours], 2, 0)
    local -= local.mean(axis=2, keepdims=True)
    covariance = np.empty((len(points), 3, 3))
    for i in range(3):
        for j in range(i, 3):
            covariance[:, i, j] = covariance[:, j, i] = np.einsum(
                "mk,mk->m", local[i], local[j]) / k
    smallest, normals = smallest_eigenpairs(covariance)
    total = np.trace(covariance, axis1=1, axis2=2)
    with np.errstate(invalid="ignore", divide="ignore"):
        curvature = np.where(total > 0, np.maximum(smallest, 0.0) / total, 1.0)
    return normals, curvature


def smallest_eigenpairs(
    matrices: NDArray[np.float64],
) -> tuple[NDArray[np.float64], NDArray[np.float64]]:
    """Smallest eigenvalue and its unit eigenvector of symmetric 3x3 matrices.

    The eigenvalues in closed form (the trigonometric solution of the
    characteristic cubic), the eigenvector as the longest cross product of
    two rows of ``A - lambda I``: a few passes over the array where
    ``np.linalg.eigh`` calls LAPACK once per matrix (tens of times slower for
    the ~10^5 neighbourhoods of a room). Matrices whose smallest eigenvalue
    is not well separated (isotropic or line-like neighbourhoods) go
    through ``eigh``.

    Parameters
    ----------
    matrices : (M, 3, 3) float64, symmetric

    Returns
    -------
    values : (M,) float64
    vectors : (M, 3) float64, unit, sign arbitrary
    """
    a, b, c = matrices[:, 0, 0], matrices[:, 1, 1], matrices[:, 2, 2]
    d, e, f = matrices[:, 0, 1], matrices[:, 1, 2], matrices[:, 0, 2]
    q = (a + b + c) / 3.0
    off = d * d + e * e + f * f
    p = np.sqrt(((a - q) ** 2 + (b - q) ** 2 + (c - q) ** 2 + 2.0 * off) / 6.0)
    safe = np.where(p > 0, p, 1.0)
    ba, bb, bc = (a - q) / safe, (b - q) / safe, (c - q) / safe
    bd, be, bf = d / safe, e / safe, f / safe
    half_det = 0.5 * (ba * (bb * bc - be * be) - bd * (bd * bc - be * bf)
                      + bf * (bd * be - bb * bf))
    phi = np.arccos(np.clip(half_det, -1.0, 1.0)) / 3.0
    values = q + 2.0 * p * np.cos(phi + 2.0 * np.pi / 3.0)
    middle = q + 2.0 * p * np.cos(phi - 2.0 * np.pi / 3.0)
    rows = matrices - values[:, None, None] * np.eye(3)
    crosses = np.stack([np.cross(rows[:, 0], rows[:, 1]), np.cross(rows[:, 0], rows[:, 2]),
                        np.cross(rows[:, 1], rows[:, 2])], axis=1)
    lengths = np.linalg.norm(crosses, axis=2)
    best = np.argmax(lengths, axis=1)
    take = np.arange(len(matrices))
    longest = lengths[take, best]
    vectors = crosses[take, best] / np.where(longest > 0, longest, 1.0)[:, None]
    # The cross products lose precision as the two smallest eigenvalues meet.
    spread = np.maximum(middle - values, 0.0)
    unsure = (p <= 0) | (spread <= EIGEN_SEPARATION * np.maximum(p, 1e-300)) | (longest <= 0)
    if unsure.any():
        exact_values, exact_vectors = np.linalg.eigh(matrices[unsure])
        values[unsure] = exact_values[:, 0]
        vectors[unsure] = exact_vectors[:, :, 0]
    return values, vectors


#: ``smallest_eigenpairs`` trusts its closed form when the two smallest
#: eigenvalues are at least this far apart, relative to the matrix's spread.
EIGEN_SEPARATION = 1e-3


#: The scan's noise is measured on an even subset of at most this many raw points.
NOISE_MAX_POINTS = 2_000_000
#: Least raw points in a cell for its scatter to measure the scan's noise.
NOISE_CELL_POINTS = 8
#: The noise is this percentile of the cells' scatter across their surface
#: (most cells lie on flat surfaces; corners and clutter scatter more).
NOISE_PERCENTILE = 50
#: Cells of the noise measurement, in density-control cells: wide enough to
#: hold the noise of a 2 cm scan, small enough for surfaces to be flat in them.
NOISE_CELL_FACTOR = 3.0


def cloud_noise(
    points: NDArray[np.float64], cell_of_point: NDArray[np.int64], n_cells: int
) -> float:
    """The noise of a scan, m: the scatter of raw points across the surface they sample.

    Within a small cell (a few centimetres) a surface is flat, so the
    smallest principal spread of the cell's raw points is the noise along
    the surface normal. The scatter of every cell with at least
    ``NOISE_CELL_POINTS`` points comes from one set of bincounts (no loop over
    cells); the ``NOISE_PERCENTILE``-th percentile is returned (0 when too
    few cells are dense enough: a sparse scan has its noise averaged away).

    Parameters
    ----------
    points : (N, 3) float64, input frame, m
    cell_of_point : (N,) int64, the cell of each point (:func:`cell_grid`)
    """
    counts = np.bincount(cell_of_point, minlength=n_cells).astype(np.float64)
    dense = counts >= NOISE_CELL_POINTS
    if int(dense.sum()) < 50:
        return 0.0
    centred = points - points.mean(axis=0)
    moments = np.empty((n_cells, 3, 3))
    means = np.stack([np.bincount(cell_of_point, weights=centred[:, i], minlength=n_cells)
                      for i in range(3)], axis=1) / np.maximum(counts, 1.0)[:, None]
    for i in range(3):
        for j in range(i, 3):
            m = np.bincount(cell_of_point, weights=centred[:, i] * centred[:, j],
                            minlength=n_cells) / np.maximum(counts, 1.0)
            moments[:, i, j] = moments[:, j, i] = m
    covariance = moments[dense] - means[dense][:, :, None] * means[dense][:, None, :]
    smallest = np.linalg.eigvalsh(covariance)[:, 0]
    n = counts[dense]
    spread = np.sqrt(np.maximum(smallest, 0.0) * n / (n - 1.0))
    return float(np.percentile(spread, NOISE_PERCENTILE))


#: Above this surface variation a cloud normal is not used for the frame; a
#: noisy scan raises the bar to three times its quartile of surface variation
#: (the flat surfaces' own noise), up to the second bound (isotropic scatter,
#: outliers, is 1/3).
MAX_PLANAR_CURVATURE = 0.03
MAX_NOISY_CURVATURE = 0.15
#: A quartile of surface variation above this is scatter, not noisy surfaces.
NOISY_QUARTILE = 0.1


def prepare_cloud(cloud: PointCloud, params: Parameters, cell_size: float) -> Samples:
    """Density control on a cell grid and k-NN normals for a point cloud (thesis 4.1)."""
    points = cloud.points_input
    full_index, full_points = check_cloud(cloud)
    raw_points = full_points
    full_of_input = None
    if 0 < params.dense_cloud_points <= len(full_points):
        # A dense scan: the means of small cells stand for its points from here on.
        full_points, rep_of_point, _ = cell_grid(raw_points, params.dense_cloud_cell)
        if len(raw_points) == len(points):
            full_of_input = rep_of_point
        else:
            full_of_input = np.full(len(points), -1, dtype=np.int64)
            full_of_input[full_index] = rep_of_point
        full_index = np.arange(len(full_points), dtype=np.int64)  # labels go by full_of_input
    cell_points, cell_of_point, _ = cell_grid(full_points, cell_size)
    if len(cell_points) < MIN_SAMPLES:
        raise InvalidInput(
            f"point cloud occupies only {len(cell_points)} cells of {cell_size} m; "
            "it is too small or too sparse for a room"
        )
    normals, curvature = knn_normals(cell_points, params.normal_neighbours)
    # A noisy scan of surfaces has a quartile of surface variation well below
    # isotropic scatter's; scattered points without surfaces do not.
    quartile = float(np.percentile(curvature, 25))
    flat = (float(np.clip(3.0 * quartile, MAX_PLANAR_CURVATURE, MAX_NOISY_CURVATURE))
            if quartile <= NOISY_QUARTILE else MAX_PLANAR_CURVATURE)
    # The noise is the raw points' scatter; a dense scan's even subset has plenty.
    noisy = raw_points[:: max(1, len(raw_points) // NOISE_MAX_POINTS)]
    _, noise_cell, noise_counts = cell_grid(noisy, NOISE_CELL_FACTOR * cell_size)
    noise = cloud_noise(noisy, noise_cell, len(noise_counts))
    return Samples(
        kind="points",
        points_input=cell_points,
        normals_input=normals,
        weights=np.full(len(cell_points), cell_size * cell_size),
        planar=curvature < flat,
        full_points_input=full_points,
        full_normals_input=normals[cell_of_point],
        full_index=full_index,
        full_sigma=np.full(len(full_points), noise),
        sigma=np.full(len(cell_points), noise),
        at_border=np.zeros(len(cell_points), dtype=bool),
        full_at_border=np.zeros(len(full_points), dtype=bool),
        n_input=cloud.n_samples,
        step=float(cell_size),
        full_of_input=full_of_input,
    )
