"""What `make run` shows while its data sets run side by side: each data set's assets done of
those its run plans, and the step running, read from the Dagster instance's event log of the
data set's run (the child process's run, found by its ``motion.run_pid`` tag).

On a terminal one live line per data set, redrawn in place; otherwise (a CI log, a pipe) a
plain line per data set when its count has moved and at least ``PLAIN_INTERVAL`` seconds
have passed since its last one::

    progress blocks: 12/35 assets, running ap_dmp
"""

from __future__ import annotations

import datetime
import shutil
import sys
import time
from dataclasses import dataclass

import dagster as dg

from resources.mlflow_orphans import RUN_PID_TAG

PLAIN_INTERVAL = 10.0  # seconds between two plain lines of one data set
EVENTS = {
    dg.DagsterEventType.ASSET_MATERIALIZATION_PLANNED,
    dg.DagsterEventType.ASSET_MATERIALIZATION,
    dg.DagsterEventType.STEP_START,
    dg.DagsterEventType.STEP_SUCCESS,
    dg.DagsterEventType.STEP_FAILURE,
    dg.DagsterEventType.STEP_SKIPPED,
}


@dataclass(frozen=True)
class Status:
    """One data set's run so far: assets ``done`` of ``planned``, the steps ``running``."""

    done: int
    planned: int
    running: tuple[str, ...]

    def line(self, name: str) -> str:
        if not self.planned:
            return f"progress {name}: starting"
        running = f", running {', '.join(self.running)}" if self.running else ""
        return f"progress {name}: {self.done}/{self.planned} assets{running}"


def status_of(
    instance: dg.DagsterInstance, pid: int, since: datetime.datetime | None = None
) -> Status | None:
    """The status of the run whose ``motion.run_pid`` tag is ``pid`` (created after ``since``:
    an old run of a process with the same id does not count); None before it exists."""
    found = dg.RunsFilter(tags={RUN_PID_TAG: str(pid)}, created_after=since)
    runs = instance.get_runs(found, limit=1)
    if not runs:
        return None
    planned = done = 0
    started: dict[str, None] = {}
    for entry in instance.all_logs(runs[0].run_id, of_type=EVENTS):
        event = entry.dagster_event
        kind = event.event_type
        if kind == dg.DagsterEventType.ASSET_MATERIALIZATION_PLANNED:
            planned += 1
        elif kind == dg.DagsterEventType.ASSET_MATERIALIZATION:
            done += 1
        elif kind == dg.DagsterEventType.STEP_START:
            started[event.step_key] = None
        else:
            started.pop(event.step_key, None)
    return Status(done, planned, tuple(started))


class ProgressLines:
    """The live lines (a terminal) or plain lines (anything else) of the running data sets."""

    def __init__(self, instance: dg.DagsterInstance, stream=None):
        self.instance = instance
        self.stream = stream or sys.stdout
        self.live = self.stream.isatty()
        self.drawn = 0  # live lines on the screen, to redraw or clear
        self.last: dict[str, tuple[float, Status]] = {}
        self.since = datetime.datetime.now(datetime.UTC)  # the runs of this run_all only

    def show(self, running: dict[str, int]) -> None:
        """Show each data set of ``running`` {name: its process id}."""
        statuses = {}
        for name, pid in running.items():
            try:
                status = status_of(self.instance, pid, self.since)
            except Exception:  # noqa: BLE001 - progress is a courtesy; the run goes on
                status = None
            statuses[name] = status or Status(0, 0, ())
        if self.live:
            self.clear()
            width = shutil.get_terminal_size().columns - 1
            for name, status in statuses.items():
                self.stream.write(status.line(name)[:width] + "\n")
            self.drawn = len(statuses)
        else:
            now = time.monotonic()
            for name, status in statuses.items():
                when, before = self.last.get(name, (float("-inf"), None))
                moved = before is None or status.done != before.done
                if moved and now - when >= PLAIN_INTERVAL:
                    self.stream.write(status.line(name) + "\n")
                    self.last[name] = (now, status)
        self.stream.flush()

    def clear(self) -> None:
        """Take the live lines off the screen (before other output is printed)."""
        if self.live and self.drawn:
            self.stream.write(f"\x1b[{self.drawn}F\x1b[J")
            self.stream.flush()
        self.drawn = 0
