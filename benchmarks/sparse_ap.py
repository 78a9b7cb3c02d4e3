"""Affinity Propagation on a sparse similarity graph (Frey & Dueck's sparse variant): one
message pair per stored edge, with the dense engine's updates and reports
(:mod:`motion.ap.engine`)."""

from __future__ import annotations

import warnings

import numba
import numpy as np

from motion.ap.engine import (
    AffinityPropagationWarning,
    APResult,
    _check_options,
    _pass_messages,
    _report,
    _without_exemplars,
)
from motion.ap.preference import preference_vector
from motion.settings import APSettings


def sparse_affinity_propagation(
    S,
    *,
    preference: str | float | np.ndarray = APSettings.preference,
    damping: float = APSettings.damping,
    max_iter: int = APSettings.max_iter,
    convergence_iter: int = APSettings.convergence_iter,
    adaptive_damping: bool = False,
) -> APResult:
    """AP on a sparse similarity graph (scipy.sparse, n x n): one message pair per stored edge,
    as Frey & Dueck's sparse variant. Pairs without an edge never exchange messages (their
    similarity counts as -inf); the stored diagonal is ignored and the preference used instead.

    ``preference`` "median" / "min" are taken over the stored off-diagonal similarities. A point
    with no edge to any exemplar joins the cluster of its most similar labelled neighbour; one in
    a connected component without exemplar gets label -1 (reported in a warning). Memory: a few
    arrays of one value per edge; no n x n array.
    """
    from scipy import sparse

    if not sparse.issparse(S) or S.shape[0] != S.shape[1]:
        raise ValueError("S must be a square scipy.sparse matrix")
    _check_options(damping, max_iter, convergence_iter)
    graph = sparse.csr_matrix(S, dtype=np.float64, copy=True)
    n = graph.shape[0]
    graph.setdiag(0.0)  # make sure every row stores its diagonal (the preference goes there)
    graph.sort_indices()
    coo = graph.tocoo()
    off = coo.row != coo.col
    if not np.all(np.isfinite(coo.data[off])):
        raise ValueError("S holds NaN or infinite similarities")
    pref = preference_vector(preference, n, lambda: coo.data[off])
    indptr, indices = graph.indptr.astype(np.int64), graph.indices.astype(np.int64)
    rows = np.repeat(np.arange(n), np.diff(indptr))
    diagonal = np.flatnonzero(rows == indices)
    s = graph.data.copy()
    s[diagonal] = pref
    r, a, support = np.zeros_like(s), np.zeros_like(s), np.empty(n)

    def step(current_damping: float) -> None:
        sparse_responsibilities(indptr, indices, s, a, r, current_damping)
        sparse_availabilities(indptr, indices, diagonal, r, a, support, current_damping)

    def exemplar_mask() -> np.ndarray:
        return (a[diagonal] + r[diagonal]) > 0

    run = _pass_messages(step, exemplar_mask, damping, max_iter, convergence_iter, adaptive_damping)
    exemplars = np.flatnonzero(run.mask)
    if _report(run, max_iter):
        return _without_exemplars(n, run, pref)
    labels, exemplars = sparse_assign(indptr, indices, s, exemplars)
    unassigned = int((labels < 0).sum())
    if unassigned:
        warnings.warn(
            f"{unassigned} point(s) have no edge to any exemplar: label -1",
            AffinityPropagationWarning,
            stacklevel=2,
        )
    total = float(sparse_net_similarity(indptr, indices, s, labels, exemplars))
    return APResult(
        labels, exemplars, run.n_iter, run.converged, total, pref, run.period, run.damping
    )


# The message updates on the edges of a CSR graph (compiled, numba), used only here.


@numba.njit(cache=True)
def sparse_responsibilities(indptr, indices, s, a, r, damping):  # pragma: no cover
    """As dense_responsibilities, over the edges of a CSR graph (each row holds its diagonal)."""
    n = len(indptr) - 1
    for i in range(n):
        first = -np.inf
        second = -np.inf
        best = -1
        for e in range(indptr[i], indptr[i + 1]):
            value = a[e] + s[e]
            if value > first:
                second = first
                first = value
                best = e
            elif value > second:
                second = value
        for e in range(indptr[i], indptr[i + 1]):
            competitor = second if e == best else first
            r[e] = damping * r[e] + (1.0 - damping) * (s[e] - competitor)


@numba.njit(cache=True)
def sparse_availabilities(indptr, indices, diagonal, r, a, support, damping):  # pragma: no cover
    """As column_support + dense_availabilities, over the edges of a CSR graph;
    ``diagonal[k]`` is the edge index of (k, k)."""
    n = len(indptr) - 1
    for k in range(n):
        support[k] = 0.0
    for i in range(n):  # rows in order, as the dense column sums
        for e in range(indptr[i], indptr[i + 1]):
            support[indices[e]] += max(r[e], 0.0)
    for k in range(n):  # the diagonal counts as it is, positive or not (as in the dense code)
        e = diagonal[k]
        support[k] += r[e] - max(r[e], 0.0)
    for i in range(n):
        for e in range(indptr[i], indptr[i + 1]):
            k = indices[e]
            if i == k:
                new = support[k] - r[e]
            else:
                new = support[k] - (r[e] if r[e] > 0 else 0.0)
                if new > 0:
                    new = 0.0
            a[e] = damping * a[e] + (1.0 - damping) * new


@numba.njit(cache=True)
def _sparse_nearest(indptr, indices, s, column_to_cluster, labels):  # pragma: no cover
    n = len(indptr) - 1
    for i in range(n):
        best_value = -np.inf
        best = -1
        for e in range(indptr[i], indptr[i + 1]):
            c = column_to_cluster[indices[e]]
            if c >= 0 and s[e] > best_value:
                best_value = s[e]
                best = c
        labels[i] = best
    for k in range(n):
        if column_to_cluster[k] >= 0:
            labels[k] = column_to_cluster[k]


@numba.njit(cache=True)
def _sparse_refine(indptr, indices, s, labels, n_clusters, sizes, exemplars):  # pragma: no cover
    """Per cluster, the member with the largest summed similarity from all members, among the
    members that every member has an edge to (else the exemplar stays)."""
    n = len(indptr) - 1
    total = np.zeros(n)
    count = np.zeros(n, dtype=np.int64)
    for i in range(n):
        c = labels[i]
        if c < 0:
            continue
        for e in range(indptr[i], indptr[i + 1]):
            j = indices[e]
            if labels[j] == c:
                total[j] += s[e]
                count[j] += 1
    best_value = np.full(n_clusters, -np.inf)
    refined = exemplars.copy()
    for j in range(n):  # increasing j: ties go to the lowest index, as numpy's argmax
        c = labels[j]
        if c >= 0 and count[j] == sizes[c] and total[j] > best_value[c]:
            best_value[c] = total[j]
            refined[c] = j
    return refined


def sparse_assign(indptr, indices, s, exemplars):
    """Labels (n,) and refined, sorted exemplars as dense ``assign_to_exemplars`` does, using
    only stored edges (``s`` holds the preferences on the diagonal edges). A point without an
    edge to any exemplar joins its most similar labelled neighbour's cluster; one in a component
    without exemplar stays -1."""
    n = len(indptr) - 1
    column_to_cluster = np.full(n, -1, dtype=np.int64)
    column_to_cluster[exemplars] = np.arange(len(exemplars))
    labels = np.empty(n, dtype=np.int64)
    _sparse_nearest(indptr, indices, s, column_to_cluster, labels)
    sizes = np.bincount(labels[labels >= 0], minlength=len(exemplars))
    refined = np.sort(
        _sparse_refine(
            indptr, indices, s, labels, len(exemplars), sizes, np.asarray(exemplars, dtype=np.int64)
        )
    )
    column_to_cluster[:] = -1
    column_to_cluster[refined] = np.arange(len(refined))
    _sparse_nearest(indptr, indices, s, column_to_cluster, labels)
    _join_through_neighbours(indptr, indices, s, labels)
    return labels, refined


@numba.njit(cache=True)
def _join_through_neighbours(indptr, indices, s, labels):  # pragma: no cover
    """A point with no edge to an exemplar joins the cluster of its most similar labelled
    neighbour, repeatedly, until no unlabelled point touches a labelled one."""
    n = len(indptr) - 1
    changed = True
    while changed:
        changed = False
        for i in range(n):
            if labels[i] >= 0:
                continue
            best_value = -np.inf
            best = -1
            for e in range(indptr[i], indptr[i + 1]):
                j = indices[e]
                if j != i and labels[j] >= 0 and s[e] > best_value:
                    best_value = s[e]
                    best = labels[j]
            if best >= 0:
                labels[i] = best
                changed = True


@numba.njit(cache=True)
def sparse_net_similarity(indptr, indices, s, labels, exemplars):  # pragma: no cover
    total = 0.0
    n = len(indptr) - 1
    for i in range(n):
        if labels[i] < 0:
            continue
        target = exemplars[labels[i]]
        for e in range(indptr[i], indptr[i + 1]):
            if indices[e] == target:
                total += s[e]
    return total
