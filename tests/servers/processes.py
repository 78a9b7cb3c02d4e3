"""Start real servers (mlflow, dagster dev, dask) on 127.0.0.1 for the tests (and
benchmarks/pipeline.py), launch runs through the Dagster webserver, and stop them.

Servers are started with ``env --default-signal=INT,TERM`` so that they obey SIGTERM (``dagster
dev`` ignores it otherwise) and in their own process group, so that stopping kills their
children too. Their output goes to a log file that failing tests print.
"""

from __future__ import annotations

import json
import os
import signal
import socket
import subprocess
import time
import urllib.request
from contextlib import contextmanager
from pathlib import Path

from tests.conftest import PROJECT_DIR, mlflow_database

VENV_BIN = PROJECT_DIR / ".venv" / "bin"

# Deadlines are sized to the work, for a busy machine, and only stop a test that hangs: a full
# blocks run took 4 min on a quiet 2-core machine and 18 min on a loaded one. Tests never sleep
# for a fixed time; they poll for the condition they need until its deadline.
RUN_DEADLINE = 45 * 60  # seconds: one Dagster run of every asset for one small data set
SERVER_DEADLINE = 5 * 60  # seconds: a server (dagster dev, mlflow, dask) answering


def wait_until(condition, deadline: float, what: str, interval: float = 0.5):
    """Poll ``condition()`` until it returns something truthy (returned) or ``deadline``
    seconds pass (AssertionError naming ``what``)."""
    end = time.monotonic() + deadline
    while True:
        value = condition()
        if value:
            return value
        if time.monotonic() > end:
            raise AssertionError(f"{what}: not within {deadline:.0f} s")
        time.sleep(interval)


def start_command(
    command: list[str], env: dict[str, str], stderr=subprocess.STDOUT
) -> subprocess.Popen:
    """Start ``command`` in the project folder, in its own process group, its output piped
    (stderr into stdout unless given)."""
    return subprocess.Popen(
        command,
        cwd=PROJECT_DIR,
        env=env,
        stdout=subprocess.PIPE,
        stderr=stderr,
        text=True,
        start_new_session=True,
    )


def run_command(
    command: list[str], env: dict[str, str], deadline: float = RUN_DEADLINE
) -> subprocess.CompletedProcess:
    """Run ``command`` to its end in its own process group, output captured (stdout and stderr
    apart). Past ``deadline`` seconds the group is killed and the test fails with the output."""
    process = start_command(command, env, stderr=subprocess.PIPE)
    try:
        stdout, stderr = process.communicate(timeout=deadline)
    except subprocess.TimeoutExpired:
        os.killpg(process.pid, signal.SIGKILL)
        stdout, stderr = process.communicate()
        raise AssertionError(
            f"{' '.join(command)} still running after {deadline:.0f} s:\n{stderr[-3000:]}"
        ) from None
    return subprocess.CompletedProcess(command, process.returncode, stdout, stderr)


def free_port() -> int:
    with socket.socket() as s:
        s.bind(("127.0.0.1", 0))
        return s.getsockname()[1]


def environment(**extra: str) -> dict[str, str]:
    return {**os.environ, "PATH": f"{VENV_BIN}:{os.environ['PATH']}", **extra}


@contextmanager
def server(
    command: list[str],
    log: Path,
    env: dict[str, str],
    ready_url: str | None,
    timeout: float = SERVER_DEADLINE,
):
    """Run ``command`` until the block ends; wait until ``ready_url`` (if any) answers 200."""
    with open(log, "w") as out:
        process = subprocess.Popen(
            ["env", "--default-signal=INT,TERM", *command],
            cwd=PROJECT_DIR,
            env=env,
            stdout=out,
            stderr=subprocess.STDOUT,
            start_new_session=True,
        )
    try:
        if ready_url is not None:
            wait_for(ready_url, timeout, process, log)
        yield process
    finally:
        stop(process)


def wait_for(url: str, timeout: float, process: subprocess.Popen, log: Path) -> None:
    deadline = time.monotonic() + timeout
    while time.monotonic() < deadline:
        if process.poll() is not None:
            raise RuntimeError(f"{url}: server exited ({process.returncode}):\n{log.read_text()}")
        try:
            with urllib.request.urlopen(url, timeout=2) as response:
                if response.status == 200:
                    return
        except OSError:
            pass
        time.sleep(0.5)
    raise TimeoutError(f"{url} not ready after {timeout} s:\n{log.read_text()[-3000:]}")


def stop(process: subprocess.Popen) -> None:
    """SIGTERM to the server's process group; SIGKILL what is left after 30 s. Returns when
    the whole group is gone (``make ui``'s webserver and daemon write to the instance while
    they stop, so a temporary folder removed earlier would still be in use)."""
    if process.poll() is None:
        os.killpg(process.pid, signal.SIGTERM)
        try:
            process.wait(timeout=30)
        except subprocess.TimeoutExpired:
            os.killpg(process.pid, signal.SIGKILL)
            process.wait()
    deadline = time.monotonic() + 30
    while _group_alive(process.pid) and time.monotonic() < deadline:
        time.sleep(0.2)
    if _group_alive(process.pid):
        os.killpg(process.pid, signal.SIGKILL)


def _group_alive(group: int) -> bool:
    try:
        os.killpg(group, 0)
    except ProcessLookupError:
        return False
    except PermissionError:  # a process of the group exists but belongs to someone else
        return True
    return True


LAUNCH = """
mutation Launch($params: ExecutionParams!) {
  launchRun(executionParams: $params) {
    __typename
    ... on LaunchRunSuccess { run { runId } }
    ... on PythonError { message }
    ... on InvalidSubsetError { message }
    ... on RunConfigValidationInvalid { errors { message } }
  }
}
"""
STATUS = """
query Status($runId: ID!) {
  runOrError(runId: $runId) { __typename ... on Run { status } }
}
"""


def graphql(url: str, query: str, variables: dict) -> dict:
    """The ``data`` of a GraphQL request to the Dagster webserver at ``url``."""
    request = urllib.request.Request(
        f"{url}/graphql",
        data=json.dumps({"query": query, "variables": variables}).encode(),
        headers={"Content-Type": "application/json"},
    )
    with urllib.request.urlopen(request, timeout=60) as response:
        answer = json.load(response)
    assert "errors" not in answer, answer
    return answer["data"]


def launch_everything(url: str, partition: str, assets: list[str] | None = None) -> str:
    """Launch the job ``everything`` for ``partition`` as the UI's *Materialize all* does (or,
    given ``assets``, as *Materialize selected* does for those asset keys); returns the run
    id."""
    selector = {
        "repositoryLocationName": "motion_prototypes",
        "repositoryName": "__repository__",
        "jobName": "everything",
    }
    if assets is not None:
        selector["assetSelection"] = [{"path": [key]} for key in assets]
    params = {
        "selector": selector,
        "executionMetadata": {"tags": [{"key": "dagster/partition", "value": partition}]},
    }
    answer = graphql(url, LAUNCH, {"params": params})["launchRun"]
    assert answer["__typename"] == "LaunchRunSuccess", answer
    return answer["run"]["runId"]


def wait_for_run(url: str, run_id: str, deadline: float = RUN_DEADLINE) -> str:
    """Poll the run until it ends; returns SUCCESS, FAILURE or CANCELED."""

    def finished_status():
        status = graphql(url, STATUS, {"runId": run_id})["runOrError"]["status"]
        return status if status in ("SUCCESS", "FAILURE", "CANCELED") else None

    return wait_until(finished_status, deadline, f"run {run_id} to finish", 1)


@contextmanager
def mlflow_server(folder: Path, workers: int = 1):
    """An ``mlflow server`` with a SQLite backend, serving its artifacts, with ``workers``
    worker processes (each one imports MLflow's app: 5-10 s more to start); yields its URI."""
    with mlflow_server_process(folder, workers) as (url, _):
        yield url


@contextmanager
def mlflow_server_process(folder: Path, workers: int = 1):
    """:func:`mlflow_server`, yielding (its URI, its process: the leader of its group)."""
    port = free_port()
    if not (folder / "server.db").exists():
        mlflow_database(folder / "server.db")  # migrated: the server starts seconds sooner
    command = [
        "mlflow", "server",
        "--backend-store-uri", f"sqlite:///{folder / 'server.db'}",
        "--artifacts-destination", str(folder / "server-artifacts"),
        "--serve-artifacts",
        "--host", "127.0.0.1",
        "--port", str(port),
        "--workers", str(workers),
    ]  # fmt: skip
    url = f"http://127.0.0.1:{port}"
    # as the project's `make mlflow-ui` and the README's server: no GenAI job runner (a Huey
    # consumer per job function, about 55 s of CPU a server in the suite; nothing here uses jobs)
    env = environment(MLFLOW_SERVER_ENABLE_JOB_EXECUTION="false")
    with server(command, folder / "mlflow-server.log", env, f"{url}/health") as process:
        yield url, process
