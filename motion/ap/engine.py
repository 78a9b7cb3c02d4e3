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
compiled kernels (:mod:`motion.ap._kernels`) that stream over them row by row.
"""

from __future__ import annotations

import warnings
from collections.abc import Callable
from dataclasses import dataclass, replace

import numba
import numpy as np

from motion.ap import _kernels as kernels
from motion.ap.assignment import assign_to_exemplars, net_similarity
from motion.ap.preference import resolve_preference
from motion.settings import APSettings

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
    it); ``messages`` the final (R, A) when asked for (to warm-start a later run);
    ``abandoned`` whether the run was stopped in the degenerate state (``abandon_degenerate``);
    ``restarted_after`` the iterations of an abandoned first run before this one, a restart
    with a ramped preference (:func:`motion.ap.policy.affinity_propagation_for_size`; None: no
    restart).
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
    abandoned: bool = False
    restarted_after: int | None = None

    @property
    def n_clusters(self) -> int:
        return int(len(self.exemplars))

    @property
    def oscillated(self) -> bool:
        return self.oscillation_period is not None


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
    retry_adaptive: bool | Callable[[APResult], bool] = False,
    threads: int | None = None,
    abandon_degenerate: bool = False,
    ramp_scale: float = 1.0,
) -> APResult:
    """Cluster n points given their pairwise similarities (Frey & Dueck 2007).

    Defaults are those of Frey & Dueck's reference implementation (damping 0.9, 1000 iterations
    at most, stop after 100 unchanged ones).

    Parameters
    ----------
    S : ndarray, shape (n, n)
        Similarities, larger = more similar (e.g. minus a distance). The diagonal is ignored;
        ``preference`` takes its place.
    preference : str, float or ndarray of shape (n,), default "median"
        Each point's suitability as an exemplar: 'median' or 'min' of the off-diagonal
        similarities, a number, or one per point (see
        :func:`motion.ap.preference.resolve_preference`).
    damping : float, default 0.9
        ``new = damping * old + (1 - damping) * update``, in [0.5, 1).
    max_iter : int, default 1000
        Iterations at most.
    convergence_iter : int, default 100
        Stop once the exemplar set has stayed the same for this many iterations.
    noise_seed : int, optional
        Add tiny seeded noise to S to break exact ties (as scikit-learn always does); off by
        default, keeping runs exactly reproducible. Costs a copy of S.
    dtype : type, default numpy.float64
        ``np.float64`` or ``np.float32`` (half the memory; S is converted once).
    adaptive_damping : bool, default False
        When the exemplar sets start cycling (detected in any case and reported as
        ``oscillation_period``), raise damping by 0.05 (up to 0.99) and go on, as adaptive AP
        (Wang et al. 2007) does.
    init_messages : tuple of ndarray, optional
        (R, A), each (n, n), to start from instead of zeros, e.g. a previous run's ``messages``
        extended by :func:`motion.ap.incremental.extend_messages` (incremental AP).
    return_messages : bool, default False
        Keep the final (R, A) in the result.
    retry_adaptive : bool or callable, default False
        When the run does not converge (and ``adaptive_damping`` is off), run again from the
        same start with adaptive damping; the repeat's result is returned if it converged
        (``retried`` is set either way). Costs at most one more run. A callable decides from
        the first run's (unconverged) result whether to retry, e.g. a preference sweep that
        retries only where its answer could be chosen (``retry_up_to`` of
        :func:`motion.ap.sweep.preference_sweep`; off by default).
    threads : int, optional
        Numba threads for the message passing; None: :func:`ap_threads` (one below
        ``THREADS_MIN_N`` points, where parallel overhead dominates, else every thread numba
        has: ``NUMBA_NUM_THREADS``, which the pipeline's executor sets to cores per concurrent
        step).
    abandon_degenerate : bool, default False
        Stop, not converged and ``abandoned``, once more than half of the points have been
        exemplars in DEGENERATE_ITERATIONS iterations (50) while every point's preference
        is below its largest similarity to another point. Such a set is never the answer
        (each exemplar alone in its cluster would gain by joining its nearest point's), and a
        preference far below every similarity (a size-scaled one) can hold AP there for
        thousands of iterations (trajectory at 10,008 blocks segments: 818 s, then every
        segment its own exemplar). No adaptive retry follows an abandoned run. Runs also
        pass through that state and leave it for the right answer (dtw at 2,400 blocks
        segments, rocket at 10,008: benchmarks/results/size_rules_guard.md), so alone it is
        not enough: :func:`motion.ap.policy.affinity_propagation_for_size`, the pipeline's dense AP
        at a size-scaled preference, restarts the runs it abandons with a ramped preference.
    ramp_scale : float, default 1.0
        Above 1, and starting from zero messages: the preference starts at ``preference /
        ramp_scale`` and moves geometrically to ``preference`` over the first
        RAMP_ITERATIONS iterations (100); convergence and cycles count from there. For a
        preference scaled up from a sample's by that factor: groups form at the sample's
        balance first and then merge as the preference falls, instead of AP starting where
        every responsibility is positive (the degenerate state). Ignored with
        ``init_messages``.

    Returns
    -------
    APResult
        Labels (n,), exemplars (K,), the iterations run, whether it converged (else also an
        :class:`AffinityPropagationWarning`), the net similarity and the preference used.

    Notes
    -----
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
            "abandon_degenerate": abandon_degenerate,
            "ramp_scale": ramp_scale,
        }
        return _with_one_adaptive_retry(S, options, retry_adaptive)
    dtype = np.dtype(dtype)
    if dtype not in (np.float32, np.float64):
        raise ValueError(f"dtype must be float32 or float64, got {dtype}")
    if not (np.isfinite(ramp_scale) and ramp_scale >= 1.0):
        raise ValueError(f"ramp_scale must be a finite number >= 1, got {ramp_scale!r}")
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

    give_up = None
    if abandon_degenerate and np.all(pref < _best_other_similarity(S)):
        give_up = _degenerate_watch(n)
    ramp = RAMP_ITERATIONS if ramp_scale > 1.0 and init_messages is None else 0
    ramp = min(ramp, max_iter - 1)
    previous = numba.get_num_threads()
    numba.set_num_threads(min(threads or ap_threads(n), numba.config.NUMBA_NUM_THREADS))
    try:
        for iteration in range(1, ramp + 1):
            pref_typed[:] = pref * ramp_scale ** (iteration / ramp - 1.0)
            step(damping)
        pref_typed[:] = pref
        run = _pass_messages(
            step,
            exemplar_mask,
            damping,
            max_iter - ramp,
            convergence_iter,
            adaptive_damping,
            give_up,
        )
        run.n_iter += ramp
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
        abandoned=run.abandoned,
    )


DEGENERATE_ITERATIONS = 50  # iterations with most points exemplars: abandoned
RAMP_ITERATIONS = 100  # a ramped preference reaches its value after this many iterations


def _best_other_similarity(S: np.ndarray, rows_per_block: int = 1024) -> np.ndarray:
    """(n,) each point's largest similarity to another point, block by block of rows (no
    n x n copy)."""
    n = S.shape[0]
    best = np.empty(n)
    for start in range(0, n, rows_per_block):
        block = np.array(S[start : start + rows_per_block], dtype=float)
        rows = np.arange(len(block))
        block[rows, start + rows] = -np.inf
        best[start : start + len(block)] = block.max(axis=1)
    return best


def _abandoned_text(n_iter: int) -> str:
    return (
        f"Affinity propagation abandoned after {n_iter} iterations: more than half of the "
        f"points exemplars in {DEGENERATE_ITERATIONS} of them at a preference "
        "below every point's best similarity to another (a degenerate state, never the "
        "answer); the result is that iteration's exemplar set"
    )


def _degenerate_watch(n: int):
    """``give_up(mask)`` for :func:`_pass_messages`: True once more than half of the n points
    have been exemplars in DEGENERATE_ITERATIONS iterations (not necessarily in a row: the
    state can flicker, 1,600 points held it for 1,000 iterations with dips below half)."""
    iterations = 0

    def give_up(mask: np.ndarray) -> bool:
        nonlocal iterations
        iterations += 2 * int(mask.sum()) > n
        return iterations >= DEGENERATE_ITERATIONS

    return give_up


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


def _with_one_adaptive_retry(S: np.ndarray, options: dict, retry=True) -> APResult:
    """AP with ``options``; when it does not converge (and ``retry``, True or a callable of
    the first result, says so), once more from the same start with adaptive damping. The
    repeat's result if it converged, else the first run's (with a warning); ``retried`` says
    whether a repeat was run."""
    with warnings.catch_warnings():
        warnings.simplefilter("ignore", AffinityPropagationWarning)
        first = affinity_propagation(S, **options)
        if first.converged:
            return first
        wanted = retry(first) if callable(retry) else True
        if wanted and not first.abandoned:
            again = affinity_propagation(S, adaptive_damping=True, **options)
    if first.abandoned:  # no retry: the state is left, not waited out
        warnings.warn(_abandoned_text(first.n_iter), AffinityPropagationWarning, stacklevel=3)
        return first
    if not wanted:
        warnings.warn(
            f"Affinity propagation did not converge in {options['max_iter']} iterations (not "
            "retried); the result is the last iteration's exemplar set",
            AffinityPropagationWarning,
            stacklevel=3,
        )
        return first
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
    trivially equal to itself: only a distance of 0 (two identical segments) says they are
    alike; any other is None (nothing to say).
    """
    n = S.shape[0]
    if n < 2:
        return None
    value = S[0, 1]
    if n == 2:
        return float(value) if value == 0 and S[1, 0] == 0 else None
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
    abandoned: bool = False


def _pass_messages(
    step, exemplar_mask, damping, max_iter, convergence_iter, adaptive, give_up=None
) -> _Run:
    """Iterate ``step(damping)`` until the exemplar set has been unchanged for
    ``convergence_iter`` iterations, watching for cycles of exemplar sets; stop, abandoned,
    when ``give_up(mask)`` (None: never) says so."""
    mask = np.zeros(0, dtype=bool)
    unchanged, n_iter, period, revisits = 0, 0, None, 0
    last_seen: dict[int, int] = {}
    for iteration in range(1, max_iter + 1):
        n_iter = iteration
        step(damping)
        new_mask = exemplar_mask()
        if give_up is not None and give_up(new_mask):
            return _Run(new_mask, n_iter, False, period, damping, abandoned=True)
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
    if run.abandoned:
        warnings.warn(_abandoned_text(run.n_iter), AffinityPropagationWarning, stacklevel=3)
        return False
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
