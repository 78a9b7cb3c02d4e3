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

from motion.similarity.parallel import BlockRunner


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


# pairs of series per block when the distances are sent to a runner (motion.similarity.parallel): at
# about 10 microseconds a pair (100 frames, a 10 % band), a few seconds of work per block
PAIRS_PER_BLOCK = 200_000


def dtw_distance_matrix(
    series: Sequence[np.ndarray], radius: int, runner: BlockRunner | None = None
) -> np.ndarray:
    """D (n, n): the DTW distance between every two ``series`` (each (T, C), the same C),
    within the Sakoe-Chiba band of ``radius`` frames; symmetric, diagonal 0. One thread (the
    pipeline runs steps side by side). ``runner`` (optional, :mod:`motion.similarity.parallel`): the
    upper triangle in blocks of consecutive rows of about PAIRS_PER_BLOCK pairs, each block
    computed by the runner (e.g. on Dask workers); the same distances bit for bit, each pair
    being the same C call."""
    prepared = [_series(s) for s in series]
    n = len(prepared)
    if n < 2:
        return np.zeros((n, n))
    if runner is None:
        distances = np.asarray(
            dtw_ndim.distance_matrix_fast(prepared, window=radius + 1, parallel=False),
            dtype=float,
        )
    else:
        blocks = upper_triangle_blocks(n, PAIRS_PER_BLOCK)
        parts = runner.run(_upper_rows, blocks, (prepared, radius))
        distances = np.full((n, n), np.inf)
        upper = np.concatenate(parts)  # row by row, each row's later columns
        start = 0
        for row in range(n - 1):
            distances[row, row + 1 :] = upper[start : start + n - 1 - row]
            start += n - 1 - row
    distances = np.where(np.isfinite(distances), distances, 0.0)
    distances = np.maximum(distances, distances.T)  # the C code fills both halves; be sure
    np.fill_diagonal(distances, 0.0)
    return distances


def upper_triangle_blocks(n: int, pairs: int) -> list[tuple[int, int]]:
    """(start, stop) of consecutive rows covering 0..n-1 whose upper-triangle pairs (row i has
    n - 1 - i of them) number at most ``pairs`` per block, or one row where a row has more."""
    blocks, start, count = [], 0, 0
    for row in range(n - 1):
        if count and count + (n - 1 - row) > pairs:
            blocks.append((start, row))
            start, count = row, 0
        count += n - 1 - row
    if n > 1:
        blocks.append((start, n - 1))
    return blocks


def _upper_rows(rows: tuple[int, int], series: list[np.ndarray], radius: int) -> np.ndarray:
    """One runner block: the distances of rows ``rows`` to every later series, row by row."""
    return np.asarray(
        dtw_ndim.distance_matrix_fast(
            series, window=radius + 1, parallel=False, block=(rows, (0, len(series))), compact=True
        ),
        dtype=float,
    )


def dtw_distances_to(series: np.ndarray, others: Sequence[np.ndarray], radius: int) -> np.ndarray:
    """(K,) the DTW distance from ``series`` (T, C) to each of ``others`` (each (T', C))."""
    one = _series(series)
    return np.array(
        [dtw_ndim.distance_fast(one, _series(other), window=radius + 1) for other in others],
        dtype=float,
    )


class DTWPairDistances:
    """The DTW distances between ``series`` (each (T, C)) within ``radius`` for asked pairs
    only (:mod:`motion.similarity.candidate_pairs`): the same C calls as
    :func:`dtw_distance_matrix`, so the same distances bit for bit."""

    memoised = True  # whole columns kept per process (motion.similarity.column_memo)

    def __init__(self, series: Sequence[np.ndarray], radius: int):
        self.series = [_series(s) for s in series]
        self.radius = radius
        self.n = len(self.series)

    def distances(self, rows: np.ndarray, cols: np.ndarray) -> np.ndarray:
        """D (R, C) between the series ``rows`` and ``cols`` (0 where a row is its column)."""
        rows, cols = np.asarray(rows, int), np.asarray(cols, int)
        both = [self.series[r] for r in rows] + [self.series[c] for c in cols]
        r, c = len(rows), len(cols)
        values = dtw_ndim.distance_matrix_fast(
            both, window=self.radius + 1, parallel=False, block=((0, r), (r, r + c)), compact=True
        )
        distance = np.asarray(values, dtype=float).reshape(r, c)
        distance[rows[:, None] == cols[None, :]] = 0.0
        return distance

    def pairs(self, i: np.ndarray, j: np.ndarray) -> np.ndarray:
        """D (P,) for the pairs (i[p], j[p])."""
        window = self.radius + 1
        return np.array(
            [
                0.0
                if a == b
                else dtw_ndim.distance_fast(self.series[a], self.series[b], window=window)
                for a, b in zip(np.asarray(i, int), np.asarray(j, int), strict=True)
            ],
            dtype=float,
        )
