"""Whole columns of expensive pair distances kept per process, so that the steps of one
in-process run that read the same stored candidate pairs compute each column once.

``ap_hmm`` runs leveraged AP on the HMM's candidate pairs
(:mod:`motion.similarity.candidate_pairs`): every round computes the eq. (4) distances of all n
segments to its candidate exemplars (2 n forward passes a column), and its exemplars' columns
once more to assign and refine. The fused branch's AP computes the HMM distances of its own
candidates again, and its first round's candidates are the HMM's (the same seeded draw).
Measured at 2,400 segments (the scale set): of the 5,000 columns ap_hmm's five rounds asked
for, 2,101 were computed, 262 of them computed in an earlier round already, and the
exemplars' columns 15 times more.

:data:`MEMO` keeps such columns, unscaled (the distances before the model's scaling, float64,
so a column read from it is the column computed), keyed by the candidate pairs' ``key`` (made
when the pairs are made, kept through pickling: every copy loaded from the store shares it).
It holds at most ``limit`` bytes in all (COLUMN_MEMO_BYTES); a computation that would not fit
after the other keys' columns are let go (least recently used first) is not kept, and its
columns are computed as before. Only distances that opt in (a ``memoised = True`` attribute:
the HMM's and DTW's) are kept: Euclidean columns cost less than their copy.
"""

from __future__ import annotations

import threading
from collections import OrderedDict

import numpy as np

COLUMN_MEMO_BYTES = 512 * 2**20  # 512 MiB: 6,700 columns of 10,000 segments


class ColumnMemo:
    """Columns of unscaled distances (n,) float64 by (key, column index), at most ``limit``
    bytes in all. Thread-safe (Dask's threads may share a process)."""

    def __init__(self, limit: int = COLUMN_MEMO_BYTES):
        self.limit = limit
        self._columns: OrderedDict[str, dict[int, np.ndarray]] = OrderedDict()
        self._bytes: dict[str, int] = {}
        self._lock = threading.Lock()

    @property
    def nbytes(self) -> int:
        return sum(self._bytes.values())

    def known(self, key: str, columns: np.ndarray) -> dict[int, np.ndarray]:
        """{column: its (n,) distances} of ``columns`` that are kept under ``key``."""
        with self._lock:
            kept = self._columns.get(key)
            if kept is None:
                return {}
            self._columns.move_to_end(key)
            return {int(c): kept[int(c)] for c in columns if int(c) in kept}

    def room_for(self, key: str, nbytes: int) -> bool:
        """Whether ``nbytes`` more fit under ``key``, letting other keys' columns go (least
        recently used first) to make room; False (nothing let go) when they would not."""
        with self._lock:
            if self._bytes.get(key, 0) + nbytes > self.limit:
                return False
            for other in list(self._columns):  # least recently used first
                if self.nbytes + nbytes <= self.limit:
                    break
                if other != key:
                    del self._columns[other]
                    del self._bytes[other]
            return True

    def keep(self, key: str, columns: np.ndarray, values: np.ndarray) -> None:
        """Keep ``values`` (len(columns), n): row j the distances of column ``columns[j]``."""
        with self._lock:
            kept = self._columns.setdefault(key, {})
            self._columns.move_to_end(key)
            for column, row in zip(columns, values, strict=True):
                if int(column) not in kept:
                    kept[int(column)] = row
                    self._bytes[key] = self._bytes.get(key, 0) + row.nbytes

    def clear(self) -> None:
        with self._lock:
            self._columns.clear()
            self._bytes.clear()


MEMO = ColumnMemo()
