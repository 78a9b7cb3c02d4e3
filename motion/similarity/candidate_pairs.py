"""Similarities computed only for the pairs that are asked for: the path of a model's
similarity at sizes where every pair is too many.

A dense similarity costs n² distances and 8 n² bytes: for the HMM's eq. (4), n² forward passes
(2,400 segments in about 22 s, 9,600 in about 360 s); at 50,000 segments any model's matrix
takes 20 GB. :class:`CandidatePairs` holds what the distances are computed from (the HMMs and
their sampled sequences, the DTW series, the DMP or trajectory vectors) and computes, when
asked:

- **columns** for leveraged AP (:func:`motion.ap.leveraged.leveraged_ap_on`): every segment
  against the round's candidate exemplars, n x m distances; the columns a round shares with the
  round before are copied, not computed again, and of the expensive distances (HMM, DTW) every
  whole column is kept per process within a limit (:mod:`motion.similarity.column_memo`), for
  the later rounds, the exemplars' columns and the fused branch's AP in the same run;
- **nearest neighbours**: leveraged AP takes fresh candidates near the current exemplars,
  found in the exemplars' own columns, which the round has just computed (as on a dense S);
  elsewhere (the refinement of big clusters, the start of the scale search below) by a cheap
  proxy under the Euclidean distance (scikit-learn's ``NearestNeighbors``): the standardised
  trajectories of :mod:`motion.data.standardise` (:func:`trajectory_proxy`) for the HMM and DTW,
  the feature vectors themselves for the DMP and trajectory models;
- **blocks** (rows x columns) for the research sample, the checks, the heatmaps and the
  exemplar refinement, and **pairs** for the preference's median.

A model opts in with a :class:`PairDistances` (``distances(rows, cols)`` and ``pairs(i, j)``).
A scaling that needs each segment's k-th nearest neighbour (the HMM's self-tuning scales) finds
it by :func:`nearest_by_distance`: NN-descent on the model's own distance, started at the
``PROXY_NEIGHBOURS`` nearest by the proxy (measured at 2,400 HMM segments: the proxy's 30
nearest hold 31 % of the true 7; the search finds 99.4 % of the scales exactly, for 11 % of
the pairs). A scale it misses is an upper bound of the true one.

The exemplar refinement (each cluster's exemplar becomes the member most similar to the
others, Frey & Dueck) is exact for clusters of up to ``REFINE_MEMBERS`` members; a bigger
cluster picks among its current exemplar and the ``REFINE_CANDIDATES`` members nearest its
proxy mean, judged by ``REFINE_JUDGES`` random members (a cluster of 1,000 would otherwise need
a million distances).

Measured against every pair in benchmarks/results/candidate_pairs.md.
"""

from __future__ import annotations

import uuid
from collections.abc import Iterator
from contextlib import contextmanager
from typing import TYPE_CHECKING

import numpy as np

from motion.data.standardise import Standardiser, standardised_trajectory
from motion.settings import check_preference
from motion.similarity.column_memo import MEMO
from motion.similarity.pair_distances import EuclideanPairs, PairDistances, RunnerPairs
from motion.similarity.pair_preference import preference_from_pairs, random_pair_indices

if TYPE_CHECKING:
    from sklearn.neighbors import NearestNeighbors

    from motion.similarity.parallel import BlockRunner

PROXY_NEIGHBOURS = 30  # each segment's nearest by the proxy: where the search starts
DESCENT_NEIGHBOURS = 20  # neighbours per segment in the search's rounds
DESCENT_ROUNDS = 6  # rounds of the search (NN-descent; it stops when one finds no new pair)
REFINE_MEMBERS = 100  # clusters up to this size are refined exactly
REFINE_CANDIDATES = 30  # bigger ones: their exemplar and this many members near the mean
REFINE_JUDGES = 200  # ... judged by this many random members
PROXY_FRAMES = 20  # frames of the proxy trajectories (x channels: the proxy's dimension)
ROWS_PER_BLOCK = 5_000  # rows per block of a column computation (memory: rows x m x samples)
# query-segment pairs per nearest-neighbour task (proxy_neighbours): at 100,000 segments 200
# queries, a fraction of a second against a 50-dimensional proxy
NEIGHBOUR_PAIRS_PER_TASK = 20_000_000


class CandidatePairs:
    """The similarity s = -d / sqrt(scale_i scale_j) (``scales`` None: s = -d) of a
    :class:`PairDistances`, computed for the asked pairs only, with ``proxy`` (n, p) the
    feature vectors whose Euclidean neighbours stand in for the nearest by ``d``;
    ``keep_unscaled``: a sample of it (:meth:`motion.similarity.matrices.Similarity.subset`) keeps
    the unscaled distances too (the HMM's experiments compare scalings on them); ``features`` (n,
    d) the Euclidean vectors behind it where the model has them (K-means and the library read
    them), else None. Leveraged AP
    reads it as a :class:`motion.ap.leveraged.ColumnSource`; ``shape`` is (n, n) as a matrix's
    (nothing of that size is held)."""

    def __init__(
        self,
        pairs: PairDistances,
        proxy: np.ndarray,
        scales: np.ndarray | None = None,
        keep_unscaled: bool = False,
        features: np.ndarray | None = None,
    ):
        proxy = np.asarray(proxy, dtype=float)
        if proxy.ndim != 2 or len(proxy) != pairs.n:
            raise ValueError(f"the proxy must be ({pairs.n}, p), got shape {proxy.shape}")
        if pairs.n < 2:
            raise ValueError(f"candidate pairs need at least 2 segments, got {pairs.n}")
        self.pairs_source = pairs
        self.proxy = proxy
        self.scales = None if scales is None else np.asarray(scales, dtype=float)
        self.keep_unscaled = keep_unscaled
        self.features = features
        self.n = pairs.n
        self._index: NearestNeighbors | None = None
        self._exemplars: tuple[np.ndarray, np.ndarray] | None = None  # the last exemplars' S
        self._columns: tuple[np.ndarray, np.ndarray] | None = None  # the last columns' S
        self.computed_columns = 0  # columns computed (not copied) so far
        # what the per-process memo of whole columns knows these pairs by (every copy of them
        # loaded from the store too: motion.similarity.column_memo)
        self.key = uuid.uuid4().hex

    @property
    def shape(self) -> tuple[int, int]:
        return (self.n, self.n)

    def __getstate__(self) -> dict:
        # the caches are rebuilt where the value is read; a runner stays where it was opened
        state = {**self.__dict__, "_index": None, "_exemplars": None, "_columns": None}
        if isinstance(self.pairs_source, RunnerPairs):
            state["pairs_source"] = self.pairs_source.inner
        return state

    @contextmanager
    def computed_by(self, runner: BlockRunner | None) -> Iterator[CandidatePairs]:
        """Within the ``with`` block, asks of PAIRS_PER_TASK pairs or more are computed by
        ``runner`` (:class:`RunnerPairs`; None: here, as outside it)."""
        if runner is None:
            yield self
            return
        inner = self.pairs_source
        self.pairs_source = RunnerPairs(inner, runner)
        try:
            yield self
        finally:
            self.pairs_source = inner

    # -- distances and similarities --------------------------------------------------------

    def unscaled(self, rows: np.ndarray, cols: np.ndarray) -> np.ndarray:
        """The distances d (R, C) before the scaling: the columns the memo keeps read from it
        (:mod:`motion.similarity.column_memo`), the others computed."""
        rows, cols = np.asarray(rows, int), np.asarray(cols, int)
        known = MEMO.known(self.key, cols) if self._memoised else {}
        if not known:
            return self.pairs_source.distances(rows, cols)
        d = np.empty((len(rows), len(cols)))
        todo = np.array([int(c) not in known for c in cols], dtype=bool)
        for j in np.flatnonzero(~todo):
            d[:, j] = known[int(cols[j])][rows]
        if todo.any():
            d[:, todo] = self.pairs_source.distances(rows, cols[todo])
        return d

    def memoise(self, columns: np.ndarray) -> None:
        """Compute the whole columns ``columns`` the memo does not keep yet and keep them, where
        they fit in it (else nothing: they are computed when asked, as without it); first the
        same for the candidate pairs these distances are made of (the fused model's
        components)."""
        components = getattr(self.pairs_source, "memoise", None)
        if components is not None:
            components(columns)
        if not self._memoised:
            return
        columns = np.asarray(columns, int)
        known = MEMO.known(self.key, columns)
        fresh = np.array([c for c in columns if int(c) not in known], dtype=int)
        if not len(fresh) or not MEMO.room_for(self.key, 8 * self.n * len(fresh)):
            return
        values = np.empty((len(fresh), self.n))
        for start in range(0, self.n, ROWS_PER_BLOCK):
            rows = np.arange(start, min(self.n, start + ROWS_PER_BLOCK))
            values[:, rows] = self.pairs_source.distances(rows, fresh).T
        MEMO.keep(self.key, fresh, values)

    @property
    def _memoised(self) -> bool:
        """Whether these distances are kept in the memo: they opt in (``memoised``), and the
        pairs have a key (pairs stored before there was a memo have none)."""
        source = getattr(self.pairs_source, "inner", self.pairs_source)  # RunnerPairs: its inner
        return getattr(source, "memoised", False) and hasattr(self, "key")

    def block(self, rows: np.ndarray, cols: np.ndarray) -> np.ndarray:
        """The similarities (R, C), float64; 0 where a row is its column."""
        rows, cols = np.asarray(rows, int), np.asarray(cols, int)
        return self.similarities(self.unscaled(rows, cols), rows, cols)

    def similarities(self, d: np.ndarray, rows: np.ndarray, cols: np.ndarray) -> np.ndarray:
        """The similarities (R, C) of the unscaled distances ``d`` (R, C) of ``rows`` and
        ``cols``; a distance below 0 (sampling noise:
        :func:`motion.models.hmm.distance.scale_distances`) counts as 0."""
        d = np.maximum(d, 0.0)
        if self.scales is not None:
            d = d / np.sqrt(np.outer(self.scales[rows], self.scales[cols]))
        S = -d
        S[rows[:, None] == cols[None, :]] = 0.0
        return S

    def pair_similarities(self, i: np.ndarray, j: np.ndarray) -> np.ndarray:
        """The similarities (P,) of the pairs (i[p], j[p])."""
        i, j = np.asarray(i, int), np.asarray(j, int)
        d = np.maximum(self.pairs_source.pairs(i, j), 0.0)
        if self.scales is not None:
            d = d / np.sqrt(self.scales[i] * self.scales[j])
        return np.where(i == j, 0.0, -d)

    def random_pairs(self, count: int, seed: int) -> np.ndarray:
        """The similarities of ``count`` random pairs of distinct segments (seeded)."""
        rng = np.random.default_rng(seed)
        return self.pair_similarities(*random_pair_indices(self.n, count, rng))

    # -- the ColumnSource of leveraged AP --------------------------------------------------

    def columns(self, columns: np.ndarray, dtype) -> np.ndarray:
        """The (n, m) similarities to ``columns`` (increasing). The columns the previous call
        computed are copied, not computed again: leveraged AP's rounds share most of their
        candidates (the exemplars and the points near them). It keeps that previous (n, m)
        array until the next call, when AP's messages of the round before are already gone."""
        columns = np.asarray(columns, int)
        S = np.empty((self.n, len(columns)), dtype)
        todo = np.ones(len(columns), dtype=bool)
        if self._columns is not None and self._columns[1].dtype == dtype:
            known, values = self._columns
            where = np.minimum(np.searchsorted(known, columns), len(known) - 1)
            todo = known[where] != columns
            S[:, ~todo] = values[:, where[~todo]]
        self._columns = None  # the previous array goes before the next block is computed
        fresh = columns[todo]
        if len(fresh):
            S[:, todo] = self._computed(fresh, dtype)
        self._columns = (columns, S)
        self.computed_columns += len(fresh)
        return S

    def drop_cache(self) -> None:
        """Let go of the kept columns (n x m) and exemplar columns, e.g. after leveraged AP."""
        self._columns = self._exemplars = None

    def _computed(self, columns: np.ndarray, dtype) -> np.ndarray:
        """The (n, m) similarities to ``columns``, computed in blocks of rows (whole columns
        into the memo first, where they fit)."""
        self.memoise(columns)
        S = np.empty((self.n, len(columns)), dtype)
        for start in range(0, self.n, ROWS_PER_BLOCK):
            rows = np.arange(start, min(self.n, start + ROWS_PER_BLOCK))
            S[start : start + len(rows)] = self.block(rows, columns)
        return S

    def nearest(self, centres: np.ndarray, q: int):
        """For each centre its q most similar other segments: by its column of the last
        :meth:`columns` where it is one of them (leveraged AP's exemplars are among the
        round's candidates, so their columns are at hand), else by the proxy."""
        centres = [int(c) for c in centres]
        q = min(q, self.n - 1)
        known = {} if self._columns is None else {int(c): k for k, c in enumerate(self._columns[0])}
        unknown = [c for c in centres if c not in known]
        by_proxy = {}
        if unknown:
            runner = getattr(self.pairs_source, "runner", None)  # RunnerPairs: the tasks' runner
            if runner is not None and len(unknown) * self.n >= NEIGHBOUR_PAIRS_PER_TASK:
                found = proxy_neighbours(self.proxy, np.array(unknown), q + 1, runner)
            else:
                _, found = self._neighbours().kneighbors(self.proxy[unknown], q + 1)
            by_proxy = {c: row[row != c][:q] for c, row in zip(unknown, found, strict=True)}
        for centre in centres:
            if centre in known:
                similar = np.array(self._columns[1][:, known[centre]], dtype=float)
                similar[centre] = -np.inf  # not its own neighbour
                yield np.argpartition(-similar, q - 1)[:q]
            else:
                yield by_proxy[centre]

    def assign_and_refine(self, exemplars: np.ndarray, preference: float):
        """As :func:`motion.ap.assignment.assign_to_exemplars` (see the module docstring for the
        refinement of big clusters): labels (n,) and the exemplars in increasing order."""
        exemplars = np.sort(np.asarray(exemplars, int))
        labels = self._nearest_exemplar(exemplars, preference)
        refined = np.empty_like(exemplars)
        rng = np.random.default_rng(0)
        for k, exemplar in enumerate(exemplars):
            members = np.flatnonzero(labels == k)
            refined[k] = self._refined(members, exemplar, preference, rng)
        refined = np.sort(refined)
        return self._nearest_exemplar(refined, preference), refined

    def net_similarity(self, labels, exemplars, preference: float) -> float:
        S = self._exemplar_columns(np.asarray(exemplars, int))
        values = np.array(S[np.arange(self.n), labels], dtype=float)
        values[exemplars] = preference
        return float(values.sum())

    # -- helpers ---------------------------------------------------------------------------

    def _neighbours(self) -> NearestNeighbors:
        if self._index is None:
            self._index = _nearest_neighbour_index(self.proxy)
        return self._index

    def _exemplar_columns(self, exemplars: np.ndarray) -> np.ndarray:
        """The (n, K) float64 similarities to ``exemplars`` (kept for the next call with the
        same exemplars: the relabelling, then the net similarity, read them)."""
        if self._exemplars is None or not np.array_equal(self._exemplars[0], exemplars):
            self._exemplars = (exemplars.copy(), self._computed(exemplars, np.float64))
        return self._exemplars[1]

    def _nearest_exemplar(self, exemplars: np.ndarray, preference: float) -> np.ndarray:
        columns = np.array(self._exemplar_columns(exemplars), dtype=float)
        columns[exemplars, np.arange(len(exemplars))] = preference
        labels = np.argmax(columns, axis=1)
        labels[exemplars] = np.arange(len(exemplars))
        return labels

    def _refined(self, members, exemplar, preference, rng) -> int:
        if len(members) <= REFINE_MEMBERS:
            candidates = judges = members
        else:
            centre = self.proxy[members].mean(axis=0)
            near = members[np.argsort(((self.proxy[members] - centre) ** 2).sum(axis=1))]
            candidates = np.unique(np.concatenate([[exemplar], near[:REFINE_CANDIDATES]]))
            judges = np.sort(rng.choice(members, min(REFINE_JUDGES, len(members)), replace=False))
        block = self.block(judges, candidates)
        block[judges[:, None] == candidates[None, :]] = preference
        return int(candidates[np.argmax(block.sum(axis=0))])


def local_scales(
    pairs: PairDistances,
    proxy: np.ndarray,
    neighbour: int,
    candidates: int = PROXY_NEIGHBOURS,
    rounds: int = DESCENT_ROUNDS,
) -> np.ndarray:
    """(n,) each segment's distance to its ``neighbour``-th nearest other segment, as found by
    :func:`nearest_by_distance` (see the module docstring). As
    :func:`motion.models.hmm.distance.scale_distances`: a scale of 0 (a duplicate) becomes the
    smallest positive one."""
    neighbour = min(neighbour, pairs.n - 1)
    _, distances = nearest_by_distance(pairs, proxy, neighbour, candidates, rounds)
    return floored_scales(distances[:, neighbour - 1])


def floored_scales(scales: np.ndarray) -> np.ndarray:
    """Local ``scales`` (n,) with each 0 (a duplicate's) raised to the smallest positive one
    (all 0: 1, nothing to scale)."""
    positive = scales[scales > 0]
    floor = positive.min() if positive.size else 1.0
    return np.where(scales > 0, scales, floor)


def nearest_by_distance(
    pairs: PairDistances,
    proxy: np.ndarray,
    k: int,
    candidates: int = PROXY_NEIGHBOURS,
    rounds: int = DESCENT_ROUNDS,
) -> tuple[np.ndarray, np.ndarray]:
    """Each segment's ``k`` nearest other segments by the distance of ``pairs``, without all
    n² of them: (indices (n, K), distances (n, K)) in increasing distance, K = max(k,
    DESCENT_NEIGHBOURS) (at most n - 1).

    The start: each segment's ``candidates`` nearest by the ``proxy`` (n, p), at their exact
    distances. Then ``rounds`` rounds of NN-descent (Dong, Charikar & Li 2011): each segment
    is compared with its neighbours' neighbours, and a pair found close enters the lists of
    both segments. A round costs at most n K² distances; a pair is computed once."""
    n = pairs.n
    width = min(max(k, DESCENT_NEIGHBOURS), n - 1)
    start = min(max(candidates, width), n - 1)
    found = proxy_neighbours(proxy, np.arange(n), start + 1, getattr(pairs, "runner", None))
    rows, cols = np.repeat(np.arange(n), start + 1), found.ravel()
    seen = np.zeros(0, dtype=np.int64)  # the pairs computed, as codes min * n + max
    indices = np.zeros((n, 0), dtype=int)
    distances = np.zeros((n, 0))
    for _ in range(rounds + 1):
        a, b = np.minimum(rows, cols), np.maximum(rows, cols)
        codes = np.setdiff1d(np.unique(a[a != b] * n + b[a != b]), seen, assume_unique=True)
        if not len(codes):
            break
        seen = np.union1d(seen, codes)
        a, b = codes // n, codes % n
        d = np.maximum(pairs.pairs(a, b), 0.0)
        indices, distances = _merged(indices, distances, a, b, d, width)
        # next: each segment against its neighbours' neighbours
        rows = np.repeat(np.arange(n), width * width)
        cols = indices[indices].reshape(n, -1).ravel()
    return indices, distances


def _merged(indices, distances, a, b, d, width):
    """The neighbour lists (n, width) of ``indices``/``distances`` with the new pairs (a, b)
    at distance d entered into both segments' lists, the nearest kept."""
    n = len(indices)
    rows = np.concatenate([np.repeat(np.arange(n), indices.shape[1]), a, b])
    cols = np.concatenate([indices.ravel(), b, a])
    values = np.concatenate([distances.ravel(), d, d])
    order = np.lexsort((values, rows))
    rows, cols, values = rows[order], cols[order], values[order]
    rank = np.arange(len(rows)) - np.searchsorted(rows, rows)  # place within its row
    keep = rank < width
    merged = np.empty((n, width), dtype=int)
    nearest = np.empty((n, width))
    merged[rows[keep], rank[keep]] = cols[keep]
    nearest[rows[keep], rank[keep]] = values[keep]
    return merged, nearest


def euclidean_candidate_pairs(features: np.ndarray, squared: bool = False) -> CandidatePairs:
    """Candidate pairs of -||x_i - x_j|| (squared if asked) between ``features`` (n, d), which
    are also the proxy and the similarity's feature vectors."""
    return CandidatePairs(EuclideanPairs(features, squared), features, features=features)


def proxy_neighbours(
    proxy: np.ndarray, queries: np.ndarray, k: int, runner: BlockRunner | None = None
) -> np.ndarray:
    """(len(queries), k) the indices of each query segment's ``k`` nearest segments by the
    ``proxy`` (n, p), nearest first (the segment itself among them), by scikit-learn's
    nearest-neighbour index. ``runner`` (e.g. Dask workers, :mod:`motion.similarity.parallel`):
    blocks of about NEIGHBOUR_PAIRS_PER_TASK query-segment pairs as tasks, each on the same index of
    the same proxy (scattered once), so the same neighbours as here; asks of fewer pairs run
    here (a task's round trip and index would cost more)."""
    queries = np.asarray(queries, int)
    n = len(proxy)
    if runner is None or len(queries) * n < NEIGHBOUR_PAIRS_PER_TASK:
        return _nearest_neighbour_index(proxy).kneighbors(proxy[queries], k)[1]
    per_task = max(1, NEIGHBOUR_PAIRS_PER_TASK // n)
    tasks = [queries[start : start + per_task] for start in range(0, len(queries), per_task)]
    return np.vstack(runner.run(_neighbours_task, tasks, (proxy, k)))


def _neighbours_task(queries: np.ndarray, proxy: np.ndarray, k: int) -> np.ndarray:
    """One runner task of :func:`proxy_neighbours`."""
    return _nearest_neighbour_index(proxy).kneighbors(proxy[queries], k)[1]


def _nearest_neighbour_index(points: np.ndarray) -> NearestNeighbors:
    """scikit-learn's nearest-neighbour index of ``points`` (n, p). Imported here: a library
    that only recognises (motion.library) loads the models' modules, and this one, but never
    scikit-learn."""
    from sklearn.neighbors import NearestNeighbors

    return NearestNeighbors().fit(points)


def trajectory_proxy(segments, n_frames: int = PROXY_FRAMES) -> np.ndarray:
    """(n, n_frames x C): each segment's trajectory resampled to ``n_frames`` frames, each
    channel standardised over the data set, flattened (the proxy of the module docstring)."""
    standardiser = Standardiser.fit([s.values for s in segments])
    return np.stack(
        [standardised_trajectory(s.values, standardiser, n_frames).ravel() for s in segments]
    )


def pairs_preference(source: CandidatePairs, preference, seed: int = 0) -> float:
    """One preference for every point of candidate pairs: a number as it is; ``"median"`` (or
    ``"min"``) the median (the smallest) of the similarities of MEDIAN_PAIRS random pairs."""
    return preference_from_pairs(
        check_preference(preference),
        source.n,
        source.pair_similarities,
        np.random.default_rng(seed),
    )
