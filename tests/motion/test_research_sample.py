"""The research assets' sample at scale: a seeded uniform sample of the segments, and every
similarity and model value restricted to it consistently."""

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from motion.data.segmentation import Segmentation, segment_dataset, settings_for
from motion.models import models_at
from motion.models.fused import Fusion, normalised
from motion.settings import FusedSettings
from motion.similarity.matrices import Similarity, negative_euclidean, research_sample


@given(n=st.integers(1, 400), at_most=st.integers(2, 400), seed=st.integers(0, 2**31))
def test_the_sample_is_all_below_the_size_and_else_a_fixed_seeded_sorted_draw(n, at_most, seed):
    sample = research_sample(n, at_most, seed)
    if n <= at_most:
        assert sample is None
        return
    assert len(sample) == at_most == len(np.unique(sample))
    assert np.all(np.diff(sample) > 0) and 0 <= sample[0] and sample[-1] < n
    assert np.array_equal(sample, research_sample(n, at_most, seed))  # the same draw again


def test_other_seeds_draw_other_samples():
    draws = {tuple(research_sample(1000, 50, seed)) for seed in range(5)}
    assert len(draws) == 5


def _similarity(blocks):
    segmentation = settings_for(blocks)
    segments = Segmentation(tuple(segment_dataset(blocks, segmentation)), segmentation)
    features = np.stack([s.values[:10].ravel() for s in segments])
    matrix = negative_euclidean(features)
    unscaled = -matrix * 2.0
    return Similarity(
        "dmp", matrix, segments, features, blocks.channels, unscaled_distances=unscaled
    )


@settings(max_examples=30, deadline=None)
@given(data=st.data())
def test_a_subset_restricts_every_array_alike_and_composes(blocks, data):
    similarity = _similarity(blocks)
    n = len(similarity)
    first = np.array(
        data.draw(st.lists(st.integers(0, n - 1), min_size=2, max_size=n, unique=True))
    )
    second = np.array(
        data.draw(
            st.lists(st.integers(0, len(first) - 1), min_size=1, max_size=len(first), unique=True)
        )
    )
    part = similarity.subset(first)
    assert np.array_equal(part.matrix, similarity.matrix[np.ix_(first, first)])
    assert np.array_equal(part.features, similarity.features[first])
    assert np.array_equal(
        part.unscaled_distances, similarity.unscaled_distances[np.ix_(first, first)]
    )
    assert part.segment_ids == [similarity.segment_ids[i] for i in first]
    assert isinstance(part.segments, Segmentation)
    assert part.segments.settings == similarity.segments.settings
    # a subset of a subset is the subset of the composed indices
    assert np.array_equal(part.subset(second).matrix, similarity.subset(first[second]).matrix)
    # the per-segment models follow the same indices
    assert models_at(list(similarity.segment_ids), first) == part.segment_ids


def test_a_fusion_subset_normalises_the_samples_raw_distances():
    rng = np.random.default_rng(3)
    raw = []
    for _ in range(2):
        points = rng.normal(size=(30, 2))
        raw.append(-negative_euclidean(points))
    fusion = Fusion(("a", "b"), tuple(raw), FusedSettings("median"))
    indices = np.array([0, 4, 7, 11, 20, 29])
    part = fusion.subset(indices)
    assert len(part) == len(indices)
    for whole, mine in zip(raw, part.distances, strict=True):
        expected = normalised(whole[np.ix_(indices, indices)], "median")
        np.testing.assert_array_equal(mine, expected)


def test_models_without_a_subset_are_refused_by_type():
    from motion.models.trajectory.record import Trajectories
    from motion.settings import TrajectorySettings

    trajectories = Trajectories(np.zeros((4, 6)), TrajectorySettings())
    with pytest.raises(TypeError, match="Trajectories has no subset"):
        models_at(trajectories, [0, 2])
    assert models_at(("a", "b", "c"), np.array([2, 0])) == ["c", "a"]
