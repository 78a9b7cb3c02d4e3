"""One registry of the clustering algorithms compared with Affinity Propagation.

Each :class:`Baseline` says once what the rest of the project needs to know: its id (the MLflow
``algorithm`` tag and the report row, e.g. ``hac-ward``; with ``-`` as ``_`` the asset stem,
``hac_ward_<model>``), the input it needs (Euclidean feature vectors, or any distance matrix),
the settings it takes, one function returning one result type
(:class:`motion.baselines.clusterers.Clustering`), the dense arrays it holds at its peak (the memory
check) and what its result has to say beside the labels (its :data:`Report`). The clustering
assets, the evaluation table, the experiments and the tests all derive from :data:`BASELINES`:
a new algorithm is its function, one entry here and its test (docs/development.md).
"""

from __future__ import annotations

from collections.abc import Callable
from dataclasses import dataclass, field, replace

import numpy as np

from motion.baselines import clusterers as baselines
from motion.baselines.clusterers import Clustering
from motion.data.metrics import scores
from motion.settings import (
    BASELINE_SAMPLE_ABOVE,
    KMEDOIDS_FULL_RESTARTS_UP_TO,
    RESEARCH_SAMPLE,
    RESEARCH_SEED,
    KMeansSettings,
    KMedoidsSettings,
    NoSettings,
    Settings,
)
from motion.similarity.matrices import research_sample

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
class Report:
    """What a clustering has to say beside its labels: ``params`` (MLflow params), ``details``
    (the asset's metadata) and ``metrics`` (MLflow metrics)."""

    params: dict = field(default_factory=dict)
    details: dict = field(default_factory=dict)
    metrics: dict = field(default_factory=dict)


# report(clustering, settings, truth, rerun) -> Report: ``truth`` the true labels (n,) or None,
# ``rerun(other_settings)`` the same baseline on the same inputs with other settings
Reporter = Callable[[Clustering, Settings, np.ndarray | None, Callable], Report]


def no_report(clustering: Clustering, settings, truth, rerun) -> Report:
    """For a baseline whose result is its labels alone."""
    return Report()


@dataclass(frozen=True)
class Baseline:
    """A comparison algorithm: ``cluster(inputs, n_clusters, settings)`` -> Clustering, with
    ``settings`` an instance of its settings class (:mod:`motion.settings`).

    ``dense_arrays``: the n x n float64 arrays it holds at its peak (what the memory check
    holds a step to, :func:`motion.similarity.memory.over_budget`); ``report`` what its result says
    beside the labels (a :data:`Reporter`); ``reads_features_only``: it reads the feature
    vectors and no distance, so it runs where the similarity holds candidate pairs only;
    ``sampled_at_size``: above BASELINE_SAMPLE_ABOVE segments and on candidate pairs it runs on
    the research sample, the rest given to the nearest medoid (:func:`sampled_at`; adopted per
    baseline by the rule of benchmarks/baseline_samples.py).
    """

    id: str
    needs: str
    settings: type[Settings]
    cluster: Callable[[Inputs, int, Settings], Clustering]
    description: str
    dense_arrays: float
    report: Reporter = no_report
    reads_features_only: bool = False
    sampled_at_size: bool = False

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
    """Best of the setting's restarts, cut by :func:`motion.baselines.clusterers.restarts_for_size`
    above KMEDOIDS_FULL_RESTARTS_UP_TO segments (the restarts run are in the result's details)."""
    restarts = baselines.restarts_for_size(settings.n_runs, len(inputs.distances))
    return baselines.kmedoids(inputs.distances, n_clusters, n_runs=restarts, seed=settings.seed)


def _spectral(inputs: Inputs, n_clusters: int, settings: NoSettings) -> Clustering:
    return baselines.spectral(inputs.distances, n_clusters)


def objective_report(clustering: Clustering, settings, truth, rerun) -> Report:
    """The objective the restarts minimised (K-medoids: the sum of distances to medoids)."""
    inertia = clustering.details["inertia"]
    return Report(details={"inertia": inertia}, metrics={"inertia": inertia})


def kmedoids_report(clustering: Clustering, settings: KMedoidsSettings, truth, rerun) -> Report:
    """The objective, and the restarts run (fewer than ``n_runs`` above
    KMEDOIDS_FULL_RESTARTS_UP_TO segments,
    :func:`motion.baselines.clusterers.restarts_for_size`)."""
    report = objective_report(clustering, settings, truth, rerun)
    restarts = clustering.details["restarts"]
    report.params["restarts_run"] = restarts
    report.details["restarts_run"] = restarts
    if restarts < settings.n_runs:
        report.details["note"] = (
            f"{restarts} of the {settings.n_runs} restarts (n_runs), the restarts cut to the "
            f"cost of {settings.n_runs} at {KMEDOIDS_FULL_RESTARTS_UP_TO:,} segments"
        )
    return report


KMEANS_INITS = KMeansSettings.field_info("init").metadata["choices"]


def kmeans_report(clustering: Clustering, settings: KMeansSettings, truth, rerun) -> Report:
    """The objective, and both initialisations side by side (the other one run too)."""
    report = objective_report(clustering, settings, truth, rerun)
    for init in KMEANS_INITS:
        other = clustering if init == settings.init else rerun(replace(settings, init=init))
        name = init.replace("-", "").replace("+", "p")  # kmeanspp, random
        report.metrics[f"inertia_{name}"] = other.details["inertia"]
        if truth is not None:
            report.metrics[f"ari_{name}"] = scores(other.labels, truth)["ari"]
    return report


def hierarchy_report(clustering: Clustering, settings, truth, rerun) -> Report:
    """Whether some level of the HAC hierarchy holds the true classes exactly."""
    levels = None
    if truth is not None:
        levels = baselines.levels_matching(clustering.details["linkage"], truth)
    return Report(
        params={"exact_levels": levels or []},
        details={"exact_levels": levels},
        metrics={"exact_level": None if levels is None else float(bool(levels))},
    )


def kernel_report(clustering: Clustering, settings, truth, rerun) -> Report:
    """The Gaussian kernel width spectral clustering used."""
    return Report(params={"sigma": clustering.details["sigma"]})


# sampled_at_size (spectral, K-medoids; not HAC): the rule of benchmarks/baseline_samples.py, on
# every model at 2,400 segments the sampled ARI against the types no more than 0.05 below the full
# run's; each HAC linkage fails it on two or three models (benchmarks/results/baseline_samples.md).
# dense n x n float64 arrays at the peak, measured on the code as it is: the condensed
# distances and their linkage copy; spectral's affinity and its Laplacian; K-medoids'
# distances and S; K-means the similarity it reads (K-means itself needs only the features)
HAC_ARRAYS, SPECTRAL_ARRAYS, KMEDOIDS_ARRAYS, KMEANS_ARRAYS = 1.5, 3.0, 2.0, 1.0

BASELINES: tuple[Baseline, ...] = (
    *(
        Baseline(
            f"hac-{method}",
            FEATURES if method == "ward" else DISTANCES,
            NoSettings,
            _hac(method),
            f"HAC ({method} linkage)",
            HAC_ARRAYS,
            hierarchy_report,
        )
        for method in baselines.HAC_METHODS
    ),
    Baseline(
        "kmeans",
        FEATURES,
        KMeansSettings,
        _kmeans,
        "K-means on the feature vectors, best of n_runs restarts",
        KMEANS_ARRAYS,
        kmeans_report,
        reads_features_only=True,
    ),
    Baseline(
        "kmedoids",
        DISTANCES,
        KMedoidsSettings,
        _kmedoids,
        "K-medoids (PAM) on the distances, best of n_runs restarts",
        KMEDOIDS_ARRAYS,
        kmedoids_report,
        sampled_at_size=True,
    ),
    Baseline(
        "spectral",
        DISTANCES,
        NoSettings,
        _spectral,
        "Spectral clustering on a Gaussian kernel of the distances (scikit-learn)",
        SPECTRAL_ARRAYS,
        kernel_report,
        sampled_at_size=True,
    ),
)
BY_ID = {baseline.id: baseline for baseline in BASELINES}
ALGORITHM_IDS = ("ap", *BY_ID)  # every clustering asset's algorithm, AP first


def sampled_at(baseline: Baseline, n: int, dense: bool) -> np.ndarray | None:
    """The research sample (m,) that ``baseline`` runs on for a similarity of ``n`` segments
    (``dense`` False: candidate pairs), or None: every pair. A baseline with
    ``sampled_at_size`` samples above BASELINE_SAMPLE_ABOVE segments and on candidate pairs
    (while n is above RESEARCH_SAMPLE; below, its sample is all of them)."""
    if not baseline.sampled_at_size or (dense and n <= BASELINE_SAMPLE_ABOVE):
        return None
    return (
        research_sample(n, RESEARCH_SAMPLE, RESEARCH_SEED) if n > RESEARCH_SAMPLE else np.arange(n)
    )


def baselines_for(has_features: bool) -> tuple[Baseline, ...]:
    """The baselines that apply to a model with (or without) Euclidean feature vectors."""
    return tuple(b for b in BASELINES if has_features or b.needs != FEATURES)
