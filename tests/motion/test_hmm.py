"""HMMs and the eq. (4) distance: properties of the distance, the batched forward algorithm
against hmmlearn, sampling against the model's own statistics."""

import warnings

import numpy as np
import pytest
from hmmlearn.hmm import GaussianHMM
from hypothesis import given, settings
from hypothesis import strategies as st

from motion.data.segmentation import SegmentationSettings, segment_dataset
from motion.models.hmm.distance import (
    distance_matrix,
    draw_samples,
    hmm_distances,
    hmm_distances_naive,
    score_samples,
)
from motion.models.hmm.gaussian_hmm import (
    Standardiser,
    fit_hmm,
    free_parameters,
    log_likelihoods,
    sample,
    to_hmmlearn,
)


@pytest.fixture(scope="module")
def blocks_models(blocks):
    d = blocks.defaults
    settings = SegmentationSettings(d["threshold"], d["window"], d["min_length"], d["pad"])
    segments = segment_dataset(blocks, settings)
    standardise = Standardiser.fit([s.values for s in segments])
    models = [fit_hmm(standardise(s.values), n_states=5, seed=0) for s in segments]
    return segments, models


def test_batched_forward_agrees_with_hmmlearn(blocks_models):
    segments, models = blocks_models
    rng = np.random.default_rng(0)
    sequences = np.stack([sample(models[3], 40, 1, rng)[0], sample(models[17], 40, 1, rng)[0]])
    ours = log_likelihoods(models, sequences, block=7)  # blocks that do not divide 24
    reference = np.array([[to_hmmlearn(m).score(seq) for m in models] for seq in sequences])
    assert np.allclose(ours, reference, rtol=0, atol=1e-6)


def test_sequences_in_small_emission_batches_score_as_in_one(blocks_models, monkeypatch):
    """The emission array is bounded (EMISSION_BATCH_VALUES): sequences taken a few at a time,
    in batches that do not divide their number, score as hmmlearn scores them."""
    import motion.models.hmm.gaussian_hmm

    segments, models = blocks_models
    rng = np.random.default_rng(1)
    sequences = np.stack([sample(models[i], 30, 1, rng)[0] for i in range(7)])
    whole = log_likelihoods(models, sequences)
    monkeypatch.setattr(
        motion.models.hmm.gaussian_hmm, "EMISSION_BATCH_VALUES", 3 * 30 * 24 * 5
    )  # 3 per batch
    batched = log_likelihoods(models, sequences)
    reference = np.array([[to_hmmlearn(m).score(seq) for m in models] for seq in sequences])
    assert np.allclose(batched, reference, rtol=0, atol=1e-6)
    assert np.allclose(batched, whole, rtol=0, atol=1e-9)


def test_batched_distance_matrix_equals_the_naive_hmmlearn_loop(blocks_models):
    segments, models = blocks_models
    samples = draw_samples(models, [s.n_frames for s in segments], n_samples=2, seed=3)
    batched = distance_matrix(score_samples(models, samples), len(models))
    naive = hmm_distances_naive(models, samples)
    assert np.max(np.abs(batched - naive)) < 1e-6


def test_distance_properties(blocks_models):
    segments, models = blocks_models
    lengths = [s.n_frames for s in segments]
    D = hmm_distances(models, lengths, n_samples=3, seed=0)
    assert np.allclose(D, D.T)
    assert np.all(np.diag(D) == 0)
    off = D[~np.eye(len(D), dtype=bool)]
    assert off.mean() > 0 and np.mean(off >= 0) > 0.95
    # identical models: distance exactly 0 (the same samples scored by the same model)
    twins = [models[0], models[0]]
    assert hmm_distances(twins, [lengths[0]] * 2, n_samples=2)[0, 1] == 0.0
    # between motion types larger than within a type
    labels = np.array([s.label for s in segments])
    same = labels[:, None] == labels[None, :]
    off_diagonal = ~np.eye(len(D), dtype=bool)
    assert np.median(D[same & off_diagonal]) * 3 < np.median(D[~same])


def test_sampling_follows_the_model():
    model = fit_hmm(np.random.default_rng(1).normal(size=(200, 2)), n_states=2, seed=0)
    draws = sample(model, 400, 50, np.random.default_rng(2))
    assert draws.shape == (50, 400, 2)
    stationary = np.linalg.matrix_power(model.transmat, 500)[0]
    expected_mean = stationary @ model.means
    assert np.allclose(draws.reshape(-1, 2).mean(axis=0), expected_mean, atol=0.05)


def test_convergence_is_judged_by_the_iteration_count():
    values = np.random.default_rng(4).normal(size=(60, 3))
    capped = fit_hmm(values, n_states=3, n_iter=2, tol=1e-12, seed=0)
    assert capped.iterations == 2 and not capped.converged
    reference = GaussianHMM(3, "diag", n_iter=2, tol=1e-12, random_state=0).fit(values)
    assert reference.monitor_.converged  # hmmlearn says "converged" when it ran out
    free = fit_hmm(values, n_states=3, n_iter=500, tol=1e-2, seed=0)
    assert free.converged and free.iterations < 500


def test_degenerate_fit_is_flagged_not_fatal():
    values = np.random.default_rng(5).normal(size=(8, 6))  # 48 numbers, 5 states: 89 params
    model = fit_hmm(values, n_states=5, seed=0)
    assert free_parameters(5, 6) == 4 + 20 + 60
    assert any("free parameters" in note for note in model.warnings)
    assert np.allclose(model.transmat.sum(axis=1), 1.0)
    assert np.all(np.isfinite(model.means))


def held_pose(seed: int, n_poses: int = 2, n_frames: int = 30, n_channels: int = 55):
    """A segment whose pose is held between a few jumps (as mocap holds the last frame when
    tracking drops out): fewer distinct frames than HMM states."""
    rng = np.random.default_rng(seed)
    poses = rng.normal(size=(n_poses, n_channels))
    return poses[np.sort(rng.integers(0, n_poses, n_frames))]


def test_a_collapsing_fit_falls_back_to_fewer_states():
    values = held_pose(27)
    finite_fits = 0  # hmmlearn itself, with 5 states and each of the seeds fit_hmm tries
    for seed in range(5):
        model = GaussianHMM(5, covariance_type="diag", min_covar=1e-3, random_state=seed)
        with warnings.catch_warnings():
            warnings.simplefilter("ignore")
            model.fit(values)
        finite_fits += bool(np.isfinite(model.transmat_).all() and np.isfinite(model.means_).all())
    assert finite_fits == 0
    fitted = fit_hmm(values, n_states=5)
    assert fitted.n_states < 5 and fitted.collapsed_states == tuple(range(5, fitted.n_states, -1))
    assert any("collapsed" in note for note in fitted.warnings)
    for part in (fitted.startprob, fitted.transmat, fitted.means, fitted.variances):
        assert np.isfinite(part).all()
    assert fitted.log_likelihood == pytest.approx(to_hmmlearn(fitted).score(values))


def test_models_with_different_state_counts_score_like_hmmlearn(blocks_models):
    segments, models = blocks_models
    values = Standardiser.fit([s.values for s in segments])(segments[0].values)
    held = held_pose(27, n_channels=values.shape[1])
    mixed = [*models[:3], fit_hmm(values, n_states=3), fit_hmm(values, n_states=1)]
    mixed.append(fit_hmm(held, n_states=5))  # whatever it falls back to, or not
    assert {5, 3, 1} <= {m.n_states for m in mixed}
    sequences = np.stack([sample(m, 20, 1, np.random.default_rng(1))[0] for m in mixed])
    ours = log_likelihoods(mixed, sequences, block=2)
    reference = np.array([[to_hmmlearn(m).score(x) for m in mixed] for x in sequences])
    np.testing.assert_allclose(ours, reference, rtol=1e-9, atol=1e-6)


def _self_tuning_reference(distances, neighbour=7):
    """D_ij / sqrt(s_i s_j), s_i the neighbour-th smallest distance from i to another point,
    written out loop by loop (Zelnik-Manor & Perona 2004)."""
    n = len(distances)
    scales = [sorted(distances[i, j] for j in range(n) if j != i)[neighbour - 1] for i in range(n)]
    out = np.zeros_like(distances)
    for i in range(n):
        for j in range(n):
            if i != j:
                out[i, j] = distances[i, j] / np.sqrt(scales[i] * scales[j])
    return out


def test_self_tuning_scaling_is_the_local_scale_formula():
    from motion.models.hmm.distance import scale_distances

    rng = np.random.default_rng(5)
    points = np.concatenate([rng.normal(0, 1, (10, 2)), rng.normal(8, 4, (10, 2))])
    distances = np.linalg.norm(points[:, None] - points[None], axis=-1)
    scaled = scale_distances(distances, "self-tuning")
    assert np.allclose(scaled, _self_tuning_reference(distances))
    assert np.allclose(scaled, scaled.T) and (np.diag(scaled) == 0).all()
    # relative to the local scales, the tight group's members are nearer each other than to
    # the loose group
    assert scaled[0, 1:10].max() < scaled[0, 10:].min()
    assert np.array_equal(scale_distances(distances, "none"), distances)
    with pytest.raises(ValueError, match="scaling must be one of"):
        scale_distances(distances, "log")


@pytest.mark.parametrize("scaling", ["self-tuning", "none"])
def test_a_negative_distance_estimate_counts_as_zero(scaling):
    from motion.models.hmm.distance import scale_distances
    from motion.similarity.candidate_pairs import CandidatePairs
    from motion.similarity.pair_distances import MatrixPairs

    rng = np.random.default_rng(2)
    points = rng.normal(0, 1, (12, 2))
    distances = np.linalg.norm(points[:, None] - points[None], axis=-1)
    noisy = distances.copy()
    noisy[3, 7] = noisy[7, 3] = -0.4  # near-identical models, one unlucky sample
    noisy[0, 5] = noisy[5, 0] = -1e-3
    clipped = distances.copy()
    clipped[3, 7] = clipped[7, 3] = clipped[0, 5] = clipped[5, 0] = 0.0
    scaled = scale_distances(noisy, scaling)
    assert (scaled >= 0).all() and scaled[3, 7] == scaled[0, 5] == 0.0
    assert np.array_equal(scaled, scale_distances(clipped, scaling))
    # candidate pairs take them as 0 too (here with the clipped matrix's scales)
    every = np.arange(12)
    scales = None
    if scaling == "self-tuning":
        scales = np.sort(clipped, axis=1)[:, 7]
    source = CandidatePairs(MatrixPairs(noisy), points, scales)
    np.testing.assert_allclose(source.block(every, every), -scaled, rtol=1e-12)
    assert source.pair_similarities(np.array([3, 0]), np.array([7, 5])).tolist() == [0.0, 0.0]


def test_self_tuning_scaling_survives_duplicates_and_tiny_sets():
    from motion.models.hmm.distance import scale_distances

    distances = np.array([[0.0, 0.0, 2.0], [0.0, 0.0, 2.0], [2.0, 2.0, 0.0]])
    scaled = scale_distances(distances, "self-tuning")  # scales 0 take the smallest positive
    assert np.isfinite(scaled).all() and scaled[0, 1] == 0.0
    assert scale_distances(np.zeros((1, 1)), "self-tuning").shape == (1, 1)


@settings(max_examples=25, deadline=None)
@given(st.integers(min_value=9, max_value=14), st.randoms(use_true_random=False))
def test_self_tuning_scaling_commutes_with_reordering_the_segments(n, random):
    from motion.models.hmm.distance import scale_distances

    rng = np.random.default_rng(random.randint(0, 2**32 - 1))
    points = rng.normal(size=(n, 3))
    distances = np.linalg.norm(points[:, None] - points[None], axis=-1)
    order = rng.permutation(n)
    assert np.allclose(
        scale_distances(distances[np.ix_(order, order)], "self-tuning"),
        scale_distances(distances, "self-tuning")[np.ix_(order, order)],
    )


@pytest.mark.parametrize("per_block", [1, 5, 24, 1000])
def test_distances_scored_in_blocks_by_a_runner_are_the_distances(
    blocks_models, monkeypatch, per_block
):
    """The blocks a runner gets (motion.similarity.parallel) cover every sampled sequence once, in
    order, and give the distances of the one-piece scoring (within rounding of the emission
    products)."""
    import motion.models.hmm.distance
    from motion.similarity.parallel import InProcess

    segments, models = blocks_models
    lengths = [s.n_frames for s in segments]
    whole = hmm_distances(models, lengths, n_samples=2, seed=4)
    seen = []

    class Counting(InProcess):
        def run(self, function, blocks, shared=()):
            seen.append([len(block) for block in blocks])
            assert shared == (models,)
            return super().run(function, blocks, shared)

    monkeypatch.setattr(motion.models.hmm.distance, "SEQUENCES_PER_BLOCK", per_block)
    blocked = hmm_distances(models, lengths, n_samples=2, seed=4, runner=Counting())
    assert sum(sum(sizes) for sizes in seen) == 2 * len(models)  # each sequence once
    assert all(max(sizes) <= per_block for sizes in seen)
    np.testing.assert_allclose(blocked, whole, rtol=1e-12, atol=1e-12)


@given(st.integers(0, 500), st.integers(1, 60))
def test_row_blocks_cover_the_rows_once_in_order(n, size):
    from motion.similarity.parallel import row_blocks

    blocks = row_blocks(n, size)
    assert [i for a, b in blocks for i in range(a, b)] == list(range(n))
    assert all(0 < b - a <= size for a, b in blocks)


def test_fits_in_worker_processes_are_the_fits_here(blocks_models, monkeypatch):
    """fit_hmms in two joblib processes (chunks smaller than the data set, so several tasks)
    gives the models of the fits in this process, array for array and in segment order."""
    from motion.models.hmm import record as hmm_model
    from motion.settings import HMMSettings

    segments = blocks_models[0] * 3  # 72 segments: chunks of 100 would be one task
    settings = HMMSettings(n_states=4)
    here = hmm_model.fit_hmms(segments, settings, workers=1)
    progress = []
    monkeypatch.setattr(hmm_model, "FIT_CHUNK", 10)
    there = hmm_model.fit_hmms(segments, settings, progress=progress.append, workers=2)
    assert len(there) == len(here) == len(segments)
    for ours, theirs in zip(here, there, strict=True):
        for field in ("startprob", "transmat", "means", "variances"):
            np.testing.assert_array_equal(getattr(ours, field), getattr(theirs, field))
        assert (ours.iterations, ours.log_likelihood) == (theirs.iterations, theirs.log_likelihood)
    assert progress[-1] == f"fitted {len(segments)} of {len(segments)} HMMs"
    assert len(progress) == 8  # one line per chunk of 10


def test_a_fit_that_fails_in_a_worker_names_its_segment(blocks_models):
    from dataclasses import replace

    from motion.models.hmm import record as hmm_model
    from motion.settings import HMMSettings

    segments = list(blocks_models[0][:4])
    segments[2] = replace(segments[2], values=segments[2].values[:1])  # one frame: no HMM
    with pytest.raises(ValueError, match=f"segment {segments[2].segment_id}: .*2 frames"):
        hmm_model.fit_hmms(segments, HMMSettings(n_states=3), workers=2)
