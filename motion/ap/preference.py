"""A preference for every point: the median or the minimum of the similarities, a number, or
one per point (:func:`resolve_preference`), and the range of preferences between one cluster
and n (:func:`preference_range`)."""

from __future__ import annotations

import numpy as np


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
    return preference_vector(preference, n, lambda: S[~np.eye(n, dtype=bool)])


def preference_vector(preference, n: int, off_diagonal) -> np.ndarray:
    """As :func:`resolve_preference`, with ``off_diagonal()`` giving the similarities that
    "median" and "min" are taken over (called only for those)."""
    if isinstance(preference, str):
        key = preference.strip().lower()
        if key in ("median", "min"):
            values = np.asarray(off_diagonal())
            if values.size == 0:
                return np.zeros(n)
            value = np.median(values) if key == "median" else values.min()
            return np.full(n, float(value))
        if key == "silhouette":
            raise ValueError(
                "preference 'silhouette' is chosen from a preference sweep: resolve it first "
                "with motion.ap.sweep.numeric_preference"
            )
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


def preference_midpoint(low: float, high: float) -> float:
    """The middle of preferences ``low`` .. ``high``: geometric in magnitude when both are
    negative (preferences spread over decades), else arithmetic."""
    return -float(np.sqrt(low * high)) if low < 0 and high < 0 else (low + high) / 2.0
