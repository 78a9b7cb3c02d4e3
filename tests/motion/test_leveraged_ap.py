"""Leveraged AP: with every point a candidate it is dense AP exactly; with a tenth of the points
as candidates it finds the dense partition on well-separated data."""

import warnings

import numpy as np
import pytest
from sklearn.metrics import adjusted_rand_score

from motion.affinity import AffinityPropagationWarning, affinity_propagation
from motion.leveraged_ap import leveraged_affinity_propagation
from motion.similarity import negative_euclidean


def blobs(n, n_centres, seed, spread=1.0, dim=5):
    rng = np.random.default_rng(seed)
    centres = rng.normal(0.0, 8.0, (n_centres, dim))
    return centres[rng.integers(0, n_centres, n)] + rng.normal(0.0, spread, (n, dim))


@pytest.mark.parametrize("seed", range(4))
def test_with_every_point_a_candidate_it_is_dense_ap(seed):
    points = blobs(120, 4, seed)
    S = negative_euclidean(points, squared=True)
    preference = float(np.median(S[~np.eye(len(S), dtype=bool)]))
    with warnings.catch_warnings():
        warnings.simplefilter("ignore", AffinityPropagationWarning)
        dense = affinity_propagation(S, preference=preference, retry_adaptive=False)
    ours, rounds = leveraged_affinity_propagation(
        points, preference, n_candidates=500, dtype=np.float64
    )
    assert len(rounds) == 1 and rounds[0].n_candidates == 120  # all points, one round
    assert ours.n_iter == dense.n_iter and ours.converged == dense.converged
    assert np.array_equal(ours.exemplars, dense.exemplars)
    assert np.array_equal(ours.labels, dense.labels)
    assert ours.net_similarity == pytest.approx(dense.net_similarity, rel=1e-9)


@pytest.mark.parametrize("seed", [7, 8])
def test_with_a_tenth_of_the_points_as_candidates_it_finds_the_dense_partition(seed):
    points = blobs(2000, 8, seed, spread=1.0)
    S = negative_euclidean(points, squared=True)
    preference = float(np.median(S[~np.eye(len(S), dtype=bool)]))
    dense = affinity_propagation(S, preference=preference)
    ours, rounds = leveraged_affinity_propagation(points, preference, n_candidates=200, seed=1)
    assert len(rounds) == 5 and all(r.n_candidates == 200 for r in rounds)
    assert adjusted_rand_score(dense.labels, ours.labels) == 1.0
    assert ours.net_similarity == max(r.net_similarity for r in rounds)
    assert np.array_equal(ours.labels[ours.exemplars], np.arange(ours.n_clusters))


def test_bad_points_are_refused():
    with pytest.raises(ValueError, match="points must be"):
        leveraged_affinity_propagation(np.zeros(5))
