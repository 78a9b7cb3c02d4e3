"""capture: one data set (= one partition) loaded and validated from the data root."""

import dagster as dg

from motion.capture import Dataset, load_dataset
from pipelines.partitions import datasets
from pipelines.settings import data_root


@dg.asset(partitions_def=datasets, group_name="stages")
def capture(context: dg.AssetExecutionContext) -> Dataset:
    """The recordings of data set ``<data root>/<partition>/`` in the capture format."""
    dataset = load_dataset(data_root() / context.partition_key)
    frames = [r.n_frames for r in dataset.recordings]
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
        }
    )
    return dataset
