"""AP's preference: the setting as the policy holds it and resolves it (:class:`Preference`), a
preference for every point (the median or the minimum of the similarities, a number, or one per
point: :func:`resolve_preference`), and the range of preferences between one cluster and n
(:func:`preference_range`)."""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from motion.settings import PREFERENCE_MODES


@dataclass(frozen=True)
class Preference:
    """AP's preference: ``mode`` the rule that gives it (a label-free mode of
    :data:`motion.settings.PREFERENCE_MODES`: 'median', 'min', 'silhouette', 'merged'; 'given':
    a number the user set; 'level': a level's), ``value`` the number AP took once resolved
    (None before), ``scale`` n / the segments it was chosen on (1.0: all of them), ``choice``
    the silhouette choice behind it, where there is one (a
    :class:`motion.ap.sweep.LabelFreeChoice`; not imported here: the sweep imports this
    module)."""

    mode: str
    value: float | None = None
    scale: float = 1.0
    choice: object | None = None

    @classmethod
    def of(cls, setting: str | float) -> Preference:
        """The preference a setting names (as :func:`motion.settings.check_preference` gives
        it: a mode's name, or a number)."""
        if isinstance(setting, str):
            if setting not in PREFERENCE_MODES:
                raise ValueError(f"preference {setting!r} is not one of {PREFERENCE_MODES}")
            return cls(setting)
        return cls("given", float(setting))

    @property
    def label_free(self) -> bool:
        """Whether a rule chooses the value from the data (a mode, not a number)."""
        return self.mode in PREFERENCE_MODES

    @property
    def from_sweep(self) -> bool:
        """Whether the value is a preference sweep's choice ('silhouette')."""
        return self.mode == "silhouette"

    @property
    def merges(self) -> bool:
        """Whether AP's clusters are merged afterwards ('merged': AP starts at the median)."""
        return self.mode == "merged"

    @property
    def engine_preference(self) -> str | float:
        """What AP's engine starts from: the mode's name for 'median' and 'min' (and the
        median for 'merged'), the number for 'given' ('silhouette' needs its sweep first)."""
        if self.merges:
            return "median"
        return self.mode if self.label_free else self.value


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
