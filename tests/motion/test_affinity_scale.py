"""The engine beyond the paper: sparse graphs, float32, warm starts (incremental AP), oscillation
detection and adaptive damping, target K, and the scikit-learn style estimator."""

import importlib.util
import sys
import warnings

import numpy as np
import pytest
from scipy import sparse
from scipy.sparse.csgraph import connected_components
from sklearn.base import clone
from sklearn.metrics import adjusted_rand_score
from sklearn.neighbors import NearestNeighbors

from motion.ap.engine import AffinityPropagationWarning, affinity_propagation
from motion.ap.estimator import AffinityPropagation
from motion.ap.incremental import carry_messages, extend_messages
from motion.ap.preference import preference_range
from motion.ap.target_k import merge_clusters, preference_for_k
from motion.data.metrics import relabel, scores
from motion.similarity.matrices import negative_euclidean
from tests.conftest import PROJECT_DIR


def _sparse_engine():
    """benchmarks/sparse_ap.py (sparse AP serves only its benchmark, so it lives beside it)."""
    spec = importlib.util.spec_from_file_location(
        "sparse_ap", PROJECT_DIR / "benchmarks" / "sparse_ap.py"
    )
    module = importlib.util.module_from_spec(spec)
    sys.modules["sparse_ap"] = module  # numba's cache finds a compiled function's module there
    spec.loader.exec_module(module)
    return module.sparse_affinity_propagation


sparse_affinity_propagation = _sparse_engine()


def blobs(seed, n_per=15, n_centres=4, dim=2, spread=1.0, gap=8.0):
    rng = np.random.default_rng(seed)
    centres = rng.normal(0, gap, (n_centres, dim))
    points = np.concatenate([rng.normal(c, spread, (n_per, dim)) for c in centres])
    return points, np.repeat(np.arange(n_centres), n_per)


# at damping 0.5 one seed's exemplar sets cycle: both engines must warn and cycle alike
# (the converged flags are compared below), so the warning is expected, not noise
@pytest.mark.filterwarnings("ignore:Affinity propagation did not converge")
@pytest.mark.parametrize("seed", range(3))
@pytest.mark.parametrize("damping", [0.5, 0.9])
def test_sparse_on_the_complete_graph_equals_dense(seed, damping):
    X, _ = blobs(seed)
    S = negative_euclidean(X, squared=True)
    dense = affinity_propagation(S, damping=damping)
    complete = sparse.csr_matrix(S)  # every off-diagonal pair stored (no zeros off the diagonal)
    assert complete.nnz >= len(S) * (len(S) - 1)
    ours = sparse_affinity_propagation(complete, damping=damping)
    assert np.array_equal(ours.labels, dense.labels)
    assert np.array_equal(ours.exemplars, dense.exemplars)
    assert ours.n_iter == dense.n_iter and ours.converged == dense.converged
    assert ours.net_similarity == pytest.approx(dense.net_similarity, rel=1e-12)


# a kNN piece without an exemplar leaves its points out (-1) with a warning: the test's subject
@pytest.mark.filterwarnings("ignore:.* have no edge to any exemplar")
def test_sparse_on_a_knn_graph_splits_but_never_mixes_the_blobs():
    centres = np.array([[0, 0], [30, 0], [0, 30], [30, 30], [60, 15]], dtype=float)
    rng = np.random.default_rng(7)
    X = np.concatenate([rng.normal(c, 1.0, (60, 2)) for c in centres])
    truth = np.repeat(np.arange(5), 60)
    distances, neighbours = NearestNeighbors(n_neighbors=15).fit(X).kneighbors(X)
    rows = np.repeat(np.arange(len(X)), 15)
    graph = sparse.csr_matrix(
        (-(distances.ravel() ** 2), (rows, neighbours.ravel())), shape=(len(X), len(X))
    )
    graph = graph.maximum(graph.T)  # symmetric: an edge when either is the other's neighbour
    result = sparse_affinity_propagation(graph, preference=-200.0)
    assert result.converged
    # a point is left out (-1) only in a connected piece of the graph without any exemplar
    _, piece = connected_components(graph, directed=False)
    with_exemplar = set(piece[result.exemplars].tolist())
    for i in np.flatnonzero(result.labels < 0):
        assert piece[i] not in with_exemplar
    assert (result.labels >= 0).mean() > 0.9
    # A point can only choose an exemplar among its neighbours, so a blob of 60 points with
    # about 15 neighbours each needs several exemplars; but no cluster crosses blobs.
    assert result.n_clusters >= 5
    labelled = result.labels >= 0
    assert scores(result.labels[labelled], truth[labelled])["purity"] == 1.0
    # every member is the exemplar's neighbour, or reaches it through members
    for k, exemplar in enumerate(result.exemplars):
        assert result.labels[exemplar] == k
        members = np.flatnonzero(result.labels == k)
        _, within = connected_components(graph[members][:, members], directed=False)
        exemplar_piece = within[np.flatnonzero(members == exemplar)[0]]
        assert (within == exemplar_piece).all(), f"cluster {k} is not connected to its exemplar"


def test_float32_agrees_with_float64_on_separated_data():
    X, truth = blobs(3, n_per=40, n_centres=6, dim=10, gap=10.0)
    S = negative_euclidean(X, squared=True)
    double = affinity_propagation(S)
    single = affinity_propagation(S, dtype=np.float32)
    assert np.array_equal(single.labels, double.labels)
    assert np.array_equal(single.exemplars, double.exemplars)
    assert np.array_equal(relabel(double.labels), relabel(truth))


def test_incremental_start_reaches_the_cold_start_partition_in_fewer_iterations():
    X, _ = blobs(11, n_per=50, n_centres=5, dim=5, gap=10.0)
    order = np.random.default_rng(0).permutation(len(X))
    X = X[order]
    old, new = X[:200], X
    S_old = negative_euclidean(old, squared=True)
    S_new = negative_euclidean(new, squared=True)
    pref = float(np.median(S_new[~np.eye(len(S_new), dtype=bool)]))
    first = affinity_propagation(S_old, preference=pref, return_messages=True)
    cold = affinity_propagation(S_new, preference=pref)
    warm = affinity_propagation(
        S_new, preference=pref, init_messages=extend_messages(first.messages, 50)
    )
    assert warm.converged and cold.converged
    assert np.array_equal(warm.labels, cold.labels)
    assert np.array_equal(warm.exemplars, cold.exemplars)
    assert warm.n_iter < cold.n_iter


def test_extend_messages_pads_with_zeros():
    R, A = np.ones((3, 3)), 2 * np.ones((3, 3))
    R2, A2 = extend_messages((R, A), 2)
    assert R2.shape == A2.shape == (5, 5)
    assert np.all(R2[:3, :3] == 1) and np.all(A2[:3, :3] == 2)
    assert np.all(R2[3:] == 0) and np.all(A2[:, 3:] == 0)


def oscillating_case():
    """Four points on a square, all ties: with low damping the exemplar sets cycle."""
    S = -np.array([[0, 1, 2, 1], [1, 0, 1, 2], [2, 1, 0, 1], [1, 2, 1, 0]], dtype=float)
    return S


def test_oscillation_is_detected_and_reported():
    with pytest.warns(AffinityPropagationWarning, match="cycle with period"):
        result = affinity_propagation(
            oscillating_case(), preference=-2.0, damping=0.5, max_iter=300, convergence_iter=30
        )
    assert result.oscillated and result.oscillation_period >= 2
    assert not result.converged
    assert result.damping == 0.5  # nothing changed it: adaptive damping is off by default


def test_adaptive_damping_raises_damping_when_oscillating():
    with warnings.catch_warnings():
        warnings.simplefilter("ignore", AffinityPropagationWarning)
        result = affinity_propagation(
            oscillating_case(),
            preference=-2.0,
            damping=0.5,
            max_iter=300,
            convergence_iter=30,
            adaptive_damping=True,
        )
    assert result.damping > 0.5
    assert result.oscillated


def test_well_separated_data_does_not_oscillate():
    X, _ = blobs(5)
    result = affinity_propagation(negative_euclidean(X, squared=True))
    assert result.converged and not result.oscillated


@pytest.mark.parametrize("k", [2, 3, 4, 6])
def test_preference_for_k_gives_exactly_k_clusters(k):
    X, _ = blobs(2, n_per=12, n_centres=4)
    S = negative_euclidean(X, squared=True)
    found = preference_for_k(S, k)
    preference, result = found.preference, found.result
    assert result.n_clusters == k and found.method in ("bisection", "grid")
    p_min, p_max = preference_range(S)
    assert p_min <= preference <= p_max
    again = affinity_propagation(S, preference=preference)
    assert again.n_clusters == k


def test_estimator_follows_scikit_learn_conventions():
    X, truth = blobs(4, n_per=20, n_centres=3)
    model = AffinityPropagation(preference="median", damping=0.8)
    assert model.get_params()["damping"] == 0.8
    model.set_params(damping=0.7, convergence_iter=50)
    copy = clone(model)
    assert copy.get_params() == model.get_params() and copy is not model
    assert not hasattr(copy, "labels_")
    fitted = model.fit(X)
    assert fitted is model
    engine = affinity_propagation(
        negative_euclidean(X, squared=True), damping=0.7, convergence_iter=50
    )
    assert np.array_equal(model.labels_, engine.labels)
    assert np.array_equal(model.cluster_centers_indices_, engine.exemplars)
    assert np.array_equal(model.fit_predict(X), model.labels_)
    assert np.array_equal(
        model.predict(X[model.cluster_centers_indices_]),
        np.arange(len(model.cluster_centers_indices_)),
    )
    assert np.array_equal(model.predict(X), model.labels_)  # each point's nearest exemplar
    precomputed = AffinityPropagation(affinity="precomputed", damping=0.7, convergence_iter=50)
    precomputed.fit(negative_euclidean(X, squared=True))
    assert np.array_equal(precomputed.labels_, model.labels_)
    with pytest.raises(ValueError, match="predict needs feature vectors"):
        precomputed.predict(X)


def lattice(seed: int) -> np.ndarray:
    """Negative distances of 30 points on a half-unit lattice: exact ties make AP's cluster
    count jump over some K as the preference changes."""
    points = np.round(np.random.default_rng(seed).normal(size=(30, 2)) * 2) / 2
    return -np.sqrt(((points[:, None, :] - points[None, :, :]) ** 2).sum(-1))


def test_where_bisection_jumps_over_k_a_finer_grid_finds_it():
    S, k = lattice(24), 9
    with warnings.catch_warnings():
        warnings.simplefilter("ignore", AffinityPropagationWarning)
        found = preference_for_k(S, k)
        bisection_only = preference_for_k(S, k, grid_points=0)
    assert found.method == "grid" and found.reached_k == k and found.result.n_clusters == k
    assert bisection_only.method != "bisection"  # bisection alone does not get there


def test_where_no_preference_gives_k_clusters_are_merged_down_to_k():
    S, k = lattice(24), 5
    with pytest.warns(AffinityPropagationWarning, match="merged the 6 clusters"):
        found = preference_for_k(S, k)
    assert found.method == "merged" and found.merged_from == 6 and found.reached_k == k
    labels, exemplars = found.result.labels, found.result.exemplars
    assert sorted(set(labels)) == list(range(k)) and len(exemplars) == k
    assert all(labels[e] == c for c, e in enumerate(exemplars))
    # every AP cluster at that preference lies inside one merged cluster
    ap = affinity_propagation(S, preference=found.preference)
    for cluster in range(ap.n_clusters):
        assert len(set(labels[ap.labels == cluster])) == 1


def test_merging_sub_clusters_recovers_the_blobs():
    X, truth = blobs(3, n_per=10, n_centres=2)
    S = negative_euclidean(X, squared=True)
    halves = np.arange(len(X)) // 5  # four sub-clusters, two inside each blob
    exemplars = np.array([np.flatnonzero(halves == c)[0] for c in range(4)])
    labels, merged_exemplars = merge_clusters(S, halves, exemplars, 2)
    assert adjusted_rand_score(labels, truth) == 1.0
    assert all(labels[e] == c for c, e in enumerate(merged_exemplars))


def test_carried_messages_follow_their_points_and_refuse_another_matrix():
    rng = np.random.default_rng(3)
    S = -rng.random((4, 4))
    R, A = rng.random((4, 4)), rng.random((4, 4))
    order = [2, 0, 3]  # point "d" (3) kept, "b" (1) dropped, "e" added at the end
    new_ids = ["c", "a", "d", "e"]
    new_S = np.zeros((4, 4))
    new_S[:3, :3] = S[np.ix_(order, order)]
    (R2, A2), carried = carry_messages(list("abcd"), (R, A), S, new_ids, new_S)
    assert carried == 3
    assert np.array_equal(R2[:3, :3], R[np.ix_(order, order)])
    assert np.array_equal(A2[:3, :3], A[np.ix_(order, order)])
    assert not R2[3].any() and not A2[:, 3].any()  # the new point starts from zero
    new_S[0, 1] += 1e-9  # any change to a shared pair is another matrix
    assert carry_messages(list("abcd"), (R, A), S, new_ids, new_S) is None
    assert carry_messages(list("abcd"), (R, A), S, ["x", "y"], np.zeros((2, 2))) is None


def test_the_thread_count_changes_nothing_but_the_speed():
    import numba

    from motion.ap.engine import THREADS_MIN_N, ap_threads

    rng = np.random.default_rng(5)
    points = rng.normal(size=(150, 4))
    S = -((points[:, None] - points[None]) ** 2).sum(-1)
    one = affinity_propagation(S, threads=1, return_messages=True)
    every = affinity_propagation(S, threads=numba.config.NUMBA_NUM_THREADS, return_messages=True)
    assert np.array_equal(one.labels, every.labels) and one.n_iter == every.n_iter
    assert np.array_equal(one.messages[0], every.messages[0])  # bit for bit
    assert numba.get_num_threads() == numba.config.NUMBA_NUM_THREADS  # restored afterwards
    assert ap_threads(THREADS_MIN_N - 1) == 1
    assert ap_threads(THREADS_MIN_N) == numba.config.NUMBA_NUM_THREADS


def _merge_from_scratch(S, members):
    """The reference aggExCluster step: every pair's union scored anew (no cache)."""

    def score(points):
        block = S[np.ix_(points, points)].copy()
        np.fill_diagonal(block, 0.0)
        return block.sum(axis=0).max() / max(len(points) - 1, 1)

    best = max(
        ((a, b) for a in range(len(members)) for b in range(a + 1, len(members))),
        key=lambda pair: score(np.concatenate([members[pair[0]], members[pair[1]]])),
    )
    a, b = best
    joined = np.sort(np.concatenate([members[a], members[b]]))
    return [m for i, m in enumerate(members) if i not in best] + [joined]


# the start is any exemplar partition: whether AP converged there does not matter
@pytest.mark.filterwarnings("ignore:Affinity propagation did not converge")
@pytest.mark.parametrize("seed", range(3))
def test_merging_levels_join_the_pair_a_from_scratch_search_joins(seed):
    from motion.ap.target_k import merging_levels

    X, _ = blobs(seed, n_per=6, n_centres=5)
    S = negative_euclidean(X, squared=True)
    result = affinity_propagation(S, preference=-0.5)  # many small clusters
    members = [np.flatnonzero(result.labels == c) for c in range(result.n_clusters)]
    assert len(members) > 4
    for labels, exemplars in merging_levels(S, result.labels, result.exemplars, 2):
        members = _merge_from_scratch(S, members)
        assert len(exemplars) == len(members)
        as_sets = {frozenset(m.tolist()) for m in members}
        assert {frozenset(np.flatnonzero(labels == c).tolist()) for c in range(len(exemplars))} == (
            as_sets
        )
        assert all(labels[e] == c for c, e in enumerate(exemplars))


def test_merged_by_silhouette_cuts_at_the_level_with_the_highest_silhouette():
    from sklearn.metrics import silhouette_score

    from motion.ap.sweep import merged_by_silhouette, similarity_distances
    from motion.ap.target_k import merging_levels

    X, truth = blobs(1, n_per=12, n_centres=4, gap=12.0)
    S = negative_euclidean(X)
    # a preference near 0: many small clusters inside the four blobs
    result = affinity_propagation(S, preference=float(np.percentile(S[S < 0], 95)))
    assert result.n_clusters > 4
    choice = merged_by_silhouette(S, result)
    distances = similarity_distances(S)
    levels = [(result.labels, result.exemplars)]
    levels += list(merging_levels(S, result.labels, result.exemplars, 2))
    silhouettes = [silhouette_score(distances, ls, metric="precomputed") for ls, _ in levels]
    assert choice.silhouette == pytest.approx(max(silhouettes))
    assert choice.n_clusters == len(levels[int(np.argmax(silhouettes))][1]) == 4
    assert adjusted_rand_score(choice.result.labels, truth) == 1.0
    assert choice.merged_from == result.n_clusters
