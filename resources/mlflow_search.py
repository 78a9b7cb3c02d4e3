"""Finding runs in an MLflow store: a value as a literal of MLflow's search grammar, an
experiment's id, and the MLflow UI address of its runs table."""

from __future__ import annotations

from resources.paths import EXPERIMENT_NAME


def filter_literal(value: str) -> str:
    """``value`` as a string literal of MLflow's search grammar: in single quotes, or double
    quotes when it holds a single quote (MLflow has no escapes; a backslash is literal).
    ValueError for a value holding both, which no MLflow filter can name."""
    value = str(value)
    if "'" not in value:
        return f"'{value}'"
    if '"' not in value:
        return f'"{value}"'
    raise ValueError(f"{value!r} holds both quote characters: MLflow cannot search for it")


def runs_page(ui_url: str, experiment_id: str) -> str:
    """The MLflow UI address of an experiment's runs table in the model-training view."""
    return f"{ui_url.rstrip('/')}/#/experiments/{experiment_id}/runs?workflowType=machine_learning"


def experiment_id_of(tracking_uri: str, name: str = EXPERIMENT_NAME) -> str | None:
    """The id of experiment ``name`` in the store at ``tracking_uri`` (None if it has none)."""
    from mlflow import MlflowClient

    experiment = MlflowClient(tracking_uri=tracking_uri).get_experiment_by_name(name)
    return None if experiment is None else experiment.experiment_id
