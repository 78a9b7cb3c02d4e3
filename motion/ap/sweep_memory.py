"""The process's memory of its last preference sweeps (:class:`SweepMemory`), so that two
steps of one run that sweep the same similarity compute it once."""

from __future__ import annotations

from collections import OrderedDict
from collections.abc import Callable


class SweepMemory:
    """The last ``capacity`` sweeps (and resampling stabilities) computed in this process, by
    the similarity's content and AP's options, least recently used first out.

    Why: ``ap_<model>`` at preference 'silhouette' and ``preference_sweep_<model>`` sweep the
    same S on the same grid in one run, and AP is deterministic, so the second reads the
    first's results (the same numbers; a process of its own, e.g. the multiprocess executor's,
    computes them again). Its one instance is :data:`SWEEP_MEMORY`, owned by this module and read by
    :func:`motion.ap.sweep.sweep_preferences`;
    ``SWEEP_MEMORY.clear()`` forgets everything (a test that counts AP runs does)."""

    def __init__(self, capacity: int):
        self.capacity = capacity
        self._values: OrderedDict[tuple, object] = OrderedDict()

    def __len__(self) -> int:
        return len(self._values)

    def clear(self) -> None:
        self._values.clear()

    def get_or_compute(self, key: tuple, compute: Callable[[], object]):
        """The value remembered for ``key``, else ``compute()``'s, remembered."""
        if key in self._values:
            self._values.move_to_end(key)
            return self._values[key]
        value = compute()
        self._values[key] = value
        while len(self._values) > self.capacity:
            self._values.popitem(last=False)
        return value


REMEMBERED_SWEEPS = 8
SWEEP_MEMORY = SweepMemory(REMEMBERED_SWEEPS)
