"""Where a pipeline run's memory goes: the resident set of a process and its children, sampled
while it runs, and each step's peak read off the samples between its start and its end.

GNU time's maximum resident set (benchmarks/scale.py's peak) is one number for the whole run and
counts the file pages of the memory-mapped stored arrays a step reads (the kernel can drop
those); the samples split the resident set into its anonymous part (the arrays a step made)
and its file part (pages of files, mostly the stored arrays), per step.

    with MemoryTrace(pid) as trace:   # samples every 0.5 s in a thread
        ...                            # the run
    trace.step_peaks(intervals)        # {step: (peak total GB, peak anonymous GB)}
"""

from __future__ import annotations

import threading
import time
from dataclasses import dataclass, field

import psutil

GB = 2**30


@dataclass
class MemoryTrace:
    """Samples of the resident set of process ``pid`` and all its descendants, every
    ``interval`` seconds: (wall time (s since the epoch), total bytes, anonymous bytes)."""

    pid: int
    interval: float = 0.5
    samples: list[tuple[float, int, int]] = field(default_factory=list)

    def __enter__(self) -> MemoryTrace:
        self._stop = threading.Event()
        self._thread = threading.Thread(target=self._sample, daemon=True)
        self._thread.start()
        return self

    def __exit__(self, *exc) -> None:
        self._stop.set()
        self._thread.join()

    def _sample(self) -> None:
        while not self._stop.is_set():
            total = anonymous = 0
            try:
                root = psutil.Process(self.pid)
                processes = [root, *root.children(recursive=True)]
            except psutil.Error:  # the run has ended
                processes = []
            for process in processes:
                try:
                    total_bytes, anonymous_bytes = resident(process.pid)
                except OSError:  # it ended between the listing and the read
                    continue
                total += total_bytes
                anonymous += anonymous_bytes
            if processes:
                self.samples.append((time.time(), total, anonymous))
            self._stop.wait(self.interval)

    @property
    def peak_gb(self) -> tuple[float, float]:
        """The largest sampled (total, anonymous) resident set, GB (NaN without samples)."""
        if not self.samples:
            return float("nan"), float("nan")
        return max(s[1] for s in self.samples) / GB, max(s[2] for s in self.samples) / GB

    def step_peaks(self, intervals: dict[str, tuple[float, float]]) -> dict[str, tuple]:
        """{step: (its peak total GB, its peak anonymous GB)} over the samples within the step's
        (start, end) wall times (NaN for a step shorter than the sampling interval that no
        sample fell in)."""
        peaks = {}
        for step, (start, end) in intervals.items():
            inside = [s for s in self.samples if start <= s[0] <= end]
            if inside:
                peaks[step] = (max(s[1] for s in inside) / GB, max(s[2] for s in inside) / GB)
            else:
                peaks[step] = (float("nan"), float("nan"))
        return peaks


def resident(pid: int) -> tuple[int, int]:
    """(VmRSS, RssAnon) of process ``pid`` in bytes, from /proc/<pid>/status (Linux)."""
    values = {}
    with open(f"/proc/{pid}/status") as status:
        for line in status:
            key, _, rest = line.partition(":")
            if key in ("VmRSS", "RssAnon"):
                values[key] = int(rest.split()[0]) * 1024  # kB
    return values.get("VmRSS", 0), values.get("RssAnon", 0)
