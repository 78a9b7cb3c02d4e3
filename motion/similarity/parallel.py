"""Independent blocks of one computation, run in this process or wherever a runner sends them
(the pipeline's runner sends them to a Dask cluster: resources/distance_workers.py).

A runner has one method, ``run(function, blocks, shared)``: ``function(block, *shared)`` for
every block, the results in the order of ``blocks``. ``shared`` is what every block needs
(e.g. every model), sent once per worker rather than once per block. This module knows no
engine: the domain code only cuts its work into blocks.
"""

from __future__ import annotations

from collections.abc import Callable, Sequence
from typing import Any, Protocol


class BlockRunner(Protocol):
    def run(self, function: Callable, blocks: Sequence, shared: tuple = ()) -> list[Any]: ...


class InProcess:
    """Every block here, one after the other."""

    def run(self, function: Callable, blocks: Sequence, shared: tuple = ()) -> list[Any]:
        return [function(block, *shared) for block in blocks]


def row_blocks(n: int, size: int) -> list[tuple[int, int]]:
    """(start, stop) of consecutive blocks of at most ``size`` rows covering 0..n."""
    if size < 1:
        raise ValueError(f"a block needs at least one row, got size {size}")
    return [(start, min(n, start + size)) for start in range(0, n, size)]
