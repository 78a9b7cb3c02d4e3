"""Similarities between motion models: larger means more alike, as Affinity Propagation wants."""

from __future__ import annotations

import numpy as np
from scipy.spatial.distance import cdist


def negative_euclidean(features: np.ndarray, squared: bool = False) -> np.ndarray:
    """S (n, n) with S[i, j] = -||features[i] - features[j]|| (squared if asked), features (n, d).

    The paper uses the plain (not squared) distance between DMP weight vectors; the diagonal
    is 0 (AP replaces it by the preference).
    """
    features = np.asarray(features, dtype=float)
    if features.ndim != 2:
        raise ValueError(f"features must be (n, d), got shape {features.shape}")
    distances = cdist(features, features, metric="sqeuclidean" if squared else "euclidean")
    np.fill_diagonal(distances, 0.0)
    return -distances


def identical_pairs(S: np.ndarray) -> list[tuple[int, int]]:
    """Index pairs (i, j), i < j, whose similarity is exactly 0: distance 0, identical models.

    Such points get identical AP messages, so AP makes both or neither an exemplar; the
    exemplar refinement then keeps the first in index order (as Frey & Dueck's code does), and
    HAC joins them first. Deterministic, but worth knowing: one of them is redundant.
    """
    S = np.asarray(S)
    rows, cols = np.nonzero(np.triu(S == 0, k=1))
    return list(zip(rows.tolist(), cols.tolist(), strict=True))
