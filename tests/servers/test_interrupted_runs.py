"""An interrupted run must not leave MLflow saying RUNNING forever: a real CLI run stopped with
Ctrl-C (SIGINT to its process group) ends its open MLflow run as KILLED; one killed outright
(SIGKILL, nothing can run), with the in-process, the multiprocess or the Dask executor, is
ended by the next run, in MLflow and in Dagster."""

import json
import os
import shutil
import signal
import subprocess
import time
from contextlib import ExitStack

import pytest
from dagster import DagsterInstance
from mlflow.tracking import MlflowClient

from tests.conftest import PROJECT_DIR, mlflow_store
from tests.servers.processes import (
    RUN_DEADLINE,
    environment,
    free_port,
    mlflow_server_process,
    run_command,
    server,
    wait_until,
)

UPSTREAM = "capture,segments,dmp_models,dmp_similarity"


@pytest.fixture(scope="module")
def upstream_world(tmp_path_factory, blocks_path):
    """A folder (data/blocks, a Dagster home, an MLflow store) in which the sweep's upstream
    (UPSTREAM) is materialized by one CLI run, made once for the file: each test's world is a
    copy of it, and its runs are the sweep's step alone, instead of the same four steps again
    in every test (10-15 s each; nothing here is about them)."""
    folder = tmp_path_factory.mktemp("upstream")
    made = _world_in(folder, blocks_path)
    done = run_command(materialize(made, UPSTREAM, n_points=5), in_process(made["env"]))
    assert done.returncode == 0, done.stderr[-3000:]
    return folder


@pytest.fixture
def world(tmp_path, upstream_world):
    for name in ("data", "home"):
        shutil.copytree(upstream_world / name, tmp_path / name)
    shutil.copyfile(upstream_world / "mlflow.db", tmp_path / "mlflow.db")
    made = _world_in(tmp_path)
    with DagsterInstance.from_config(str(made["home"])) as instance:
        made["upstream_runs"] = {run.run_id for run in instance.get_runs()}
    return made


def _world_in(folder, blocks_path=None) -> dict:
    """The environment of a CLI run on ``folder``'s data, Dagster home and MLflow store (a
    copy of blocks and an empty home first, when ``blocks_path`` is given)."""
    if blocks_path is not None:
        shutil.copytree(blocks_path, folder / "data" / "blocks")
        (folder / "home").mkdir()
    uri = mlflow_store(folder)
    env = environment(
        DAGSTER_HOME=str(folder / "home"),
        MOTION_DATA_DIR=str(folder / "data"),
        MLFLOW_TRACKING_URI=uri,
    )
    return {"env": env, "uri": uri, "home": folder / "home", "log": folder / "cli.log"}


def materialize(world, select: str, n_points: int) -> list[str]:
    config = {"ops": {"preference_sweep_dmp": {"config": {"n_points": n_points}}}}
    return [
        "dagster", "asset", "materialize", "-m", "pipelines.definitions",
        "--select", select, "--partition", "blocks", "--config-json", json.dumps(config),
    ]  # fmt: skip


def sweep_runs(world):
    client = MlflowClient(tracking_uri=world["uri"])
    experiment = client.get_experiment_by_name("motion-prototypes")
    if experiment is None:
        return []
    return client.search_runs([experiment.experiment_id], "tags.algorithm = 'ap-sweep'")


def in_process(env: dict[str, str]) -> dict[str, str]:
    """``env`` with the default (in-process) executor."""
    return {k: v for k, v in env.items() if k not in ("MOTION_EXECUTOR", "MOTION_DASK_ADDRESS")}


def start_a_long_sweep(world) -> subprocess.Popen:
    """A CLI run of the sweep's step, which keeps its MLflow run open for a while; returns once
    that run is RUNNING. 8000 preferences (2000 took 12 s here, and the plots after them 5 s
    more): every test ends the run long before its end, and a busy machine's late look at
    MLflow must still find the step inside its run, not past it."""
    select = "preference_sweep_dmp"
    with open(world["log"], "w") as log:
        process = subprocess.Popen(
            materialize(world, select, n_points=8000),
            cwd=PROJECT_DIR,
            env=world["env"],
            stdout=log,
            stderr=subprocess.STDOUT,
            start_new_session=True,
        )
    wait_until(
        lambda: (
            process.poll() is not None or any(r.info.status == "RUNNING" for r in sweep_runs(world))
        ),
        RUN_DEADLINE,
        "the sweep's MLflow run to open",
        0.2,
    )
    assert process.poll() is None, world["log"].read_text()[-3000:]
    return process


def dagster_run_status(world):
    return [run.status.value for run in _runs_of(world)]


def status_of(world, mlflow_run) -> str:
    """The status of the Dagster run that opened ``mlflow_run``."""
    with DagsterInstance.from_config(str(world["home"])) as instance:
        return instance.get_run_by_id(mlflow_run.data.tags["dagster_run_id"]).status.value


def test_ctrl_c_ends_the_open_mlflow_run_as_killed(world):
    process = start_a_long_sweep(world)
    os.killpg(process.pid, signal.SIGINT)
    process.wait(timeout=RUN_DEADLINE)
    [run] = sweep_runs(world)
    assert run.info.status == "KILLED", world["log"].read_text()[-3000:]
    assert dagster_run_status(world) in (["FAILURE"], ["CANCELED"])


@pytest.mark.parametrize("executor", ["in_process", "multiprocess"])
def test_a_killed_run_is_ended_by_the_next_one(world, executor):
    """Whether the steps ran in the run's own process or in processes of their own."""
    world["env"]["MOTION_EXECUTOR"] = executor
    process = start_a_long_sweep(world)
    os.killpg(process.pid, signal.SIGKILL)
    process.wait(timeout=60)
    [left] = sweep_runs(world)
    assert left.info.status == "RUNNING"  # nothing could end it
    assert status_of(world, left) == "STARTED"  # Dagster does not know either
    # the next run, whatever its executor, ends it
    again = run_command(
        materialize(world, "preference_sweep_dmp", n_points=5), in_process(world["env"])
    )
    assert again.returncode == 0, again.stderr[-3000:]
    runs = {r.info.run_id: r for r in sweep_runs(world)}
    ended = runs[left.info.run_id]
    assert ended.info.status == "KILLED"
    assert ended.data.tags["motion.ended_by"] == (
        f"its process {left.data.tags['motion.pid']} on {left.data.tags['motion.host']} is gone"
    )
    assert sorted(r.info.status for r in runs.values()) == ["FINISHED", "KILLED"]
    # ... and so are its MLflow parent and its Dagster run, which nothing else could end
    parent = MlflowClient(tracking_uri=world["uri"]).get_run(left.data.tags["mlflow.parentRunId"])
    assert parent.info.status == "KILLED"
    assert status_of(world, left) == "FAILURE"
    assert dagster_run_status(world).count("STARTED") == 0


def test_a_killed_run_on_dask_workers_is_ended_by_the_next_one(world, tmp_path):
    """The run's own process is killed outright while its step runs on a Dask worker, which
    lives on: the next run (in-process: the worker is still busy) ends the step's MLflow run,
    its parent and its Dagster run, by the run's process named in the run's tags."""
    port, dashboard, worker_dashboard = free_port(), free_port(), free_port()
    address = f"tcp://127.0.0.1:{port}"
    scheduler = ["dask", "scheduler", "--host", "127.0.0.1", "--port", str(port),
                 "--dashboard-address", f"127.0.0.1:{dashboard}"]  # fmt: skip
    worker = ["dask", "worker", address, "--nthreads", "1", "--host", "127.0.0.1",
              "--dashboard-address", f"127.0.0.1:{worker_dashboard}"]  # fmt: skip
    with ExitStack() as stack:
        env = world["env"]
        stack.enter_context(
            server(
                scheduler, tmp_path / "scheduler.log", env, f"http://127.0.0.1:{dashboard}/health"
            )
        )
        stack.enter_context(
            server(
                worker, tmp_path / "worker.log", env, f"http://127.0.0.1:{worker_dashboard}/health"
            )
        )
        world["env"] = {**env, "MOTION_EXECUTOR": "dask", "MOTION_DASK_ADDRESS": address}
        process = start_a_long_sweep(world)
        os.killpg(process.pid, signal.SIGKILL)
        process.wait(timeout=60)
        [left] = sweep_runs(world)
        assert left.info.status == "RUNNING"
        # the run's process (of the killed group), not the worker's, which lives on
        run_pid = left.data.tags["motion.run_pid"]
        assert run_pid != left.data.tags["motion.pid"], "\n".join(
            f"{k}={v}" for k, v in sorted(left.data.tags.items())
        )
        assert status_of(world, left) == "STARTED"
        again = run_command(materialize(world, "preference_sweep_dmp", n_points=5), env)
        assert again.returncode == 0, again.stderr[-3000:]
        ended = MlflowClient(tracking_uri=world["uri"]).get_run(left.info.run_id)
        assert ended.info.status == "KILLED"
        assert ended.data.tags["motion.ended_by"] == (
            f"its Dagster run's process {run_pid} on {left.data.tags['motion.run_host']} is gone"
        )
        parent = MlflowClient(tracking_uri=world["uri"]).get_run(
            left.data.tags["mlflow.parentRunId"]
        )
        assert parent.info.status == "KILLED"
        assert status_of(world, left) == "FAILURE"
        assert dagster_run_status(world).count("STARTED") == 0


def test_ctrl_c_shuts_down_in_seconds_when_the_mlflow_server_stops_answering(tmp_path, world):
    """The MLflow server hangs (SIGSTOP: it accepts connections and never answers) while a
    step runs; Ctrl-C ends the run within seconds, warning in one line that the run's KILLED
    mark did not reach MLflow (the next run ends it), instead of waiting on MLflow's retries
    (at least 45 s per call: 3 tries of 15 s)."""
    with mlflow_server_process(tmp_path) as (url, mlflow_process):
        world["uri"] = url
        world["env"] = {**world["env"], "MLFLOW_TRACKING_URI": url}
        process = start_a_long_sweep(world)
        os.killpg(mlflow_process.pid, signal.SIGSTOP)
        try:
            start = time.monotonic()
            os.killpg(process.pid, signal.SIGINT)
            process.wait(timeout=RUN_DEADLINE)
            seconds = time.monotonic() - start
        finally:
            os.killpg(mlflow_process.pid, signal.SIGCONT)
        output = world["log"].read_text()
        assert seconds < 30, output[-3000:]  # MLflow's own retries alone take minutes
        # the warning is in the run's event log (the UI's run page), the one record an
        # interrupted step's output is sure to reach
        [run] = _runs_of(world)
        with DagsterInstance.from_config(str(world["home"])) as instance:
            messages = [record.user_message for record in instance.all_logs(run.run_id)]
        said = f"MLflow at {url} did not answer within 5 s"
        assert any(said in message for message in messages), output[-3000:]
        [left] = sweep_runs(world)
        assert left.info.status == "RUNNING"  # for the next run to end (tested above)


def _runs_of(world) -> list:
    """The Dagster runs of the test (not the copied upstream's)."""
    with DagsterInstance.from_config(str(world["home"])) as instance:
        return [run for run in instance.get_runs() if run.run_id not in world["upstream_runs"]]


def test_a_second_run_of_a_data_set_is_refused_in_one_line_naming_the_first(world):
    """One run per data set at a time: while a CLI run of blocks is in progress, another CLI
    launch on blocks stops before its first step, naming the run that holds the data set; the
    first run is still in progress (paused meanwhile, which holds the data set as running does)."""
    process = start_a_long_sweep(world)
    # paused, not ended: it holds the data set as a running one does, without taking a core
    # from the two launches below (its sweep of 8000 preferences took 34 s of CPU meanwhile)
    os.killpg(process.pid, signal.SIGSTOP)
    try:
        [first] = _runs_of(world)
        second = run_command(materialize(world, "capture", n_points=5), in_process(world["env"]))
        output = second.stdout + second.stderr
        assert second.returncode != 0, output[-3000:]
        assert f"data set 'blocks' is held by run {first.run_id}" in output, output[-3000:]
        statuses = {run.run_id: run.status.value for run in _runs_of(world)}
        assert statuses.pop(first.run_id) == "STARTED" and process.poll() is None
        assert list(statuses.values()) == ["FAILURE"]  # the refused one, no step of it ran
        assert [r.info.status for r in sweep_runs(world)] == ["RUNNING"]
        # run_all refuses before it starts a run at all
        command = ["python", "-m", "pipelines.run_all", "--dataset", "blocks", "--jobs", "1",
                   "--select", "capture"]  # fmt: skip
        third = run_command(command, in_process(world["env"]))
        assert third.returncode != 0, third.stdout[-3000:]
        assert f"run_all: data set 'blocks' is held by run {first.run_id}" in third.stdout
        assert len(_runs_of(world)) == 2  # it started none
    finally:
        os.killpg(process.pid, signal.SIGINT)
        os.killpg(process.pid, signal.SIGCONT)
        process.wait(timeout=RUN_DEADLINE)


def test_a_killed_run_all_is_failed_by_the_next_run(world):
    """run_all killed outright: its Dagster run names its process in its tags, so the next
    run of the data set fails it (and ends its MLflow parent KILLED) instead of waiting on it."""
    with open(world["log"], "w") as log:
        process = subprocess.Popen(
            ["python", "-m", "pipelines.run_all", "--dataset", "blocks", "--jobs", "1"],
            cwd=PROJECT_DIR,
            env=in_process(world["env"]),
            stdout=log,
            stderr=subprocess.STDOUT,
            start_new_session=True,
        )

    def has_a_parent_run() -> bool:
        client = MlflowClient(tracking_uri=world["uri"])
        experiment = client.get_experiment_by_name("motion-prototypes")
        return experiment is not None and bool(client.search_runs([experiment.experiment_id]))

    wait_until(
        lambda: process.poll() is not None or has_a_parent_run(),
        RUN_DEADLINE,
        "run_all's MLflow parent run",
        0.2,
    )
    assert process.poll() is None, world["log"].read_text()[-3000:]
    os.killpg(process.pid, signal.SIGKILL)
    process.wait(timeout=60)
    [killed] = _runs_of(world)
    assert killed.status.value == "STARTED"  # nothing could end it
    assert killed.tags["motion.run_pid"] == str(process.pid)
    # the next run: the sweep's step opens an MLflow run, which ends the abandoned ones
    again = run_command(
        materialize(world, "preference_sweep_dmp", n_points=5), in_process(world["env"])
    )
    assert again.returncode == 0, again.stderr[-3000:]
    with DagsterInstance.from_config(str(world["home"])) as instance:
        assert instance.get_run_by_id(killed.run_id).status.value == "FAILURE"
        said = [record.message for record in instance.all_logs(killed.run_id)]
    assert any(f"its process {process.pid} on" in message for message in said), said
    client = MlflowClient(tracking_uri=world["uri"])
    experiment = client.get_experiment_by_name("motion-prototypes")
    parents = client.search_runs(
        [experiment.experiment_id], f"tags.dagster_run_id = '{killed.run_id}'"
    )
    assert parents and all(r.info.status in ("KILLED", "FINISHED") for r in parents)
    assert any(r.info.status == "KILLED" for r in parents)
