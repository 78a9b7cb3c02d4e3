"""Label-free ways to choose the number of groups from AP's preference sweep: each one picks a
point of the sweep (a preference, hence a partition) without the labels.

Every criterion chooses among the sweep's *candidates*: one per number of clusters K in
2 .. n * SILHOUETTE_MAX_CLUSTERS that the sweep found, at the middle grid point of K's widest
run of neighbouring grid points (the paper's stable range; :func:`candidates`). A criterion that
names a K the sweep did not find (the gap statistic, the consensus) takes the candidate with the
nearest K (ties: the wider run).

- ``median``: AP at the median similarity (the paper's default; not a sweep point).
- ``silhouette``: the highest silhouette on the distances behind S (Rousseeuw 1987;
  :func:`motion.ap.sweep.silhouette_choice`).
- ``plateau``: the widest run (Frey & Dueck's stable ranges); ties to the higher silhouette.
- ``gap``: the gap statistic with the 1-SE rule (Tibshirani, Walther & Hastie 2001) of K-means
  on the classical-MDS coordinates of the distances (at most :data:`GAP_DIMENSIONS` axes), against
  :data:`GAP_REFERENCES` uniform reference sets in the box of those principal axes (their
  method b), for K = 1 .. :data:`GAP_MAX_K`.
- ``prediction-strength``: Tibshirani & Walther (2005) with AP: the segments split in random
  halves; AP on each half at the candidate's preference scaled by the half's share (the scaling
  that keeps the number of groups, :func:`motion.ap.sweep.preference_for_size`); each test cluster
  of at least two members scored by the share of its pairs that the training half's exemplars
  (nearest by S) also put together; the least over the test clusters, the mean over
  :data:`STRENGTH_SPLITS` splits. The largest K with strength >= :data:`STRENGTH_THRESHOLD`
  wins (else the strongest). A split whose test clusters are all singletons scores 0.
- ``consensus``: evidence accumulation (Fred & Jain 2005) over every model's candidates of one
  data set: the co-association of two segments is the share of those partitions that put them
  together; average linkage on 1 - co-association, cut at the K with the longest lifetime (the
  widest span of merge heights) among 2 .. n/2 (:func:`consensus_k`). The model_consensus
  asset's partition is this one, of the models in its run (:func:`model_consensus`; its form:
  :data:`motion.settings.CONSENSUS_BY_WIDTH`).
- ``silhouette+plateau``: each candidate ranked by silhouette and by run width (1 = best); the
  smallest sum of the two ranks wins, ties to the higher silhouette.

These were stated before they were measured (benchmarks/label_free.py); which one a model uses
is a library default chosen there by a stated rule.
"""

from __future__ import annotations

import warnings
from collections.abc import Sequence
from dataclasses import dataclass, replace

import numpy as np
import pandas as pd
from scipy.cluster.hierarchy import fcluster, linkage
from scipy.spatial.distance import squareform
from sklearn.cluster import KMeans
from sklearn.manifold import ClassicalMDS

from motion.ap.engine import AffinityPropagationWarning, affinity_propagation
from motion.ap.sweep import SILHOUETTE_MAX_CLUSTERS, PreferenceSweep, similarity_distances
from motion.ap.target_k import preference_for_k
from motion.settings import CONSENSUS_BY_WIDTH

CRITERIA = (
    "median",
    "silhouette",
    "plateau",
    "gap",
    "prediction-strength",
    "consensus",
    "silhouette+plateau",
)
GAP_REFERENCES = 10
GAP_DIMENSIONS = 20
GAP_MAX_K = 40
STRENGTH_SPLITS = 5
STRENGTH_THRESHOLD = 0.8


@dataclass(frozen=True)
class Candidate:
    """One number of clusters the sweep found: ``k``, the ``preference`` at the middle grid
    point of its widest run, the run's width in grid ``points``, the ``silhouette`` and the AP
    ``labels`` (n,) there."""

    k: int
    preference: float
    points: int
    silhouette: float
    labels: np.ndarray


def candidates(sweep: PreferenceSweep) -> list[Candidate]:
    """The sweep's candidates (its :func:`levels`), by increasing K, with AP's labels there (the
    sweep must hold its ``labels``)."""
    if sweep.labels is None:
        raise ValueError("this sweep was stored without its labels: run the sweep again")
    preferences = sweep.table["preference"].to_numpy()
    found = []
    for level in levels(sweep).sort_values("n_clusters").to_dict("records"):
        point = int(np.searchsorted(preferences, level["preference"]))
        found.append(
            Candidate(
                int(level["n_clusters"]),
                float(level["preference"]),
                int(level["grid_points"]),
                float(level["silhouette"]),
                np.asarray(sweep.labels[point]),
            )
        )
    return found


def nearest_candidate(found: Sequence[Candidate], k: int) -> Candidate:
    """The candidate whose K is nearest ``k`` (ties: the wider run, then the smaller K)."""
    return min(found, key=lambda c: (abs(c.k - k), -c.points, c.k))


def plateau_choice(found: Sequence[Candidate]) -> Candidate:
    """The widest run; ties to the higher silhouette."""
    return max(found, key=lambda c: (c.points, np.nan_to_num(c.silhouette, nan=-9.0)))


def silhouette_plateau_choice(found: Sequence[Candidate]) -> Candidate:
    """The smallest sum of the silhouette's rank and the run width's rank (1 = best, ties share
    the better rank); ties to the higher silhouette."""
    silhouettes = np.array([np.nan_to_num(c.silhouette, nan=-9.0) for c in found])
    widths = np.array([c.points for c in found])

    def ranks(values: np.ndarray) -> np.ndarray:
        return np.array([1 + int((values > v).sum()) for v in values])

    total = ranks(silhouettes) + ranks(widths)
    best = min(range(len(found)), key=lambda i: (total[i], -silhouettes[i]))
    return found[best]


def mds_coordinates(distances: np.ndarray, at_most: int = GAP_DIMENSIONS) -> np.ndarray:
    """Classical-MDS coordinates (n, d) of a distance matrix, d <= ``at_most`` axes with
    positive eigenvalues (scikit-learn's ``ClassicalMDS``)."""
    n = len(distances)
    mds = ClassicalMDS(n_components=min(at_most, n - 1), metric="precomputed")
    with np.errstate(invalid="ignore"):  # axes of negative eigenvalues: NaN, dropped below
        coords = mds.fit_transform(distances)
    keep = np.asarray(mds.eigenvalues_) > 1e-12 * max(float(np.max(mds.eigenvalues_)), 1e-300)
    return coords[:, keep] if keep.any() else coords[:, :1]


def _log_within(points: np.ndarray, k: int, seed: int) -> float:
    """log W_k: K-means' within-cluster sum of squares (best of 3 starts), as Tibshirani et
    al. define W_k for squared Euclidean distances."""
    if k == 1:
        inertia = float(((points - points.mean(axis=0)) ** 2).sum())
    else:
        inertia = KMeans(k, n_init=3, random_state=seed).fit(points).inertia_
    return float(np.log(max(inertia, 1e-300)))


def gap_k(
    distances: np.ndarray,
    n_references: int = GAP_REFERENCES,
    max_k: int = GAP_MAX_K,
    seed: int = 0,
) -> int:
    """The gap statistic's K (the smallest k with Gap(k) >= Gap(k+1) - s(k+1)) for K-means on
    the MDS coordinates of ``distances`` (n, n), k = 1 .. min(max_k, n // 2)."""
    points = mds_coordinates(distances)
    n = len(points)
    top = max(2, min(max_k, n // 2))
    rng = np.random.default_rng(seed)
    low, high = points.min(axis=0), points.max(axis=0)
    references = [rng.uniform(low, high, size=points.shape) for _ in range(n_references)]
    gaps, spreads = [], []
    for k in range(1, top + 1):
        observed = _log_within(points, k, seed)
        expected = np.array([_log_within(r, k, seed) for r in references])
        gaps.append(expected.mean() - observed)
        spreads.append(expected.std() * np.sqrt(1 + 1 / n_references))
    for k in range(1, top):
        if gaps[k - 1] >= gaps[k] - spreads[k]:
            return k
    return top


def prediction_strength(
    S: np.ndarray,
    preference: float,
    n_splits: int = STRENGTH_SPLITS,
    seed: int = 0,
    **ap_options,
) -> float:
    """Tibshirani & Walther's prediction strength (0 .. 1) of AP at ``preference`` on S (n, n):
    see the module's docstring."""
    n = len(S)
    rng = np.random.default_rng(seed)
    strengths = []
    with warnings.catch_warnings():
        warnings.simplefilter("ignore", AffinityPropagationWarning)
        for _ in range(n_splits):
            order = rng.permutation(n)
            train, test = np.sort(order[: n // 2]), np.sort(order[n // 2 :])
            scaled = {"train": preference * len(train) / n, "test": preference * len(test) / n}
            trained = affinity_propagation(
                S[np.ix_(train, train)], preference=scaled["train"], **ap_options
            )
            tested = affinity_propagation(
                S[np.ix_(test, test)], preference=scaled["test"], **ap_options
            )
            if trained.n_clusters == 0 or tested.n_clusters == 0:
                strengths.append(0.0)
                continue
            exemplars = train[np.asarray(trained.exemplars)]
            predicted = np.argmax(S[np.ix_(test, exemplars)], axis=1)
            worst = None  # a split whose test clusters hold no pair gives no evidence: 0
            for cluster in np.unique(tested.labels):
                members = np.flatnonzero(tested.labels == cluster)
                if len(members) < 2:
                    continue
                same = predicted[members][:, None] == predicted[members][None, :]
                m = len(members)
                share = (same.sum() - m) / (m * (m - 1))
                worst = share if worst is None else min(worst, share)
            strengths.append(0.0 if worst is None else worst)
    return float(np.mean(strengths))


def strength_choice(
    S: np.ndarray, found: Sequence[Candidate], seed: int = 0, **ap_options
) -> tuple[Candidate, dict[int, float]]:
    """The largest K whose prediction strength reaches STRENGTH_THRESHOLD (else the strongest),
    and every candidate's strength by K."""
    strength = {c.k: prediction_strength(S, c.preference, seed=seed, **ap_options) for c in found}
    strong = [c for c in found if strength[c.k] >= STRENGTH_THRESHOLD]
    if strong:
        return max(strong, key=lambda c: c.k), strength
    return max(found, key=lambda c: (strength[c.k], -c.k)), strength


@dataclass(frozen=True)
class Consensus:
    """Evidence accumulation (Fred & Jain 2005) over ``n_partitions`` partitions of the same n
    segments. ``together`` (n, n): the share of the partitions that put two segments in one
    group (1 on the diagonal); ``tree``: scipy's average-linkage matrix (n - 1, 4) of
    1 - together; ``n_clusters`` and ``labels`` (n,): the cut of the longest lifetime (the
    widest span of merge heights) among 2 .. n/2 clusters; ``lifetimes``:
    DataFrame(n_clusters, lifetime) for those K, longest first (the consensus's levels)."""

    together: np.ndarray
    tree: np.ndarray
    n_clusters: int
    labels: np.ndarray
    lifetimes: pd.DataFrame
    n_partitions: int

    @classmethod
    def one_group(cls, n: int) -> Consensus:
        """All n segments in one group: the answer when there is no partition to combine."""
        return cls(
            np.ones((n, n)),
            np.empty((0, 4)),
            1,
            np.zeros(n, dtype=int),
            pd.DataFrame({"n_clusters": [1], "lifetime": [0.0]}),
            0,
        )

    def cut(self, k: int) -> np.ndarray:
        """The tree's labels (n,), 0..k-1, cut at ``k`` clusters (one group without a tree)."""
        if not len(self.tree):
            return np.zeros(len(self.labels), dtype=int)
        return fcluster(self.tree, k, criterion="maxclust") - 1

    @property
    def exemplars(self) -> np.ndarray:
        """One exemplar per cluster: the member the partitions group most often with the
        cluster's other members (:func:`exemplars_of` on ``together``)."""
        return exemplars_of(self.together, self.labels)


def consensus(partitions: Sequence[np.ndarray]) -> Consensus:
    """The :class:`Consensus` of ``partitions`` (each (n,) labels of the same segments)."""
    labels = np.stack([np.asarray(p) for p in partitions])
    n = labels.shape[1]
    together = np.zeros((n, n))
    for row in labels:
        together += row[:, None] == row[None, :]
    together /= len(labels)
    distance = 1.0 - together
    np.fill_diagonal(distance, 0.0)
    tree = linkage(squareform(distance, checks=False), method="average")
    heights = tree[:, 2]  # n - 1 merges, increasing; K clusters live in [h[n-K-1], h[n-K])
    top = max(2, int(n * SILHOUETTE_MAX_CLUSTERS))
    lifetimes = {k: heights[n - k] - heights[n - k - 1] for k in range(2, min(top, n - 1) + 1)}
    if not lifetimes:  # two segments: the only cuts are both apart or one group
        lifetimes = {min(2, n): 0.0}
    best = max(lifetimes, key=lambda k: (lifetimes[k], -k))
    table = pd.DataFrame({"n_clusters": list(lifetimes), "lifetime": list(lifetimes.values())})
    table = table.sort_values(["lifetime", "n_clusters"], ascending=[False, True])
    found = Consensus(
        together, tree, best, np.zeros(n, dtype=int), table.reset_index(drop=True), len(labels)
    )
    return replace(found, labels=found.cut(best))


def consensus_k(partitions: Sequence[np.ndarray]) -> tuple[int, np.ndarray]:
    """The K and labels (n,) of :func:`consensus` over ``partitions``."""
    found = consensus(partitions)
    return found.n_clusters, found.labels


def sweep_partitions(
    sweep: PreferenceSweep, by_width: bool = CONSENSUS_BY_WIDTH
) -> list[np.ndarray]:
    """The partitions (each (n,) labels) of ``sweep`` with 2 .. n/2 clusters that a consensus
    combines: with ``by_width``, AP's partition at every grid point (a level counts as often as
    its run is wide: a wide level is a stable one); without, one per level
    (:func:`candidates`)."""
    if not by_width:
        return [c.labels for c in candidates(sweep)]
    if sweep.labels is None:
        raise ValueError("this sweep was stored without its labels: run the sweep again")
    n = sweep.labels.shape[1]
    counts = sweep.table["n_clusters"].to_numpy()
    return [
        np.asarray(labels)
        for labels, k in zip(sweep.labels, counts, strict=True)
        if 2 <= k <= n * SILHOUETTE_MAX_CLUSTERS
    ]


def model_consensus(
    sweeps: dict[str, PreferenceSweep], by_width: bool = CONSENSUS_BY_WIDTH
) -> Consensus | None:
    """The :func:`consensus` of every model's sweep partitions (:func:`sweep_partitions`), the
    models' sweeps of the same segments in the same order; None when no sweep found a
    partition of 2 .. n/2 clusters (too few segments, or all alike).

    ``by_width`` counts each sweep's partition at every grid point, so a level weighs by its
    width; without it (the library default, :data:`motion.settings.CONSENSUS_BY_WIDTH`, chosen
    by a stated rule in benchmarks/results/consensus.md) one partition per level counts. Each
    form fails where the other holds: one sweep of four well-separated blobs gives 11 groups
    by level (the sweep's many fine levels outnumber its few coarse ones) and 4 by grid point;
    LASA multi and PenDigits give 2 groups by grid point (their coarse levels are wide) and
    10 and 25 by level."""
    widths = {m: s.labels.shape[1] for m, s in sweeps.items() if s.labels is not None}
    if len(set(widths.values())) > 1:
        raise ValueError(f"the sweeps hold partitions of different segments: {widths}")
    partitions = [p for sweep in sweeps.values() for p in sweep_partitions(sweep, by_width)]
    return consensus(partitions) if partitions else None


def choose(
    criterion: str,
    S: np.ndarray,
    sweep: PreferenceSweep,
    found: Sequence[Candidate],
    consensus: int | None = None,
    seed: int = 0,
    **ap_options,
) -> tuple[float | str, dict]:
    """The preference ``criterion`` (one of :data:`CRITERIA`) chooses on S (n, n) and its
    sweep's candidates ``found``, and what it measured on the way (for the report).
    ``consensus``: the K of :func:`consensus_k` over the data set's models (needed for
    'consensus')."""
    if criterion == "median":
        return "median", {}
    if not found:  # no partition of 2 .. n/2 clusters: nothing to choose among
        return "median", {"note": "no candidate"}
    if criterion == "silhouette":
        choice = sweep.silhouette
        return choice.preference, {"k": choice.n_clusters}
    if criterion == "plateau":
        pick = plateau_choice(found)
    elif criterion == "silhouette+plateau":
        pick = silhouette_plateau_choice(found)
    elif criterion == "gap":
        k = gap_k(similarity_distances(S), seed=seed)
        pick = nearest_candidate(found, k)
        return pick.preference, {"k": pick.k, "criterion_k": k}
    elif criterion == "prediction-strength":
        pick, strength = strength_choice(S, found, seed=seed, **ap_options)
        return pick.preference, {"k": pick.k, "strength": strength[pick.k]}
    elif criterion == "consensus":
        if consensus is None:
            raise ValueError("'consensus' needs the data set's consensus K")
        pick = nearest_candidate(found, consensus)
        return pick.preference, {"k": pick.k, "criterion_k": consensus}
    else:
        raise ValueError(f"unknown criterion {criterion!r}; one of {', '.join(CRITERIA)}")
    return pick.preference, {"k": pick.k}


LEVEL_COLUMNS = ("n_clusters", "preference", "preference_low", "preference_high", "grid_points")


def levels(sweep: PreferenceSweep) -> pd.DataFrame:
    """The levels the sweep finds stable, widest first: one row per K in 2 .. n/2 it found, at
    K's widest run of grid points (the paper's stable range): ``n_clusters``, ``preference``
    (the run's middle grid point, where AP gives that level), ``preference_low`` /
    ``preference_high`` (the run's ends), ``grid_points`` (its width), ``silhouette`` and, for
    a sweep with labels, ``ari``. Real motion often has several (2 families, 6 gestures, 24
    variants): each is an answer at its own level."""
    table = sweep.table.reset_index(drop=True)
    n = None if sweep.labels is None else sweep.labels.shape[1]
    rows = []
    preferences = table["preference"].to_numpy()
    widest: dict[int, dict] = {}
    for run in sweep.ranges.to_dict("records"):
        k = int(run["n_clusters"])
        if k >= 2 and (n is None or k <= n * SILHOUETTE_MAX_CLUSTERS):
            if k not in widest or run["n_points"] > widest[k]["n_points"]:
                widest[k] = run
    for k, run in widest.items():
        first = int(np.searchsorted(preferences, run["preference_low"]))
        middle = first + (int(run["n_points"]) - 1) // 2
        row = {
            "n_clusters": k,
            "preference": float(preferences[middle]),
            "preference_low": float(run["preference_low"]),
            "preference_high": float(run["preference_high"]),
            "grid_points": int(run["n_points"]),
            "silhouette": float(table["silhouette"].iloc[middle]),
        }
        if "ari" in table:
            row["ari"] = float(table["ari"].iloc[middle])
        rows.append(row)
    columns = [*LEVEL_COLUMNS, "silhouette"] + (["ari"] if "ari" in table else [])
    found = pd.DataFrame(rows, columns=columns)
    order = found.sort_values(["grid_points", "n_clusters"], ascending=[False, True])
    return order.reset_index(drop=True)


def exemplars_of(S: np.ndarray, labels: np.ndarray) -> np.ndarray:
    """One exemplar per cluster of ``labels`` (n,), 0..K-1: the member with the highest sum
    of similarities to the cluster's members (AP's exemplar criterion at convergence)."""
    found = []
    for cluster in range(int(labels.max()) + 1):
        members = np.flatnonzero(labels == cluster)
        within = S[np.ix_(members, members)].sum(axis=0)
        found.append(int(members[int(np.argmax(within))]))
    return np.asarray(found, dtype=int)


def preference_for_level(S: np.ndarray, sweep: PreferenceSweep | None, k: int, **ap_options):
    """The preference at which AP gives ``k`` clusters: the middle of K's widest run in
    ``sweep`` where it found K, else :func:`motion.ap.target_k.preference_for_k`'s search."""
    if sweep is not None:
        table = levels(sweep)
        found = table[table["n_clusters"] == k]
        if len(found):
            return float(found["preference"].iloc[0])
    return float(preference_for_k(S, k, **ap_options).preference)
