"""The per-process memo of whole distance columns (motion.similarity.column_memo): what it keeps
is what would have been computed, a copy of the candidate pairs loaded from the store reads the
columns the original computed, the fused model reads its components' columns, and the memo
never holds more than its limit."""

import pickle

import numpy as np
import pytest

from motion.ap.leveraged import leveraged_ap_on
from motion.models.fused import FusedPairDistances, _pair_source
from motion.similarity import candidate_pairs
from motion.similarity.candidate_pairs import CandidatePairs
from motion.similarity.column_memo import ColumnMemo
from motion.similarity.pair_distances import MatrixPairs


class Counted(MatrixPairs):
    """A distance matrix as expensive distances (they opt in to the memo), counting the
    distances asked of it, and the whole columns (every row) among them."""

    memoised = True

    def __init__(self, distances):
        super().__init__(distances)
        self.asked = self.whole_columns = 0

    def distances(self, rows, cols):
        self.asked += len(rows) * len(cols)
        self.whole_columns += len(cols) if len(rows) == self.n else 0
        return super().distances(rows, cols)


class Cheap(Counted):
    memoised = False


@pytest.fixture
def memo(monkeypatch):
    fresh = ColumnMemo()
    monkeypatch.setattr(candidate_pairs, "MEMO", fresh)
    return fresh


def clusters(n_per: int, seed: int):
    rng = np.random.default_rng(seed)
    centres = rng.normal(scale=8.0, size=(5, 2))
    points = np.concatenate([c + rng.normal(size=(n_per, 2)) for c in centres])
    return points, np.sqrt(((points[:, None] - points[None]) ** 2).sum(-1))


OPTIONS = dict(n_candidates=40, n_rounds=4, per_cluster=8)


def test_leveraged_ap_with_the_memo_is_leveraged_ap_without_it(memo):
    points, distances = clusters(30, seed=4)
    preference = -float(np.median(distances))
    kept = CandidatePairs(Counted(distances), points)
    plain = CandidatePairs(Cheap(distances), points)
    result, rounds = leveraged_ap_on(kept, preference, **OPTIONS)
    reference, _ = leveraged_ap_on(plain, preference, **OPTIONS)
    assert np.array_equal(result.labels, reference.labels)
    assert np.array_equal(result.exemplars, reference.exemplars)
    assert result.net_similarity == reference.net_similarity
    # the exemplars' columns (assignment, refinement, net similarity) and the rounds' shared
    # columns come from the memo: fewer distances computed
    assert kept.pairs_source.asked < plain.pairs_source.asked
    assert memo.nbytes == 8 * len(points) * len(memo.known(kept.key, np.arange(len(points))))


def test_a_copy_loaded_from_the_store_reads_the_columns_the_original_computed(memo):
    points, distances = clusters(30, seed=5)
    preference = -float(np.median(distances))
    original = CandidatePairs(Counted(distances), points)
    first, _ = leveraged_ap_on(original, preference, **OPTIONS)
    copy = pickle.loads(pickle.dumps(original))  # as the next step loads the stored value
    copy.pairs_source.asked = copy.pairs_source.whole_columns = 0
    again, _ = leveraged_ap_on(copy, preference, **OPTIONS)
    assert np.array_equal(again.labels, first.labels)
    # every whole column came from the memo; only the refinement's blocks within clusters
    # were computed
    assert original.pairs_source.whole_columns > 0 and copy.computed_columns > 0
    assert copy.pairs_source.whole_columns == 0
    assert copy.pairs_source.asked < original.pairs_source.asked
    # pairs made anew (another materialization) share nothing
    other = CandidatePairs(Counted(distances), points)
    assert other.key != original.key and not memo.known(other.key, np.arange(5))


def test_the_fused_columns_read_their_components_memoised_columns(memo):
    points, distances = clusters(20, seed=6)
    n = len(points)
    hmm = CandidatePairs(Counted(distances), points)
    trajectory = np.abs(points[:, None, 0] - points[None, :, 0])
    quantiles = [np.linspace(0, np.median(d), 101) for d in (distances, trajectory)]
    fusion = FusedPairDistances([_pair_source(hmm), _pair_source(trajectory)], quantiles, "median")
    fused = CandidatePairs(fusion, points)
    columns = np.array([1, 7, 30, 64])
    hmm.columns(columns, np.float32)  # as ap_hmm's round
    asked = hmm.pairs_source.asked
    S = fused.columns(columns, np.float64)
    assert hmm.pairs_source.asked == asked  # the HMM's columns were read, not computed
    everyone = np.arange(n)
    assert np.array_equal(S, fused.block(everyone, columns))
    # columns the memo does not hold are computed once, whole, then read
    fused.columns(np.array([2, 3]), np.float64)
    assert hmm.pairs_source.asked == asked + 2 * n


def test_the_memo_holds_no_more_than_its_limit_and_lets_the_least_recent_go():
    n = 100
    memo = ColumnMemo(limit=8 * n * 10)  # ten columns
    column = np.ones((4, n))
    assert memo.room_for("a", column.nbytes)
    memo.keep("a", np.arange(4), column)
    assert memo.room_for("b", column.nbytes)
    memo.keep("b", np.arange(4), column)
    memo.known("a", [0])  # "a" used last: "b" goes first
    assert memo.room_for("c", 8 * n * 5)
    assert memo.known("b", np.arange(4)) == {} and len(memo.known("a", np.arange(4))) == 4
    memo.keep("c", np.arange(5), np.ones((5, n)))
    assert memo.nbytes == 8 * n * 9 <= memo.limit
    assert not memo.room_for("a", 8 * n * 7)  # "a" itself would pass the limit: nothing goes
    assert memo.nbytes == 8 * n * 9
    # kept twice, counted once
    memo.keep("c", np.arange(5), np.ones((5, n)))
    assert memo.nbytes == 8 * n * 9


def test_pairs_too_big_for_the_memo_are_computed_as_without_it(monkeypatch):
    points, distances = clusters(20, seed=7)
    monkeypatch.setattr(candidate_pairs, "MEMO", ColumnMemo(limit=8 * len(points) * 3))
    kept = CandidatePairs(Counted(distances), points)
    kept.columns(np.arange(10), np.float64)
    assert kept.pairs_source.asked == len(points) * 10
    assert candidate_pairs.MEMO.nbytes == 0
