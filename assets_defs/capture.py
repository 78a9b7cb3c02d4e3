"""capture: one data set (= one partition) loaded and validated from the data root."""

import dagster as dg

from assets_defs.config import check_run_config
from assets_defs.partitions import HASH_KEY, dataset_fingerprint, datasets
from motion.data.capture import Dataset, duplicate_recordings
from motion.models.datasets import load_dataset
from resources.mlflow_tracking import MLflowTracking, MLflowUnreachable
from resources.paths import data_root


@dg.asset(partitions_def=datasets, group_name="stages")
def capture(context: dg.AssetExecutionContext, mlflow: MLflowTracking) -> Dataset:
    """The recordings of data set ``<data root>/<partition>/`` in the capture format.

    As the first step of a run it also validates the whole run's config (see
    :func:`assets_defs.config.check_run_config`), so a bad setting fails before any work, and
    checks that the MLflow store answers (a dead server fails the run here, in seconds, not
    each MLflow step after minutes of work).
    """
    try:
        mlflow.check_reachable()
    except MLflowUnreachable as error:
        raise dg.Failure(str(error)) from None
    # the assets of this run's job (the wiring layer above is not imported here)
    assets = context.job_def.asset_layer.asset_graph.assets_defs
    check_run_config(context.run.run_config, list(assets))
    folder = data_root() / context.partition_key
    # hashed before loading: if the files change while we read them, the next tick re-runs
    content_hash = dataset_fingerprint(folder) if folder.is_dir() else ""
    dataset = load_dataset(folder)
    frames = [r.n_frames for r in dataset.recordings]
    duplicates = duplicate_recordings(dataset)
    if duplicates:
        context.log.warning(
            f"{sum(len(g) - 1 for g in duplicates)} recording(s) repeat another one exactly: "
            f"{duplicates[:10]}; their segments tie AP's exemplar choice (docs/usage.md, "
            "Messy recordings)"
        )
    context.add_output_metadata(
        {
            "path": dg.MetadataValue.path(str(dataset.path)),
            "recordings": len(dataset.recordings),
            "channels": ", ".join(dataset.channels),
            "frames_min": min(frames),
            "frames_max": max(frames),
            "labelled": dataset.has_labels,
            "presegmented": dataset.presegmented,
            "defaults": dg.MetadataValue.json(dataset.defaults),
            "duplicate_recordings": dg.MetadataValue.json(duplicates),
            HASH_KEY: content_hash,
        }
    )
    return dataset
