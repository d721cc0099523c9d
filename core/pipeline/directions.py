"""Steps 4, 5 and 7 of METHOD.md: features and the major directions.

Normals are axial data: ``n`` and ``-n`` are the same direction. The thesis
clusters (azimuth, zenith) pairs (eq. 3.1, 3.2) with k-means and EM (3.3.1)
and mean shift (3.3.2); the azimuth wraps at +-pi and the zenith pole is
singular, so here the features are taken in a rotated chart that puts both
seams where no cluster is, and the EM itself runs on the sphere (a Watson
mixture with a uniform background), where there are no seams at all.
"""

from __future__ import annotations

import math
from functools import cache

import numpy as np
from numpy.typing import NDArray
from scipy.cluster.vq import kmeans2
from scipy.spatial import cKDTree

#: Concentration of the axial kernel for mode finding: exp(kappa (cos^2 - 1))
#: falls to 1/e at about 7 degrees.
KAPPA_MODES = 70.0
#: Candidate directions on the sphere for the mode search.
N_SEARCH_DIRECTIONS = 3000


def watson_kernel(dots: NDArray[np.float64], kappa: float) -> NDArray[np.float64]:
    """Axial (Watson) kernel of cosines ``dots``: ``exp(kappa (dots^2 - 1))``, 1 on the axis."""
    out = dots * dots
    out -= 1.0
    out *= kappa
    return np.exp(out, out=out)


def closest_rotation(matrix: NDArray[np.float64]) -> NDArray[np.float64]:
    """The proper rotation nearest to ``matrix`` in the Frobenius norm (SVD)."""
    u, _, vt = np.linalg.svd(matrix)
    d = np.sign(np.linalg.det(u @ vt))
    return u @ np.diag([1.0, 1.0, d]) @ vt


def fibonacci_sphere(n: int) -> NDArray[np.float64]:
    """``n`` nearly uniform unit vectors on the upper hemisphere, (n, 3)."""
    i = np.arange(n, dtype=np.float64) + 0.5
    z = 1.0 - i / n  # (0, 1]: the upper hemisphere suffices for axial data
    r = np.sqrt(1.0 - z * z)
    phi = np.pi * (1.0 + 5.0**0.5) * i
    return np.stack([r * np.cos(phi), r * np.sin(phi), z], axis=1)


def azimuth_zenith(
    normals: NDArray[np.float64], chart_from_input: NDArray[np.float64] | None = None
) -> NDArray[np.float64]:
    """(azimuth, zenith) features of normals, thesis eq. 3.1 and 3.2, free of seams.

    Each normal is flipped into the upper hemisphere of a chart (thesis
    Fig. 3.7). With ``chart_from_input`` None, the chart is chosen so that its
    pole and its azimuth seam lie where the normals are sparsest: the pole
    along the direction least populated by the (axial) normals, the seam
    along the emptiest meridian.

    Parameters
    ----------
    normals : (M, 3) float64, input frame, unit
    chart_from_input : (3, 3) float64 rotation, optional

    Returns
    -------
    features : (M, 2) float64, radians: azimuth in (-pi, pi], zenith in [0, pi/2]
    """
    if chart_from_input is None:
        chart_from_input = seam_free_chart(normals)
    n = normals @ chart_from_input.T
    n = np.where(n[:, 2:3] < 0, -n, n)
    azimuth = np.arctan2(n[:, 1], n[:, 0])
    zenith = np.arccos(np.clip(n[:, 2], -1.0, 1.0))
    return np.stack([azimuth, zenith], axis=1)


#: Normals whose density places the chart's pole: its broad kernel (kappa 20)
#: needs few.
SEAM_SAMPLES = 1500


def seam_free_chart(normals: NDArray[np.float64]) -> NDArray[np.float64]:
    """A rotation whose pole and azimuth seam avoid the clusters of ``normals``."""
    candidates = fibonacci_sphere(600)
    # Where the clusters are does not need every normal: an even subset will do.
    subset = normals[:: max(1, len(normals) // SEAM_SAMPLES)]
    density = axial_density(candidates, subset, np.ones(len(subset)), kappa=20.0)
    pole = candidates[int(np.argmin(density))]
    helper = np.array([1.0, 0.0, 0.0]) if abs(pole[0]) < 0.9 else np.array([0.0, 1.0, 0.0])
    e1 = np.cross(pole, helper)
    e1 /= np.linalg.norm(e1)
    e2 = np.cross(pole, e1)
    # Rotate about the pole so that the meridian at azimuth pi is emptiest.
    angles = np.linspace(-np.pi, np.pi, 72, endpoint=False)
    flipped = np.where((normals @ pole)[:, None] < 0, -normals, normals)
    azimuth = np.arctan2(flipped @ e2, flipped @ e1)
    hist, _ = np.histogram(azimuth, bins=72, range=(-np.pi, np.pi))
    seam = angles[int(np.argmin(np.convolve(np.r_[hist, hist[:2]], np.ones(3), "valid")[:72]))]
    seam += np.pi / 72 * 2
    c, s = np.cos(seam - np.pi), np.sin(seam - np.pi)
    x_axis = c * e1 + s * e2
    y_axis = np.cross(pole, x_axis)
    return np.stack([x_axis, y_axis, pole])


def axial_density(
    directions: NDArray[np.float64],
    normals: NDArray[np.float64],
    weights: NDArray[np.float64],
    kappa: float = KAPPA_MODES,
    chunk: int = 256,
) -> NDArray[np.float64]:
    """Kernel density of axial data at ``directions``: sum w exp(kappa ((d.n)^2 - 1))."""
    out = np.empty(len(directions))
    for start in range(0, len(directions), chunk):
        dots = directions[start : start + chunk] @ normals.T
        out[start : start + chunk] = watson_kernel(dots, kappa) @ weights
    return out


def axial_mean_shift(
    start: NDArray[np.float64],
    normals: NDArray[np.float64],
    weights: NDArray[np.float64],
    kappa: float = KAPPA_MODES,
    iterations: int = 30,
) -> NDArray[np.float64]:
    """Mean shift on the sphere for axial data (thesis eq. 3.5 with a Watson kernel).

    Parameters
    ----------
    start : (K, 3) float64, unit: starting directions

    Returns
    -------
    modes : (K, 3) float64, unit
    """
    modes = start.copy()
    active = np.arange(len(modes))  # modes still moving; a settled one is left as it is
    for _ in range(iterations):
        current = modes[active]
        dots = current @ normals.T  # (K, M)
        kernel = watson_kernel(dots, kappa) * weights
        kernel *= np.sign(dots)
        shifted = kernel @ normals
        norm = np.linalg.norm(shifted, axis=1, keepdims=True)
        new = np.where(norm > 0, shifted / np.maximum(norm, 1e-300), current)
        moved = np.abs(np.abs(np.einsum("kc,kc->k", new, current)) - 1.0)
        modes[active] = new
        active = active[moved >= 1e-10]
        if len(active) == 0:
            break
    return modes


#: Directions over which the mode search's histogram is smoothed.
SMOOTH_NEIGHBOURS = 40


@cache
def search_directions() -> tuple[NDArray[np.float64], cKDTree, NDArray[np.intp],
                                  NDArray[np.float64]]:
    """The mode search's directions, their tree (both signs), each one's
    ``SMOOTH_NEIGHBOURS`` nearest and the cosines to them: the same for every
    input, so built once per process."""
    candidates = fibonacci_sphere(N_SEARCH_DIRECTIONS)
    both = np.vstack([candidates, -candidates])
    tree = cKDTree(both)
    _, nb = tree.query(candidates, k=SMOOTH_NEIGHBOURS)
    cos = np.einsum("jc,jkc->jk", candidates, both[nb])
    for array in (candidates, nb, cos):
        array.setflags(write=False)
    return candidates, tree, nb, cos


def direction_modes(
    normals: NDArray[np.float64],
    weights: NDArray[np.float64],
    max_modes: int = 8,
    kappa: float = KAPPA_MODES,
    max_refine_samples: int = 8000,
) -> tuple[NDArray[np.float64], NDArray[np.float64]]:
    """All significant modes of the normal distribution, strongest first (thesis 3.3.2).

    The number of modes is not known in advance. Normals are binned onto a
    near-uniform set of directions, the histogram is smoothed with the axial
    kernel over each direction's neighbours, and its local maxima start mean
    shift on the sphere (on an evenly strided subset of at most
    ``max_refine_samples`` normals); modes closer than 5 degrees merge.

    Returns
    -------
    modes : (K, 3) float64, unit, input frame
    support : (K,) float64: kernel density at each mode
    """
    candidates, tree, nb, cos = search_directions()
    n_dir = len(candidates)
    _, nearest = tree.query(normals)
    hist = np.bincount(nearest % n_dir, weights=weights, minlength=n_dir)
    kernel = watson_kernel(cos, kappa)
    density = (hist[nb % n_dir] * kernel).sum(axis=1)
    nb_density = density[nb[:, 1:9] % n_dir]
    is_max = (density >= nb_density.max(axis=1)) & (density > 0)
    order = np.argsort(-density[is_max])
    starts = candidates[is_max][order][: max_modes * 3]
    stride = max(1, len(normals) // max_refine_samples)
    sub_n, sub_w = normals[::stride], weights[::stride]
    refined = axial_mean_shift(starts, sub_n, sub_w, kappa)
    support = axial_density(refined, sub_n, sub_w, kappa) * stride
    order = np.argsort(-support)
    kept: list[int] = []
    cos_merge = np.cos(np.radians(5.0))
    for i in order:
        if all(abs(float(refined[i] @ refined[j])) < cos_merge for j in kept):
            kept.append(int(i))
        if len(kept) == max_modes:
            break
    return refined[kept], support[kept]


def horizontal_pair(
    vertical: NDArray[np.float64],
    normals: NDArray[np.float64],
    weights: NDArray[np.float64],
    max_tilt_deg: float = 20.0,
) -> tuple[NDArray[np.float64], float]:
    """The perpendicular pair of horizontal directions with most support (thesis 4.3).

    Normals within ``max_tilt_deg`` of horizontal are projected onto the plane
    perpendicular to ``vertical``; a wall direction and its perpendicular are
    one mode of the four-fold angle ``4 psi``, so the mean shift runs on that
    circle (no pairing step, no seam).

    Returns
    -------
    first : (3,) float64, unit, perpendicular to ``vertical``
    support : float: summed weight of normals within 10 degrees of the pair
    """
    helper = np.array([1.0, 0.0, 0.0]) if abs(vertical[0]) < 0.9 else np.array([0.0, 1.0, 0.0])
    e1 = np.cross(vertical, helper)
    e1 /= np.linalg.norm(e1)
    e2 = np.cross(vertical, e1)
    tilt = np.abs(normals @ vertical)
    keep = tilt < np.sin(np.radians(max_tilt_deg))
    if keep.sum() < 3:
        return e1, 0.0
    psi = np.arctan2(normals[keep] @ e2, normals[keep] @ e1)
    w = weights[keep]
    # Kernel on the four-fold circle; kappa 60 ~ 2.3 degrees of psi. The
    # density on a fine grid is a circular convolution of the histogram.
    kappa = 60.0
    n_bins = 1440
    phase = np.mod(4.0 * psi, 2.0 * np.pi)
    hist = np.bincount((phase / (2.0 * np.pi) * n_bins).astype(np.int64) % n_bins,
                       weights=w, minlength=n_bins)
    delta = np.arange(n_bins) * (2.0 * np.pi / n_bins)
    kernel = np.exp(kappa * (np.cos(delta) - 1.0))
    density = np.real(np.fft.ifft(np.fft.fft(hist) * np.fft.fft(kernel)))
    theta = float((int(np.argmax(density)) + 0.5) * (2.0 * np.pi / n_bins) / 4.0)
    # cos and sin of 4 (psi - theta) from those of 4 psi: no transcendental
    # function of every normal inside the loop but the kernel's exp.
    cos4, sin4 = np.cos(4.0 * psi), np.sin(4.0 * psi)
    for _ in range(50):
        c, s = math.cos(4.0 * theta), math.sin(4.0 * theta)
        cos_shift = cos4 * c + sin4 * s
        kernel = np.exp(kappa * (cos_shift - 1.0)) * w
        step = math.atan2(float(kernel @ (sin4 * c - cos4 * s)), float(kernel @ cos_shift))
        theta += step / 4.0
        if abs(step) < 1e-12:
            break
    first = np.cos(theta) * e1 + np.sin(theta) * e2
    off_pair = np.abs(np.angle(np.exp(4j * (psi - theta)))) / 4.0
    support = float(w[off_pair < np.radians(10.0)].sum())
    return first, support


def kmeans_em_directions(
    normals: NDArray[np.float64],
    weights: NDArray[np.float64],
    rng: np.random.Generator,
    iterations: int = 40,
    kappa: float = 40.0,
    max_samples: int = 8000,
) -> NDArray[np.float64]:
    """Three major directions by k-means-initialised EM (thesis 3.3.1, 3.5).

    k-means (``scipy.cluster.vq.kmeans2``, seeded) on the seam-free
    (azimuth, zenith) features gives the start; EM then fits a mixture of
    three Watson components on the sphere plus a uniform component for
    normals of clutter, and the three means are orthonormalised. Both run on
    an evenly strided subset of at most ``max_samples`` normals.

    Returns
    -------
    aligned_from_input : (3, 3) float64 rotation whose rows are the three directions
    """
    # Three directions and their spread are well determined by a few thousand
    # normals: an even subset keeps the forty EM passes cheap on any input.
    stride = max(1, len(normals) // max_samples)
    normals, weights = normals[::stride], weights[::stride]
    chart = seam_free_chart(normals)
    features = azimuth_zenith(normals, chart)
    # Embed the chart features so that the azimuth's period does not matter.
    embedded = np.stack(
        [np.sin(features[:, 1]) * np.cos(features[:, 0]),
         np.sin(features[:, 1]) * np.sin(features[:, 0]),
         np.cos(features[:, 1])], axis=1,
    )
    seed = int(rng.integers(0, 2**31 - 1))
    centres, _ = kmeans2(embedded, 3, minit="++", seed=seed)
    means = centres @ chart  # back to the input frame
    means /= np.maximum(np.linalg.norm(means, axis=1, keepdims=True), 1e-12)
    means = closest_rotation(means)
    mixing = np.array([0.3, 0.3, 0.3, 0.1])
    background = 1.0 / (4.0 * np.pi)
    # Watson normaliser for large kappa: kappa / (2 pi (e^kappa - 1)) e^kappa ~ kappa / (2 pi).
    norm_const = kappa / (2.0 * np.pi)
    for _ in range(iterations):
        dots = normals @ means.T  # (M, 3)
        likelihood = np.empty((len(normals), 4))
        likelihood[:, :3] = norm_const * watson_kernel(dots, kappa)
        likelihood[:, 3] = background
        likelihood *= mixing
        resp = likelihood / np.maximum(likelihood.sum(axis=1, keepdims=True), 1e-300)
        resp *= weights[:, None]
        mixing = resp.sum(axis=0) / resp.sum()
        new = np.empty_like(means)
        for k in range(3):
            scatter = (normals * resp[:, k : k + 1]).T @ normals
            _, vectors = np.linalg.eigh(scatter)
            v = vectors[:, -1]
            new[k] = v if v @ means[k] >= 0 else -v
        new = closest_rotation(new)
        converged = np.abs(np.abs(np.einsum("kc,kc->k", new, means)) - 1.0).max() < 1e-12
        means = new
        if converged:
            break
    return means
