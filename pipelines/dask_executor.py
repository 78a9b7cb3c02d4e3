"""dagster-dask's executor, with its step arguments hidden from Dask's graph parser.

dagster-dask 0.29.27 submits each step as ``client.submit(query_on_dask_worker, dependencies,
recon_job, dagster_run, run_config, step_keys, instance_ref, known_state)``. Dask (every
version with a task spec, and the scheduler of older ones too) walks tuple arguments looking for
keys; Dagster's ``@record`` classes (``AssetKey``, partition subsets inside ``known_state``)
are named tuples that forbid iteration, so every run fails with "Iteration is not allowed on
`@record` ...". Here the same arguments travel inside one opaque object and dagster-dask's
own worker function unpacks them; cluster config, step ordering through futures and resource
tags are dagster-dask's code path.

The two private Dagster names imported here (``raise_execution_interrupts``,
``iterate_with_context``) are the ones dagster-dask's own loop uses to turn Ctrl-C into a clean
interruption while it waits on the futures; this module is their only user, and
tests/pipelines/test_private_library_names.py fails if an upgrade moves them.
"""

from __future__ import annotations

import os
import socket

import dagster as dg
import dask.distributed
from dagster._core.errors import raise_execution_interrupts
from dagster._utils import iterate_with_context
from dagster_dask.executor import (
    DaskExecutor,
    get_dask_resource_requirements,
    query_on_dask_worker,
)
from dagster_dask.executor import dask_executor as upstream_dask_executor

from resources.mlflow_orphans import RUN_HOST_TAG, RUN_PID_TAG


class _Opaque:
    """A holder Dask does not look into (it is neither a tuple, list nor dict)."""

    __slots__ = ("value",)

    def __init__(self, value):
        self.value = value


def _run_step(dependencies, packed: _Opaque):
    """On a worker: dagster-dask's step function with the unpacked arguments."""
    return query_on_dask_worker(dependencies, *packed.value)


class OpaqueArgumentsDaskExecutor(DaskExecutor):
    """Submits steps like :class:`dagster_dask.executor.DaskExecutor`, arguments wrapped."""

    def execute(self, plan_context, execution_plan):
        dg._check.invariant(
            plan_context.instance.is_persistent,
            "Dask execution requires a persistent DagsterInstance ($DAGSTER_HOME)",
        )
        job_name = plan_context.job_name
        if self.cluster_type == "existing":
            cluster = self.cluster_configuration["address"]
        elif self.cluster_type == "local":
            cluster = dask.distributed.LocalCluster(**self.build_dict(job_name))
        else:
            raise ValueError(f"cluster {self.cluster_type!r}: only 'existing' and 'local' here")
        instance_ref = plan_context.instance.get_ref()
        # the run's own process, named for the next run's reconciliation: a worker outlives
        # the run, so only this process's end tells that the run is gone
        run_id = plan_context.dagster_run.run_id
        plan_context.instance.add_run_tags(
            run_id, {RUN_HOST_TAG: socket.gethostname(), RUN_PID_TAG: str(os.getpid())}
        )
        dagster_run = plan_context.instance.get_run_by_id(run_id)
        with dask.distributed.Client(cluster) as client:
            futures, ordered = {}, []
            for level in execution_plan.get_steps_to_execute_by_level():
                for step in level:
                    dependencies = [
                        futures[key]
                        for step_input in step.step_inputs
                        for key in step_input.dependency_keys
                    ]
                    packed = _Opaque(
                        (
                            plan_context.reconstructable_job,
                            dagster_run,
                            plan_context.run_config,
                            [step.key],
                            instance_ref,
                            execution_plan.known_state,
                        )
                    )
                    future = client.submit(
                        _run_step,
                        dependencies,
                        packed,
                        key=f"{job_name}.{step.key}",
                        resources=get_dask_resource_requirements(step.tags),
                    )
                    futures[step.key] = future
                    ordered.append(future)
            completed = dask.distributed.as_completed(ordered, with_results=True)
            for _, events in iterate_with_context(raise_execution_interrupts, completed):
                yield from events


@dg.executor(
    name="dask",
    config_schema=upstream_dask_executor.config_schema,
    requirements=dg.multiple_process_executor_requirements(),
)
def dask_executor(init_context):
    """dagster-dask's executor (same config: ``cluster: {existing: {address}}`` or ``local``)."""
    ((cluster_type, cluster_configuration),) = init_context.executor_config["cluster"].items()
    return OpaqueArgumentsDaskExecutor(cluster_type, cluster_configuration)
