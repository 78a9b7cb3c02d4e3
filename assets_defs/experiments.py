"""experiments_<model>: the paper's experiments on one data set (AP at the median, minimum and
true-K preference, every baseline at the true K, restart counts) and, for DMPs, every feature
variant; the rows also go to MLflow (tag experiment=results). See motion/experiments.py."""

import time
from dataclasses import replace

import dagster as dg
import pandas as pd
from pydantic import Field

from assets_defs.config import ap_options, settings_config
from motion.algorithms import Inputs
from motion.capture import Dataset
from motion.experiments import (
    FEATURE_VARIANTS,
    VARIANTS_BY_NAME,
    Experiments,
    clustering_rows,
    dmp_variant_rows,
    restart_rows,
)
from motion.hmm import HMM, scale_distances
from motion.models import MODEL_BY_ID
from motion.segmentation import Segmentation, true_labels
from motion.settings import (
    HMM_SCALINGS,
    APSettings,
    DMPSettings,
    HMMDistanceSettings,
    KMedoidsSettings,
)
from motion.similarity import Similarity, negative_euclidean
from pipelines.partitions import datasets
from resources.mlflow_tracking import PARENT_TAG, MLflowTracking


class _ExperimentsFields(dg.Config):
    """The experiments: every algorithm at the median, minimum and true-K settings."""

    restart_pool: int = Field(
        default=200,
        ge=1,
        description="single-start K-means/K-medoids runs behind the restart counts",
    )


class _DMPExperimentsFields(_ExperimentsFields):
    """The experiments on every DMP feature variant."""

    variants: list[str] = Field(
        default=[v.name for v in FEATURE_VARIANTS],
        description=f"DMP feature variants to run, from {[v.name for v in FEATURE_VARIANTS]}",
    )


# AP's options and the restarts of K-means/K-medoids at the true K (n_runs)
ExperimentsConfig = settings_config(
    "ExperimentsConfig",
    APSettings,
    KMedoidsSettings,
    base=_ExperimentsFields,
    exclude=("preference", "seed"),
)
DMPExperimentsConfig = settings_config(
    "DMPExperimentsConfig",
    APSettings,
    KMedoidsSettings,
    base=_DMPExperimentsFields,
    exclude=("preference", "seed"),
)


@dg.asset(partitions_def=datasets, group_name="report")
def experiments_dmp(
    context: dg.AssetExecutionContext,
    config: DMPExperimentsConfig,
    mlflow: MLflowTracking,
    capture: Dataset,
    segments: Segmentation,
) -> Experiments:
    """Every algorithm at the median, minimum and true-K settings for every DMP feature
    variant; restart counts for K-means/K-medoids on the first variant's features. Needs
    nothing of the HMM branch, so a failure there never holds these rows back.

    Value: {"rows": DataFrame (one row per features and algorithm), "restarts": DataFrame,
    "notes": list of str}; empty when the data set has no labels.
    """
    truth = true_labels(segments)
    if truth is None:
        context.log.info(f"{capture.name}: no labels.csv, so no experiments (they need labels)")
        return Experiments()
    unknown = sorted(set(config.variants) - set(VARIANTS_BY_NAME))
    if unknown:
        raise ValueError(f"unknown feature variant(s) {unknown}; known: {list(VARIANTS_BY_NAME)}")
    variants = [VARIANTS_BY_NAME[name] for name in config.variants]
    options = ap_options(config, capture, "dmp")
    n_basis = DMPSettings.resolve(capture.defaults, "dmp").n_basis
    k = len(set(truth))
    start = time.perf_counter()
    rows, feature_matrices = dmp_variant_rows(
        list(segments),
        truth,
        variants=variants,
        default_n_basis=n_basis,
        ap_options=options,
        n_runs=config.settings(KMedoidsSettings, capture, "dmp").n_runs,
        progress=context.log.info,
    )
    paper = feature_matrices[variants[0].name]  # restart counts on the first variant's
    restarts = restart_rows(
        -negative_euclidean(paper),
        k,
        features=paper,
        pool=config.restart_pool,
        progress=context.log.info,
    )
    shaped_by = {**segments.fit_settings(), **options}  # n_basis and ridge are per row
    return _finish_experiments(context, mlflow, "dmp", rows, restarts, truth, shaped_by, start, [])


@dg.asset(partitions_def=datasets, group_name="report")
def experiments_hmm(
    context: dg.AssetExecutionContext,
    config: ExperimentsConfig,
    mlflow: MLflowTracking,
    hmm_models: list[HMM],
    hmm_similarity: Similarity,
) -> Experiments:
    """AP and the baselines at the median, minimum and true-K settings on the HMM distances,
    and the K-medoids restart count. Value as ``experiments_dmp``'s; ``notes`` name the
    segments whose HMM is a fallback fit with fewer states."""
    segments = hmm_similarity.segments
    truth = true_labels(segments)
    if truth is None:
        return Experiments()
    options = ap_options(config, hmm_similarity, "hmm")
    start = time.perf_counter()
    # the configured scaling of the distance first (the rows the summary reads), then the
    # others, each on the same sampled distances (the same seeds)
    used = HMMDistanceSettings(
        **{k: hmm_similarity.settings[k] for k in HMMDistanceSettings.names()}
    )
    rows = []
    for scaling in sorted(HMM_SCALINGS, key=lambda name: name != used.scaling):
        context.log.info(f"HMM distances, scaling {scaling}: AP and baselines")
        variant_start = time.perf_counter()
        if scaling == used.scaling:
            S = hmm_similarity.matrix
        elif hmm_similarity.unscaled_distances is not None:
            S = -scale_distances(hmm_similarity.unscaled_distances, scaling)
        else:  # stored before the unscaled distances were kept: sample them again
            S, _ = MODEL_BY_ID["hmm"].similarity(
                hmm_models, segments, replace(used, scaling=scaling)
            )
        feature_seconds = 0.0 if scaling == used.scaling else time.perf_counter() - variant_start
        rows += [
            {
                "model": "hmm",
                "features": f"hmm, {scaling}",
                "feature_seconds": feature_seconds,
                **row,
            }
            for row in clustering_rows(
                S,
                truth,
                ap_options=options,
                n_runs=config.settings(KMedoidsSettings, hmm_similarity, "hmm").n_runs,
            )
        ]
    distances = Inputs.from_similarity(hmm_similarity.matrix).distances
    restarts = restart_rows(distances, len(set(truth)), pool=config.restart_pool)
    fallbacks = [
        s.segment_id for s, m in zip(segments, hmm_models, strict=True) if m.collapsed_states
    ]
    notes = []
    if fallbacks:
        notes.append(
            f"{len(fallbacks)} of {len(segments)} HMMs are fallback fits with fewer states "
            f"(Baum-Welch collapsed with the configured number): {', '.join(fallbacks[:10])}"
            + (" ..." if len(fallbacks) > 10 else "")
        )
    shaped_by = {**hmm_similarity.settings, **options}
    return _finish_experiments(
        context, mlflow, "hmm", rows, restarts, truth, shaped_by, start, notes
    )


def _finish_experiments(context, mlflow, model, rows, restarts, truth, shaped_by, start, notes):
    """Table the rows, log each as an MLflow run (tag experiment=results; params: the row's
    own settings and ``shaped_by``, every setting behind the rows), describe them in the
    metadata; returns the asset value."""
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
                    "n_basis": record.get("n_basis"),
                    "ridge": record.get("ridge"),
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
                    if record["algorithm"].endswith("true-k")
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
