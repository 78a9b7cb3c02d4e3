"""The segment map: classical MDS of a similarity read as negative squared distances."""

import numpy as np
from hypothesis import given, settings
from hypothesis import strategies as st
from scipy.spatial.distance import pdist

from motion.research.segment_map import map_indices, segment_map


def negative_squared_distances(points):
    return -((points[:, None, :] - points[None, :, :]) ** 2).sum(axis=2)


def test_points_in_a_plane_come_back_with_their_distances():
    rng = np.random.default_rng(1)
    points = rng.normal(size=(80, 2)) * [5.0, 1.0]
    found = segment_map(negative_squared_distances(points))
    assert not found.sampled and found.explained > 0.999
    np.testing.assert_allclose(pdist(found.coords), pdist(points), rtol=1e-6, atol=1e-8)


def test_the_two_widest_directions_of_higher_dimensional_points_are_kept():
    """Points spread mostly along two axes of five: the map's distances are those of the
    points' projection on those two (principal) axes, as PCA would give them."""
    rng = np.random.default_rng(2)
    points = rng.normal(size=(120, 5)) * [10.0, 6.0, 0.1, 0.1, 0.1]
    found = segment_map(negative_squared_distances(points))
    centred = points - points.mean(axis=0)
    _, _, axes = np.linalg.svd(centred, full_matrices=False)
    projected = centred @ axes[:2].T
    np.testing.assert_allclose(pdist(found.coords), pdist(projected), rtol=1e-6, atol=1e-6)
    assert 0.99 < found.explained <= 1.0


def test_above_the_limit_a_seeded_sample_holds_every_exemplar():
    exemplars = [3, 999, 1500]
    chosen = map_indices(2000, exemplars, at_most=300, seed=0)
    assert len(chosen) == 300 and set(exemplars) <= set(chosen.tolist())
    assert np.array_equal(chosen, np.sort(chosen))
    assert np.array_equal(chosen, map_indices(2000, exemplars, at_most=300, seed=0))
    assert np.array_equal(map_indices(50, exemplars, at_most=300), np.arange(50))


@settings(max_examples=25, deadline=None)
@given(st.integers(min_value=4, max_value=30), st.integers(min_value=0, max_value=10_000))
def test_permuting_the_segments_permutes_the_map(n, seed):
    """The map's distances between two segments do not depend on the segments' order."""
    rng = np.random.default_rng(seed)
    points = rng.normal(size=(n, 2))
    order = rng.permutation(n)
    S = negative_squared_distances(points)
    first = segment_map(S).coords
    permuted = segment_map(S[np.ix_(order, order)]).coords
    np.testing.assert_allclose(pdist(permuted), pdist(first[order]), rtol=1e-6, atol=1e-8)
