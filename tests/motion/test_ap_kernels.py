"""The compiled AP message updates (motion.ap._kernels), one step at a time, against eqs. (5)
and (6) of Frey & Dueck written with numpy, for the dense (n, n) layout and the leveraged (n, m)
one (m candidate columns). Small integer-valued inputs make ties common (the max searches' "first
of equals" and "second best equals the best" cases) and keep the arithmetic exact at damping
0.5, so the kernels' results must equal the reference to the last bit, in float64 and float32;
at damping 0.9 (float64) the responsibilities still must, the availabilities' sums round."""

import numpy as np
from hypothesis import given, settings
from hypothesis import strategies as st

from motion.ap import _kernels as kernels


def similarities_with_preference(S, pref, owner):
    """S (n, m) with each candidate column's own point taking its preference."""
    S = S.astype(float)
    S[owner, np.arange(S.shape[1])] = pref[owner]
    return S


def reference_responsibilities(S, pref, owner, A, R, damping):
    """Eq. (5): r(i, k) <- d r(i, k) + (1 - d) (s(i, k) - max_{k' != k} [a(i, k') + s(i, k')])."""
    S = similarities_with_preference(S, pref, owner)
    values = A + S
    n, m = S.shape
    competitor = np.empty((n, m))
    for k in range(m):
        competitor[:, k] = np.delete(values, k, axis=1).max(axis=1) if m > 1 else -np.inf
    return damping * R + (1 - damping) * (S - competitor)


def reference_availabilities(R, owner, A, damping):
    """Eq. (6): a(i, k) = min(0, r(k, k) + sum_{i' not in {i, k}} max(0, r(i', k))) for i != k,
    a(k, k) = sum_{i' != k} max(0, r(i', k)); k's own row is owner[k]."""
    n, m = R.shape
    new = np.empty((n, m))
    for k in range(m):
        positive = np.maximum(R[:, k], 0.0)
        for i in range(n):
            if i == owner[k]:
                new[i, k] = positive.sum() - positive[i]
            else:
                others = positive.sum() - positive[i] - positive[owner[k]]
                new[i, k] = min(0.0, R[owner[k], k] + others)
    return damping * A + (1 - damping) * new


@st.composite
def messages(draw):
    """(S, pref, owner, A, R, dense, dtype, damping, threads) for n points and m candidate columns;
    m == n with owner = identity is the dense layout."""
    n = draw(st.integers(2, 12))
    dense = draw(st.booleans())
    m = n if dense else draw(st.integers(2, n))
    owner = (
        np.arange(n)
        if dense
        else np.sort(np.random.default_rng(draw(st.integers(0, 999))).choice(n, m, replace=False))
    )
    values = st.integers(-6, 6)

    def matrix(rows, cols):
        return np.array(
            draw(st.lists(values, min_size=rows * cols, max_size=rows * cols)), float
        ).reshape(rows, cols)

    dtype = draw(st.sampled_from([np.float64, np.float32]))
    damping = 0.5 if dtype == np.float32 else draw(st.sampled_from([0.5, 0.9]))
    pref = np.array(draw(st.lists(values, min_size=n, max_size=n)), float)
    return (
        matrix(n, m),
        pref,
        owner,
        matrix(n, m),
        matrix(n, m),
        dense,
        dtype,
        damping,
        draw(st.integers(1, 3)),
    )


@settings(max_examples=300, deadline=None)
@given(case=messages())
def test_one_step_of_the_kernels_is_eqs_5_and_6(case):
    S, pref, owner, A, R, dense, dtype, damping, threads = case
    n, m = S.shape
    expected_R = reference_responsibilities(S, pref, owner, A, R, damping)

    S_, A_, R_, pref_ = (np.ascontiguousarray(x, dtype) for x in (S, A, R, pref))
    own_column = np.full(n, -1, dtype=np.int64)
    own_column[owner] = np.arange(m)
    if dense:
        kernels.dense_responsibilities(S_, pref_, A_, R_, damping)
    else:
        kernels.columns_responsibilities(S_, pref_, own_column, A_, R_, damping)
    np.testing.assert_array_equal(R_, expected_R.astype(dtype))

    expected_A = reference_availabilities(R_.astype(float), owner, A, damping)
    support = np.empty(m, dtype)
    kernels.column_support(R_, owner.astype(np.int64), support, threads)
    if dense:
        kernels.dense_availabilities(R_, support, A_, damping)
    else:
        kernels.columns_availabilities(R_, support, own_column, A_, damping)
    if damping == 0.5:  # every sum exact
        np.testing.assert_array_equal(A_, expected_A.astype(dtype))
    else:  # the sums of r(i, k) / 10 round, and eq. (6) adds them in another order
        np.testing.assert_allclose(A_, expected_A, rtol=1e-12, atol=1e-12)


def test_column_support_does_not_depend_on_the_threads_asked_for():
    """Real-valued responsibilities (sums that round): the same bits for any block layout."""
    R = np.random.default_rng(3).normal(size=(500, 3000))
    owner = np.arange(3000) % 500
    results = []
    for threads in (1, 2, 3, 7):
        support = np.empty(3000)
        kernels.column_support(R, owner, support, threads)
        results.append(support)
    for support in results[1:]:
        np.testing.assert_array_equal(support, results[0])
    expected = (
        np.maximum(R, 0).sum(axis=0)
        + R[owner, np.arange(3000)]
        - np.maximum(R[owner, np.arange(3000)], 0)
    )
    np.testing.assert_allclose(results[0], expected, rtol=1e-12, atol=1e-9)
