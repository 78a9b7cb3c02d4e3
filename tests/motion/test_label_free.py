"""The label-free criteria (motion/ap/label_free.py) on data whose answer is known, and the levels
of a sweep against its stable ranges."""

from dataclasses import replace

import numpy as np
import pytest
from sklearn.metrics import adjusted_rand_score

from motion.ap.label_free import (
    CRITERIA,
    candidates,
    choose,
    consensus,
    consensus_k,
    exemplars_of,
    gap_k,
    levels,
    model_consensus,
    prediction_strength,
)
from motion.ap.sweep import similarity_distances, sweep_preferences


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


def test_the_consensus_is_the_share_of_partitions_grouping_two_segments():
    rng = np.random.default_rng(1)
    partitions = [rng.integers(0, k, 12) for k in (2, 3, 3, 4, 6)]
    found = consensus(partitions)
    for i in range(12):
        for j in range(12):
            share = np.mean([p[i] == p[j] for p in partitions])
            assert found.together[i, j] == pytest.approx(share)
    assert found.n_partitions == 5
    lifetimes = found.lifetimes["lifetime"].to_numpy()
    assert (np.diff(lifetimes) <= 0).all() and set(found.lifetimes["n_clusters"]) == set(
        range(2, 7)
    )
    assert found.n_clusters == found.lifetimes["n_clusters"].iloc[0]
    assert len(np.unique(found.labels)) == found.n_clusters
    assert [len(np.unique(found.cut(k))) for k in (2, 5)] == [2, 5]


def test_the_models_consensus_of_two_blob_sweeps_with_permuted_inputs(blobs):
    """Two models that each see the four blobs (one with noise added): the consensus of both
    sweeps' partitions at every grid point finds the four; the default form combines one
    partition per level; permuting the segments (the sweeps' partitions) permutes its labels,
    exemplars and co-association."""
    S, truth, sweep = blobs
    rng = np.random.default_rng(2)
    noisy = S - np.abs(rng.normal(0, 0.3, S.shape))
    noisy = (noisy + noisy.T) / 2
    np.fill_diagonal(noisy, 0.0)
    sweeps = {"a": sweep, "b": sweep_preferences(noisy, 40, truth)}
    every_point = [
        labels
        for s in sweeps.values()
        for labels, k in zip(s.labels, s.table["n_clusters"], strict=True)
        if 2 <= k <= len(S) / 2
    ]
    by_width = model_consensus(sweeps, by_width=True)
    assert by_width.n_partitions == len(every_point) > 40
    np.testing.assert_array_equal(by_width.together, consensus(every_point).together)
    assert by_width.n_clusters == 4 and adjusted_rand_score(truth, by_width.labels) == 1.0
    assert sorted(truth[by_width.exemplars]) == [0, 1, 2, 3]
    found = model_consensus(sweeps)  # the default: one partition per level
    every_level = [c.labels for s in sweeps.values() for c in candidates(s)]
    assert found.n_partitions == len(every_level)
    np.testing.assert_array_equal(found.together, consensus(every_level).together)
    # the blobs are still its levels: four groups or one blob split once (a near tie of lifetimes)
    assert adjusted_rand_score(truth, found.cut(4)) == 1.0 and found.n_clusters in (4, 5)
    order = rng.permutation(len(S))
    moved = {name: replace(s, labels=s.labels[:, order]) for name, s in sweeps.items()}
    for by in (True, False):
        before, again = model_consensus(sweeps, by), model_consensus(moved, by)
        np.testing.assert_allclose(again.together, before.together[np.ix_(order, order)])
        assert adjusted_rand_score(before.labels[order], again.labels) == 1.0

        # the same exemplars up to ties (members grouped with theirs equally often)
        def weight(exemplars, before=before):
            labels = before.labels
            return sorted(before.together[e, labels == labels[e]].sum() for e in exemplars)

        np.testing.assert_allclose(weight(order[again.exemplars]), weight(before.exemplars))


def test_no_level_to_combine_is_one_group():
    tiny = sweep_preferences(-np.array([[0.0, 1.0], [1.0, 0.0]]), 5)
    assert model_consensus({"a": tiny}) is None


def test_an_exemplar_is_the_member_most_similar_to_its_cluster(blobs):
    S, truth, _ = blobs
    exemplars = exemplars_of(S, truth)
    assert [truth[e] for e in exemplars] == [0, 1, 2, 3]
    for cluster, exemplar in enumerate(exemplars):
        members = np.flatnonzero(truth == cluster)
        assert S[exemplar, members].sum() == S[np.ix_(members, members)].sum(axis=1).max()


def test_the_merge_tree_is_the_merging_levels_as_a_linkage(blobs):
    """motion.ap.target_k.merge_tree records merging_levels' joins: cut at k groups, it groups the
    exemplars as the level of k clusters does, and SciPy takes it as a valid linkage."""
    from scipy.cluster.hierarchy import fcluster, is_valid_linkage

    from motion.ap.engine import affinity_propagation
    from motion.ap.target_k import merge_tree, merging_levels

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
