"""dmp_vs_hmm: the two motion models' AP clusterings side by side, as the paper discusses:
which recordings they group differently, and whether they choose the same exemplars."""

import dagster as dg

from motion.evaluation import PartitionComparison, compare_partitions
from motion.segmentation import Segmentation
from pipelines.partitions import datasets
from reports import plots
from reports.clustering_runs import ClusteringRun
from reports.metadata import plot_entries, run_link
from resources.mlflow_tracking import MLflowTracking


@dg.asset(partitions_def=datasets, group_name="comparison")
def dmp_vs_hmm(
    context: dg.AssetExecutionContext,
    mlflow: MLflowTracking,
    segments: Segmentation,
    ap_dmp: ClusteringRun,
    ap_hmm: ClusteringRun,
) -> PartitionComparison:
    """Contingency of DMP vs. HMM clusters, the segments grouped differently (both ways), the
    agreement (ARI) and the exemplars the two choose in common."""
    comparison = compare_partitions(
        [s.segment_id for s in segments],
        ap_dmp.labels,
        ap_dmp.exemplars,
        ap_hmm.labels,
        ap_hmm.exemplars,
        names=("DMP", "HMM"),
    )
    contingency, agreement = comparison.contingency, comparison.ari
    differently, shared = comparison.grouped_differently, comparison.exemplars_in_common
    fig = plots.confusion_heatmap(
        contingency / contingency.to_numpy().sum(axis=0, keepdims=True),
        f"DMP (rows) vs HMM (columns) clusters · {context.partition_key} · ARI {agreement:.2f}",
    )
    summary = (
        f"# DMP vs. HMM clusterings of `{context.partition_key}`\n\n"
        f"ARI between the two: {agreement:.3f}. DMP: {ap_dmp.n_clusters} clusters, HMM: "
        f"{ap_hmm.n_clusters}.\n\nExemplars in common: {len(shared)} of "
        f"{len(ap_dmp.exemplars)} / {len(ap_hmm.exemplars)} ({', '.join(shared) or 'none'}).\n\n"
        f"Grouped differently ({len(differently)}): {', '.join(differently) or 'none'}.\n\n"
        f"{contingency.to_markdown()}\n"
    )
    parent_id = mlflow.log_to_parent(
        context,
        artifacts={"dmp_vs_hmm.md": summary, "dmp_vs_hmm.csv": contingency, "dmp_vs_hmm.png": fig},
    )
    context.add_output_metadata(
        {
            "ari_between_models": round(agreement, 4),
            "same_exemplars": len(shared) == len(ap_dmp.exemplars) == len(ap_hmm.exemplars),
            "exemplars_in_common": len(shared),
            "grouped_differently": len(differently),
            "summary": dg.MetadataValue.md(summary),
            **plot_entries(mlflow, parent_id, "plot", "dmp_vs_hmm.png", fig, "DMP vs HMM clusters"),
            **run_link(mlflow, parent_id),
        }
    )
    plots.close(fig)
    return comparison
