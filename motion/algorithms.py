"""One registry of the clustering algorithms compared with Affinity Propagation.

Each :class:`Baseline` says once what the rest of the project needs to know: its id (the MLflow
``algorithm`` tag and the report row, e.g. ``hac-ward``; with ``-`` as ``_`` the asset stem,
``hac_ward_<model>``), the input it needs (Euclidean feature vectors, or any distance matrix),
the settings it takes, and one function returning one result type
(:class:`motion.baselines.Clustering`). The clustering assets, the evaluation table, the
experiments and the tests all derive from :data:`BASELINES`: a new algorithm is one function and
one entry here.
"""

from __future__ import annotations

from collections.abc import Callable
from dataclasses import dataclass

import numpy as np

from motion import baselines
from motion.baselines import Clustering
from motion.settings import KMeansSettings, KMedoidsSettings, NoSettings, Settings

FEATURES = "features"  # Euclidean vectors (n, d): Ward, K-means
DISTANCES = "distances"  # any precomputed distance matrix (n, n)


@dataclass(frozen=True)
class Inputs:
    """What a baseline may use: ``distances`` (n, n), >= 0, and for models that have them the
    ``features`` (n, d) behind them."""

    distances: np.ndarray
    features: np.ndarray | None = None

    @classmethod
    def from_similarity(cls, S: np.ndarray, features: np.ndarray | None = None) -> Inputs:
        """From a similarity S = -distance (n, n); its diagonal (AP's preference) is ignored."""
        distances = -np.asarray(S, dtype=float)
        np.fill_diagonal(distances, 0.0)
        return cls(distances, features)


@dataclass(frozen=True)
class Baseline:
    """A comparison algorithm: ``cluster(inputs, n_clusters, settings)`` -> Clustering, with
    ``settings`` an instance of its settings class (:mod:`motion.settings`)."""

    id: str
    needs: str
    settings: type[Settings]
    cluster: Callable[[Inputs, int, Settings], Clustering]
    description: str

    @property
    def stem(self) -> str:
        """The asset name stem: ``hac-ward`` -> ``hac_ward`` (asset ``hac_ward_dmp``)."""
        return self.id.replace("-", "_")


def _hac(method: str) -> Callable[..., Clustering]:
    def cluster(inputs: Inputs, n_clusters: int, settings: NoSettings) -> Clustering:
        if method == "ward":  # Ward needs Euclidean vectors: the features themselves
            return baselines.hac(method, n_clusters, features=inputs.features)
        return baselines.hac(method, n_clusters, distances=inputs.distances)

    return cluster


def _kmeans(inputs: Inputs, n_clusters: int, settings: KMeansSettings) -> Clustering:
    return baselines.kmeans(inputs.features, n_clusters, **settings.params())


def _kmedoids(inputs: Inputs, n_clusters: int, settings: KMedoidsSettings) -> Clustering:
    return baselines.kmedoids(inputs.distances, n_clusters, **settings.params())


def _spectral(inputs: Inputs, n_clusters: int, settings: NoSettings) -> Clustering:
    return baselines.spectral(inputs.distances, n_clusters)


BASELINES: tuple[Baseline, ...] = (
    *(
        Baseline(
            f"hac-{method}",
            FEATURES if method == "ward" else DISTANCES,
            NoSettings,
            _hac(method),
            f"HAC ({method} linkage)",
        )
        for method in baselines.HAC_METHODS
    ),
    Baseline(
        "kmeans",
        FEATURES,
        KMeansSettings,
        _kmeans,
        "K-means on the feature vectors, best of n_runs restarts",
    ),
    Baseline(
        "kmedoids",
        DISTANCES,
        KMedoidsSettings,
        _kmedoids,
        "K-medoids (PAM) on the distances, best of n_runs restarts",
    ),
    Baseline(
        "spectral",
        DISTANCES,
        NoSettings,
        _spectral,
        "Spectral clustering on a Gaussian kernel of the distances (scikit-learn)",
    ),
)
BY_ID = {baseline.id: baseline for baseline in BASELINES}
ALGORITHM_IDS = ("ap", *BY_ID)  # every clustering asset's algorithm, AP first


def baselines_for(has_features: bool) -> tuple[Baseline, ...]:
    """The baselines that apply to a model with (or without) Euclidean feature vectors."""
    return tuple(b for b in BASELINES if has_features or b.needs != FEATURES)
