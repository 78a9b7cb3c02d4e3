"""What every clustering asset does after clustering: score it, plot it, log it to MLflow and
describe it in the asset's metadata. One mechanism for AP and all baselines, DMP and HMM alike.
"""

from __future__ import annotations

from dataclasses import dataclass, field

import dagster as dg
import numpy as np
import pandas as pd

from motion.data.metrics import confusion_table, scores
from motion.data.segmentation import Segmentation, true_labels
from motion.models import MODEL_BY_ID
from motion.research.segment_map import segment_map
from reports import plots
from reports.metadata import plot_entries, run_link
from resources.mlflow_tracking import MLflowTracking


def features_tag(model: str) -> str:
    """The MLflow `features` tag of a model's clusterings (e.g. the paper's DMP weights:
    "paper"), from the registry as it is now (a model registered later counts)."""
    return MODEL_BY_ID[model].features_tag


@dataclass(frozen=True)
class ClusteringRun:
    """A clustering asset's value. ``labels`` (n,), ``exemplars`` (K,) or None; ``scores``
    holds ari/nmi/purity when the data set has labels; ``details`` method-specific extras."""

    model: str
    algorithm: str
    params: dict
    labels: np.ndarray
    exemplars: np.ndarray | None
    n_iter: int | None
    converged: bool | None
    seconds: float
    scores: dict = field(default_factory=dict)
    mlflow_run_id: str | None = None
    details: dict = field(default_factory=dict)
    map_image: bytes | None = None  # the segment map's PNG (AP clusterings of dense similarities)

    @property
    def n_clusters(self) -> int:
        return int(len(np.unique(self.labels[self.labels >= 0])))


def segment_table(segments: Segmentation, labels: np.ndarray, exemplars) -> pd.DataFrame:
    """One row per segment: id, recording, frames, cluster, whether it is an exemplar."""
    is_exemplar = np.zeros(len(segments), dtype=bool)
    if exemplars is not None:
        is_exemplar[np.asarray(exemplars, dtype=int)] = True
    return pd.DataFrame(
        {
            "segment_id": [s.segment_id for s in segments],
            "recording_id": [s.recording_id for s in segments],
            "start_frame": [s.start for s in segments],
            "stop_frame": [s.stop for s in segments],
            "label": [s.label for s in segments],
            "cluster": labels,
            "is_exemplar": is_exemplar,
        }
    )


def report_clustering(
    context: dg.AssetExecutionContext,
    mlflow: MLflowTracking,
    *,
    run_id: str,
    model: str,
    algorithm: str,
    params: dict,
    labels: np.ndarray,
    exemplars: np.ndarray | None,
    n_iter: int | None,
    converged: bool | None,
    seconds: float,
    segments: Segmentation,
    channels: tuple[str, ...],
    similarity: np.ndarray,
    details: dict | None = None,
    extra_metrics: dict | None = None,
    note: str = "",
    with_map: bool = False,
    every_plot: bool = True,
    extra_metadata: dict | None = None,
    extra_artifacts: dict | None = None,
) -> ClusteringRun:
    """Score, plot and log one clustering to the open MLflow run ``run_id`` (see
    :meth:`MLflowTracking.nested_run`); attach the Dagster metadata; return its value.

    ``note`` is what a reader of any table must know about the result (e.g. "not
    converged"): an MLflow tag, a metadata entry and ``details["note"]``. ``with_map`` adds the
    segment map (motion.research.segment_map) to the plots, where the similarity is a dense matrix.
    Without ``every_plot`` (the baselines) one plot only: the confusion matrix, or without
    labels the segments per cluster (rendering is most of a small data set's step time).
    ``extra_metadata`` / ``extra_artifacts``: the asset's own entries and files beside these.
    """
    dataset = context.partition_key
    truth = true_labels(segments)
    valid = labels >= 0
    run_scores = scores(labels[valid], truth[valid]) if truth is not None and valid.any() else {}
    n_clusters = int(len(np.unique(labels[valid])))

    title = f"{algorithm} on {model} · {dataset} · {n_clusters} clusters"
    artifacts, images, confusion = _artifacts(
        segments,
        labels,
        exemplars,
        truth if run_scores else None,
        channels,
        similarity,
        title,
        every_plot,
    )
    if with_map and isinstance(similarity, np.ndarray) and valid.all():
        table, images["segment_map.png"] = segment_map_figure(
            segments, labels, exemplars, similarity, title
        )
        artifacts["segment_map.csv"] = table
    # ari first: MLflow's compare view plots the first metric the runs share
    metrics = {
        **run_scores,
        "n_clusters": n_clusters,
        "iterations": n_iter,
        "converged": None if converged is None else float(converged),
        "seconds": seconds,
        **(extra_metrics or {}),
    }
    mlflow.log_values(
        run_id,
        params=params,
        metrics=metrics,
        artifacts={**artifacts, **images, **(extra_artifacts or {})},
        tags={"note": note} if note else {},
    )

    metadata = _metadata(run_id, n_clusters, run_scores, n_iter, converged, seconds, note)
    metadata.update(run_link(mlflow, run_id))
    for image, name, alt in (
        ("clusters.png", "clusters_plot", "segments per cluster"),
        ("confusion.png", "confusion_plot", "confusion matrix"),
        ("segment_map.png", "segment_map", "map of the segments"),
    ):
        if image in images:
            metadata.update(plot_entries(mlflow, run_id, name, image, images[image], alt))
    if confusion is not None:
        metadata["confusion"] = dg.MetadataValue.md(confusion.round(2).to_markdown())
    context.add_output_metadata({**metadata, **(extra_metadata or {})})
    context.log.info(summary_line(algorithm, model, dataset, n_clusters, run_scores, converged))
    return ClusteringRun(
        model=model,
        algorithm=algorithm,
        params=params,
        labels=labels,
        exemplars=exemplars,
        n_iter=n_iter,
        converged=converged,
        seconds=seconds,
        scores=run_scores,
        mlflow_run_id=run_id,
        details={**(details or {}), "note": note},
        map_image=images.get("segment_map.png"),
    )


def segment_map_figure(
    segments, labels, exemplars, similarity, title
) -> tuple[pd.DataFrame, bytes]:
    """The segment map's table (segment_id, x, y, cluster, is_exemplar) and PNG."""
    found = segment_map(similarity, exemplars)
    shown = found.indices
    is_exemplar = np.zeros(len(segments), dtype=bool)
    if exemplars is not None:
        is_exemplar[np.asarray(exemplars, dtype=int)] = True
    classes = [segments[int(i)].label for i in shown]
    has_classes = all(label is not None for label in classes)
    if found.sampled:
        title += f" · {len(shown):,} of {found.n_segments:,} segments"
    title += f" · axes hold {found.explained:.0%} of the spread"
    fig = plots.segment_map_plot(
        found.coords, labels[shown], is_exemplar[shown], classes if has_classes else None, title
    )
    image = plots.png_bytes(fig)
    plots.close(fig)
    table = pd.DataFrame(
        {
            "segment_id": [segments[int(i)].segment_id for i in shown],
            "x": found.coords[:, 0],
            "y": found.coords[:, 1],
            "cluster": labels[shown],
            "is_exemplar": is_exemplar[shown],
        }
    )
    return table, image


def report_skipped(
    context: dg.AssetExecutionContext,
    mlflow: MLflowTracking,
    *,
    run_id: str,
    model: str,
    algorithm: str,
    params: dict,
    n_segments: int,
    reason: str,
) -> ClusteringRun:
    """A clustering that did not run (``reason``, one line: e.g. its dense arrays exceed the
    memory budget), so that the comparisons downstream still report, with a row saying why:
    no cluster (labels all -1), the reason as the note (an MLflow tag, a metadata entry, the
    log's warning)."""
    note = f"skipped: {reason}"
    mlflow.log_values(run_id, params=params, metrics={"n_clusters": 0}, tags={"note": note})
    context.add_output_metadata({"note": note, **run_link(mlflow, run_id)})
    context.log.warning(f"{algorithm} on {model} · {context.partition_key} {note}")
    return ClusteringRun(
        model=model,
        algorithm=algorithm,
        params=params,
        labels=np.full(n_segments, -1),
        exemplars=None,
        n_iter=None,
        converged=None,
        seconds=0.0,
        mlflow_run_id=run_id,
        details={"note": note, "skipped": reason},
    )


def summary_line(algorithm, model, dataset, n_clusters, run_scores, converged) -> str:
    """One line saying what a clustering found, e.g. 'ap on dmp · blocks: 4 clusters,
    ARI 1.000, converged'."""
    parts = [f"{n_clusters} clusters"]
    if "ari" in run_scores:
        parts.append(f"ARI {run_scores['ari']:.3f}")
    if converged is not None:
        parts.append("converged" if converged else "NOT converged")
    return f"{algorithm} on {model} · {dataset}: " + ", ".join(parts)


def _artifacts(segments, labels, exemplars, truth, channels, similarity, title, every_plot=True):
    """The MLflow artifacts of a clustering: tables (labels, exemplars, confusion when
    ``truth`` is given), and PNG images (without ``every_plot`` the first of confusion and
    segments per cluster only); and the confusion table (None without truth or when some
    segment has no cluster)."""
    valid = labels >= 0
    figures, artifacts = {}, {"labels.csv": segment_table(segments, labels, exemplars)}
    if exemplars is not None:
        artifacts["exemplars.csv"] = pd.DataFrame(
            {
                "cluster": np.arange(len(exemplars)),
                "segment_id": [segments[int(e)].segment_id for e in exemplars],
                "index": exemplars,
            }
        )
    confusion = None
    if truth is not None and valid.all():
        ids = [s.segment_id for s in segments]
        confusion = confusion_table(labels, truth, exemplars, ids)
        artifacts["confusion.csv"] = confusion
        figures["confusion.png"] = plots.confusion_heatmap(confusion, title)
    if valid.all() and every_plot:
        figures["similarity_by_cluster.png"] = plots.similarity_by_cluster(
            similarity, labels, title
        )
    if valid.all() and (every_plot or not figures):
        figures["clusters.png"] = plots.cluster_overlays(
            segments, labels, exemplars, channels, title
        )
    images = {name: plots.png_bytes(fig) for name, fig in figures.items()}
    plots.close(*figures.values())
    return artifacts, images, confusion


def _metadata(run_id, n_clusters, run_scores, n_iter, converged, seconds, note) -> dict:
    """The Dagster metadata of a clustering asset (without its tables and plots)."""
    metadata = {
        "n_clusters": n_clusters,
        "seconds": round(seconds, 4),
        "mlflow_run_id": run_id,
        **{key: round(value, 4) for key, value in run_scores.items()},
    }
    if n_iter is not None:
        metadata["iterations"] = n_iter
    if converged is not None:
        metadata["converged"] = bool(converged)
    if note:
        metadata["note"] = note
    return metadata
