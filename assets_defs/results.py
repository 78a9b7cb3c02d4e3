"""results and results_report: one data set's part of the report (its experiments, sweeps and
subset checks as tables and plots), and the report ``docs/results.md`` joining every data set's
(see reports/results_document.py)."""

from pathlib import Path

import dagster as dg
import pandas as pd
from pydantic import Field

from assets_defs.partitions import datasets
from motion.ap.sweep import PreferenceSweep
from motion.data.capture import Dataset, list_datasets
from motion.models import MODEL_IDS
from motion.research.experiments import Experiments
from motion.settings import HEADLINE_MODEL
from reports import plots
from reports.clustering_runs import ClusteringRun
from reports.metadata import table_entry
from reports.results_document import ResultsSection, label_free_rows, section, write_report
from reports.results_summary import summary_table
from reports.verdicts import headline_verdict
from resources.mlflow_tracking import MLflowTracking
from resources.paths import data_root, docs_dir
from resources.stored_values import MODEL_INPUT, OPTIONAL_INPUT, UnreadableValue

_PER_MODEL = {
    "experiments": "experiments_{}",
    "sweep": "preference_sweep_{}",
    "subset": "subset_then_full_{}",
}


@dg.asset(
    partitions_def=datasets,
    group_name="report",
    ins={
        **{
            f"{kind}__{model}": dg.AssetIn(name.format(model), metadata={MODEL_INPUT: model})
            for model in MODEL_IDS
            for kind, name in _PER_MODEL.items()
        },
        "headline_ap": dg.AssetIn(f"ap_{HEADLINE_MODEL}", metadata={MODEL_INPUT: HEADLINE_MODEL}),
        # read when stored (a report from a store older than the asset goes without it)
        "consensus": dg.AssetIn("model_consensus", metadata={OPTIONAL_INPUT: True}),
    },
)
def results(
    context: dg.AssetExecutionContext,
    mlflow: MLflowTracking,
    capture: Dataset,
    headline_ap: ClusteringRun | None,
    consensus: ClusteringRun | None,
    **inputs,
) -> ResultsSection:
    """This data set's section of docs/results.md: its tables and plots (written by the
    ``results_report`` asset), also logged to the data set's MLflow parent run; every motion
    model's experiments, preference sweep and subset check, the map of the segments of the
    headline model's AP clustering, and the models' consensus (its groups, levels and map)."""
    name = context.partition_key
    # the models this run materializes (None: the run leaves the model out)
    ran = [model for model in MODEL_IDS if inputs[f"experiments__{model}"] is not None]
    per_model = {kind: {model: inputs[f"{kind}__{model}"] for model in ran} for kind in _PER_MODEL}
    experiments: dict[str, Experiments] = per_model["experiments"]
    sweeps: dict[str, PreferenceSweep] = per_model["sweep"]
    rows = pd.concat([e.rows for e in experiments.values()], ignore_index=True)
    if not rows.empty:  # the label-free preference, scored from the sweeps
        label_free = label_free_rows(rows, sweeps)
        rows = pd.concat([rows, label_free], ignore_index=True) if len(label_free) else rows
    restarts = pd.concat([e.restarts for e in experiments.values()], ignore_index=True)
    notes = [note for e in experiments.values() for note in e.notes]
    if rows.empty:
        context.log.info(f"{name}: no experiments (no labels); not in docs/results.md")
        return ResultsSection(name, "")
    figures = {
        f"preference sweeps, {name}": (
            f"{name}_sweeps.png",
            plots.sweep_curves(
                {model: sweep.table for model, sweep in sweeps.items()},
                f"preference sweeps · {name}",
            ),
        ),
        f"models, {name}": (
            f"{name}_models.png",
            plots.model_bars(rows, f"AP and the best baseline per motion model · {name}"),
        ),
        f"feature variants, {name}": (
            f"{name}_variants.png",
            plots.variant_bars(rows, f"AP with each experiment variant · {name}"),
        ),
        f"restarts, {name}": (
            f"{name}_restarts.png",
            plots.restart_curves(restarts, f"best-of-r K-means / K-medoids · {name}"),
        ),
    }
    images = {file_name: plots.png_bytes(fig) for file_name, fig in figures.values()}
    plots.close(*(fig for _, fig in figures.values()))
    captions = {caption: file_name for caption, (file_name, _) in figures.items()}
    if getattr(headline_ap, "map_image", None) is not None:  # not in the run, or no map
        captions[f"map of the segments, AP on {HEADLINE_MODEL}, {name}"] = f"{name}_map.png"
        images[f"{name}_map.png"] = headline_ap.map_image
    if getattr(consensus, "map_image", None) is not None:
        captions[f"map of the models' consensus, {name}"] = f"{name}_consensus_map.png"
        images[f"{name}_consensus_map.png"] = consensus.map_image
    text = section(
        name,
        rows,
        restarts,
        sweeps,
        per_model["subset"],
        captions,
        description=capture.description,
        notes=notes,
        models=ran,
        consensus=consensus if isinstance(consensus, ClusteringRun) else None,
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
def results_report(
    context: dg.AssetExecutionContext, config: ResultsConfig, mlflow: MLflowTracking, sections
) -> str:
    """docs/results.md (and docs/results/): the sections of every data set under the data
    root, from Dagster's stored ``results`` values, with the summary and the
    feature-variant verdict. Value: the report's Markdown."""
    if isinstance(sections, ResultsSection):  # Dagster passes one partition's value unwrapped
        sections = {sections.dataset: sections}
    stale = {
        name: value for name, value in sections.items() if not isinstance(value, ResultsSection)
    }
    for name, value in sorted(stale.items()):  # left out until that data set's next run
        why = value.problem if isinstance(value, UnreadableValue) else type(value).__name__
        context.log.warning(
            f"results of {name} left out: stored by an older version of the pipeline or "
            f"unreadable ({why}); materialize it again "
            f"(.venv/bin/python -m pipelines.run_all --dataset {name})"
        )
    sections = {n: v for n, v in sections.items() if isinstance(v, ResultsSection)}
    reported = [s.rows.assign(dataset=n) for n, s in sorted(sections.items()) if s.text]
    all_rows = pd.concat(reported, ignore_index=True) if reported else pd.DataFrame()
    docs = Path(config.docs_dir) if config.docs_dir else docs_dir()
    report = write_report(docs, sections, list_datasets(data_root()))
    text = report.read_text()
    metadata = {
        "report": dg.MetadataValue.path(str(report)),
        "data_sets": dg.MetadataValue.json(sorted(n for n, s in sections.items() if s.text)),
        "summary": dg.MetadataValue.md(text.split("\n## ", 2)[1] if "\n## " in text else ""),
    }
    # the library's headline model, whatever data sets this report holds (or none with labels)
    metadata["headline_model"] = HEADLINE_MODEL
    context.log.info(f"headline model (the library's, motion.settings): {HEADLINE_MODEL}")
    mlflow.tag_experiment({"headline_model": HEADLINE_MODEL})
    if len(all_rows):  # every data set side by side, shown inline on the asset page
        metadata["data_sets_side_by_side"] = table_entry(summary_table(all_rows))
        _, by_rule = headline_verdict(all_rows)
        metadata["headline_by_the_rule_here"] = str(by_rule)
        if by_rule != HEADLINE_MODEL:
            context.log.info(
                f"on the data sets of this report the headline rule picks {by_rule}; the "
                f"library's headline ({HEADLINE_MODEL}) is decided on the four shared data sets"
            )
    context.add_output_metadata(metadata)
    return text
