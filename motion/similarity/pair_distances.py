"""A model's distances for asked pairs (:class:`PairDistances`, what candidate pairs compute
with) and the general ones: Euclidean between feature vectors, a dense matrix, and any of them
cut into tasks for a runner (:class:`RunnerPairs`)."""

from __future__ import annotations

from typing import TYPE_CHECKING, Protocol

import numpy as np
from scipy.spatial.distance import cdist

if TYPE_CHECKING:
    from motion.similarity.parallel import BlockRunner

PAIRS_PER_TASK = 100_000  # distances per task sent to a runner (HMM: about 2 s of one core)


class PairDistances(Protocol):
    """A model's distances for asked pairs: ``n`` segments; ``distances(rows, cols)`` (R, C)
    between the segments ``rows`` and ``cols`` (0 where a row is its column); ``pairs(i, j)``
    (P,) for the pairs (i[p], j[p]). Symmetric, non-negative up to sampling noise."""

    n: int

    def distances(self, rows: np.ndarray, cols: np.ndarray) -> np.ndarray: ...

    def pairs(self, i: np.ndarray, j: np.ndarray) -> np.ndarray: ...


class EuclideanPairs:
    """The Euclidean distance (``squared``: its square) between feature vectors ``features``
    (n, d), as :class:`PairDistances`: the DMP and trajectory models' distances, cheap per pair
    but n² of them too many at scale. The vectors are their own exact proxy."""

    def __init__(self, features: np.ndarray, squared: bool = False):
        self.features = np.asarray(features, dtype=float)
        self.squared = squared
        self.n = len(self.features)

    def distances(self, rows: np.ndarray, cols: np.ndarray) -> np.ndarray:
        metric = "sqeuclidean" if self.squared else "euclidean"
        distance = cdist(self.features[rows], self.features[cols], metric)
        distance[np.asarray(rows)[:, None] == np.asarray(cols)[None, :]] = 0.0
        return distance

    def pairs(self, i: np.ndarray, j: np.ndarray) -> np.ndarray:
        squared = ((self.features[i] - self.features[j]) ** 2).sum(axis=1)
        return squared if self.squared else np.sqrt(squared)


class MatrixPairs:
    """A dense distance matrix D (n, n) as :class:`PairDistances` (tests and references)."""

    def __init__(self, distances: np.ndarray):
        self.matrix = np.asarray(distances, dtype=float)
        self.n = len(self.matrix)

    def distances(self, rows: np.ndarray, cols: np.ndarray) -> np.ndarray:
        return self.matrix[np.ix_(rows, cols)].copy()

    def pairs(self, i: np.ndarray, j: np.ndarray) -> np.ndarray:
        return self.matrix[i, j].copy()


class RunnerPairs:
    """The distances of ``inner`` (a :class:`PairDistances`), their computation cut into
    tasks of about PAIRS_PER_TASK pairs run by ``runner`` (:mod:`motion.similarity.parallel`; the
    pipeline's sends them to a Dask cluster, ``inner`` scattered to each worker once). Asks of
    fewer pairs are computed here: a task's round trip would cost more. The distances are those
    of ``inner``: each task computes the same pairs from the same data."""

    def __init__(self, inner: PairDistances, runner: BlockRunner):
        self.inner = inner
        self.runner = runner
        self.n = inner.n

    def distances(self, rows: np.ndarray, cols: np.ndarray) -> np.ndarray:
        rows, cols = np.asarray(rows, int), np.asarray(cols, int)
        if len(rows) * len(cols) < PAIRS_PER_TASK:
            return self.inner.distances(rows, cols)
        per_task = max(1, PAIRS_PER_TASK // max(1, len(cols)))
        tasks = [(rows[start : start + per_task], cols) for start in range(0, len(rows), per_task)]
        return np.vstack(self.runner.run(_distances_task, tasks, (self.inner,)))

    def pairs(self, i: np.ndarray, j: np.ndarray) -> np.ndarray:
        i, j = np.asarray(i, int), np.asarray(j, int)
        if len(i) < PAIRS_PER_TASK:
            return self.inner.pairs(i, j)
        # by the first segment, so that a task scores few segments' samples (HMM: one batch each)
        order = np.argsort(i, kind="stable")
        parts = np.array_split(order, -(-len(i) // PAIRS_PER_TASK))
        found = self.runner.run(_pairs_task, [(i[p], j[p]) for p in parts], (self.inner,))
        d = np.empty(len(i))
        for part, values in zip(parts, found, strict=True):
            d[part] = values
        return d


def _distances_task(task: tuple[np.ndarray, np.ndarray], inner: PairDistances) -> np.ndarray:
    """One runner task: ``inner``'s distances (R, C) of the task's rows and columns."""
    rows, cols = task
    return inner.distances(rows, cols)


def _pairs_task(task: tuple[np.ndarray, np.ndarray], inner: PairDistances) -> np.ndarray:
    """One runner task: ``inner``'s distances (P,) of the task's pairs."""
    i, j = task
    return inner.pairs(i, j)
