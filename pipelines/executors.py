"""Which executor runs the steps, chosen by environment (read when the code location loads).

- ``MOTION_EXECUTOR`` unset or ``in_process``: every step in the run's own process, one after
  the other, as ``make run`` does. The default, because a step process costs more than most
  steps do: blocks through the Dagster CLI takes 33 s in-process and 158 s with the
  multiprocess executor, ``make run`` 31 s (benchmarks/results/pipeline_<dataset>.md).
- ``MOTION_EXECUTOR=multiprocess``: Dagster's multiprocess executor, at most
  ``MOTION_MAX_CONCURRENT`` (default 2, one per core of the reference machine) steps at once.
  Each step process gets ``NUMBA_NUM_THREADS`` = cores // concurrent steps (unless it is set
  already): two steps with two numba threads each on two cores run AP up to 1.9x slower per
  iteration than with one each (benchmarks/results/ap_threads.md).
- ``MOTION_EXECUTOR=dask``: dagster-dask's executor (``pip install -e '.[dask]'``; wrapped in
  pipelines/dask_executor.py so that it runs with current Dask) against the
  ``distributed`` scheduler at ``MOTION_DASK_ADDRESS`` (e.g. ``tcp://10.0.0.5:8786``); without
  an address it starts a local cluster. Every worker must see the same data root, Dagster
  storage and MLflow store (a shared file system, or an MLflow server).

Whatever the executor, the pipeline's processes run BLAS (numpy's OpenBLAS) and scikit-learn's
OpenMP (K-means) on one thread (:func:`one_library_thread`, applied when the code location
loads); numba's threads, AP's, are set apart (:func:`motion.ap.engine.ap_threads`). The algebra
is small (a 10 x 10 solve per DMP fit, K forward passes per HMM, K-means on a few hundred
segments) and a second thread only waits for the first. Measured on the 2-core reference
machine: a 10 x 10 ``np.linalg.solve`` takes 4 us on one thread, 11 us on two with the other
core idle and 12,600 us on two while another process keeps that core busy, which is the case
whenever two data sets or steps run at once; one K-means run on 360 x 20 features 1.4 ms on
one thread, 1.8 ms on two, 5.8 ms on two beside a busy process.
"""

from __future__ import annotations

import os

import dagster as dg

from resources.run_guard import claim_data_set


def one_library_thread() -> None:
    """BLAS and OpenMP libraries on one thread in this process (threadpoolctl; numba keeps its
    own count) and BLAS in the processes it starts (``OPENBLAS_NUM_THREADS``)."""
    from threadpoolctl import threadpool_limits

    os.environ.setdefault("OPENBLAS_NUM_THREADS", "1")
    threadpool_limits(limits=1)


def step_threads(max_concurrent: int, cores: int | None = None) -> int:
    """Threads per step so that ``max_concurrent`` steps together use the cores once."""
    cores = cores or os.cpu_count() or 1
    return max(1, cores // max(1, max_concurrent))


class _OneRunPerDataSet(dg.Executor):
    """An executor that claims the run's data set (:func:`resources.run_guard.claim_data_set`)
    before it hands the plan to ``inner``."""

    def __init__(self, inner: dg.Executor):
        self.inner = inner

    def execute(self, plan_context, execution_plan):
        with claim_data_set(plan_context.instance, plan_context.run_id):
            yield from self.inner.execute(plan_context, execution_plan)

    @property
    def retries(self):
        return self.inner.retries

    @property
    def step_dependency_config(self):
        return self.inner.step_dependency_config


def one_run_per_data_set(definition: dg.ExecutorDefinition) -> dg.ExecutorDefinition:
    """``definition`` (an executor not yet configured) whose runs claim their data set first:
    one run per data set at a time, whoever launches it."""
    return dg.ExecutorDefinition(
        name=definition.name,
        config_schema=definition.config_schema,
        requirements=definition.get_requirements,
        executor_creation_fn=lambda init: _OneRunPerDataSet(definition.executor_creation_fn(init)),
        description=definition.description,
    )


def executor_from_environment() -> dg.ExecutorDefinition:
    choice = os.environ.get("MOTION_EXECUTOR", "in_process").strip().lower()
    if choice == "in_process":
        return one_run_per_data_set(dg.in_process_executor)
    if choice == "multiprocess":
        max_concurrent = int(os.environ.get("MOTION_MAX_CONCURRENT", "2"))
        # inherited by the step processes, which import numba after they start
        os.environ.setdefault("NUMBA_NUM_THREADS", str(step_threads(max_concurrent)))
        guarded = one_run_per_data_set(dg.multiprocess_executor)
        return guarded.configured({"max_concurrent": max_concurrent})
    if choice == "dask":
        try:
            from pipelines.dask_executor import dask_executor
        except ImportError as error:
            raise ImportError(
                "MOTION_EXECUTOR=dask needs the dask extra: `make install` installs it from "
                f"the lock, or pip install -e '.[dask]' ({error})"
            ) from None
        address = os.environ.get("MOTION_DASK_ADDRESS", "").strip()
        cluster = {"existing": {"address": address}} if address else {"local": {}}
        return one_run_per_data_set(dask_executor).configured({"cluster": cluster})
    raise ValueError(
        f"MOTION_EXECUTOR must be 'in_process', 'multiprocess' or 'dask', got {choice!r}"
    )
