"""Splitting recordings into motion segments at switches between rest and movement.

A frame is *moving* when, for any channel, the displacement across a short centred window
exceeds ``threshold`` (in the channel's units). Runs of moving frames, padded by ``pad`` frames on
both sides (the slow start and end of a human motion lie below the threshold), become segments;
runs shorter than ``min_length`` frames are dropped as tracking jitter.
"""

from __future__ import annotations

from dataclasses import dataclass, replace

import numpy as np

from motion.data.capture import Dataset, Recording
from motion.settings import SegmentationSettings


def settings_for(dataset: Dataset, **given) -> SegmentationSettings:
    """A data set's segmentation settings: each field from ``given`` when not None, else the
    data set's ``[defaults]`` (``dataset.toml``), else the library default."""
    return SegmentationSettings.resolve(dataset.defaults, **given)


@dataclass(frozen=True)
class Segment:
    """One motion: frames ``start:stop`` of recording ``recording_id``.

    Shapes: ``times`` (T,) in seconds from the recording's start, ``values`` (T, C).
    ``label`` is the ground truth when the data set has labels (evaluation only), else None.
    """

    segment_id: str
    recording_id: str
    start: int
    stop: int
    times: np.ndarray
    values: np.ndarray
    label: str | None = None

    @property
    def n_frames(self) -> int:
        return self.stop - self.start

    @property
    def duration(self) -> float:
        return float(self.times[-1] - self.times[0])


@dataclass(frozen=True)
class Segmentation:
    """The segments of a data set with the settings that produced them (None: pre-segmented).

    Behaves as a sequence of :class:`Segment`.
    """

    segments: tuple[Segment, ...]
    settings: SegmentationSettings | None

    def __len__(self) -> int:
        return len(self.segments)

    def __iter__(self):
        return iter(self.segments)

    def __getitem__(self, index: int) -> Segment:
        return self.segments[index]

    @property
    def true_labels(self) -> np.ndarray | None:
        """The segments' ground-truth labels (n,), or None unless every segment has one."""
        return true_labels(self.segments)

    def fit_settings(self) -> dict:
        """The settings that shaped every model and clustering downstream (for logging)."""
        if self.settings is None:
            return {"presegmented": True}
        return {"presegmented": False, **self.settings.params()}


def true_labels(segments) -> np.ndarray | None:
    """The ground-truth labels (n,) of ``segments``, or None unless every segment has one."""
    labels = [segment.label for segment in segments]
    return None if any(label is None for label in labels) else np.asarray(labels)


def moving_intervals(values: np.ndarray, settings: SegmentationSettings) -> list[tuple[int, int]]:
    """Frame intervals ``[(start, stop), ...]`` (stop exclusive) where ``values`` (T, C) moves."""
    n_frames = values.shape[0]
    half = max(settings.window // 2, 1)
    ahead = values[np.minimum(np.arange(n_frames) + half, n_frames - 1)]
    behind = values[np.maximum(np.arange(n_frames) - half, 0)]
    moving = np.any(np.abs(ahead - behind) > settings.threshold, axis=1)

    intervals = []
    edges = np.diff(np.concatenate([[0], moving.astype(np.int8), [0]]))
    starts, stops = np.flatnonzero(edges == 1), np.flatnonzero(edges == -1)
    for start, stop in zip(starts, stops, strict=True):
        start, stop = max(start - settings.pad, 0), min(stop + settings.pad, n_frames)
        if intervals and start <= intervals[-1][1]:  # padding made two runs touch: merge them
            start = intervals[-1][0]
            intervals.pop()
        intervals.append((int(start), int(stop)))
    return [(a, b) for a, b in intervals if b - a >= settings.min_length]


def segment_recording(
    recording: Recording, settings: SegmentationSettings, presegmented: bool = False
) -> list[Segment]:
    """Segments of one recording; a pre-segmented recording is one segment as it is."""
    if presegmented:
        intervals = [(0, recording.n_frames)]
    else:
        intervals = moving_intervals(recording.values, settings)
    segments = []
    for number, (start, stop) in enumerate(intervals):
        segment_id = (
            recording.recording_id if presegmented else f"{recording.recording_id}#{number}"
        )
        segments.append(
            Segment(
                segment_id=segment_id,
                recording_id=recording.recording_id,
                start=start,
                stop=stop,
                times=recording.times[start:stop].copy(),
                values=recording.values[start:stop].copy(),
            )
        )
    return segments


def segment_dataset(dataset: Dataset, settings: SegmentationSettings) -> list[Segment]:
    """All segments of a data set in recording order, labelled from ``labels.csv`` if present.

    A segment of a recording with a whole-recording label gets that label; with interval labels,
    it gets the label of the interval it overlaps most (None if it overlaps none).
    """
    by_recording: dict[str, list] = {}  # one pass over the labels, not one per segment
    for interval in dataset.labels:
        by_recording.setdefault(interval.recording_id, []).append(interval)
    segments = []
    for recording in dataset.recordings:
        intervals = by_recording.get(recording.recording_id, [])
        for segment in segment_recording(recording, settings, dataset.presegmented):
            label = _label_for(segment, intervals)
            segments.append(replace(segment, label=label))
    return segments


def _label_for(segment: Segment, intervals) -> str | None:
    """The label of ``segment`` among its recording's label ``intervals`` (in file order)."""
    best_label, best_overlap = None, 0.0
    t0, t1 = float(segment.times[0]), float(segment.times[-1])
    for interval in intervals:
        if interval.start is None:
            return interval.label
        overlap = min(t1, interval.end) - max(t0, interval.start)
        if overlap > best_overlap:
            best_label, best_overlap = interval.label, overlap
    return best_label
