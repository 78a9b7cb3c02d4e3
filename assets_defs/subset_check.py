"""subset_then_full_<model>: whether the clusters AP finds on random subsets of the segments
survive on the full set (the paper's check)."""

import dagster as dg
import pandas as pd
from pydantic import Field

from assets_defs.config import ResearchFields, research_subset, settings_config
from assets_defs.partitions import datasets
from motion.research.robustness import subset_then_full
from motion.settings import SUBSET_FRACTION, SUBSET_SEED, SUBSET_TRIALS, APSettings
from motion.similarity.matrices import Similarity
from reports.clustering_runs import ClusteringRun, features_tag
from resources.mlflow_tracking import MLflowTracking


class _SubsetFields(ResearchFields):
    """The subset-then-full check: AP on random subsets vs. on all segments."""

    fraction: float = Field(
        default=SUBSET_FRACTION, gt=0.0, lt=1.0, description="share of the segments in each subset"
    )
    n_trials: int = Field(default=SUBSET_TRIALS, ge=1, description="random subsets")
    seed: int = SUBSET_SEED


SubsetConfig = settings_config("SubsetConfig", APSettings, base=_SubsetFields)


def trials_table(trials, full_clusters: int) -> pd.DataFrame:
    """One row per subset trial: its size, its clusters and the full run's, its ARI with the
    full run's labels, and whether its clusters survived (or only merged) on the full set."""
    return pd.DataFrame(
        {
            "trial": range(len(trials)),
            "subset_size": [len(t.subset) for t in trials],
            "subset_clusters": [t.subset_result.n_clusters for t in trials],
            "full_clusters": full_clusters,
            "ari_with_full": [t.ari_with_full for t in trials],
            "survived": [t.survived for t in trials],
            "nested": [t.nested for t in trials],
        }
    )


def subset_then_full_asset(model: str) -> dg.AssetsDefinition:
    @dg.asset(
        name=f"subset_then_full_{model}",
        partitions_def=datasets,
        group_name=model,
        ins={"similarity": dg.AssetIn(f"{model}_similarity"), "ap_run": dg.AssetIn(f"ap_{model}")},
    )
    def subset_check(
        context: dg.AssetExecutionContext,
        config: SubsetConfig,
        mlflow: MLflowTracking,
        similarity: Similarity,
        ap_run: ClusteringRun,
    ) -> pd.DataFrame:
        """AP on random subsets vs. AP on all segments (``ap_<model>``): one row per trial.
        Above ``research_sample`` segments, "all" is a seeded sample of them, with AP's full
        labels restricted to it."""
        options = config.settings(APSettings, similarity, model).params()
        sample = research_subset(context, config, similarity)
        similarity = sample.similarity
        full_labels = ap_run.labels if sample.indices is None else ap_run.labels[sample.indices]
        # Same numeric preference as the full run, so that subset and full set are comparable.
        options["preference"] = ap_run.params["preference_value"]
        with mlflow.nested_run(
            context,
            run_name=f"ap-subset · {model}",
            tags={"model": model, "algorithm": "ap-subset", "features": features_tag(model)},
        ) as run_id:
            trials = subset_then_full(
                similarity.matrix,
                full_labels,
                fraction=config.fraction,
                n_trials=config.n_trials,
                seed=config.seed,
                **options,
            )
            table = trials_table(trials, ap_run.n_clusters)
            survived = float(table["survived"].mean())
            mlflow.log_values(
                run_id,
                params={
                    **similarity.settings,
                    **options,
                    **sample.params,
                    "fraction": config.fraction,
                    "n_trials": config.n_trials,
                    "seed": config.seed,
                },
                metrics={
                    "survived_fraction": survived,
                    "ari_with_full_mean": float(table["ari_with_full"].mean()),
                },
                artifacts={"subset_trials.csv": table},
            )
        context.add_output_metadata(
            {
                "survived_fraction": survived,
                "nested_fraction": float(table["nested"].mean()),
                "trials": dg.MetadataValue.md(table.round(3).to_markdown(index=False)),
                **sample.metadata,
                "mlflow_run_id": run_id,
            }
        )
        return table

    return subset_check
