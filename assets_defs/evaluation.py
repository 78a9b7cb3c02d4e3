"""evaluation_<model>: every clustering of one model side by side (the paper's comparison)."""

import dagster as dg
import numpy as np
import pandas as pd

from assets_defs.partitions import datasets
from motion.baselines.registry import BASELINES, FEATURES
from motion.data.metrics import same_exemplars
from reports import plots
from reports.clustering_runs import ClusteringRun
from reports.metadata import plot_entries, run_link, table_entry
from resources.mlflow_tracking import MLflowTracking

CLUSTERINGS = ["ap", *(baseline.stem for baseline in BASELINES)]  # asset stems
NEEDS_FEATURES = {b.stem for b in BASELINES if b.needs == FEATURES}  # not a precomputed distance


def comparison_table(runs: dict[str, ClusteringRun], not_applicable=()) -> pd.DataFrame:
    """One row per clustering: clusters, ARI, NMI, purity, iterations, converged, seconds,
    whether a HAC hierarchy holds the true classes at some level and a note (e.g. "not
    converged", "K from a non-converged AP"); a row saying so for each
    algorithm in ``not_applicable`` (names such as "hac-ward")."""
    rows = []
    for name, run in runs.items():
        levels = run.details.get("exact_levels")
        rows.append(
            {
                "algorithm": run.algorithm,
                "asset": name,
                "n_clusters": run.n_clusters,
                "ari": run.scores.get("ari", np.nan),
                "nmi": run.scores.get("nmi", np.nan),
                "purity": run.scores.get("purity", np.nan),
                "iterations": run.n_iter,
                "converged": run.converged,
                "seconds": run.seconds,
                "exact_levels": "" if levels is None else (",".join(map(str, levels)) or "none"),
                "note": run.details.get("note", ""),
            }
        )
    for algorithm in not_applicable:
        rows.append({"algorithm": algorithm, "asset": "not applicable: needs Euclidean features"})
    return pd.DataFrame(rows)


def evaluation_asset(model: str, has_features: bool = True) -> dg.AssetsDefinition:
    clusterings = [c for c in CLUSTERINGS if has_features or c not in NEEDS_FEATURES]
    missing = [c.replace("_", "-") for c in CLUSTERINGS if c not in clusterings]
    ins = {name: dg.AssetIn(f"{name}_{model}") for name in clusterings}
    ins["sweep"] = dg.AssetIn(f"preference_sweep_{model}")
    ins["subset"] = dg.AssetIn(f"subset_then_full_{model}")

    @dg.asset(name=f"evaluation_{model}", partitions_def=datasets, group_name=model, ins=ins)
    def evaluation(context: dg.AssetExecutionContext, mlflow: MLflowTracking, **inputs):
        """The comparison table (DataFrame, one row per algorithm), logged to the parent run."""
        runs = {f"{name}_{model}": inputs[name] for name in clusterings}
        table = comparison_table(runs, not_applicable=missing)
        ap, kmedoids = inputs["ap"], inputs["kmedoids"]
        same = same_exemplars(ap.exemplars, kmedoids.exemplars)
        sweep = inputs["sweep"]
        ranges = sweep.ranges
        subset = inputs["subset"]
        summary = (
            f"# {model.upper()} clusterings of `{context.partition_key}`\n\n"
            f"{table.round(3).to_markdown(index=False)}\n\n"
            f"AP and K-medoids chose the same exemplars: {'yes' if same else 'no'}.\n\n"
            f"Median preference {sweep.median.preference:.4g}: {sweep.median.n_clusters} "
            f"clusters; minimum preference {sweep.min.preference:.4g}: {sweep.min.n_clusters}"
            " clusters.\n\n"
            f"## Stable preference ranges\n\n{ranges.round(4).to_markdown(index=False)}\n\n"
            f"## Subset then full\n\n{subset['survived'].mean():.0%} of {len(subset)} random "
            f"subsets kept their clusters on the full set; in "
            f"{subset['nested'].mean():.0%} the two partitions differ only by merged clusters.\n"
        )
        fig = plots.algorithm_bars(table, f"{model.upper()} clusterings · {context.partition_key}")
        image = plots.png_bytes(fig)  # rendered once, for MLflow and Dagster alike
        plots.close(fig)
        parent_id = mlflow.log_to_parent(
            context,
            artifacts={
                f"evaluation_{model}.csv": table,
                f"evaluation_{model}.md": summary,
                f"evaluation_{model}.png": image,
            },
            tables={f"evaluation_{model}.json": table},
        )
        context.add_output_metadata(
            {
                "table": table_entry(table),
                "ap_kmedoids_same_exemplars": same,
                "summary": dg.MetadataValue.md(summary),
                **plot_entries(
                    mlflow, parent_id, "plot", f"evaluation_{model}.png", image, "ARI and NMI"
                ),
                **run_link(mlflow, parent_id),
            }
        )
        # the run's summary in its log (and on the console of `dagster asset materialize`)
        context.log.info(
            f"{model.upper()} clusterings of {context.partition_key}:\n"
            + table.round(3).to_markdown(index=False)
        )
        return table

    return evaluation
