"""A motion library as an MLflow ``python_function`` model, without importing MLflow.

MLflow's ``loader_module`` protocol: the model's folder holds the library file (``data``) and a
copy of this ``motion`` package (``code``); ``mlflow.pyfunc.load_model`` imports this module
and calls :func:`_load_pyfunc` with the library file's path. So a registered library loads and
serves with nothing of the project installed but MLflow and the libraries ``motion`` needs
(numpy, scipy, pandas, hmmlearn, numba).

``predict`` takes a frame table, one row per frame: ``t`` (seconds), one column per library
channel and, for several recordings in one request, ``recording_id``; it returns
:func:`motion.library.recognize`'s table, one row per segment.
"""

from __future__ import annotations

import time
from contextvars import ContextVar
from pathlib import Path

import numpy as np
import pandas as pd

from motion.library import (
    LibraryError,
    MotionLibrary,
    load_library,
    recognize,
    recordings_from_frames,
)
from motion.settings import SERVE_MAX_FRAMES, limit_from_environment

# When the request being served arrived (time.monotonic()), set by a server that knows it
# (resources/library_server.py) and read by the predictor's deadline: the server's timeout
# runs from the request's arrival, not from the end of its parsing. Unset: from predict's start.
REQUEST_ARRIVED: ContextVar[float | None] = ContextVar("motion_request_arrived", default=None)


class RequestTooLarge(LibraryError):
    """A request above the served library's frame limit (HTTP 413 from the server)."""


class RequestTimedOut(LibraryError):
    """Recognition stopped at its deadline (HTTP 504 from the server), between two segments."""


def max_frames_setting() -> int:
    """The frame limit of a request: ``MOTION_SERVE_MAX_FRAMES`` or ``SERVE_MAX_FRAMES``."""
    try:
        return limit_from_environment("MOTION_SERVE_MAX_FRAMES", SERVE_MAX_FRAMES, "frames")
    except ValueError as error:
        raise LibraryError(str(error)) from None


class LibraryPredictor:
    """Recognition with one loaded library (the object MLflow's pyfunc wrapper calls).

    ``max_frames`` bounds the frames of one request (every recording in it together).
    """

    def __init__(self, library: MotionLibrary, max_frames: int = SERVE_MAX_FRAMES):
        self.library = library
        self.max_frames = max_frames

    def predict(
        self, model_input, params: dict | None = None, deadline: float | None = None
    ) -> pd.DataFrame:
        """The recognition table of the frame table ``model_input``; LibraryError (a 400 from
        the server) for what the CLI refuses too: too few frames, values out of range, no
        motion found in any recording. RequestTooLarge above ``max_frames`` frames;
        RequestTimedOut once ``time.monotonic()`` passes ``deadline`` (checked after each
        segment, so that no work goes on after a server's timeout).

        Every number of the table is finite or ``None`` (JSON ``null``: strict JSON parsers
        reject ``Infinity``): a ``threshold`` of ``None`` means the library learnt none (no
        cluster with two members), so that nothing is novel.
        """
        frames = pd.DataFrame(model_input)
        if len(frames) > self.max_frames:
            raise RequestTooLarge(
                f"the request holds {len(frames):,} frames, above the limit of "
                f"{self.max_frames:,} (MOTION_SERVE_MAX_FRAMES): send the recordings in "
                "several requests"
            )
        recordings = recordings_from_frames(frames, self.library.channels)

        finished = {"segments": 0, "recordings": 0}

        def stop_at_deadline(done: int, total: int) -> None:
            finished["segments"] += 1
            finished["recordings"] += done == total
            if deadline is not None and time.monotonic() > deadline:
                raise RequestTimedOut(
                    "recognition stopped at the server's timeout (MLFLOW_SCORING_SERVER_"
                    f"REQUEST_TIMEOUT) after {finished['segments']} segment(s), "
                    f"{finished['recordings']} of {len(recordings)} recording(s): send fewer "
                    "frames per request"
                )

        table = recognize(self.library, recordings, progress=stop_at_deadline)
        if table.empty:  # the CLI's "no motion found", as a refusal instead of an empty answer
            raise LibraryError(
                f"no motion found (no segment) in {len(recordings)} recording(s): every frame "
                "stays within the segmentation's threshold"
            )
        # JSON has no NaN or None-typed columns that a signature can name: unknown label = ""
        table["label"] = table["label"].fillna("").astype(str)
        return finite_or_none(table)


def finite_or_none(table: pd.DataFrame) -> pd.DataFrame:
    """``table`` with every infinite or NaN float as ``None`` (those columns become objects)."""
    table = table.copy()
    for column in table.columns:
        values = table[column]
        if values.dtype.kind == "f" and not np.all(np.isfinite(values)):
            table[column] = values.astype(object).where(np.isfinite(values), None)
    return table


def _load_pyfunc(data_path: str) -> LibraryPredictor:
    """MLflow's entry point: ``data_path`` is the library file logged with the model."""
    return LibraryPredictor(load_library(Path(data_path)), max_frames_setting())


def frame_table(recordings) -> pd.DataFrame:
    """The frame table ``predict`` takes, for ``recordings`` (e.g. an input example)."""
    tables = []
    for recording in recordings:
        table = pd.DataFrame(recording.values, columns=list(recording.channels))
        table.insert(0, "t", recording.times)
        table.insert(0, "recording_id", recording.recording_id)
        tables.append(table)
    return pd.concat(tables, ignore_index=True)
