"""A folder of CSV files (one recording per file) into a capture-format data set.

Each ``<name>.csv`` becomes recording ``<name>``: a header row of channel names, one row per
frame. The time of the frames comes from a time column (``--time-column``, seconds; renamed to
``t``) or from ``--fps``. Other delimiters than ``,`` are accepted with ``--delimiter``. An
optional labels file (``--labels``, default ``<folder>/labels.csv`` when it exists) in the
capture format's ``recording_id,label`` or ``recording_id,start,end,label`` form is copied.

Every file is read and checked before anything is written, so a bad file leaves no
half-written data set; errors name the file, the line and the problem.

    python -m motion.importers.csv_folder OUT_FOLDER IN_FOLDER [--fps 100] [--time-column time]
        [--delimiter ';'] [--labels labels.csv] [--presegmented] [--units m]
"""

from __future__ import annotations

import argparse
import sys
from pathlib import Path

from motion.data.capture import (
    MAX_FPS,
    CaptureError,
    Recording,
    is_frame_rate,
    read_recording_csv,
)
from motion.importers import run_import, write_imported

LABELS_FILE = "labels.csv"


def read_csv_folder(
    folder: Path,
    *,
    fps: float | None = None,
    time_column: str = "t",
    delimiter: str = ",",
) -> list[Recording]:
    """The recordings of every ``*.csv`` in ``folder`` except ``labels.csv``, sorted by name.

    All recordings must have the same channels.
    """
    folder = Path(folder)
    if not folder.is_dir():
        raise CaptureError(f"{folder}: not a folder")
    files = sorted(p for p in folder.glob("*.csv") if p.name != LABELS_FILE)
    if not files:
        raise CaptureError(f"{folder}: no .csv recordings found")
    recordings = [
        read_recording_csv(path, fps, delimiter=delimiter, time_column=time_column)
        for path in files
    ]
    first = recordings[0]
    for path, recording in zip(files, recordings, strict=True):
        if recording.channels != first.channels:
            raise CaptureError(
                f"{path}:1: channels {list(recording.channels)} differ from "
                f"{list(first.channels)} in {files[0].name}"
            )
    return recordings


def import_csv_folder(
    folder: Path,
    out: Path,
    *,
    fps: float | None = None,
    time_column: str = "t",
    delimiter: str = ",",
    labels: Path | None = None,
    presegmented: bool = False,
    units: str | None = None,
) -> int:
    """Write the CSV recordings of ``folder`` as data set ``out``; returns the count."""
    if fps is not None and not is_frame_rate(fps):
        raise CaptureError(
            f"--fps {fps:g}: must be a number of frames per second in (0, {MAX_FPS:g}]"
        )
    folder = Path(folder)
    recordings = read_csv_folder(folder, fps=fps, time_column=time_column, delimiter=delimiter)
    labels_path = Path(labels) if labels else folder / LABELS_FILE
    if labels and not labels_path.exists():
        raise CaptureError(f"{labels_path}: labels file does not exist")
    settings = f'description = "imported from {folder.name}/*.csv"\n'
    settings += f'source = "{folder} (python -m motion.importers.csv_folder)"\n'
    if units:
        settings += f'units = "{units}"\n'
    settings += f"presegmented = {'true' if presegmented else 'false'}\n"
    sources = [folder / f"{r.recording_id}.csv" for r in recordings]
    labels_found = labels_path if labels_path.exists() else None
    write_imported(out, recordings, settings, sources=sources, labels=labels_found)
    return len(recordings)


def main(argv: list[str] | None = None) -> int:
    parser = argparse.ArgumentParser(description="Import a folder of CSV recordings.")
    parser.add_argument("out", type=Path, help="data-set folder to write, e.g. data/mine")
    parser.add_argument("folder", type=Path, help="folder of <recording>.csv files")
    parser.add_argument("--fps", type=float, help="frame rate when there is no time column")
    parser.add_argument("--time-column", default="t", help="time column, seconds (default t)")
    parser.add_argument("--delimiter", default=",", help="cell separator (default ',')")
    parser.add_argument("--labels", type=Path, help="labels CSV (default <folder>/labels.csv)")
    parser.add_argument("--presegmented", action="store_true", help="each recording is one motion")
    parser.add_argument("--units", help="units of the channels, e.g. m or deg")
    args = parser.parse_args(argv)
    delimiter = "\t" if args.delimiter in ("\\t", "tab") else args.delimiter
    return run_import(
        lambda: import_csv_folder(
            args.folder,
            args.out,
            fps=args.fps,
            time_column=args.time_column,
            delimiter=delimiter,
            labels=args.labels,
            presegmented=args.presegmented,
            units=args.units,
        ),
        args.out,
    )


if __name__ == "__main__":
    sys.exit(main())
