"""The AP engine against a loop-by-loop transcription of the paper's eqs. (5)-(6) and against
scikit-learn's AffinityPropagation; invariants with hypothesis."""

import warnings

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st
from sklearn.cluster import AffinityPropagation

from motion.ap.engine import RAMP_ITERATIONS, AffinityPropagationWarning, affinity_propagation
from motion.ap.policy import affinity_propagation_for_size
from motion.ap.preference import preference_range, resolve_preference
from motion.ap.sweep import preference_grid, stable_ranges
from motion.data.metrics import relabel
from motion.settings import APSettings
from motion.similarity.matrices import negative_euclidean


def reference_ap(S, preference, damping, max_iter, convergence_iter):
    """Frey & Dueck's message passing written out entry by entry, no vectorisation."""
    n = len(S)
    S = [[float(S[i][k]) for k in range(n)] for i in range(n)]
    for i in range(n):
        S[i][i] = float(preference[i])
    R = [[0.0] * n for _ in range(n)]
    A = [[0.0] * n for _ in range(n)]
    history = []
    converged = False
    iteration = 0
    while iteration < max_iter:
        iteration += 1
        for i in range(n):  # eq. (5)
            for k in range(n):
                competitor = max(A[i][j] + S[i][j] for j in range(n) if j != k)
                R[i][k] = damping * R[i][k] + (1 - damping) * (S[i][k] - competitor)
        new_A = [[0.0] * n for _ in range(n)]
        for i in range(n):  # eq. (6)
            for k in range(n):
                if i == k:
                    value = sum(max(0.0, R[j][k]) for j in range(n) if j != k)
                else:
                    support = sum(max(0.0, R[j][k]) for j in range(n) if j not in (i, k))
                    value = min(0.0, R[k][k] + support)
                new_A[i][k] = damping * A[i][k] + (1 - damping) * value
        A = new_A
        exemplars = tuple(k for k in range(n) if A[k][k] + R[k][k] > 0)
        history.append(exemplars)
        recent = history[-convergence_iter:]
        if len(recent) == convergence_iter and len(set(recent)) == 1 and exemplars:
            converged = True
            break
    # Final assignment and exemplar refinement, as in Frey & Dueck's apcluster.m
    exemplars = list(history[-1])
    labels = [max(range(len(exemplars)), key=lambda c: S[i][exemplars[c]]) for i in range(n)]
    for c, e in enumerate(exemplars):
        labels[e] = c
    refined = []
    for c in range(len(exemplars)):
        members = [i for i in range(n) if labels[i] == c]
        refined.append(max(members, key=lambda j: sum(S[i][j] for i in members)))
    refined.sort()
    labels = [max(range(len(refined)), key=lambda c: S[i][refined[c]]) for i in range(n)]
    for c, e in enumerate(refined):
        labels[e] = c
    return refined, labels, iteration, converged


def blobs(seed, n_per=5, centres=((0, 0), (6, 0), (0, 6)), spread=1.0):
    rng = np.random.default_rng(seed)
    points = np.concatenate([rng.normal(c, spread, (n_per, 2)) for c in centres])
    return negative_euclidean(points, squared=True)


@pytest.mark.parametrize("seed", range(4))
@pytest.mark.parametrize("preference", ["median", "min"])
def test_matches_loop_transcription_of_the_equations(seed, preference):
    S = blobs(seed, n_per=4)
    pref = resolve_preference(S, preference)
    result = affinity_propagation(
        S, preference=pref, damping=0.7, max_iter=300, convergence_iter=15
    )
    exemplars, labels, n_iter, converged = reference_ap(S, pref, 0.7, 300, 15)
    assert result.exemplars.tolist() == exemplars
    assert result.labels.tolist() == labels
    assert result.n_iter == n_iter
    assert result.converged == converged


def test_matches_loop_transcription_on_blocks_similarities(blocks):
    from motion.data.segmentation import SegmentationSettings, segment_dataset
    from motion.models.dmp.primitive import feature_matrix, fit_dmp

    d = blocks.defaults
    segments = segment_dataset(
        blocks, SegmentationSettings(d["threshold"], d["window"], d["min_length"], d["pad"])
    )
    S = negative_euclidean(feature_matrix([fit_dmp(s.times, s.values) for s in segments]))
    pref = resolve_preference(S, float(d["dmp"]["preference"]))
    result = affinity_propagation(
        S, preference=pref, damping=0.9, max_iter=400, convergence_iter=50
    )
    exemplars, labels, n_iter, converged = reference_ap(S, pref, 0.9, 400, 50)
    assert (result.exemplars.tolist(), result.labels.tolist()) == (exemplars, labels)
    assert (result.n_iter, result.converged) == (n_iter, converged)


@pytest.mark.parametrize("seed", range(5))
@pytest.mark.parametrize("damping", [0.5, 0.9])
def test_matches_scikit_learn(seed, damping):
    S = blobs(seed, n_per=20, centres=((0, 0), (5, 0), (0, 5), (5, 5)), spread=1.2)
    pref = float(np.median(S))  # the value scikit-learn would use, passed to both
    ours = affinity_propagation(
        S, preference=pref, damping=damping, max_iter=500, convergence_iter=30
    )
    with warnings.catch_warnings():
        warnings.simplefilter("ignore")
        theirs = AffinityPropagation(
            affinity="precomputed",
            preference=pref,
            damping=damping,
            max_iter=500,
            convergence_iter=30,
            random_state=0,
        ).fit(S)
    assert ours.converged
    assert ours.exemplars.tolist() == theirs.cluster_centers_indices_.tolist()
    assert np.array_equal(ours.labels, theirs.labels_)
    assert abs(ours.n_iter - theirs.n_iter_) <= 1  # scikit-learn counts the stopping check


def refinement_has_a_tie(S, result) -> bool:
    """Whether the exemplar refinement met an exact tie: a cluster (as first assigned to the
    message-passing exemplars) with two members of equal summed similarity. Frey & Dueck's
    refinement, like ours, then takes the first in index order, so a permutation may pick the
    other one (e.g. either member of a two-point cluster)."""
    R, A = result.messages
    pref = result.preference
    initial = np.flatnonzero(np.diag(R) + np.diag(A) > 0)
    columns = S[:, initial].copy()
    columns[initial, np.arange(len(initial))] = pref[initial]
    labels = np.argmax(columns, axis=1)
    labels[initial] = np.arange(len(initial))
    for k in range(len(initial)):
        members = np.flatnonzero(labels == k)
        block = S[np.ix_(members, members)].copy()
        np.fill_diagonal(block, pref[members])
        sums = block.sum(axis=0)
        if np.sum(sums == sums.max()) > 1:
            return True
    return False


@settings(max_examples=40, deadline=None)
@given(seed=st.integers(0, 10_000), data=st.data())
def test_permuting_points_permutes_labels(seed, data):
    S = blobs(seed, n_per=int(data.draw(st.integers(2, 6))))
    n = len(S)
    order = np.array(data.draw(st.permutations(range(n))))
    pref = data.draw(st.sampled_from(["median", "min"]))
    options = {"preference": pref, "damping": 0.8, "convergence_iter": 30, "return_messages": True}
    with warnings.catch_warnings():
        warnings.simplefilter("ignore", AffinityPropagationWarning)
        plain = affinity_propagation(S, **options)
        permuted = affinity_propagation(S[np.ix_(order, order)], **options)
    # the message passing itself is order-free: the same exemplar candidates, iterations
    R, A = plain.messages
    R_p, A_p = permuted.messages
    assert np.allclose((np.diag(R) + np.diag(A))[order], np.diag(R_p) + np.diag(A_p))
    assert permuted.n_iter == plain.n_iter
    if refinement_has_a_tie(S, plain):
        return  # a true tie, broken by index order: either choice is right
    # permuted point j is original point order[j]: same partition, same exemplar points
    assert np.array_equal(relabel(permuted.labels), relabel(plain.labels[order]))
    assert sorted(order[permuted.exemplars].tolist()) == plain.exemplars.tolist()
    assert permuted.net_similarity == pytest.approx(plain.net_similarity, rel=1e-9)


def test_the_failing_tie_case_hypothesis_found_is_a_tie():
    """seed 685, 2 points per blob: a two-member cluster {2, 3} in the refinement; the plain
    and the permuted run pick different members, and the test above must see the tie."""
    S = blobs(685, n_per=2)
    result = affinity_propagation(
        S, preference="median", damping=0.8, convergence_iter=30, return_messages=True
    )
    assert refinement_has_a_tie(S, result)
    assert not refinement_has_a_tie(
        blobs(685, n_per=5),
        affinity_propagation(
            blobs(685, n_per=5),
            preference="median",
            damping=0.8,
            convergence_iter=30,
            return_messages=True,
        ),
    )


def test_preference_forms():
    S = blobs(1)
    off = S[~np.eye(len(S), dtype=bool)]
    assert np.all(resolve_preference(S, "median") == np.median(off))
    assert np.all(resolve_preference(S, "min") == off.min())
    assert np.all(resolve_preference(S, "-2.5") == -2.5)
    assert np.all(resolve_preference(S, -4) == -4.0)
    vector = np.linspace(-5, -1, len(S))
    assert np.array_equal(resolve_preference(S, vector), vector)
    with pytest.raises(ValueError, match="'median', 'min' or a number"):
        resolve_preference(S, "mean")
    with pytest.raises(ValueError, match="shape"):
        resolve_preference(S, np.zeros(3))


def test_lower_preference_means_fewer_clusters():
    S = blobs(2)
    counts = [affinity_propagation(S, preference=p).n_clusters for p in ("min", "median")]
    assert counts[0] <= counts[1]


def test_preference_range_bounds_give_one_and_n_clusters():
    S = blobs(3)
    p_min, p_max = preference_range(S)
    assert p_min < p_max < 0
    assert affinity_propagation(S, preference=2 * p_min).n_clusters == 1
    assert affinity_propagation(S, preference=p_max / 2).n_clusters == len(S)
    grid = preference_grid(S, 30)
    assert np.all(np.diff(grid) > 0) and grid[0] < p_min and grid[-1] > p_max


def test_deterministic_and_noise_only_on_request():
    S = blobs(4, n_per=10)
    first, second = affinity_propagation(S), affinity_propagation(S)
    assert np.array_equal(first.labels, second.labels) and first.n_iter == second.n_iter
    noisy = affinity_propagation(S, noise_seed=7)
    assert np.array_equal(relabel(noisy.labels), relabel(first.labels))


def test_non_convergence_is_reported():
    S = blobs(5, n_per=10)
    with pytest.warns(AffinityPropagationWarning, match="did not converge"):
        result = affinity_propagation(S, damping=0.5, max_iter=30, convergence_iter=50)
    assert not result.converged and result.n_iter == 30 and result.n_clusters > 0


def test_no_exemplar_gives_minus_one_labels():
    S = blobs(6)
    with pytest.warns(AffinityPropagationWarning, match="no exemplar"):
        result = affinity_propagation(S, max_iter=1, convergence_iter=1, damping=0.99)
    assert result.n_clusters == 0 and np.all(result.labels == -1) and not result.converged


def test_net_similarity_is_the_objective():
    S = blobs(7)
    result = affinity_propagation(S)
    pref = result.preference
    expected = (
        sum(
            S[i, result.exemplars[result.labels[i]]]
            for i in range(len(S))
            if i not in result.exemplars
        )
        + pref[result.exemplars].sum()
    )
    assert result.net_similarity == pytest.approx(expected)


@pytest.mark.parametrize(
    "kwargs, message",
    [({"damping": 0.3}, "damping"), ({"damping": 1.0}, "damping"), ({"max_iter": 0}, "max_iter")],
)
def test_bad_arguments(kwargs, message):
    with pytest.raises(ValueError, match=message):
        affinity_propagation(blobs(0), **kwargs)
    with pytest.raises(ValueError, match="square"):
        affinity_propagation(np.zeros((2, 3)))
    bad = blobs(0)
    bad[0, 1] = np.nan
    with pytest.raises(ValueError, match="NaN"):
        affinity_propagation(bad)


def test_stable_ranges_groups_consecutive_counts():
    prefs = np.array([-8.0, -4.0, -2.0, -1.0, -0.5])
    ranges = stable_ranges(prefs, np.array([1, 1, 2, 2, 5]))
    assert [(r["n_clusters"], r["n_points"]) for r in ranges] == [(1, 2), (2, 2), (5, 1)]
    assert ranges[1]["preference_low"] == -2.0 and ranges[1]["preference_high"] == -1.0
    assert ranges[1]["preference_mid"] == pytest.approx(-np.sqrt(2.0))


def lattice_similarity(seed: int) -> np.ndarray:
    """30 points on a half-unit lattice: exact ties make plain AP cycle at damping 0.5."""
    points = np.round(np.random.default_rng(seed).normal(size=(30, 2)) * 2) / 2
    return -np.sqrt(((points[:, None, :] - points[None, :, :]) ** 2).sum(-1))


def test_a_run_that_does_not_converge_is_retried_with_adaptive_damping():
    S, options = lattice_similarity(5), {"damping": 0.5, "max_iter": 300, "convergence_iter": 30}
    with pytest.warns(AffinityPropagationWarning, match="did not converge"):
        plain = affinity_propagation(S, **options)
    assert not plain.converged and plain.oscillated and not plain.retried
    retried = affinity_propagation(S, retry_adaptive=True, **options)
    adaptive = affinity_propagation(S, adaptive_damping=True, **options)
    assert retried.converged and retried.retried and retried.damping > 0.5
    assert np.array_equal(retried.labels, adaptive.labels)
    assert retried.n_iter == adaptive.n_iter


def test_a_retry_rule_decides_from_the_first_runs_answer():
    """``retry_adaptive`` as a callable: called with the unconverged first result; False keeps
    that result (reported, not retried), True retries as ``retry_adaptive=True`` does."""
    S, options = lattice_similarity(5), {"damping": 0.5, "max_iter": 300, "convergence_iter": 30}
    seen = []

    def never(first):
        seen.append(first)
        return False

    with pytest.warns(AffinityPropagationWarning, match="not retried"):
        kept = affinity_propagation(S, retry_adaptive=never, **options)
    with pytest.warns(AffinityPropagationWarning):
        plain = affinity_propagation(S, **options)
    assert len(seen) == 1 and not seen[0].converged
    assert not kept.converged and not kept.retried
    assert np.array_equal(kept.labels, plain.labels) and kept.n_iter == plain.n_iter
    retried = affinity_propagation(S, retry_adaptive=lambda first: True, **options)
    assert retried.retried and retried.converged
    assert np.array_equal(
        retried.labels, affinity_propagation(S, retry_adaptive=True, **options).labels
    )


def test_a_converged_run_is_not_retried():
    S = blobs(3)
    once = affinity_propagation(S, retry_adaptive=True)
    assert once.converged and not once.retried
    assert np.array_equal(once.labels, affinity_propagation(S).labels)


def test_when_the_retry_fails_too_the_first_run_is_kept_and_reported():
    S, options = lattice_similarity(5), {"damping": 0.5, "max_iter": 40, "convergence_iter": 30}
    with pytest.warns(AffinityPropagationWarning, match="nor with adaptive damping"):
        result = affinity_propagation(S, retry_adaptive=True, **options)
    with pytest.warns(AffinityPropagationWarning):
        plain = affinity_propagation(S, **options)
    assert result.retried and not result.converged
    assert np.array_equal(result.labels, plain.labels) and result.n_iter == plain.n_iter


def test_identical_points_are_one_group():
    S = np.full((6, 6), -0.0)
    result = affinity_propagation(S)  # the median preference ties every partition
    assert result.n_clusters == 1 and result.converged and result.labels.tolist() == [0] * 6
    assert affinity_propagation(S - 2.0, preference=-3.0).n_clusters == 1
    assert affinity_propagation(S - 2.0, preference=-1.0).n_clusters == 6  # above: all alone
    assert preference_grid(S - 2.0).tolist() == [-2.0]  # nothing to sweep


def test_all_alike_needs_more_than_one_distance_to_say_so():
    """Two segments have one distance, trivially equal to itself: no 'all alike' warning
    (issue 37) unless it is 0, two identical segments (issue 49); three equal distances are
    alike, one differing is not."""
    from motion.ap.engine import all_alike

    assert all_alike(np.array([[0.0, -14.1], [-14.1, 0.0]])) is None
    assert all_alike(np.array([[0.0, -0.0], [-0.0, 0.0]])) == 0.0
    three = -np.ones((3, 3)) + np.eye(3)
    assert all_alike(three) == -1.0
    three[0, 2] = three[2, 0] = -2.0
    assert all_alike(three) is None


def four_blobs_far_below(n=600):
    """Four blobs of n points (s = -d) and a preference 10,000 x their median similarity, at
    which dense AP makes every point an exemplar and holds it until it counts as converged
    (the state a size-scaled preference met at 10,008 blocks segments)."""
    rng = np.random.default_rng(0)
    centres = ((0, 0, 0), (3, 0, 0), (0, 3, 0), (0, 0, 3))
    X = np.concatenate([rng.normal(c, 0.3, (n // 4, 3)) for c in centres])
    S = negative_euclidean(X)
    return S, float(np.median(S[~np.eye(n, dtype=bool)])) * 1e4


def test_the_degenerate_state_is_abandoned_early_and_not_retried():
    S, preference = four_blobs_far_below()
    with warnings.catch_warnings():
        warnings.simplefilter("ignore", AffinityPropagationWarning)
        held = affinity_propagation(S, preference=preference)
    assert held.n_clusters == len(S) and held.converged  # the hazard: "converged", n groups
    with pytest.warns(AffinityPropagationWarning, match="abandoned after"):
        stopped = affinity_propagation(
            S, preference=preference, abandon_degenerate=True, retry_adaptive=True
        )
    assert stopped.abandoned and not stopped.converged and not stopped.retried
    assert stopped.n_iter < held.n_iter / 4
    assert 2 * stopped.n_clusters > len(S)


def three_blobs_at(seed: int, factor: float):
    """Three blobs of 15 points (s = -d) and a preference of ``factor`` x their median
    similarity."""
    rng = np.random.default_rng(seed)
    X = np.concatenate([rng.normal(c, 0.5, (15, 2)) for c in ((0, 0), (4, 0), (0, 4))])
    S = negative_euclidean(X)
    return S, float(np.median(S[~np.eye(len(S), dtype=bool)])) * factor


@settings(max_examples=15, deadline=None)
@given(seed=st.integers(0, 1000), factor=st.sampled_from([0.5, 1.0, 10.0, 100.0]))
def test_the_guard_changes_nothing_where_ap_does_not_go_degenerate(seed, factor):
    """At the preferences AP finds groups at (median x 0.5 .. 100), the same run with and
    without the guard; at a preference above a point's best similarity it is off."""
    S, preference = three_blobs_at(seed, factor)
    with warnings.catch_warnings():
        warnings.simplefilter("ignore", AffinityPropagationWarning)
        plain = affinity_propagation(S, preference=preference)
        guarded = affinity_propagation(S, preference=preference, abandon_degenerate=True)
        high = affinity_propagation(S, preference=0.0, abandon_degenerate=True)
    assert np.array_equal(guarded.labels, plain.labels) and not guarded.abandoned
    assert guarded.n_iter == plain.n_iter
    assert high.n_clusters == len(S) and not high.abandoned  # every point alone is right here


def test_a_degenerate_run_at_a_scaled_preference_starts_again_with_a_ramp():
    """Where dense AP at a preference scaled from a sample's holds every point an exemplar,
    affinity_propagation_for_size abandons it and starts again with the preference ramped from
    the sample's value: one group here, the best one-exemplar partition found directly."""
    S, preference = four_blobs_far_below()
    with warnings.catch_warnings():
        warnings.simplefilter("ignore", AffinityPropagationWarning)
        held = affinity_propagation(S, preference=preference)
    ramped = affinity_propagation_for_size(S, scale=1e4, preference=preference)
    assert held.n_clusters == len(S)
    assert ramped.restarted_after is not None and ramped.restarted_after < held.n_iter / 4
    assert ramped.converged and not ramped.abandoned
    assert ramped.n_iter >= RAMP_ITERATIONS + APSettings.convergence_iter
    np.testing.assert_allclose(ramped.preference, preference)  # the scaled value, not the start
    off = S.copy()
    np.fill_diagonal(off, 0.0)
    best_single = (off.sum(axis=0) + preference).max()  # one exemplar, chosen by brute force
    assert ramped.n_clusters == 1
    assert ramped.net_similarity == pytest.approx(best_single)
    assert ramped.net_similarity > held.net_similarity


@settings(max_examples=15, deadline=None)
@given(
    seed=st.integers(0, 1000),
    factor=st.sampled_from([0.5, 1.0, 10.0]),
    scale=st.sampled_from([1.0, 2.0, 20.0]),
)
def test_a_run_that_does_not_go_degenerate_is_the_plain_run(seed, factor, scale):
    """At scale 1, or where the guard does not stop it, affinity_propagation_for_size is
    affinity_propagation itself, iteration for iteration, with no restart."""
    S, preference = three_blobs_at(seed, factor)
    with warnings.catch_warnings():
        warnings.simplefilter("ignore", AffinityPropagationWarning)
        plain = affinity_propagation(S, preference=preference)
        sized = affinity_propagation_for_size(S, scale=scale, preference=preference)
    assert np.array_equal(sized.labels, plain.labels)
    assert np.array_equal(sized.exemplars, plain.exemplars)
    assert sized.n_iter == plain.n_iter and sized.restarted_after is None


def test_the_ramp_counts_convergence_from_its_end_and_skips_warm_starts():
    rng = np.random.default_rng(3)
    X = np.concatenate([rng.normal(c, 0.4, (20, 2)) for c in ((0, 0), (5, 0), (0, 5))])
    S = negative_euclidean(X)
    preference = float(np.median(S[~np.eye(len(S), dtype=bool)])) * 5
    ramped = affinity_propagation(S, preference=preference, ramp_scale=5.0)
    assert ramped.converged and ramped.n_iter >= RAMP_ITERATIONS + APSettings.convergence_iter
    np.testing.assert_allclose(ramped.preference, preference)
    plain = affinity_propagation(S, preference=preference, return_messages=True)
    warm = {"preference": preference, "init_messages": plain.messages}
    # from given messages the ramp is off: the same run as without ramp_scale
    with_ramp = affinity_propagation(S, ramp_scale=5.0, **warm)
    without = affinity_propagation(S, **warm)
    assert np.array_equal(with_ramp.labels, without.labels)
    assert with_ramp.n_iter == without.n_iter
    with pytest.raises(ValueError, match="ramp_scale"):
        affinity_propagation(S, preference=preference, ramp_scale=0.5)
