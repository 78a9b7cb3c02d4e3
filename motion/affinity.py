"""Affinity Propagation (Frey & Dueck 2007), the project's own engine.

Messages between points i and candidate exemplars k, eqs. (5)-(6) of the paper::

    r(i,k) <- s(i,k) - max_{k' != k} [a(i,k') + s(i,k')]
    a(i,k) <- min(0, r(k,k) + sum_{i' not in {i,k}} max(0, r(i',k)))     (i != k)
    a(k,k) <- sum_{i' != k} max(0, r(i',k))

each damped as ``new = damping * old + (1 - damping) * update``. The preference is the diagonal
s(k,k). After every iteration the exemplars are the points with r(k,k) + a(k,k) > 0; the run has
converged when that set has stayed the same for ``convergence_iter`` iterations.

Unlike scikit-learn, the engine is deterministic by default (no tie-breaking noise unless a
``noise_seed`` is given), reports non-convergence in the result (and with a warning), and keeps
its work in three n x n arrays besides the input.
"""

from __future__ import annotations

import warnings
from dataclasses import dataclass

import numpy as np


class AffinityPropagationWarning(UserWarning):
    """AP stopped at max_iter without converging, or found no exemplar."""


@dataclass(frozen=True)
class APResult:
    """Outcome of one AP run on n points.

    ``labels`` (n,) cluster index of each point (0..K-1, -1 for all points when no exemplar was
    found); ``exemplars`` (K,) point index of each cluster's exemplar, ``labels[exemplars[k]] ==
    k``; ``n_iter`` iterations run; ``converged`` whether the exemplar set was stable for
    convergence_iter iterations before max_iter; ``net_similarity`` sum of each point's similarity
    to its exemplar plus the exemplars' preferences; ``preference`` (n,) the diagonal used.
    """

    labels: np.ndarray
    exemplars: np.ndarray
    n_iter: int
    converged: bool
    net_similarity: float
    preference: np.ndarray

    @property
    def n_clusters(self) -> int:
        return int(len(self.exemplars))


def resolve_preference(
    S: np.ndarray, preference: str | float | np.ndarray = "median"
) -> np.ndarray:
    """The per-point preference vector (n,) for similarity matrix ``S`` (n, n).

    ``"median"`` / ``"min"``: the median / minimum of the off-diagonal similarities (Frey &
    Dueck's choices for a moderate / small number of clusters); a number: that value for every
    point; an array (n,): one value per point. A string holding a number (``"-2.5"``) is that
    number, so that Dagster configs can pass preferences as text.
    """
    n = S.shape[0]
    if isinstance(preference, str):
        key = preference.strip().lower()
        if key in ("median", "min"):
            off_diagonal = S[~np.eye(n, dtype=bool)]
            if off_diagonal.size == 0:
                return np.zeros(n)
            value = np.median(off_diagonal) if key == "median" else off_diagonal.min()
            return np.full(n, float(value))
        try:
            preference = float(key)
        except ValueError:
            raise ValueError(
                f"preference must be 'median', 'min' or a number, got {preference!r}"
            ) from None
    values = np.asarray(preference, dtype=float)
    if values.ndim == 0:
        values = np.full(n, float(values))
    if values.shape != (n,):
        raise ValueError(f"preference must be a scalar or have shape ({n},), got {values.shape}")
    if not np.all(np.isfinite(values)):
        raise ValueError("preference must be finite")
    return values


def affinity_propagation(
    S: np.ndarray,
    *,
    preference: str | float | np.ndarray = "median",
    damping: float = 0.9,
    max_iter: int = 1000,
    convergence_iter: int = 100,
    noise_seed: int | None = None,
) -> APResult:
    """Cluster n points given their pairwise similarities ``S`` (n, n), larger = more similar.

    The diagonal of ``S`` is ignored; ``preference`` (see :func:`resolve_preference`) takes its
    place. Defaults are those of Frey & Dueck's reference implementation (damping 0.9, 1000
    iterations at most, stop after 100 unchanged ones). ``noise_seed``: add tiny seeded noise to
    S to break exact ties (as scikit-learn always does); off by default, keeping runs exactly
    reproducible.
    """
    S = _validated(S, damping, max_iter, convergence_iter)
    n = S.shape[0]
    pref = resolve_preference(S, preference)
    if n == 1:
        return APResult(
            np.zeros(1, dtype=int), np.zeros(1, dtype=int), 0, True, float(pref[0]), pref
        )

    S = S.copy()
    np.fill_diagonal(S, pref)
    if noise_seed is not None:
        rng = np.random.default_rng(noise_seed)
        scale = np.finfo(float).eps * np.abs(S) + np.finfo(float).tiny * 100
        S += scale * rng.standard_normal((n, n))

    R = np.zeros((n, n))
    A = np.zeros((n, n))
    work = np.empty((n, n))  # the one scratch array
    rows = np.arange(n)
    exemplar_mask = np.zeros(n, dtype=bool)
    unchanged, converged, n_iter = 0, False, 0

    for iteration in range(1, max_iter + 1):
        n_iter = iteration
        # Responsibilities, eq. (5): the best and second-best a + s of each row.
        np.add(A, S, out=work)
        best = np.argmax(work, axis=1)
        first = work[rows, best]
        work[rows, best] = -np.inf
        second = np.max(work, axis=1)
        np.subtract(S, first[:, None], out=work)
        work[rows, best] = S[rows, best] - second
        R *= damping
        work *= 1.0 - damping
        R += work

        # Availabilities, eq. (6): column sums of the positive responsibilities.
        np.maximum(R, 0.0, out=work)
        work[rows, rows] = R[rows, rows]
        column_sums = work.sum(axis=0)
        np.subtract(column_sums[None, :], work, out=work)  # a(i,k) before the min with 0
        diagonal = work[rows, rows].copy()
        np.minimum(work, 0.0, out=work)
        work[rows, rows] = diagonal
        A *= damping
        work *= 1.0 - damping
        A += work

        new_mask = (A[rows, rows] + R[rows, rows]) > 0
        if np.array_equal(new_mask, exemplar_mask):
            unchanged += 1
        else:
            exemplar_mask, unchanged = new_mask, 1
        if unchanged >= convergence_iter and exemplar_mask.any():
            converged = True
            break

    exemplars = np.flatnonzero(exemplar_mask)
    if exemplars.size == 0:
        warnings.warn(
            f"Affinity propagation found no exemplar after {n_iter} iterations "
            "(preference too low or no convergence); all labels are -1",
            AffinityPropagationWarning,
            stacklevel=2,
        )
        return APResult(np.full(n, -1), exemplars, n_iter, False, float("nan"), pref)
    if not converged:
        warnings.warn(
            f"Affinity propagation did not converge in {max_iter} iterations; the result is the "
            "last iteration's exemplar set (try a higher damping or max_iter)",
            AffinityPropagationWarning,
            stacklevel=2,
        )
    labels, exemplars = assign_to_exemplars(S, exemplars)
    net_similarity = float(S[np.arange(n), exemplars[labels]].sum())
    return APResult(labels, exemplars, n_iter, converged, net_similarity, pref)


def assign_to_exemplars(S: np.ndarray, exemplars: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """Final clusters from a set of exemplars, as in Frey & Dueck's reference code.

    ``S`` (n, n) holds the preferences on its diagonal. Each point joins its most similar
    exemplar; then each cluster's exemplar becomes the member with the largest summed similarity
    to the other members, and points are assigned once more. Returns labels (n,) and the
    exemplars (K,) in increasing index order, ``labels[exemplars[k]] == k``.
    """
    exemplars = np.asarray(exemplars)
    labels = np.argmax(S[:, exemplars], axis=1)
    labels[exemplars] = np.arange(len(exemplars))
    refined = np.empty_like(exemplars)
    for k in range(len(exemplars)):
        members = np.flatnonzero(labels == k)
        refined[k] = members[np.argmax(S[np.ix_(members, members)].sum(axis=0))]
    refined = np.sort(refined)
    labels = np.argmax(S[:, refined], axis=1)
    labels[refined] = np.arange(len(refined))
    return labels, refined


def _validated(S, damping, max_iter, convergence_iter) -> np.ndarray:
    S = np.asarray(S, dtype=float)
    if S.ndim != 2 or S.shape[0] != S.shape[1] or S.shape[0] == 0:
        raise ValueError(f"S must be a non-empty square matrix, got shape {S.shape}")
    off_diagonal = ~np.eye(S.shape[0], dtype=bool)
    if not np.all(np.isfinite(S[off_diagonal])):
        raise ValueError("S holds NaN or infinite similarities")
    if not 0.5 <= damping < 1.0:
        raise ValueError(f"damping must be in [0.5, 1), got {damping}")
    if max_iter < 1 or convergence_iter < 1:
        raise ValueError("max_iter and convergence_iter must be >= 1")
    return S


def preference_range(S: np.ndarray) -> tuple[float, float]:
    """The preferences ``(p_min, p_max)`` between which AP's answer goes from 1 to n clusters.

    As Frey & Dueck's ``preferenceRange`` (exact method): above ``p_max``, the largest
    off-diagonal similarity, making every point its own exemplar beats any merge; below
    ``p_min = best one-exemplar net similarity - best two-exemplar net similarity`` one cluster
    beats any two. The two-exemplar search is exact, O(n^3) time in blocks of O(n^2) memory.
    """
    S = np.asarray(S, dtype=float)
    n = S.shape[0]
    if n < 2:
        raise ValueError("the preference range needs at least two points")
    S = S.copy()
    np.fill_diagonal(S, 0.0)  # a point's similarity to itself is not counted
    p_max = float(S[~np.eye(n, dtype=bool)].max())
    one = float(S.sum(axis=0).max())
    two = -np.inf
    for j in range(n - 1):  # best partner for exemplar j among exemplars j+1..n-1
        pair = np.maximum(S[:, j : j + 1], S[:, j + 1 :]).sum(axis=0)
        two = max(two, float(pair.max()))
    p_min = one - two
    return p_min, p_max


def preference_grid(S: np.ndarray, n_points: int = 80) -> np.ndarray:
    """Preferences (n_points,), increasing, log-spaced in magnitude across the full range.

    Spans from three times below ``p_min`` to just under ``p_max`` (see
    :func:`preference_range`), for similarities that are all negative (distances negated).
    """
    p_min, p_max = preference_range(S)
    if p_min >= 0:
        raise ValueError("preference_grid expects negative similarities (negated distances)")
    # p_max >= 0 happens when two points are identical (or a noisy distance came out < 0)
    high = abs(p_max) / 2.0 if p_max < 0 else abs(p_min) * 1e-4
    low = 3.0 * abs(p_min)
    low = max(low, 2.0 * high)
    return -np.geomspace(low, high, n_points)


def preference_sweep(
    S: np.ndarray, preferences: np.ndarray, **ap_options
) -> list[tuple[float, APResult]]:
    """AP at each preference; returns ``[(preference, result), ...]`` in the given order."""
    with warnings.catch_warnings():
        warnings.simplefilter("ignore", AffinityPropagationWarning)  # reported per result
        return [
            (float(p), affinity_propagation(S, preference=p, **ap_options)) for p in preferences
        ]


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
            mid = -float(np.sqrt(low * high)) if low < 0 and high < 0 else (low + high) / 2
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
