"""UEA / sktime ``.ts`` files (e.g. the NATOPS gestures) into a capture-format data set.

Each case (one line after ``@data``) becomes one pre-segmented recording; its class label goes
to ``labels.csv``. Channel names come from ``--channels``, else from numbered comment lines in
the header (``#1. Hand tip left, X coordinate``) when there is one per dimension, else
``dim0, dim1, ...``. Only equal-length, non-timestamped files without missing values are
accepted; anything else is refused with the file, the line and the reason.

    python -m motion.importers.uea OUT_FOLDER FILE.ts [FILE.ts ...] [--fps 30] [--channels a,b]
        [--per-class N [--seed 0]]

``--per-class N`` keeps a seeded sample of N cases of each class (numpy ``default_rng(seed)``,
the classes in sorted order, each class's cases drawn without replacement and kept in file
order), e.g. the 300-case PenDigits sample of ../shared/data/pendigits/README.md.
"""

from __future__ import annotations

import argparse
import math
import re
import sys
from dataclasses import dataclass
from pathlib import Path

import numpy as np

from motion.data.capture import CaptureError, LabelledInterval, Recording, is_number
from motion.importers import read_input_bytes, run_import, write_whole

NUMBERED_COMMENT = re.compile(r"^#\s*(\d+)\.\s+(.+?)\s*$")


@dataclass(frozen=True)
class UEACase:
    """One case: ``values`` (T, D) and its class label."""

    values: np.ndarray
    label: str


def read_ts(path: Path) -> tuple[list[UEACase], list[str]]:
    """The cases of one ``.ts`` file and the channel names found in its comments (may be [])."""
    path = Path(path)
    lines = read_input_bytes(path).decode(errors="replace").splitlines()
    if not any(line.strip() for line in lines):
        raise CaptureError(f"{path}: file is empty")
    header: dict[str, str] = {}
    named: dict[int, str] = {}
    data_start = None
    for number, raw in enumerate(lines, start=1):
        line = raw.strip()
        if not line:
            continue
        if line.startswith("#"):
            match = NUMBERED_COMMENT.match(line)
            if match:
                named.setdefault(int(match.group(1)), match.group(2))
            continue
        if line.lower() == "@data":
            data_start = number
            break
        if not line.startswith("@"):
            raise CaptureError(f"{path}:{number}: expected a @keyword or @data, got {line[:40]!r}")
        key, _, value = line[1:].partition(" ")
        header[key.lower()] = value.strip()
    if data_start is None:
        raise CaptureError(f"{path}: no @data line")
    if header.get("timestamps", "false").lower() == "true":
        raise CaptureError(f"{path}: @timeStamps true is not supported (only plain values)")
    has_labels = header.get("classlabel", "false").split(" ")[0].lower() == "true"
    dimensions = int(header["dimensions"]) if "dimensions" in header else None

    cases = []
    for number in range(data_start + 1, len(lines) + 1):
        line = lines[number - 1].strip()
        if not line:
            continue
        parts = line.split(":")
        label = parts.pop().strip() if has_labels else ""
        if has_labels and not label:
            raise CaptureError(f"{path}:{number}: empty class label")
        if dimensions is not None and len(parts) != dimensions:
            raise CaptureError(
                f"{path}:{number}: {len(parts)} dimensions, the header says {dimensions}"
            )
        channels = []
        for dim, part in enumerate(parts):
            cells = part.split(",")
            try:
                series = [float(cell) for cell in cells]
            except ValueError:
                bad = next(c for c in cells if not is_number(c))
                raise CaptureError(
                    f"{path}:{number}: dimension {dim} holds {bad!r}, not a number"
                ) from None
            if not all(math.isfinite(v) for v in series):
                raise CaptureError(f"{path}:{number}: dimension {dim} has missing/NaN/Inf values")
            channels.append(series)
        lengths = {len(series) for series in channels}
        if len(lengths) != 1:
            raise CaptureError(
                f"{path}:{number}: dimensions have different lengths {sorted(lengths)}"
            )
        if lengths.pop() < 2:
            raise CaptureError(f"{path}:{number}: a case needs at least two frames")
        cases.append(UEACase(np.array(channels).T, label))
    if not cases:
        raise CaptureError(f"{path}: no cases after @data")
    width = {case.values.shape[1] for case in cases}
    if len(width) != 1:
        raise CaptureError(f"{path}: cases have different numbers of dimensions {sorted(width)}")
    n_dims = width.pop()
    names = [named[i] for i in sorted(named)] if sorted(named) == list(range(1, n_dims + 1)) else []
    return cases, names


def import_ts(
    files: list[Path],
    out: Path,
    *,
    fps: float = 30.0,
    channels: list[str] | None = None,
    description: str = "",
    per_class: int | None = None,
    seed: int = 0,
) -> int:
    """Write the cases of ``files`` as one pre-segmented data set in ``out``; returns the count.

    Recording ids are ``<file stem>_<case number>`` (e.g. ``NATOPS_TRAIN_001``; the number is
    the case's line in its file, also in a sample). ``per_class``: keep a seeded sample of that
    many cases per class (see the module's docstring).
    """
    recordings, labels = [], []
    found_names: list[str] = []
    for path in files:
        cases, names = read_ts(Path(path))
        found_names = found_names or names
        for number, case in enumerate(cases, start=1):
            recording_id = f"{Path(path).stem}_{number:03d}"
            times = np.arange(case.values.shape[0]) / fps
            recordings.append(Recording(recording_id, (), times, case.values))
            if case.label:
                labels.append(LabelledInterval(recording_id, case.label))
    if per_class is not None:
        recordings, labels = _per_class_sample(files, recordings, labels, per_class, seed)
    n_dims = recordings[0].values.shape[1]
    if any(r.values.shape[1] != n_dims for r in recordings):
        raise CaptureError(f"{files}: the files have different numbers of dimensions")
    names = channels or found_names or [f"dim{d}" for d in range(n_dims)]
    if len(names) != n_dims:
        raise CaptureError(f"--channels names {len(names)} channels, the data has {n_dims}")
    names = [_channel_name(name) for name in names]
    recordings = [Recording(r.recording_id, tuple(names), r.times, r.values) for r in recordings]
    sources = ", ".join(Path(f).name for f in files)
    settings = (
        f'description = "{description or "imported from UEA .ts files"}"\n'
        f'source = "{sources} (python -m motion.importers.uea)"\n'
        f"fps = {fps:g}\npresegmented = true\n"
    )
    write_whole(out, recordings, labels, settings)
    return len(recordings)


def _per_class_sample(files, recordings, labels, per_class: int, seed: int):
    """``per_class`` seeded cases of each class (see the module's docstring), in file order."""
    if per_class < 1:
        raise CaptureError(f"--per-class must be at least 1, got {per_class}")
    if len(labels) != len(recordings):
        raise CaptureError(f"{files}: --per-class needs a class label on every case")
    rng = np.random.default_rng(seed)
    label_of = [interval.label for interval in labels]
    kept: list[int] = []
    for label in sorted(set(label_of)):
        cases = [i for i, found in enumerate(label_of) if found == label]
        if len(cases) < per_class:
            raise CaptureError(
                f"{files}: class {label!r} has {len(cases)} cases, fewer than --per-class "
                f"{per_class}"
            )
        kept.extend(int(i) for i in rng.choice(cases, size=per_class, replace=False))
    kept.sort()
    return [recordings[i] for i in kept], [labels[i] for i in kept]


def _channel_name(text: str) -> str:
    """'Hand tip left, X coordinate' -> 'hand_tip_left_x' (a CSV-friendly header)."""
    text = text.lower().replace(" coordinate", "")
    return re.sub(r"[^a-z0-9]+", "_", text).strip("_")


def main(argv: list[str] | None = None) -> int:
    parser = argparse.ArgumentParser(description="Import UEA .ts files as a capture data set.")
    parser.add_argument("out", type=Path, help="data-set folder to write, e.g. data/natops")
    parser.add_argument("files", type=Path, nargs="+", help=".ts files (joined into one set)")
    parser.add_argument("--fps", type=float, default=30.0, help="frame rate (default 30)")
    parser.add_argument("--channels", help="comma-separated channel names")
    parser.add_argument("--description", default="")
    parser.add_argument(
        "--per-class", type=int, help="keep a seeded sample of this many cases per class"
    )
    parser.add_argument("--seed", type=int, default=0, help="seed of --per-class (default 0)")
    args = parser.parse_args(argv)
    return run_import(
        lambda: import_ts(
            args.files,
            args.out,
            fps=args.fps,
            channels=args.channels.split(",") if args.channels else None,
            description=args.description,
            per_class=args.per_class,
            seed=args.seed,
        ),
        args.out,
    )


if __name__ == "__main__":
    sys.exit(main())
