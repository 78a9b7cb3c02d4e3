"""What a run reports where a user looks: the MLflow experiment's kind, the one-line summary
of each clustering in the run's log, the metadata the Dagster asset page shows inline."""

import math

import numpy as np
import pandas as pd


def test_the_experiment_is_a_model_training_experiment(tmp_path):
    """MLflow 3 opens an experiment without the kind tag on its GenAI page, hiding the runs."""
    from mlflow import MlflowClient

    from resources.mlflow_tracking import MLflowTracking

    tracking = MLflowTracking(tracking_uri=f"sqlite:///{tmp_path / 'a.db'}")
    client = MlflowClient(tracking_uri=tracking.resolved_uri())
    experiment = client.get_experiment(tracking._experiment_id(client))
    assert experiment.tags["mlflow.experimentKind"] == "custom_model_development"
    # an experiment made by an earlier version, without the tag, gets it
    older = MLflowTracking(tracking_uri=tracking.tracking_uri, experiment_name="older")
    older_id = client.create_experiment("older")
    assert older._experiment_id(client) == older_id
    assert client.get_experiment(older_id).tags["mlflow.experimentKind"] == (
        "custom_model_development"
    )


def test_a_clustering_says_in_one_line_what_it_found():
    from reports.clustering_runs import summary_line

    line = summary_line("ap", "dmp", "blocks", 4, {"ari": 1.0, "nmi": 1.0}, True)
    assert line == "ap on dmp · blocks: 4 clusters, ARI 1.000, converged"
    assert summary_line("kmeans", "hmm", "mine", 3, {}, False).endswith("3 clusters, NOT converged")


def test_the_mlflow_ui_address_is_the_server_or_the_local_ui(monkeypatch):
    from resources.mlflow_tracking import MLflowTracking
    from resources.paths import mlflow_ui_address

    monkeypatch.delenv("MOTION_MLFLOW_UI", raising=False)
    assert mlflow_ui_address("http://host:5001/") == "http://host:5001"
    assert mlflow_ui_address("sqlite:///x/mlflow.db") == "http://127.0.0.1:5000"
    monkeypatch.setenv("MOTION_MLFLOW_UI", "http://lab:8080/")
    tracking = MLflowTracking(tracking_uri="sqlite:///x/mlflow.db")
    assert tracking.run_url("abc") == "http://lab:8080/#/runs/abc"
    assert tracking.artifact_url("abc", "a b.png") == (
        "http://lab:8080/get-artifact?path=a%20b.png&run_uuid=abc"
    )


def test_a_plot_is_a_short_link_dagster_shows_inline_and_an_embedded_copy():
    from reports.metadata import plot_entries
    from resources.mlflow_tracking import MLflowTracking

    tracking = MLflowTracking(tracking_uri="http://127.0.0.1:5555")
    image = bytes(range(256)) * 20  # stands for PNG bytes
    entries = plot_entries(tracking, "r1", "plot", "sweep.png", image, "sweep")
    assert entries["plot"].value == (
        "![sweep](http://127.0.0.1:5555/get-artifact?path=sweep.png&run_uuid=r1)"
    )
    embedded = entries["plot_embedded"].value
    assert embedded.startswith("![sweep](data:image/png;base64,") and len(embedded) > 1000


def test_a_table_entry_keeps_types_and_empties_missing_cells():
    from reports.metadata import table_entry

    table = pd.DataFrame(
        {
            "algorithm": ["ap", "hac-ward"],
            "n_clusters": np.array([4, 2], dtype=np.int64),
            "ari": [1 / 3, math.nan],
            "converged": [True, False],
            "note": ["", None],
        }
    )
    entry = table_entry(table)
    assert [(c.name, c.type) for c in entry.schema.columns] == [
        ("algorithm", "string"),
        ("n_clusters", "int"),
        ("ari", "float"),
        ("converged", "bool"),
        ("note", "string"),
    ]
    first, second = (r.data for r in entry.records)
    assert first == {
        "algorithm": "ap",
        "n_clusters": 4,
        "ari": 0.333,
        "converged": True,
        "note": "",
    }
    assert second["ari"] is None and second["note"] is None and second["converged"] is False
    assert type(first["n_clusters"]) is int
