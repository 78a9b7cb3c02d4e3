"""The motion-model registry: each model's fit and similarity, checked against direct
implementations (scipy, tslearn, the paper's equations)."""

from dataclasses import replace

import numpy as np
import pytest
from hypothesis import given
from hypothesis import strategies as st
from scipy.spatial.distance import cdist

from motion.data.segmentation import segment_dataset, settings_for
from motion.models import (
    MODEL_BY_ID,
    MOTION_MODELS,
    fit_and_compare,
    in_dependency_order,
)
from motion.models.fused import COMPONENTS, normalised
from motion.models.hmm.distance import hmm_distances, scale_distances
from motion.similarity.matrices import negative_euclidean


@pytest.fixture(scope="module")
def some_segments(blocks):
    return segment_dataset(blocks, settings_for(blocks))[:8]


@pytest.mark.parametrize("model", MOTION_MODELS, ids=lambda m: m.id)
def test_fit_then_similarity_gives_a_symmetric_similarity(model, some_segments, blocks):
    fitted = fit_and_compare(model, some_segments, {}, blocks.channels)
    found = fitted[model.id][1]
    S, n = found.matrix, len(some_segments)
    assert S.shape == (n, n)
    assert np.allclose(S, S.T) and np.allclose(np.diag(S), 0.0)
    assert (found.features is not None) == model.has_features
    assert (S[~np.eye(n, dtype=bool)] < 0).mean() > 0.5  # distinct segments are not alike
    assert set(fitted) == {model.id, *model.uses}


def test_the_registry_computes_what_the_direct_calls_compute(some_segments, blocks):
    dmp, hmm = MODEL_BY_ID["dmp"], MODEL_BY_ID["hmm"]
    dmps = dmp.fit(some_segments, dmp.fit_settings(n_basis=6), blocks.channels)
    assert all(m.n_basis == 6 for m in dmps)
    found = dmp.similarity(dmps, some_segments, dmp.similarity_settings(squared=True))
    assert np.allclose(found.matrix, negative_euclidean(found.features, squared=True))
    hmms = hmm.fit(some_segments, hmm.fit_settings(n_states=3), blocks.channels)
    assert all(m.n_states <= 3 for m in hmms)
    settings = hmm.similarity_settings(n_samples=2, distance_seed=4)
    S = hmm.similarity(hmms, some_segments, settings).matrix
    direct = hmm_distances(hmms, [s.n_frames for s in some_segments], 2, 4)
    assert settings.scaling == "self-tuning"  # the default
    assert np.allclose(S, -scale_distances(direct, "self-tuning"))
    unscaled = hmm.similarity(hmms, some_segments, replace(settings, scaling="none")).matrix
    assert np.allclose(unscaled, -direct)  # the paper's eq. (4)


def _standardised_resampled(segments, n_frames):
    """Each segment resampled to n_frames by scipy-free interpolation per channel, standardised
    by the mean and deviation of all frames of all segments: written out independently."""
    frames = np.vstack([s.values for s in segments])
    mean, std = frames.mean(axis=0), frames.std(axis=0)
    out = []
    for s in segments:
        t = np.arange(s.n_frames) / (s.n_frames - 1)
        u = np.arange(n_frames) / (n_frames - 1)
        channels = [np.interp(u, t, s.values[:, c]) for c in range(s.values.shape[1])]
        out.append((np.array(channels).T - mean) / std)
    return out


def test_trajectory_is_the_euclidean_distance_of_standardised_resampled_segments(
    some_segments, blocks
):
    model = MODEL_BY_ID["trajectory"]
    found = model.similarity(
        model.fit(some_segments, model.fit_settings(n_frames=17)), some_segments, None
    )
    direct = np.stack([x.ravel() for x in _standardised_resampled(some_segments, 17)])
    assert found.features.shape == (8, 17 * len(blocks.channels))
    np.testing.assert_allclose(found.matrix, -cdist(direct, direct), atol=1e-10)


@pytest.mark.parametrize("band", [0.0, 0.1, 0.3])
def test_dtw_agrees_with_tslearn(some_segments, band):
    from tslearn.metrics import cdist_dtw

    model = MODEL_BY_ID["dtw"]
    series = model.fit(some_segments, model.fit_settings(n_frames=30, band=band))
    found = model.similarity(series, some_segments, None).matrix
    radius = series.radius
    assert radius == (0 if band == 0 else max(1, round(band * 30)))
    reference = cdist_dtw(
        np.stack(_standardised_resampled(some_segments, 30)),
        global_constraint="sakoe_chiba",
        sakoe_chiba_radius=radius,
    )
    np.testing.assert_allclose(-found, reference, atol=1e-8)
    if band == 0:  # no warping: the Euclidean distance of the flattened series
        flat = np.stack([x.ravel() for x in _standardised_resampled(some_segments, 30)])
        np.testing.assert_allclose(-found, cdist(flat, flat), atol=1e-8)


@pytest.mark.parametrize("with_rocket", [False, True])
@pytest.mark.parametrize("normalisation", ["median", "rank"])
def test_fused_is_the_mean_of_the_normalised_components(
    some_segments, blocks, normalisation, with_rocket
):
    defaults = {"fused": {"normalisation": normalisation, "with_rocket": with_rocket}}
    fitted = fit_and_compare(MODEL_BY_ID["fused"], some_segments, defaults, blocks.channels)
    fusion = fitted["fused"][0]
    assert fusion.components == COMPONENTS + (("rocket",) if with_rocket else ())
    # the other way round, as the experiment variant computes it, is the same fusion
    other = fusion.with_settings(replace(fusion.settings, with_rocket=not with_rocket))
    assert other.components == COMPONENTS + (() if with_rocket else ("rocket",))
    parts = []
    for component in fusion.components:
        distances = -fitted[component][1].matrix
        off = distances[~np.eye(len(distances), dtype=bool)]
        if normalisation == "median":
            parts.append(distances / np.median(off))
        else:  # the rank of each pair among all pairs, 1/m .. 1
            order = np.sort(off[: len(off)])
            parts.append(np.searchsorted(order, distances, side="right") / len(order))
    expected = np.mean(parts, axis=0)
    np.fill_diagonal(expected, 0.0)
    np.testing.assert_allclose(-fitted["fused"][1].matrix, expected, atol=1e-12)


def test_rank_normalisation_is_invariant_to_monotone_rescaling():
    rng = np.random.default_rng(0)
    points = rng.normal(size=(9, 3))
    distances = cdist(points, points)
    np.testing.assert_allclose(
        normalised(distances, "rank"), normalised(np.exp(distances) - 1, "rank")
    )
    np.testing.assert_allclose(normalised(distances, "median"), normalised(5 * distances, "median"))


def test_models_come_after_the_models_they_use():
    ordered = [m.id for m in in_dependency_order(list(reversed(MOTION_MODELS)))]
    for model in MOTION_MODELS:
        assert all(ordered.index(used) < ordered.index(model.id) for used in model.uses)
    circular = replace(MODEL_BY_ID["dmp"], uses=("fused",))
    with pytest.raises(ValueError, match="circle"):
        in_dependency_order([circular, MODEL_BY_ID["fused"], *MOTION_MODELS[1:4]])


@pytest.mark.parametrize("pairs", [1, 4, 10, 10_000])
def test_dtw_distances_in_blocks_by_a_runner_are_the_distances_bit_for_bit(
    blocks, pairs, monkeypatch
):
    """The blocks a runner gets (motion.similarity.parallel) are consecutive rows of the upper
    triangle; each pair is the same C call, so the matrix is the one-piece matrix exactly."""
    from motion.models.dtw import distance as dtw
    from motion.similarity.parallel import InProcess

    segments = segment_dataset(blocks, settings_for(blocks))
    model = MODEL_BY_ID["dtw"]
    series = model.fit(segments, model.fit_settings(n_frames=25, band=0.1))
    whole = model.similarity(series, segments, None).matrix
    seen = []

    class Counting(InProcess):
        def run(self, function, blocks, shared=()):
            seen.extend(blocks)
            return super().run(function, blocks, shared)

    monkeypatch.setattr(dtw, "PAIRS_PER_BLOCK", pairs)
    blocked = model.similarity(series, segments, None, runner=Counting()).matrix
    assert np.array_equal(blocked, whole)
    assert [row for a, b in seen for row in range(a, b)] == list(range(len(segments) - 1))
    assert len(seen) > 1 or pairs >= len(segments) ** 2


@given(st.integers(0, 300), st.integers(1, 5000))
def test_upper_triangle_blocks_hold_each_pair_once_within_the_limit(n, pairs):
    from motion.models.dtw.distance import upper_triangle_blocks

    blocks = upper_triangle_blocks(n, pairs)
    assert [row for a, b in blocks for row in range(a, b)] == list(range(max(0, n - 1)))
    for a, b in blocks:
        in_block = sum(n - 1 - row for row in range(a, b))
        assert in_block <= pairs or b - a == 1  # a row longer than the limit stands alone
