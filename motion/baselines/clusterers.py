"""The paper's comparison clusterers, on the same inputs as Affinity Propagation.

- HAC (single, complete, average on any distance; ward on Euclidean features): scipy.
- K-means on feature vectors, ``n_runs`` restarts, random or k-means++ initialisation:
  scikit-learn.
- K-medoids (PAM) on a precomputed distance matrix, ``n_runs`` restarts: scikit-learn-extra's
  k-medoids++ start, the ``kmedoids`` package's FastPAM1 swaps (the same swaps as PAM).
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

from motion.data.metrics import relabel
from motion.settings import (
    KMEDOIDS_FULL_RESTARTS_UP_TO,
    KMEDOIDS_MIN_RESTARTS,
    KMeansSettings,
    KMedoidsSettings,
)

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
    """The numbers of clusters k at which cutting the hierarchy reproduces ``true_labels``:
    [C] or [], C the number of true classes, as a cut into k clusters has k groups. One cut
    (O(n)), not every level's (an n x n array: 800 MB and 9 s at 10,000 segments)."""
    true_codes = relabel(np.unique(np.asarray(true_labels), return_inverse=True)[1])
    n = tree.shape[0] + 1
    n_classes = int(true_codes.max()) + 1
    if n_classes > n:
        return []
    cut = cut_tree(tree, n_clusters=[n_classes])[:, 0]
    return [n_classes] if np.array_equal(relabel(cut), true_codes) else []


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


@dataclass(frozen=True)
class PAMRun:
    """One PAM run: its medoids (K,) as found, the objective (sum over segments of the
    distance to the nearest medoid) and the swaps it made (``n_iter``)."""

    medoids: np.ndarray
    inertia: float
    n_iter: int


PAM_MAX_ITER = 300  # swaps; scikit-learn-extra's limit as configured before


def pam_matrix(distances) -> np.ndarray:
    """``distances`` (n, n) as PAM reads them: :func:`non_negative`, in column-major (Fortran)
    order; ``distances`` itself when it already is that (no copy).

    The same values, laid out so that FastPAM1's inner loop, which runs down a column, reads
    memory in order: 1.7x faster per restart at n = 10,008, 1.3x at 2,400, the same medoids
    and objective (benchmarks/results/kmedoids_layout.md), as the arithmetic is the same."""
    given = np.asarray(distances)
    if given.dtype == np.float64 and given.flags.f_contiguous and not (given < 0).any():
        return given
    out = np.empty(given.shape, dtype=float, order="F")
    np.maximum(given, 0.0, out=out)
    return out


def pam_runs(distances, n_clusters: int, seeds) -> list[PAMRun]:
    """One PAM run per seed on ``distances`` (n, n, made non-negative), in seed order: the
    k-medoids++ start of scikit-learn-extra's ``KMedoids(init="k-medoids++",
    random_state=seed)``, then PAM's swaps by FastPAM1 (the ``kmedoids`` package, Schubert &
    Rousseeuw 2021), which makes the same swaps as PAM, finding each O(K) times faster.

    Checked against scikit-learn-extra's own PAM (tests/motion/test_baselines.py and on every
    shared data set: same medoids and objective for each seed, apart from ties, where either
    medoid gives the same objective to 1e-11): 35x faster on the shared data sets (24 s -> 0.7
    s for 20 seeds at each of their K), where scikit-learn-extra's swap step was O(K n^2)."""
    import kmedoids as fast_kmedoids

    distances = pam_matrix(distances)
    if not 1 <= n_clusters <= len(distances):
        raise ValueError(f"K-medoids needs 1 .. {len(distances)} clusters, got {n_clusters}")
    runs = []
    for seed in seeds:
        start = KMedoids(n_clusters=n_clusters, metric="precomputed", init="k-medoids++")
        with warnings.catch_warnings():
            # scikit-learn-extra 0.3.0 calls a helper that scikit-learn 1.8 deprecated
            warnings.filterwarnings("ignore", "Function stable_cumsum", FutureWarning)
            medoids = np.asarray(
                start._initialize_medoids(distances, n_clusters, np.random.RandomState(seed))
            )
        if n_clusters > 1:
            result = fast_kmedoids.fastpam1(distances, medoids, max_iter=PAM_MAX_ITER)
            medoids, swaps = np.asarray(result.medoids), int(result.n_swap)
        else:
            swaps = 0  # one medoid: scikit-learn-extra does not swap either
        # the objective as scikit-learn-extra computes it (the same sum, in the same order)
        inertia = float(np.sum(np.min(distances[:, medoids], axis=1)))
        runs.append(PAMRun(medoids, inertia, swaps))
    return runs


def restarts_for_size(n_runs: int, n: int) -> int:
    """The K-medoids restarts to run on ``n`` segments when the setting asks for ``n_runs``:
    all of them up to KMEDOIDS_FULL_RESTARTS_UP_TO segments; above, as many as cost what
    ``n_runs`` cost there (a restart costs about n^2), at least KMEDOIDS_MIN_RESTARTS (never
    more than ``n_runs``). 50 restarts: 50 at 2,500 segments, 5 at 10,000 and above."""
    if n <= KMEDOIDS_FULL_RESTARTS_UP_TO:
        return n_runs
    affordable = int(n_runs * (KMEDOIDS_FULL_RESTARTS_UP_TO / n) ** 2)
    return min(n_runs, max(KMEDOIDS_MIN_RESTARTS, affordable))


def kmedoids(
    distances,
    n_clusters: int,
    *,
    n_runs: int = KMedoidsSettings.n_runs,
    seed: int = KMedoidsSettings.seed,
) -> Clustering:
    """Best of ``n_runs`` PAM runs on ``distances`` (n, n), each from a k-medoids++ start
    (seeds ``seed`` .. ``seed + n_runs - 1``; the first of equally good runs wins), see
    :func:`pam_runs`.

    Returns the exemplars (medoids) ordered so that ``labels[exemplars[k]] == k``.
    """
    distances = pam_matrix(distances)
    best = None
    for run in pam_runs(distances, n_clusters, range(seed, seed + n_runs)):
        if best is None or run.inertia < best.inertia - 1e-12:
            best = run
    medoids = np.sort(best.medoids)
    labels = np.argmin(distances[:, medoids], axis=1)
    labels[medoids] = np.arange(len(medoids))
    return Clustering(
        labels,
        exemplars=medoids,
        n_iter=best.n_iter,
        converged=best.n_iter < PAM_MAX_ITER,
        details={"inertia": best.inertia, "restarts": n_runs},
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
