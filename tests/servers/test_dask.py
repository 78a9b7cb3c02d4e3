"""The distributed executor end to end: a `distributed` scheduler and two workers on 127.0.0.1,
and the documented CLI materialization of every asset for `blocks` with
MOTION_EXECUTOR=dask pointing at that scheduler. The workers, not the CLI process, ran the
steps."""

import shutil
from contextlib import ExitStack

import mlflow
import pytest
from distributed import Client

from tests.servers.processes import environment, free_port, run_command, server


@pytest.fixture(scope="module")
def dask_run(tmp_path_factory, blocks_path):
    folder = tmp_path_factory.mktemp("dask")
    (folder / "home").mkdir()
    # two data sets: the run must touch only its own partition's values
    for name in ("blocks", "twin"):
        shutil.copytree(blocks_path, folder / "data" / name)
    port, dashboard = free_port(), free_port()
    address = f"tcp://127.0.0.1:{port}"
    env = environment(
        DAGSTER_HOME=str(folder / "home"),
        MLFLOW_TRACKING_URI=f"sqlite:///{folder / 'mlflow.db'}",
        MOTION_DATA_DIR=str(folder / "data"),
        MOTION_EXECUTOR="dask",
        MOTION_DASK_ADDRESS=address,
    )
    with ExitStack() as stack:
        stack.enter_context(
            server(
                [
                    "dask",
                    "scheduler",
                    "--host",
                    "127.0.0.1",
                    "--port",
                    str(port),
                    "--dashboard-address",
                    f"127.0.0.1:{dashboard}",
                ],
                folder / "scheduler.log",
                env,
                f"http://127.0.0.1:{dashboard}/health",
            )  # fmt: skip
        )
        for name in ("w1", "w2"):
            worker_port = free_port()
            stack.enter_context(
                server(
                    [
                        "dask",
                        "worker",
                        address,
                        "--name",
                        name,
                        "--nthreads",
                        "1",
                        "--host",
                        "127.0.0.1",
                        "--dashboard-address",
                        f"127.0.0.1:{worker_port}",
                    ],
                    folder / f"{name}.log",
                    env,
                    f"http://127.0.0.1:{worker_port}/health",
                )  # fmt: skip
            )
        done = run_command(
            ["dagster", "asset", "materialize", "-m", "pipelines.definitions",
             "--select", "*", "--partition", "blocks"],
            env,
        )  # fmt: skip
        with Client(address, timeout=30) as client:
            # which step keys each worker ran, from the workers' own transition logs
            ran = client.run(
                lambda dask_worker: sorted(
                    {str(entry[0]) for entry in dask_worker.state.log if "." in str(entry[0])}
                )
            )
        yield done, ran, folder


def test_the_cli_materializes_everything_on_the_dask_workers(dask_run):
    done, ran, _ = dask_run
    assert done.returncode == 0, done.stderr[-4000:]
    assert "RUN_SUCCESS" in done.stderr + done.stdout
    assert "dask" in (done.stderr + done.stdout).lower()
    assert len(ran) == 2  # both workers are connected
    steps = {key.split(".", 1)[1] for keys in ran.values() for key in keys}
    assert {
        "capture",
        "segments",
        "dmp_models",
        "ap_dmp",
        "kmeans_dmp",
        "results",
        "results_report",
    } <= steps
    assert all(keys for keys in ran.values()), ran  # and both did some of the work


def test_runs_from_the_workers_reach_mlflow(dask_run):
    _, _, folder = dask_run
    mlflow.set_tracking_uri(f"sqlite:///{folder / 'mlflow.db'}")
    runs = mlflow.search_runs(experiment_names=["motion-prototypes"])
    ap = runs[(runs["tags.algorithm"] == "ap") & (runs["tags.model"] == "dmp")]
    assert len(ap) == 1 and ap["metrics.n_clusters"].iloc[0] == 4
