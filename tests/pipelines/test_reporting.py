"""What a run reports where a user looks: the MLflow experiment's kind, the one-line summary
of each clustering in the run's log."""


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
