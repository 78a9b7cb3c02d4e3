"""The clusters of a set of exemplars, as in Frey & Dueck's reference code, and their net
similarity."""

from __future__ import annotations

import numpy as np


def assign_to_exemplars(
    S: np.ndarray, pref: np.ndarray, exemplars: np.ndarray
) -> tuple[np.ndarray, np.ndarray]:
    """Final clusters from a set of exemplars, as in Frey & Dueck's reference code.

    ``S`` (n, n) similarities whose diagonal is replaced by ``pref`` (n,). Each point joins its
    most similar exemplar; then each cluster's exemplar becomes the member with the largest
    summed similarity to the members, and points are assigned once more. Returns labels (n,)
    and the exemplars (K,) in increasing index order, ``labels[exemplars[k]] == k``.
    """
    exemplars = np.asarray(exemplars)
    labels = _nearest_exemplar(S, pref, exemplars)
    refined = np.empty_like(exemplars)
    for k in range(len(exemplars)):
        members = np.flatnonzero(labels == k)
        block = np.array(S[np.ix_(members, members)], dtype=float)
        np.fill_diagonal(block, pref[members])
        refined[k] = members[np.argmax(block.sum(axis=0))]
    refined = np.sort(refined)
    return _nearest_exemplar(S, pref, refined), refined


def _nearest_exemplar(S: np.ndarray, pref: np.ndarray, exemplars: np.ndarray) -> np.ndarray:
    columns = np.array(S[:, exemplars], dtype=float)
    columns[exemplars, np.arange(len(exemplars))] = pref[exemplars]
    labels = np.argmax(columns, axis=1)
    labels[exemplars] = np.arange(len(exemplars))
    return labels


def net_similarity(S: np.ndarray, pref: np.ndarray, labels: np.ndarray, exemplars) -> float:
    """Sum of each point's similarity to its exemplar, the exemplars counting their preference."""
    chosen = exemplars[labels]
    values = np.array(S[np.arange(len(labels)), chosen], dtype=float)
    values[exemplars] = pref[exemplars]
    return float(values.sum())
