"""A scikit-learn style estimator around the project's AP engine, for use outside the pipeline.

    from motion.ap.estimator import AffinityPropagation
    model = AffinityPropagation(preference="median").fit(X)      # X (n, d) feature vectors
    model.labels_, model.cluster_centers_indices_, model.predict(X_new)

``affinity="euclidean"`` (default) clusters on negative squared Euclidean distances, as
scikit-learn does; ``affinity="precomputed"`` takes a similarity matrix in ``fit``.
"""

from __future__ import annotations

import numpy as np
from scipy.spatial.distance import cdist
from sklearn.base import BaseEstimator, ClusterMixin
from sklearn.utils.validation import check_is_fitted

from motion.ap.engine import affinity_propagation
from motion.settings import APSettings
from motion.similarity.matrices import negative_euclidean


class AffinityPropagation(ClusterMixin, BaseEstimator):
    """Affinity Propagation with the engine's defaults (damping 0.9, max_iter 1000,
    convergence_iter 100, deterministic). Attributes after ``fit``: ``labels_`` (n,),
    ``cluster_centers_indices_`` (K,), ``cluster_centers_`` (K, d) for Euclidean input,
    ``n_iter_``, ``converged_``, ``net_similarity_``, ``affinity_matrix_``."""

    def __init__(
        self,
        *,
        preference=APSettings.preference,
        damping: float = APSettings.damping,
        max_iter: int = APSettings.max_iter,
        convergence_iter: int = APSettings.convergence_iter,
        affinity: str = "euclidean",
        adaptive_damping: bool = False,
        noise_seed: int | None = None,
    ):
        self.preference = preference
        self.damping = damping
        self.max_iter = max_iter
        self.convergence_iter = convergence_iter
        self.affinity = affinity
        self.adaptive_damping = adaptive_damping
        self.noise_seed = noise_seed

    def fit(self, X, y=None):
        if self.affinity not in ("euclidean", "precomputed"):
            raise ValueError(
                f"affinity must be 'euclidean' or 'precomputed', got {self.affinity!r}"
            )
        X = np.asarray(X, dtype=float)
        if self.affinity == "precomputed":
            S = X
        else:
            if X.ndim != 2:
                raise ValueError(f"X must be (n_samples, n_features), got shape {X.shape}")
            S = negative_euclidean(X, squared=True)
        result = affinity_propagation(
            S,
            preference=self.preference,
            damping=self.damping,
            max_iter=self.max_iter,
            convergence_iter=self.convergence_iter,
            adaptive_damping=self.adaptive_damping,
            noise_seed=self.noise_seed,
        )
        self.affinity_matrix_ = S
        self.labels_ = result.labels
        self.cluster_centers_indices_ = result.exemplars
        self.n_iter_ = result.n_iter
        self.converged_ = result.converged
        self.net_similarity_ = result.net_similarity
        if self.affinity == "euclidean":
            self.cluster_centers_ = X[result.exemplars]
        return self

    def predict(self, X):
        """The cluster of each new point: that of its nearest exemplar (Euclidean input)."""
        check_is_fitted(self, "cluster_centers_indices_")
        if self.affinity == "precomputed":
            raise ValueError("predict needs feature vectors; it is not defined for precomputed")
        X = np.asarray(X, dtype=float)
        if len(self.cluster_centers_indices_) == 0:
            return np.full(len(X), -1)
        return np.argmin(cdist(X, self.cluster_centers_, "sqeuclidean"), axis=1)
