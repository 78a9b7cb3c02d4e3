"""AP for a given number of clusters K: a preference at which AP finds exactly K (bisection
within the exact preference range, then a grid, as R's ``apclusterK``), and the merging of AP's
clusters down to K where no preference gives it."""

from __future__ import annotations

import warnings
from dataclasses import dataclass, replace

import numpy as np

from motion.ap.assignment import net_similarity
from motion.ap.engine import AffinityPropagationWarning, APResult, affinity_propagation
from motion.ap.preference import preference_midpoint, preference_range
from motion.settings import APSettings


@dataclass(frozen=True)
class ClustersForK:
    """What :func:`preference_for_k` found: the ``preference`` and AP's ``result`` there, and
    ``method``, how exactly K was reached: ``"bisection"``, ``"grid"`` (a finer search where
    bisection jumped over K, also at a higher damping), ``"merged"`` (the closest AP result
    above K, its clusters merged down to K as R's ``aggExCluster`` does) or ``"closest"`` (no
    way to K: the result nearest to it; ``reached_k`` says how many). ``merged_from``: the
    number of AP clusters that were merged."""

    preference: float
    result: APResult
    method: str
    merged_from: int | None = None

    @property
    def reached_k(self) -> int:
        return self.result.n_clusters


def preference_for_k(
    S: np.ndarray, k: int, *, max_steps: int = 40, grid_points: int = 16, **ap_options
) -> ClustersForK:
    """A preference at which AP finds exactly ``k`` clusters.

    1. Bisection within the exact preference range (the bounds that give 1 and n clusters), as
       R's ``apclusterK``: geometric in the preference's magnitude when the range is negative.
    2. AP's cluster count is not monotone in the preference, so where bisection jumps over k,
       ``grid_points`` preferences log-spaced across the last bracket (widened 2x each way), at
       the given damping and then at damping 0.95.
    3. Else the closest result with more than k clusters, merged down to k
       (:func:`merge_clusters`).

    Parameters
    ----------
    S : ndarray, shape (n, n)
        The similarity.
    k : int
        The number of clusters, 1..n.
    max_steps : int, default 40
        Bisection steps at most.
    grid_points : int, default 16
        Preferences of the grid of step 2.
    **ap_options
        As for :func:`motion.ap.engine.affinity_propagation`.

    Returns
    -------
    ClustersForK
        The preference, AP's result there and how k was reached ('bisection', 'grid',
        'merged', 'closest'). Warns unless bisection or the grid found k.
    """
    n = S.shape[0]
    if not 1 <= k <= n:
        raise ValueError(f"k must be between 1 and {n}, got {k}")
    p_min, p_max = preference_range(S)
    low, high = p_min, p_max  # clusters(low) ~ 1, clusters(high) ~ n
    tried: list[tuple[float, APResult]] = []

    def run(preference: float, **extra) -> APResult:
        result = affinity_propagation(S, preference=preference, **{**ap_options, **extra})
        tried.append((preference, result))
        return result

    with warnings.catch_warnings():
        warnings.simplefilter("ignore", AffinityPropagationWarning)
        for _ in range(max_steps):
            middle = preference_midpoint(low, high)
            result = run(middle)
            if result.n_clusters == k:
                return ClustersForK(middle, result, "bisection")
            if result.n_clusters < k:
                low = middle
            else:
                high = middle
        if low < 0 and high < 0:
            grid = -np.geomspace(2.0 * abs(low), abs(high) / 2.0, grid_points)
        else:
            grid = np.linspace(low - (high - low), high + (high - low), grid_points)
        for extra in ({}, {"damping": max(0.95, ap_options.get("damping", APSettings.damping))}):
            for preference in grid:
                if run(float(preference), **extra).n_clusters == k:
                    return ClustersForK(float(preference), tried[-1][1], "grid")
    above = [(p, r) for p, r in tried if r.n_clusters > k]
    if above:
        preference, result = min(above, key=lambda pair: pair[1].n_clusters)
        labels, exemplars = merge_clusters(S, result.labels, result.exemplars, k)
        merged = replace(
            result,
            labels=labels,
            exemplars=exemplars,
            net_similarity=net_similarity(S, result.preference, labels, exemplars),
        )
        warnings.warn(
            f"no preference gives exactly {k} clusters (bisection, then {2 * grid_points} grid "
            f"points); merged the {result.n_clusters} clusters at {preference:.6g} down to {k}",
            AffinityPropagationWarning,
            stacklevel=2,
        )
        return ClustersForK(preference, merged, "merged", merged_from=result.n_clusters)
    preference, result = min(tried, key=lambda pair: abs(pair[1].n_clusters - k))
    warnings.warn(
        f"no preference gives exactly {k} clusters and none gives more; returning "
        f"{preference:.6g} with {result.n_clusters}",
        AffinityPropagationWarning,
        stacklevel=2,
    )
    return ClustersForK(preference, result, "closest")


def merge_clusters(
    S: np.ndarray, labels: np.ndarray, exemplars: np.ndarray, k: int
) -> tuple[np.ndarray, np.ndarray]:
    """Merge exemplar-based clusters down to ``k``, as R apcluster's ``aggExCluster``
    (:func:`merging_levels`'s level of ``k`` clusters). ``labels`` (n,) index ``exemplars``
    (K,); returns the same for k clusters, in exemplar index order."""
    levels = list(merging_levels(S, labels, exemplars, k))
    return levels[-1] if levels else (labels, np.asarray(exemplars))


def merging_levels(S: np.ndarray, labels: np.ndarray, exemplars: np.ndarray, k_min: int = 1):
    """The levels of exemplar-based agglomeration (R apcluster's ``aggExCluster``) from the
    clusters given down to ``k_min``: yields (labels (n,), exemplars (K,)) at each of K - 1,
    K - 2, ..., k_min clusters, labels indexing exemplars in exemplar index order.

    At each step the two clusters whose union has the highest mean similarity of its members
    to the union's best exemplar are joined; that exemplar (the member with the largest sum of
    similarities to the others) becomes the joint cluster's. Pair scores are kept between
    steps: a step scores only the pairs with the cluster just made.
    """
    for _, members, best_exemplar in _merges(S, labels, exemplars, k_min):
        yield _level(labels, members, best_exemplar)


def merge_tree(S: np.ndarray, labels: np.ndarray, exemplars: np.ndarray) -> np.ndarray:
    """The merging of :func:`merging_levels` down to one cluster as a SciPy linkage matrix
    (K - 1, 4): the two clusters joined (0..K-1 the given ones in exemplar order, K, K+1, ...
    the joined ones), the height (minus the joined cluster's mean similarity to its exemplar,
    never below an earlier merge's, so that the tree draws as a dendrogram) and how many of
    the given clusters it holds."""
    rows, height = [], -np.inf
    leaves = dict.fromkeys(range(len(exemplars)), 1)
    for (a, b, score, _), _, _ in _merges(S, labels, exemplars, 1):
        height = max(height, -score)
        leaves[len(exemplars) + len(rows)] = leaves[a] + leaves[b]
        rows.append([a, b, height, leaves[a] + leaves[b]])
    return np.array(rows, dtype=float).reshape(-1, 4)


def _merges(S: np.ndarray, labels: np.ndarray, exemplars: np.ndarray, k_min: int):
    """Each merge of the agglomeration: ((a, b, score, size), members after it, the exemplar
    rule)."""
    S = np.asarray(S, dtype=float)
    members = {c: np.flatnonzero(labels == c) for c in range(len(exemplars))}

    def best_exemplar(points: np.ndarray) -> tuple[float, int]:
        block = S[np.ix_(points, points)].copy()
        np.fill_diagonal(block, 0.0)  # a point's similarity to itself is not counted
        sums = block.sum(axis=0)
        best = int(np.argmax(sums))
        return float(sums[best]) / max(len(points) - 1, 1), int(points[best])

    def union_score(a: int, b: int) -> float:
        return best_exemplar(np.concatenate([members[a], members[b]]))[0]

    scores = {(a, b): union_score(a, b) for a in members for b in members if a < b}
    next_id = len(exemplars)
    while len(members) > max(k_min, 1):
        # the highest score, ties to the first pair in the original order (as before)
        a, b = max(scores, key=lambda pair: (scores[pair], -pair[0], -pair[1]))
        score = scores[(a, b)]
        joined = np.sort(np.concatenate([members.pop(a), members.pop(b)]))
        scores = {pair: v for pair, v in scores.items() if a not in pair and b not in pair}
        members[next_id] = joined
        scores.update({(c, next_id): union_score(c, next_id) for c in members if c != next_id})
        next_id += 1
        yield (a, b, score, len(joined)), members, best_exemplar


def _level(labels, members: dict, best_exemplar) -> tuple[np.ndarray, np.ndarray]:
    groups = list(members.values())
    chosen = [best_exemplar(points)[1] if len(points) > 1 else int(points[0]) for points in groups]
    order = np.argsort(chosen)
    new_labels = np.empty(len(labels), dtype=int)
    for new, old in enumerate(order):
        new_labels[groups[old]] = new
    return new_labels, np.array(chosen)[order]
