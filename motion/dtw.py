"""Multichannel (dependent) dynamic time warping between standardised trajectories.

The distance between two series a, b (T, C) is the square root of the smallest sum, over a
warping path that pairs frame i of a with frame j of b (monotone, from (0, 0) to the last
frames, |i - j| <= ``radius``: the Sakoe-Chiba band), of the squared Euclidean distances
between the paired frames across all channels together (dependent DTW: one path for all
channels). With ``radius`` 0 it is the Euclidean distance between the flattened series.

The computation is dtaidistance's C implementation (``dtw_ndim``): chosen over tslearn and aeon
by ``benchmarks/dtw_libraries.py`` (the same distances as tslearn's to the last digit printed,
3-7x faster than tslearn's numba code at the NATOPS and LASA sizes, alone and two processes at
once, and no compilation at first use, where tslearn's takes about 13 s; aeon 1.x needs numpy
2, and aeon 0.11 pins numba < 0.61). Note its band parameter: dtaidistance's ``window`` w allows
|i - j| < w, so ``window = radius + 1``.
"""

from __future__ import annotations

from collections.abc import Sequence

import numpy as np
from dtaidistance import dtw_ndim


def band_radius(n_frames: int, band: float) -> int:
    """The Sakoe-Chiba radius in frames for a band of ``band`` x the series length (at least
    one frame unless ``band`` is 0)."""
    if band <= 0:
        return 0
    return max(1, int(round(band * n_frames)))


def _series(values: np.ndarray) -> np.ndarray:
    series = np.ascontiguousarray(values, dtype=np.double)
    if series.ndim != 2:
        raise ValueError(f"a DTW series must be (T, C), got shape {series.shape}")
    return series


def dtw_distance_matrix(series: Sequence[np.ndarray], radius: int) -> np.ndarray:
    """D (n, n): the DTW distance between every two ``series`` (each (T, C), the same C),
    within the Sakoe-Chiba band of ``radius`` frames; symmetric, diagonal 0. One thread (the
    pipeline runs steps side by side)."""
    prepared = [_series(s) for s in series]
    if len(prepared) < 2:
        return np.zeros((len(prepared), len(prepared)))
    distances = np.asarray(
        dtw_ndim.distance_matrix_fast(prepared, window=radius + 1, parallel=False), dtype=float
    )
    distances = np.where(np.isfinite(distances), distances, 0.0)
    distances = np.maximum(distances, distances.T)  # the C code fills both halves; be sure
    np.fill_diagonal(distances, 0.0)
    return distances


def dtw_distances_to(series: np.ndarray, others: Sequence[np.ndarray], radius: int) -> np.ndarray:
    """(K,) the DTW distance from ``series`` (T, C) to each of ``others`` (each (T', C))."""
    one = _series(series)
    return np.array(
        [dtw_ndim.distance_fast(one, _series(other), window=radius + 1) for other in others],
        dtype=float,
    )
