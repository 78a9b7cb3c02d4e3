"""A map of the segments: each segment a point in two dimensions, placed so that alike
segments lie close, for the picture of a clustering (scikit-learn's and tslearn's galleries
show one first).

The embedding is classical (Torgerson) multidimensional scaling, scikit-learn's
``ClassicalMDS``, of the model's similarity taken as negative squared distances (S = -d^2 for
the Euclidean-feature models; HMM and DTW similarities are read the same way): double-centre
D^2, keep the two leading eigenvectors scaled by the square roots of their eigenvalues. It is
deterministic, exact for points that lie in a plane, and costs one eigendecomposition. Above
``MAP_SEGMENTS`` segments it maps a seeded sample that holds every exemplar.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np
from sklearn.manifold import ClassicalMDS

from motion.settings import MAP_SEED, MAP_SEGMENTS


@dataclass(frozen=True)
class SegmentMap:
    """``coords[k]`` (m, 2) is the place of segment ``indices[k]`` (indices (m,) into the
    ``n_segments`` clustered segments, sorted); ``explained`` the share of the spread (the
    double-centred matrix's trace) the two axes carry (1.0: the distances are planar)."""

    indices: np.ndarray
    coords: np.ndarray
    explained: float
    n_segments: int

    @property
    def sampled(self) -> bool:
        """Whether the map shows a sample of the segments, not all."""
        return len(self.indices) < self.n_segments


def map_indices(n: int, exemplars, at_most: int = MAP_SEGMENTS, seed: int = MAP_SEED):
    """The segments a map shows, sorted: all ``n`` when ``n <= at_most``, else the exemplars
    and a seeded random sample of the others, ``at_most`` in all (or every exemplar, when
    there are more)."""
    if n <= at_most:
        return np.arange(n)
    keep = np.unique(np.asarray(exemplars if exemplars is not None else [], dtype=int))
    others = np.setdiff1d(np.arange(n), keep)
    rng = np.random.default_rng(seed)
    extra = rng.choice(others, size=max(at_most - len(keep), 0), replace=False)
    return np.sort(np.concatenate([keep, extra]))


def classical_mds(squared_distances: np.ndarray) -> tuple[np.ndarray, float]:
    """Classical MDS (scikit-learn's ``ClassicalMDS``) of a symmetric (m, m) matrix of squared
    distances into 2-D: the coordinates (m, 2), signs fixed by scikit-learn, and the share of
    the spread (the trace of the double-centred matrix) the two axes explain."""
    d2 = np.asarray(squared_distances, dtype=float)
    m = len(d2)
    if m < 3:
        return np.zeros((m, 2)), 1.0
    mds = ClassicalMDS(n_components=2, metric="precomputed")
    coords = mds.fit_transform(np.sqrt(d2))
    spread = d2.sum() / (2 * m)  # the trace of -1/2 J D^2 J
    explained = float(np.clip(mds.eigenvalues_, 0, None).sum() / spread) if spread > 0 else 1.0
    return coords, min(explained, 1.0)


def segment_map(
    similarity: np.ndarray, exemplars=None, at_most: int = MAP_SEGMENTS, seed: int = MAP_SEED
) -> SegmentMap:
    """The map of the segments of a dense similarity ``similarity`` (n, n), S = -d^2 read as
    squared distances (the diagonal, AP's preference, is taken as 0)."""
    indices = map_indices(len(similarity), exemplars, at_most, seed)
    block = np.asarray(similarity)[np.ix_(indices, indices)]
    d2 = np.clip(-(block + block.T) / 2.0, 0.0, None)
    np.fill_diagonal(d2, 0.0)
    coords, explained = classical_mds(d2)
    return SegmentMap(indices, coords, explained, len(similarity))
