"""The experiments: restart counts against the exact hypergeometric rate, feature variants'
invariants, and the rows against direct scipy / scikit-learn calls."""

from math import ceil, comb, log

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st
from scipy.cluster.hierarchy import fcluster, linkage
from sklearn.cluster import KMeans
from sklearn.metrics import adjusted_rand_score

from motion.data.segmentation import Segment
from motion.models.dmp.features import VARIANTS_BY_NAME, FeatureVariant, variant_features
from motion.models.dmp.primitive import fit_dmp
from motion.research.experiments import clustering_rows, restarts_needed
from motion.similarity.matrices import negative_euclidean


def test_restarts_needed_matches_the_exact_rates():
    objectives = [3.0, 1.0, 2.0, 1.0 + 1e-12, 5.0, 4.0, 1.0, 6.0]  # 3 of 8 reach the best
    result = restarts_needed(objectives, n_trials=2000, ladder=(1, 2, 4), seed=1)
    assert result["best_objective"] == 1.0
    assert result["p_best"] == pytest.approx(3 / 8)
    assert result["restarts_for_target"] == ceil(log(0.05) / log(5 / 8))  # = 7
    for r in (1, 2, 4):
        exact = 1 - comb(5, r) / comb(8, r)  # at least one of r draws (no replacement) hits
        sigma = (exact * (1 - exact) / 2000) ** 0.5
        assert abs(result[f"hit_rate_at_{r}"] - exact) < 4 * sigma + 1e-9


def test_restarts_needed_when_every_run_finds_the_best():
    result = restarts_needed([2.0] * 10, ladder=(1, 5, 20))
    assert result["p_best"] == 1 and result["restarts_for_target"] == 1
    assert result["hit_rate_at_1"] == 1 and "hit_rate_at_20" not in result  # pool too small


def _segments(rng, n=12, frames=40, channels=2):
    t = np.linspace(0, 1, frames)
    out = []
    for i in range(n):
        kind = i % 3
        values = np.column_stack(
            [
                np.sin((kind + 1) * np.pi * t) * (c + 1) + rng.normal(0, 0.01, frames)
                for c in range(channels)
            ]
        )
        out.append(Segment(f"s{i}", f"r{i}", 0, frames, t, values, label=str(kind)))
    return out


def test_variant_feature_shapes():
    segments = _segments(np.random.default_rng(0))
    assert variant_features(segments, VARIANTS_BY_NAME["paper"]).shape == (12, 20)
    assert variant_features(segments, VARIANTS_BY_NAME["n_basis=5"]).shape == (12, 10)
    assert variant_features(segments, VARIANTS_BY_NAME["start-goal"]).shape == (12, 24)
    # the first-order phase: the weights of fit_dmp(..., canonical="first-order")
    first_order = variant_features(segments, VARIANTS_BY_NAME["first-order, n_basis=5"])
    direct = fit_dmp(segments[3].times, segments[3].values, n_basis=5, canonical="first-order")
    assert first_order.shape == (12, 10) and np.allclose(first_order[3], direct.feature_vector)
    assert not np.allclose(first_order, variant_features(segments, VARIANTS_BY_NAME["n_basis=5"]))
    with_ends = variant_features(segments, VARIANTS_BY_NAME["start-goal"])
    assert with_ends[0, -4:] == pytest.approx(
        np.concatenate([segments[0].values[0], segments[0].values[-1]])
    )


def test_standardised_features_do_not_depend_on_channel_units():
    segments = _segments(np.random.default_rng(1))
    in_mm = [
        Segment(
            s.segment_id, s.recording_id, s.start, s.stop, s.times, s.values * [1000, 1], s.label
        )
        for s in segments
    ]
    variant = VARIANTS_BY_NAME["standardised"]
    assert np.allclose(variant_features(segments, variant), variant_features(in_mm, variant))
    # without standardisation the millimetre channel dominates the weights
    paper = VARIANTS_BY_NAME["paper"]
    assert not np.allclose(variant_features(segments, paper), variant_features(in_mm, paper))


@settings(max_examples=10, deadline=None)
@given(st.permutations(list(range(12))))
def test_permuting_segments_permutes_feature_rows(order):
    segments = _segments(np.random.default_rng(2))
    variant = FeatureVariant("x", "", standardise=True, start_goal=True)
    features = variant_features(segments, variant)
    permuted = variant_features([segments[i] for i in order], variant)
    assert np.allclose(permuted, features[order])


def test_clustering_rows_against_scipy_and_scikit_learn():
    rng = np.random.default_rng(3)
    centres = np.array([[0, 0], [6, 0], [0, 6]])
    features = np.vstack([c + rng.normal(0, 1.0, (15, 2)) for c in centres])
    truth = np.repeat(["a", "b", "c"], 15)
    S = negative_euclidean(features)
    rows = {row["algorithm"]: row for row in clustering_rows(S, truth, features=features)}
    assert set(rows) == {
        "ap-median",
        "ap-min",
        "ap-merged",
        "ap-true-k",
        "hac-single-true-k",
        "hac-complete-true-k",
        "hac-average-true-k",
        "hac-ward-true-k",
        "kmeans-true-k",
        "kmedoids-true-k",
        "spectral-true-k",
    }
    assert rows["ap-true-k"]["n_clusters"] == 3
    # AP at the median splits the three blobs; merging to the best silhouette finds them
    assert rows["ap-median"]["n_clusters"] > 3
    assert rows["ap-merged"]["n_clusters"] == 3
    assert rows["ap-merged"]["ari"] > rows["ap-median"]["ari"]
    assert rows["ap-median"]["preference"] == pytest.approx(np.median(S[~np.eye(45, dtype=bool)]))
    assert rows["ap-min"]["preference"] == pytest.approx(S[~np.eye(45, dtype=bool)].min())
    ward = fcluster(linkage(features, "ward"), t=3, criterion="maxclust")
    assert rows["hac-ward-true-k"]["ari"] == pytest.approx(adjusted_rand_score(truth, ward))
    sk = KMeans(n_clusters=3, n_init=50, random_state=0).fit(features)
    assert rows["kmeans-true-k"]["ari"] == pytest.approx(adjusted_rand_score(truth, sk.labels_))
    # a precomputed distance alone: no Ward, no K-means
    without = {row["algorithm"] for row in clustering_rows(S, truth)}
    assert "hac-ward-true-k" not in without and "kmeans-true-k" not in without
    assert "kmedoids-true-k" in without and "spectral-true-k" in without
