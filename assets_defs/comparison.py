"""model_agreement: the motion models' AP clusterings side by side, as the paper compares its
two: for every pair of models, how far they agree (ARI), which segments they group
differently, and whether they choose the same exemplars."""

import itertools

import dagster as dg
import numpy as np
import pandas as pd

from assets_defs.partitions import datasets
from motion.evaluation import compare_partitions
from motion.models import MODEL_IDS
from motion.segmentation import Segmentation
from reports import plots
from reports.clustering_runs import ClusteringRun
from reports.metadata import plot_entries, run_link, table_entry
from resources.mlflow_tracking import MLflowTracking
from resources.stored_values import MODEL_INPUT


@dg.asset(
    partitions_def=datasets,
    group_name="comparison",
    ins={
        f"ap_{model}": dg.AssetIn(f"ap_{model}", metadata={MODEL_INPUT: model})
        for model in MODEL_IDS
    },
)
def model_agreement(
    context: dg.AssetExecutionContext,
    mlflow: MLflowTracking,
    segments: Segmentation,
    **runs: ClusteringRun,
) -> pd.DataFrame:
    """One row per pair of motion models: their AP clusterings' ARI, clusters, the segments
    grouped differently and the exemplars in common; a heatmap of the ARIs. The models this
    run materializes only (a run of some models: see resources/model_choice.py)."""
    ids = [s.segment_id for s in segments]
    by_model = {  # in registry order; None: the run leaves the model out
        model: runs[f"ap_{model}"] for model in MODEL_IDS if runs[f"ap_{model}"] is not None
    }
    rows, contingencies = [], {}
    agreement = pd.DataFrame(np.eye(len(by_model)), index=list(by_model), columns=list(by_model))
    for (a, run_a), (b, run_b) in itertools.combinations(by_model.items(), 2):
        comparison = compare_partitions(
            ids, run_a.labels, run_a.exemplars, run_b.labels, run_b.exemplars, names=(a, b)
        )
        agreement.loc[a, b] = agreement.loc[b, a] = comparison.ari
        contingencies[f"{a}_vs_{b}.csv"] = comparison.contingency
        rows.append(
            {
                "models": f"{a} vs {b}",
                "ari": comparison.ari,
                f"clusters_{a}": run_a.n_clusters,
                f"clusters_{b}": run_b.n_clusters,
                "grouped_differently": len(comparison.grouped_differently),
                "exemplars_in_common": len(comparison.exemplars_in_common),
            }
        )
    columns = ["models", "ari", "grouped_differently", "exemplars_in_common"]
    table = pd.DataFrame(rows) if rows else pd.DataFrame(columns=columns)
    fig = plots.confusion_heatmap(
        agreement, f"ARI between the models' AP clusterings · {context.partition_key}"
    )
    summary = f"# The models' AP clusterings of `{context.partition_key}`\n\n" + (
        table.round(3).to_markdown(index=False) + "\n"
        if rows
        else f"This run materializes one model ({', '.join(by_model)}): nothing to compare.\n"
    )
    parent_id = mlflow.log_to_parent(
        context,
        artifacts={
            "model_agreement.md": summary,
            "model_agreement.csv": table,
            "model_agreement.png": fig,
            **{f"model_agreement_{name}": value for name, value in contingencies.items()},
        },
    )
    context.add_output_metadata(
        {
            "table": table_entry(table.round(4)),
            "summary": dg.MetadataValue.md(summary),
            **plot_entries(
                mlflow, parent_id, "plot", "model_agreement.png", fig, "ARI between the models"
            ),
            **run_link(mlflow, parent_id),
        }
    )
    plots.close(fig)
    return table
