"""What a dense step needs in memory, checked against a budget before it allocates.

The similarity of every model and the clusterings on it hold n x n float64 arrays: 8 n² bytes
each, 0.8 GB at n = 10,000 and 20 GB at n = 50,000. A step that would need more than the
budget stops before it allocates, naming what it needs and the budget, instead of driving the
machine into swap (or the out-of-memory killer) for hours.

The budget: ``MOTION_MEMORY_BUDGET_GB`` if set, else 80 % of the machine's physical memory
shared by the steps that run at once (``MOTION_MAX_CONCURRENT``, default 2).
"""

from __future__ import annotations

import os

GB = 2**30

# dense n x n float64 arrays a step holds at its peak (measured on the code as it is: S and
# the distances it is made from; AP's S, R, A and one update). Each baseline's figure is in its
# record (motion.baselines.registry.Baseline.dense_arrays).
DENSE_ARRAYS = {"similarity": 2.0, "ap": 4.0}


class MemoryBudgetError(MemoryError):
    """A step would need more memory than the budget (the message names both)."""


def memory_budget() -> int:
    """Bytes one step may use: ``MOTION_MEMORY_BUDGET_GB``, else 80 % of physical memory over
    ``MOTION_MAX_CONCURRENT`` (2)."""
    given = os.environ.get("MOTION_MEMORY_BUDGET_GB", "").strip()
    if given:
        try:
            gigabytes = float(given)
        except ValueError:
            raise ValueError(
                f"MOTION_MEMORY_BUDGET_GB must be a number of gigabytes, got {given!r}"
            ) from None
        if not gigabytes > 0:
            raise ValueError(f"MOTION_MEMORY_BUDGET_GB must be positive, got {given!r}")
        return int(gigabytes * GB)
    physical = os.sysconf("SC_PAGE_SIZE") * os.sysconf("SC_PHYS_PAGES")
    concurrent = max(1, int(os.environ.get("MOTION_MAX_CONCURRENT", "2") or 2))
    return int(0.8 * physical / concurrent)


def dense_bytes(n: int, arrays: float) -> int:
    """Bytes of ``arrays`` dense n x n float64 arrays."""
    return int(arrays * 8 * n * n)


def fits(kind: str | float, n: int, budget: int | None = None) -> bool:
    """Whether a step of ``kind`` on ``n`` segments fits in ``budget`` bytes (default
    :func:`memory_budget`)."""
    budget = memory_budget() if budget is None else budget
    return dense_bytes(n, dense_arrays(kind)) <= budget


def dense_arrays(kind: str | float) -> float:
    """The dense arrays of a step: ``kind`` a key of :data:`DENSE_ARRAYS`, or the figure itself
    (a baseline's ``dense_arrays``)."""
    return DENSE_ARRAYS[kind] if isinstance(kind, str) else float(kind)


# bytes per candidate column and segment of leveraged AP: S, R and A in float32
LEVERAGED_BYTES = 3 * 4


# ... on candidate pairs (no dense similarity beside): and the float64 distances of a block of
# rows of the columns being computed
LEVERAGED_PAIR_BYTES = LEVERAGED_BYTES + 8


def leveraged_candidates_cap(
    step: str, n: int, budget: int | None = None, dense_beside: bool = True
) -> int:
    """The most candidate exemplars leveraged AP on ``n`` segments may take within ``budget``
    bytes (default :func:`memory_budget`) beside the dense similarity it reads (one n x n
    float64 array): three (n, m) float32 arrays. ``dense_beside`` False: on candidate pairs,
    no dense similarity, LEVERAGED_PAIR_BYTES per segment and column. :class:`MemoryBudgetError`
    below 2."""
    budget = memory_budget() if budget is None else budget
    if not dense_beside:
        cap = budget // (LEVERAGED_PAIR_BYTES * n)
        if cap < 2:
            raise MemoryBudgetError(
                f"{step} at n = {n:,} segments: leveraged AP needs at least two candidate "
                f"columns ({size_text(2 * LEVERAGED_PAIR_BYTES * n)}), more than the memory "
                f"budget of {size_text(budget)} per step (MOTION_MEMORY_BUDGET_GB): not started"
            )
        return int(min(cap, n))
    cap = (budget - dense_bytes(n, 1.0)) // (LEVERAGED_BYTES * n)
    if cap < 2:
        raise MemoryBudgetError(
            f"{step} at n = {n:,} segments: leveraged AP needs its {n:,} x {n:,} float64 "
            f"similarity ({size_text(dense_bytes(n, 1.0))}) and at least two candidate columns, "
            f"more than the memory budget of {size_text(budget)} per step "
            "(MOTION_MEMORY_BUDGET_GB): not started"
        )
    return int(min(cap, n))


def check_fits(step: str, kind: str | float, n: int, budget: int | None = None) -> None:
    """:class:`MemoryBudgetError` when ``step`` (of ``kind``, see :func:`dense_arrays`)
    on ``n`` segments needs more than ``budget`` bytes (default :func:`memory_budget`)."""
    reason = over_budget(step, kind, n, budget)
    if reason is not None:
        raise MemoryBudgetError(f"{reason}: not started")


def over_budget(step: str, kind: str | float, n: int, budget: int | None = None) -> str | None:
    """Why ``step`` (of ``kind``, see :func:`dense_arrays`) on ``n`` segments does not fit in
    ``budget`` bytes (default :func:`memory_budget`), in one line; None when it fits."""
    budget = memory_budget() if budget is None else budget
    arrays = dense_arrays(kind)
    needed = dense_bytes(n, arrays)
    if needed <= budget:
        return None
    return (
        f"{step} at n = {n:,} segments needs about {size_text(needed)} ({arrays:g} dense "
        f"{n:,} x {n:,} float64 arrays), more than the memory budget of "
        f"{size_text(budget)} per step (MOTION_MEMORY_BUDGET_GB; default 80 % of the "
        "memory over MOTION_MAX_CONCURRENT steps)"
    )


def size_text(size: int) -> str:
    """``size`` bytes for a reader: '74.5 GB', '3.2 MB', '18.0 kB' (binary units)."""
    for unit, scale in (("GB", GB), ("MB", 2**20)):
        if size >= scale:
            return f"{size / scale:.1f} {unit}"
    return f"{size / 2**10:.1f} kB"
