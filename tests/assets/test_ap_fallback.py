"""ap_<model>'s dense AP at a size-scaled preference that fails (does not converge, or makes
every segment an exemplar) is replaced by leveraged AP at the same preference value, with a
warning that says so; a dense AP that converges, or one at a preference the user gave, is
kept."""

import numpy as np
import pytest

from assets_defs import clustering
from assets_defs.config import APConfig
from motion.ap.engine import APResult
from motion.settings import PREFERENCE_SAMPLE
from motion.similarity.matrices import Similarity


class Log:
    def __init__(self):
        self.lines = []

    def info(self, text):
        self.lines.append(("info", text))

    def warning(self, text):
        self.lines.append(("warning", text))


class Context:
    partition_key = "toy"

    def __init__(self):
        self.log = Log()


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
    def fake(store, asset, partition, settings, ids, S, options, incremental, scale=1.0):
        n = len(S)
        preference = np.full(n, options["preference"])
        return APResult(np.arange(n), np.arange(n), 1000, converged, 0.0, preference), None

    return fake


@pytest.mark.parametrize("converged", [False, True])
def test_a_failed_dense_ap_at_a_scaled_preference_becomes_leveraged(
    three_groups, monkeypatch, converged
):
    monkeypatch.setattr(clustering, "_ap_with_saved_messages", every_segment_alone(converged))
    context = Context()
    outcome = clustering.run_ap(context, APConfig(), clustering.Inputs(three_groups, None))
    assert outcome.params["ap_engine"] == "leveraged"
    assert len(np.unique(outcome.labels)) == 3
    warnings = [text for level, text in context.log.lines if level == "warning"]
    state = "made every segment an exemplar" if converged else "did not converge"
    assert any("dense AP at the size-scaled preference" in w and state in w for w in warnings)
    assert any(f"dense AP {state}: leveraged AP instead" in t for _, t in context.log.lines)


def test_a_dense_ap_that_converges_is_kept(three_groups):
    context = Context()
    outcome = clustering.run_ap(context, APConfig(), clustering.Inputs(three_groups, None))
    assert outcome.params["ap_engine"] == "dense" and outcome.converged
    assert len(np.unique(outcome.labels)) == 3


def test_a_given_preference_is_not_second_guessed(three_groups, monkeypatch):
    monkeypatch.setattr(clustering, "_ap_with_saved_messages", every_segment_alone(False))
    outcome = clustering.run_ap(
        Context(), APConfig(preference="-5.0"), clustering.Inputs(three_groups, None)
    )
    assert outcome.params["ap_engine"] == "dense" and outcome.converged is False


def test_the_fallback_takes_the_preference_chosen_for_dense_ap(three_groups, monkeypatch):
    """Leveraged AP after a failed dense AP runs at the value dense AP had: the sample's
    label-free rule is not run a second time (a silhouette sweep: about a minute at 10,008)."""
    monkeypatch.setattr(clustering, "_ap_with_saved_messages", every_segment_alone(False))
    chosen = []
    sized = clustering.preference_for_size

    def counted(*args, **kwargs):
        chosen.append(sized(*args, **kwargs))
        return chosen[-1]

    monkeypatch.setattr(clustering, "preference_for_size", counted)
    monkeypatch.setattr("motion.ap.sweep.preference_for_size", counted)
    outcome = clustering.run_ap(Context(), APConfig(), clustering.Inputs(three_groups, None))
    assert outcome.params["ap_engine"] == "leveraged"
    assert len(chosen) == 1
    assert outcome.params["preference_value"] == pytest.approx(float(chosen[0].value))
    assert outcome.params["preference_mode"] == "median"  # the mode, not "given"


def test_the_fallback_of_merged_says_it_runs_unmerged(three_groups, monkeypatch):
    """'merged' needs every pair, which leveraged AP does not hold: after a failed dense AP the
    fallback runs at the median, unmerged, and says so (it is not handed a bare number)."""
    monkeypatch.setattr(clustering, "_ap_with_saved_messages", every_segment_alone(False))
    context = Context()
    outcome = clustering.run_ap(
        context, APConfig(preference="merged"), clustering.Inputs(three_groups, None)
    )
    assert outcome.params["ap_engine"] == "leveraged"
    assert outcome.params["preference_mode"] == "merged"
    warnings = [text for level, text in context.log.lines if level == "warning"]
    assert any("AP at the median, unmerged" in w for w in warnings)


def test_a_degenerate_dense_ap_starts_again_with_a_ramp_before_any_fallback(monkeypatch):
    """Dense AP whose size-scaled preference holds every segment an exemplar is abandoned and
    run again with the preference ramped from the sample's value (not leveraged AP): dense,
    converged, one group at this far-below preference, and the log and params say so."""
    from motion.ap.sweep import SizedPreference
    from tests.motion.test_affinity import four_blobs_far_below

    S, preference = four_blobs_far_below()
    scale = 1e4  # the preference as if chosen on a sample (the median) and scaled up
    sized = SizedPreference(preference, None, np.arange(len(S) // 2), scale)
    monkeypatch.setattr(clustering, "preference_for_size", lambda *a, **k: sized)
    context = Context()
    similarity = Similarity("toy", S, (), None, ())
    outcome = clustering.run_ap(context, APConfig(), clustering.Inputs(similarity, None))
    assert outcome.params["ap_engine"] == "dense" and outcome.params["ramped_restart"]
    assert outcome.converged and len(np.unique(outcome.labels)) == 1
    assert any(
        "went degenerate" in text and f"ramped from the sample's {preference / scale:.4g}" in text
        for _, text in context.log.lines
    )
