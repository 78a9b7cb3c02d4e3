"""Affinity Propagation (Frey & Dueck 2007), the project's own engine.

Messages between points i and candidate exemplars k, eqs. (5)-(6) of the paper::

    r(i,k) <- s(i,k) - max_{k' != k} [a(i,k') + s(i,k')]
    a(i,k) <- min(0, r(k,k) + sum_{i' not in {i,k}} max(0, r(i',k)))     (i != k)
    a(k,k) <- sum_{i' != k} max(0, r(i',k))

each damped as ``new = damping * old + (1 - damping) * update``. The preference is the diagonal
s(k,k). After every iteration the exemplars are the points with r(k,k) + a(k,k) > 0; the run has
converged when that set has stayed the same for ``convergence_iter`` iterations.

Unlike scikit-learn, the engine is deterministic by default (no tie-breaking noise unless a
``noise_seed`` is given), reports non-convergence and oscillation in the result (and with a
warning), and keeps its work in two n x n arrays (R, A) besides the input, updated in place by
compiled kernels (:mod:`motion._ap_kernels`) that stream over them row by row.
"""

from __future__ import annotations

import warnings
from dataclasses import dataclass, replace

import numba
import numpy as np

from motion import _ap_kernels as kernels
from motion.settings import SWEEP_POINTS, APSettings

# below this many points AP's message passing runs on one thread (benchmarks/ap_threads.py)
THREADS_MIN_N = 100


class AffinityPropagationWarning(UserWarning):
    """AP stopped at max_iter without converging, or found no exemplar."""


@dataclass(frozen=True)
class APResult:
    """Outcome of one AP run on n points.

    ``labels`` (n,) cluster index of each point (0..K-1, -1 for all points when no exemplar was
    found); ``exemplars`` (K,) point index of each cluster's exemplar, ``labels[exemplars[k]] ==
    k``; ``n_iter`` iterations run; ``converged`` whether the exemplar set was stable for
    convergence_iter iterations before max_iter; ``net_similarity`` sum of each point's similarity
    to its exemplar plus the exemplars' preferences; ``preference`` (n,) the diagonal used;
    ``oscillation_period`` the length of the last cycle of exemplar sets detected (None if
    none); ``damping`` the damping at the end (higher than asked when adaptive damping raised
    it); ``messages`` the final (R, A) when asked for (to warm-start a later run).
    """

    labels: np.ndarray
    exemplars: np.ndarray
    n_iter: int
    converged: bool
    net_similarity: float
    preference: np.ndarray
    oscillation_period: int | None = None
    damping: float | None = None
    messages: tuple[np.ndarray, np.ndarray] | None = None
    retried: bool = False

    @property
    def n_clusters(self) -> int:
        return int(len(self.exemplars))

    @property
    def oscillated(self) -> bool:
        return self.oscillation_period is not None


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
                "with motion.sweep.numeric_preference"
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


def affinity_propagation(
    S: np.ndarray,
    *,
    preference: str | float | np.ndarray = APSettings.preference,
    damping: float = APSettings.damping,
    max_iter: int = APSettings.max_iter,
    convergence_iter: int = APSettings.convergence_iter,
    noise_seed: int | None = None,
    dtype: type = np.float64,
    adaptive_damping: bool = False,
    init_messages: tuple[np.ndarray, np.ndarray] | None = None,
    return_messages: bool = False,
    retry_adaptive: bool = False,
    threads: int | None = None,
) -> APResult:
    """Cluster n points given their pairwise similarities ``S`` (n, n), larger = more similar.

    The diagonal of ``S`` is ignored; ``preference`` (see :func:`resolve_preference`) takes its
    place. Defaults are those of Frey & Dueck's reference implementation (damping 0.9, 1000
    iterations at most, stop after 100 unchanged ones).

    - ``noise_seed``: add tiny seeded noise to S to break exact ties (as scikit-learn always
      does); off by default, keeping runs exactly reproducible. Costs a copy of S.
    - ``dtype``: ``np.float64`` or ``np.float32`` (half the memory; S is converted once).
    - ``adaptive_damping``: when the exemplar sets start cycling (detected in any case and
      reported as ``oscillation_period``), raise damping by 0.05 (up to 0.99) and go on, as
      adaptive AP (Wang et al. 2007) does.
    - ``init_messages``: (R, A) to start from instead of zeros, e.g. a previous run's
      ``messages`` extended by :func:`extend_messages` (incremental AP).
    - ``return_messages``: keep the final (R, A) in the result.
    - ``retry_adaptive``: when the run does not converge (and ``adaptive_damping`` is off), run
      again from the same start with adaptive damping; the repeat's result is returned if it
      converged (``retried`` is set either way). Costs at most one more run.
    - ``threads``: numba threads for the message passing; None: :func:`ap_threads` (one
      below ``THREADS_MIN_N`` points, where parallel overhead dominates, else every thread
      numba has: ``NUMBA_NUM_THREADS``, which the pipeline's executor sets to cores per
      concurrent step).

    Memory: R and A, n x n each, beside S itself (not copied when it is already of ``dtype``
    and C-ordered).
    """
    if retry_adaptive and not adaptive_damping:
        options = {
            "preference": preference,
            "damping": damping,
            "max_iter": max_iter,
            "convergence_iter": convergence_iter,
            "noise_seed": noise_seed,
            "dtype": dtype,
            "init_messages": init_messages,
            "return_messages": return_messages,
            "threads": threads,
        }
        return _with_one_adaptive_retry(S, options)
    dtype = np.dtype(dtype)
    if dtype not in (np.float32, np.float64):
        raise ValueError(f"dtype must be float32 or float64, got {dtype}")
    S = _validated(S, damping, max_iter, convergence_iter, dtype)
    n = S.shape[0]
    pref = resolve_preference(S, preference)
    trivial = _one_group(S, pref, damping, return_messages)
    if trivial is not None:
        return trivial
    if noise_seed is not None:
        rng = np.random.default_rng(noise_seed)
        scale = np.finfo(dtype).eps * np.abs(S) + np.finfo(dtype).tiny * 100
        S = (S + scale * rng.standard_normal((n, n))).astype(dtype)

    if init_messages is None:
        R, A = message_array((n, n), dtype), message_array((n, n), dtype)
    else:
        R, A = (np.array(m, dtype=dtype, order="C") for m in init_messages)
        if R.shape != (n, n) or A.shape != (n, n):
            raise ValueError(f"init_messages must be two ({n}, {n}) arrays")
    pref_typed = pref.astype(dtype)
    support = np.empty(n, dtype)
    owner = np.arange(n)  # column k's own point: itself

    def step(current_damping: float) -> None:
        kernels.dense_responsibilities(S, pref_typed, A, R, current_damping)
        kernels.column_support(R, owner, support, numba.get_num_threads())
        kernels.dense_availabilities(R, support, A, current_damping)

    def exemplar_mask() -> np.ndarray:
        return (np.diagonal(A) + np.diagonal(R)) > 0

    previous = numba.get_num_threads()
    numba.set_num_threads(min(threads or ap_threads(n), numba.config.NUMBA_NUM_THREADS))
    try:
        run = _pass_messages(
            step, exemplar_mask, damping, max_iter, convergence_iter, adaptive_damping
        )
    finally:
        numba.set_num_threads(previous)
    messages = (R, A) if return_messages else None
    exemplars = np.flatnonzero(run.mask)
    if _report(run, max_iter):
        return _without_exemplars(n, run, pref, messages)
    labels, exemplars = assign_to_exemplars(S, pref, exemplars)
    return APResult(
        labels,
        exemplars,
        run.n_iter,
        run.converged,
        net_similarity(S, pref, labels, exemplars),
        pref,
        run.period,
        run.damping,
        messages,
    )


def message_array(shape: tuple[int, ...], dtype) -> np.ndarray:
    """A zeroed array for messages that are read and written every iteration.

    Not ``np.zeros``: that gets its memory from calloc, which numpy does not advise onto
    transparent huge pages as it does its other large arrays, and on 4 KiB pages each pass
    over a 128 MB message array took twice as long (23 vs 12 ms: TLB misses), besides a
    slower first iteration (the zero pages are faulted in one by one)."""
    array = np.empty(shape, dtype)
    array.fill(0)
    return array


def ap_threads(n: int) -> int:
    """The numba threads AP uses for n points: one below :data:`THREADS_MIN_N` (there the
    threads' start-up per kernel call costs more than they save, measured in
    benchmarks/ap_threads.py), else every thread numba has (``NUMBA_NUM_THREADS``)."""
    return 1 if n < THREADS_MIN_N else numba.config.NUMBA_NUM_THREADS


def _one_group(S: np.ndarray, pref: np.ndarray, damping: float, return_messages: bool):
    """The answer without message passing when there is one group: a single point, or points
    all as similar to each other as ``pref`` allows (e.g. identical segments: one exemplar
    beats any other choice; with the median preference, = the similarity, it ties with every
    partition, and message passing would only cycle between equivalent answers). Else None."""
    n = S.shape[0]
    if n == 1:
        one = np.zeros(1, dtype=int)
        return APResult(one, one, 0, True, float(pref[0]), pref, None, damping)
    alike = all_alike(S)
    if alike is None or not np.all(pref <= alike):
        return None
    labels, exemplars = np.zeros(n, dtype=int), np.zeros(1, dtype=int)
    net = net_similarity(S, pref, labels, exemplars)
    zeros = (np.zeros((n, n), S.dtype), np.zeros((n, n), S.dtype)) if return_messages else None
    return APResult(labels, exemplars, 0, True, net, pref, None, damping, zeros)


def _with_one_adaptive_retry(S: np.ndarray, options: dict) -> APResult:
    """AP with ``options``; when it does not converge, once more from the same start with
    adaptive damping. The repeat's result if it converged, else the first run's (with a
    warning); ``retried`` says whether a repeat was run."""
    with warnings.catch_warnings():
        warnings.simplefilter("ignore", AffinityPropagationWarning)
        first = affinity_propagation(S, **options)
        if first.converged:
            return first
        again = affinity_propagation(S, adaptive_damping=True, **options)
    if again.converged:
        return replace(again, retried=True)
    cycling = f" (exemplar sets cycling with period {first.oscillation_period})"
    warnings.warn(
        f"Affinity propagation did not converge in {options['max_iter']} iterations"
        f"{cycling if first.oscillated else ''}, nor with adaptive damping (up to "
        f"{again.damping:g}); the result is the first run's last exemplar set",
        AffinityPropagationWarning,
        stacklevel=3,  # the caller of affinity_propagation
    )
    return replace(first, retried=True)


def all_alike(S: np.ndarray) -> float | None:
    """The one off-diagonal similarity of ``S`` (n, n) when all are equal, else None.

    That is the degenerate data set whose points are all the same (all distances 0): there is
    nothing to cluster, and the answer is one group. Two points have one distance, which is
    trivially equal to itself: None (nothing to say).
    """
    n = S.shape[0]
    if n < 3:
        return None
    value = S[0, 1]
    for i in range(n):  # row by row (no n x n temporary); real data stops at the first row
        row = S[i]
        if (row[:i] != value).any() or (row[i + 1 :] != value).any():
            return None
    return float(value)


OSCILLATION_WINDOW = 50  # iterations within which a repeated exemplar set counts as a cycle
OSCILLATION_REPEATS = 3  # changes in a row that revisit a recent set: an oscillation


@dataclass
class _Run:
    mask: np.ndarray
    n_iter: int
    converged: bool
    period: int | None
    damping: float


def _pass_messages(step, exemplar_mask, damping, max_iter, convergence_iter, adaptive) -> _Run:
    """Iterate ``step(damping)`` until the exemplar set has been unchanged for
    ``convergence_iter`` iterations, watching for cycles of exemplar sets."""
    mask = np.zeros(0, dtype=bool)
    unchanged, n_iter, period, revisits = 0, 0, None, 0
    last_seen: dict[int, int] = {}
    for iteration in range(1, max_iter + 1):
        n_iter = iteration
        step(damping)
        new_mask = exemplar_mask()
        if np.array_equal(new_mask, mask):
            unchanged += 1
        else:
            mask, unchanged = new_mask, 1
            key = hash(np.packbits(mask).tobytes())
            seen = last_seen.get(key)
            if seen is not None and iteration - seen <= OSCILLATION_WINDOW:
                revisits += 1
                if revisits >= OSCILLATION_REPEATS:
                    period = iteration - seen
                    revisits = 0
                    if adaptive and damping < 0.99:
                        damping = min(round(damping + 0.05, 10), 0.99)
            else:
                revisits = 0
            last_seen[key] = iteration
            if len(last_seen) > 4 * OSCILLATION_WINDOW:  # forget sets not seen for long
                last_seen = {
                    k: v for k, v in last_seen.items() if iteration - v <= OSCILLATION_WINDOW
                }
        if unchanged >= convergence_iter and mask.any():
            return _Run(mask, n_iter, True, period, damping)
    return _Run(mask, n_iter, False, period, damping)


def _report(run: _Run, max_iter: int) -> bool:
    """Warn about a run that found no exemplar or did not converge; True when no exemplar."""
    cycling = f"; the exemplar sets cycle with period {run.period}" if run.period else ""
    if not run.mask.any():
        warnings.warn(
            f"Affinity propagation found no exemplar after {run.n_iter} iterations{cycling} "
            "(preference too low or no convergence); all labels are -1",
            AffinityPropagationWarning,
            stacklevel=3,
        )
        return True
    if not run.converged:
        warnings.warn(
            f"Affinity propagation did not converge in {max_iter} iterations{cycling}; the "
            "result is the last iteration's exemplar set (try a higher damping, "
            "adaptive_damping or max_iter)",
            AffinityPropagationWarning,
            stacklevel=3,
        )
    return False


def _without_exemplars(n: int, run: _Run, pref: np.ndarray, messages=None) -> APResult:
    return APResult(
        np.full(n, -1),
        np.zeros(0, dtype=int),
        run.n_iter,
        False,
        float("nan"),
        pref,
        run.period,
        run.damping,
        messages,
    )


def assign_to_exemplars(
    S: np.ndarray, pref: np.ndarray, exemplars: np.ndarray
) -> tuple[np.ndarray, np.ndarray]:
    """Final clusters from a set of exemplars, as in Frey & Dueck's reference code.

    ``S`` (n, n) similarities whose diagonal is replaced by ``pref`` (n,). Each point joins its
    most similar exemplar; then each cluster's exemplar becomes the member with the largest
    summed similarity to the members, and points are assigned once more. Returns labels (n,)
    and the exemplars (K,) in increasing index order, ``labels[exemplars[k]] == k``.
    """
    exemplars = np.asarray(exemplars)
    labels = _nearest_exemplar(S, pref, exemplars)
    refined = np.empty_like(exemplars)
    for k in range(len(exemplars)):
        members = np.flatnonzero(labels == k)
        block = np.array(S[np.ix_(members, members)], dtype=float)
        np.fill_diagonal(block, pref[members])
        refined[k] = members[np.argmax(block.sum(axis=0))]
    refined = np.sort(refined)
    return _nearest_exemplar(S, pref, refined), refined


def _nearest_exemplar(S: np.ndarray, pref: np.ndarray, exemplars: np.ndarray) -> np.ndarray:
    columns = np.array(S[:, exemplars], dtype=float)
    columns[exemplars, np.arange(len(exemplars))] = pref[exemplars]
    labels = np.argmax(columns, axis=1)
    labels[exemplars] = np.arange(len(exemplars))
    return labels


def net_similarity(S: np.ndarray, pref: np.ndarray, labels: np.ndarray, exemplars) -> float:
    """Sum of each point's similarity to its exemplar, the exemplars counting their preference."""
    chosen = exemplars[labels]
    values = np.array(S[np.arange(len(labels)), chosen], dtype=float)
    values[exemplars] = pref[exemplars]
    return float(values.sum())


def extend_messages(
    messages: tuple[np.ndarray, np.ndarray], n_new: int
) -> tuple[np.ndarray, np.ndarray]:
    """(R, A) of n points padded with zero rows and columns for ``n_new`` points appended."""
    R, A = messages
    n = R.shape[0]
    grown = []
    for M in (R, A):
        bigger = message_array((n + n_new, n + n_new), M.dtype)
        bigger[:n, :n] = M
        grown.append(bigger)
    return grown[0], grown[1]


def carry_messages(
    old_ids: list[str],
    old_messages: tuple[np.ndarray, np.ndarray],
    old_S: np.ndarray,
    new_ids: list[str],
    new_S: np.ndarray,
) -> tuple[tuple[np.ndarray, np.ndarray], int] | None:
    """Messages (R, A) of an earlier run on points ``old_ids`` (similarity ``old_S``) laid out
    for the points ``new_ids`` (similarity ``new_S``): pairs of points in both keep their
    messages, new points start from zero. Returns them with the number of points carried over,
    or None when no point is in both or the similarities of the shared points differ (another
    matrix: data or similarity settings changed, so nothing can be carried over)."""
    position = {point: index for index, point in enumerate(old_ids)}
    new_index = [i for i, point in enumerate(new_ids) if point in position]
    if not new_index:
        return None
    old_index = [position[new_ids[i]] for i in new_index]
    if not np.array_equal(
        np.asarray(new_S)[np.ix_(new_index, new_index)], old_S[np.ix_(old_index, old_index)]
    ):
        return None
    n = len(new_ids)
    carried = []
    for M in old_messages:
        laid_out = message_array((n, n), M.dtype)
        laid_out[np.ix_(new_index, new_index)] = M[np.ix_(old_index, old_index)]
        carried.append(laid_out)
    return (carried[0], carried[1]), len(new_index)


def _validated(S, damping, max_iter, convergence_iter, dtype=np.float64) -> np.ndarray:
    S = np.ascontiguousarray(S, dtype=dtype)
    if S.ndim != 2 or S.shape[0] != S.shape[1] or S.shape[0] == 0:
        raise ValueError(f"S must be a non-empty square matrix, got shape {S.shape}")
    finite = np.isfinite(S)
    np.fill_diagonal(finite, True)  # the diagonal is replaced by the preference
    if not finite.all():
        raise ValueError("S holds NaN or infinite similarities")
    _check_options(damping, max_iter, convergence_iter)
    return S


def _check_options(damping: float, max_iter: int, convergence_iter: int) -> None:
    if not 0.5 <= damping < 1.0:
        raise ValueError(f"damping must be in [0.5, 1), got {damping}")
    if max_iter < 1 or convergence_iter < 1:
        raise ValueError("max_iter and convergence_iter must be >= 1")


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
    S: np.ndarray, preferences: np.ndarray, progress=None, **ap_options
) -> list[tuple[float, APResult]]:
    """AP at each preference; returns ``[(preference, result), ...]`` in the given order.

    ``progress`` (optional callable) gets a message after every tenth of the preferences.
    """
    results = []
    step = max(1, len(preferences) // 10)
    with warnings.catch_warnings():
        warnings.simplefilter("ignore", AffinityPropagationWarning)  # reported per result
        for number, p in enumerate(preferences, start=1):
            results.append((float(p), affinity_propagation(S, preference=p, **ap_options)))
            if progress is not None and (number % step == 0 or number == len(preferences)):
                progress(f"preference sweep: {number} of {len(preferences)} preferences")
    return results


def preference_midpoint(low: float, high: float) -> float:
    """The middle of preferences ``low`` .. ``high``: geometric in magnitude when both are
    negative (preferences spread over decades), else arithmetic."""
    return -float(np.sqrt(low * high)) if low < 0 and high < 0 else (low + high) / 2.0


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


def sparse_affinity_propagation(
    S,
    *,
    preference: str | float | np.ndarray = APSettings.preference,
    damping: float = APSettings.damping,
    max_iter: int = APSettings.max_iter,
    convergence_iter: int = APSettings.convergence_iter,
    adaptive_damping: bool = False,
) -> APResult:
    """AP on a sparse similarity graph (scipy.sparse, n x n): one message pair per stored edge,
    as Frey & Dueck's sparse variant. Pairs without an edge never exchange messages (their
    similarity counts as -inf); the stored diagonal is ignored and the preference used instead.

    ``preference`` "median" / "min" are taken over the stored off-diagonal similarities. A point
    with no edge to any exemplar joins the cluster of its most similar labelled neighbour; one in
    a connected component without exemplar gets label -1 (reported in a warning). Memory: a few
    arrays of one value per edge; no n x n array.
    """
    from scipy import sparse

    if not sparse.issparse(S) or S.shape[0] != S.shape[1]:
        raise ValueError("S must be a square scipy.sparse matrix")
    _check_options(damping, max_iter, convergence_iter)
    graph = sparse.csr_matrix(S, dtype=np.float64, copy=True)
    n = graph.shape[0]
    graph.setdiag(0.0)  # make sure every row stores its diagonal (the preference goes there)
    graph.sort_indices()
    coo = graph.tocoo()
    off = coo.row != coo.col
    if not np.all(np.isfinite(coo.data[off])):
        raise ValueError("S holds NaN or infinite similarities")
    pref = preference_vector(preference, n, lambda: coo.data[off])
    indptr, indices = graph.indptr.astype(np.int64), graph.indices.astype(np.int64)
    rows = np.repeat(np.arange(n), np.diff(indptr))
    diagonal = np.flatnonzero(rows == indices)
    s = graph.data.copy()
    s[diagonal] = pref
    r, a, support = np.zeros_like(s), np.zeros_like(s), np.empty(n)

    def step(current_damping: float) -> None:
        kernels.sparse_responsibilities(indptr, indices, s, a, r, current_damping)
        kernels.sparse_availabilities(indptr, indices, diagonal, r, a, support, current_damping)

    def exemplar_mask() -> np.ndarray:
        return (a[diagonal] + r[diagonal]) > 0

    run = _pass_messages(step, exemplar_mask, damping, max_iter, convergence_iter, adaptive_damping)
    exemplars = np.flatnonzero(run.mask)
    if _report(run, max_iter):
        return _without_exemplars(n, run, pref)
    labels, exemplars = kernels.sparse_assign(indptr, indices, s, exemplars)
    unassigned = int((labels < 0).sum())
    if unassigned:
        warnings.warn(
            f"{unassigned} point(s) have no edge to any exemplar: label -1",
            AffinityPropagationWarning,
            stacklevel=2,
        )
    total = float(kernels.sparse_net_similarity(indptr, indices, s, labels, exemplars))
    return APResult(
        labels, exemplars, run.n_iter, run.converged, total, pref, run.period, run.damping
    )


@dataclass(frozen=True)
class ClustersForK:
    """What :func:`preference_for_k` found: the ``preference`` and AP's ``result`` there, and
    ``method``, how exactly K was reached: ``"bisection"``, ``"grid"`` (a finer search where
    bisection jumped over K, also at a higher damping), ``"merged"`` (the closest AP result
    above K, its clusters merged down to K as R's ``aggExCluster`` does) or ``"closest"`` (no
    way to K: the result nearest to it; ``reached_k`` says how many). ``merged_from``: the
    number of AP clusters that were merged."""

    preference: float
    result: APResult
    method: str
    merged_from: int | None = None

    @property
    def reached_k(self) -> int:
        return self.result.n_clusters


def preference_for_k(
    S: np.ndarray, k: int, *, max_steps: int = 40, grid_points: int = 16, **ap_options
) -> ClustersForK:
    """A preference at which AP finds exactly ``k`` clusters.

    1. Bisection within the exact preference range (the bounds that give 1 and n clusters), as
       R's ``apclusterK``: geometric in the preference's magnitude when the range is negative.
    2. AP's cluster count is not monotone in the preference, so where bisection jumps over k,
       ``grid_points`` preferences log-spaced across the last bracket (widened 2x each way),
       at the given damping and then at damping 0.95.
    3. Else the closest result with more than k clusters, merged down to k
       (:func:`merge_clusters`).
    Warns unless bisection or the grid found k.
    """
    n = S.shape[0]
    if not 1 <= k <= n:
        raise ValueError(f"k must be between 1 and {n}, got {k}")
    p_min, p_max = preference_range(S)
    low, high = p_min, p_max  # clusters(low) ~ 1, clusters(high) ~ n
    tried: list[tuple[float, APResult]] = []

    def run(preference: float, **extra) -> APResult:
        result = affinity_propagation(S, preference=preference, **{**ap_options, **extra})
        tried.append((preference, result))
        return result

    with warnings.catch_warnings():
        warnings.simplefilter("ignore", AffinityPropagationWarning)
        for _ in range(max_steps):
            middle = preference_midpoint(low, high)
            result = run(middle)
            if result.n_clusters == k:
                return ClustersForK(middle, result, "bisection")
            if result.n_clusters < k:
                low = middle
            else:
                high = middle
        if low < 0 and high < 0:
            grid = -np.geomspace(2.0 * abs(low), abs(high) / 2.0, grid_points)
        else:
            grid = np.linspace(low - (high - low), high + (high - low), grid_points)
        for extra in ({}, {"damping": max(0.95, ap_options.get("damping", APSettings.damping))}):
            for preference in grid:
                if run(float(preference), **extra).n_clusters == k:
                    return ClustersForK(float(preference), tried[-1][1], "grid")
    above = [(p, r) for p, r in tried if r.n_clusters > k]
    if above:
        preference, result = min(above, key=lambda pair: pair[1].n_clusters)
        labels, exemplars = merge_clusters(S, result.labels, result.exemplars, k)
        merged = replace(
            result,
            labels=labels,
            exemplars=exemplars,
            net_similarity=net_similarity(S, result.preference, labels, exemplars),
        )
        warnings.warn(
            f"no preference gives exactly {k} clusters (bisection, then {2 * grid_points} grid "
            f"points); merged the {result.n_clusters} clusters at {preference:.6g} down to {k}",
            AffinityPropagationWarning,
            stacklevel=2,
        )
        return ClustersForK(preference, merged, "merged", merged_from=result.n_clusters)
    preference, result = min(tried, key=lambda pair: abs(pair[1].n_clusters - k))
    warnings.warn(
        f"no preference gives exactly {k} clusters and none gives more; returning "
        f"{preference:.6g} with {result.n_clusters}",
        AffinityPropagationWarning,
        stacklevel=2,
    )
    return ClustersForK(preference, result, "closest")


def merge_clusters(
    S: np.ndarray, labels: np.ndarray, exemplars: np.ndarray, k: int
) -> tuple[np.ndarray, np.ndarray]:
    """Merge exemplar-based clusters down to ``k``, as R apcluster's ``aggExCluster``
    (:func:`merging_levels`'s level of ``k`` clusters). ``labels`` (n,) index ``exemplars``
    (K,); returns the same for k clusters, in exemplar index order."""
    levels = list(merging_levels(S, labels, exemplars, k))
    return levels[-1] if levels else (labels, np.asarray(exemplars))


def merging_levels(S: np.ndarray, labels: np.ndarray, exemplars: np.ndarray, k_min: int = 1):
    """The levels of exemplar-based agglomeration (R apcluster's ``aggExCluster``) from the
    clusters given down to ``k_min``: yields (labels (n,), exemplars (K,)) at each of K - 1,
    K - 2, ..., k_min clusters, labels indexing exemplars in exemplar index order.

    At each step the two clusters whose union has the highest mean similarity of its members
    to the union's best exemplar are joined; that exemplar (the member with the largest sum of
    similarities to the others) becomes the joint cluster's. Pair scores are kept between
    steps: a step scores only the pairs with the cluster just made.
    """
    S = np.asarray(S, dtype=float)
    members = {c: np.flatnonzero(labels == c) for c in range(len(exemplars))}

    def best_exemplar(points: np.ndarray) -> tuple[float, int]:
        block = S[np.ix_(points, points)].copy()
        np.fill_diagonal(block, 0.0)  # a point's similarity to itself is not counted
        sums = block.sum(axis=0)
        best = int(np.argmax(sums))
        return float(sums[best]) / max(len(points) - 1, 1), int(points[best])

    def union_score(a: int, b: int) -> float:
        return best_exemplar(np.concatenate([members[a], members[b]]))[0]

    scores = {(a, b): union_score(a, b) for a in members for b in members if a < b}
    next_id = len(exemplars)
    while len(members) > max(k_min, 1):
        # the highest score, ties to the first pair in the original order (as before)
        a, b = max(scores, key=lambda pair: (scores[pair], -pair[0], -pair[1]))
        joined = np.sort(np.concatenate([members.pop(a), members.pop(b)]))
        scores = {pair: v for pair, v in scores.items() if a not in pair and b not in pair}
        members[next_id] = joined
        scores.update({(c, next_id): union_score(c, next_id) for c in members if c != next_id})
        next_id += 1
        yield _level(labels, members, best_exemplar)


def _level(labels, members: dict, best_exemplar) -> tuple[np.ndarray, np.ndarray]:
    groups = list(members.values())
    chosen = [best_exemplar(points)[1] if len(points) > 1 else int(points[0]) for points in groups]
    order = np.argsort(chosen)
    new_labels = np.empty(len(labels), dtype=int)
    for new, old in enumerate(order):
        new_labels[groups[old]] = new
    return new_labels, np.array(chosen)[order]
