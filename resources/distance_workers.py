"""Where the distance blocks of a similarity (and, on candidate pairs, of AP's columns) run
(:mod:`motion.similarity.parallel`): on the workers of a Dask cluster (``distributed``) when a
scheduler address is given, else in the step's own process.

The address: the step's ``scheduler_address`` config (``<model>_similarity``, and ``ap_<model>``
of a model that distributes its distances), else the environment's ``DASK_SCHEDULER_ADDRESS``
(Dask's own variable), else none. This is a cluster of its own, or the one the Dask executor
runs the steps on (``MOTION_DASK_ADDRESS``) provided it has a worker free besides the one
running the step, which waits on the blocks.
"""

from __future__ import annotations

import os
from collections.abc import Callable, Iterator, Sequence
from contextlib import ExitStack, contextmanager
from typing import Any

import dagster as dg

ADDRESS_VARIABLE = "DASK_SCHEDULER_ADDRESS"
CONNECT_TIMEOUT = 30  # seconds to reach the scheduler


class DistanceClusterError(RuntimeError):
    """The configured Dask scheduler cannot be reached (the message names it)."""


def scheduler_address(configured: str = "") -> str:
    """The scheduler to send distance blocks to: ``configured``, else
    ``DASK_SCHEDULER_ADDRESS``, else "" (this process)."""
    return configured.strip() or os.environ.get(ADDRESS_VARIABLE, "").strip()


class DaskBlocks:
    """A :class:`motion.similarity.parallel.BlockRunner` on a ``distributed.Client``: what every
    block shares is sent to every worker once (scattered; once per runner, however many ``run``
    calls share it: leveraged AP asks for columns round after round; so a shared value must
    not change while the runner lives), each block is one task, the results come back in the
    order of the blocks."""

    def __init__(self, client):
        self.client = client
        self._scattered: dict[int, tuple[Any, Any]] = {}  # id(value): (value, its future)

    def run(self, function: Callable, blocks: Sequence, shared: tuple = ()) -> list[Any]:
        everywhere = [self._on_every_worker(value) for value in shared]
        tasks = [self.client.submit(function, block, *everywhere, pure=False) for block in blocks]
        return self.client.gather(tasks)

    def _on_every_worker(self, value):
        # kept with its value, so that the id is not another object's while the runner lives
        if id(value) not in self._scattered:
            # scatter([value]): a list given as it is would be scattered element by element
            future = self.client.scatter([value], broadcast=True, hash=False)[0]
            self._scattered[id(value)] = (value, future)
        return self._scattered[id(value)][1]


@contextmanager
def distance_runner(address: str) -> Iterator[DaskBlocks | None]:
    """A :class:`DaskBlocks` connected to the scheduler at ``address`` for the duration of the
    block, or None (this process) for an empty address. :class:`DistanceClusterError` when the
    scheduler does not answer within CONNECT_TIMEOUT seconds."""
    if not address:
        yield None
        return
    from distributed import Client

    try:
        client = Client(address, timeout=CONNECT_TIMEOUT, set_as_default=False)
    except (OSError, TimeoutError) as error:
        raise DistanceClusterError(
            f"the Dask scheduler at {address} (scheduler_address or {ADDRESS_VARIABLE}) did "
            f"not answer within {CONNECT_TIMEOUT} s: {error}"
        ) from None
    with client:
        yield DaskBlocks(client)


@contextmanager
def step_distance_runner(configured: str, log: Callable[[str], Any], what: str):
    """For a step: :func:`distance_runner` at :func:`scheduler_address` (``configured``),
    logging "<what> by the Dask cluster at <address>" when there is one; a scheduler that does
    not answer fails the step with :class:`DistanceClusterError`'s one line."""
    address = scheduler_address(configured)
    with ExitStack() as stack:
        try:
            runner = stack.enter_context(distance_runner(address))
        except DistanceClusterError as error:
            raise dg.Failure(description=str(error)) from None
        if runner is not None:
            log(f"{what} by the Dask cluster at {address}")
        yield runner
