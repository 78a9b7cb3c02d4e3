"""The motion models side by side. model_agreement: their AP clusterings, as the paper compares
its two: for every pair of models, how far they agree (ARI), which segments they group
differently, and whether they choose the same exemplars. model_consensus: one label-free
partition from every model's stable levels (evidence accumulation)."""

import itertools
import time

import dagster as dg
import numpy as np
import pandas as pd

from assets_defs.partitions import datasets
from motion.ap.label_free import Consensus
from motion.ap.label_free import model_consensus as model_consensus_of
from motion.ap.sweep import PreferenceSweep
from motion.data.metrics import compare_partitions, scores
from motion.data.segmentation import Segmentation, true_labels
from motion.models import MODEL_IDS
from reports import plots
from reports.clustering_runs import ClusteringRun, segment_map_figure, segment_table
from reports.metadata import plot_entries, run_link, table_entry
from resources.mlflow_tracking import MLflowTracking
from resources.stored_values import MODEL_INPUT


def each_models(asset: str, name: str) -> dict[str, dg.AssetIn]:
    """One input per motion model: the asset ``asset.format(model)`` as argument
    ``name.format(model)``, loaded as None when the run leaves the model out (MODEL_INPUT)."""
    return {
        name.format(model): dg.AssetIn(asset.format(model), metadata={MODEL_INPUT: model})
        for model in MODEL_IDS
    }


@dg.asset(partitions_def=datasets, group_name="comparison", ins=each_models("ap_{}", "ap_{}"))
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
    image = plots.png_bytes(fig)  # rendered once, for MLflow and Dagster alike
    plots.close(fig)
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
            "model_agreement.png": image,
            **{f"model_agreement_{name}": value for name, value in contingencies.items()},
        },
    )
    context.add_output_metadata(
        {
            "table": table_entry(table.round(4)),
            "summary": dg.MetadataValue.md(summary),
            **plot_entries(
                mlflow, parent_id, "plot", "model_agreement.png", image, "ARI between the models"
            ),
            **run_link(mlflow, parent_id),
        }
    )
    return table


@dg.asset(
    partitions_def=datasets,
    group_name="comparison",
    ins=each_models("preference_sweep_{}", "sweep_{}"),
)
def model_consensus(
    context: dg.AssetExecutionContext,
    mlflow: MLflowTracking,
    segments: Segmentation,
    **sweeps: PreferenceSweep,
) -> ClusteringRun:
    """A label-free partition that no single model gives: evidence accumulation (Fred & Jain
    2005) over the stable levels of every model's preference sweep (each model's one partition
    per number of clusters it found stable). Two segments are close when most of those
    partitions put them together; the average-linkage tree of that is cut where it lives
    longest (:func:`motion.ap.label_free.model_consensus`). Its exemplar per group: the member the
    partitions group most often with the others. The models this run materializes only; on the
    sweeps' research sample above that size (the other segments' labels are -1)."""
    start = time.perf_counter()
    by_model = {  # in registry order; None: the run leaves the model out
        model: sweeps[f"sweep_{model}"]
        for model in MODEL_IDS
        if sweeps[f"sweep_{model}"] is not None
    }
    indices = next(iter(by_model.values())).segment_indices
    others = [m for m, s in by_model.items() if not np.array_equal(s.segment_indices, indices)]
    if others:  # a sweep config with another research_sample or seed
        context.log.warning(
            f"the sweeps of {', '.join(others)} ran on other segments than "
            f"{next(iter(by_model))}'s (another research_sample or seed): left out of the "
            "consensus"
        )
        by_model = {m: s for m, s in by_model.items() if m not in others}
    try:
        found = model_consensus_of(by_model)
    except ValueError as error:
        raise dg.Failure(f"model_consensus of {context.partition_key}: {error}") from None
    every = list(segments.segments)
    swept = every if indices is None else [every[int(i)] for i in indices]
    if found is None:
        context.log.warning(
            f"no model's sweep found a stable level of 2 .. {len(swept) // 2} groups among "
            f"{len(swept)} segments: the consensus is one group"
        )
        found = Consensus.one_group(len(swept))
    labels = np.full(len(every), -1, dtype=int)
    chosen = np.arange(len(every)) if indices is None else np.asarray(indices, dtype=int)
    labels[chosen] = found.labels
    exemplars = chosen[found.exemplars]
    truth = true_labels(swept)
    measured = {} if truth is None else scores(found.labels, truth)
    at_true_k = None
    if truth is not None and len(np.unique(truth)) >= 2:
        at_true_k = scores(found.cut(len(np.unique(truth))), truth)["ari"]
    seconds = time.perf_counter() - start
    models = ", ".join(by_model)
    title = f"consensus of {models} · {context.partition_key}"
    # the map of the consensus's own distances: 1 - the share of partitions grouping two
    _, image = segment_map_figure(swept, found.labels, found.exemplars, found.together - 1, title)
    lifetimes = found.lifetimes
    params = {
        "models": models,
        "n_partitions": found.n_partitions,
        "linkage": "average",
        "cut": "longest lifetime, 2 .. n/2 clusters",
        **({} if indices is None else {"research_sample": len(indices)}),
    }
    metrics = {
        "n_clusters": found.n_clusters,
        "lifetime": float(lifetimes["lifetime"].iloc[0]),
        "seconds": seconds,
        **measured,
        **({} if at_true_k is None else {"ari_at_true_k": at_true_k}),
    }
    table = segment_table(segments, labels, exemplars)
    run_id = mlflow.log_run(
        context,
        run_name=f"consensus · {models}",
        tags={"model": "consensus", "algorithm": "consensus", "models": models},
        params=params,
        metrics=metrics,
        artifacts={"labels.csv": table, "lifetimes.csv": lifetimes, "map.png": image},
    )
    ari = f", ARI {measured['ari']:.3f}" if measured else ""
    context.log.info(
        f"consensus of {found.n_partitions} partitions ({models}): {found.n_clusters} groups{ari}"
    )
    context.add_output_metadata(
        {
            "n_clusters": found.n_clusters,
            "models": models,
            "n_partitions": found.n_partitions,
            **({} if not measured else {"ari": round(measured["ari"], 4)}),
            **({} if at_true_k is None else {"ari_at_true_k": round(at_true_k, 4)}),
            "levels": table_entry(lifetimes.head(10), digits=4),
            **plot_entries(mlflow, run_id, "map", "map.png", image, "map of the consensus"),
            **run_link(mlflow, run_id),
        }
    )
    return ClusteringRun(
        model="consensus",
        algorithm="consensus",
        params=params,
        labels=labels,
        exemplars=exemplars,
        n_iter=None,
        converged=None,
        seconds=seconds,
        scores=measured,
        mlflow_run_id=run_id,
        details={"lifetimes": lifetimes, "ari_at_true_k": at_true_k, "models": list(by_model)},
        map_image=image,
    )
