"""Candidate pairs (motion.similarity.candidate_pairs): the HMM and DTW distances computed for asked
pairs only are the dense distances, and leveraged AP on them is dense AP where every point is a
candidate."""

import pickle

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st
from sklearn.metrics import adjusted_rand_score

from motion.ap.engine import affinity_propagation
from motion.ap.leveraged import MatrixColumns, leveraged_ap_on
from motion.data.segmentation import SegmentationSettings, segment_dataset
from motion.data.standardise import Standardiser, standardised_trajectory
from motion.models import MODEL_BY_ID
from motion.models.dtw.distance import DTWPairDistances, band_radius, dtw_distance_matrix
from motion.models.hmm.distance import HMMPairDistances, hmm_distances, scale_distances
from motion.models.hmm.gaussian_hmm import fit_hmm
from motion.similarity import candidate_pairs, pair_distances
from motion.similarity.candidate_pairs import CandidatePairs, local_scales, trajectory_proxy
from motion.similarity.matrices import Similarity
from motion.similarity.pair_distances import MatrixPairs


@pytest.fixture(scope="module")
def blocks_segments(blocks):
    d = blocks.defaults
    settings = SegmentationSettings(d["threshold"], d["window"], d["min_length"], d["pad"])
    return segment_dataset(blocks, settings)


@pytest.fixture(scope="module")
def blocks_hmms(blocks_segments):
    standardise = Standardiser.fit([s.values for s in blocks_segments])
    return [fit_hmm(standardise(s.values), n_states=4, seed=0) for s in blocks_segments]


def test_hmm_pair_distances_are_the_dense_distances(blocks_segments, blocks_hmms):
    lengths = [s.n_frames for s in blocks_segments]
    assert len(set(lengths)) > 1  # sequences of several lengths, scored group by group
    dense = hmm_distances(blocks_hmms, lengths, n_samples=2, seed=3)
    pairs = HMMPairDistances(blocks_hmms, lengths, n_samples=2, seed=3)
    rows, cols = np.array([5, 0, 17, 3]), np.array([3, 9, 0, 22, 5, 11])
    assert np.allclose(pairs.distances(rows, cols), dense[np.ix_(rows, cols)], rtol=1e-10)
    every = np.arange(len(blocks_hmms))
    assert np.allclose(pairs.distances(every, every), dense, rtol=1e-10, atol=1e-12)
    i, j = np.array([0, 4, 4, 23, 7, 7]), np.array([1, 2, 4, 0, 19, 18])
    assert np.allclose(pairs.pairs(i, j), dense[i, j], rtol=1e-10, atol=1e-12)
    assert pairs.pairs(np.array([4]), np.array([4]))[0] == 0.0


def test_dtw_pair_distances_are_the_dense_distances_bit_for_bit(blocks_segments):
    standardiser = Standardiser.fit([s.values for s in blocks_segments])
    series = [standardised_trajectory(s.values, standardiser, 30) for s in blocks_segments]
    radius = band_radius(30, 0.1)
    dense = dtw_distance_matrix(series, radius)
    pairs = DTWPairDistances(series, radius)
    rows, cols = np.array([2, 8, 0]), np.array([0, 1, 8, 23])
    assert np.array_equal(pairs.distances(rows, cols), dense[np.ix_(rows, cols)])
    i, j = np.array([0, 5, 9, 9]), np.array([3, 5, 1, 22])
    assert np.array_equal(pairs.pairs(i, j), dense[i, j])


def test_local_scales_among_every_segment_are_the_self_tuning_scales(blocks_segments, blocks_hmms):
    """With every other segment a proxy neighbour, the scales and so the scaled similarity
    are those of motion.models.hmm.distance.scale_distances."""
    lengths = [s.n_frames for s in blocks_segments]
    dense = hmm_distances(blocks_hmms, lengths, n_samples=1, seed=0)
    pairs = HMMPairDistances(blocks_hmms, lengths, n_samples=1, seed=0)
    proxy = trajectory_proxy(blocks_segments)
    n = len(lengths)
    scales = local_scales(pairs, proxy, 7, candidates=n - 1)
    source = CandidatePairs(pairs, proxy, scales)
    every = np.arange(n)
    assert np.allclose(source.block(every, every), -scale_distances(dense, "self-tuning"))
    # with fewer proxy neighbours a scale can only be larger (an upper bound of the 7th)
    fewer = local_scales(pairs, proxy, 7, candidates=8)
    assert np.all(fewer >= scales - 1e-12)


def blobs(n_per: int, centres: int, seed: int) -> np.ndarray:
    rng = np.random.default_rng(seed)
    centre = rng.normal(scale=8.0, size=(centres, 2))
    return np.concatenate([c + rng.normal(size=(n_per, 2)) for c in centre])


def test_leveraged_ap_on_candidate_pairs_with_every_point_a_candidate_is_dense_ap():
    points = blobs(15, 5, seed=1)
    distances = np.sqrt(((points[:, None] - points[None]) ** 2).sum(-1))
    S = -distances
    np.fill_diagonal(S, 0.0)
    preference = float(np.median(S[~np.eye(len(S), dtype=bool)]))
    dense = affinity_propagation(S, preference=preference)
    source = CandidatePairs(MatrixPairs(distances), points)
    result, rounds = leveraged_ap_on(source, preference, n_candidates=len(points))
    assert len(rounds) == 1 and rounds[0].n_candidates == len(points)
    assert np.array_equal(result.labels, dense.labels)
    assert np.array_equal(result.exemplars, dense.exemplars)
    assert result.net_similarity == pytest.approx(dense.net_similarity)


@pytest.mark.parametrize("judges", [30, 100])  # fewer than a cluster's members, or more
def test_big_clusters_refined_by_a_sample_agree_with_the_dense_refinement(monkeypatch, judges):
    """Clusters above REFINE_MEMBERS pick their exemplar among the members near the proxy
    mean, judged by a sample (all members when there are fewer): on blobs that is (nearly)
    the dense answer."""
    monkeypatch.setattr(candidate_pairs, "REFINE_MEMBERS", 20)
    monkeypatch.setattr(candidate_pairs, "REFINE_CANDIDATES", 10)
    monkeypatch.setattr(candidate_pairs, "REFINE_JUDGES", judges)
    points = blobs(60, 6, seed=2)
    distances = np.sqrt(((points[:, None] - points[None]) ** 2).sum(-1))
    S = -distances
    np.fill_diagonal(S, 0.0)
    preference = float(np.median(S[~np.eye(len(S), dtype=bool)])) * 4
    options = dict(n_candidates=80, n_rounds=3, per_cluster=10)
    on_matrix, _ = leveraged_ap_on(MatrixColumns(S), preference, **options)
    on_pairs, _ = leveraged_ap_on(
        CandidatePairs(MatrixPairs(distances), points), preference, **options
    )
    assert len(on_pairs.exemplars) == len(on_matrix.exemplars)
    assert adjusted_rand_score(on_matrix.labels, on_pairs.labels) > 0.95
    assert on_pairs.net_similarity >= 1.01 * on_matrix.net_similarity  # within 1 % (negative)


@settings(max_examples=25, deadline=None)
@given(st.integers(3, 12), st.integers(0, 10_000))
def test_a_block_is_the_transpose_of_the_swapped_block(n, seed):
    rng = np.random.default_rng(seed)
    points = rng.normal(size=(n, 3))
    distances = np.sqrt(((points[:, None] - points[None]) ** 2).sum(-1))
    scales = rng.uniform(0.5, 2.0, n)
    source = CandidatePairs(MatrixPairs(distances), points, scales)
    rows, cols = rng.choice(n, 3), rng.choice(n, 4)
    assert np.allclose(source.block(rows, cols), source.block(cols, rows).T)
    expected = -distances[np.ix_(rows, cols)] / np.sqrt(np.outer(scales[rows], scales[cols]))
    expected[rows[:, None] == cols[None, :]] = 0.0
    assert np.allclose(source.block(rows, cols), expected)
    assert np.allclose(source.pair_similarities(rows[:3], cols[:3]), np.diag(expected[:, :3]))


def test_a_sample_of_candidate_pairs_is_the_dense_similaritys_sample(blocks_segments):
    model = MODEL_BY_ID["hmm"]
    fit, compare = model.resolve({})
    hmms = model.fit(blocks_segments, fit)
    dense = model.similarity(hmms, blocks_segments, compare)
    source = model.candidate_pairs(hmms, blocks_segments, compare)
    similarity = Similarity("hmm", source, blocks_segments, None, ("x",))
    assert not similarity.dense and len(similarity) == len(blocks_segments)
    sample = np.array([1, 4, 9, 16, 20])
    part = similarity.subset(sample)
    assert part.dense and part.matrix.shape == (5, 5)
    assert np.allclose(part.unscaled_distances, dense.unscaled_distances[np.ix_(sample, sample)])
    # the scaling's local scales come from the proxy neighbours: an upper bound of the 7th
    # nearest, so a scaled distance is at most the dense one
    assert np.all(-part.matrix <= -dense.matrix[np.ix_(sample, sample)] + 1e-9)


def test_columns_shared_by_rounds_are_copied_not_computed_again():
    """Leveraged AP's rounds share most candidates: the source computes each column once per
    run of rounds, with the same answer as computing every round's columns afresh."""

    class Afresh(CandidatePairs):
        def columns(self, columns, dtype):
            self._columns = None
            return super().columns(columns, dtype)

    points = blobs(40, 6, seed=3)
    distances = np.sqrt(((points[:, None] - points[None]) ** 2).sum(-1))
    preference = -float(np.median(distances))
    options = dict(n_candidates=60, n_rounds=4, per_cluster=10)
    shared = CandidatePairs(MatrixPairs(distances), points)
    afresh = Afresh(MatrixPairs(distances), points)
    result, rounds = leveraged_ap_on(shared, preference, **options)
    reference, _ = leveraged_ap_on(afresh, preference, **options)
    assert np.array_equal(result.labels, reference.labels)
    assert result.net_similarity == reference.net_similarity
    assert afresh.computed_columns == sum(r.n_candidates for r in rounds)
    assert shared.computed_columns < afresh.computed_columns


@pytest.mark.parametrize("squared", [False, True])
def test_euclidean_pairs_are_the_feature_models_similarity(squared):
    from motion.similarity.candidate_pairs import euclidean_candidate_pairs
    from motion.similarity.matrices import negative_euclidean

    features = np.random.default_rng(5).normal(size=(30, 4))
    source = euclidean_candidate_pairs(features, squared=squared)
    dense = negative_euclidean(features, squared=squared)
    every = np.arange(30)
    assert np.allclose(source.block(every, every), dense)
    i, j = np.array([0, 3, 3, 29]), np.array([1, 3, 8, 0])
    assert np.allclose(source.pair_similarities(i, j), dense[i, j])
    assert source.features is features


def test_nn_descent_finds_the_nearest_from_a_useless_proxy():
    """Started from a proxy unrelated to the distance (random vectors), NN-descent's rounds
    find nearly every segment's true 7 nearest; its lists are sorted, without the segment
    itself and without repeats, and each distance is the true one."""
    from motion.similarity.candidate_pairs import nearest_by_distance

    points = blobs(40, 10, seed=4)
    distances = np.sqrt(((points[:, None] - points[None]) ** 2).sum(-1))
    n = len(points)
    truth = np.argsort(distances + np.diag(np.full(n, np.inf)), axis=1)[:, :7]
    proxy = np.random.default_rng(0).normal(size=(n, 3))

    def recall(indices):
        return np.mean([len(set(truth[i]) & set(indices[i, :7])) / 7 for i in range(n)])

    start, _ = nearest_by_distance(MatrixPairs(distances), proxy, 7, candidates=10, rounds=0)
    found, values = nearest_by_distance(MatrixPairs(distances), proxy, 7, candidates=10)
    assert recall(start) < 0.3 and recall(found) > 0.9
    assert np.all(np.diff(values, axis=1) >= 0)
    assert np.allclose(values, distances[np.arange(n)[:, None], found])
    assert not np.any(found == np.arange(n)[:, None])
    assert all(len(set(row)) == len(row) for row in found)


class CountingRunner:
    """motion.similarity.parallel.InProcess that counts the tasks it runs and what they share."""

    def __init__(self):
        self.tasks = 0
        self.shared = set()

    def run(self, function, blocks, shared=()):
        self.tasks += len(blocks)
        self.shared.update(id(value) for value in shared)
        return [function(block, *shared) for block in blocks]


def test_pairs_cut_into_runner_tasks_are_the_pairs_computed_at_once(
    blocks_segments, blocks_hmms, monkeypatch
):
    monkeypatch.setattr(pair_distances, "PAIRS_PER_TASK", 50)
    lengths = [s.n_frames for s in blocks_segments]
    direct = HMMPairDistances(blocks_hmms, lengths, n_samples=2, seed=3)
    runner = CountingRunner()
    tasks = pair_distances.RunnerPairs(direct, runner)
    rows, cols = np.arange(24), np.array([2, 5, 11, 17, 23])
    # 24 x 5 pairs in tasks of 10 rows (50 pairs): 3 tasks
    np.testing.assert_allclose(tasks.distances(rows, cols), direct.distances(rows, cols), 0, 1e-12)
    assert runner.tasks == 3 and runner.shared == {id(direct)}
    rng = np.random.default_rng(0)
    i, j = rng.integers(0, 24, 120), rng.integers(0, 24, 120)
    np.testing.assert_allclose(tasks.pairs(i, j), direct.pairs(i, j), 0, 1e-12)
    assert runner.tasks == 3 + 3  # 120 pairs in 3 tasks of 40
    # fewer pairs than a task: computed here
    tasks.distances(rows[:3], cols)
    tasks.pairs(i[:49], j[:49])
    assert runner.tasks == 6
    # a CandidatePairs sends its asks to the runner within computed_by only, and pickles
    # without it
    source = CandidatePairs(direct, trajectory_proxy(blocks_segments))
    with source.computed_by(runner):
        inside = source.columns(np.array([0, 7, 9]), np.float64)
    assert runner.tasks == 6 + 2  # 24 x 3 = 72 pairs: two tasks of 16 rows
    assert source.pairs_source is direct
    np.testing.assert_allclose(inside, source.block(np.arange(24), np.array([0, 7, 9])), 0, 1e-12)
    with source.computed_by(runner):
        assert pickle.loads(pickle.dumps(source)).pairs_source.__class__ is HMMPairDistances


def test_the_nearest_of_a_known_column_are_by_the_similarity_not_the_proxy():
    rng = np.random.default_rng(4)
    points = rng.normal(0, 1, (40, 3))
    distances = np.linalg.norm(points[:, None] - points[None], axis=-1)
    useless = rng.normal(0, 1, (40, 2))  # a proxy that knows nothing of the distances
    source = CandidatePairs(MatrixPairs(distances), useless)
    source.columns(np.array([3, 10, 25]), np.float64)  # leveraged AP's round: these columns
    q = 6
    [from_column, from_proxy] = list(source.nearest(np.array([10, 11]), q))
    truth = np.argsort(distances[10])[1 : q + 1]  # [0] is itself
    assert set(from_column) == set(truth)
    _, by_proxy = candidate_pairs._nearest_neighbour_index(useless).kneighbors(useless[[11]], q + 1)
    assert list(from_proxy) == [i for i in by_proxy[0] if i != 11][:q]
    # without kept columns (after drop_cache) every centre goes by the proxy
    source.drop_cache()
    [again] = list(source.nearest(np.array([10]), q))
    _, by_proxy = candidate_pairs._nearest_neighbour_index(useless).kneighbors(useless[[10]], q + 1)
    assert list(again) == [i for i in by_proxy[0] if i != 10][:q]


@pytest.mark.parametrize("normalisation", ["median", "rank"])
def test_fused_pair_distances_are_the_dense_fusion(normalisation):
    """With the quantiles of every pair, the fused distances of asked pairs are the dense
    fusion's (motion.models.fused.normalised, averaged): exactly for the median, within the
    quantiles' resolution for the ranks; a block is symmetric with 0 on the diagonal and its
    pairs are the same values."""
    from motion.models.fused import FUSION_QUANTILES, FusedPairDistances, normalised

    rng = np.random.default_rng(3)
    n = 30
    components = []
    for scale in (1.0, 40.0, 0.01):  # footings far apart, as the models' distances are
        points = rng.normal(size=(n, 3)) * scale
        components.append(np.linalg.norm(points[:, None] - points[None], axis=2))
    upper = np.triu_indices(n, 1)
    levels = np.linspace(0.0, 1.0, FUSION_QUANTILES)
    fused = FusedPairDistances(
        [MatrixPairs(d) for d in components],
        [np.quantile(d[upper], levels) for d in components],
        normalisation,
    )
    everyone = np.arange(n)
    block = fused.distances(everyone, everyone)
    dense = np.mean([normalised(d, normalisation) for d in components], axis=0)
    tolerance = 1e-12 if normalisation == "median" else 1.5 / (FUSION_QUANTILES - 1)
    assert np.abs(block - dense).max() <= tolerance
    assert np.array_equal(block, block.T) and not np.diagonal(block).any()
    i, j = rng.integers(0, n, 50), rng.integers(0, n, 50)
    assert np.allclose(fused.pairs(i, j), block[i, j], rtol=0, atol=1e-15)


def test_fused_candidate_pairs_over_candidate_pair_components(blocks_segments, blocks_hmms):
    """The fusion of a candidate-pair HMM component and dense ones: the candidate pairs' block
    of every pair is the fused distance of their sampled normalisation, each component's
    distances read from its own source."""
    from motion.models.fused import Fusion, fused_candidate_pairs, normalise_distances
    from motion.settings import FusedSettings

    n = len(blocks_segments)
    hmm = CandidatePairs(
        HMMPairDistances(blocks_hmms, [s.n_frames for s in blocks_segments], 20, 0),
        trajectory_proxy(blocks_segments),
    )
    proxy = trajectory_proxy(blocks_segments)
    trajectory = np.linalg.norm(proxy[:, None] - proxy[None], axis=2)
    fusion = Fusion(("hmm", "trajectory"), (hmm, trajectory), FusedSettings("median"))
    assert not fusion.dense and fusion.pending == ["hmm"]
    pairs = fused_candidate_pairs(fusion, blocks_segments, None)
    everyone = np.arange(n)
    S = pairs.block(everyone, everyone)
    hmm_dense = -hmm.block(everyone, everyone)
    assert np.allclose(S, S.T) and not np.diagonal(S).any()
    [hmm_q, trajectory_q] = pairs.pairs_source.quantiles
    expected = (
        -(
            normalise_distances(hmm_dense, hmm_q, "median")
            + normalise_distances(trajectory, trajectory_q, "median")
        )
        / 2
    )
    np.fill_diagonal(expected, 0.0)
    assert np.allclose(S, expected, rtol=1e-12, atol=0)
    # the sampled medians are the components' medians over every pair, up to sampling noise
    upper = np.triu_indices(n, 1)
    assert abs(hmm_q[len(hmm_q) // 2] / np.median(hmm_dense[upper]) - 1) < 0.05
    # a subset of the fusion computes its candidate-pair component's distances: dense
    assert fusion.subset(everyone[:5]).dense
