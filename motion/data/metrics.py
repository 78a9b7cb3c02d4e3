"""Comparing a clustering with ground-truth classes (evaluation only; clustering never sees them).

- :func:`confusion_table`: the paper's Table I: rows = found clusters, named by their exemplar's
  class (or the majority class when a method has no exemplars), columns = true classes, each
  column normalised to sum to 1 (the share of a class that went to each cluster).
- :func:`scores`: adjusted Rand index, normalised mutual information, purity.
- :func:`compare_partitions`: two clusterings of the same segments side by side (the paper's
  DMP vs. HMM discussion).
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np
import pandas as pd
from sklearn.metrics import adjusted_rand_score, normalized_mutual_info_score
from sklearn.metrics.cluster import contingency_matrix


def relabel(labels) -> np.ndarray:
    """Labels renumbered 0, 1, ... in order of first appearance (a canonical form)."""
    labels = np.asarray(labels)
    _, first_index, inverse = np.unique(labels, return_index=True, return_inverse=True)
    rank = np.argsort(np.argsort(first_index))
    return rank[inverse.ravel()].astype(int)


def purity(labels_pred, labels_true) -> float:
    """Share of points whose cluster's majority class is their own class."""
    counts = contingency_matrix(labels_pred, labels_true)  # (clusters, classes), dense
    return float(counts.max(axis=1).sum() / counts.sum())


def scores(labels_pred, labels_true) -> dict[str, float]:
    """``{'ari', 'nmi', 'purity'}`` of predicted cluster labels against true classes."""
    return {
        "ari": float(adjusted_rand_score(labels_true, labels_pred)),
        "nmi": float(normalized_mutual_info_score(labels_true, labels_pred)),
        "purity": purity(labels_pred, labels_true),
    }


def cluster_names(labels_pred, labels_true, exemplars=None, ids=None) -> list[str]:
    """A name per cluster 0..K-1: its exemplar's class and id, or its majority class."""
    labels_pred, labels_true = np.asarray(labels_pred), np.asarray(labels_true)
    names = []
    for k in range(int(labels_pred.max()) + 1):
        if exemplars is not None:
            exemplar = int(exemplars[k])
            tag = ids[exemplar] if ids is not None else f"#{exemplar}"
            names.append(f"{k}: {labels_true[exemplar]} ({tag})")
        else:
            classes, counts = np.unique(labels_true[labels_pred == k], return_counts=True)
            names.append(f"{k}: {classes[np.argmax(counts)]} (majority)")
    return names


def confusion_table(labels_pred, labels_true, exemplars=None, ids=None) -> pd.DataFrame:
    """The paper's Table I as a DataFrame (K rows, one column per true class, columns sum to 1)."""
    labels_pred, labels_true = np.asarray(labels_pred), np.asarray(labels_true)
    classes = sorted(np.unique(labels_true).tolist())
    n_clusters = int(labels_pred.max()) + 1
    counts = np.zeros((n_clusters, len(classes)))
    for k, c in zip(labels_pred, labels_true, strict=True):
        counts[k, classes.index(c)] += 1
    table = counts / counts.sum(axis=0, keepdims=True)
    return pd.DataFrame(
        table,
        index=pd.Index(cluster_names(labels_pred, labels_true, exemplars, ids), name="cluster"),
        columns=pd.Index(classes, name="class"),
    )


def same_exemplars(exemplars_a, exemplars_b) -> bool:
    """Whether two methods chose exactly the same recordings as exemplars (False when one of
    them has none, e.g. a skipped clustering)."""
    if exemplars_a is None or exemplars_b is None:
        return False
    return set(np.asarray(exemplars_a).tolist()) == set(np.asarray(exemplars_b).tolist())


def grouped_differently(labels_a: np.ndarray, labels_b: np.ndarray) -> np.ndarray:
    """Indices of points not in the cluster of ``labels_b`` that best matches their
    ``labels_a`` cluster (the cluster of b sharing most members with it)."""
    different = []
    for k in np.unique(labels_a):
        members = np.flatnonzero(labels_a == k)
        match = np.bincount(labels_b[members]).argmax()
        different.extend(members[labels_b[members] != match].tolist())
    return np.array(sorted(different), dtype=int)


@dataclass(frozen=True)
class PartitionComparison:
    """Two clusterings a and b of the same n segments: ``contingency`` (K_a, K_b) counts,
    ``ari`` between them, the segment ids ``grouped_differently`` (either way round) and the
    ``exemplars_in_common``."""

    contingency: pd.DataFrame
    ari: float
    grouped_differently: list[str]
    exemplars_in_common: list[str]


def compare_partitions(
    segment_ids, labels_a, exemplars_a, labels_b, exemplars_b, names=("a", "b")
) -> PartitionComparison:
    """Compare labels (n,) and exemplar indices of two clusterings of ``segment_ids`` (n,);
    ``names`` label the contingency table's axes."""
    ids = np.asarray(segment_ids)
    labels_a, labels_b = np.asarray(labels_a), np.asarray(labels_b)
    contingency = pd.crosstab(
        pd.Series(labels_a, name=f"{names[0]} cluster"),
        pd.Series(labels_b, name=f"{names[1]} cluster"),
    )
    differently = sorted(
        set(ids[grouped_differently(labels_a, labels_b)])
        | set(ids[grouped_differently(labels_b, labels_a)])
    )
    shared = sorted(set(ids[exemplars_a]) & set(ids[exemplars_b]))
    return PartitionComparison(contingency, scores(labels_a, labels_b)["ari"], differently, shared)
