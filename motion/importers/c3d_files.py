"""C3D motion-capture files (Vicon, Qualisys, OptiTrack exports) into a capture-format data set.

Each ``<name>.c3d`` becomes recording ``<name>``: one channel per marker coordinate
(``<marker>_x``, ``<marker>_y``, ``<marker>_z``) in the file's ``POINT:UNITS`` (files in mm, cm
and m are brought to the first file's unit), sampled at the file's ``POINT:RATE``; each file
keeps its own frame times, so files of different frame rates mix.

Occlusions: a sample the file marks invalid (residual -1, or NaN coordinates) is filled by
linear interpolation when its gap is at most ``--max-gap`` seconds (``C3D_MAX_GAP_SECONDS``,
default 0.1 s; a gap at the start or end is held at the nearest valid sample). A marker with a
longer gap in any file is left out of every recording (all recordings of a data set have the
same channels), with one warning naming it, the file and its longest gap.

``--analog`` adds the analog channels (force plates, EMG), averaged over the analog samples of
each point frame, named by ``ANALOG:LABELS`` and scaled by the file's analog scale and offset.

The files are parsed by the ``c3d`` package (pure Python). Every file is read and checked before
anything is written; a missing, broken, truncated or unsupported file is one line naming it.

    python -m motion.importers.c3d_files OUT_FOLDER FILE.c3d [FILE.c3d ...] [--labels FILE]
        [--markers A,B,...] [--analog] [--max-gap 0.1] [--presegmented]
"""

from __future__ import annotations

import argparse
import io
import sys
import warnings
from dataclasses import dataclass
from pathlib import Path

import c3d
import numpy as np

from motion.data.capture import CaptureError, Recording
from motion.importers import (
    fill_gaps_or_leave_out,
    read_input_bytes,
    run_import,
    warn_on_stderr,
    write_imported,
)

C3D_MAX_GAP_SECONDS = 0.1  # seconds of occlusion filled by interpolation; longer drops a marker
METRES_PER_UNIT = {"mm": 1e-3, "cm": 1e-2, "m": 1.0}
AXES = ("x", "y", "z")


@dataclass(frozen=True)
class C3DTrial:
    """One C3D file read: marker positions, optionally analog channels.

    Shapes: ``times`` (T,) seconds; ``points`` (T, M, 3) in ``units``; ``valid`` (T, M) whether
    the file gave the sample (False: occluded); ``analog`` (T, A), one mean per point frame.
    """

    path: Path
    markers: tuple[str, ...]
    units: str
    times: np.ndarray
    points: np.ndarray
    valid: np.ndarray
    analog_channels: tuple[str, ...]
    analog: np.ndarray


def read_c3d(path: Path, *, analog: bool = False) -> C3DTrial:
    """The markers (and analog channels when ``analog``) of one C3D file, occlusions marked."""
    path = Path(path)
    data = read_input_bytes(path)
    if len(data) < 512:
        raise CaptureError(f"{path}: {len(data)} bytes, not a C3D file (its header is 512 bytes)")
    with warnings.catch_warnings():
        # the reader's notes (optional parameters missing, end of file) are not errors: a
        # truncated file is told by the frames it holds, below
        warnings.simplefilter("ignore")
        try:
            reader = c3d.Reader(io.BytesIO(data))
            markers = tuple(str(label).strip() for label in reader.point_labels)
            rate = float(reader.point_rate)
            expected = int(reader.frame_count)
            frames = list(reader.read_frames(copy=True, analog_transform=True))
        # The reader meets a broken file with whatever fails first (struct.error, an assert on
        # the magic number, UnboundLocalError, ...): any of them means the file is not readable.
        except Exception as error:  # noqa: BLE001
            raise CaptureError(f"{path}: not a readable C3D file ({error})") from None
    if len(frames) < expected:
        raise CaptureError(
            f"{path}: truncated: the header announces {expected} frames, the file holds "
            f"{len(frames)}"
        )
    if not rate > 0 or not np.isfinite(rate):
        raise CaptureError(f"{path}: POINT:RATE is {rate}; a frame rate must be positive")
    if len(frames) < 2:
        raise CaptureError(f"{path}: {len(frames)} frame(s); a motion needs at least two")
    if not markers and not analog:
        raise CaptureError(f"{path}: no markers (POINT:USED is 0); --analog reads analog channels")
    if len(set(markers)) != len(markers):
        twice = sorted({m for m in markers if markers.count(m) > 1})
        raise CaptureError(f"{path}: marker names repeat: {twice}")
    units_param = reader.get("POINT:UNITS")
    units = units_param.string_value.strip() if units_param is not None else ""
    points = np.stack([frame[1][:, :3] for frame in frames]).astype(float)
    valid = np.stack([frame[1][:, 3] >= 0 for frame in frames])
    valid &= np.isfinite(points).all(axis=2)
    analog_channels: tuple[str, ...] = ()
    analog_values = np.zeros((len(frames), 0))
    if analog:
        analog_channels, analog_values = _analog(path, reader, frames)
    times = np.arange(len(frames)) / rate
    return C3DTrial(
        path, markers, units or "mm", times, points, valid, analog_channels, analog_values
    )


def _analog(path: Path, reader, frames) -> tuple[tuple[str, ...], np.ndarray]:
    """The analog channels' names and their mean over each point frame, (T, A)."""
    if reader.analog_used == 0:
        raise CaptureError(f"{path}: --analog, but the file has no analog channels")
    labels_param = reader.get("ANALOG:LABELS")
    names = (
        tuple(str(label).strip() for label in reader.analog_labels)
        if labels_param is not None
        else tuple(f"analog{k + 1}" for k in range(reader.analog_used))
    )
    means = np.stack([np.asarray(frame[2], dtype=float).mean(axis=1) for frame in frames])
    if not np.isfinite(means).all():
        raise CaptureError(f"{path}: analog channels hold NaN/Inf values")
    return names, means


def import_c3d(
    files: list[Path],
    out: Path,
    *,
    labels: Path | None = None,
    markers: list[str] | None = None,
    analog: bool = False,
    max_gap_s: float = C3D_MAX_GAP_SECONDS,
    presegmented: bool = False,
    warn=warn_on_stderr,
) -> int:
    """Write the C3D ``files`` as data set ``out``; returns the count of recordings.

    ``warn`` receives one line per marker left out for a long occlusion.
    """
    if not files:
        raise CaptureError("no .c3d files given")
    if not 0 <= max_gap_s < float("inf"):
        raise CaptureError(f"--max-gap must be a finite number of seconds >= 0, got {max_gap_s}")
    trials = [read_c3d(Path(f), analog=analog) for f in files]
    first = trials[0]
    wanted = list(markers) if markers else list(first.markers)
    for trial in trials:
        missing = [m for m in wanted if m not in trial.markers]
        if missing:
            raise CaptureError(
                f"{trial.path}: no marker(s) {missing}; the file has {list(trial.markers)}"
            )
        if trial.analog_channels != first.analog_channels:
            raise CaptureError(
                f"{trial.path}: analog channels {list(trial.analog_channels)} differ from "
                f"{list(first.analog_channels)} in {first.path.name}"
            )
    scales = [_scale_to(first, trial) for trial in trials]

    sources = [
        (
            trial.path,
            float(trial.times[1] - trial.times[0]),
            {
                name: (
                    trial.points[:, trial.markers.index(name)],
                    trial.valid[:, trial.markers.index(name)],
                )
                for name in wanted
            },
        )
        for trial in trials
    ]
    filled, kept = fill_gaps_or_leave_out(
        sources, wanted, max_gap_s=max_gap_s, what="marker", warn=warn
    )
    if not kept and not analog:
        raise CaptureError(
            f"every marker has an occlusion longer than --max-gap {max_gap_s:g} s; nothing to "
            "import (raise --max-gap or fill the gaps in the capture software)"
        )
    channels = tuple(f"{m}_{axis}" for m in kept for axis in AXES) + first.analog_channels
    recordings = []
    for trial, scale, tracks in zip(trials, scales, filled, strict=True):
        columns = [tracks[m] * scale for m in kept] + [trial.analog]
        values = np.concatenate(columns, axis=1) if columns else np.zeros((len(trial.times), 0))
        recordings.append(Recording(trial.path.stem, channels, trial.times, values))
    rates = sorted({round(1.0 / (t.times[1] - t.times[0]), 6) for t in trials})
    settings = (
        f'description = "imported from {len(files)} C3D file(s): marker positions'
        f'{" and analog channels" if analog else ""}"\n'
        'source = "python -m motion.importers.c3d_files"\n'
        f'units = "{first.units}"\n'
        f"# frame rates of the files: {', '.join(f'{r:g}' for r in rates)} Hz (times in t)\n"
        f"presegmented = {'true' if presegmented else 'false'}\n"
    )
    write_imported(out, recordings, settings, sources=list(files), labels=labels)
    return len(recordings)


def _scale_to(first: C3DTrial, trial: C3DTrial) -> float:
    """The factor that brings ``trial``'s positions to ``first``'s units."""
    if trial.units == first.units:
        return 1.0
    if trial.units in METRES_PER_UNIT and first.units in METRES_PER_UNIT:
        return METRES_PER_UNIT[trial.units] / METRES_PER_UNIT[first.units]
    raise CaptureError(
        f"{trial.path}: POINT:UNITS {trial.units!r} differs from {first.units!r} in "
        f"{first.path.name}, and only mm, cm and m convert"
    )


def main(argv: list[str] | None = None) -> int:
    parser = argparse.ArgumentParser(description="Import C3D files (marker positions).")
    parser.add_argument("out", type=Path, help="data-set folder to write, e.g. data/mocap")
    parser.add_argument("files", type=Path, nargs="+", help=".c3d files, one recording each")
    parser.add_argument("--labels", type=Path, help="labels CSV: recording_id,label")
    parser.add_argument("--markers", help="comma-separated marker names (default: all)")
    parser.add_argument("--analog", action="store_true", help="add the analog channels")
    parser.add_argument(
        "--max-gap",
        type=float,
        default=C3D_MAX_GAP_SECONDS,
        help=f"seconds of occlusion to interpolate (default {C3D_MAX_GAP_SECONDS})",
    )
    parser.add_argument("--presegmented", action="store_true", help="each file is one motion")
    args = parser.parse_args(argv)
    return run_import(
        lambda: import_c3d(
            args.files,
            args.out,
            labels=args.labels,
            markers=[m.strip() for m in args.markers.split(",")] if args.markers else None,
            analog=args.analog,
            max_gap_s=args.max_gap,
            presegmented=args.presegmented,
            warn=warn_on_stderr,
        ),
        args.out,
    )


if __name__ == "__main__":
    sys.exit(main())
