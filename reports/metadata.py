"""Dagster metadata entries that the asset page shows where a user looks: a plot loaded from its
MLflow artifact, a link to the MLflow run, tables shown inline."""

from __future__ import annotations

import math

import dagster as dg
import numpy as np
import pandas as pd

from reports import plots
from resources.mlflow_tracking import MLflowTracking


def plot_entries(
    mlflow: MLflowTracking, run_id: str, name: str, artifact: str, image, alt: str
) -> dict:
    """Two entries for the plot ``image`` (a figure or PNG bytes) logged as MLflow artifact
    ``artifact`` of run ``run_id``:

    - ``name``: the image itself on the asset page. Its Markdown is a short link to the
      artifact in the MLflow UI, which Dagster renders inline (it hides Markdown of 1000
      characters or more behind "[Show Markdown]"); it shows while the MLflow UI
      (``make mlflow-ui``) or tracking server is up.
    - ``<name>_embedded``: the same image inside the metadata (a data URI, behind
      "[Show Markdown]"), for when MLflow's UI is not running.
    """
    return {
        name: dg.MetadataValue.md(f"![{alt}]({mlflow.artifact_url(run_id, artifact)})"),
        f"{name}_embedded": dg.MetadataValue.md(plots.markdown_image(image, alt)),
    }


def run_link(mlflow: MLflowTracking, run_id: str) -> dict:
    """The ``mlflow_run`` entry: a link to run ``run_id``'s page in the MLflow UI."""
    return {"mlflow_run": dg.MetadataValue.url(mlflow.run_url(run_id))}


def table_entry(table: pd.DataFrame, digits: int = 3) -> dg.TableMetadataValue:
    """``table`` as a Dagster table, which the asset page always shows inline (Markdown tables of
    1000 characters or more hide behind "[Show Markdown]"). Floats rounded to ``digits``;
    missing values empty."""
    columns = [dg.TableColumn(str(name), _column_type(table[name].dtype)) for name in table.columns]
    records = [
        dg.TableRecord({str(name): _cell(value, digits) for name, value in row.items()})
        for _, row in table.iterrows()
    ]
    return dg.MetadataValue.table(records, dg.TableSchema(columns))


def _column_type(dtype) -> str:
    if pd.api.types.is_bool_dtype(dtype):
        return "bool"
    if pd.api.types.is_integer_dtype(dtype):
        return "int"
    if pd.api.types.is_float_dtype(dtype):
        return "float"
    return "string"


def _cell(value, digits: int):
    """A JSON-able cell: None for missing, plain Python numbers, text otherwise."""
    if value is None or (isinstance(value, float) and math.isnan(value)):
        return None
    if isinstance(value, (bool, np.bool_)):
        return bool(value)
    if isinstance(value, (int, np.integer)):
        return int(value)
    if isinstance(value, (float, np.floating)):
        return round(float(value), digits)
    return str(value)
