"""MLflow server mode: a real `mlflow server` (SQLite backend, artifacts served by it) on
127.0.0.1, and two pipeline runs for different data sets started at the same time: both log
completely (every run, every artifact), nothing lost, no "database is locked".

The two runs materialize the DMP models, their similarity, AP (a run with its artifacts) and the
DMP experiments (a run per variant and algorithm: the burst of concurrent writes), six assets and
100 nested MLflow runs each, not every model: every asset logs through the same `MLflowTracking`
calls, so more assets would add minutes of CI, not another way of writing to the server. The
whole graph from one process is covered by test_end_to_end, test_dask and test_browser (the
daemon's sensor run)."""

import shutil

import mlflow
import pytest
from dagster import DagsterInstance
from mlflow.tracking import MlflowClient

from motion.models import MODEL_BY_ID
from tests.conftest import expected_mlflow_runs
from tests.servers.processes import RUN_DEADLINE, environment, mlflow_server, start_command

# the stages, AP on the DMP similarity and the DMP experiments, as asset keys
SELECTION = "capture,segments,dmp_models,dmp_similarity,ap_dmp,experiments_dmp"
# per data set: AP's run and the DMP experiments' rows (tests/conftest.py)
NESTED_RUNS_PER_DATASET = 1 + expected_mlflow_runs(MODEL_BY_ID["dmp"])[1]


@pytest.fixture(scope="module")
def two_concurrent_runs(tmp_path_factory, blocks_path):
    folder = tmp_path_factory.mktemp("mlflow_server")
    for name in ("blocks", "twin"):
        shutil.copytree(blocks_path, folder / "data" / name)
    (folder / "home").mkdir()
    # Create the Dagster instance's SQLite schema once: two processes creating it at the same
    # moment race ("table secondary_indexes already exists"), a Dagster limitation that has
    # nothing to do with MLflow (a team's instance exists long before its runs).
    DagsterInstance.from_config(str(folder / "home")).dispose()
    with mlflow_server(folder, workers=2) as url:  # as a team's server: concurrent writes
        env = environment(
            MLFLOW_TRACKING_URI=url,
            MOTION_DATA_DIR=str(folder / "data"),
            DAGSTER_HOME=str(folder / "home"),
        )
        processes = {
            name: start_command(
                [
                    "dagster",
                    "asset",
                    "materialize",
                    "-m",
                    "pipelines.definitions",
                    "--select",
                    SELECTION,
                    "--partition",
                    name,
                ],
                env,
            )  # fmt: skip
            for name in ("blocks", "twin")
        }
        outputs = {name: p.communicate(timeout=RUN_DEADLINE)[0] for name, p in processes.items()}
        codes = {name: p.returncode for name, p in processes.items()}
        yield url, outputs, codes, folder


def test_both_runs_succeed_without_locking_errors(two_concurrent_runs):
    _, outputs, codes, _ = two_concurrent_runs
    for name, output in outputs.items():
        assert codes[name] == 0, output[-4000:]
        assert "RUN_SUCCESS" in output
        assert "database is locked" not in output


def test_every_run_of_both_data_sets_is_logged_on_the_server(two_concurrent_runs):
    url, _, _, _ = two_concurrent_runs
    client = MlflowClient(tracking_uri=url)
    experiment = client.get_experiment_by_name("motion-prototypes")
    assert experiment.artifact_location.startswith("mlflow-artifacts:")  # served by the server
    runs = client.search_runs([experiment.experiment_id], max_results=5000)
    for name in ("blocks", "twin"):
        mine = [r for r in runs if r.data.tags.get("dataset") == name]
        parents = [r for r in mine if r.data.tags.get("motion.run_level") == "parent"]
        nested = [r for r in mine if "mlflow.parentRunId" in r.data.tags]
        assert len(parents) == 1
        assert len(nested) == NESTED_RUNS_PER_DATASET
        assert {r.data.tags["mlflow.parentRunId"] for r in nested} == {parents[0].info.run_id}
        assert {r.info.status for r in mine} == {"FINISHED"}
        ap = [
            r for r in nested if r.data.tags["algorithm"] == "ap" and r.data.tags["model"] == "dmp"
        ]
        assert ap[0].data.metrics["n_clusters"] == 4


def test_artifacts_are_served_by_the_server(two_concurrent_runs, tmp_path):
    url, _, _, folder = two_concurrent_runs
    client = MlflowClient(tracking_uri=url)
    experiment = client.get_experiment_by_name("motion-prototypes")
    ap = client.search_runs(
        [experiment.experiment_id],
        "tags.algorithm = 'ap' and tags.model = 'dmp' and tags.dataset = 'twin'",
    )[0]
    names = {a.path for a in client.list_artifacts(ap.info.run_id)}
    assert {"labels.csv", "exemplars.csv", "confusion.csv"} <= names, names
    mlflow.set_tracking_uri(url)
    local = mlflow.artifacts.download_artifacts(
        run_id=ap.info.run_id, artifact_path="labels.csv", dst_path=str(tmp_path)
    )
    assert "segment_id" in open(local).read().splitlines()[0]
    # the files live in the server's artifact folder, not next to any client
    assert list((folder / "server-artifacts").rglob("labels.csv"))
