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
