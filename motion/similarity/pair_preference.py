"""One preference for every segment from random pairs of them, where every pair is too many to
read: leveraged AP on feature vectors, candidate pairs, and a dense similarity too large to copy
(the exact median of n^2 values needs a copy of all of them).

Dense AP on a similarity it can copy takes the exact median instead
(:func:`motion.ap.preference.resolve_preference`).
"""

from __future__ import annotations

from collections.abc import Callable

import numpy as np

from motion.settings import MEDIAN_PAIRS


def random_pair_indices(n: int, count: int, rng: np.random.Generator):
    """Up to ``count`` random pairs (i, j) of distinct indices in 0..n-1: two int arrays."""
    i, j = rng.integers(0, n, count), rng.integers(0, n, count)
    keep = i != j
    return i[keep], j[keep]


def preference_from_pairs(
    preference: str | float,
    n: int,
    similarities_of: Callable[[np.ndarray, np.ndarray], np.ndarray],
    rng: np.random.Generator,
    smallest: Callable[[], float] | None = None,
) -> float:
    """One preference for ``n`` segments: a number as it is; ``"median"`` the median of the
    similarities ``similarities_of(i, j)`` of MEDIAN_PAIRS random pairs; ``"min"``
    ``smallest()`` where the exact smallest can be read, else the smallest of those pairs.
    ``preference`` as :func:`motion.settings.check_preference` gives it (a mode as text, or a
    number); ValueError for another mode (the sweep's modes need the whole similarity)."""
    if not isinstance(preference, str):
        return float(preference)
    if preference == "min" and smallest is not None:
        return float(smallest())
    if preference in ("median", "min"):
        sampled = np.asarray(similarities_of(*random_pair_indices(n, MEDIAN_PAIRS, rng)), float)
        return float(np.median(sampled) if preference == "median" else sampled.min())
    raise ValueError(
        f"preference {preference!r}: from random pairs only 'median', 'min' or a number"
    )
