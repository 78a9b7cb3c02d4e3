"""experiments_<model>: the paper's experiments on one data set for one motion model (AP at the
median, minimum and true-K preference, every baseline at the true K, restart counts) on the
configured similarity and on every experiment variant the model declares (DMP feature variants,
HMM distance scalings); the rows also go to MLflow (tag experiment=results). See
motion/research/experiments.py."""

import time

import dagster as dg
import pandas as pd
from pydantic import Field

from assets_defs.config import ResearchFields, ap_options, research_subset, settings_config
from assets_defs.partitions import datasets
from motion.baselines.registry import Inputs
from motion.data.capture import Dataset
from motion.data.segmentation import true_labels
from motion.models import ExperimentVariant, MotionModel, models_at
from motion.research.experiments import AT_TRUE_K, Experiments, clustering_rows, restart_rows
from motion.settings import RESTART_POOL, APSettings, KMedoidsSettings
from motion.similarity.matrices import Similarity
from resources.mlflow_tracking import PARENT_TAG, MLflowTracking


class _ExperimentsFields(ResearchFields):
    """The experiments: every algorithm at the median, minimum and true-K settings."""

    restart_pool: int = Field(
        default=RESTART_POOL,
        ge=1,
        description="single-start K-means/K-medoids runs behind the restart counts",
    )
    variants: bool = Field(
        default=True,
        description="also run the model's experiment variants (DMP feature variants, HMM "
        "distance scalings), not only the configured similarity",
    )


# AP's options and the restarts of K-means/K-medoids at the true K (n_runs)
ExperimentsConfig = settings_config(
    "ExperimentsConfig",
    APSettings,
    KMedoidsSettings,
    base=_ExperimentsFields,
    exclude=("preference", "seed"),
)


def experiments_asset(model: MotionModel) -> dg.AssetsDefinition:
    """The asset ``experiments_<id>``: every algorithm at the median, minimum and true-K
    settings on the model's configured similarity, then on each of its variants; restart
    counts for K-means/K-medoids on the configured one."""

    @dg.asset(
        name=f"experiments_{model.id}",
        partitions_def=datasets,
        group_name="report",
        ins={
            "models": dg.AssetIn(f"{model.id}_models"),
            "similarity": dg.AssetIn(f"{model.id}_similarity"),
        },
    )
    def experiments(
        context: dg.AssetExecutionContext,
        config: ExperimentsConfig,
        mlflow: MLflowTracking,
        capture: Dataset,
        models,
        similarity: Similarity,
    ) -> Experiments:
        """Value: {"rows": DataFrame (one row per features and algorithm), "restarts":
        DataFrame, "notes": list of str}; empty when the data set has no labels. Above
        ``research_sample`` segments, all of it on a seeded sample of them."""
        if true_labels(similarity.segments) is None:
            context.log.info(f"{capture.name}: no labels.csv, so no experiments (they need labels)")
            return Experiments()
        warnings = model.fit_warnings(models, similarity.segments) if model.fit_warnings else {}
        n_models = len(similarity)
        sample = research_subset(context, config, similarity)
        similarity = sample.similarity
        with_variants = config.variants and model.variants is not None
        if sample.indices is not None and with_variants:  # only the variants read the models
            models = models_at(models, sample.indices)
        segments = similarity.segments
        truth = true_labels(segments)
        options = ap_options(config, capture, model.id)
        n_runs = config.settings(KMedoidsSettings, capture, model.id).n_runs
        start = time.perf_counter()
        variants = _variants(context, model, similarity, models, capture, with_variants)
        rows = _variant_rows(context, model.id, variants, truth, options, n_runs)
        distances = Inputs.from_similarity(similarity.matrix).distances
        restarts = restart_rows(
            distances,
            len(set(truth)),
            features=similarity.features,
            pool=config.restart_pool,
            progress=context.log.info,
        )
        notes = [f"{model.id} experiments {sample.note}"] if sample.note else []
        notes += _fit_notes(model.id, warnings, n_models)
        shaped_by = {**similarity.settings, **options, **sample.params}
        varied = sorted({key for variant in variants for key in variant.params})
        return _finish_experiments(
            context, mlflow, model.id, rows, restarts, truth, shaped_by, varied, start, notes
        )

    return experiments


def _variants(context, model: MotionModel, similarity, models, capture, with_variants: bool):
    """The configured similarity as the first :class:`ExperimentVariant`, then the model's
    variants (when asked for and the model has them)."""
    configured = ExperimentVariant(
        model.configured_variant(similarity.fit, similarity.compare),
        similarity.matrix,
        similarity.features,
    )
    if not with_variants:
        return [configured]
    progress = context.log.info
    others = model.variants(similarity.segments, similarity, models, capture.defaults, progress)
    return [configured, *others]


def _variant_rows(context, model: str, variants, truth, options: dict, n_runs: int) -> list:
    """Every algorithm's row on every variant (:func:`motion.research.experiments.clustering_rows`),
    with the variant's name, feature seconds and params."""
    rows = []
    for number, variant in enumerate(variants, start=1):
        context.log.info(f"{model} {number}/{len(variants)} {variant.name}: AP, baselines")
        for row in clustering_rows(
            variant.matrix, truth, features=variant.features, ap_options=options, n_runs=n_runs
        ):
            rows.append(
                {
                    "model": model,
                    "features": variant.name,
                    "feature_seconds": variant.seconds,
                    **variant.params,
                    **row,
                }
            )
    return rows


def _fit_notes(model: str, warnings: dict, n_models: int) -> list[str]:
    """A note naming (the first ten of) the models not fitted as configured, if any."""
    if not warnings:
        return []
    return [
        f"{len(warnings)} of {n_models} {model} models are not fitted as configured: "
        f"{', '.join(list(warnings)[:10])}" + (" ..." if len(warnings) > 10 else "")
    ]


def _finish_experiments(
    context, mlflow, model, rows, restarts, truth, shaped_by, varied, start, notes
):
    """Table the rows, log each as an MLflow run (tag experiment=results; params: ``shaped_by``,
    every setting behind the configured similarity, with the row's own values of the ``varied``
    settings), describe them in the metadata; returns the asset value."""
    k = len(set(truth))
    table = pd.DataFrame(rows)
    table["n_true_classes"], table["n_segments"] = k, len(truth)
    restarts = pd.DataFrame([{"model": model, **row} for row in restarts])
    seconds = time.perf_counter() - start
    context.log.info(f"{len(table)} {model} experiment rows and restart counts in {seconds:.0f} s")
    runs = []
    for record in table.to_dict("records"):
        runs.append(
            dict(
                run_name=f"{record['algorithm']} · {record['model']} · {record['features']}",
                tags={
                    "model": record["model"],
                    "algorithm": record["algorithm"],
                    "features": record["features"],
                    "experiment": "results",
                    PARENT_TAG: "experiment",
                    **({"note": record["note"]} if record.get("note") else {}),
                },
                params={
                    "target_n_clusters": k,
                    "preference": record["preference"],
                    **shaped_by,
                    **{key: record[key] for key in varied if pd.notna(record.get(key))},
                },
                metrics={
                    "n_clusters": record["n_clusters"],
                    "ari": record["ari"],
                    "nmi": record["nmi"],
                    "purity": record["purity"],
                    "iterations": record["iterations"],
                    "converged": None
                    if record["converged"] is None
                    else float(record["converged"]),
                    "reached_target_k": float(record["n_clusters"] == k)
                    if record["algorithm"].endswith(AT_TRUE_K)
                    else None,
                    "seconds": record["seconds"] + record["feature_seconds"],
                },
            )
        )
    mlflow.log_runs(context, runs)
    context.add_output_metadata(
        {
            "rows": len(table),
            "seconds": round(seconds, 1),
            "table": dg.MetadataValue.md(
                table[["features", "algorithm", "n_clusters", "ari", "note"]]
                .round(3)
                .to_markdown(index=False)
            ),
            "restarts": dg.MetadataValue.md(restarts.round(3).to_markdown(index=False)),
            "notes": dg.MetadataValue.json(notes),
        }
    )
    return Experiments(table, restarts, tuple(notes))
