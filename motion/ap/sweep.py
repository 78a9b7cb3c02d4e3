"""The paper's preference sweep as one result: AP over a log-spaced grid of preferences, the
stable ranges of the number of clusters, AP at the median and minimum preference, and the
label-free choice among the sweep's partitions (the highest silhouette on the similarity).

The silhouette (Rousseeuw 1987) of a partition, computed on the distances behind S, is high when
segments are close to their own cluster and far from the nearest other one; unlike the sweep's
widest stable range (which on LASA picks 5 of 26 groups, ARI 0.17 where the median gives 0.94),
it does not favour the few-cluster end of a log-spaced grid."""

from __future__ import annotations

import hashlib
import warnings
from collections.abc import Callable
from dataclasses import dataclass, replace

import numpy as np
import pandas as pd
from sklearn.metrics import adjusted_rand_score, silhouette_score

from motion.ap.assignment import net_similarity
from motion.ap.engine import AffinityPropagationWarning, APResult, affinity_propagation, all_alike
from motion.ap.preference import (
    Preference,
    preference_midpoint,
    preference_range,
    resolve_preference,
)
from motion.ap.sweep_memory import SWEEP_MEMORY
from motion.ap.target_k import merging_levels
from motion.data.metrics import scores
from motion.settings import (
    PREFERENCE_SAMPLE,
    PREFERENCE_SEED,
    RESAMPLING_FRACTION,
    RESAMPLING_TRIALS,
    SWEEP_POINTS,
)
from motion.similarity.matrices import research_sample

# the silhouette choice considers partitions with 2 .. n * this many clusters: one cluster has
# no silhouette, and near n clusters it rewards singletons
SILHOUETTE_MAX_CLUSTERS = 0.5
# A sweep point whose AP does not converge is run again with adaptive damping
# (``retry_adaptive``); with SWEEP_RETRY_UP_TO (a fraction of n) only when its first answer has at
# most n * that many clusters, since no label-free choice reads more than n/2. Measured with 0.5
# on the seven shared sets by the rule in benchmarks/sweep_retries.py (results/sweep_retries.md):
# 16 % less sweep time (the rule asked 15 %), but on LASA's rocket branch a point that only the
# retry brings to n/2 clusters or fewer changes a level and the criteria's candidates. Not
# adopted: None retries every point.
SWEEP_RETRY_UP_TO: float | None = None
# True: each sweep point's AP starts from the messages of the point before it (the next lower
# preference) instead of from zero. Measured by the rule stated in benchmarks/sweep_warm_start.py
# (results/sweep_warm_start.md): 47 % less sweep time on blocks and NATOPS, but the levels move
# on every model and the label-free choice on four of the twelve. Not adopted: False.
SWEEP_WARM_START = False
LABEL_FREE_POINTS = SWEEP_POINTS  # grid points of the sweep behind ``preference: silhouette``


def preference_grid(S: np.ndarray, n_points: int = SWEEP_POINTS) -> np.ndarray:
    """Preferences (n_points,), increasing, log-spaced in magnitude across the full range.

    Spans from three times below ``p_min`` to just under ``p_max`` (see
    :func:`preference_range`), for similarities that are all negative (distances negated).
    When all similarities are equal (:func:`all_alike`: identical points) there is nothing to
    vary: the grid is that one similarity, where AP gives one cluster.
    """
    alike = all_alike(np.asarray(S))
    if alike is not None:
        return np.array([alike])
    p_min, p_max = preference_range(S)
    if p_min >= 0:
        raise ValueError("preference_grid expects negative similarities (negated distances)")
    # p_max >= 0 happens when two points are identical (or a noisy distance came out < 0)
    high = abs(p_max) / 2.0 if p_max < 0 else abs(p_min) * 1e-4
    low = 3.0 * abs(p_min)
    low = max(low, 2.0 * high)
    return -np.geomspace(low, high, n_points)


def preference_sweep(
    S: np.ndarray,
    preferences: np.ndarray,
    progress=None,
    retry_up_to=None,
    warm_start: bool = False,
    **ap_options,
) -> list[tuple[float, APResult]]:
    """AP at each preference; returns ``[(preference, result), ...]`` in the given order.

    ``progress`` (optional callable) gets a message after every tenth of the preferences.
    ``retry_up_to`` (a number of clusters; None: no limit): with ``retry_adaptive``, a run
    that does not converge is retried only when its answer has at most that many clusters.
    ``warm_start``: each run starts from the final messages (R, A) of the run before it
    instead of from zero (benchmarks/sweep_warm_start.py); the results keep no messages.
    """
    results = []
    messages = None
    step = max(1, len(preferences) // 10)
    if retry_up_to is not None and ap_options.get("retry_adaptive"):
        ap_options = {
            **ap_options,
            "retry_adaptive": lambda first: first.n_clusters <= retry_up_to,
        }
    with warnings.catch_warnings():
        warnings.simplefilter("ignore", AffinityPropagationWarning)  # reported per result
        for number, p in enumerate(preferences, start=1):
            result = affinity_propagation(
                S, preference=p, init_messages=messages, return_messages=warm_start, **ap_options
            )
            if warm_start:
                messages, result = result.messages, replace(result, messages=None)
            results.append((float(p), result))
            if progress is not None and (number % step == 0 or number == len(preferences)):
                progress(f"preference sweep: {number} of {len(preferences)} preferences")
    return results


def stable_ranges(preferences: np.ndarray, n_clusters: np.ndarray) -> list[dict]:
    """Runs of consecutive sweep points with the same number of clusters.

    ``preferences`` (m,) increasing, ``n_clusters`` (m,). Returns one dict per run, in
    preference order: ``n_clusters``, ``preference_low``, ``preference_high`` (the run's first
    and last grid values), ``n_points`` and ``preference_mid`` (the geometric midpoint, the
    value to pick as a default).
    """
    ranges = []
    start = 0
    for i in range(1, len(preferences) + 1):
        if i == len(preferences) or n_clusters[i] != n_clusters[start]:
            low, high = float(preferences[start]), float(preferences[i - 1])
            mid = preference_midpoint(low, high)
            ranges.append(
                {
                    "n_clusters": int(n_clusters[start]),
                    "preference_low": low,
                    "preference_high": high,
                    "preference_mid": mid,
                    "n_points": i - start,
                }
            )
            start = i
    return ranges


@dataclass(frozen=True)
class NamedPreference:
    """AP at one named preference ('median', 'min'): its value and the clusters it gives."""

    preference: float
    n_clusters: int


@dataclass(frozen=True)
class LabelFreeChoice(NamedPreference):
    """The sweep's partition with the highest silhouette: its preference and clusters, the
    silhouette (-1 .. 1) and how stable the choice is: ``range_points`` grid points around it
    give the same number of clusters (of the sweep's ``n_points``)."""

    silhouette: float = float("nan")
    range_points: int = 0
    n_points: int = 0
    # mean ARI between AP on random subsets of the segments (RESAMPLING_FRACTION of them, at
    # the same preference) and the full partition on the same segments: 1 = the groups hold
    stability: float = float("nan")


@dataclass(frozen=True)
class PreferenceSweep:
    """``table``: DataFrame(preference, n_clusters, converged, iterations[, ari]) in increasing
    preference; ``ranges``: the runs of equal cluster counts
    (:func:`stable_ranges`); ``median`` and ``min``: AP at those preferences;
    ``grid``: the preferences swept (n_points,); ``silhouette``: the label-free choice
    (None when no partition of the sweep has 2 .. n/2 clusters). The table's ``silhouette``
    column holds each partition's silhouette (NaN outside that range)."""

    table: pd.DataFrame
    ranges: pd.DataFrame
    median: NamedPreference
    min: NamedPreference
    grid: np.ndarray
    silhouette: LabelFreeChoice | None = None  # None also in sweeps stored before it existed
    # AP's labels at each grid point (m, n) int32, in the table's order (None in sweeps stored
    # before they were kept): the partitions the label-free criteria choose among
    labels: np.ndarray | None = None
    # the swept segments' indices (m,) among the data set's (a research sample); None: every
    # segment, in the data set's order
    segment_indices: np.ndarray | None = None
    # a digest of the S swept (None in sweeps stored before it was kept): see :meth:`is_of`
    digest: str | None = None

    def is_of(self, S: np.ndarray) -> bool:
        """Whether this sweep is of S (n, n) itself: the same matrix, every segment."""
        return (
            self.digest is not None and self.segment_indices is None and self.digest == _digest(S)
        )

    @property
    def named(self) -> dict[str, NamedPreference]:
        named = {"median": self.median, "min": self.min}
        if self.silhouette is not None:
            named["silhouette"] = self.silhouette
        return named


def sweep_preferences(
    S: np.ndarray,
    n_points: int,
    truth: np.ndarray | None = None,
    progress: Callable[[str], None] | None = None,
    **ap_options,
) -> PreferenceSweep:
    """AP over a grid of preferences, with the named and the label-free choices.

    Parameters
    ----------
    S : ndarray, shape (n, n)
        The similarity.
    n_points : int
        Preferences in the log-spaced grid (:func:`preference_grid`).
    truth : ndarray, shape (n,), optional
        True labels: the ARI of each point of the sweep.
    progress : callable, optional
        Called with a message after every tenth of the grid.
    **ap_options
        As for :func:`motion.ap.engine.affinity_propagation`.

    Returns
    -------
    PreferenceSweep
        The table (one row per preference), the stable ranges of the number of clusters, AP at
        the named preferences ('median', 'min') and the silhouette choice (None when no
        partition qualifies). A sweep of the same S and options in this process is read back
        from :data:`SWEEP_MEMORY`, not run again.
    """
    grid = preference_grid(S, n_points)
    retry_up_to = None if SWEEP_RETRY_UP_TO is None else len(S) * SWEEP_RETRY_UP_TO
    warm = SWEEP_WARM_START
    results = SWEEP_MEMORY.get_or_compute(
        ("sweep", _digest(S), grid.tobytes(), _options_key(ap_options), retry_up_to, warm),
        lambda: preference_sweep(
            S, grid, progress=progress, retry_up_to=retry_up_to, warm_start=warm, **ap_options
        ),
    )
    table = pd.DataFrame(
        {
            "preference": [p for p, _ in results],
            "n_clusters": [r.n_clusters for _, r in results],
            "converged": [r.converged for _, r in results],
            "iterations": [r.n_iter for _, r in results],
        }
    )
    distances = similarity_distances(S)
    table["silhouette"] = [partition_silhouette(distances, r.labels) for _, r in results]
    if truth is not None:
        found = [scores(r.labels, truth) if r.n_clusters else {} for _, r in results]
        for key in ("ari", "nmi", "purity"):
            table[key] = [score.get(key, np.nan) for score in found]
    ranges = pd.DataFrame(
        stable_ranges(table["preference"].to_numpy(), table["n_clusters"].to_numpy())
    )
    named = {}
    for name in ("median", "min"):
        value = float(resolve_preference(S, name)[0])
        result = preference_sweep(S, [value], **ap_options)[0][1]
        named[name] = NamedPreference(value, result.n_clusters)
    choice = silhouette_choice(table)
    if choice is not None:
        stability = SWEEP_MEMORY.get_or_compute(
            ("stability", _digest(S), choice.preference, _options_key(ap_options)),
            lambda: resampling_stability(S, choice.preference, **ap_options),
        )
        choice = replace(choice, stability=stability)
    labels = np.stack([r.labels for _, r in results]).astype(np.int32)
    return PreferenceSweep(
        table, ranges, named["median"], named["min"], grid, choice, labels, digest=_digest(S)
    )


def _digest(S: np.ndarray) -> str:
    S = np.ascontiguousarray(S)
    return hashlib.blake2b(S.view(np.uint8), digest_size=16).hexdigest() + str(S.shape)


def _options_key(ap_options: dict) -> tuple:
    return tuple(sorted((name, repr(value)) for name, value in ap_options.items()))


def resampling_stability(
    S: np.ndarray,
    preference: float,
    n_trials: int = RESAMPLING_TRIALS,
    fraction: float = RESAMPLING_FRACTION,
    seed: int = 0,
    **ap_options,
) -> float:
    """How well AP's partition at ``preference`` survives leaving segments out: the mean, over
    ``n_trials`` random subsets of ``fraction`` of the segments, of the ARI between AP on the
    subset (same preference) and the full partition restricted to the subset. NaN below 4
    segments."""
    n = len(S)
    if n < 4:
        return float("nan")
    with warnings.catch_warnings():
        warnings.simplefilter("ignore", AffinityPropagationWarning)
        full = affinity_propagation(S, preference=preference, **ap_options).labels
        rng = np.random.default_rng(seed)
        size = max(2, int(round(fraction * n)))
        agreements = []
        for _ in range(n_trials):
            kept = np.sort(rng.choice(n, size=size, replace=False))
            part = affinity_propagation(
                S[np.ix_(kept, kept)], preference=preference, **ap_options
            ).labels
            agreements.append(adjusted_rand_score(full[kept], part))
    return float(np.mean(agreements))


def similarity_distances(S: np.ndarray) -> np.ndarray:
    """The distances (n, n) behind similarity ``S``: -S symmetrised, 0 on the diagonal and
    never below 0 (the HMM distance's Monte-Carlo estimate can dip below)."""
    distances = np.maximum(-(S + S.T) / 2, 0.0)
    np.fill_diagonal(distances, 0.0)
    return distances


def partition_silhouette(distances: np.ndarray, labels: np.ndarray) -> float:
    """The mean silhouette of ``labels`` (n,) on ``distances`` (n, n); NaN outside 2 .. n *
    SILHOUETTE_MAX_CLUSTERS clusters or when a segment has no cluster (label -1)."""
    n = len(labels)
    k = len(np.unique(labels))
    if (labels < 0).any() or k < 2 or k > n * SILHOUETTE_MAX_CLUSTERS:
        return float("nan")
    return float(silhouette_score(distances, labels, metric="precomputed"))


def silhouette_choice(table: pd.DataFrame) -> LabelFreeChoice | None:
    """The sweep's partition with the highest silhouette, at the middle grid point of the run
    of neighbouring points that give it (same number of clusters, same silhouette): the first
    such point lies next to a change of K, where a slightly different set of segments may
    already give another answer. ``range_points`` counts the neighbouring points with the same
    number of clusters. None if no point has a silhouette."""
    values = table["silhouette"].to_numpy(dtype=float)
    if np.isnan(values).all():
        return None
    best = int(np.nanargmax(values))
    counts = table["n_clusters"].to_numpy()

    def run(same) -> tuple[int, int]:
        low = high = best
        while low > 0 and same(low - 1):
            low -= 1
        while high < len(counts) - 1 and same(high + 1):
            high += 1
        return low, high

    low, high = run(lambda i: counts[i] == counts[best])
    first, last = run(lambda i: counts[i] == counts[best] and abs(values[i] - values[best]) < 1e-12)
    middle = (first + last) // 2
    return LabelFreeChoice(
        preference=float(table["preference"].iloc[middle]),
        n_clusters=int(counts[middle]),
        silhouette=float(values[middle]),
        range_points=high - low + 1,
        n_points=len(counts),
    )


def numeric_preference(
    S: np.ndarray, preference: str | float, n_points: int = LABEL_FREE_POINTS, **ap_options
) -> tuple[str | float, LabelFreeChoice | None]:
    """A preference as :func:`motion.ap.engine.affinity_propagation` takes it, and the label-free
    choice behind it.

    Parameters
    ----------
    S : ndarray, shape (n, n)
        The similarity.
    preference : str or float
        As :func:`motion.settings.check_preference` gives it.
    n_points : int, default SWEEP_POINTS
        Preferences of the sweep behind ``"silhouette"``.
    **ap_options
        As for :func:`motion.ap.engine.affinity_propagation`.

    Returns
    -------
    preference : str or float
        ``"silhouette"`` becomes the preference of the sweep's highest-silhouette partition
        (:func:`silhouette_choice`; the median when no partition qualifies, e.g. n < 4);
        ``"merged"`` becomes the median, where AP starts before :func:`merged_by_silhouette`
        merges; anything else is passed through.
    choice : LabelFreeChoice or None
        The silhouette choice, where ``"silhouette"`` made one.
    """
    asked = Preference.of(preference)
    if not asked.from_sweep:
        return asked.engine_preference, None
    choice = sweep_preferences(S, n_points, **ap_options).silhouette
    return ("median", None) if choice is None else (choice.preference, choice)


@dataclass(frozen=True)
class SizedPreference:
    """A preference for all ``n`` segments (:func:`preference_for_size`): ``value`` what AP
    takes (a mode as text, or a number); ``choice`` the silhouette choice behind it, if one;
    ``sample`` the segments the rule saw (None: all) and ``scale`` the factor n / len(sample)
    its value was multiplied by (1.0 with no sample)."""

    value: str | float
    choice: LabelFreeChoice | None
    sample: np.ndarray | None
    scale: float

    def describe(self, mode: str) -> str:
        """One line for the log, e.g. "preference 'median' chosen on a seeded sample of 500 of
        9,600 segments (-1.2) and scaled by 19.2: -23.04"."""
        if self.sample is None:
            return f"preference {mode!r} chosen on all segments"
        return (
            f"preference {mode!r} chosen on a seeded sample of {len(self.sample):,} of "
            f"{int(round(len(self.sample) * self.scale)):,} segments "
            f"({float(self.value) / self.scale:.4g}) and scaled by n/m = {self.scale:.4g}: "
            f"{float(self.value):.4g}"
        )


def preference_for_size(
    n: int,
    block: Callable[[np.ndarray], np.ndarray],
    preference: str | float,
    sample_size: int = PREFERENCE_SAMPLE,
    seed: int = PREFERENCE_SEED,
    **ap_options,
) -> SizedPreference:
    """A label-free preference that gives the same groups at any number of segments.

    Parameters
    ----------
    n : int
        The number of segments AP clusters.
    block : callable
        ``block(indices)`` -> the similarity (m, m) among the segments ``indices`` (sorted;
        None: all n, without a copy).
    preference : str or float
        As :func:`motion.settings.check_preference` gives it. A number is the user's own and
        is used as it is.
    sample_size, seed : int
        At most ``n <= sample_size`` the rule sees every segment and nothing changes
        (:func:`numeric_preference`); above, it sees a seeded sample of ``sample_size``.
    **ap_options
        As for :func:`motion.ap.engine.affinity_propagation` (the silhouette sweep's AP).

    Returns
    -------
    SizedPreference
        Above ``sample_size`` segments the mode's value on the sample (``median``, ``min``:
        of the sample's similarities; ``silhouette``: the sample's sweep; ``merged``: the
        median, merged later on all) times n / sample_size: AP's gain from a split grows with
        the members it improves, its cost per exemplar is the preference, so scaling the
        preference with n keeps the number of groups the sample has.
    """
    asked = Preference.of(preference)
    if not asked.label_free:
        return SizedPreference(preference, None, None, 1.0)
    if n <= sample_size:
        if not asked.from_sweep:  # 'median', 'min' as they are; 'merged' starts at the median
            return SizedPreference(asked.engine_preference, None, None, 1.0)
        value, choice = numeric_preference(block(None), preference, **ap_options)
        return SizedPreference(value, choice, None, 1.0)
    sample = research_sample(n, sample_size, seed)
    S = np.asarray(block(sample), dtype=float)
    value, choice = numeric_preference(S, preference, **ap_options)
    if isinstance(value, str):  # median or min of the sample's similarities
        value = float(resolve_preference(S, value)[0])
    scale = n / len(sample)
    return SizedPreference(float(value) * scale, choice, sample, scale)


@dataclass(frozen=True)
class MergedChoice:
    """What :func:`merged_by_silhouette` chose: AP's ``result`` at the median preference with
    its clusters merged to ``n_clusters`` (labels, exemplars and net similarity of the merged
    partition; messages and iterations AP's), ``merged_from`` AP's own count and the merged
    partition's ``silhouette``."""

    result: APResult
    n_clusters: int
    merged_from: int
    silhouette: float


def merged_by_silhouette(S: np.ndarray, result: APResult) -> MergedChoice:
    """Label-free: AP's clusters ``result`` (on ``S``) merged exemplar by exemplar, as R
    apcluster's ``aggExCluster`` (:func:`motion.ap.target_k.merging_levels`), and cut at the level
    with the highest silhouette on the distances behind ``S`` among 2 .. n/2 clusters; AP's
    own partition is a candidate too. The partition is AP's as it is when no level has a
    silhouette (fewer than 2 clusters, or n < 4)."""
    distances = similarity_distances(S)
    labels, exemplars = result.labels, np.asarray(result.exemplars)
    best = (partition_silhouette(distances, labels), labels, exemplars)
    if len(exemplars) > 2:
        for level_labels, level_exemplars in merging_levels(S, labels, exemplars, 2):
            value = partition_silhouette(distances, level_labels)
            if value > best[0] or (np.isnan(best[0]) and not np.isnan(value)):
                best = (value, level_labels, level_exemplars)
    value, labels, exemplars = best
    merged = replace(
        result,
        labels=labels,
        exemplars=exemplars,
        net_similarity=net_similarity(S, result.preference, labels, exemplars),
    )
    return MergedChoice(merged, len(exemplars), result.n_clusters, float(value))
