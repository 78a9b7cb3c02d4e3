"""One run per data set at a time, whoever launches it (the UI, the CLI, the sensor, the
schedule, ``run_all``).

Two runs of one data set at once read each other's stored values (a step reads the partition's
latest value, whoever wrote it), so a library could be built from the other run's clustering.
The runs the daemon launches (the UI's, the sensor's, the schedule's) wait in Dagster's run
queue: ``deploy/dagster.yaml`` limits the runs in progress to one per ``dagster/partition``
value. A run started outside the queue (``dagster job execute``, ``dagster asset materialize``,
``run_all``) passes :func:`claim_data_set` when its executor starts: it names its own process
in its tags (so a killed run can be told from a live one), fails the runs of the data set whose
process is gone (killed outright: Dagster cannot see it), and refuses, in one line naming it, to
run beside a live run of the same data set that started first. The claim itself is atomic: it
takes an exclusive lock on ``<DAGSTER_HOME>/locks/<data set>.lock`` (``flock``, released when the
run ends or its process dies, even by SIGKILL), which ``run_all`` takes too before its
in-process run exists; so two launches at the same moment cannot both pass. The stored values'
writer check (:func:`resources.stored_values.check_same_run`) is the second line of defence.
"""

from __future__ import annotations

import fcntl
import os
import socket
from collections.abc import Iterator
from contextlib import contextmanager
from pathlib import Path

import dagster as dg

from resources.mlflow_orphans import RUN_HOST_TAG, RUN_PID_TAG, process_exists

PARTITION_TAG = "dagster/partition"
IN_PROGRESS = (dg.DagsterRunStatus.STARTING, dg.DagsterRunStatus.STARTED)


class DataSetBusy(dg.DagsterError):
    """Another run of the same data set is in progress."""


def process_gone(run: dg.DagsterRun) -> str | None:
    """'<pid> on <host>' when the process of ``run`` (its run process tags) is known, on this
    host, and gone; else None."""
    host, pid = run.tags.get(RUN_HOST_TAG), run.tags.get(RUN_PID_TAG)
    if host is None or pid is None or host != socket.gethostname() or process_exists(pid):
        return None
    return f"{pid} on {host}"


def process_tags() -> dict[str, str]:
    """The tags that name this process as a run's own (for a run started in it)."""
    return {RUN_HOST_TAG: socket.gethostname(), RUN_PID_TAG: str(os.getpid())}


# the locks this process holds: data set -> (file descriptor, how many holds)
_HELD: dict[str, list[int]] = {}


def _lock_file(instance: dg.DagsterInstance, partition: str) -> Path:
    folder = Path(instance.root_directory) / "locks"
    folder.mkdir(parents=True, exist_ok=True)
    return folder / f"{partition}.lock"


@contextmanager
def holding_data_set(instance: dg.DagsterInstance, partition: str, holder: str) -> Iterator[None]:
    """The data set's lock for the body (see the module docstring); :class:`DataSetBusy`
    naming the holder (what its ``holder`` text said) when another process has it. A process
    may hold its own lock again (runs one after another in one process)."""
    key = str(_lock_file(instance, partition))
    if key in _HELD:
        _HELD[key][1] += 1
    else:
        fd = os.open(key, os.O_RDWR | os.O_CREAT, 0o644)
        try:
            fcntl.flock(fd, fcntl.LOCK_EX | fcntl.LOCK_NB)
        except BlockingIOError:
            held_by = os.pread(fd, 1000, 0).decode(errors="replace").strip() or "another process"
            os.close(fd)
            raise DataSetBusy(
                f"data set {partition!r} is held by {held_by}: one run per data set at a time; "
                "run again when it has finished (or end it in the UI: Runs, Terminate)"
            ) from None
        os.ftruncate(fd, 0)
        os.pwrite(fd, f"{holder} (process {os.getpid()} on {socket.gethostname()})".encode(), 0)
        _HELD[key] = [fd, 1]
    try:
        yield
    finally:
        _HELD[key][1] -= 1
        if _HELD[key][1] == 0:
            os.close(_HELD.pop(key)[0])  # closing the descriptor releases the lock


@contextmanager
def claim_data_set(instance: dg.DagsterInstance, run_id: str) -> Iterator[None]:
    """Held by the run's executor around its steps (see the module docstring): tag the run with
    this process, take the data set's lock, fail the data set's runs whose process is gone, and
    raise :class:`DataSetBusy` when a live run of the same data set holds it or started before
    this one."""
    instance.add_run_tags(run_id, process_tags())
    run = instance.get_run_by_id(run_id)
    partition = run.tags.get(PARTITION_TAG) if run else None
    if not partition:
        yield
        return
    with holding_data_set(instance, partition, f"run {run_id}"):
        _check_holders(instance, partition, run_id)
        yield


def check_data_set_free(instance: dg.DagsterInstance, partition: str) -> None:
    """Before a run of ``partition`` is started in this process outside the executors (the
    in-process runs of ``run_all``): fail the data set's runs whose process is gone, raise
    :class:`DataSetBusy` naming a live one."""
    _check_holders(instance, partition, None)


def _check_holders(instance: dg.DagsterInstance, partition: str, run_id: str | None) -> None:
    """The runs of ``partition`` in progress other than ``run_id``: those whose process is gone
    are failed; a live one that started before ``run_id`` (any live one when ``run_id`` is
    None) raises :class:`DataSetBusy`."""
    records = instance.get_run_records(
        filters=dg.RunsFilter(tags={PARTITION_TAG: partition}, statuses=list(IN_PROGRESS))
    )
    mine = next((r for r in records if r.dagster_run.run_id == run_id), None)
    if run_id is not None and mine is None:
        return
    for record in records:
        other = record.dagster_run
        if other.run_id == run_id:
            continue
        gone = process_gone(other)
        if gone is not None:
            instance.report_run_failed(other, f"the run was killed: its process {gone} is gone")
            continue
        if mine is None or (record.create_timestamp, other.run_id) < (
            mine.create_timestamp,
            run_id,
        ):
            where = (
                f"process {other.tags[RUN_PID_TAG]} on {other.tags.get(RUN_HOST_TAG, '?')}"
                if RUN_PID_TAG in other.tags
                else "no process named in its tags: a run of an older version?"
            )
            raise DataSetBusy(
                f"data set {partition!r} is held by run {other.run_id} ({other.status.value}, "
                f"{where}): one run per data set at a time; run again when it has finished (or "
                "end it in the UI: Runs, Terminate)"
            )
