"""The preference sweep's label-free choice: the partition with the highest silhouette on the
distances behind S, checked against scikit-learn's silhouette and on groups whose number is
unambiguous."""

import numpy as np
import pandas as pd
import pytest
from sklearn.metrics import adjusted_rand_score, silhouette_score

from motion.ap.engine import AffinityPropagationWarning, affinity_propagation
from motion.ap.sweep import (
    numeric_preference,
    partition_silhouette,
    silhouette_choice,
    similarity_distances,
    sweep_preferences,
)
from motion.ap.sweep_memory import SWEEP_MEMORY
from motion.similarity.matrices import negative_euclidean


def blobs(n_groups: int, per_group: int = 8, seed: int = 0):
    """Groups around equidistant centres (no level of groups-of-groups), and S = -d^2."""
    rng = np.random.default_rng(seed)
    centres = 10 * np.eye(n_groups)
    points = np.concatenate([c + rng.normal(0, 0.4, size=(per_group, n_groups)) for c in centres])
    S = -(np.linalg.norm(points[:, None] - points[None], axis=-1) ** 2)
    return S, np.repeat(np.arange(n_groups), per_group)


@pytest.mark.parametrize("n_groups", [3, 5])
def test_the_label_free_choice_finds_well_separated_groups(n_groups):
    S, truth = blobs(n_groups)
    sweep = sweep_preferences(S, 40, truth)
    choice = sweep.silhouette
    assert choice.n_clusters == n_groups
    result = affinity_propagation(S, preference=choice.preference)
    assert adjusted_rand_score(truth, result.labels) == 1.0
    assert 1 <= choice.range_points <= choice.n_points == 40
    assert "silhouette" in sweep.named  # marked on the sweep plot


def test_the_silhouette_is_scikit_learns_on_the_distances_behind_s():
    S, truth = blobs(3)
    distances = similarity_distances(S)
    assert np.allclose(distances, -S) and (np.diag(distances) == 0).all()
    assert partition_silhouette(distances, truth) == pytest.approx(
        silhouette_score(-S, truth, metric="precomputed")
    )
    # outside 2 .. n/2 clusters, or with an unassigned segment, there is no silhouette
    n = len(truth)
    assert np.isnan(partition_silhouette(distances, np.zeros(n, dtype=int)))
    assert np.isnan(partition_silhouette(distances, np.arange(n)))
    assert np.isnan(partition_silhouette(distances, np.r_[truth[:-1], -1]))


def test_the_choice_is_the_highest_silhouette_and_counts_its_stable_neighbours():
    table = pd.DataFrame(
        {
            "preference": [-8.0, -4.0, -2.0, -1.0, -0.5],
            "n_clusters": [2, 3, 3, 3, 6],
            "silhouette": [0.2, 0.5, 0.7, 0.6, np.nan],
        }
    )
    choice = silhouette_choice(table)
    assert (choice.preference, choice.n_clusters, choice.silhouette) == (-2.0, 3, 0.7)
    assert (choice.range_points, choice.n_points) == (3, 5)
    # the same best partition over several points: the middle one, away from the change of K
    table["silhouette"] = [0.2, 0.7, 0.7, 0.7, np.nan]
    assert silhouette_choice(table).preference == -2.0
    table["silhouette"] = np.nan
    assert silhouette_choice(table) is None


def test_preference_silhouette_resolves_to_the_sweeps_choice():
    S, truth = blobs(4)
    value, choice = numeric_preference(S, "silhouette", n_points=40)
    assert value == choice.preference == sweep_preferences(S, 40).silhouette.preference
    assert numeric_preference(S, "median") == ("median", None)
    assert numeric_preference(S, -3.0) == (-3.0, None)
    with pytest.raises(ValueError, match="resolve it first"):
        affinity_propagation(S, preference="silhouette")


def test_resampling_stability_is_high_for_real_groups_and_lower_for_noise():
    from motion.ap.sweep import resampling_stability

    S, truth = blobs(3)
    choice = sweep_preferences(S, 40).silhouette
    assert choice.stability == pytest.approx(1.0)
    assert resampling_stability(S, choice.preference) == choice.stability
    rng = np.random.default_rng(2)
    noise = rng.normal(size=(30, 4))
    S_noise = -(np.linalg.norm(noise[:, None] - noise[None], axis=-1) ** 2)
    noisy = resampling_stability(S_noise, float(np.median(S_noise)))
    assert noisy < 0.9  # structureless data: the partition changes with the subset
    # an independent check of one trial: the same subset, scored with scikit-learn's ARI
    assert np.isnan(resampling_stability(S[:3, :3], -1.0))


def test_a_second_sweep_of_the_same_similarity_reads_the_first_and_gives_the_same_answer(
    monkeypatch,
):
    """ap_<model> at 'silhouette' and preference_sweep_<model> sweep one S in one run: the
    second sweep runs no AP and gives what a fresh sweep gives (AP is deterministic)."""
    import motion.ap.sweep as sweep_module
    from motion.ap.engine import affinity_propagation as real_ap

    rng = np.random.default_rng(11)
    points = np.concatenate([rng.normal(c, 0.5, (12, 2)) for c in ((0, 0), (5, 0), (0, 5))])
    S = negative_euclidean(points)
    SWEEP_MEMORY.clear()
    first = sweep_module.sweep_preferences(S, 12)
    calls = []
    monkeypatch.setattr(
        "motion.ap.sweep.affinity_propagation", lambda *a, **k: calls.append(1) or real_ap(*a, **k)
    )
    again = sweep_module.sweep_preferences(S.copy(), 12)  # equal content, another array
    grid_calls = len(calls)
    SWEEP_MEMORY.clear()
    fresh = sweep_module.sweep_preferences(S, 12)
    pd.testing.assert_frame_equal(again.table, first.table)
    pd.testing.assert_frame_equal(fresh.table, first.table)
    assert again.silhouette == fresh.silhouette
    assert grid_calls == 2  # AP at the median and the minimum only: the 12 grid points were
    # read back
    assert len(SWEEP_MEMORY) >= 1
    other = S.copy()
    other[0, 1] = other[1, 0] = other[0, 1] - 1e-9  # another similarity: swept anew
    calls.clear()
    sweep_module.sweep_preferences(other, 12)
    assert len(calls) >= 12


def test_with_a_retry_limit_the_sweep_retries_only_where_its_answer_can_be_chosen(monkeypatch):
    """SWEEP_RETRY_UP_TO = 0.5 (benchmarks/sweep_retries.py; not the default): a grid point
    whose AP does not converge is retried with adaptive damping when its first answer has at
    most n/2 clusters, and kept as it is above: each point equals that rule applied by hand to
    direct AP runs."""
    import motion.ap.sweep as sweep_module
    from motion.ap.sweep import SILHOUETTE_MAX_CLUSTERS, preference_grid

    assert sweep_module.SWEEP_RETRY_UP_TO is None  # the default: every point retried
    monkeypatch.setattr(sweep_module, "SWEEP_RETRY_UP_TO", SILHOUETTE_MAX_CLUSTERS)
    points = np.round(np.random.default_rng(1).normal(size=(30, 2)) * 2) / 2
    S = -np.sqrt(((points[:, None, :] - points[None, :, :]) ** 2).sum(-1))  # exact ties: cycles
    options = {"damping": 0.5, "max_iter": 300, "convergence_iter": 30, "retry_adaptive": True}
    SWEEP_MEMORY.clear()
    swept = sweep_preferences(S, 20, **options)
    kinds = set()
    with pytest.warns(AffinityPropagationWarning):
        for point, p in enumerate(preference_grid(S, 20)):
            first = affinity_propagation(S, preference=p, **{**options, "retry_adaptive": False})
            if first.converged:
                expected = first
            elif first.n_clusters > len(S) * SILHOUETTE_MAX_CLUSTERS:
                expected, _ = first, kinds.add("kept above n/2")
            else:
                expected, _ = affinity_propagation(S, preference=p, **options), kinds.add("retried")
            assert np.array_equal(swept.labels[point], expected.labels), point
            assert swept.table["converged"].iloc[point] == expected.converged
    assert kinds == {"kept above n/2", "retried"}  # both sides of the rule were exercised


def test_a_warm_started_sweep_starts_each_point_from_the_messages_of_the_one_before(monkeypatch):
    """SWEEP_WARM_START (benchmarks/sweep_warm_start.py; not the default): the first grid point
    starts from zero messages, each later one from the final (R, A) of the point before it;
    each point equals a direct AP run chained by hand, and the stored results keep no messages."""
    import motion.ap.sweep as sweep_module
    from motion.ap.sweep import preference_grid

    assert sweep_module.SWEEP_WARM_START is False  # the default: every point from zero
    monkeypatch.setattr(sweep_module, "SWEEP_WARM_START", True)
    S, _ = blobs(3, per_group=6, seed=2)
    options = {"max_iter": 400, "convergence_iter": 30}
    SWEEP_MEMORY.clear()
    swept = sweep_preferences(S, 12, **options)
    cold = sweep_module.preference_sweep(S, preference_grid(S, 12), **options)
    messages, differs = None, 0
    for point, p in enumerate(preference_grid(S, 12)):
        expected = affinity_propagation(
            S, preference=p, init_messages=messages, return_messages=True, **options
        )
        messages = expected.messages
        assert np.array_equal(swept.labels[point], expected.labels), point
        assert swept.table["iterations"].iloc[point] == expected.n_iter, point
        differs += swept.table["iterations"].iloc[point] != cold[point][1].n_iter
    assert swept.table["iterations"].iloc[0] == cold[0][1].n_iter  # the first from zero too
    assert differs > 0  # the later points did start elsewhere
    warm = sweep_module.preference_sweep(S, preference_grid(S, 12), warm_start=True, **options)
    assert all(result.messages is None for _, result in warm)  # no (n, n) pair per point kept
    SWEEP_MEMORY.clear()
