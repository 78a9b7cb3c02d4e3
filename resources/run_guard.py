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
run beside a live run of the same data set that started first. The stored values' writer check
(:func:`resources.stored_values.check_same_run`) is the second line of defence.
"""

from __future__ import annotations

import os
import socket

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


def claim_data_set(instance: dg.DagsterInstance, run_id: str) -> None:
    """Called by the run's executor before its first step (see the module docstring): tag the
    run with this process, fail the data set's runs whose process is gone, and raise
    :class:`DataSetBusy` when a live run of the same data set started before this one."""
    instance.add_run_tags(run_id, process_tags())
    run = instance.get_run_by_id(run_id)
    partition = run.tags.get(PARTITION_TAG) if run else None
    if partition:
        _check_holders(instance, partition, run_id)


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
