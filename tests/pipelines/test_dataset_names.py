"""A data set's name goes into partition keys, MLflow tags, file names and URLs: names outside
the documented set are refused with one line where the folders become partitions, and no value
ever reaches an MLflow filter string unquoted."""

import logging
import shutil

import dagster as dg
import pytest
from mlflow import MlflowClient

from assets_defs.partitions import PARTITIONS_NAME, register_datasets
from motion.data.capture import CaptureError, dataset_name_problem
from motion.models.datasets import load_dataset
from resources.mlflow_search import filter_literal
from tests.conftest import DATA_DIR

HOSTILE = ["o'brien", "back\\slash", 'say"hi"', "-blocks", ".hidden", "two words", "a/b", ""]


@pytest.mark.parametrize("name", HOSTILE)
def test_a_hostile_name_is_refused_in_one_line(name):
    problem = dataset_name_problem(name)
    assert problem is not None and "\n" not in problem and repr(name) in problem


@pytest.mark.parametrize("name", ["blocks", "lasa_multi", "natops-2026.12", "A1"])
def test_ordinary_names_pass(name):
    assert dataset_name_problem(name) is None


def test_folders_with_hostile_names_become_no_partition(tmp_path, monkeypatch, caplog):
    for name in ["o'brien", "-blocks", "good"]:
        shutil.copytree(DATA_DIR / "blocks", tmp_path / name)
    monkeypatch.setenv("MOTION_DATA_DIR", str(tmp_path))
    instance = dg.DagsterInstance.ephemeral()
    with caplog.at_level(logging.WARNING):
        added = register_datasets(instance)
    assert added == ["good"]
    assert instance.get_dynamic_partitions(PARTITIONS_NAME) == ["good"]
    warned = [r.getMessage() for r in caplog.records]
    assert any("'o\\'brien'" in m or "o'brien" in m for m in warned)
    assert any("'-blocks'" in m for m in warned)
    with pytest.raises(CaptureError, match="not a valid data set name"):
        load_dataset(tmp_path / "o'brien")


@pytest.mark.parametrize("value", ["o'brien", "back\\slash", 'say"hi"', "-blocks", "plain"])
def test_filter_literals_find_exactly_their_value(tmp_path, value):
    client = MlflowClient(tracking_uri=f"sqlite:///{tmp_path / 'mlflow.db'}")
    experiment = client.create_experiment("names")
    for tag in [value, "other", value + "x"]:
        client.create_run(experiment, tags={"dataset": tag})
    found = client.search_runs([experiment], f"tags.dataset = {filter_literal(value)}")
    assert [run.data.tags["dataset"] for run in found] == [value]


def test_a_value_with_both_quotes_is_refused_not_searched():
    with pytest.raises(ValueError, match="both quote characters"):
        filter_literal("""it's "both\"""")


def test_run_all_leaves_a_hostile_folder_out_and_refuses_it_by_name(tmp_path):
    """Listed from the data root, a folder with a hostile name is left out (one line) and the
    others go on; named with --dataset it is refused. (A dead MLflow port stops the run right
    after the names are settled.)"""
    import os
    import subprocess
    import sys

    from tests.conftest import PROJECT_DIR
    from tests.servers.processes import free_port

    for name in ["o'brien", "good"]:
        shutil.copytree(DATA_DIR / "blocks", tmp_path / name)
    env = {
        **os.environ,
        "MOTION_DATA_DIR": str(tmp_path),
        "MLFLOW_TRACKING_URI": f"http://127.0.0.1:{free_port()}",
    }

    def run_all(*args):
        return subprocess.run(
            [sys.executable, "-m", "pipelines.run_all", *args],
            cwd=PROJECT_DIR,
            env=env,
            capture_output=True,
            text=True,
            timeout=300,
        )

    listed = run_all()
    hostile = tmp_path / "o'brien"
    assert f"left out {hostile}" in listed.stdout
    assert "does not answer" in listed.stdout  # the good one went on to the store check
    named = run_all("--dataset=o'brien")
    assert named.returncode == 2 and "is not a valid data set name" in named.stdout
    assert "does not answer" not in named.stdout
