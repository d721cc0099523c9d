"""Step 9 of METHOD.md: hypothesis planes by 1-D mean shift (thesis 3.6, 5.3).

The samples whose normals agree with an axis are projected onto it; the
modes of the density of those offsets are candidate planes. A plane sits at
its *dense, consistent mode*, not at the mean of everything near it, so
points behind a wall (window reflections, openings) cannot drag it outward
(the failure of thesis 4.4).
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np
from numpy.typing import NDArray
from scipy.ndimage import gaussian_filter1d

#: Histogram bins per bandwidth for the density of offsets.
_BINS_PER_BANDWIDTH = 4


@dataclass(frozen=True, slots=True)
class PlaneHypothesis:
    """A candidate plane ``aligned[axis] == offset``.

    Attributes
    ----------
    axis : int, 0-2 (aligned x, y, z)
    offset : float, m, aligned frame
    support : float, m^2: area of the samples within ``tolerance`` of it
    n_samples : int
    tolerance : float, m: half-width of the inlier band used
    """

    axis: int
    offset: float
    support: float
    n_samples: int
    tolerance: float


def local_maxima(values: NDArray[np.float64], height: float) -> NDArray[np.intp]:
    """Indices of the local maxima of ``values`` at least ``height`` high, ascending.

    ``scipy.signal.find_peaks(values, height=height)[0]`` exactly: a peak is
    higher than its neighbours on both sides; a flat top is one peak, at its
    middle (rounded down); the ends of the array are never peaks. Written
    here because importing ``scipy.signal`` costs over a second per process
    (it pulls in ``scipy.stats``), and this is all the pipeline needs of it.
    """
    if len(values) < 3:
        return np.empty(0, dtype=np.intp)
    step = np.diff(values)
    # Only the strict changes matter: a flat run between them is one peak's top.
    changed = np.flatnonzero(step != 0)
    if len(changed) < 2:
        return np.empty(0, dtype=np.intp)
    rises = step[changed] > 0
    # A rise into changed[i] + 1 followed (after a flat run) by a fall out of changed[i + 1].
    top = rises[:-1] & ~rises[1:]
    left = changed[:-1][top] + 1
    right = changed[1:][top]
    peaks = (left + right) // 2
    return peaks[values[peaks] >= height]


def offset_modes(
    offsets: NDArray[np.float64],
    weights: NDArray[np.float64],
    bandwidth: float,
    min_support: float,
) -> NDArray[np.float64]:
    """Modes of the weighted 1-D density of ``offsets`` (Gaussian kernel mean shift).

    The density is evaluated on a histogram (bins of ``bandwidth / 4``)
    smoothed by the Gaussian kernel, its local maxima start mean-shift
    iterations on the raw offsets (thesis eq. 3.5), which converge to the
    modes.

    Parameters
    ----------
    offsets : (M,) float64, m
    weights : (M,) float64, m^2
    bandwidth : float, m: standard deviation of the kernel
    min_support : float, m^2: least kernel mass (area) near a mode

    Returns
    -------
    modes : (K,) float64, m, ascending
    """
    if len(offsets) == 0:
        return np.empty(0)
    bin_width = bandwidth / _BINS_PER_BANDWIDTH
    lo = float(offsets.min()) - 3 * bandwidth
    n_bins = int(np.ceil((float(offsets.max()) + 3 * bandwidth - lo) / bin_width)) + 1
    if n_bins > 2_000_000:
        raise ValueError(f"offset range too large for a histogram: {n_bins} bins")
    index = ((offsets - lo) / bin_width).astype(np.int64)
    hist = np.bincount(index, weights=weights, minlength=n_bins).astype(np.float64)
    density = gaussian_filter1d(hist, _BINS_PER_BANDWIDTH, mode="constant")
    # Mass within +-1 bandwidth of a peak is about 0.68 of the kernel-smoothed
    # density times its width; compare with the least support wanted.
    mass_scale = np.sqrt(2 * np.pi) * _BINS_PER_BANDWIDTH
    peaks = local_maxima(density, min_support / mass_scale)
    if len(peaks) == 0:
        return np.empty(0)
    modes = lo + (peaks + 0.5) * bin_width
    order = np.argsort(offsets)
    sorted_offsets = offsets[order]
    sorted_weights = weights[order]
    for _ in range(20):
        left = np.searchsorted(sorted_offsets, modes - 3 * bandwidth)
        right = np.searchsorted(sorted_offsets, modes + 3 * bandwidth)
        new = modes.copy()
        for i, (a, b) in enumerate(zip(left, right, strict=True)):
            if b <= a:
                continue
            x = sorted_offsets[a:b]
            k = sorted_weights[a:b] * np.exp(-0.5 * ((x - modes[i]) / bandwidth) ** 2)
            total = k.sum()
            if total > 0:
                new[i] = float(k @ x / total)
        shift = np.abs(new - modes).max()
        modes = new
        if shift < 1e-6:
            break
    modes = np.unique(np.round(modes / (bandwidth / 2)) * (bandwidth / 2))
    return np.sort(modes)


def refine_offset(
    offsets: NDArray[np.float64], mode: float, tolerance: float, iterations: int = 3
) -> tuple[float, NDArray[np.bool_]]:
    """Offset of the plane at ``mode``: mean of the samples within ``tolerance``.

    The band is re-centred a few times; samples outside it (behind a wall,
    on furniture) never enter.

    Returns
    -------
    offset : float, m
    inliers : (M,) bool
    """
    center = mode
    inliers = np.abs(offsets - center) <= tolerance
    for _ in range(iterations):
        if not inliers.any():
            break
        center = float(np.median(offsets[inliers]))
        inliers = np.abs(offsets - center) <= tolerance
    if inliers.any():
        # Mean within a band of half the tolerance: precise and still robust.
        core = np.abs(offsets - center) <= tolerance * 0.5
        if core.sum() >= 3:
            center = float(offsets[core].mean())
    return center, inliers


def hypothesis_planes(
    points_aligned: NDArray[np.float64],
    normals_aligned: NDArray[np.float64],
    weights: NDArray[np.float64],
    *,
    inlier_angle_deg: float,
    bandwidth: float,
    tolerance: float,
    min_support: float,
) -> list[list[PlaneHypothesis]]:
    """Candidate planes along each aligned axis (thesis 3.6).

    Parameters
    ----------
    points_aligned : (M, 3) float64, aligned frame, m
    normals_aligned : (M, 3) float64, aligned frame, unit
    weights : (M,) float64, m^2

    Returns
    -------
    planes : three lists (axes x, y, z) of PlaneHypothesis, ascending offset
    """
    cos_in = np.cos(np.radians(inlier_angle_deg))
    out: list[list[PlaneHypothesis]] = []
    for axis in range(3):
        along = np.abs(normals_aligned[:, axis]) >= cos_in
        offsets = points_aligned[along, axis]
        w = weights[along]
        planes: list[PlaneHypothesis] = []
        for mode in offset_modes(offsets, w, bandwidth, min_support * 0.5):
            offset, inliers = refine_offset(offsets, float(mode), tolerance)
            support = float(w[inliers].sum())
            if support >= min_support:
                planes.append(
                    PlaneHypothesis(axis, offset, support, int(inliers.sum()), tolerance)
                )
        merged: list[PlaneHypothesis] = []
        for plane in sorted(planes, key=lambda p: p.offset):
            if merged and plane.offset - merged[-1].offset < tolerance:
                if plane.support > merged[-1].support:
                    merged[-1] = plane
                continue
            merged.append(plane)
        out.append(merged)
    return out
