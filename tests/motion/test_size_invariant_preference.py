"""The size-invariant preference: the model's label-free rule on a seeded sample, scaled by
n / m, gives as many groups on many segments as on few; the unscaled value does not."""

import numpy as np
import pytest

from motion.ap.engine import affinity_propagation
from motion.ap.preference import resolve_preference
from motion.ap.sweep import numeric_preference, preference_for_size
from motion.similarity.matrices import research_sample


def four_groups(per_group: int, seed: int = 0) -> tuple[np.ndarray, np.ndarray]:
    """S = -d^2 of points around four centres in the plane, and the true groups."""
    rng = np.random.default_rng(seed)
    centres = np.array([[0, 0], [6, 0], [0, 6], [6, 6]], dtype=float)
    truth = np.repeat(np.arange(4), per_group)
    points = centres[truth] + rng.normal(scale=1.0, size=(len(truth), 2))
    return -((points[:, None] - points[None]) ** 2).sum(axis=2), truth


def whole(S):
    return lambda indices: S if indices is None else S[np.ix_(indices, indices)]


def test_at_most_the_sample_size_nothing_changes():
    S, _ = four_groups(20)
    for mode in ("median", "min", -3.5):
        sized = preference_for_size(len(S), whole(S), mode, sample_size=80)
        assert (sized.value, sized.sample, sized.scale) == (mode, None, 1.0)
    silhouette = preference_for_size(len(S), whole(S), "silhouette", sample_size=80)
    assert silhouette.value == numeric_preference(S, "silhouette")[0]
    assert preference_for_size(len(S), whole(S), "merged", sample_size=80).value == "median"


def test_above_it_the_rule_of_the_sample_is_scaled_by_n_over_m():
    S, _ = four_groups(100)
    sized = preference_for_size(len(S), whole(S), "median", sample_size=50, seed=3)
    sample = research_sample(len(S), 50, 3)
    assert np.array_equal(sized.sample, sample) and sized.scale == pytest.approx(400 / 50)
    block = S[np.ix_(sample, sample)]
    assert sized.value == pytest.approx(float(resolve_preference(block, "median")[0]) * 8)
    assert "seeded sample of 50 of 400 segments" in sized.describe("median")


@pytest.mark.parametrize("mode", ["median", "silhouette"])
def test_the_scaled_preference_keeps_the_groups_of_the_sample_as_n_grows(mode):
    """Four groups of 150 points: at the sample's own preference, unscaled, AP splits the
    groups (each exemplar costs the same while splits gain with the members); scaled by n / m
    it finds the sample's four."""
    S, truth = four_groups(150)
    sample_size = 80
    sized = preference_for_size(len(S), whole(S), mode, sample_size=sample_size)
    scaled = affinity_propagation(S, preference=sized.value, damping=0.9)
    unscaled = affinity_propagation(S, preference=sized.value / sized.scale, damping=0.9)
    sample = sized.sample
    on_sample = affinity_propagation(
        S[np.ix_(sample, sample)], preference=sized.value / sized.scale, damping=0.9
    )
    assert scaled.n_clusters == on_sample.n_clusters
    assert unscaled.n_clusters > scaled.n_clusters
    assert len(np.unique(scaled.labels[truth == 0])) <= 2  # a true group is not shattered
