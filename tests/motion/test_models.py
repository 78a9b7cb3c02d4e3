"""The motion-model registry: each model's fit and similarity, with its own settings."""

from dataclasses import replace

import numpy as np
import pytest

from motion.hmm import hmm_distances, scale_distances
from motion.models import MODEL_BY_ID, MOTION_MODELS
from motion.segmentation import segment_dataset, settings_for
from motion.similarity import negative_euclidean


@pytest.fixture(scope="module")
def some_segments(blocks):
    return segment_dataset(blocks, settings_for(blocks))[:8]


@pytest.mark.parametrize("model", MOTION_MODELS, ids=lambda m: m.id)
def test_fit_then_similarity_gives_a_symmetric_similarity(model, some_segments, blocks):
    models = model.fit(some_segments, model.fit_settings(), blocks.channels)
    S, features = model.similarity(models, some_segments, model.similarity_settings())
    n = len(some_segments)
    assert S.shape == (n, n)
    assert np.allclose(S, S.T) and np.allclose(np.diag(S), 0.0)
    assert (features is not None) == model.has_features
    assert (S[~np.eye(n, dtype=bool)] < 0).mean() > 0.5  # distinct segments are not alike


def test_the_registry_computes_what_the_direct_calls_compute(some_segments, blocks):
    dmp, hmm = MODEL_BY_ID["dmp"], MODEL_BY_ID["hmm"]
    dmps = dmp.fit(some_segments, dmp.fit_settings(n_basis=6), blocks.channels)
    assert all(m.n_basis == 6 for m in dmps)
    S, features = dmp.similarity(dmps, some_segments, dmp.similarity_settings(squared=True))
    assert np.allclose(S, negative_euclidean(features, squared=True))
    hmms = hmm.fit(some_segments, hmm.fit_settings(n_states=3), blocks.channels)
    assert all(m.n_states <= 3 for m in hmms)
    settings = hmm.similarity_settings(n_samples=2, distance_seed=4)
    S, _ = hmm.similarity(hmms, some_segments, settings)
    direct = hmm_distances(hmms, [s.n_frames for s in some_segments], 2, 4)
    assert settings.scaling == "self-tuning"  # the default
    assert np.allclose(S, -scale_distances(direct, "self-tuning"))
    unscaled, _ = hmm.similarity(hmms, some_segments, replace(settings, scaling="none"))
    assert np.allclose(unscaled, -direct)  # the paper's eq. (4)
