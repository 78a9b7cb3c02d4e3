"""A store that is gone is found first and named in one line: a dead MLflow server stops the
run at its first step (capture) within seconds, and run_all before it starts anything; a
DAGSTER_HOME that cannot be used ends run_all with one line, not a traceback."""

import os
import subprocess
import sys
import time

import dagster as dg
import pytest

from assets_defs.capture import capture
from resources.mlflow_tracking import MLflowTracking
from resources.stored_values import StoredValues
from tests.conftest import PROJECT_DIR
from tests.servers.processes import free_port


@pytest.fixture
def dead_uri():
    return f"http://127.0.0.1:{free_port()}"  # nothing listens there


def test_capture_fails_fast_naming_the_dead_server(tmp_path, dead_uri):
    instance = dg.DagsterInstance.ephemeral()
    instance.add_dynamic_partitions("datasets", ["blocks"])
    start = time.monotonic()
    result = dg.materialize(
        [capture],
        partition_key="blocks",
        instance=instance,
        resources={
            "mlflow": MLflowTracking(tracking_uri=dead_uri),
            "io_manager": StoredValues(base_dir=str(tmp_path / "storage")),
        },
        raise_on_error=False,
    )
    assert not result.success
    assert time.monotonic() - start < 30
    (failure,) = [e for e in result.all_events if e.is_step_failure]
    message = failure.step_failure_data.error.message
    assert dead_uri in message and "does not answer" in message


def run_all(env_changes: dict, *args) -> tuple[subprocess.CompletedProcess, float]:
    start = time.monotonic()
    done = subprocess.run(
        [sys.executable, "-m", "pipelines.run_all", "--dataset", "blocks", *args],
        cwd=PROJECT_DIR,
        env={**os.environ, **env_changes},
        capture_output=True,
        text=True,
        timeout=300,
    )
    return done, time.monotonic() - start


def test_run_all_against_a_dead_server_ends_within_a_minute_in_one_line(dead_uri):
    done, seconds = run_all({"MLFLOW_TRACKING_URI": dead_uri})
    assert done.returncode == 2
    assert seconds < 60
    lines = [line for line in done.stdout.splitlines() if line.strip()]
    assert lines == [lines[-1]] and dead_uri in lines[-1]
    assert "Traceback" not in done.stderr


def test_run_all_with_an_unusable_dagster_home_says_so_in_one_line(tmp_path):
    blocker = tmp_path / "a-file"
    blocker.write_text("")
    done, _ = run_all({"DAGSTER_HOME": str(blocker / "home")})
    assert done.returncode == 2
    assert "Traceback" not in done.stderr + done.stdout
    assert f"DAGSTER_HOME {blocker / 'home'}: cannot be used" in done.stdout
