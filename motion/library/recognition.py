"""Recognition with an exemplar library: each segment of new recordings to its nearest
exemplar, with the novelty rule and the exemplar HMMs' likelihoods (see :mod:`motion.library`)."""

from __future__ import annotations

from collections.abc import Callable, Sequence
from dataclasses import replace

import numpy as np
import pandas as pd
from threadpoolctl import threadpool_limits

from motion.capture import MAX_ABS_VALUE, Recording, excerpt, names
from motion.hmm import log_likelihoods
from motion.library.types import (
    LibraryError,
    MotionLibrary,
)
from motion.models import MODEL_BY_ID
from motion.segmentation import Segment, segment_recording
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
            presegmented = library.settings.segmentation is None
            settings = library.settings.segmentation or SegmentationSettings()
            segments = segment_recording(recording, settings, presegmented)
            for done, segment in enumerate(segments, start=1):
                rows.append(recognize_segment(library, segment))
                if progress is not None:
                    progress(done, len(segments))
    columns = list(RECOGNITION_COLUMNS) + [f"log_likelihood_{e.cluster}" for e in library.entries]
    return pd.DataFrame(rows, columns=columns)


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
