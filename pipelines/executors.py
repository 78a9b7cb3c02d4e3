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
"""

from __future__ import annotations

import os

import dagster as dg


def step_threads(max_concurrent: int, cores: int | None = None) -> int:
    """Threads per step so that ``max_concurrent`` steps together use the cores once."""
    cores = cores or os.cpu_count() or 1
    return max(1, cores // max(1, max_concurrent))


def executor_from_environment() -> dg.ExecutorDefinition:
    choice = os.environ.get("MOTION_EXECUTOR", "in_process").strip().lower()
    if choice == "in_process":
        return dg.in_process_executor
    if choice == "multiprocess":
        max_concurrent = int(os.environ.get("MOTION_MAX_CONCURRENT", "2"))
        # inherited by the step processes, which import numba after they start
        os.environ.setdefault("NUMBA_NUM_THREADS", str(step_threads(max_concurrent)))
        return dg.multiprocess_executor.configured({"max_concurrent": max_concurrent})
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
        return dask_executor.configured({"cluster": cluster})
    raise ValueError(
        f"MOTION_EXECUTOR must be 'in_process', 'multiprocess' or 'dask', got {choice!r}"
    )
