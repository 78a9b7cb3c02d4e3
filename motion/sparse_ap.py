"""Affinity Propagation on a sparse similarity graph (Frey & Dueck's sparse variant): one
message pair per stored edge, with the dense engine's updates and reports
(:mod:`motion.affinity`)."""

from __future__ import annotations

import warnings

import numpy as np

from motion import _ap_kernels as kernels
from motion.affinity import (
    AffinityPropagationWarning,
    APResult,
    _check_options,
    _pass_messages,
    _report,
    _without_exemplars,
    preference_vector,
)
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
        kernels.sparse_responsibilities(indptr, indices, s, a, r, current_damping)
        kernels.sparse_availabilities(indptr, indices, diagonal, r, a, support, current_damping)

    def exemplar_mask() -> np.ndarray:
        return (a[diagonal] + r[diagonal]) > 0

    run = _pass_messages(step, exemplar_mask, damping, max_iter, convergence_iter, adaptive_damping)
    exemplars = np.flatnonzero(run.mask)
    if _report(run, max_iter):
        return _without_exemplars(n, run, pref)
    labels, exemplars = kernels.sparse_assign(indptr, indices, s, exemplars)
    unassigned = int((labels < 0).sum())
    if unassigned:
        warnings.warn(
            f"{unassigned} point(s) have no edge to any exemplar: label -1",
            AffinityPropagationWarning,
            stacklevel=2,
        )
    total = float(kernels.sparse_net_similarity(indptr, indices, s, labels, exemplars))
    return APResult(
        labels, exemplars, run.n_iter, run.converged, total, pref, run.period, run.damping
    )
