"""segments: the recordings split at switches between rest and movement."""

import dagster as dg

from assets_defs.config import SegmentsConfig
from assets_defs.partitions import datasets
from motion.data.capture import Dataset
from motion.data.segmentation import Segmentation, segment_dataset
from motion.settings import SegmentationSettings


@dg.asset(partitions_def=datasets, group_name="stages")
def segments(
    context: dg.AssetExecutionContext, config: SegmentsConfig, capture: Dataset
) -> Segmentation:
    """One segment per motion (pre-segmented data sets: one per recording)."""
    settings = config.settings(SegmentationSettings, capture)
    found = segment_dataset(capture, settings)
    per_recording = {r.recording_id: 0 for r in capture.recordings}
    for segment in found:
        per_recording[segment.recording_id] += 1
    without = [rid for rid, count in per_recording.items() if count == 0]
    if without:
        context.log.warning(f"no motion found in {len(without)} recording(s): {without}")
    if len(found) < 2:
        raise ValueError(
            f"data set {capture.name!r}: {len(found)} segment(s) found with {settings}; "
            "clustering needs at least two (lower `threshold` or `min_length`?)"
        )
    context.add_output_metadata(
        {
            "segments": len(found),
            "recordings_without_motion": len(without),
            "frames_min": min(s.n_frames for s in found),
            "frames_max": max(s.n_frames for s in found),
            "settings": dg.MetadataValue.json(settings.__dict__),
        }
    )
    return Segmentation(tuple(found), None if capture.presegmented else settings)
