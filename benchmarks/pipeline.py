"""Benchmark: one data set through the whole pipeline, by `make run`'s path and by the Dagster
CLI's (what the UI, the sensor and the schedule also run), with each executor; and where the
time goes, per step, from the Dagster run records.

Each way runs in a fresh temporary Dagster instance, MLflow store and output folders, one after
the other on the same machine:

- ``make run``: ``python -m pipelines.run_all --dataset NAME`` (the named job, in-process);
- ``CLI, <executor>``: ``dagster asset materialize -m pipelines.definitions --select '*'
  --partition NAME`` with ``MOTION_EXECUTOR=<executor>``;
- ``UI launch``: ``make ui`` (``dagster dev``) started first, then the job ``everything`` for
  the partition launched through the webserver's GraphQL API, as the UI's *Materialize all*
  does; timed from the launch to the run's end (the UI is already open for a user). The
  daemon's sensor and schedule launch runs the same way (the instance's run launcher).

    .venv/bin/python benchmarks/pipeline.py [--dataset blocks] [--executors in_process multiprocess]
    .venv/bin/python benchmarks/pipeline.py --every-data-set

Writes benchmarks/results/pipeline_<dataset>.md. ``--every-data-set`` times ``make run``'s own
command on every data set under the data root instead: the data sets side by side (the
default, one process per core) and one after the other (``--jobs 1``), with each data set's
run time and slowest steps; it writes benchmarks/results/pipeline_every_data_set.md.
"""

from __future__ import annotations

import argparse
import os
import subprocess
import sys
import tempfile
import time
from pathlib import Path

sys.path.insert(0, str(Path(__file__).resolve().parent))
sys.path.insert(1, str(Path(__file__).resolve().parents[1]))
from common import write_results  # noqa: E402

from tests.servers.processes import (  # noqa: E402
    free_port,
    launch_everything,
    server,
    wait_for_run,
)

PROJECT = Path(__file__).resolve().parents[1]
RESULTS = Path(__file__).parent / "results" / "pipeline_{dataset}.md"
PYTHON = str(PROJECT / ".venv" / "bin" / "python")
DAGSTER = str(PROJECT / ".venv" / "bin" / "dagster")


def fresh_environment(folder: Path, executor: str | None) -> dict:
    env = dict(os.environ)
    for name in ("DAGSTER_HOME", "MOTION_DOCS_DIR", "MOTION_LIBRARY_DIR"):
        (folder / name).mkdir(parents=True)
        env[name] = str(folder / name)
    env["MLFLOW_TRACKING_URI"] = f"sqlite:///{folder / 'mlflow.db'}"
    env.pop("NUMBA_NUM_THREADS", None)
    if executor:
        env["MOTION_EXECUTOR"] = executor
    (folder / "DAGSTER_HOME" / "dagster.yaml").write_text("telemetry:\n  enabled: false\n")
    return env


def run_seconds(dagster_home: Path) -> dict[str, tuple[float, dict[str, float]]]:
    """Per data set of the instance's runs: (the run's seconds, each step's seconds)."""
    os.environ["DAGSTER_HOME"] = str(dagster_home)
    import dagster as dg

    found = {}
    with dg.DagsterInstance.get() as instance:
        for record in instance.get_run_records():
            run = record.dagster_run
            steps = _steps_of(instance, run.run_id)
            if "capture" not in steps:  # the final results_report run
                continue
            found[run.tags["dagster/partition"]] = (record.end_time - record.start_time, steps)
    return found


def _steps_of(instance, run_id: str) -> dict[str, float]:
    starts, seconds = {}, {}
    for record in instance.all_logs(run_id):
        event = record.dagster_event
        if event is None or event.step_key is None:
            continue
        if event.event_type_value == "STEP_START":
            starts[event.step_key] = record.timestamp
        elif event.event_type_value in ("STEP_SUCCESS", "STEP_FAILURE"):
            seconds[event.step_key] = record.timestamp - starts.get(event.step_key, 0.0)
    return seconds


def every_data_set() -> None:
    """``make run``'s command on every data set, side by side and one after the other."""
    ways = {
        "side by side (make run)": [PYTHON, "-m", "pipelines.run_all"],
        "one after the other (--jobs 1)": [PYTHON, "-m", "pipelines.run_all", "--jobs", "1"],
    }
    rows = [
        "| way | wall s | vs side by side | data set: run s (slowest steps, s) |",
        "|---|---:|---:|---|",
    ]
    base = None
    for label, command in ways.items():
        wall, runs = in_fresh_environment(label, command, None, run_seconds)
        base = base or wall
        print(f"{label}: {wall:.0f} s", flush=True)
        cells = []
        for dataset, (seconds, steps) in sorted(runs.items(), key=lambda item: -item[1][0]):
            slowest = sorted(steps.items(), key=lambda item: -item[1])[:3]
            cells.append(
                f"{dataset}: {seconds:.0f} ("
                + ", ".join(f"{step} {value:.1f}" for step, value in slowest)
                + ")"
            )
        rows.append(f"| {label} | {wall:.0f} | {wall / base:.2f} | " + "; ".join(cells) + " |")
    write_results(
        RESULTS.parent / "pipeline_every_data_set.md",
        "make run on every data set: side by side and one after the other",
        [
            "Wall time of `python -m pipelines.run_all` (what `make run` runs after the install "
            "and the NATOPS import), every data set under the data root, each way in a fresh "
            "Dagster instance and MLflow store, one after the other in one session; 2 cores. "
            "Run and step seconds from the Dagster event log."
        ],
        rows,
    )


def step_seconds(dagster_home: Path) -> tuple[str, dict[str, float]]:
    """The run's id and each step's seconds (STEP_START to STEP_SUCCESS/FAILURE)."""
    os.environ["DAGSTER_HOME"] = str(dagster_home)
    import dagster as dg

    with dg.DagsterInstance.get() as instance:
        (run,) = instance.get_runs(limit=1)
        return run.run_id, _steps_of(instance, run.run_id)


def in_fresh_environment(label: str, command: list[str], executor: str | None, read):
    """Run ``command`` in a fresh instance, MLflow store and output folders; (its wall
    seconds, ``read(the instance folder)``)."""
    with tempfile.TemporaryDirectory(prefix="motion-bench-") as name:
        folder = Path(name)
        env = fresh_environment(folder, executor)
        start = time.perf_counter()
        done = subprocess.run(command, cwd=PROJECT, env=env, capture_output=True, text=True)
        wall = time.perf_counter() - start
        if done.returncode != 0:
            raise RuntimeError(f"{label} failed:\n{done.stdout[-3000:]}\n{done.stderr[-3000:]}")
        return wall, read(folder / "DAGSTER_HOME")


def run_once(label: str, command: list[str], executor: str | None) -> tuple[float, dict]:
    wall, (_, seconds) = in_fresh_environment(label, command, executor, step_seconds)
    print(f"{label}: {wall:.0f} s, {len(seconds)} steps", flush=True)
    return wall, seconds


def run_from_ui(dataset: str) -> tuple[float, dict]:
    """``make ui`` on a free port, then the job launched as the UI does; (seconds from launch to
    the run's end, step seconds)."""
    with tempfile.TemporaryDirectory(prefix="motion-bench-") as name:
        folder = Path(name)
        env = fresh_environment(folder, None)
        port = free_port()
        url = f"http://127.0.0.1:{port}"
        command = ["make", "--no-print-directory", "ui", f"UI_PORT={port}"]
        with server(command, folder / "dagster-dev.log", env, f"{url}/server_info"):
            start = time.perf_counter()
            run_id = launch_everything(url, dataset)
            status = wait_for_run(url, run_id, deadline=3600)
            wall = time.perf_counter() - start
        if status != "SUCCESS":
            raise RuntimeError(f"UI run {run_id} ended {status}")
        _, seconds = step_seconds(folder / "DAGSTER_HOME")
    print(f"UI launch: {wall:.0f} s, {len(seconds)} steps", flush=True)
    return wall, seconds


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--dataset", default="blocks")
    parser.add_argument("--executors", nargs="+", default=["in_process", "multiprocess"])
    parser.add_argument("--no-ui", action="store_true", help="skip the run launched from the UI")
    parser.add_argument(
        "--every-data-set",
        action="store_true",
        help="time make run on every data set, side by side and one after the other",
    )
    args = parser.parse_args()
    if args.every_data_set:
        every_data_set()
        return
    ways = {"make run": ([PYTHON, "-m", "pipelines.run_all", "--dataset", args.dataset], None)}
    for executor in args.executors:
        ways[f"CLI, {executor}"] = (
            [DAGSTER, "asset", "materialize", "-m", "pipelines.definitions", "--select", "*"]
            + ["--partition", args.dataset],
            executor,
        )
    measured = {label: run_once(label, command, ex) for label, (command, ex) in ways.items()}
    if not args.no_ui:
        measured["UI launch"] = run_from_ui(args.dataset)
    base = measured["make run"][0]
    rows = [
        "| way | wall s | vs make run | steps | sum of step s | slowest steps (s) |",
        "|---|---:|---:|---:|---:|---|",
    ]
    for label, (wall, seconds) in measured.items():
        slowest = sorted(seconds.items(), key=lambda item: -item[1])[:5]
        rows.append(
            f"| {label} | {wall:.0f} | {wall / base:.2f} | {len(seconds)} "
            f"| {sum(seconds.values()):.0f} | "
            + ", ".join(f"{step} {value:.1f}" for step, value in slowest)
            + " |"
        )
    per_step = ["", "Seconds per step:", "", "| step | " + " | ".join(measured) + " |"]
    per_step.append("|---|" + "---:|" * len(measured))
    steps = sorted(set().union(*(seconds for _, seconds in measured.values())))
    for step in steps:
        cells = [
            f"{seconds[step]:.1f}" if step in seconds else "" for _, seconds in measured.values()
        ]
        per_step.append(f"| {step} | " + " | ".join(cells) + " |")
    write_results(
        Path(str(RESULTS).format(dataset=args.dataset)),
        f"The pipeline on {args.dataset}: make run vs. the Dagster CLI and UI",
        [
            "Wall time of the whole command (imports and start-up included; for the UI launch "
            "from the launch to the run's end, the webserver already up), one after the "
            "other in one session, each in a fresh instance and MLflow store; 2 cores. Step "
            "times from the Dagster event log (a step's own process start-up included for the "
            "multiprocess executor)."
        ],
        rows,
        footer=per_step,
    )


if __name__ == "__main__":
    main()
