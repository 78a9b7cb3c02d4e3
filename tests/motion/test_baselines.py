"""Baselines checked against independent constructions: single linkage = minimum spanning tree
components, PAM = brute-force best medoids, K-means restarts never worse than one run."""

import itertools

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st
from scipy.cluster.hierarchy import cut_tree
from scipy.sparse.csgraph import connected_components, minimum_spanning_tree
from scipy.spatial.distance import cdist
from sklearn.cluster import KMeans, SpectralClustering
from sklearn.metrics import adjusted_rand_score

from motion.baselines import clusterers as baselines
from motion.data.metrics import relabel


def points(seed, n_per=6, centres=((0, 0), (4, 0), (0, 4)), spread=0.8):
    rng = np.random.default_rng(seed)
    return np.concatenate([rng.normal(c, spread, (n_per, 2)) for c in centres])


@pytest.mark.parametrize("k", [2, 3, 5])
def test_single_linkage_equals_spanning_tree_components(k):
    X = points(0)
    distances = cdist(X, X)
    ours = baselines.hac("single", k, distances=distances)
    tree = minimum_spanning_tree(distances).toarray()
    edges = np.argwhere(tree > 0)
    weights = tree[tree > 0]
    for index in np.argsort(weights)[::-1][: k - 1]:  # drop the k-1 longest edges
        tree[tuple(edges[index])] = 0
    _, components = connected_components(tree, directed=False)
    assert np.array_equal(relabel(ours.labels), relabel(components))


def test_features_and_distances_give_the_same_hierarchy():
    X = points(1)
    for method in ("single", "complete", "average"):
        a = baselines.hac(method, 3, features=X)
        b = baselines.hac(method, 3, distances=cdist(X, X))
        assert np.array_equal(a.labels, b.labels)
    with pytest.raises(ValueError, match="ward"):
        baselines.hac("ward", 3, distances=cdist(X, X))


def test_levels_matching_finds_the_level_that_reproduces_the_classes():
    X = points(2, spread=0.4)
    truth = np.repeat(["a", "b", "c"], 6)
    tree = baselines.hac_linkage("ward", features=X)
    assert 3 in baselines.levels_matching(tree, truth)
    shuffled = truth.copy()
    shuffled[[0, 6]] = shuffled[[6, 0]]  # two points swap classes: no level can match
    assert baselines.levels_matching(tree, shuffled) == []


@settings(max_examples=40, deadline=None)
@given(
    seed=st.integers(0, 10_000),
    n=st.integers(2, 14),
    n_classes=st.integers(1, 5),
    method=st.sampled_from(["single", "complete", "average", "ward"]),
    from_tree=st.booleans(),
)
def test_levels_matching_equals_every_level_compared(seed, n, n_classes, method, from_tree):
    """The one cut at the class count finds what comparing every level of the hierarchy finds
    (the old construction, kept here as the reference), whether or not one matches."""
    rng = np.random.default_rng(seed)
    X = rng.normal(size=(n, 2))
    tree = baselines.hac_linkage(method, features=X)
    if from_tree:  # the truth is some level of the tree itself: a match exists
        truth = cut_tree(tree, n_clusters=[min(n_classes, n)])[:, 0]
    else:
        truth = rng.integers(0, n_classes, n)
    true_codes = relabel(np.unique(truth, return_inverse=True)[1])
    cuts = cut_tree(tree)
    every_level = sorted(
        n - column for column in range(n) if np.array_equal(relabel(cuts[:, column]), true_codes)
    )
    assert baselines.levels_matching(tree, truth) == every_level
    if from_tree:
        assert every_level  # the check compared a real match


def test_kmedoids_finds_the_brute_force_optimum():
    X = points(3, n_per=4)
    D = cdist(X, X)
    ours = baselines.kmedoids(D, 3, n_runs=10, seed=0)
    best = min(itertools.combinations(range(len(X)), 3), key=lambda m: D[:, m].min(axis=1).sum())
    assert ours.exemplars.tolist() == sorted(best)
    assert ours.details["inertia"] == pytest.approx(D[:, best].min(axis=1).sum())
    assert np.array_equal(ours.labels[ours.exemplars], np.arange(3))


@pytest.mark.parametrize("init", ["k-means++", "random"])
def test_kmeans_restarts_are_never_worse_than_one_run(init):
    X = points(4)
    best = baselines.kmeans(X, 3, n_runs=20, init=init, seed=0)
    single = KMeans(3, init=init, n_init=1, random_state=0).fit(X)
    assert best.details["inertia"] <= single.inertia_ + 1e-9
    assert best.n_clusters == 3
    with pytest.raises(ValueError, match="init"):
        baselines.kmeans(X, 3, init="forgy")


def test_spectral_recovers_separated_groups_like_scikit_learn_on_the_same_kernel():
    rng = np.random.default_rng(4)
    centres = np.array([[0.0, 0.0], [6.0, 0.0], [0.0, 6.0]])
    X = np.concatenate([rng.normal(c, 0.5, (15, 2)) for c in centres])
    truth = np.repeat(np.arange(3), 15)
    D = cdist(X, X)
    ours = baselines.spectral(D, 3)
    assert adjusted_rand_score(ours.labels, truth) == 1.0
    sigma = np.median(D[~np.eye(len(D), dtype=bool)])
    assert ours.details["sigma"] == pytest.approx(sigma)
    reference = SpectralClustering(3, affinity="precomputed", assign_labels="cluster_qr").fit(
        np.exp(-(D**2) / (2 * sigma**2))
    )
    assert adjusted_rand_score(ours.labels, reference.labels_) == 1.0


@pytest.mark.parametrize("n_clusters", [2, 4, 7])
def test_pam_runs_make_scikit_learn_extras_swaps(n_clusters):
    """FastPAM1 from scikit-learn-extra's k-medoids++ start ends where scikit-learn-extra's
    own PAM ends, seed by seed: the same medoids, objective and number of swaps."""
    from sklearn_extra.cluster import KMedoids

    from motion.baselines.clusterers import pam_runs

    rng = np.random.default_rng(n_clusters)
    points = np.concatenate([rng.normal(c, 0.8, size=(12, 3)) for c in range(5)])
    distances = np.linalg.norm(points[:, None] - points[None], axis=-1)
    for run, seed in zip(pam_runs(distances, n_clusters, range(8)), range(8), strict=True):
        reference = KMedoids(
            n_clusters,
            metric="precomputed",
            method="pam",
            init="k-medoids++",
            max_iter=300,
            random_state=seed,
        ).fit(distances)
        assert sorted(run.medoids) == sorted(reference.medoid_indices_)
        assert run.inertia == pytest.approx(reference.inertia_, rel=1e-12)
        assert run.n_iter == reference.n_iter_
    with pytest.raises(ValueError, match="1 .. 60 clusters"):
        pam_runs(distances, 61, [0])


def test_pam_reads_a_column_major_copy_with_the_same_values():
    """pam_matrix changes the layout, never a value (negatives become 0): PAM on it makes the
    swaps FastPAM1 makes on the row-major matrix, even on a matrix that is not symmetric."""
    import kmedoids as fast_kmedoids
    from sklearn_extra.cluster import KMedoids

    from motion.baselines.clusterers import pam_matrix, pam_runs

    rng = np.random.default_rng(3)
    points = np.concatenate([rng.normal(c, 0.8, size=(15, 3)) for c in range(4)])
    distances = np.linalg.norm(points[:, None] - points[None], axis=-1)
    distances += rng.uniform(-0.05, 0.05, distances.shape)  # asymmetric, a few below 0
    laid_out = pam_matrix(distances)
    assert laid_out.flags.f_contiguous and not distances.flags.f_contiguous
    assert np.array_equal(laid_out, np.maximum(distances, 0.0))
    assert pam_matrix(laid_out) is laid_out  # already PAM's layout: no copy
    row_major = np.ascontiguousarray(np.maximum(distances, 0.0))
    for seed, run in zip(range(5), pam_runs(distances, 4, range(5)), strict=True):
        start = KMedoids(4, metric="precomputed", init="k-medoids++")._initialize_medoids(
            row_major, 4, np.random.RandomState(seed)
        )
        direct = fast_kmedoids.fastpam1(row_major, np.asarray(start), max_iter=300)
        assert np.array_equal(run.medoids, np.asarray(direct.medoids))
        assert run.n_iter == int(direct.n_swap)


@settings(max_examples=50, deadline=None)
@given(n_runs=st.integers(1, 200), n=st.integers(1, 200_000))
def test_restarts_at_size_cost_at_most_the_setting_at_the_threshold(n_runs, n):
    """All restarts up to the threshold; above, never more than n_runs, at least the minimum
    (or n_runs if fewer), and within the cost of n_runs at the threshold unless the minimum
    is what it is."""
    runs = baselines.restarts_for_size(n_runs, n)
    limit = baselines.KMEDOIDS_FULL_RESTARTS_UP_TO
    if n <= limit:
        assert runs == n_runs
        return
    assert 1 <= runs <= n_runs
    assert runs >= min(n_runs, baselines.KMEDOIDS_MIN_RESTARTS)
    if runs > baselines.KMEDOIDS_MIN_RESTARTS:
        assert runs * n**2 <= n_runs * limit**2
    assert baselines.restarts_for_size(n_runs, n + 1000) <= runs  # fewer as n grows


def test_the_pipelines_kmedoids_runs_and_reports_the_restarts_of_its_size(monkeypatch):
    from motion.baselines import registry as algorithms
    from motion.settings import KMedoidsSettings

    monkeypatch.setattr(baselines, "KMEDOIDS_FULL_RESTARTS_UP_TO", 20)
    monkeypatch.setattr(algorithms, "KMEDOIDS_FULL_RESTARTS_UP_TO", 20)
    X = np.concatenate([points(7, n_per=10), points(8, n_per=4)])  # 42 points
    D = cdist(X, X)
    kmedoids = algorithms.BY_ID["kmedoids"]
    chosen = KMedoidsSettings(n_runs=50, seed=0)
    found = kmedoids.cluster(algorithms.Inputs(D), 3, chosen)
    expected = int(50 * (20 / 42) ** 2)  # 11
    assert found.details["restarts"] == expected
    same = baselines.kmedoids(D, 3, n_runs=expected, seed=0)
    assert np.array_equal(found.labels, same.labels)
    report = kmedoids.report(found, chosen, None, None)
    assert report.params["restarts_run"] == expected
    assert f"{expected} of the 50 restarts" in report.details["note"]


def _blobs(seed: int, sizes=(40, 30, 30), spread=0.3):
    rng = np.random.default_rng(seed)
    centres = rng.normal(size=(len(sizes), 2)) * 10
    points = np.concatenate(
        [c + spread * rng.normal(size=(s, 2)) for c, s in zip(centres, sizes, strict=True)]
    )
    return points, np.repeat(np.arange(len(sizes)), sizes)


def test_cluster_medoids_are_the_brute_force_medoids():
    from motion.baselines.sampled import cluster_medoids

    points, labels = _blobs(1, sizes=(7, 5, 9), spread=2.0)
    D = cdist(points, points)
    found = cluster_medoids(D, labels)
    for k, medoid in enumerate(found):
        members = np.flatnonzero(labels == k)
        costs = {int(m): D[m, members].sum() for m in members}
        assert labels[medoid] == k and costs[int(medoid)] == min(costs.values())


@pytest.mark.parametrize("baseline_id", ["hac-single", "hac-average", "kmedoids", "spectral"])
def test_a_baseline_on_a_sample_of_everyone_is_the_baseline(baseline_id):
    """With every segment in the sample nothing is assigned: the baseline's own labels; on
    candidate pairs of the same distances, the same labels."""
    from motion.baselines.registry import BY_ID, Inputs
    from motion.baselines.sampled import baseline_on_a_sample
    from motion.similarity.candidate_pairs import CandidatePairs
    from motion.similarity.pair_distances import MatrixPairs

    baseline = BY_ID[baseline_id]
    points, _ = _blobs(2, spread=3.0)  # groups that touch: the baselines disagree
    D = cdist(points, points)
    everyone = np.arange(len(D))
    full = baseline.cluster(Inputs(D), 3, baseline.settings())
    sampled = baseline_on_a_sample(baseline, baseline.settings(), 3, -D, everyone)
    assert np.array_equal(sampled.labels, relabel(full.labels))
    assert np.array_equal(sampled.labels[sampled.exemplars], np.arange(3))
    pairs = CandidatePairs(MatrixPairs(D), points)
    on_pairs = baseline_on_a_sample(baseline, baseline.settings(), 3, pairs, everyone)
    assert np.array_equal(on_pairs.labels, sampled.labels)


def test_the_rest_goes_to_the_nearest_sample_medoid():
    """Separated groups: a sample of a third finds them, and every other point joins the group
    of its nearest medoid (checked against the distances directly)."""
    from motion.baselines.registry import BY_ID
    from motion.baselines.sampled import baseline_on_a_sample

    points, truth = _blobs(3)
    D = cdist(points, points)
    sample = np.sort(np.random.default_rng(0).choice(len(D), 33, replace=False))
    found = baseline_on_a_sample(BY_ID["kmedoids"], BY_ID["kmedoids"].settings(), 3, -D, sample)
    assert adjusted_rand_score(truth, found.labels) == 1.0
    assert found.details["sample"] == 33 and len(found.details["sample_labels"]) == 33
    rest = np.setdiff1d(np.arange(len(D)), sample)
    nearest = np.argmin(D[np.ix_(rest, found.exemplars)], axis=1)
    assert np.array_equal(found.labels[rest], nearest)
    assert set(found.exemplars) <= set(sample)
