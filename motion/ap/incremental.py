"""Incremental AP: the messages (R, A) of an earlier run carried over to the points of a new
run (:func:`carry_messages`) or padded for points appended (:func:`extend_messages`), so
that AP starts from them instead of from zero."""

from __future__ import annotations

import numpy as np

from motion.ap.engine import message_array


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
