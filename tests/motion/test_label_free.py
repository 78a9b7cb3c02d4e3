"""The label-free criteria (motion/label_free.py) on data whose answer is known, and the levels
of a sweep against its stable ranges."""

import numpy as np
import pytest
from sklearn.metrics import adjusted_rand_score

from motion.label_free import (
    CRITERIA,
    candidates,
    choose,
    consensus_k,
    exemplars_of,
    gap_k,
    levels,
    prediction_strength,
)
from motion.sweep import similarity_distances, sweep_preferences


@pytest.fixture(scope="module")
def blobs():
    """Four well separated Gaussian blobs of 20 points in 2-D: S = -Euclidean."""
    rng = np.random.default_rng(0)
    centres = [(0, 0), (8, 0), (0, 8), (8, 8)]
    points = np.concatenate([rng.normal(c, 0.5, (20, 2)) for c in centres])
    truth = np.repeat(np.arange(4), 20)
    S = -np.linalg.norm(points[:, None] - points[None], axis=2)
    return S, truth, sweep_preferences(S, 40, truth)


def test_levels_are_each_ks_widest_stable_range(blobs):
    _, _, sweep = blobs
    found = levels(sweep)
    widest = sweep.ranges.groupby("n_clusters")["n_points"].max()
    for row in found.to_dict("records"):
        assert row["grid_points"] == widest[row["n_clusters"]]
        assert row["preference_low"] <= row["preference"] <= row["preference_high"]
    assert found["n_clusters"].iloc[0] == 4 and found["ari"].iloc[0] == 1.0
    assert [c.k for c in candidates(sweep)] == sorted(found["n_clusters"])


def test_every_criterion_finds_four_well_separated_blobs(blobs):
    """(The gap statistic's own K below, with fewer references and Ks to keep it fast.)"""
    S, truth, sweep = blobs
    found = candidates(sweep)
    for criterion in CRITERIA:
        if criterion in ("median", "gap"):  # the median's own answer is not a sweep point
            continue
        preference, _ = choose(criterion, S, sweep, found, consensus=4)
        chosen = next(c for c in found if c.preference == preference)
        assert chosen.k == 4, criterion
        assert adjusted_rand_score(truth, chosen.labels) == 1.0


def test_the_gap_statistic_finds_four_blobs_and_one_blob(blobs):
    S = blobs[0]
    assert gap_k(similarity_distances(S), n_references=5, max_k=8) == 4
    rng = np.random.default_rng(1)
    points = rng.normal(0, 1, (40, 3))
    distances = np.linalg.norm(points[:, None] - points[None], axis=2)
    assert gap_k(distances, n_references=5, max_k=8) == 1


def test_prediction_strength_is_high_at_the_true_k_and_low_above(blobs):
    S, _, sweep = blobs
    by_k = {c.k: c.preference for c in candidates(sweep)}
    assert prediction_strength(S, by_k[4]) > 0.95
    assert prediction_strength(S, by_k[max(by_k)]) < 0.8


def test_consensus_of_agreeing_partitions_is_that_partition():
    truth = np.repeat(np.arange(3), 10)
    noisy = truth.copy()
    noisy[0] = 1
    k, labels = consensus_k([truth, truth, noisy, np.repeat(np.arange(6), 5)])
    assert k == 3 and adjusted_rand_score(truth, labels) == 1.0


def test_an_exemplar_is_the_member_most_similar_to_its_cluster(blobs):
    S, truth, _ = blobs
    exemplars = exemplars_of(S, truth)
    assert [truth[e] for e in exemplars] == [0, 1, 2, 3]
    for cluster, exemplar in enumerate(exemplars):
        members = np.flatnonzero(truth == cluster)
        assert S[exemplar, members].sum() == S[np.ix_(members, members)].sum(axis=1).max()


def test_the_merge_tree_is_the_merging_levels_as_a_linkage(blobs):
    """motion.ap_for_k.merge_tree records merging_levels' joins: cut at k groups, it groups the
    exemplars as the level of k clusters does, and SciPy takes it as a valid linkage."""
    from scipy.cluster.hierarchy import fcluster, is_valid_linkage

    from motion.affinity import affinity_propagation
    from motion.ap_for_k import merge_tree, merging_levels

    S = blobs[0]
    result = affinity_propagation(S, preference=float(np.median(S)) / 4)
    labels, exemplars = result.labels, np.asarray(result.exemplars)
    assert len(exemplars) >= 6
    tree = merge_tree(S, labels, exemplars)
    assert is_valid_linkage(tree) and len(tree) == len(exemplars) - 1
    for level_labels, level_exemplars in merging_levels(S, labels, exemplars, 2):
        k = len(level_exemplars)
        cut = fcluster(tree, k, criterion="maxclust")
        by_cluster = cut[labels]  # each segment's group through its cluster
        assert adjusted_rand_score(level_labels, by_cluster) == 1.0
