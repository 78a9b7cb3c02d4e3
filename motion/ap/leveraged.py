"""Leveraged Affinity Propagation (Bodenhofer, Kothmeier & Hochreiter 2011; R apcluster's
``apclusterL``) for data sets too large for the n x n matrices of :func:`affinity_propagation`.

Each round, AP runs on the similarities of all n points to m candidate exemplars only (an (n,
m) matrix: S, R and A take 3 n m values instead of 3 n^2), the candidates being the exemplars
of the best round so far, their nearest neighbours and a random sample of the other points; the
round whose partition has the highest net similarity wins. The neighbours are our addition to
apclusterL (whose fresh candidates are all random): AP's exemplars move only a little from
round to round, and a point's responsibilities compare its candidates with the best of the
others, so the candidates that matter are the ones near the current exemplars. With 90 % of the
fresh candidates drawn from those neighbourhoods, the partition agrees with dense AP's at the
same (median) preference at n = 10,000 with ARI 0.90 (0.86 with random candidates only; dense
AP against itself at another damping 0.93); at a fine preference (about 130 clusters), 0.65
(0.31), and 0.93 with 3000 candidates: what counts is the candidates per cluster (about 25 or
more for dense-quality answers; 1000 candidates are 34 per cluster at the median preference
there, 8 at the fine one).

The message updates are the dense ones with the candidate columns standing in for all (with
every point a candidate, m = n, they are the dense updates exactly:
tests/motion/test_leveraged_ap.py).

The engine reads the similarities through a column source: :class:`SquaredEuclidean` computes
them from feature vectors (s = -||x_i - x_k||^2, the one the exemplar refinement by the
cluster's mean is exact for), :class:`MatrixColumns` reads them from a dense similarity matrix
(any similarity, memory-mapped or not: AP's three (n, m) arrays instead of its four (n, n) ones;
the refinement is Frey & Dueck's, by summed similarity within the cluster). A source that
computes only the columns asked for (the expensive HMM and DTW distances) fits the same slot.

Measured in benchmarks/ap_leveraged.py against dense AP at the same preference.
"""

from __future__ import annotations

from dataclasses import dataclass
from typing import Protocol

import numba
import numpy as np
from scipy.spatial.distance import cdist

from motion.ap import _kernels as kernels
from motion.ap import assignment
from motion.ap.engine import APResult, _pass_messages, ap_threads, message_array
from motion.settings import APSettings, check_preference
from motion.similarity.pair_preference import preference_from_pairs

ASSIGN_ROWS = 20_000  # points per block when assigning to the nearest exemplar
NEAR_SHARE = 0.9  # share of a round's fresh candidates taken near the previous exemplars


@dataclass(frozen=True)
class LeveragedRound:
    """One round: how many candidate exemplars it had and how many exemplars it found, its AP
    run's iterations and convergence, and the net similarity of its partition (NaN when it
    found none)."""

    n_candidates: int
    n_exemplars: int
    n_iter: int
    converged: bool
    net_similarity: float


class ColumnSource(Protocol):
    """Where leveraged AP reads its similarities: ``n`` points; ``columns(cols, dtype)`` the
    (n, m) similarities of every point to the points ``cols``; ``nearest(centres, q)`` for each
    centre the indices of its q most similar other points; ``assign_and_refine(exemplars,
    preference)`` labels (n,) and refined exemplars (see :func:`assign_and_refine`);
    ``net_similarity(labels, exemplars, preference)``."""

    n: int

    def columns(self, columns: np.ndarray, dtype) -> np.ndarray: ...

    def nearest(self, centres: np.ndarray, q: int): ...

    def assign_and_refine(
        self, exemplars: np.ndarray, preference: float
    ) -> tuple[np.ndarray, np.ndarray]: ...

    def net_similarity(self, labels: np.ndarray, exemplars: np.ndarray, preference: float): ...


class SquaredEuclidean:
    """Feature vectors ``points`` (n, d); s(i, k) = -||x_i - x_k||^2, computed per column."""

    def __init__(self, points: np.ndarray):
        self.points = points
        self.n = len(points)

    def columns(self, columns: np.ndarray, dtype) -> np.ndarray:
        return _similarities(self.points, columns, dtype)

    def nearest(self, centres: np.ndarray, q: int):
        return _nearest_neighbours(self.points, centres, q)

    def assign_and_refine(self, exemplars: np.ndarray, preference: float):
        return assign_and_refine(self.points, exemplars)

    def net_similarity(self, labels, exemplars, preference: float) -> float:
        return net_similarity_of_points(self.points, labels, exemplars, preference)


class MatrixColumns:
    """A dense similarity matrix S (n, n), larger = more alike (its diagonal is not read: every
    point takes the preference); the columns are read as they are asked for."""

    def __init__(self, matrix: np.ndarray):
        if matrix.ndim != 2 or matrix.shape[0] != matrix.shape[1] or len(matrix) < 2:
            raise ValueError(f"the similarity must be (n >= 2, n), got shape {matrix.shape}")
        self.matrix = matrix
        self.n = len(matrix)

    def columns(self, columns: np.ndarray, dtype) -> np.ndarray:
        S = np.empty((self.n, len(columns)), dtype)
        for start in range(0, self.n, ASSIGN_ROWS):
            S[start : start + ASSIGN_ROWS] = self.matrix[start : start + ASSIGN_ROWS][:, columns]
        return S

    def nearest(self, centres: np.ndarray, q: int):
        q = min(q, self.n - 1)
        for centre in centres:
            similar = np.array(self.matrix[:, centre], dtype=float)
            similar[centre] = -np.inf  # not its own neighbour
            yield np.argpartition(-similar, q - 1)[:q]

    def assign_and_refine(self, exemplars: np.ndarray, preference: float):
        pref = np.full(self.n, preference)
        return assignment.assign_to_exemplars(self.matrix, pref, np.sort(exemplars))

    def net_similarity(self, labels, exemplars, preference: float) -> float:
        pref = np.full(self.n, preference)
        return assignment.net_similarity(self.matrix, pref, labels, exemplars)


def leveraged_affinity_propagation(
    points: np.ndarray,
    preference: float | str = "median",
    *,
    n_candidates: int = 1000,
    n_rounds: int = 5,
    near_share: float = NEAR_SHARE,
    seed: int = 0,
    damping: float = APSettings.damping,
    max_iter: int = APSettings.max_iter,
    convergence_iter: int = APSettings.convergence_iter,
    dtype=np.float32,
) -> tuple[APResult, list[LeveragedRound]]:
    """AP on ``points`` (n, d) with s(i, k) = -||x_i - x_k||^2 and one ``preference`` for all
    (a number, or ``"median"``: the median similarity of MEDIAN_PAIRS random pairs), over
    ``n_rounds`` rounds of ``n_candidates`` candidate exemplars each (all points when n is
    smaller): the best round's exemplars so far, then ``near_share`` of the rest from the nearest
    neighbours of those exemplars (as many per exemplar), then random points. Returns the best
    round's result (labels (n,), exemplars, net similarity; its ``n_iter`` and ``converged``
    those of that round's AP run) and every round's summary.
    Memory: three (n, n_candidates) arrays of ``dtype``."""
    points = np.asarray(points, dtype=float)
    if points.ndim != 2 or len(points) < 2:
        raise ValueError(f"points must be (n >= 2, d), got shape {points.shape}")
    rng = np.random.default_rng(seed)
    return leveraged_ap_on(
        SquaredEuclidean(points),
        _preference(points, preference, rng),
        n_candidates=n_candidates,
        n_rounds=n_rounds,
        near_share=near_share,
        rng=rng,
        damping=damping,
        max_iter=max_iter,
        convergence_iter=convergence_iter,
        dtype=dtype,
    )


def leveraged_ap_on(
    source: ColumnSource,
    preference: float,
    *,
    n_candidates: int = 1000,
    n_rounds: int = 5,
    near_share: float = NEAR_SHARE,
    per_cluster: int | None = None,
    max_candidates: int | None = None,
    rng: np.random.Generator | None = None,
    damping: float = APSettings.damping,
    max_iter: int = APSettings.max_iter,
    convergence_iter: int = APSettings.convergence_iter,
    dtype=np.float32,
) -> tuple[APResult, list[LeveragedRound]]:
    """Leveraged AP on the similarities of ``source`` (a :class:`ColumnSource`), every point
    taking the number ``preference``: as :func:`leveraged_affinity_propagation`, whose rounds
    it runs. ``per_cluster``: after a round that found K exemplars, the next has at least
    ``per_cluster`` x K candidates (the 25-per-cluster rule of the module docstring), at most
    ``max_candidates`` (a memory cap) and n; None keeps ``n_candidates`` for every round.
    ``rng`` draws the random candidates (default: seed 0)."""
    if not 0.0 <= near_share <= 1.0:
        raise ValueError(f"near_share must lie in [0, 1], got {near_share}")
    if n_candidates < 2 or n_rounds < 1:
        # with one candidate, a point's competitor is -inf and its responsibility infinite
        raise ValueError(
            f"n_candidates must be >= 2 and n_rounds >= 1, got {n_candidates} and {n_rounds}"
        )
    n = source.n
    rng = np.random.default_rng(0) if rng is None else rng
    pref = float(preference)
    ceiling = n if max_candidates is None else max(2, min(n, max_candidates))
    m = min(ceiling, n_candidates)
    best: APResult | None = None
    rounds = []
    exemplars = np.zeros(0, dtype=int)
    for _ in range(n_rounds):
        columns = _candidates(source, exemplars, m, near_share, rng)
        S = source.columns(columns, dtype)
        found, n_iter, converged = columns_affinity_propagation(
            S, columns, pref, damping, max_iter, convergence_iter
        )
        del S
        if len(found) == 0:
            rounds.append(LeveragedRound(len(columns), 0, n_iter, converged, float("nan")))
            continue
        labels, refined = source.assign_and_refine(found, pref)
        net = source.net_similarity(labels, refined, pref)
        rounds.append(LeveragedRound(len(columns), len(refined), n_iter, converged, net))
        if best is None or net > best.net_similarity:
            best = APResult(labels, refined, n_iter, converged, net, np.full(n, pref))
        # The next round starts from the best partition so far, not from this round's: a
        # round can end worse (at a preference far below the similarities, AP on candidates
        # near the exemplars can make every candidate one: blocks x 4,167 with rocket, 1,000 of
        # 1,000), and its exemplars would then drive the candidates to the memory cap.
        exemplars = best.exemplars
        if m == n:  # every point was a candidate: another round would repeat this one
            break
        if per_cluster is not None:
            m = min(ceiling, max(m, per_cluster * len(exemplars)))
    if best is None:
        best = APResult(
            np.full(n, -1), np.zeros(0, dtype=int), 0, False, float("nan"), np.full(n, pref)
        )
    return best, rounds


def candidates(
    points: np.ndarray, exemplars: np.ndarray, m: int, near_share: float, rng
) -> np.ndarray:
    """m candidate exemplars (point indices, increasing, distinct): ``exemplars``, then for
    each of them its q nearest other points, q = floor(near_share (m - len(exemplars)) /
    len(exemplars)), then random points until there are m."""
    return _candidates(SquaredEuclidean(points), exemplars, m, near_share, rng)


def _candidates(
    source: ColumnSource, exemplars: np.ndarray, m: int, near_share: float, rng
) -> np.ndarray:
    n = source.n
    near = np.zeros(0, dtype=int)
    per_exemplar = int(near_share * (m - len(exemplars))) // max(1, len(exemplars))
    if len(exemplars) and per_exemplar > 0:
        near = np.unique(np.concatenate(list(source.nearest(exemplars, per_exemplar))))
        near = np.setdiff1d(near, exemplars)
    chosen = np.concatenate([exemplars, near]).astype(int)
    others = np.setdiff1d(np.arange(n), chosen)
    fresh = rng.choice(others, size=max(0, m - len(chosen)), replace=False)
    return np.sort(np.concatenate([chosen, fresh]).astype(int))


def _nearest_neighbours(points: np.ndarray, centres: np.ndarray, q: int):
    """For each centre (index), the indices of its q nearest other points (any order), in
    blocks of centres so that the (block, n) distances stay within ASSIGN_ROWS x 1000 values."""
    rows = max(1, ASSIGN_ROWS * 1000 // len(points))
    for start in range(0, len(centres), rows):
        block = centres[start : start + rows]
        d = cdist(points[block], points, "sqeuclidean")
        d[np.arange(len(block)), block] = np.inf  # not its own neighbour
        yield from np.argpartition(d, min(q, len(points) - 1) - 1, axis=1)[:, :q]


def columns_affinity_propagation(
    S: np.ndarray,
    columns: np.ndarray,
    preference: float,
    damping: float,
    max_iter: int,
    convergence_iter: int,
) -> tuple[np.ndarray, int, bool]:
    """AP message passing on ``S`` (n, m), the similarities of n points to the m candidates
    ``columns`` (point indices, increasing); every point takes ``preference``. Returns the
    exemplars (point indices), the iterations and whether the exemplar set converged."""
    n, m = S.shape
    own_column = np.full(n, -1, dtype=np.int64)
    own_column[columns] = np.arange(m)
    owner = np.asarray(columns, dtype=np.int64)
    pref = np.full(n, preference, dtype=S.dtype)
    R = message_array((n, m), S.dtype)
    A = message_array((n, m), S.dtype)
    support = np.empty(m, S.dtype)
    diagonal = (owner, np.arange(m))

    def step(current_damping: float) -> None:
        kernels.columns_responsibilities(S, pref, own_column, A, R, current_damping)
        kernels.column_support(R, owner, support, numba.get_num_threads())
        kernels.columns_availabilities(R, support, own_column, A, current_damping)

    def exemplar_mask() -> np.ndarray:
        return (A[diagonal] + R[diagonal]) > 0

    previous = numba.get_num_threads()
    numba.set_num_threads(min(ap_threads(n), numba.config.NUMBA_NUM_THREADS))
    try:
        run = _pass_messages(step, exemplar_mask, damping, max_iter, convergence_iter, False)
    finally:
        numba.set_num_threads(previous)
    return owner[run.mask], run.n_iter, run.converged


def assign_and_refine(points: np.ndarray, exemplars: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """As :func:`motion.ap.assignment.assign_to_exemplars` for s = -||x - y||^2: each point joins
    its nearest exemplar, each cluster's exemplar becomes the member nearest the cluster's mean
    (the member with the largest summed similarity to the others), points join once more.
    Returns labels (n,) and the exemplars in increasing order, labels[exemplars[k]] == k."""
    labels = _nearest(points, exemplars)
    refined = np.empty(len(exemplars), dtype=int)
    for k in range(len(exemplars)):
        members = np.flatnonzero(labels == k)
        mean = points[members].mean(axis=0)
        refined[k] = members[np.argmin(((points[members] - mean) ** 2).sum(axis=1))]
    refined = np.sort(refined)
    labels = _nearest(points, refined)
    labels[refined] = np.arange(len(refined))
    return labels, refined


def net_similarity_of_points(points, labels, exemplars, preference: float) -> float:
    """Sum of each point's similarity to its exemplar, the exemplars counting the preference."""
    values = -((points - points[exemplars[labels]]) ** 2).sum(axis=1)
    values[exemplars] = preference
    return float(values.sum())


def _similarities(points: np.ndarray, columns: np.ndarray, dtype) -> np.ndarray:
    """-||x_i - x_c||^2 (n, m) for the candidate ``columns``, in blocks of rows (no (n, m)
    float64 temporaries)."""
    S = np.empty((len(points), len(columns)), dtype)
    for start in range(0, len(points), ASSIGN_ROWS):
        block = points[start : start + ASSIGN_ROWS]
        S[start : start + len(block)] = -cdist(block, points[columns], "sqeuclidean")
    return S


def _nearest(points: np.ndarray, exemplars: np.ndarray) -> np.ndarray:
    labels = np.empty(len(points), dtype=int)
    for start in range(0, len(points), ASSIGN_ROWS):
        block = points[start : start + ASSIGN_ROWS]
        labels[start : start + len(block)] = cdist(block, points[exemplars], "sqeuclidean").argmin(
            axis=1
        )
    return labels


def _preference(points: np.ndarray, preference, rng) -> float:
    def similarities(i, j):
        return -((points[i] - points[j]) ** 2).sum(axis=1)

    return preference_from_pairs(preference, len(points), similarities, rng)


def matrix_preference(S: np.ndarray, preference: str | float, seed: int = 0) -> float:
    """One preference for every point of the dense similarity ``S`` (n, n) without an n x n
    temporary: a number as it is; ``"median"`` the median of MEDIAN_PAIRS random off-diagonal
    similarities (the exact median needs a copy of all n^2); ``"min"`` the smallest
    off-diagonal similarity, read in blocks of rows."""
    n = len(S)

    def smallest() -> float:
        found = np.inf
        for start in range(0, n, ASSIGN_ROWS):
            block = np.array(S[start : start + ASSIGN_ROWS], dtype=float)
            rows = np.arange(len(block))
            block[rows, rows + start] = np.inf
            found = min(found, float(block.min()))
        return found

    return preference_from_pairs(
        check_preference(preference),
        n,
        lambda i, j: S[i, j],
        np.random.default_rng(seed),
        smallest,
    )
