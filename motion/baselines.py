"""The paper's comparison clusterers, on the same inputs as Affinity Propagation.

- HAC (single, complete, average on any distance; ward on Euclidean features): scipy.
- K-means on feature vectors, ``n_runs`` restarts, random or k-means++ initialisation:
  scikit-learn.
- K-medoids (PAM) on a precomputed distance matrix, ``n_runs`` restarts: scikit-learn-extra.
- Spectral clustering on a Gaussian kernel of the distances: scikit-learn.

Each returns a :class:`Clustering`; like the paper, all are cut at a given number of clusters.
"""

from __future__ import annotations

import warnings
from dataclasses import dataclass, field

import numpy as np
from scipy.cluster.hierarchy import cut_tree, fcluster, linkage
from scipy.spatial.distance import squareform
from sklearn.cluster import KMeans, SpectralClustering
from sklearn_extra.cluster import KMedoids

from motion.evaluation import relabel
from motion.settings import KMeansSettings, KMedoidsSettings

HAC_METHODS = ("single", "complete", "average", "ward")


@dataclass(frozen=True)
class Clustering:
    """``labels`` (n,) in 0..K-1; ``exemplars`` (K,) point indices for exemplar-based methods
    (K-medoids), else None; ``details`` anything method-specific worth logging."""

    labels: np.ndarray
    exemplars: np.ndarray | None = None
    n_iter: int | None = None
    converged: bool | None = None
    details: dict = field(default_factory=dict)

    @property
    def n_clusters(self) -> int:
        return int(len(np.unique(self.labels)))


def hac_linkage(method: str, *, features=None, distances=None) -> np.ndarray:
    """The scipy linkage matrix (n-1, 4) of ``features`` (n, d) or of ``distances`` (n, n).

    Ward needs Euclidean features; the other methods take either.
    """
    if method not in HAC_METHODS:
        raise ValueError(f"unknown HAC method {method!r}; choose from {HAC_METHODS}")
    if (features is None) == (distances is None):
        raise ValueError("give exactly one of features or distances")
    if features is not None:
        return linkage(np.asarray(features, dtype=float), method=method, metric="euclidean")
    if method == "ward":
        raise ValueError("ward linkage needs Euclidean feature vectors, not a distance matrix")
    condensed = squareform(non_negative(distances), checks=False)
    return linkage(condensed, method=method)


def non_negative(distances) -> np.ndarray:
    """``distances`` as floats with values below 0 set to 0.

    The paper's Monte-Carlo HMM distance (eq. 4) is >= 0 only on average: for two nearly
    identical models the sampled estimate can come out slightly negative. HAC and K-medoids
    refuse negative distances; a distance below 0 says no more than "identical".
    """
    return np.maximum(np.asarray(distances, dtype=float), 0.0)


def hac(method: str, n_clusters: int, *, features=None, distances=None) -> Clustering:
    """HAC cut at ``n_clusters``; ``details['linkage']`` keeps the whole hierarchy."""
    tree = hac_linkage(method, features=features, distances=distances)
    labels = fcluster(tree, t=n_clusters, criterion="maxclust") - 1
    return Clustering(relabel(labels), details={"linkage": tree})


def levels_matching(tree: np.ndarray, true_labels) -> list[int]:
    """The numbers of clusters k at which cutting the hierarchy reproduces ``true_labels``."""
    true_codes = relabel(np.unique(np.asarray(true_labels), return_inverse=True)[1])
    n = tree.shape[0] + 1
    cuts = cut_tree(tree)  # (n, n): column j is the cut into n - j clusters
    matches = []
    for column in range(n):
        if np.array_equal(relabel(cuts[:, column]), true_codes):
            matches.append(n - column)
    return sorted(matches)


def kmeans(
    features,
    n_clusters: int,
    *,
    n_runs: int = KMeansSettings.n_runs,
    init: str = KMeansSettings.init,
    seed: int = KMeansSettings.seed,
) -> Clustering:
    """Best of ``n_runs`` K-means runs (lowest inertia); ``init`` 'k-means++' or 'random'."""
    KMeansSettings(n_runs=n_runs, init=init, seed=seed)  # refuses what cannot work
    model = KMeans(n_clusters=n_clusters, init=init, n_init=n_runs, random_state=seed)
    model.fit(np.asarray(features, dtype=float))
    return Clustering(
        relabel(model.labels_),
        n_iter=int(model.n_iter_),
        converged=bool(model.n_iter_ < model.max_iter),
        details={"inertia": float(model.inertia_)},
    )


# below this many points a PAM run takes milliseconds and worker processes cost more than they
# save (measured on NATOPS, n = 360: 50 restarts at K = 44 take 30 s in one process)
PARALLEL_PAM_MIN_N = 200


def pam_runs(distances, n_clusters: int, seeds, workers: int | None = None) -> list:
    """One PAM run (scikit-learn-extra ``KMedoids``, k-medoids++ start) per seed on
    ``distances`` (n, n, made non-negative), in seed order.

    ``workers`` processes share the runs (default: the threads this step may use, numba's
    ``NUMBA_NUM_THREADS``, which the pipeline's executor sets to cores // concurrent steps; one
    below PARALLEL_PAM_MIN_N points). The runs do not depend on it: PAM holds the GIL, so
    threads would not help, and each run's seed fixes its result."""
    distances = non_negative(distances)
    seeds = list(seeds)
    if workers is None:
        import numba

        workers = numba.config.NUMBA_NUM_THREADS if len(distances) >= PARALLEL_PAM_MIN_N else 1
    workers = max(1, min(workers, len(seeds)))
    if workers == 1:
        return [_pam(distances, n_clusters, seed) for seed in seeds]
    from joblib import Parallel, delayed

    return Parallel(n_jobs=workers)(delayed(_pam)(distances, n_clusters, s) for s in seeds)


def _pam(distances: np.ndarray, n_clusters: int, seed: int) -> KMedoids:
    with warnings.catch_warnings():
        # scikit-learn-extra 0.3.0 calls a helper that scikit-learn 1.8 deprecated
        warnings.filterwarnings("ignore", "Function stable_cumsum", FutureWarning)
        return KMedoids(
            n_clusters=n_clusters,
            metric="precomputed",
            method="pam",
            init="k-medoids++",
            max_iter=300,
            random_state=seed,
        ).fit(distances)


def kmedoids(
    distances,
    n_clusters: int,
    *,
    n_runs: int = KMedoidsSettings.n_runs,
    seed: int = KMedoidsSettings.seed,
    workers: int | None = None,
) -> Clustering:
    """Best of ``n_runs`` PAM runs on ``distances`` (n, n), each from a k-medoids++ start
    (seeds ``seed`` .. ``seed + n_runs - 1``; the first of equally good runs wins). ``workers``:
    see :func:`pam_runs` (the result does not depend on it).

    Returns the exemplars (medoids) ordered so that ``labels[exemplars[k]] == k``.
    """
    distances = non_negative(distances)
    best = None
    for model in pam_runs(distances, n_clusters, range(seed, seed + n_runs), workers):
        if best is None or model.inertia_ < best.inertia_ - 1e-12:
            best = model
    medoids = np.sort(best.medoid_indices_)
    labels = np.argmin(distances[:, medoids], axis=1)
    labels[medoids] = np.arange(len(medoids))
    return Clustering(
        labels,
        exemplars=medoids,
        # scikit-learn-extra sets no n_iter_ when it need not iterate (e.g. all distances 0)
        n_iter=int(getattr(best, "n_iter_", 0)),
        converged=bool(getattr(best, "n_iter_", 0) < 300),
        details={"inertia": float(best.inertia_)},
    )


def spectral(distances, n_clusters: int) -> Clustering:
    """Spectral clustering (scikit-learn) of a distance matrix (n, n).

    The affinity is the Gaussian kernel exp(-d^2 / (2 sigma^2)) with sigma the median of the
    off-diagonal distances (a scale every data set has, whatever its units); labels come from
    the spectral embedding by scikit-learn's deterministic ``cluster_qr``, so there are no
    restarts to choose between. ``details['sigma']`` is the kernel width used.
    """
    distances = non_negative(distances)
    off_diagonal = distances[~np.eye(len(distances), dtype=bool)]
    sigma = float(np.median(off_diagonal)) if off_diagonal.size else 1.0
    sigma = sigma if sigma > 0 else 1.0  # all points identical: any width will do
    affinity = np.exp(-((distances / sigma) ** 2) / 2.0)
    model = SpectralClustering(
        n_clusters=n_clusters, affinity="precomputed", assign_labels="cluster_qr"
    ).fit(affinity)
    return Clustering(relabel(model.labels_), details={"sigma": sigma})
