"""The AP policy (motion.ap.policy.cluster), case by case: leveraged AP over the memory budget
or on candidate pairs (no level there); dense AP at a size-scaled preference that fails (does
not converge, or makes every segment an exemplar) replaced by leveraged AP at the same
preference value, with a warning that says so; a dense AP that converges, or one at a
preference the user gave, kept; a degenerate dense AP restarted with a ramp first; warm starts
taken and saved with the settings AP ran with."""

from dataclasses import replace

import numpy as np
import pytest

from motion.ap import policy
from motion.ap.engine import APResult
from motion.ap.preference import Preference
from motion.settings import PREFERENCE_SAMPLE, APSettings
from motion.similarity.matrices import Similarity
from motion.similarity.memory import dense_bytes


class Log:
    def __init__(self):
        self.lines = []

    def __call__(self, level, line):
        self.lines.append((level, line))

    def of(self, level):
        return [line for kind, line in self.lines if kind == level]


@pytest.fixture(scope="module")
def three_groups():
    """Three well-apart groups of more than PREFERENCE_SAMPLE segments in all (s = -d^2)."""
    n_per = PREFERENCE_SAMPLE // 3 + 40
    rng = np.random.default_rng(5)
    points = np.concatenate([rng.normal(c, 0.3, (n_per, 2)) for c in ((0, 0), (6, 0), (0, 6))])
    S = -((points[:, None] - points[None]) ** 2).sum(-1)
    np.fill_diagonal(S, 0.0)
    return Similarity("toy", S, (), None, ())


def every_segment_alone(converged):
    """A dense AP that leaves every segment its own exemplar (converged or not)."""

    def fake(S, *, scale=1.0, **options):
        n = len(S)
        preference = np.full(n, options["preference"])
        return APResult(np.arange(n), np.arange(n), 1000, converged, 0.0, preference)

    return fake


def cluster(similarity, ap=None, **options):
    log = Log()
    outcome = policy.cluster(similarity, ap or APSettings(), step="ap_toy", log=log, **options)
    return outcome, log


@pytest.mark.parametrize("converged", [False, True])
def test_a_failed_dense_ap_at_a_scaled_preference_becomes_leveraged(
    three_groups, monkeypatch, converged
):
    monkeypatch.setattr(policy, "affinity_propagation_for_size", every_segment_alone(converged))
    outcome, log = cluster(three_groups)
    assert outcome.engine == "leveraged"
    assert len(np.unique(outcome.result.labels)) == 3
    state = "made every segment an exemplar" if converged else "did not converge"
    assert any(
        "dense AP at the size-scaled preference" in w and state in w for w in log.of("warning")
    )
    assert any(f"dense AP {state}: leveraged AP instead" in line for _, line in log.lines)


def test_a_dense_ap_that_converges_is_kept(three_groups):
    outcome, _ = cluster(three_groups)
    assert outcome.engine == "dense" and outcome.result.converged
    assert len(np.unique(outcome.result.labels)) == 3
    assert outcome.preference.scale == pytest.approx(len(three_groups) / PREFERENCE_SAMPLE)
    assert outcome.preference.value == outcome.result.preference[0]


def test_a_given_preference_is_not_second_guessed(three_groups, monkeypatch):
    monkeypatch.setattr(policy, "affinity_propagation_for_size", every_segment_alone(False))
    outcome, _ = cluster(three_groups, replace(APSettings(), preference=-5.0))
    assert outcome.engine == "dense" and outcome.result.converged is False
    assert outcome.preference.mode == "given"


def test_the_fallback_takes_the_preference_chosen_for_dense_ap(three_groups, monkeypatch):
    """Leveraged AP after a failed dense AP runs at the value dense AP had: the sample's
    label-free rule is not run a second time (a silhouette sweep: about a minute at 10,008)."""
    monkeypatch.setattr(policy, "affinity_propagation_for_size", every_segment_alone(False))
    chosen = []
    from motion.ap import sweep

    sized = sweep.preference_for_size

    def counted(*args, **kwargs):
        chosen.append(sized(*args, **kwargs))
        return chosen[-1]

    monkeypatch.setattr(sweep, "preference_for_size", counted)
    outcome, _ = cluster(three_groups)
    assert outcome.engine == "leveraged"
    assert len(chosen) == 1
    assert outcome.preference.value == pytest.approx(float(chosen[0].value))
    assert outcome.preference.mode == "median"  # the mode, not "given"


def test_the_fallback_of_merged_says_it_runs_unmerged(three_groups, monkeypatch):
    """'merged' needs every pair, which leveraged AP does not hold: after a failed dense AP the
    fallback runs at the median, unmerged, and says so (it is not handed a bare number)."""
    monkeypatch.setattr(policy, "affinity_propagation_for_size", every_segment_alone(False))
    outcome, log = cluster(three_groups, replace(APSettings(), preference="merged"))
    assert outcome.engine == "leveraged"
    assert outcome.preference.mode == "merged"
    assert any("AP at the median, unmerged" in w for w in log.of("warning"))


def test_a_degenerate_dense_ap_starts_again_with_a_ramp_before_any_fallback(monkeypatch):
    """Dense AP whose size-scaled preference holds every segment an exemplar is abandoned and
    run again with the preference ramped from the sample's value (not leveraged AP): dense,
    converged, one group at this far-below preference, and the log says so."""
    from motion.ap import sweep
    from tests.motion.test_affinity import four_blobs_far_below

    S, preference = four_blobs_far_below()
    scale = 1e4  # the preference as if chosen on a sample (the median) and scaled up
    sized = sweep.SizedPreference(preference, None, np.arange(len(S) // 2), scale)
    monkeypatch.setattr(sweep, "preference_for_size", lambda *a, **k: sized)
    outcome, log = cluster(Similarity("toy", S, (), None, ()))
    assert outcome.engine == "dense" and outcome.result.restarted_after is not None
    assert outcome.result.converged and len(np.unique(outcome.result.labels)) == 1
    assert any(
        "went degenerate" in line and f"ramped from the sample's {preference / scale:.4g}" in line
        for _, line in log.lines
    )


def test_over_the_memory_budget_ap_runs_leveraged_and_refuses_a_level(three_groups):
    """Dense AP's four n x n arrays over the budget: leveraged AP, the same three groups; a
    level (which needs a sweep of the dense similarity) is refused in one line."""
    n = len(three_groups)
    budget = dense_bytes(n, 2.0)  # the similarity's room, not dense AP's
    outcome, log = cluster(three_groups, budget=budget)
    assert outcome.engine == "leveraged"
    assert len(np.unique(outcome.result.labels)) == 3
    assert any("leveraged AP" in line for _, line in log.lines)
    with pytest.raises(policy.APPolicyError, match="level 3 needs the dense similarity"):
        cluster(three_groups, budget=budget, level=3)


def test_a_level_gives_that_many_clusters_and_one_out_of_range_is_refused():
    rng = np.random.default_rng(1)
    points = np.concatenate([rng.normal(c, 0.2, (10, 2)) for c in ((0, 0), (5, 0), (0, 5))])
    S = -((points[:, None] - points[None]) ** 2).sum(-1)
    np.fill_diagonal(S, 0.0)
    similarity = Similarity("toy", S, (), None, ())
    outcome, log = cluster(similarity, level=3)
    assert outcome.result.n_clusters == 3 and outcome.preference.mode == "level"
    assert any(line.startswith("level 3: preference") for _, line in log.lines)
    with pytest.raises(policy.APPolicyError, match="level 31: the data set has 30 segments"):
        cluster(similarity, level=31)


def test_warm_starts_are_taken_and_saved_with_the_settings_ap_ran_with(three_groups):
    class Saved:
        def __init__(self):
            self.saved = None
            self.asked = []

        def warm_start(self, S, settings):
            self.asked.append(settings)
            return None if self.saved is None else (self.saved[1], len(S))

        def save(self, S, settings, messages, converged):
            self.saved = (settings, messages)

    store = Saved()
    first, _ = cluster(three_groups, warm_starts=store)
    assert first.warm_carried is None and store.saved is not None
    assert store.saved[0] == store.asked[0] == first.ap.params()
    again, log = cluster(three_groups, warm_starts=store)
    assert again.warm_carried == len(three_groups)
    assert np.array_equal(again.result.labels, first.result.labels)
    assert again.result.n_iter < first.result.n_iter  # it started from the converged messages
    assert any("warm start from the last run's messages" in line for _, line in log.lines)


@pytest.mark.parametrize(
    ("setting", "mode", "engine", "label_free"),
    [
        ("median", "median", "median", True),
        ("min", "min", "min", True),
        ("merged", "merged", "median", True),  # AP starts at the median, merging follows
        ("silhouette", "silhouette", "silhouette", True),
        (-0.73, "given", -0.73, False),
    ],
)
def test_a_preference_setting_names_its_mode_and_what_the_engine_starts_from(
    setting, mode, engine, label_free
):
    preference = Preference.of(APSettings(preference=setting).preference)
    assert preference.mode == mode
    assert preference.engine_preference == engine
    assert preference.label_free is label_free
    assert preference.merges is (mode == "merged")
    assert preference.from_sweep is (mode == "silhouette")
    with pytest.raises(ValueError, match="not one of"):
        Preference.of("mean")
