"""The paper's preference sweep as one result: AP over a log-spaced grid of preferences, the
stable ranges of the number of clusters, and AP at the median and minimum preference."""

from __future__ import annotations

from collections.abc import Callable
from dataclasses import dataclass

import numpy as np
import pandas as pd

from motion.affinity import preference_grid, preference_sweep, resolve_preference, stable_ranges
from motion.evaluation import scores


@dataclass(frozen=True)
class NamedPreference:
    """AP at one named preference ('median', 'min'): its value and the clusters it gives."""

    preference: float
    n_clusters: int


@dataclass(frozen=True)
class PreferenceSweep:
    """``table``: DataFrame(preference, n_clusters, converged, iterations[, ari]) in increasing
    preference; ``ranges``: the runs of equal cluster counts
    (:func:`motion.affinity.stable_ranges`); ``median`` and ``min``: AP at those preferences;
    ``grid``: the preferences swept (n_points,)."""

    table: pd.DataFrame
    ranges: pd.DataFrame
    median: NamedPreference
    min: NamedPreference
    grid: np.ndarray

    @property
    def named(self) -> dict[str, NamedPreference]:
        return {"median": self.median, "min": self.min}


def sweep_preferences(
    S: np.ndarray,
    n_points: int,
    truth: np.ndarray | None = None,
    progress: Callable[[str], None] | None = None,
    **ap_options,
) -> PreferenceSweep:
    """AP on similarity ``S`` (n, n) at ``n_points`` preferences (:func:`preference_grid`),
    with the ARI against ``truth`` (n,) where given; ``ap_options`` as for
    :func:`motion.affinity.affinity_propagation`."""
    grid = preference_grid(S, n_points)
    results = preference_sweep(S, grid, progress=progress, **ap_options)
    table = pd.DataFrame(
        {
            "preference": [p for p, _ in results],
            "n_clusters": [r.n_clusters for _, r in results],
            "converged": [r.converged for _, r in results],
            "iterations": [r.n_iter for _, r in results],
        }
    )
    if truth is not None:
        table["ari"] = [
            scores(r.labels, truth)["ari"] if r.n_clusters else np.nan for _, r in results
        ]
    ranges = pd.DataFrame(
        stable_ranges(table["preference"].to_numpy(), table["n_clusters"].to_numpy())
    )
    named = {}
    for name in ("median", "min"):
        value = float(resolve_preference(S, name)[0])
        result = preference_sweep(S, [value], **ap_options)[0][1]
        named[name] = NamedPreference(value, result.n_clusters)
    return PreferenceSweep(table, ranges, named["median"], named["min"], grid)
