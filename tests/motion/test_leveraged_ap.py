"""Leveraged AP: with every point a candidate it is dense AP exactly; with a tenth of the points
as candidates it finds the dense partition on well-separated data; each round's candidates are
the best round's exemplars, their nearest neighbours and random points; on a dense matrix's
columns (any similarity) the same holds."""

import warnings

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st
from sklearn.metrics import adjusted_rand_score

from motion.ap.engine import AffinityPropagationWarning, affinity_propagation
from motion.ap.leveraged import (
    MatrixColumns,
    candidates,
    leveraged_affinity_propagation,
    leveraged_ap_on,
)
from motion.similarity.matrices import negative_euclidean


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
@pytest.mark.parametrize("near_share", [0.0, 0.9])
def test_with_a_tenth_of_the_points_as_candidates_it_finds_the_dense_partition(seed, near_share):
    """All-random candidates (apclusterL's) find dense AP's partition exactly here; with
    neighbourhood candidates (the default) it is the same partition or one at least as good
    (seed 7: one point moves with an exemplar that has a higher net similarity)."""
    points = blobs(2000, 8, seed, spread=1.0)
    S = negative_euclidean(points, squared=True)
    preference = float(np.median(S[~np.eye(len(S), dtype=bool)]))
    dense = affinity_propagation(S, preference=preference)
    ours, rounds = leveraged_affinity_propagation(
        points, preference, n_candidates=200, seed=1, near_share=near_share
    )
    assert len(rounds) == 5 and all(r.n_candidates == 200 for r in rounds)
    agreement = adjusted_rand_score(dense.labels, ours.labels)
    if near_share == 0.0:
        assert agreement == 1.0
    else:
        assert agreement > 0.99 and ours.n_clusters == dense.n_clusters
        assert ours.net_similarity >= dense.net_similarity - 1e-9 * abs(dense.net_similarity)
    assert ours.net_similarity == max(r.net_similarity for r in rounds)
    assert np.array_equal(ours.labels[ours.exemplars], np.arange(ours.n_clusters))


@given(st.integers(0, 10_000), st.sampled_from([0.0, 0.5, 0.9, 1.0]))
@settings(max_examples=25, deadline=None)
def test_candidates_are_the_exemplars_their_neighbours_and_random_points(seed, share):
    rng = np.random.default_rng(seed)
    points = rng.normal(size=(300, 3))
    exemplars = np.sort(rng.choice(300, size=int(rng.integers(1, 12)), replace=False))
    m = int(rng.integers(len(exemplars) + 1, 120))
    chosen = candidates(points, exemplars, m, share, np.random.default_rng(seed))
    assert len(chosen) == m and len(np.unique(chosen)) == m and np.all(np.diff(chosen) > 0)
    assert set(exemplars) <= set(chosen)
    q = int(share * (m - len(exemplars))) // len(exemplars)
    # brute force: each exemplar's q nearest other points are among the candidates
    d = ((points[exemplars, None] - points[None]) ** 2).sum(-1)
    d[np.arange(len(exemplars)), exemplars] = np.inf
    for row in d:
        assert set(np.argsort(row, kind="stable")[:q]) <= set(chosen)
    # every point a candidate: all of them, whatever the share
    assert np.array_equal(candidates(points, exemplars, 300, share, rng), np.arange(300))


def test_bad_points_are_refused():
    with pytest.raises(ValueError, match="points must be"):
        leveraged_affinity_propagation(np.zeros(5))
    with pytest.raises(ValueError, match="near_share"):
        leveraged_affinity_propagation(np.zeros((5, 2)), near_share=1.5)
    with pytest.raises(ValueError, match="n_candidates must be >= 2"):
        leveraged_affinity_propagation(np.zeros((5, 2)), n_candidates=1)
    with pytest.raises(ValueError, match="n_rounds >= 1"):
        leveraged_affinity_propagation(np.zeros((5, 2)), n_rounds=0)


@pytest.mark.parametrize("seed", range(3))
def test_on_a_matrix_with_every_point_a_candidate_it_is_dense_ap(seed):
    """Any similarity (here the paper's plain, not squared, distance), read by columns."""
    S = negative_euclidean(blobs(90, 3, seed))
    preference = float(np.median(S[~np.eye(len(S), dtype=bool)]))
    with warnings.catch_warnings():
        warnings.simplefilter("ignore", AffinityPropagationWarning)
        dense = affinity_propagation(S, preference=preference, retry_adaptive=False)
    ours, rounds = leveraged_ap_on(MatrixColumns(S), preference, n_candidates=500, dtype=np.float64)
    assert len(rounds) == 1 and rounds[0].n_candidates == 90
    assert ours.n_iter == dense.n_iter and ours.converged == dense.converged
    assert np.array_equal(ours.exemplars, dense.exemplars)
    assert np.array_equal(ours.labels, dense.labels)
    assert ours.net_similarity == pytest.approx(dense.net_similarity, rel=1e-9)


def test_on_a_matrix_with_25_candidates_per_cluster_it_finds_the_dense_partition():
    """The candidates grow to 25 per cluster found (the pipeline's rule): 150 are 6 per
    cluster here. (On blobs that the median preference splits, 6 blobs into 25 clusters, dense
    AP agrees with itself at damping 0.8 no better than about 0.8, and neither does this.)"""
    S = negative_euclidean(blobs(1500, 20, 3))
    preference = float(np.median(S[~np.eye(len(S), dtype=bool)]))
    dense = affinity_propagation(S, preference=preference)
    ours, rounds = leveraged_ap_on(
        MatrixColumns(S), preference, n_candidates=150, per_cluster=25, rng=np.random.default_rng(1)
    )
    assert rounds[0].n_candidates == 150 and rounds[-1].n_candidates < 1500
    assert adjusted_rand_score(dense.labels, ours.labels) > 0.95
    assert np.array_equal(ours.labels[ours.exemplars], np.arange(ours.n_clusters))


def test_the_candidates_grow_to_a_number_per_cluster_up_to_the_cap():
    points = blobs(3000, 30, 5, spread=0.5)
    S = MatrixColumns(negative_euclidean(points, squared=True))
    preference = float(np.median(S.columns(np.arange(0, 3000, 7), np.float64)))
    _, rounds = leveraged_ap_on(S, preference, n_candidates=100, per_cluster=8, n_rounds=3)
    grown = [r.n_candidates for r in rounds]
    assert grown[0] == 100 and grown[1] == max(100, 8 * rounds[0].n_exemplars)
    best = max(rounds[:2], key=lambda r: r.net_similarity)  # the next round starts from it
    assert grown[2] == max(grown[1], 8 * best.n_exemplars)
    _, capped = leveraged_ap_on(
        S, preference, n_candidates=100, per_cluster=8, max_candidates=150, n_rounds=3
    )
    assert [r.n_candidates for r in capped][1:] == [150, 150]  # more clusters than 150 / 8


def test_a_round_worse_than_the_best_does_not_steer_the_next(monkeypatch):
    """A round that makes every candidate an exemplar (what AP on candidates near the
    exemplars did at a preference far below the similarities, blocks x 4,167 with rocket) ends
    with a worse net similarity: the next round starts from the best round's exemplars, its
    candidates sized by the best round's clusters, not grown to the cap by the bad one's."""
    import motion.ap.leveraged as leveraged

    points = blobs(2000, 4, 7, spread=0.5)
    S = MatrixColumns(negative_euclidean(points, squared=True))
    preference = float(np.median(S.columns(np.arange(0, 2000, 7), np.float64)))
    honest = leveraged.columns_affinity_propagation
    asked = []

    def second_round_takes_every_candidate(S_columns, columns, *args):
        asked.append(np.asarray(columns))
        if len(asked) == 2:
            return np.asarray(columns), 1, True
        return honest(S_columns, columns, *args)

    monkeypatch.setattr(
        leveraged, "columns_affinity_propagation", second_round_takes_every_candidate
    )
    ours, rounds = leveraged_ap_on(
        S, preference, n_candidates=200, per_cluster=25, max_candidates=1500, n_rounds=3
    )
    first, bad, third = rounds
    assert bad.n_exemplars == 200 and bad.net_similarity < first.net_similarity
    assert third.n_candidates == max(200, 25 * first.n_exemplars) < 1500
    assert ours.net_similarity >= first.net_similarity and ours.n_clusters < 200
    best_after_first = leveraged_ap_on(S, preference, n_candidates=200, n_rounds=1)[0]
    assert set(best_after_first.exemplars) <= set(asked[2])  # started from the first round


def test_a_matrix_that_is_not_square_is_refused():
    with pytest.raises(ValueError, match=r"similarity must be \(n >= 2, n\), got shape \(3, 4\)"):
        MatrixColumns(np.zeros((3, 4)))


def test_the_plan_of_leveraged_ap_fits_the_budget_and_resolves_the_label_free_modes():
    """The planning the ap_<model> asset used to hold (issue 38), on its own: the candidate
    cap from the budget, 'merged' run at the median with a warning, 'silhouette' a number."""
    from motion.ap.leveraged_plan import plan_leveraged_ap, run_leveraged_ap
    from motion.settings import APSettings
    from motion.similarity.matrices import Similarity
    from motion.similarity.memory import GB, dense_bytes

    rng = np.random.default_rng(3)
    points = np.concatenate([rng.normal(c, 0.3, (40, 2)) for c in ((0, 0), (4, 0), (0, 4))])
    S = -((points[:, None] - points[None]) ** 2).sum(-1)
    np.fill_diagonal(S, 0.0)
    similarity = Similarity("toy", S, (), None, ())
    budget = dense_bytes(120, 1) + 30 * 12 * 120  # the similarity and 30 candidate columns
    plan = plan_leveraged_ap(similarity, APSettings(preference="merged"), "ap_toy", budget)
    assert plan.max_candidates == 30 and plan.n_candidates == 30
    assert plan.preference == "median"
    assert [level for level, _ in plan.log] == ["warning", "info"]
    assert "dense AP at n = 120" in plan.why and "at most 30 (the budget)" in plan.log[-1][1]
    chosen = plan_leveraged_ap(similarity, APSettings(preference="silhouette"), "ap_toy", GB)
    assert isinstance(chosen.preference, float) and chosen.log[0][1].startswith(
        "preference 'silhouette' chosen on all 120 segments"
    )
    run = run_leveraged_ap(similarity, plan, APSettings())
    assert run.result.n_clusters == 3 and run.candidates <= 30


def test_leveraged_ap_above_the_preference_sample_takes_the_scaled_rule():
    """Above PREFERENCE_SAMPLE segments the plan's median is the seeded sample's, scaled by
    n / PREFERENCE_SAMPLE (motion.ap.sweep.preference_for_size), and the log says so; on three
    well-apart groups leveraged AP still finds three."""
    from motion.ap.leveraged_plan import plan_leveraged_ap, run_leveraged_ap
    from motion.settings import PREFERENCE_SAMPLE, APSettings
    from motion.similarity.matrices import Similarity, research_sample
    from motion.similarity.memory import GB

    n_per = PREFERENCE_SAMPLE // 3 + 40
    rng = np.random.default_rng(5)
    points = np.concatenate([rng.normal(c, 0.3, (n_per, 2)) for c in ((0, 0), (6, 0), (0, 6))])
    S = -((points[:, None] - points[None]) ** 2).sum(-1)
    np.fill_diagonal(S, 0.0)
    n = len(S)
    plan = plan_leveraged_ap(Similarity("toy", S, (), None, ()), APSettings(), "ap_toy", GB)
    sample = research_sample(n, PREFERENCE_SAMPLE, 0)
    block = S[np.ix_(sample, sample)]
    off_diagonal = block[~np.eye(len(sample), dtype=bool)]
    assert plan.preference == pytest.approx(np.median(off_diagonal) * n / PREFERENCE_SAMPLE)
    assert any("scaled by n/m" in text for _, text in plan.log)
    run = run_leveraged_ap(Similarity("toy", S, (), None, ()), plan, APSettings())
    assert run.result.n_clusters == 3
