"""Segmentation at rest/move switches."""

import numpy as np

from motion.data.capture import Dataset, LabelledInterval, Recording
from motion.data.segmentation import SegmentationSettings, moving_intervals, segment_dataset


def ramp_recording(moves, n_frames=200):
    """x rests, then ramps by 1 over each (start, stop) frame interval in ``moves``."""
    x = np.zeros(n_frames)
    for start, stop in moves:
        x[start:stop] += np.linspace(0, 1, stop - start)
        x[stop:] += 1
    return np.column_stack([x, np.zeros(n_frames)])


def test_two_moves_give_two_segments_around_them():
    values = ramp_recording([(30, 60), (120, 150)])
    settings = SegmentationSettings(threshold=0.05, window=4, min_length=5, pad=2)
    intervals = moving_intervals(values, settings)
    assert len(intervals) == 2
    for (start, stop), (true_start, true_stop) in zip(
        intervals, [(30, 60), (120, 150)], strict=True
    ):
        assert start <= true_start and stop >= true_stop
        assert true_start - start <= 2 + settings.window and stop - true_stop <= 2 + settings.window


def test_rest_and_short_blips_give_no_segment():
    settings = SegmentationSettings(threshold=0.05, window=4, min_length=10, pad=0)
    assert moving_intervals(np.zeros((100, 2)), settings) == []
    blip = ramp_recording([(50, 52)])  # 2 frames of motion: jitter
    assert moving_intervals(blip, settings) == []


def test_any_channel_moving_counts():
    values = ramp_recording([(30, 60)])[:, ::-1]  # the motion is in the second channel
    settings = SegmentationSettings(threshold=0.05, window=4, min_length=5, pad=0)
    assert len(moving_intervals(values, settings)) == 1


def test_presegmented_passes_through_and_interval_labels_apply():
    values = ramp_recording([(10, 20)], n_frames=40)
    recording = Recording("r", ("x", "y"), np.arange(40) / 10.0, values)
    dataset = Dataset("d", None, (recording,), (LabelledInterval("r", "A"),), presegmented=True)
    (segment,) = segment_dataset(dataset, SegmentationSettings())
    assert (segment.start, segment.stop, segment.label) == (0, 40, "A")

    two = ramp_recording([(30, 60), (120, 150)])
    recording = Recording("r", ("x", "y"), np.arange(200) / 10.0, two)
    labels = (LabelledInterval("r", "first", 2.5, 6.5), LabelledInterval("r", "second", 11.0, 16.0))
    dataset = Dataset("d", None, (recording,), labels)
    found = segment_dataset(dataset, SegmentationSettings(0.05, 4, 5, 2))
    assert [s.label for s in found] == ["first", "second"]


def test_labels_of_many_recordings_in_any_order_go_to_their_own_segments():
    """Whole-recording and interval labels of several recordings, interleaved in the file:
    each segment gets its own recording's (and not a label of the same times elsewhere)."""
    two = ramp_recording([(30, 60), (120, 150)])
    times = np.arange(200) / 10.0
    recordings = tuple(Recording(name, ("x", "y"), times, two) for name in ("a", "b", "c"))
    labels = (
        LabelledInterval("b", "b-second", 11.0, 16.0),
        LabelledInterval("c", "c-whole"),
        LabelledInterval("a", "a-first", 2.5, 6.5),
        LabelledInterval("b", "b-first", 2.5, 6.5),
        LabelledInterval("a", "a-second", 11.0, 16.0),
    )
    found = segment_dataset(
        Dataset("d", None, recordings, labels), SegmentationSettings(0.05, 4, 5, 2)
    )
    assert [(s.recording_id, s.label) for s in found] == [
        ("a", "a-first"),
        ("a", "a-second"),
        ("b", "b-first"),
        ("b", "b-second"),
        ("c", "c-whole"),
        ("c", "c-whole"),
    ]


def test_blocks_one_segment_per_recording_covering_the_move(blocks):
    d = blocks.defaults
    settings = SegmentationSettings(d["threshold"], d["window"], d["min_length"], d["pad"])
    found = segment_dataset(blocks, settings)
    assert len(found) == 24
    assert len({s.recording_id for s in found}) == 24
    for segment in found:
        recording = blocks.recording(segment.recording_id)
        # The segment holds the whole displacement in y (start and goal at rest).
        total = abs(recording.values[-1, 0] - recording.values[0, 0])
        inside = abs(segment.values[-1, 0] - segment.values[0, 0])
        assert inside > 0.97 * total
        assert segment.start > 0 and segment.stop < recording.n_frames  # rest cut off
