"""The paper's experiments on one data set, and the feature variants that go beyond it.

For a similarity matrix (and, for DMPs, the feature vectors) and the true labels:

- AP at the median and at the minimum preference (the paper's two settings), and AP at the
  median with its clusters merged to the highest silhouette (``ap-merged``, label-free);
- AP at the true number of clusters K (bisection over the preference, as R's apclusterK);
- every baseline of :data:`motion.baselines.registry.BASELINES` at K (HAC, K-means, K-medoids,
  spectral);
- for K-means and K-medoids, how many random restarts reach the best solution consistently.

Feature variants (:data:`FEATURE_VARIANTS`) change how a segment becomes a DMP feature vector:
the paper's weights, weights plus start and goal, channels standardised over the data set
before fitting, other numbers of basis functions, the previous ridge, a first-order phase.
Everything returns plain rows (dicts) for a table.
"""

from __future__ import annotations

import math
import time
from collections.abc import Callable, Sequence
from dataclasses import dataclass, field

import numpy as np
import pandas as pd

from motion.ap.engine import APResult, affinity_propagation
from motion.ap.sweep import merged_by_silhouette
from motion.ap.target_k import preference_for_k
from motion.baselines.clusterers import kmeans, pam_runs
from motion.baselines.registry import Inputs, baselines_for
from motion.data.metrics import scores
from motion.settings import RESTART_POOL, RESTART_TARGET, RESTART_TRIALS, KMeansSettings

# The rows' algorithm names (their MLflow runs' ``algorithm`` tag and the report's rows): AP at
# a named preference ("ap-median"), AP at the true K, and each baseline at the true K
# ("kmeans-true-k"). Every reader builds them with these.
AP_PREFIX = "ap-"
AT_TRUE_K = "-true-k"
AP_AT_TRUE_K = "ap" + AT_TRUE_K


def ap_row(preference: str) -> str:
    """The row of AP at the named ``preference``: 'median' -> 'ap-median'."""
    return AP_PREFIX + preference


def at_true_k(algorithm: str) -> str:
    """The row of ``algorithm`` at the true K: 'kmeans' -> 'kmeans-true-k'."""
    return algorithm + AT_TRUE_K


AP_MEDIAN = ap_row("median")


def clustering_rows(
    S: np.ndarray,
    labels_true: Sequence,
    *,
    features: np.ndarray | None = None,
    ap_options: dict | None = None,
    n_runs: int = KMeansSettings.n_runs,
) -> list[dict]:
    """AP at the median, minimum and true-K preference, AP at the median merged by silhouette
    (:func:`motion.ap.sweep.merged_by_silhouette`), and every baseline at the true K.

    ``S`` (n, n) is the similarity (negative distance); ``features`` (n, d), when given, are
    the Euclidean vectors behind it (needed by HAC-ward and K-means, which are left out
    otherwise; see :func:`motion.baselines.registry.baselines_for`). Each row: algorithm,
    preference, n_clusters, ari, nmi, purity, iterations, converged, seconds, note ("not converged";
    for ap-true-k how K was reached when bisection and the grid search did not reach it, see
    :func:`motion.ap.target_k.preference_for_k`).
    """
    ap_options = dict(ap_options or {})
    k = len(set(labels_true))
    inputs = Inputs.from_similarity(S, features)
    rows = []
    notes: dict[str, str] = {}  # algorithm -> what a reader must know about its row

    def row(algorithm, run: Callable[[], tuple]) -> None:
        """Time ``run`` () -> (labels, n_iter, converged, preference) and add its row."""
        start = time.perf_counter()
        labels, n_iter, converged, preference_used = run()
        seconds = time.perf_counter() - start
        note = [notes.pop(algorithm)] if algorithm in notes else []
        if converged is False and algorithm.startswith(AP_PREFIX):
            note.append("not converged")
        rows.append(
            {
                "algorithm": algorithm,
                "preference": preference_used,
                "n_clusters": int(len(np.unique(labels[labels >= 0]))),
                **scores(labels, labels_true),
                "iterations": n_iter,
                "converged": converged,
                "seconds": seconds,
                "note": "; ".join(note),
            }
        )

    off_diagonal = S[~np.eye(len(S), dtype=bool)]
    at_median: list[APResult] = []  # AP at the median, which the merged row starts from
    for name, value in (("median", np.median(off_diagonal)), ("min", off_diagonal.min())):

        def ap(name=name, value=float(value)):
            result = affinity_propagation(S, preference=value, **ap_options)
            if name == "median":
                at_median.append(result)
            return result.labels, result.n_iter, result.converged, value

        row(ap_row(name), ap)

    def ap_merged():
        choice = merged_by_silhouette(S, at_median[0])
        notes[ap_row("merged")] = (
            f"{choice.merged_from} AP clusters merged to {choice.n_clusters} (silhouette "
            f"{choice.silhouette:.3f})"
        )
        result = choice.result
        return result.labels, result.n_iter, result.converged, float(result.preference[0])

    row(ap_row("merged"), ap_merged)

    def ap_at_k():
        found = preference_for_k(S, k, **ap_options)
        if found.method == "merged":
            notes[AP_AT_TRUE_K] = f"K by merging {found.merged_from} AP clusters"
        elif found.method == "closest":
            notes[AP_AT_TRUE_K] = f"reached K = {found.reached_k}, not {k}"
        return found.result.labels, found.result.n_iter, found.result.converged, found.preference

    row(AP_AT_TRUE_K, ap_at_k)
    for baseline in baselines_for(features is not None):
        given = {"n_runs": n_runs} if "n_runs" in baseline.settings.names() else {}
        settings = baseline.settings(**given)

        def run_baseline(baseline=baseline, settings=settings):
            c = baseline.cluster(inputs, k, settings)
            return c.labels, c.n_iter, c.converged, None

        row(at_true_k(baseline.id), run_baseline)
    return rows


@dataclass(frozen=True)
class Experiments:
    """One model's experiments on one data set: ``rows`` DataFrame (one row per features and
    algorithm: :func:`clustering_rows`' columns and the data set's ``n_true_classes``,
    ``n_segments``), ``restarts`` DataFrame (:func:`restart_rows` per algorithm and start),
    ``notes`` what a reader of the rows must know. All empty for a data set without labels."""

    rows: pd.DataFrame = field(default_factory=pd.DataFrame)
    restarts: pd.DataFrame = field(default_factory=pd.DataFrame)
    notes: tuple[str, ...] = ()


RESTART_LADDER = (1, 2, 5, 10, 20, 50, 100)


def restarts_needed(
    objectives: Sequence[float],
    *,
    target: float = RESTART_TARGET,
    n_trials: int = RESTART_TRIALS,
    ladder: Sequence[int] = RESTART_LADDER,
    seed: int = 0,
    rel_tol: float = 1e-9,
) -> dict:
    """How many restarts a best-of-r method needs to reach its best solution consistently.

    ``objectives`` are the final objectives (lower is better) of independent single-start runs
    (different seeds). The best is the lowest of them; ``p_best`` the share of single runs that
    reach it (within ``rel_tol``). ``restarts_for_target`` is the smallest r with
    1 - (1 - p_best)^r >= ``target``. ``hit_rate_at_<r>`` checks it empirically: the share of
    ``n_trials`` repeated best-of-r trials (r runs drawn from the pool without replacement) that
    reach the best.
    """
    values = np.asarray(objectives, dtype=float)
    best = float(values.min())
    hits = values <= best + rel_tol * max(abs(best), 1.0)
    p_best = float(hits.mean())
    needed = 1 if p_best >= 1 else math.ceil(math.log(1 - target) / math.log(1 - p_best))
    rng = np.random.default_rng(seed)
    result = {
        "pool": len(values),
        "best_objective": best,
        "hits": int(hits.sum()),
        "p_best": p_best,
        "restarts_for_target": needed,
    }
    for r in ladder:
        if r > len(values):
            break
        trials = [
            hits[rng.choice(len(values), size=r, replace=False)].any() for _ in range(n_trials)
        ]
        result[f"hit_rate_at_{r}"] = float(np.mean(trials))
    return result


def restart_rows(
    distances: np.ndarray,
    k: int,
    *,
    features: np.ndarray | None = None,
    pool: int = RESTART_POOL,
    progress: Callable[[str], None] = lambda message: None,
) -> list[dict]:
    """:func:`restarts_needed` for K-means (k-means++ and random starts; needs ``features``)
    and K-medoids (k-medoids++ starts, PAM), each from ``pool`` single-start runs. None when
    the segments hold fewer than ``k`` distinct points (every run then finds the same
    degenerate answer, and scikit-learn warns on each of them)."""
    rows = []
    distinct = len(np.unique(np.asarray(distances), axis=0))
    if distinct < k:
        progress(f"restarts: skipped, {distinct} distinct segment(s) for K = {k}")
        return rows
    if features is not None:
        for init in ("k-means++", "random"):
            progress(f"restarts: {pool} single K-means runs ({init})")
            objectives = [
                kmeans(features, k, n_runs=1, init=init, seed=s).details["inertia"]
                for s in range(pool)
            ]
            rows.append({"algorithm": "kmeans", "init": init, **restarts_needed(objectives)})
    progress(f"restarts: {pool} single K-medoids runs")
    objectives = [run.inertia for run in pam_runs(distances, k, range(pool))]
    rows.append({"algorithm": "kmedoids", "init": "k-medoids++", **restarts_needed(objectives)})
    return rows
