"""generated_dmp and motion_library_<model>: what the exemplars are for.

``generated_dmp`` regenerates every cluster's exemplar towards each member's own start, goal and
duration and measures how far the result is from the member (and, for comparison, the same for
a random non-exemplar member). ``motion_library_<model>`` turns the AP clustering into the
exemplar library (:mod:`motion.library`): a JSON file, and a pyfunc model registered in
MLflow as ``motion-<dataset>-<model>``.
"""

from dataclasses import dataclass
from pathlib import Path

import dagster as dg
import numpy as np
import pandas as pd
from pydantic import Field

from motion.capture import Dataset
from motion.generation import (
    GENERATION_RIDGE,
    fit_for_generation,
    generate_like,
    regeneration_summary,
    regeneration_table,
)
from motion.hmm import Standardiser
from motion.library import (
    NOVELTY_FACTOR,
    LibrarySettings,
    MotionLibrary,
    build_library,
    save_library,
)
from motion.serving import frame_table
from motion.settings import DMPSettings, HMMSettings
from motion.similarity import Similarity
from pipelines.partitions import datasets
from reports import plots
from reports.clustering_runs import MODEL_FEATURES, ClusteringRun
from reports.metadata import plot_entries, run_link
from resources.mlflow_tracking import MLflowTracking
from resources.paths import library_dir


class GenerationConfig(dg.Config):
    generation_ridge: float = Field(
        default=GENERATION_RIDGE, ge=0, description="relative ridge of the generation DMPs"
    )
    seed: int = Field(default=0, description="picks the random non-exemplar member per cluster")


class LibraryConfig(dg.Config):
    generation_ridge: float = Field(
        default=GENERATION_RIDGE, ge=0, description="relative ridge of the exemplars' DMPs"
    )
    novelty_factor: float = Field(
        default=NOVELTY_FACTOR,
        gt=0,
        description="novel = farther from the nearest exemplar than this x the cluster's reach",
    )
    register_model: bool = Field(
        default=True, description="log the library as an MLflow pyfunc model and register it"
    )


@dataclass(frozen=True)
class Generation:
    """generated_dmp's value: ``table`` one row per (generator, member), see
    :func:`motion.generation.regeneration_table`; ``summary`` its medians and worst rows."""

    table: pd.DataFrame
    summary: dict


def _exemplars_of(run: ClusteringRun, what: str) -> np.ndarray:
    if run.exemplars is None or len(run.exemplars) == 0 or (run.labels < 0).any():
        raise ValueError(f"AP found no exemplars for this data set: there is nothing to {what}")
    return np.asarray(run.exemplars, dtype=int)


@dg.asset(partitions_def=datasets, group_name="dmp")
def generated_dmp(
    context: dg.AssetExecutionContext,
    config: GenerationConfig,
    mlflow: MLflowTracking,
    dmp_similarity: Similarity,
    ap_dmp: ClusteringRun,
) -> Generation:
    """Every cluster's exemplar DMP (refitted with the generation ridge) rolled out towards
    each member's start, goal and duration: RMSE per channel, normalised by the channel's range
    (``nrmse``), for the exemplar and for a random non-exemplar member."""
    exemplars = _exemplars_of(ap_dmp, "generate from")
    segments, channels = dmp_similarity.segments, dmp_similarity.channels
    n_basis = int(dmp_similarity.settings["n_basis"])
    with mlflow.nested_run(
        context,
        run_name="generated · dmp",
        tags={"model": "dmp", "algorithm": "generation", "features": MODEL_FEATURES["dmp"]},
    ) as run_id:
        table = regeneration_table(
            segments,
            ap_dmp.labels,
            exemplars,
            n_basis,
            channels,
            config.generation_ridge,
            config.seed,
        )
        summary = regeneration_summary(table)
        dmps = {
            k: fit_for_generation(segments[int(e)], n_basis, channels, config.generation_ridge)
            for k, e in enumerate(exemplars)
        }
        fig = plots.regenerated_overlays(
            segments,
            ap_dmp.labels,
            exemplars,
            lambda k, segment: generate_like(dmps[k], segment),
            channels,
            f"exemplars regenerated · {context.partition_key}",
        )
        image = plots.png_bytes(fig)
        plots.close(fig)
        worst = table[table["generator"] == "exemplar"].sort_values("nrmse").iloc[-1]
        mlflow.log_values(
            run_id,
            params={
                **dmp_similarity.settings,  # its "ridge" is the clustering features' ridge
                "generation_ridge": config.generation_ridge,
                "seed": config.seed,
            },
            metrics={**summary, "n_clusters": len(exemplars)},
            artifacts={"regeneration.csv": table, "regenerated.png": image},
            tags={"worst_member": str(worst["member"])},
        )
    context.add_output_metadata(
        {
            **{key: round(value, 4) for key, value in summary.items() if value == value},
            "worst_member": f"{worst['member']} (cluster {worst['cluster']})",
            "mlflow_run_id": run_id,
            **run_link(mlflow, run_id),
            **plot_entries(mlflow, run_id, "regenerated", "regenerated.png", image, "regenerated"),
        }
    )
    return Generation(table, summary)


def motion_library_asset(model: str) -> dg.AssetsDefinition:
    """The asset ``motion_library_<model>`` built from ``ap_<model>`` and the model's fits."""

    ins = {"similarity": dg.AssetIn(f"{model}_similarity"), "ap_run": dg.AssetIn(f"ap_{model}")}
    if model == "hmm":  # the members' own HMMs: the spread of an HMM cluster needs them
        ins["models"] = dg.AssetIn("hmm_models")

    @dg.asset(name=f"motion_library_{model}", partitions_def=datasets, group_name=model, ins=ins)
    def motion_library(
        context: dg.AssetExecutionContext,
        config: LibraryConfig,
        mlflow: MLflowTracking,
        capture: Dataset,
        similarity: Similarity,
        ap_run: ClusteringRun,
        **models,
    ) -> MotionLibrary:
        """The exemplar library (one entry per AP cluster: exemplar DMP and HMM, members,
        spread, novelty threshold) with the settings to treat new recordings the same way;
        written as JSON under the library folder and registered in MLflow as
        ``motion-<dataset>-<model>`` (a new version per run)."""
        exemplars = _exemplars_of(ap_run, "store")
        hmms = models.get("models")
        settings = _library_settings(model, capture, similarity, hmms, config)
        dataset = context.partition_key
        with mlflow.nested_run(
            context,
            run_name=f"library · {model}",
            tags={"model": model, "algorithm": "library", "features": MODEL_FEATURES[model]},
        ) as run_id:
            library = build_library(
                dataset,
                list(similarity.segments),
                ap_run.labels,
                exemplars,
                settings,
                features=similarity.features,
                hmms=hmms,
                provenance={
                    "dagster_run_id": context.run.run_id,
                    "mlflow_run_id": run_id,
                    "ap_mlflow_run_id": ap_run.mlflow_run_id,
                    "ap_converged": ap_run.converged,
                },
            )
            path = save_library(library, library_path(dataset, model))
            entries = _entries_table(library)
            version = None
            if config.register_model:
                version = mlflow.log_library_model(
                    run_id,
                    library_file=path,
                    registered_model_name=f"motion-{dataset}-{model}",
                    input_example=frame_table([capture.recordings[0]]),
                    dagster_run_id=context.run.run_id,
                )
            mlflow.log_values(
                run_id,
                params=_settings_params(settings),
                metrics={
                    "n_clusters": len(library.entries),
                    "reach_median": float(entries["reach"].median()),
                },
                artifacts={"entries.csv": entries},
            )
        context.add_output_metadata(
            {
                "library_file": dg.MetadataValue.path(str(path)),
                "clusters": len(library.entries),
                "registered_model": f"motion-{dataset}-{model}" if version else "(not registered)",
                "model_version": str(version or ""),
                "mlflow_run_id": run_id,
                "entries": dg.MetadataValue.md(entries.to_markdown(index=False)),
            }
        )
        return library

    return motion_library


def _library_settings(model, capture, similarity, hmms, config) -> LibrarySettings:
    """The library's settings: those behind the model's similarity, the data set's defaults
    for the other model (a DMP library also stores exemplar HMMs, and the reverse)."""
    settings = similarity.settings
    if model == "dmp":
        n_basis, feature_ridge = int(settings["n_basis"]), float(settings["ridge"])
        canonical = str(settings.get("canonical", DMPSettings.canonical))
        hmm = HMMSettings.resolve(capture.defaults, "hmm").fit_options()
    else:
        dmp = DMPSettings.resolve(capture.defaults, "dmp")
        n_basis, feature_ridge, canonical = dmp.n_basis, dmp.ridge, dmp.canonical
        hmm = dict(hmms[0].settings)
    segments = similarity.segments
    return LibrarySettings(
        model=model,
        channels=similarity.channels,
        segmentation=segments.settings,
        n_basis=n_basis,
        feature_ridge=feature_ridge,
        canonical=canonical,
        generation_ridge=config.generation_ridge,
        hmm=hmm,
        standardiser=Standardiser.fit([s.values for s in segments]),
        novelty_factor=config.novelty_factor,
        fps=capture.fps,
    )


def _entries_table(library: MotionLibrary) -> pd.DataFrame:
    return pd.DataFrame(
        {
            "cluster": [e.cluster for e in library.entries],
            "exemplar": [e.exemplar for e in library.entries],
            "label": [e.label for e in library.entries],
            "members": [len(e.members) for e in library.entries],
            "reach": [float(np.max(e.spread)) for e in library.entries],
            "threshold": [round(e.threshold, 4) for e in library.entries],
        }
    )


def _settings_params(settings: LibrarySettings) -> dict:
    segmentation = settings.segmentation.__dict__ if settings.segmentation else {}
    return {
        "presegmented": settings.segmentation is None,
        **segmentation,
        "n_basis": settings.n_basis,
        "feature_ridge": settings.feature_ridge,
        "generation_ridge": settings.generation_ridge,
        **{f"hmm_{key}": value for key, value in settings.hmm.items()},
        "novelty_factor": settings.novelty_factor,
    }


def library_path(dataset: str, model: str) -> Path:
    """Where ``motion_library_<model>`` writes the library of ``dataset``."""
    return library_dir() / f"{dataset}-{model}.json"
