"""experiments_<model>, results and results_report: the paper's experiments and the feature
variants on one data set, its part of the report, and the report ``docs/results.md`` joining
every data set's (see motion/experiments.py and reports/results_document.py)."""

import time
from pathlib import Path

import dagster as dg
import pandas as pd
from pydantic import Field

from assets_defs.config import ap_options, settings_config
from motion.algorithms import Inputs
from motion.capture import Dataset, list_datasets
from motion.experiments import (
    FEATURE_VARIANTS,
    VARIANTS_BY_NAME,
    clustering_rows,
    dmp_variant_rows,
    restart_rows,
)
from motion.hmm import HMM
from motion.segmentation import Segmentation, true_labels
from motion.settings import APSettings, DMPSettings, KMedoidsSettings
from motion.similarity import Similarity, negative_euclidean
from pipelines.partitions import datasets
from reports import plots
from reports.results_document import ResultsSection, section, write_report
from resources.mlflow_tracking import MLflowTracking
from resources.paths import data_root, docs_dir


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


def no_experiments() -> dict:
    """The value of an experiments asset for a data set without labels (a fresh one each time)."""
    return {"rows": pd.DataFrame(), "restarts": pd.DataFrame(), "notes": []}


@dg.asset(partitions_def=datasets, group_name="report")
def experiments_dmp(
    context: dg.AssetExecutionContext,
    config: DMPExperimentsConfig,
    mlflow: MLflowTracking,
    capture: Dataset,
    segments: Segmentation,
) -> dict:
    """Every algorithm at the median, minimum and true-K settings for every DMP feature
    variant; restart counts for K-means/K-medoids on the first variant's features. Needs
    nothing of the HMM branch, so a failure there never holds these rows back.

    Value: {"rows": DataFrame (one row per features and algorithm), "restarts": DataFrame,
    "notes": list of str}; empty when the data set has no labels.
    """
    truth = true_labels(segments)
    if truth is None:
        context.log.info(f"{capture.name}: no labels.csv, so no experiments (they need labels)")
        return no_experiments()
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
    return _finish_experiments(
        context, mlflow, "dmp", rows, restarts, truth, options, start, notes=[]
    )


@dg.asset(partitions_def=datasets, group_name="report")
def experiments_hmm(
    context: dg.AssetExecutionContext,
    config: ExperimentsConfig,
    mlflow: MLflowTracking,
    hmm_models: list[HMM],
    hmm_similarity: Similarity,
) -> dict:
    """AP and the baselines at the median, minimum and true-K settings on the HMM distances,
    and the K-medoids restart count. Value as ``experiments_dmp``'s; ``notes`` name the
    segments whose HMM is a fallback fit with fewer states."""
    segments = hmm_similarity.segments
    truth = true_labels(segments)
    if truth is None:
        return no_experiments()
    options = ap_options(config, hmm_similarity, "hmm")
    start = time.perf_counter()
    context.log.info("HMM distances: AP and baselines")
    rows = [
        {"model": "hmm", "features": "hmm", "feature_seconds": 0.0, **row}
        for row in clustering_rows(
            hmm_similarity.matrix,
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
    return _finish_experiments(
        context, mlflow, "hmm", rows, restarts, truth, options, start, notes=notes
    )


def _finish_experiments(context, mlflow, model, rows, restarts, truth, ap_options, start, notes):
    """Table the rows, log each as an MLflow run (tag experiment=results), describe them in
    the metadata; returns the asset value."""
    k = len(set(truth))
    table = pd.DataFrame(rows)
    table["n_true_classes"], table["n_segments"] = k, len(truth)
    restarts = pd.DataFrame([{"model": model, **row} for row in restarts])
    seconds = time.perf_counter() - start
    context.log.info(f"{len(table)} {model} experiment rows and restart counts in {seconds:.0f} s")
    for record in table.to_dict("records"):
        mlflow.log_run(
            context,
            run_name=f"{record['algorithm']} · {record['model']} · {record['features']}",
            tags={
                "model": record["model"],
                "algorithm": record["algorithm"],
                "features": record["features"],
                "experiment": "results",
                **({"note": record["note"]} if record.get("note") else {}),
            },
            params={
                "target_n_clusters": k,
                "preference": record["preference"],
                "n_basis": record.get("n_basis"),
                "ridge": record.get("ridge"),
                **ap_options,
            },
            metrics={
                "n_clusters": record["n_clusters"],
                "ari": record["ari"],
                "nmi": record["nmi"],
                "purity": record["purity"],
                "iterations": record["iterations"],
                "converged": None if record["converged"] is None else float(record["converged"]),
                "reached_target_k": float(record["n_clusters"] == k)
                if record["algorithm"].endswith("true-k")
                else None,
                "seconds": record["seconds"] + record["feature_seconds"],
            },
        )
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
    return {"rows": table, "restarts": restarts, "notes": notes}


@dg.asset(
    partitions_def=datasets,
    group_name="report",
    ins={
        "experiments_dmp": dg.AssetIn("experiments_dmp"),
        "experiments_hmm": dg.AssetIn("experiments_hmm"),
        "sweep_dmp": dg.AssetIn("preference_sweep_dmp"),
        "sweep_hmm": dg.AssetIn("preference_sweep_hmm"),
        "subset_dmp": dg.AssetIn("subset_then_full_dmp"),
        "subset_hmm": dg.AssetIn("subset_then_full_hmm"),
    },
)
def results(
    context: dg.AssetExecutionContext,
    mlflow: MLflowTracking,
    capture: Dataset,
    experiments_dmp: dict,
    experiments_hmm: dict,
    sweep_dmp: dict,
    sweep_hmm: dict,
    subset_dmp: pd.DataFrame,
    subset_hmm: pd.DataFrame,
) -> ResultsSection:
    """This data set's section of docs/results.md: its tables and plots (written by the
    ``results_report`` asset), also logged to the data set's MLflow parent run."""
    name = context.partition_key
    both = (experiments_dmp, experiments_hmm)
    rows = pd.concat([e["rows"] for e in both], ignore_index=True)
    restarts = pd.concat([e["restarts"] for e in both], ignore_index=True)
    notes = [note for e in both for note in e.get("notes", [])]
    if rows.empty:
        context.log.info(f"{name}: no experiments (no labels); not in docs/results.md")
        return ResultsSection(name, "")
    figures = {
        f"preference sweep, DMP, {name}": (
            f"{name}_sweep_dmp.png",
            _sweep_figure(sweep_dmp, name, "dmp"),
        ),
        f"preference sweep, HMM, {name}": (
            f"{name}_sweep_hmm.png",
            _sweep_figure(sweep_hmm, name, "hmm"),
        ),
        f"feature variants, {name}": (
            f"{name}_variants.png",
            plots.variant_bars(rows, f"AP with each DMP feature variant · {name}"),
        ),
        f"restarts, {name}": (
            f"{name}_restarts.png",
            plots.restart_curves(restarts, f"best-of-r K-means / K-medoids · {name}"),
        ),
    }
    images = {file_name: plots.png_bytes(fig) for file_name, fig in figures.values()}
    plots.close(*(fig for _, fig in figures.values()))
    text = section(
        name,
        rows,
        restarts,
        {"dmp": sweep_dmp, "hmm": sweep_hmm},
        {"dmp": subset_dmp, "hmm": subset_hmm},
        {caption: file_name for caption, (file_name, _) in figures.items()},
        description=capture.description,
        notes=notes,
    )
    mlflow.log_to_parent(
        context,
        artifacts={
            f"results_{name}.md": text,
            f"results_{name}.csv": rows,
            f"results_{name}_restarts.csv": restarts,
            **images,
        },
    )
    context.add_output_metadata({"section": dg.MetadataValue.md(text.split("![")[0])})
    return ResultsSection(name, text, rows, restarts, images)


class ResultsConfig(dg.Config):
    docs_dir: str = Field(
        default="", description="folder of results.md; empty = $MOTION_DOCS_DIR or docs/"
    )


@dg.asset(
    group_name="report",
    ins={
        "sections": dg.AssetIn(
            "results",
            partition_mapping=dg.AllPartitionMapping(),
            # a data set whose run has not reached its section yet is left out (and named)
            metadata={"allow_missing_partitions": True},
        )
    },
)
def results_report(context: dg.AssetExecutionContext, config: ResultsConfig, sections) -> str:
    """docs/results.md (and docs/results/): the sections of every data set under the data
    root, from Dagster's stored ``results`` values, with the summary and the
    feature-variant verdict. Value: the report's Markdown."""
    if isinstance(sections, ResultsSection):  # Dagster passes one partition's value unwrapped
        sections = {sections.dataset: sections}
    stale = sorted(
        name for name, value in sections.items() if not isinstance(value, ResultsSection)
    )
    if stale:  # stored by an older version of the pipeline: left out until their next run
        context.log.warning(f"results of {stale} are from an older version; rerun them")
        sections = {n: v for n, v in sections.items() if isinstance(v, ResultsSection)}
    docs = Path(config.docs_dir) if config.docs_dir else docs_dir()
    report = write_report(docs, sections, list_datasets(data_root()))
    text = report.read_text()
    context.add_output_metadata(
        {
            "report": dg.MetadataValue.path(str(report)),
            "data_sets": dg.MetadataValue.json(sorted(n for n, s in sections.items() if s.text)),
            "summary": dg.MetadataValue.md(text.split("\n## ", 2)[1] if "\n## " in text else ""),
        }
    )
    return text


def _sweep_figure(sweep: dict, name: str, model: str):
    table = sweep["sweep"]
    return plots.sweep_curve(
        table["preference"].to_numpy(),
        table["n_clusters"].to_numpy(),
        f"preference sweep · {model} · {name}",
        marks=[(key, sweep[key]["preference"]) for key in ("median", "min")],
    )
