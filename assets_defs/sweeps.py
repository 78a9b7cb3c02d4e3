"""preference_sweep_<model> and subset_then_full_<model>: how AP's answer depends on the
preference, and whether clusters found on a subset survive on the full set (the paper's checks).
"""

import time

import dagster as dg
import numpy as np
import pandas as pd
from pydantic import Field

from assets_defs.config import ap_options, settings_config
from motion.affinity import (
    all_alike,
    preference_grid,
    preference_sweep,
    resolve_preference,
    stable_ranges,
)
from motion.evaluation import scores
from motion.robustness import subset_then_full
from motion.settings import APSettings
from motion.similarity import Similarity
from pipelines.partitions import datasets
from reports import plots
from reports.clustering_runs import MODEL_FEATURES, ClusteringRun
from resources.mlflow_tracking import MLflowTracking


class _SweepFields(dg.Config):
    """The preference sweep: AP over a log-spaced grid of preferences."""

    n_points: int = Field(default=80, ge=2, description="preferences in the log-spaced grid")


class _SubsetFields(dg.Config):
    """The subset-then-full check: AP on random subsets vs. on all segments."""

    fraction: float = Field(
        default=0.7, gt=0.0, lt=1.0, description="share of the segments in each subset"
    )
    n_trials: int = Field(default=10, ge=1, description="random subsets")
    seed: int = 0


SweepConfig = settings_config("SweepConfig", APSettings, base=_SweepFields, exclude=("preference",))
SubsetConfig = settings_config("SubsetConfig", APSettings, base=_SubsetFields)


def preference_sweep_asset(model: str) -> dg.AssetsDefinition:
    @dg.asset(
        name=f"preference_sweep_{model}",
        partitions_def=datasets,
        group_name=model,
        ins={"similarity": dg.AssetIn(f"{model}_similarity")},
    )
    def sweep(
        context: dg.AssetExecutionContext,
        config: SweepConfig,
        mlflow: MLflowTracking,
        similarity: Similarity,
    ) -> dict:
        """Number of clusters over a grid of preferences, and the stable ranges of that number.

        Value: {"sweep": DataFrame(preference, n_clusters, converged, iterations[, ari]),
        "ranges": DataFrame (see motion.affinity.stable_ranges), "median": {...}, "min": {...}}.
        """
        options = ap_options(config, similarity, model)
        S = similarity.matrix
        alike = all_alike(S)
        if alike is not None:
            context.log.warning(
                f"all {len(S)} segments are alike (every {model} distance is "
                f"{-alike:g}): they form one group, and there is no preference to sweep"
            )
        with mlflow.nested_run(
            context,
            run_name=f"ap-sweep · {model}",
            tags={"model": model, "algorithm": "ap-sweep", "features": MODEL_FEATURES[model]},
        ) as run_id:
            grid = preference_grid(S, config.n_points)
            start = time.perf_counter()
            results = preference_sweep(S, grid, progress=context.log.info, **options)
            seconds = time.perf_counter() - start
            context.log.info(f"swept {len(grid)} preferences in {seconds:.1f} s")
            truth = similarity.true_labels
            table = pd.DataFrame(
                {
                    "preference": [p for p, _ in results],
                    "n_clusters": [r.n_clusters for _, r in results],
                    "converged": [r.converged for _, r in results],
                    "iterations": [r.n_iter for _, r in results],
                }
            )
            if truth is not None:
                table["ari"] = [
                    scores(r.labels, truth)["ari"] if r.n_clusters else np.nan for _, r in results
                ]
            ranges = pd.DataFrame(
                stable_ranges(table["preference"].to_numpy(), table["n_clusters"].to_numpy())
            )
            named = {}
            for name in ("median", "min"):
                value = float(resolve_preference(S, name)[0])
                result = preference_sweep(S, [value], **options)[0][1]
                named[name] = {"preference": value, "n_clusters": result.n_clusters}
            fig = plots.sweep_curve(
                table["preference"].to_numpy(),
                table["n_clusters"].to_numpy(),
                f"preference sweep · {model} · {context.partition_key}",
                marks=[(name, info["preference"]) for name, info in named.items()]
                + _default_mark(similarity, model),
            )
            mlflow.log_values(
                run_id,
                params={
                    **options,
                    **similarity.settings,
                    "n_points": config.n_points,
                    "grid_low": float(grid[0]),
                    "grid_high": float(grid[-1]),
                },
                metrics={
                    "seconds": seconds,
                    "n_ranges": len(ranges),
                    "median_n_clusters": named["median"]["n_clusters"],
                    "min_n_clusters": named["min"]["n_clusters"],
                },
                artifacts={"sweep.csv": table, "ranges.csv": ranges, "sweep.png": fig},
            )
            context.add_output_metadata(
                {
                    "stable_ranges": dg.MetadataValue.md(ranges.to_markdown(index=False)),
                    "median_preference": dg.MetadataValue.json(named["median"]),
                    "min_preference": dg.MetadataValue.json(named["min"]),
                    "plot": dg.MetadataValue.md(plots.markdown_image(fig, "preference sweep")),
                    "seconds": round(seconds, 3),
                    "mlflow_run_id": run_id,
                }
            )
            plots.close(fig)
        return {"sweep": table, "ranges": ranges, **named}

    return sweep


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
        """AP on random subsets vs. AP on all segments (``ap_<model>``): one row per trial."""
        options = config.settings(APSettings, similarity, model).params()
        # Same numeric preference as the full run, so that subset and full set are comparable.
        options["preference"] = ap_run.params["preference_value"]
        with mlflow.nested_run(
            context,
            run_name=f"ap-subset · {model}",
            tags={"model": model, "algorithm": "ap-subset", "features": MODEL_FEATURES[model]},
        ) as run_id:
            trials = subset_then_full(
                similarity.matrix,
                ap_run.labels,
                fraction=config.fraction,
                n_trials=config.n_trials,
                seed=config.seed,
                **options,
            )
            table = pd.DataFrame(
                {
                    "trial": range(len(trials)),
                    "subset_size": [len(t.subset) for t in trials],
                    "subset_clusters": [t.subset_result.n_clusters for t in trials],
                    "full_clusters": ap_run.n_clusters,
                    "ari_with_full": [t.ari_with_full for t in trials],
                    "survived": [t.survived for t in trials],
                    "nested": [t.nested for t in trials],
                }
            )
            survived = float(table["survived"].mean())
            mlflow.log_values(
                run_id,
                params={
                    **similarity.settings,
                    **options,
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
                "mlflow_run_id": run_id,
            }
        )
        return table

    return subset_check


def _default_mark(similarity: Similarity, model: str) -> list[tuple[str, float]]:
    """The data set's default preference as a plot mark, when it is a number."""
    try:
        return [("default", float(similarity.default("preference", None, model)))]
    except (TypeError, ValueError):
        return []
