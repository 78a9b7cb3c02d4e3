"""The distributed executor end to end: a `distributed` scheduler and two workers on 127.0.0.1,
and the README's CLI command (the job `everything` for `blocks`, its console at INFO) with
MOTION_EXECUTOR=dask pointing at that scheduler. The workers, not the CLI process, ran the
steps; every asset's MLflow runs arrived under one parent run. The job runs the paper's two
models (``$MOTION_MODELS=dmp,hmm``, which restricts the job wherever the definitions load, the
workers too); the whole graph runs in process in test_pipeline_blocks.

This is also the test of the README's CLI command itself: with the default in-process
executor the same command runs the same steps in one process, which the daemon's and the
webserver's runs (test_browser) and `make run` (test_end_to_end) already cover."""

import shutil
from contextlib import ExitStack

import pytest
from dagster import DagsterInstance, DagsterRunStatus
from distributed import Client

from motion.models import MODEL_BY_ID
from tests.conftest import expected_mlflow_runs, mlflow_store, nested_runs
from tests.servers.processes import environment, free_port, run_command, server

# the README's CLI command
CLI_COMMAND = [
    "dagster", "job", "execute", "-m", "pipelines.definitions", "-j", "everything",
    "--tags", '{"dagster/partition": "blocks"}', "-c", "deploy/console_info.yaml",
]  # fmt: skip
MODELS = [MODEL_BY_ID["dmp"], MODEL_BY_ID["hmm"]]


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
        MLFLOW_TRACKING_URI=mlflow_store(folder),
        MOTION_DATA_DIR=str(folder / "data"),
        MOTION_EXECUTOR="dask",
        MOTION_DASK_ADDRESS=address,
        MOTION_MODELS=",".join(model.id for model in MODELS),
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
        done = run_command(CLI_COMMAND, env)
        with Client(address, timeout=30) as client:
            # which step keys each worker ran, from the workers' own transition logs
            ran = client.run(
                lambda dask_worker: sorted(
                    {str(entry[0]) for entry in dask_worker.state.log if "." in str(entry[0])}
                )
            )
        yield done, ran, folder


def test_the_cli_materializes_everything_on_the_dask_workers(dask_run):
    done, ran, folder = dask_run
    output = done.stderr + done.stdout
    assert done.returncode == 0, output[-4000:] + _worker_logs(folder)[-4000:]
    with DagsterInstance.from_config(str(folder / "home")) as instance:
        [run] = instance.get_runs()
        assert run.status == DagsterRunStatus.SUCCESS
        assert run.job_name == "everything"  # the named job, not __ASSET_JOB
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
    assert not any(step.endswith(("_rocket", "_dtw", "_fused")) for step in steps)
    assert all(keys for keys in ran.values()), ran  # and both did some of the work


def _worker_logs(folder) -> str:
    return "".join((folder / f"{name}.log").read_text() for name in ("w1", "w2"))


def test_the_console_shows_each_result_in_one_line_and_no_debug_events(dask_run):
    """deploy/console_info.yaml: the console at INFO, each clustering's result in one line,
    none of Dagster's DEBUG events. A step's lines are printed where it runs: on the workers,
    whose consoles are their log files here."""
    done, _, folder = dask_run
    output = done.stderr + done.stdout
    workers = _worker_logs(folder)
    assert "- everything - " in workers
    assert "ap on dmp · blocks: 4 clusters, ARI 1.000, converged" in workers
    assert " - DEBUG - " not in output + workers


def test_every_assets_runs_from_the_workers_reach_mlflow_under_one_parent(dask_run):
    _, _, folder = dask_run
    runs = nested_runs(f"sqlite:///{folder / 'mlflow.db'}")
    assert runs["tags.mlflow.parentRunId"].nunique() == 1  # from separate processes
    assert set(runs["tags.dataset"]) == {"blocks"}  # the run touched its own partition only
    experiment_rows = runs[runs["tags.experiment"] == "results"]
    expected = [expected_mlflow_runs(model) for model in MODELS]
    assert len(experiment_rows) == sum(rows for _, rows in expected)
    runs = runs[runs["tags.experiment"] != "results"]
    assert len(runs) == sum(asset_runs for asset_runs, _ in expected) + 1  # + model_consensus
    assert set(runs["tags.model"]) == {model.id for model in MODELS} | {"consensus"}
    assert set(runs["tags.algorithm"]) >= {"generation", "library"}
    ap = runs[(runs["tags.algorithm"] == "ap") & (runs["tags.model"] == "dmp")]
    assert len(ap) == 1
    assert ap["metrics.n_clusters"].iloc[0] == 4 and ap["metrics.ari"].iloc[0] == 1.0
