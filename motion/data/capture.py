"""The capture format: loading and validating motion data sets (writing them:
:mod:`motion.data.writing`).

A data set is a folder ``<root>/<name>/`` holding

- ``recordings/<recording_id>.csv``: a header row of channel names, then one row per frame.
  An optional ``t`` column gives the time of each frame in seconds; without it the frame rate
  comes from ``fps`` in ``dataset.toml``.
- ``labels.csv`` (optional, for evaluation only): ``recording_id,label`` or, for recordings that
  hold several motions, ``recording_id,start,end,label`` with start/end in seconds.
- ``dataset.toml`` (optional): ``fps``, ``units``, ``presegmented`` and a ``[defaults]`` table of
  parameters for this data set (``preference``, ``n_basis``, ``threshold``, ...).

Every problem is raised as :class:`CaptureError` whose message names the file, the line (or
setting) and what is wrong.
"""

from __future__ import annotations

import csv
import hashlib
import io
import math
import re
from dataclasses import dataclass, field
from pathlib import Path

import numpy as np

from motion.settings import lookup_default

TIME_COLUMN = "t"
# Bounds that keep every later step finite: DMP fitting differentiates (values / time step), and
# distances square sums of weights. No motion recording comes near them.
MAX_FPS = 100_000.0  # frames per second; also 1 / the smallest time step between frames
MAX_ABS_VALUE = 1e12  # channel values in the data's own units


def is_frame_rate(value) -> bool:
    """Whether ``value`` is a usable frame rate: a number (not a boolean) in (0, MAX_FPS]."""
    return not isinstance(value, bool) and isinstance(value, int | float) and 0 < value <= MAX_FPS


class CaptureError(ValueError):
    """A data set does not follow the capture format; the message says where and why."""


@dataclass(frozen=True)
class Recording:
    """One recording: ``values[k, c]`` is channel ``channels[c]`` at ``times[k]`` seconds.

    Shapes: ``times`` (T,), ``values`` (T, C).
    """

    recording_id: str
    channels: tuple[str, ...]
    times: np.ndarray
    values: np.ndarray

    @property
    def n_frames(self) -> int:
        return int(self.values.shape[0])


@dataclass(frozen=True)
class LabelledInterval:
    """A ground-truth label for a recording, or for the time span [start, end] seconds of it."""

    recording_id: str
    label: str
    start: float | None = None
    end: float | None = None


@dataclass(frozen=True)
class Dataset:
    """A loaded, validated data set. ``recordings`` are sorted by id."""

    name: str
    path: Path
    recordings: tuple[Recording, ...]
    labels: tuple[LabelledInterval, ...] = ()
    fps: float | None = None
    units: str | None = None
    presegmented: bool = False
    defaults: dict = field(default_factory=dict)
    description: str = ""

    @property
    def channels(self) -> tuple[str, ...]:
        return self.recordings[0].channels

    @property
    def has_labels(self) -> bool:
        return len(self.labels) > 0

    def default(self, key: str, fallback=None, model: str | None = None):
        """The data set's default for ``key`` from ``dataset.toml``: the ``[defaults.<model>]``
        table first, then ``[defaults]``, else ``fallback``."""
        return lookup_default(self.defaults, key, fallback, model)

    def recording(self, recording_id: str) -> Recording:
        for recording in self.recordings:
            if recording.recording_id == recording_id:
                return recording
        raise KeyError(recording_id)


# A data set's name is its folder's name and its partition key, and it goes into MLflow tags,
# file names and URLs: letters, digits, '_', '-' and '.', starting with a letter or a digit.
DATASET_NAME = re.compile(r"[A-Za-z0-9][A-Za-z0-9_.-]{0,99}")
DATASET_NAME_RULE = "up to 100 letters, digits, '_', '-' or '.', starting with a letter or a digit"


def dataset_name_problem(name: str) -> str | None:
    """Why ``name`` cannot be a data set's name, or None when it can."""
    if DATASET_NAME.fullmatch(name):
        return None
    return f"{name!r} is not a valid data set name ({DATASET_NAME_RULE}): rename the folder"


def is_dataset_folder(path: Path) -> bool:
    """True when ``path`` looks like a capture-format data set (has ``recordings/*.csv``)."""
    recordings = Path(path) / "recordings"
    return recordings.is_dir() and any(recordings.glob("*.csv"))


def list_datasets(root: Path) -> list[str]:
    """Names of the data-set folders directly under ``root``, sorted."""
    root = Path(root)
    if not root.is_dir():
        return []
    return sorted(p.name for p in root.iterdir() if p.is_dir() and is_dataset_folder(p))


def check_inside(file: Path, folder: Path) -> None:
    """CaptureError when ``file`` (a symbolic link, or a path with ``..``) resolves outside the
    data set ``folder``: a data set reads only its own files, and nothing of another file
    reaches a message or a log. A file that does not exist passes (it is optional or reported
    where it is read)."""
    if not (file.exists() or file.is_symlink()):
        return
    if not file.resolve().is_relative_to(Path(folder).resolve()):
        raise CaptureError(
            f"{file}: resolves outside the data set folder {folder} (a symbolic link?); a data "
            "set reads only files inside its folder: copy the file in instead"
        )


def excerpt(text: str, at_most: int = 80) -> str:
    """``text`` as a quoted excerpt of at most ``at_most`` characters, for error messages
    (a bad cell or header of a huge line is not copied whole into a log)."""
    text = str(text)
    if len(text) <= at_most:
        return repr(text)
    return repr(text[:at_most]) + f"... ({len(text):,} characters)"


def names(items, at_most: int = 12) -> str:
    """A list of (channel) names for a message: all of them up to ``at_most``, else the first
    ones and how many more (a recording of 10,000 channels must not make a 100 kB line)."""
    items = list(items)
    if len(items) <= at_most:
        return str(items)
    return str(items[:at_most])[:-1] + f", ... and {len(items) - at_most:,} more]"


def read_recording_csv(
    csv_path: Path,
    fps: float | None,
    *,
    delimiter: str = ",",
    time_column: str = TIME_COLUMN,
) -> Recording:
    """One recording from a CSV file: a header of channel names, one row per frame.

    Parameters
    ----------
    csv_path : pathlib.Path
        The file; its stem is the recording id.
    fps : float or None
        Frames per second, for a file without a ``time_column``.
    delimiter : str, default ","
        The capture format's; importers pass others.
    time_column : str, default "t"
        The column of frame times (seconds), when present.

    Returns
    -------
    Recording
        Times (T,) in seconds and values (T, C) in the data's units.

    Raises
    ------
    CaptureError
        Naming the file, the line and what is wrong (quoting at most a bounded excerpt).
    """
    csv_path = Path(csv_path)
    rows = list(csv.reader(io.StringIO(read_text(csv_path), newline=""), delimiter=delimiter))
    if not rows:
        raise CaptureError(f"{csv_path}: file is empty (expected a header row of channel names)")
    header = _checked_header(csv_path, rows[0], delimiter)
    values = _frame_values(csv_path, header, rows[1:], delimiter)
    channels, times, values = _split_times(csv_path, header, values, fps, time_column)
    return Recording(csv_path.stem, channels, times, values)


def _checked_header(csv_path: Path, first_row: list[str], delimiter: str) -> list[str]:
    """The channel names of a recording's header row; CaptureError naming what is wrong."""
    header = [name.strip() for name in first_row]
    if len(header) == 1:
        other = next((d for d in (";", "\t", ",", "|") if d != delimiter and d in header[0]), None)
        if other is not None:
            raise CaptureError(
                f"{csv_path}:1: header {excerpt(header[0])} is one column; the file looks "
                f"{other!r}-separated, expected {delimiter!r}"
            )
    if any(name == "" for name in header):
        raise CaptureError(
            f"{csv_path}:1: header has an empty column name: {excerpt(','.join(first_row))}"
        )
    if all(is_number(name) for name in header):
        raise CaptureError(f"{csv_path}:1: missing header row (first row is all numbers)")
    if len(set(header)) != len(header):
        twice = sorted({name for name in header if header.count(name) > 1})
        raise CaptureError(
            f"{csv_path}:1: duplicate column names in the header: {excerpt(', '.join(twice))}"
        )
    return header


def _frame_values(csv_path: Path, header: list[str], data_rows, delimiter: str) -> np.ndarray:
    """The frames (T, len(header)) as numbers; CaptureError naming the line and the column."""
    if not data_rows:
        raise CaptureError(f"{csv_path}: header only, no frames")
    values = np.empty((len(data_rows), len(header)))
    for index, row in enumerate(data_rows):
        line = index + 2
        if len(row) != len(header):
            raise CaptureError(
                f"{csv_path}:{line}: {len(row)} cells, but the header has {len(header)} columns"
            )
        for column, cell in enumerate(row):
            try:
                number = float(cell)
            except ValueError:
                others = {";", "\t", ",", "|"} - {delimiter}
                hint = f" (cells are separated by {delimiter!r})" if set(cell) & others else ""
                raise CaptureError(
                    f"{csv_path}:{line}: column {excerpt(header[column])} holds "
                    f"{excerpt(cell)}, not a number{hint}"
                ) from None
            if not math.isfinite(number):
                raise CaptureError(
                    f"{csv_path}:{line}: column {excerpt(header[column])} is {excerpt(cell)} "
                    "(NaN/Inf not allowed)"
                )
            if abs(number) > MAX_ABS_VALUE:
                raise CaptureError(
                    f"{csv_path}:{line}: column {excerpt(header[column])} is "
                    f"{excerpt(cell)}, above {MAX_ABS_VALUE:g} in magnitude: the models' "
                    "distances would overflow; "
                    "record it in other units"
                )
            values[index, column] = number

    return values


def _split_times(csv_path: Path, header, values, fps, time_column):
    """(channels, times (T,) in seconds, values (T, C)): the time column taken out, or times
    from ``fps``; CaptureError when the times cannot be right."""
    if time_column in header:
        time_index = header.index(time_column)
        times = values[:, time_index].copy()
        values = np.delete(values, time_index, axis=1)
        channels = tuple(name for name in header if name != time_column)
        steps = np.diff(times)
        if np.any(steps <= 0):
            bad = int(np.argmax(steps <= 0))
            raise CaptureError(
                f"{csv_path}:{bad + 3}: time {times[bad + 1]} is not after the previous frame's "
                f"{times[bad]} (timestamps must strictly increase)"
            )
        if np.any(steps < 1.0 / MAX_FPS):
            bad = int(np.argmax(steps < 1.0 / MAX_FPS))
            raise CaptureError(
                f"{csv_path}:{bad + 3}: time {times[bad + 1]} is only {steps[bad]:.3g} s after "
                f"the previous frame's; steps under {1.0 / MAX_FPS:g} s (more than {MAX_FPS:g} "
                "frames per second) are not motion data: is the time column in seconds?"
            )
    else:
        if fps is None:
            raise CaptureError(
                f"{csv_path}: no '{time_column}' column and no fps given: "
                "cannot tell the time of the frames"
            )
        channels = tuple(header)
        times = np.arange(values.shape[0]) / fps
    if not channels:
        raise CaptureError(f"{csv_path}:1: no channel columns besides '{time_column}'")
    if values.shape[0] < 2:
        raise CaptureError(f"{csv_path}: only one frame; a motion needs at least two")
    return channels, times, values


def read_labels(labels_path: Path, recording_ids: set[str]) -> tuple[LabelledInterval, ...]:
    if not labels_path.exists():
        return ()
    return check_labels(labels_path, recording_ids)


def check_labels(labels_path: Path, recording_ids: set[str]) -> tuple[LabelledInterval, ...]:
    """The labels in ``labels_path``, checked against the known ``recording_ids``."""
    labels_path = Path(labels_path)
    rows = list(csv.reader(io.StringIO(read_text(labels_path), newline="")))
    if not rows:
        raise CaptureError(f"{labels_path}: file is empty (expected a header row)")
    header = [name.strip() for name in rows[0]]
    if header not in (["recording_id", "label"], ["recording_id", "start", "end", "label"]):
        raise CaptureError(
            f"{labels_path}:1: header must be 'recording_id,label' or "
            f"'recording_id,start,end,label', got {','.join(header)!r}"
        )
    labels = []
    first_line: dict[str, tuple[int, str]] = {}  # recording-level labels: line and label
    for index, row in enumerate(rows[1:]):
        line = index + 2
        if len(row) != len(header):
            raise CaptureError(f"{labels_path}:{line}: {len(row)} cells, expected {len(header)}")
        record = dict(zip(header, (cell.strip() for cell in row), strict=True))
        if record["recording_id"] not in recording_ids:
            raise CaptureError(
                f"{labels_path}:{line}: unknown recording {record['recording_id']!r} "
                "(no such file in recordings/)"
            )
        if record["label"] == "":
            raise CaptureError(f"{labels_path}:{line}: empty label")
        start = end = None
        if "start" in record:
            try:
                start, end = float(record["start"]), float(record["end"])
            except ValueError:
                raise CaptureError(f"{labels_path}:{line}: start/end must be seconds") from None
            if not end > start:
                raise CaptureError(f"{labels_path}:{line}: end {end} is not after start {start}")
        else:
            earlier = first_line.setdefault(record["recording_id"], (line, record["label"]))
            if earlier[1] != record["label"]:
                raise CaptureError(
                    f"{labels_path}:{line}: recording {record['recording_id']!r} is labelled "
                    f"{record['label']!r} here and {earlier[1]!r} on line {earlier[0]}; "
                    "a recording has one label (use start,end columns for several motions)"
                )
        labels.append(LabelledInterval(record["recording_id"], record["label"], start, end))
    return tuple(labels)


def duplicate_recordings(dataset: Dataset) -> list[list[str]]:
    """Groups (two or more ids each) of recordings with identical frame times and values.

    Identical recordings give identical segments and zero distances, which tie the exemplar
    choice; a data set exported twice or concatenated by accident shows up here.
    """
    groups: dict[bytes, list[str]] = {}
    for recording in dataset.recordings:
        key = hashlib.sha1(recording.times.tobytes() + recording.values.tobytes()).digest()
        groups.setdefault(key, []).append(recording.recording_id)
    return [ids for ids in groups.values() if len(ids) > 1]


def read_text(path: Path) -> str:
    """The text of ``path``, UTF-8 with or without a byte-order mark (as Excel saves it).

    Any other encoding is a :class:`CaptureError` naming the file and what it looks like.
    """
    data = Path(path).read_bytes()
    if data.startswith((b"\xff\xfe", b"\xfe\xff")):
        raise CaptureError(
            f"{path}: the file is UTF-16 text; save it as UTF-8 (e.g. 'CSV UTF-8' in Excel)"
        )
    try:
        return data.decode("utf-8-sig")
    except UnicodeDecodeError as error:
        line = data[: error.start].count(b"\n") + 1
        raise CaptureError(
            f"{path}:{line}: byte {data[error.start]:#04x} at offset {error.start} is not UTF-8 "
            "(the file looks Latin-1 or another legacy encoding); save it as UTF-8"
        ) from None


def is_number(text: str) -> bool:
    """Whether ``text`` parses as a float."""
    try:
        float(text)
    except ValueError:
        return False
    return True
