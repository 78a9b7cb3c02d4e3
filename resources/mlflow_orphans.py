"""Runs that nothing will ever end: a nested MLflow run left RUNNING by a process killed
outright (SIGKILL, lost power) or by a Dagster run that has finished, and the Dagster run of such
a process, which Dagster cannot see die. :func:`end_abandoned_runs` ends them, and every step's
MLflow resource (:mod:`resources.mlflow_tracking`) calls it before it opens a run.

The tags here say which process a run belongs to; the Dask executor
(pipelines/dask_executor.py) and the run guard (resources/run_guard.py) put the same two on
their Dagster runs.
"""

from __future__ import annotations

import os
import socket

HOST_TAG, PID_TAG = "motion.host", "motion.pid"  # the process that opened a nested run
# the process whose end ends the Dagster run (where Dagster cannot see it die, see
# _run_process); older runs carry RUN_PROCESS_TAG "true": the step's own process was it. The
# Dask executor (pipelines/dask_executor.py) puts the same two tags on its Dagster run.
RUN_HOST_TAG, RUN_PID_TAG = "motion.run_host", "motion.run_pid"
RUN_PROCESS_TAG = "motion.run_process"
ENDED_BY_TAG = "motion.ended_by"  # why a later run ended a run left RUNNING


def end_abandoned_runs(client, experiment_id: str, context) -> None:
    """End the RUNNING runs that nothing will ever end: those of a Dagster run that has
    finished, or opened by a process of this host that no longer exists (a run killed with
    SIGKILL, a machine that lost power). They and their parent become KILLED, tagged
    ``motion.ended_by``; a Dagster run still STARTED whose run process was that process
    (in-process execution) is reported failed, so that Dagster tells the same story."""
    running = client.search_runs([experiment_id], "attributes.status = 'RUNNING'", max_results=1000)
    for run in running:
        tags = run.data.tags
        if tags.get("dagster_run_id") == context.run.run_id:
            continue
        reason = why_abandoned(tags, context.instance)
        if reason:
            client.set_tag(run.info.run_id, ENDED_BY_TAG, reason)
            client.set_terminated(run.info.run_id, status="KILLED")
            parent_id = tags.get("mlflow.parentRunId")
            killed = "SUCCESS" not in reason  # not a stray run of a run that succeeded
            if killed and parent_id and client.get_run(parent_id).info.status != "KILLED":
                client.set_tag(parent_id, ENDED_BY_TAG, reason)
                client.set_terminated(parent_id, status="KILLED")
            fail_orphaned_dagster_run(context.instance, tags, reason)


def run_process(context) -> dict[str, str]:
    """{RUN_HOST_TAG: host, RUN_PID_TAG: pid} of the process whose end ends the step's Dagster
    run: the step's own process in an in-process run; in a multiprocess run the step process's
    parent (the run's process, or the forkserver it started, which exits with it); on Dask
    workers the run's own process, which the Dask executor names in the run's tags (a worker
    outlives its runs). Empty when none is known."""
    run_tags = context.run.tags
    # first: a worker rebuilds the job from its own environment, whose executor may differ
    if RUN_PID_TAG in run_tags and RUN_HOST_TAG in run_tags:
        return {RUN_HOST_TAG: run_tags[RUN_HOST_TAG], RUN_PID_TAG: run_tags[RUN_PID_TAG]}
    executor = context.job_def.executor_def.name
    here = socket.gethostname()
    if executor == "in_process":
        return {RUN_HOST_TAG: here, RUN_PID_TAG: str(os.getpid())}
    if executor == "multiprocess":
        return {RUN_HOST_TAG: here, RUN_PID_TAG: str(os.getppid())}
    return {}


def _run_process_gone(tags: dict[str, str]) -> str | None:
    """'<pid> on <host>' when the process whose end ends the run of a nested run with these
    tags is known, on this host, and gone; else None."""
    if RUN_PID_TAG in tags:
        host, pid = tags.get(RUN_HOST_TAG, tags.get(HOST_TAG)), tags[RUN_PID_TAG]
    elif tags.get(RUN_PROCESS_TAG) == "true" and PID_TAG in tags:  # an older run
        host, pid = tags.get(HOST_TAG), tags[PID_TAG]
    else:
        return None
    if host != socket.gethostname() or process_exists(pid):
        return None
    return f"{pid} on {host}"


def fail_orphaned_dagster_run(instance, tags: dict[str, str], reason: str) -> None:
    """Report the Dagster run of an abandoned MLflow run failed when it is still STARTED and
    the process whose end ends it is gone (Dagster cannot see a run process killed
    outright)."""
    import dagster as dg

    if _run_process_gone(tags) is None:
        return
    dagster_run = instance.get_run_by_id(tags.get("dagster_run_id", ""))
    if dagster_run is not None and dagster_run.status == dg.DagsterRunStatus.STARTED:
        instance.report_run_failed(dagster_run, f"the run was killed: {reason}")


def process_exists(pid: str) -> bool:
    """Whether process ``pid`` (of this host) still runs; True when that cannot be told."""
    try:
        os.kill(int(pid), 0)
    except ProcessLookupError:
        return False
    except (PermissionError, ValueError):
        return True
    return True


def why_abandoned(tags: dict[str, str], instance) -> str | None:
    """Why a RUNNING MLflow run with these tags will never end by itself, or None."""
    # the processes first: a killed run's Dagster run may already be failed (by the next
    # run's claim of the data set, resources/run_guard.py), and a gone process says why
    if tags.get(HOST_TAG) == socket.gethostname() and PID_TAG in tags:
        if not process_exists(tags[PID_TAG]):
            return f"its process {tags[PID_TAG]} on {tags[HOST_TAG]} is gone"
    gone = _run_process_gone(tags)  # e.g. a step on a Dask worker, whose run was killed
    if gone is not None:
        return f"its Dagster run's process {gone} is gone"
    dagster_run = (
        instance.get_run_by_id(tags["dagster_run_id"]) if "dagster_run_id" in tags else None
    )
    if dagster_run is not None and dagster_run.is_finished:
        return f"its Dagster run ended ({dagster_run.status.value})"
    return None
