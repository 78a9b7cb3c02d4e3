"""The ``motion`` command: recognise recordings with an exemplar library, generate motions
from it, show what it holds.

    motion recognize --library LIB --output out.csv REC.csv [REC.csv ...]
    motion generate  --library LIB --cluster K [--start y,z] [--goal y,z] [--duration S]
                     --output motion.csv
    motion show      --library LIB
    motion levels    DATASET --model rocket [--top 10]
    motion build     DATASET --model rocket (--clusters K | --preference P) --output LIB

``levels`` lists the numbers of groups (levels) the data set's preference sweep finds stable,
widest first (real motion often has several: families, gestures, variants); ``build`` makes the
library at the one you choose (DATASET a capture-format folder; the models are fitted again,
without Dagster).

LIB is a library file (``libraries/<dataset>-<model>.json``, written by the
``motion_library_<model>`` assets) or an MLflow model URI (``models:/motion-blocks-dmp/latest``,
``runs:/<id>/library``). URIs are resolved with MLflow against ``$MLFLOW_TRACKING_URI`` by the
installed ``motion`` command (``resources/motion_command.py``); this module reads files only.
Recordings are CSV files in the capture format (a header of channel names, optional ``t``
column in seconds, else ``--fps``).

``recognize`` exits with status 1 when no recording held a motion (a header-only table).
Problems (a recording with other channels than the library, NaN, too few frames, a file that
is no library or of another format version) end the command with exit status 2 and one line
naming the file and the problem, never a traceback.
"""

from __future__ import annotations

import argparse
import csv
import sys
import warnings
from collections.abc import Callable
from pathlib import Path

import numpy as np
import pandas as pd

from motion.data.capture import (
    MAX_ABS_VALUE,
    MAX_FPS,
    CaptureError,
    excerpt,
    is_frame_rate,
    names,
    read_recording_csv,
)
from motion.library import (
    LibraryError,
    MotionLibrary,
    RecognitionWarning,
    load_library,
    recognize,
)


def is_uri(location: str) -> bool:
    """Whether ``--library`` names an MLflow URI (``models:/...``, ``runs:/...``), not a file."""
    return "://" in location or location.startswith(("models:/", "runs:/"))


def open_library_file(location: str) -> MotionLibrary:
    """A library from a file path. URIs (``models:/...``) are for the installed ``motion``
    command (resources/motion_command.py), which resolves them with MLflow: this package never
    imports MLflow."""
    if is_uri(location):
        raise LibraryError(
            f"{location}: an MLflow URI; the installed `motion` command resolves those "
            "(python -m resources.motion_command), motion.library.cli reads files only"
        )
    return load_library(Path(location))


def main(
    argv: list[str] | None = None,
    open_library: Callable[[str], MotionLibrary] = open_library_file,
) -> int:
    """Run one command; ``open_library`` turns ``--library`` into a library (a file path here;
    the installed command adds MLflow URIs). Returns the exit status."""
    parser = argparse.ArgumentParser(prog="motion", description=__doc__.splitlines()[0])
    commands = parser.add_subparsers(dest="command", required=True)

    rec = commands.add_parser("recognize", help="nearest exemplar and novelty per segment")
    rec.add_argument("recordings", nargs="+", type=Path, help="capture-format CSV files")
    rec.add_argument("--library", required=True, help="library file or models:/ URI")
    rec.add_argument("--output", type=Path, help="CSV to write (default: standard output)")
    rec.add_argument(
        "--fps",
        type=float,
        help="frame rate of recordings without a 't' column (default: the library's data)",
    )

    gen = commands.add_parser("generate", help="a motion from a cluster's exemplar")
    gen.add_argument("--library", required=True, help="library file or models:/ URI")
    gen.add_argument("--cluster", type=int, required=True, help="the cluster (see `show`)")
    gen.add_argument("--start", help="start position, one comma-separated value per channel")
    gen.add_argument("--goal", help="goal position, one comma-separated value per channel")
    gen.add_argument("--duration", type=float, help="seconds (default: the exemplar's)")
    gen.add_argument("--dt", type=float, help="sample interval, seconds (default: exemplar's)")
    gen.add_argument("--output", type=Path, help="CSV to write (default: standard output)")

    show = commands.add_parser("show", help="the library's clusters and settings")
    show.add_argument("--library", required=True, help="library file or models:/ URI")

    lev = commands.add_parser(
        "levels", help="the numbers of groups a data set's preference sweep finds stable"
    )
    lev.add_argument("dataset", type=Path, help="data-set folder (capture format)")
    lev.add_argument("--model", default="dmp", help="motion model id (default dmp)")
    lev.add_argument("--top", type=int, default=10, help="levels to show, widest first")

    build = commands.add_parser("build", help="a data set's library at a chosen level")
    build.add_argument("dataset", type=Path, help="data-set folder (capture format)")
    build.add_argument("--model", default="dmp", help="motion model id (default dmp)")
    level = build.add_mutually_exclusive_group()
    level.add_argument("--clusters", type=int, help="the level: this many clusters")
    level.add_argument("--preference", help="AP's preference: a mode or a number")
    build.add_argument("--output", type=Path, required=True, help="library file to write")

    args = parser.parse_args(argv)
    if args.command in ("levels", "build"):
        try:
            return _levels(args) if args.command == "levels" else _build(args)
        except (LibraryError, CaptureError, OSError, ValueError) as error:
            print(f"motion {args.command}: error: {' '.join(str(error).split())}", file=sys.stderr)
            return 2
    try:
        library = open_library(args.library)
        if args.command == "recognize":
            return _recognize(library, args)
        if args.command == "generate":
            return _generate(library, args)
        return _show(library)
    except BrokenPipeError:  # the reader (e.g. `head`) stopped reading: not an error
        return 0
    except (LibraryError, CaptureError, OSError) as error:
        print(f"motion {args.command}: error: {error}", file=sys.stderr)
        return 2


def _recognize(library: MotionLibrary, args) -> int:
    if args.fps is not None and not is_frame_rate(args.fps):
        raise CaptureError(
            f"--fps {args.fps:g}: a frame rate must be a finite number of frames per second in "
            f"(0, {MAX_FPS:g}]"
        )
    recordings = []
    for path in args.recordings:
        recording = read_recording_csv(path, args.fps or library.settings.fps)
        recordings.append(recording)
    rows = []
    for path, recording in zip(args.recordings, recordings, strict=True):
        bar = _progress_bar(path, recording.n_frames)
        try:
            with warnings.catch_warnings(record=True) as said:
                warnings.simplefilter("always", RecognitionWarning)
                table = recognize(library, [recording], bar and bar.step)
        except LibraryError as error:
            raise LibraryError(f"{path}: {error}") from None
        finally:
            if bar is not None:
                bar.close()
        for warning in said:  # e.g. resampled to the library's frame rate: one line each
            print(f"motion recognize: {path}: {warning.message}", file=sys.stderr)
        if table.empty:
            print(f"motion recognize: {path}: no motion found (no segment)", file=sys.stderr)
        rows.append(table)
    result = pd.concat(rows, ignore_index=True)
    if args.output:
        args.output.parent.mkdir(parents=True, exist_ok=True)
        result.to_csv(args.output, index=False)
        novel = int(result["novel"].sum())
        print(
            f"{len(result)} segment(s) from {len(recordings)} recording(s), {novel} novel "
            f"-> {args.output}",
            file=sys.stderr,
        )
    else:
        result.to_csv(sys.stdout, index=False)
    return 0 if len(result) else 1


LONG_RECORDING_FRAMES = 100_000  # from here on `recognize` shows a progress bar on stderr


class _Bar:
    """A tqdm bar over one recording's segments (their number is known once it is cut)."""

    def __init__(self, path: Path):
        from tqdm import tqdm

        self.bar = tqdm(desc=f"motion recognize {path.name}", unit="segment", file=sys.stderr)

    def step(self, done: int, total: int) -> None:
        self.bar.total = total
        self.bar.update(done - self.bar.n)

    def close(self) -> None:
        self.bar.close()


def _progress_bar(path: Path, n_frames: int) -> _Bar | None:
    return _Bar(path) if n_frames >= LONG_RECORDING_FRAMES else None


def _position(text: str | None, name: str, library: MotionLibrary) -> np.ndarray | None:
    if text is None:
        return None
    try:
        values = np.array([float(v) for v in text.split(",")])
    except ValueError:
        raise LibraryError(f"--{name} {text!r}: not comma-separated numbers") from None
    if values.size != len(library.channels) or not np.all(np.isfinite(values)):
        raise LibraryError(
            f"--{name} {excerpt(text)}: needs {len(library.channels)} finite value(s), one per "
            f"channel {names(library.channels)}"
        )
    if np.any(np.abs(values) > MAX_ABS_VALUE):
        raise LibraryError(
            f"--{name} {excerpt(text)}: above {MAX_ABS_VALUE:g} in magnitude, as a recording's "
            "values may not be (give it in the library's units)"
        )
    return values


def _generate(library: MotionLibrary, args) -> int:
    start = _position(args.start, "start", library)
    goal = _position(args.goal, "goal", library)
    try:
        times, positions = library.generate(args.cluster, start, goal, args.duration, args.dt)
    except ValueError as error:
        raise LibraryError(str(error)) from None
    if len(times) < 2:
        raise LibraryError(
            f"--duration {args.duration} and --dt {args.dt} give a motion of {len(times)} "
            "frame(s); a motion needs at least 2: give a longer duration or a smaller dt"
        )
    output = open(args.output, "w", newline="") if args.output else sys.stdout
    try:
        writer = csv.writer(output)
        writer.writerow(["t", *library.channels])
        for t, row in zip(times, positions, strict=True):
            writer.writerow([f"{t:.6f}", *(f"{v:.6f}" for v in row)])
    finally:
        if args.output:
            output.close()
    return 0


def _dataset_and_model(args):
    from motion.models import MODEL_IDS
    from motion.models.datasets import load_dataset

    if args.model not in MODEL_IDS:
        raise LibraryError(f"--model {args.model!r}: one of {', '.join(MODEL_IDS)}")
    return load_dataset(args.dataset)


def _levels(args) -> int:
    from motion.library.build import dataset_levels

    dataset = _dataset_and_model(args)
    found, n = dataset_levels(dataset, args.model)
    print(f"{dataset.name} · {args.model}: {n} segments, {len(found)} levels (widest first)")
    print(found.head(args.top).to_string(index=False, float_format=lambda v: f"{v:.4g}"))
    print("build one: motion build DATASET --model MODEL --clusters K --output FILE")
    return 0


def _build(args) -> int:
    from motion.library import library_from_dataset, save_library

    dataset = _dataset_and_model(args)
    library = library_from_dataset(
        dataset, args.model, preference=args.preference, clusters=args.clusters
    )
    path = save_library(library, args.output)
    print(f"library of {len(library.entries)} clusters ({dataset.name}, {args.model}) -> {path}")
    return 0


def _show(library: MotionLibrary) -> int:
    s = library.settings
    print(f"library of {library.dataset!r} ({s.model}), channels {list(s.channels)}")
    print(f"segmentation: {s.segmentation or 'pre-segmented (one motion per recording)'}")
    print(f"n_basis {s.dmp.n_basis}, novelty factor {s.novelty_factor}")
    print("cluster  exemplar                 label         members  threshold")
    for e in library.entries:
        print(
            f"{e.cluster:7d}  {e.exemplar:24s} {str(e.label or ''):12s} {len(e.members):8d}  "
            f"{e.threshold:9.4g}"
        )
    return 0


if __name__ == "__main__":
    sys.exit(main())
