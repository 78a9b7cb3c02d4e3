"""Importers that turn other motion formats into the capture format (see motion.data.capture).

Every importer reads and checks all of its inputs before it writes anything, and every problem
with an input (missing, unreadable, broken, truncated, unsupported) is one line naming the file
and what is wrong, with exit code 1 (:func:`run_import`).
"""

from __future__ import annotations

import sys
from collections.abc import Callable
from pathlib import Path

import numpy as np

from motion.data.capture import CaptureError, LabelledInterval, Recording, check_labels, names
from motion.data.writing import write_dataset


def run_import(write: Callable[[], int], out: Path) -> int:
    """A command line's exit code: run ``write`` (returns the recordings written to ``out``),
    print what it did, or the error (file, line, problem) without a traceback."""
    try:
        count = write()
    except CaptureError as error:
        print("error: " + " ".join(str(error).split("\n")), file=sys.stderr)  # one line
        return 1
    except OSError as error:  # a file that is missing, a folder, unreadable; a full disk
        where = error.filename if error.filename is not None else out
        print(f"error: {where}: {error.strerror or error}", file=sys.stderr)
        return 1
    print(f"wrote {count} recordings to {out}")
    return 0


def loads_as(out: Path):
    """The ``check`` of :func:`motion.data.writing.write_dataset` every importer passes: the staged
    data set must load with the pipeline's own loader (:func:`motion.models.datasets.load_dataset`),
    else CaptureError naming ``out`` and saying that nothing was written."""

    def check(staged: Path) -> None:
        from motion.models.datasets import load_dataset  # the loader imports the model registry

        try:
            load_dataset(staged)
        except CaptureError as error:
            text = str(error).replace(str(staged), str(out))
            raise CaptureError(
                f"{text} (the pipeline would refuse it; nothing was written)"
            ) from None

    return check


def write_whole(
    out: Path,
    recordings: list[Recording],
    labels: list[LabelledInterval] | None,
    settings_toml: str,
    *,
    write_times: bool = False,
    extra_files: dict[str, str] | None = None,
) -> None:
    """An importer's :func:`motion.data.writing.write_dataset`: whole or not at all, and only what
    the pipeline's loader accepts (:func:`loads_as`)."""
    write_dataset(
        out,
        recordings,
        labels,
        settings_toml,
        write_times=write_times,
        check=loads_as(Path(out)),
        extra_files=extra_files,
    )


def warn_on_stderr(line: str) -> None:
    """How the command lines pass an importer's warnings on: one line each, on stderr."""
    print(line, file=sys.stderr)


def read_input_bytes(path: Path) -> bytes:
    """The bytes of an input file; CaptureError naming it when it is missing or a folder."""
    check_input_file(path)
    return Path(path).read_bytes()


def check_input_file(path: Path) -> None:
    """CaptureError naming ``path`` when it is missing or a folder."""
    path = Path(path)
    if not path.exists():
        raise CaptureError(f"{path}: no such file")
    if path.is_dir():
        raise CaptureError(f"{path}: is a folder, expected a file")


def fill_short_gaps(
    values: np.ndarray, valid: np.ndarray, max_gap_frames: int
) -> tuple[np.ndarray | None, int]:
    """``values`` (T, C) with the invalid frames filled, and the longest gap in frames.

    Interior gaps are linearly interpolated, gaps at the start or end held at the nearest valid
    frame. Returns ``(None, longest)`` when a gap is longer than ``max_gap_frames`` or no frame
    is valid (the channel cannot be trusted).
    """
    valid = np.asarray(valid, dtype=bool)
    n_frames = len(valid)
    if not valid.any():
        return None, n_frames
    # the lengths of the runs of invalid frames
    edges = np.diff(np.concatenate([[0], (~valid).astype(np.int8), [0]]))
    starts, ends = np.flatnonzero(edges == 1), np.flatnonzero(edges == -1)
    longest = int((ends - starts).max()) if len(starts) else 0
    if longest > max_gap_frames:
        return None, longest
    if longest == 0:
        return np.asarray(values, dtype=float).copy(), 0
    frames = np.arange(n_frames)
    filled = np.empty(values.shape, dtype=float)
    for c in range(values.shape[1]):
        filled[:, c] = np.interp(frames, frames[valid], values[valid, c])
    return filled, longest


def write_imported(
    out: Path,
    recordings: list[Recording],
    settings_toml: str,
    *,
    sources: list[Path],
    labels: Path | list[LabelledInterval] | None = None,
) -> None:
    """Check and write the ``recordings`` of an importer as data set ``out``.

    ``sources[k]`` is the input file ``recordings[k]`` came from (for the messages). The
    recordings must share their channels and have distinct ids; ``labels``, a labels CSV
    (capture format) or the labels themselves, must name only these recordings.
    """
    first = recordings[0]
    for recording, source in zip(recordings, sources, strict=True):
        if recording.channels != first.channels:
            raise CaptureError(
                f"{source}: channels {names(recording.channels)} differ from "
                f"{names(first.channels)} in {Path(sources[0]).name}; all recordings of a data "
                "set need the same channels"
            )
    ids = [r.recording_id for r in recordings]
    if len(set(ids)) != len(ids):
        twice = sorted({i for i in ids if ids.count(i) > 1})
        raise CaptureError(f"two inputs give the same recording name: {twice}")
    checked = labels if isinstance(labels, list) else None
    if isinstance(labels, (str, Path)):
        check_input_file(labels)
        checked = check_labels(Path(labels), set(ids))
    write_whole(
        out, recordings, list(checked) if checked else None, settings_toml, write_times=True
    )


def fill_gaps_or_leave_out(
    sources: list[tuple[Path, float, dict[str, tuple[np.ndarray, np.ndarray]]]],
    wanted: list[str],
    *,
    max_gap_s: float,
    what: str,
    warn,
) -> tuple[list[dict[str, np.ndarray]], list[str]]:
    """Fill the short gaps of every track of every input, and leave out the tracks that any
    input misses for longer than ``max_gap_s``.

    ``sources`` holds, per input file, ``(path, frame step in seconds, {name: (values (T, k),
    valid (T,))})``; a name of ``wanted`` an input does not have counts as missing throughout.
    ``warn`` gets one line per track left out (``what`` names the kind: "marker", "channel"),
    naming the input where its gap is longest. Returns the filled tracks per input and the
    names kept, in ``wanted``'s order.
    """
    filled: list[dict[str, np.ndarray]] = []
    longest: dict[str, tuple[float, Path]] = {}
    for path, step, tracks in sources:
        max_gap_frames = int(round(max_gap_s / step))
        n_frames = max((len(values) for values, _ in tracks.values()), default=0)
        kept = {}
        for name in wanted:
            if name in tracks:
                values, gap = fill_short_gaps(*tracks[name], max_gap_frames)
            else:
                values, gap = None, n_frames  # missing throughout
            if values is not None:
                kept[name] = values
            elif name not in longest or gap * step > longest[name][0]:
                longest[name] = (gap * step, path)
        filled.append(kept)
    for name in wanted:
        if name in longest:
            seconds, path = longest[name]
            warn(
                f"warning: {what} {name!r} left out: missing for {seconds:.3g} s in {path} "
                f"(longer than --max-gap {max_gap_s:g} s)"
            )
    return filled, [name for name in wanted if name not in longest]
