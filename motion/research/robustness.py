"""The paper's robustness check: cluster a random subset, then the full set."""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np
from sklearn.metrics import adjusted_rand_score

from motion.ap.engine import APResult, affinity_propagation
from motion.settings import SUBSET_FRACTION, SUBSET_SEED, SUBSET_TRIALS


@dataclass(frozen=True)
class SubsetTrial:
    """One trial: ``subset`` (m,) point indices; the subset's AP result; the agreement (ARI) of
    the subset's clusters with the full clustering restricted to the subset; ``survived`` when
    that agreement is perfect and the number of clusters is the same; ``nested`` when the two
    partitions differ only by merges (one refines the other: no cluster is cut across)."""

    subset: np.ndarray
    subset_result: APResult
    ari_with_full: float
    survived: bool
    nested: bool


def subset_then_full(
    S: np.ndarray,
    full_labels: np.ndarray,
    *,
    fraction: float = SUBSET_FRACTION,
    n_trials: int = SUBSET_TRIALS,
    seed: int = SUBSET_SEED,
    **ap_options,
) -> list[SubsetTrial]:
    """Cluster ``n_trials`` random subsets of ``fraction`` of the points with the same AP options
    (a numeric preference keeps its value; "median"/"min" are recomputed on the subset, as a
    user would) and compare each with ``full_labels`` (n,), AP's clusters of all points."""
    if not 0 < fraction < 1:
        raise ValueError(f"fraction must be in (0, 1), got {fraction}")
    n = S.shape[0]
    size = max(2, int(round(fraction * n)))
    rng = np.random.default_rng(seed)
    trials = []
    for _ in range(n_trials):
        subset = np.sort(rng.choice(n, size=size, replace=False))
        options = dict(ap_options)
        if np.ndim(options.get("preference", "median")) == 1:
            options["preference"] = np.asarray(options["preference"])[subset]
        result = affinity_propagation(S[np.ix_(subset, subset)], **options)
        ari = float(adjusted_rand_score(full_labels[subset], result.labels))
        same_count = result.n_clusters == len(np.unique(full_labels[subset]))
        survived = bool(ari > 1 - 1e-12 and same_count)
        nested = refines(full_labels[subset], result.labels) or refines(
            result.labels, full_labels[subset]
        )
        trials.append(SubsetTrial(subset, result, ari, survived, nested))
    return trials


def refines(fine: np.ndarray, coarse: np.ndarray) -> bool:
    """True when every cluster of ``fine`` lies inside a single cluster of ``coarse``."""
    return all(len(np.unique(coarse[fine == k])) == 1 for k in np.unique(fine))
