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

from pathlib import Path

import pandas as pd

from motion.library import (
    LibraryError,
    MotionLibrary,
    load_library,
    recognize,
    recordings_from_frames,
)


class LibraryPredictor:
    """Recognition with one loaded library (the object MLflow's pyfunc wrapper calls)."""

    def __init__(self, library: MotionLibrary):
        self.library = library

    def predict(self, model_input, params: dict | None = None) -> pd.DataFrame:
        """The recognition table of the frame table ``model_input``; LibraryError (a 400 from
        the server) for what the CLI refuses too: too few frames, values out of range, no
        motion found in any recording."""
        frames = pd.DataFrame(model_input)
        recordings = recordings_from_frames(frames, self.library.channels)
        table = recognize(self.library, recordings)
        if table.empty:  # the CLI's "no motion found", as a refusal instead of an empty answer
            raise LibraryError(
                f"no motion found (no segment) in {len(recordings)} recording(s): every frame "
                "stays within the segmentation's threshold"
            )
        # JSON has no NaN or None-typed columns that a signature can name: unknown label = ""
        table["label"] = table["label"].fillna("").astype(str)
        return table


def _load_pyfunc(data_path: str) -> LibraryPredictor:
    """MLflow's entry point: ``data_path`` is the library file logged with the model."""
    return LibraryPredictor(load_library(Path(data_path)))


def frame_table(recordings) -> pd.DataFrame:
    """The frame table ``predict`` takes, for ``recordings`` (e.g. an input example)."""
    tables = []
    for recording in recordings:
        table = pd.DataFrame(recording.values, columns=list(recording.channels))
        table.insert(0, "t", recording.times)
        table.insert(0, "recording_id", recording.recording_id)
        tables.append(table)
    return pd.concat(tables, ignore_index=True)
