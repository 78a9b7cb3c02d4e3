"""Recognition with an exemplar library: each segment of new recordings to its nearest
exemplar, with the novelty rule and the exemplar HMMs' likelihoods (see :mod:`motion.library`)."""

from __future__ import annotations

import warnings
from collections.abc import Callable, Sequence
from dataclasses import replace

import numpy as np
import pandas as pd
from threadpoolctl import threadpool_limits

from motion.data.capture import MAX_ABS_VALUE, Recording, excerpt, names
from motion.data.segmentation import Segment, segment_recording
from motion.library.types import (
    LibraryError,
    MotionLibrary,
)
from motion.models import MODEL_BY_ID
from motion.models.hmm.gaussian_hmm import log_likelihoods
from motion.settings import (
    SegmentationSettings,
)

RECOGNITION_COLUMNS = (
    "recording_id",
    "segment",
    "start_frame",
    "stop_frame",
    "cluster",
    "exemplar",
    "label",
    "distance",
    "threshold",
    "novel",
    "hmm_cluster",
)


def recognize(
    library: MotionLibrary,
    recordings: Sequence[Recording],
    progress: Callable[[int, int], None] | None = None,
) -> pd.DataFrame:
    """Recognise every segment of new recordings with a library.

    Parameters
    ----------
    library : MotionLibrary
        The exemplar library.
    recordings : sequence of Recording
        New recordings with the library's channels (in any order: they are reordered).
        Segmented and modelled as the library says.
    progress : callable, optional
        Called as ``progress(done, total)`` after each segment of a recording (for a progress
        bar on long inputs).

    Returns
    -------
    pandas.DataFrame
        One row per segment; columns ``RECOGNITION_COLUMNS``: ``cluster``/``exemplar`` the
        nearest exemplar by the library's distance, ``label`` that cluster's label if known,
        ``distance`` (the distance's units), ``threshold``, ``novel`` (distance > threshold),
        ``hmm_cluster`` the exemplar HMM under which the segment is most likely; then
        ``log_likelihood_<k>``: log P(segment | cluster k's exemplar HMM) per frame (nats). A
        recording in which the segmentation finds no motion gives no row.

    Raises
    ------
    LibraryError
        For a recording the library refuses (:func:`check_recording`).
    """
    rows = []
    # One segment's algebra is tiny (a 10 x 10 solve, K small forward passes): BLAS threads
    # only wait for each other, and on a busy 2-core machine that made one LASA recording
    # take 25-30 ms instead of 8 (measured).
    with threadpool_limits(limits=1, user_api="blas"):
        for recording in recordings:
            recording = in_library_order(library, recording)
            check_recording(library, recording)
            original_times = recording.times
            recording = at_library_rate(library, recording)
            presegmented = library.settings.segmentation is None
            settings = library.settings.segmentation or SegmentationSettings()
            segments = segment_recording(recording, settings, presegmented)
            for done, segment in enumerate(segments, start=1):
                row = recognize_segment(library, segment)
                if recording.times is not original_times:  # frames of the recording as given
                    row["start_frame"], row["stop_frame"] = original_frames(
                        original_times, recording.times, segment.start, segment.stop
                    )
                rows.append(row)
                if progress is not None:
                    progress(done, len(segments))
    columns = list(RECOGNITION_COLUMNS) + [f"log_likelihood_{e.cluster}" for e in library.entries]
    return pd.DataFrame(rows, columns=columns)


# A recording whose frame rate differs from the library's data by more than this share is
# resampled to the library's rate: the segmentation's window and lengths, the DMP's time step
# and the HMMs' per-frame likelihoods are all in the library's frames.
FPS_TOLERANCE = 0.01


class RecognitionWarning(UserWarning):
    """Something recognition changed in a recording to treat it (e.g. its frame rate)."""


def at_library_rate(library: MotionLibrary, recording: Recording) -> Recording:
    """A recording at the library's frame rate.

    Parameters
    ----------
    library : MotionLibrary
        The exemplar library (its ``settings.fps``, the training data's frame rate).
    recording : Recording
        A recording of T frames, times in seconds.

    Returns
    -------
    Recording
        ``recording`` itself when its rate (frames over its duration) is within FPS_TOLERANCE
        of the library's (or the library has none); else linearly resampled to the library's
        rate, with a RecognitionWarning naming both rates.

    Raises
    ------
    LibraryError
        When the recording is too short to hold two frames at the library's rate.
    """
    fps = library.settings.fps
    duration = float(recording.times[-1] - recording.times[0])
    if fps is None or duration <= 0:
        return recording
    rate = (recording.n_frames - 1) / duration
    if abs(rate / fps - 1) <= FPS_TOLERANCE:
        return recording
    count = int(np.floor(duration * fps + 1e-9)) + 1
    if count < 2:
        raise LibraryError(
            f"recording {recording.recording_id}: {duration:g} s at {rate:.4g} fps is less than "
            f"one frame step of the library's {fps:g} fps"
        )
    times = recording.times[0] + np.arange(count) / fps
    values = np.column_stack(
        [np.interp(times, recording.times, column) for column in recording.values.T]
    )
    warnings.warn(
        f"recording {recording.recording_id}: {rate:.4g} fps, the library's data were "
        f"{fps:g} fps: resampled to {fps:g} fps ({recording.n_frames} -> {count} frames)",
        RecognitionWarning,
        stacklevel=3,
    )
    return replace(recording, times=times, values=values)


def original_frames(original_times, times, start: int, stop: int) -> tuple[int, int]:
    """Frames ``start:stop`` of a resampled recording (``times``) as frames of the recording
    as given (``original_times``): the nearest frames at or after their times."""
    first = int(np.searchsorted(original_times, times[start] - 1e-9))
    last = int(np.searchsorted(original_times, times[stop - 1] - 1e-9))
    return first, min(last + 1, len(original_times))


def unable_to_recognise(library: MotionLibrary) -> str | None:
    """Why a library can recognise nothing.

    Parameters
    ----------
    library : MotionLibrary
        The exemplar library.

    Returns
    -------
    str or None
        One line saying why, for a stored transform without a direction of variance (a
        rocket library of identical training segments, whose every input would match); None
        when the library can recognise.
    """
    for model, transform in library.settings.transforms.items():
        if not getattr(transform, "has_variance", True):
            return (
                f"this {model} library cannot recognise: its training segments were identical, "
                "so its features have no direction of variance and every input would match; "
                "build it from segments that differ"
            )
    return None


def recognize_segment(library: MotionLibrary, segment: Segment) -> dict:
    """The row of :func:`recognize` for one segment.

    Parameters
    ----------
    library : MotionLibrary
        The exemplar library.
    segment : Segment
        A segment of at least 3 frames, channels in the library's order.

    Returns
    -------
    dict
        The row's values by column (see :func:`recognize`).
    """
    settings = library.settings
    if segment.n_frames < 3:
        raise LibraryError(
            f"recording {segment.recording_id}: segment of {segment.n_frames} frame(s); "
            "a motion model needs at least 3"
        )
    if (unable := unable_to_recognise(library)) is not None:
        raise LibraryError(unable)
    exemplar_hmms = [e.hmm for e in library.entries]
    sequence = settings.standardiser(segment.values)[None]
    per_frame = log_likelihoods(exemplar_hmms, sequence)[0] / segment.n_frames
    distances = MODEL_BY_ID[settings.model].recognition.distances(library, segment, {})
    nearest = int(np.argmin(distances))
    entry = library.entries[nearest]
    row = {
        "recording_id": segment.recording_id,
        "segment": segment.segment_id,
        "start_frame": segment.start,
        "stop_frame": segment.stop,
        "cluster": entry.cluster,
        "exemplar": entry.exemplar,
        "label": entry.label,
        "distance": float(distances[nearest]),
        "threshold": entry.threshold,
        "novel": bool(distances[nearest] > entry.threshold),
        "hmm_cluster": library.entries[int(np.argmax(per_frame))].cluster,
    }
    row.update(
        {
            f"log_likelihood_{e.cluster}": float(v)
            for e, v in zip(library.entries, per_frame, strict=True)
        }
    )
    return row


def in_library_order(library: MotionLibrary, recording: Recording) -> Recording:
    """A recording with its channels in the library's order.

    Parameters
    ----------
    library : MotionLibrary
        The exemplar library.
    recording : Recording
        A recording whose channels are the library's, in any order.

    Returns
    -------
    Recording
        The same recording, channels (and value columns) reordered.

    Raises
    ------
    LibraryError
        Naming the missing and extra channels when the names differ.
    """
    have, want = tuple(recording.channels), tuple(library.channels)
    if have == want:
        return recording
    if sorted(have) != sorted(want) or len(set(have)) != len(have):
        missing = [c for c in want if c not in have]
        extra = [c for c in have if c not in want]
        raise LibraryError(
            f"recording {recording.recording_id}: channels {names(have)} are not the library's "
            f"{names(want)} (missing {names(missing)}, extra {names(extra)})"
        )
    order = [have.index(c) for c in want]
    return replace(recording, channels=want, values=recording.values[:, order])


def check_recording(library: MotionLibrary, recording: Recording) -> None:
    """Refuse a recording the library cannot treat, as a recording file is refused.

    Parameters
    ----------
    library : MotionLibrary
        The exemplar library.
    recording : Recording
        A recording whose channels are in the library's order (:func:`in_library_order`).

    Raises
    ------
    LibraryError
        Other channels, non-finite values, one frame, or values above ``MAX_ABS_VALUE`` in
        magnitude; the message names the recording and the frame.
    """
    if tuple(recording.channels) != tuple(library.channels):
        raise LibraryError(
            f"recording {recording.recording_id}: channels {names(recording.channels)} differ "
            f"from the library's {names(library.channels)}"
        )
    if not np.all(np.isfinite(recording.values)):
        frame = int(np.flatnonzero(~np.all(np.isfinite(recording.values), axis=1))[0])
        raise LibraryError(f"recording {recording.recording_id}: frame {frame} is not finite")
    # what read_recording_csv refuses in a file, refused the same way in a frame table
    if recording.n_frames < 2:
        raise LibraryError(
            f"recording {recording.recording_id}: only one frame; a motion needs at least two"
        )
    if np.any(np.abs(recording.values) > MAX_ABS_VALUE):
        frame = int(np.flatnonzero(np.any(np.abs(recording.values) > MAX_ABS_VALUE, axis=1))[0])
        raise LibraryError(
            f"recording {recording.recording_id}: frame {frame} holds a value above "
            f"{MAX_ABS_VALUE:g} in magnitude: the models' distances would overflow; record it "
            "in other units"
        )


def recordings_from_frames(frames: pd.DataFrame, channels: Sequence[str]) -> list[Recording]:
    """Recordings from a frame table (the served model's input).

    Parameters
    ----------
    frames : pandas.DataFrame
        One row per frame: ``t`` (seconds), the library's ``channels`` as columns and optionally
        ``recording_id`` (several recordings in one table).
    channels : sequence of str
        The library's channels.

    Returns
    -------
    list of Recording
        One per ``recording_id`` (one when the column is absent), in order of appearance.

    Raises
    ------
    LibraryError
        A missing column, a value that is not a number, or times that do not increase.
    """
    missing = [c for c in ("t", *channels) if c not in frames.columns]
    if missing:
        raise LibraryError(
            f"the frame table lacks column(s) {names(missing)}; it needs 't' (seconds) and the "
            f"library's channels {names(channels)} (and optionally 'recording_id')"
        )
    if "recording_id" in frames and frames["recording_id"].isna().any():
        rows = np.flatnonzero(frames["recording_id"].isna().to_numpy())
        raise LibraryError(
            f"{len(rows):,} frame(s) have no recording_id (null), the first at row {rows[0]}: "
            "give every frame its recording's id, or leave the column out for one recording"
        )
    groups = (
        frames.groupby("recording_id", sort=False)
        if "recording_id" in frames
        else [("recording", frames)]
    )
    recordings = []
    for recording_id, table in groups:
        try:
            values = table[list(channels)].to_numpy(dtype=float)
            times = table["t"].to_numpy(dtype=float)
        except (TypeError, ValueError):
            raise LibraryError(
                f"recording {excerpt(recording_id)}: a value of 't' or of a channel is not a number"
            ) from None
        if not np.all(np.diff(times) > 0):
            raise LibraryError(f"recording {recording_id}: times 't' must increase frame by frame")
        recordings.append(Recording(str(recording_id), tuple(channels), times, values))
    return recordings
