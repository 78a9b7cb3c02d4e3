"""A distance baseline on a sample of the segments, the rest given to the nearest cluster.

HAC, spectral clustering and K-medoids read every pair of the distances: n² of them (at
10,008 segments 2-30 s a clustering and 0.8 GB an array; on candidate pairs they are not at
hand at all). :func:`clustered_on_a_sample` runs the baseline on the m x m distances of a
seeded sample (the research sample), takes each of its clusters' medoid (the member with the
smallest sum of distances to the other members; K-medoids' own medoids are exactly that) and
gives every segment outside the sample the cluster of its nearest medoid: m² + n K distances
instead of n².
"""

from __future__ import annotations

from collections.abc import Callable
from typing import TYPE_CHECKING

import numpy as np

from motion.baselines.clusterers import Clustering
from motion.data.metrics import relabel
from motion.similarity.candidate_pairs import CandidatePairs

if TYPE_CHECKING:
    from motion.baselines.registry import Baseline
    from motion.settings import Settings


def cluster_medoids(distances: np.ndarray, labels: np.ndarray) -> np.ndarray:
    """The medoid of each cluster (K,): the index of the member of cluster k (labels 0..K-1)
    whose distances (m, m) to the other members sum to the least (the first of ties)."""
    medoids = []
    for k in range(int(labels.max()) + 1):
        members = np.flatnonzero(labels == k)
        within = distances[np.ix_(members, members)].sum(axis=1)
        medoids.append(members[int(np.argmin(within))])
    return np.asarray(medoids, dtype=int)


def clustered_on_a_sample(
    cluster: Callable[[np.ndarray], Clustering],
    among: Callable[[np.ndarray], np.ndarray],
    to: Callable[[np.ndarray], np.ndarray],
    n: int,
    sample: np.ndarray,
) -> Clustering:
    """The clustering of ``n`` segments by ``cluster`` on the ``sample`` (m,) of them.

    ``cluster(distances)`` clusters the (m, m) distances ``among(sample)``; ``to(columns)``
    gives the (n, len(columns)) distances of every segment to ``columns``. The sample keeps the
    baseline's labels; every other segment takes the cluster of its nearest medoid
    (:func:`cluster_medoids`; the first of ties). ``exemplars``: the medoids, as indices of
    the n, ordered so that ``labels[exemplars[k]] == k``; ``details`` the baseline's, with
    ``sample`` (m) and ``sample_labels`` (m,) beside.
    """
    sample = np.asarray(sample, dtype=int)
    distances = among(sample)
    found = cluster(distances)
    sample_labels = relabel(np.asarray(found.labels))
    medoids = sample[cluster_medoids(distances, sample_labels)]
    labels = np.argmin(to(medoids), axis=1)
    labels[sample] = sample_labels
    return Clustering(
        labels,
        exemplars=medoids,
        n_iter=found.n_iter,
        converged=found.converged,
        details={**found.details, "sample": len(sample), "sample_labels": sample_labels},
    )


def baseline_on_a_sample(
    baseline: Baseline,
    settings: Settings,
    n_clusters: int,
    similarity: np.ndarray | CandidatePairs,
    sample: np.ndarray,
) -> Clustering:
    """A registry ``baseline`` (with ``settings``) cut at ``n_clusters`` on the ``sample`` (m,)
    of a similarity (S (n, n), or candidate pairs: the m² and n K distances computed here),
    by :func:`clustered_on_a_sample`; the distances are -S with 0 on the diagonal, as
    :meth:`motion.baselines.registry.Inputs.from_similarity` makes them."""
    from motion.baselines.registry import Inputs

    n = int(similarity.shape[0])
    if isinstance(similarity, CandidatePairs):
        every = np.arange(n)

        def among(rows):
            return -similarity.block(rows, rows)

        def to(columns):
            return -similarity.block(every, columns)
    else:

        def among(rows):
            distances = -np.asarray(similarity[np.ix_(rows, rows)], dtype=float)
            np.fill_diagonal(distances, 0.0)
            return distances

        def to(columns):
            distances = -np.asarray(similarity[:, columns], dtype=float)
            distances[columns, np.arange(len(columns))] = 0.0
            return distances

    return clustered_on_a_sample(
        lambda distances: baseline.cluster(Inputs(distances), n_clusters, settings),
        among,
        to,
        n,
        sample,
    )
