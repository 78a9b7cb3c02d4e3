"""Compiled (numba) message updates for Affinity Propagation: dense, and on columns of
candidate exemplars (leveraged AP).

Each dense update walks the n x n arrays row by row, so one iteration reads S, R and A about
twice and writes R and A once, with no n x n temporaries (scikit-learn allocates several per
iteration). Rows are split across cores (``prange``); every row's arithmetic runs in a fixed
order, so results do not depend on the number of threads.

The preference is passed as a vector and stands in for the diagonal of S, which is never read:
the caller's S is used as it is, without a copy.

Maxima and minima go through :func:`_max` and :func:`_min` (LLVM's maxnum / minnum), not
Python's ``max``: numba compiles that to a compare and a branch, which LLVM does not turn into
SIMD code, and the max searches and clippings were then the slowest part of an iteration
(benchmarks/ap_dense.py). The inputs are finite (the callers check S and the preferences), and
for finite numbers the two give the same value, so results are unchanged to the last bit.
"""

from __future__ import annotations

import numba
import numpy as np
from llvmlite import ir
from numba import prange
from numba.core import cgutils, types
from numba.extending import intrinsic

COLUMN_BLOCK = 1024  # most columns per task when summing positive responsibilities


def _llvm_min_or_max(name: str):
    """An intrinsic ``f(x, y)`` for two floats of one type calling LLVM's ``llvm.<name>``,
    flagged "no NaNs, no signed zeros" so that the loop vectoriser may use it in reductions."""

    @intrinsic
    def min_or_max(typingctx, x, y):
        if not (isinstance(x, types.Float) and x == y):
            return None

        def codegen(context, builder, signature, args):
            float_type = context.get_value_type(signature.return_type)
            function = cgutils.get_or_insert_function(
                builder.module,
                ir.FunctionType(float_type, [float_type, float_type]),
                f"llvm.{name}.f{x.bitwidth}",
            )
            return builder.call(function, args, fastmath=("nnan", "nsz"))

        return x(x, y), codegen

    return min_or_max


_max = _llvm_min_or_max("maxnum")  # max(x, y) of two finite floats of one type
_min = _llvm_min_or_max("minnum")  # min(x, y) of two finite floats of one type


@numba.njit(inline="always", cache=True)
def _row_max(S, A, i, start, stop):  # pragma: no cover - compiled
    """max of a(i, k) + s(i, k) over start <= k < stop (-inf when the range is empty)."""
    best = S.dtype.type(-np.inf)
    for k in range(start, stop):
        best = _max(best, A[i, k] + S[i, k])
    return best


@numba.njit(inline="always", cache=True)
def _row_max_except(S, A, i, skip):  # pragma: no cover - compiled
    """max of a(i, k) + s(i, k) over all columns but ``skip`` (-1: none), as two vectorisable
    ranges."""
    return _max(_row_max(S, A, i, 0, max(skip, 0)), _row_max(S, A, i, skip + 1, S.shape[1]))


@numba.njit(inline="always", cache=True)
def _best_and_second(S, A, i, own, own_value, first):  # pragma: no cover - compiled
    """For row i, whose best a(i, k) + s(i, k) is ``first`` (column ``own``, -1: none, valued
    ``own_value``): the first column holding it and the best value of the other columns.

    One branch-free pass that LLVM vectorises: over the columns but ``own``, the first and last
    that equal ``first`` and the best value below it. Two columns at ``first`` make the second
    best ``first`` too; else it is the best below, with ``own_value`` when own is not the best.
    It replaced a scan that stopped at the first match (a compare and a branch per column) and
    a second pass for the best of the others: one update of R on NATOPS' 360 segments (DMP
    distances, one thread) 211 us -> 135 us, with the same bits."""
    no_value = S.dtype.type(-np.inf)
    n = np.int64(S.shape[1])
    low, high, below = n, np.int64(-1), no_value
    for k in range(n):
        value = A[i, k] + S[i, k]
        match = value == first and k != own
        low = min(low, np.int64(k) if match else n)
        high = max(high, np.int64(k) if match else np.int64(-1))
        below = _max(below, value if value < first and k != own else no_value)
    own_is_first = own >= 0 and own_value == first
    best = np.int64(own) if own_is_first and own < low else low
    if low < high or (own_is_first and low < n):  # first is held twice
        return best, first
    if best == own:
        return best, below
    return best, _max(below, own_value)


@numba.njit(inline="always", cache=True)
def _top_two(S, A, pref_i, i, own):  # pragma: no cover - compiled
    """The best and second best a(i, k) + s(i, k) of row i (as float64, so that the updates
    compute in float64 whatever the messages' dtype) and the column of the best (the first of
    equals); column ``own`` (-1: none) takes the preference ``pref_i`` instead of s.

    Two vectorised passes over the row while it is in cache: the best, then
    :func:`_best_and_second`."""
    no_value = S.dtype.type(-np.inf)
    own_value = A[i, own] + pref_i if own >= 0 else no_value
    first = _max(_row_max_except(S, A, i, own), own_value)
    best, second = _best_and_second(S, A, i, own, own_value, first)
    return np.float64(first), np.float64(second), best


@numba.njit(parallel=True, cache=True)
def dense_responsibilities(S, pref, A, R, damping):  # pragma: no cover - compiled
    """R <- damping R + (1 - damping) (s(i,k) - max_{k' != k} [a(i,k') + s(i,k')]).

    Per row: the best and second best a + s (the diagonal taking the preference), then one
    branch-free, vectorisable pass over the row, then the two special entries (the best
    column, which competes with the second best, and the diagonal) written apart.
    """
    n = S.shape[0]
    keep = R.dtype.type(damping)
    take = R.dtype.type(1.0 - damping)
    for i in prange(n):
        first, second, best = _top_two(S, A, pref[i], i, i)
        old_best = R[i, best]
        old_diagonal = R[i, i]
        for k in range(n):
            R[i, k] = keep * R[i, k] + take * (S[i, k] - first)
        s_best = pref[i] if best == i else S[i, best]
        R[i, best] = keep * old_best + take * (s_best - second)
        if best != i:
            R[i, i] = keep * old_diagonal + take * (pref[i] - first)


@numba.njit(parallel=True, cache=True)
def dense_availabilities(R, support, A, damping):  # pragma: no cover - compiled
    """A <- damping A + (1 - damping) a_new, eq. (6), from the column support."""
    n = R.shape[0]
    keep = A.dtype.type(damping)
    take = A.dtype.type(1.0 - damping)
    for i in prange(n):
        old_diagonal = A[i, i]
        for k in range(n):
            A[i, k] = keep * A[i, k] + take * _min(support[k] - _max(np.float64(R[i, k]), 0.0), 0.0)
        A[i, i] = keep * old_diagonal + take * (support[i] - R[i, i])


@numba.njit(parallel=True, cache=True)
def columns_responsibilities(S, pref, own_column, A, R, damping):  # pragma: no cover
    """As :func:`dense_responsibilities` on an (n, m) similarity to m candidate exemplars:
    row i's own column ``own_column[i]`` (-1 if its point is no candidate) takes ``pref[i]``."""
    n, m = S.shape
    keep = R.dtype.type(damping)
    take = R.dtype.type(1.0 - damping)
    for i in prange(n):
        own = own_column[i]
        first, second, best = _top_two(S, A, pref[i], i, own)
        old_best = R[i, best]
        old_own = R[i, own] if own >= 0 else 0.0
        for k in range(m):
            R[i, k] = keep * R[i, k] + take * (S[i, k] - first)
        s_best = pref[i] if best == own else S[i, best]
        R[i, best] = keep * old_best + take * (s_best - second)
        if own >= 0 and best != own:
            R[i, own] = keep * old_own + take * (pref[i] - first)


@numba.njit(parallel=True, cache=True)
def column_support(R, owner, support, threads):  # pragma: no cover - compiled
    """support[k] <- r(owner[k], k) + sum_{i != owner[k]} max(0, r(i, k)) for R (n, m), the
    column of point owner[k] (dense: m = n, owner[k] = k), rows summed in order so that the
    result does not depend on the number of threads (nor on the block of columns a task
    takes: at most COLUMN_BLOCK, and at least one block for each of ``threads``)."""
    n, m = R.shape
    block_size = max(1, min(COLUMN_BLOCK, (m + threads - 1) // threads))
    n_blocks = (m + block_size - 1) // block_size
    zero = R.dtype.type(0.0)
    for block in prange(n_blocks):
        start = block * block_size
        stop = min(start + block_size, m)
        total = np.zeros(stop - start, R.dtype)  # a local row: the sums stay in cache
        for i in range(n):
            row = R[i, start:stop]
            for k in range(stop - start):
                total[k] += _max(row[k], zero)
        for k in range(start, stop):
            own = R[owner[k], k]
            support[k] = total[k - start] + (own - _max(own, zero))


@numba.njit(parallel=True, cache=True)
def columns_availabilities(R, support, own_column, A, damping):  # pragma: no cover
    """As :func:`dense_availabilities` for the (n, m) messages; a row's own column is its
    self-availability."""
    n, m = R.shape
    keep = A.dtype.type(damping)
    take = A.dtype.type(1.0 - damping)
    for i in prange(n):
        own = own_column[i]
        old_own = A[i, own] if own >= 0 else 0.0
        for k in range(m):
            A[i, k] = keep * A[i, k] + take * _min(support[k] - _max(np.float64(R[i, k]), 0.0), 0.0)
        if own >= 0:
            A[i, own] = keep * old_own + take * (support[own] - R[i, own])
