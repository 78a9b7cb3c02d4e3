"""The sensor with a real daemon: `dagster-daemon run` on an empty data root, the sensor
switched on with the CLI, then a data-set folder appears; the daemon's sensor registers it as a
partition and its run succeeds."""

import shutil

import pytest
from dagster import DagsterInstance, DagsterRunStatus, RunsFilter

from tests.servers.processes import (
    RUN_DEADLINE,
    SERVER_DEADLINE,
    environment,
    run_command,
    server,
    wait_until,
)


@pytest.fixture(scope="module")
def daemon_run(tmp_path_factory, blocks_path):
    folder = tmp_path_factory.mktemp("daemon")
    (folder / "data").mkdir()
    (folder / "home").mkdir()
    env = environment(
        DAGSTER_HOME=str(folder / "home"),
        MOTION_DATA_DIR=str(folder / "data"),
        MLFLOW_TRACKING_URI=f"sqlite:///{folder / 'mlflow.db'}",
        MOTION_SENSOR_INTERVAL="5",
    )
    started = run_command(
        ["dagster", "sensor", "start", "dataset_sensor", "-w", "workspace.yaml"], env,
        deadline=SERVER_DEADLINE,
    )  # fmt: skip
    assert started.returncode == 0, started.stderr[-3000:]
    command = ["dagster-daemon", "run", "-w", "workspace.yaml"]
    log = folder / "daemon.log"
    with server(command, log, env, None):
        # the daemon is up and its sensor has ticked on the empty root
        # (a second "Checking" line: the first evaluation has finished)
        wait_until(
            lambda: log.read_text().count("Checking for new runs for sensor: dataset_sensor") >= 2,
            SERVER_DEADLINE,
            "a first tick of dataset_sensor in the daemon's log",
        )
        shutil.copytree(blocks_path, folder / "data" / "blocks")
        with DagsterInstance.from_config(str(folder / "home")) as instance:

            def finished_runs():
                runs = instance.get_runs(RunsFilter(tags={"dagster/partition": "blocks"}))
                return runs if runs and runs[0].is_finished else None

            runs = wait_until(finished_runs, RUN_DEADLINE, "the sensor's run for blocks", 3)
            partitions = instance.get_dynamic_partitions("datasets")
            yield runs, partitions, folder


def test_the_sensor_registers_the_new_folder_and_its_run_succeeds(daemon_run):
    runs, partitions, folder = daemon_run
    assert partitions == ["blocks"]
    assert len(runs) == 1, (folder / "daemon.log").read_text()[-3000:]
    run = runs[0]
    assert run.status == DagsterRunStatus.SUCCESS, (folder / "daemon.log").read_text()[-3000:]
    assert run.tags["motion.reason"] == "new data set"
    assert run.tags["dagster/sensor_name"] == "dataset_sensor"
    assert run.job_name == "everything"
