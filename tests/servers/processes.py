"""Start real servers (mlflow, dagster dev, dask) on 127.0.0.1 for the tests, and stop them.

Servers are started with ``env --default-signal=INT,TERM`` so that they obey SIGTERM (``dagster
dev`` ignores it otherwise) and in their own process group, so that stopping kills their
children too. Their output goes to a log file that failing tests print.
"""

from __future__ import annotations

import os
import signal
import socket
import subprocess
import time
import urllib.request
from contextlib import contextmanager
from pathlib import Path

from tests.conftest import PROJECT_DIR

VENV_BIN = PROJECT_DIR / ".venv" / "bin"


def free_port() -> int:
    with socket.socket() as s:
        s.bind(("127.0.0.1", 0))
        return s.getsockname()[1]


def environment(**extra: str) -> dict[str, str]:
    return {**os.environ, "PATH": f"{VENV_BIN}:{os.environ['PATH']}", **extra}


@contextmanager
def server(command: list[str], log: Path, env: dict[str, str], ready_url: str | None, timeout=120):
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
    if process.poll() is None:
        os.killpg(process.pid, signal.SIGTERM)
        try:
            process.wait(timeout=30)
        except subprocess.TimeoutExpired:
            os.killpg(process.pid, signal.SIGKILL)
            process.wait()


@contextmanager
def mlflow_server(folder: Path):
    """An ``mlflow server`` with a SQLite backend, serving its artifacts; yields its URI."""
    port = free_port()
    command = [
        "mlflow", "server",
        "--backend-store-uri", f"sqlite:///{folder / 'server.db'}",
        "--artifacts-destination", str(folder / "server-artifacts"),
        "--serve-artifacts",
        "--host", "127.0.0.1",
        "--port", str(port),
        "--workers", "2",
    ]  # fmt: skip
    url = f"http://127.0.0.1:{port}"
    with server(command, folder / "mlflow-server.log", environment(), f"{url}/health"):
        yield url
