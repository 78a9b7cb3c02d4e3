"""BVH motion-capture files into a capture-format data set: joint angles as channels.

Each ``<name>.bvh`` becomes recording ``<name>``, one channel per rotation channel of every
joint (``<joint>_<axis>rotation``, degrees, in the file's own Euler order), sampled at the
file's ``Frame Time``. ``--positions`` adds the translation channels (the root's, usually).
Angles are unwrapped (no jumps of 360 degrees between frames), because an Euler angle that
wraps from 179 to -179 is a small motion, not a large one, for a DMP.

The hierarchy is parsed by the ``bvh`` package (PyPI ``bvh``, which keeps the channel values as
recorded; libraries that convert to quaternions lose the recorded angles). The motion section
is checked here, line by line, so that errors name the file and the line.

    python -m motion.importers.bvh_files OUT_FOLDER FILE.bvh [FILE.bvh ...] [--labels FILE]
        [--positions]
"""

from __future__ import annotations

import argparse
import math
import re
import sys
from pathlib import Path

import numpy as np
from bvh import Bvh

from motion.data.capture import CaptureError, Recording, is_number
from motion.importers import read_input_bytes, run_import, write_imported

ROTATION = re.compile(r"^[XYZ]rotation$")


def read_bvh(path: Path, *, positions: bool = False) -> Recording:
    """The joint angles (degrees, unwrapped) of one BVH file as a recording."""
    path = Path(path)
    text = read_input_bytes(path).decode(errors="replace")
    lines = text.splitlines()
    if not any(line.strip() for line in lines):
        raise CaptureError(f"{path}: file is empty")
    first = next(number for number, line in enumerate(lines, 1) if line.strip())
    if lines[first - 1].strip() != "HIERARCHY":
        raise CaptureError(f"{path}:{first}: expected 'HIERARCHY', got {lines[first - 1][:40]!r}")
    motion_line = _line_of(lines, lambda s: s == "MOTION")
    if motion_line is None:
        raise CaptureError(f"{path}: no MOTION section")
    frames_line = _line_of(lines, lambda s: s.startswith("Frames:"), after=motion_line)
    time_line = _line_of(lines, lambda s: s.startswith("Frame Time:"), after=motion_line)
    if frames_line is None or time_line is None:
        raise CaptureError(f"{path}:{motion_line}: MOTION needs 'Frames:' and 'Frame Time:' lines")
    frame_time = _number_after(path, time_line, lines[time_line - 1], "Frame Time:")
    if not frame_time > 0:
        raise CaptureError(f"{path}:{time_line}: Frame Time must be positive, got {frame_time}")
    declared = _number_after(path, frames_line, lines[frames_line - 1], "Frames:")

    try:
        hierarchy = Bvh("\n".join(lines[: motion_line - 1]) + "\n")
        joints = hierarchy.get_joints_names()
        joint_channels = [(joint, hierarchy.joint_channels(joint)) for joint in joints]
    except (LookupError, StopIteration, ValueError) as error:
        raise CaptureError(f"{path}: cannot read the HIERARCHY section ({error})") from None
    columns = [f"{joint}_{channel}" for joint, channels in joint_channels for channel in channels]
    if not columns:
        raise CaptureError(f"{path}: the hierarchy declares no channels")

    rows = []
    for number in range(time_line + 1, len(lines) + 1):
        cells = lines[number - 1].split()
        if not cells:
            continue
        if len(cells) != len(columns):
            raise CaptureError(
                f"{path}:{number}: {len(cells)} values, the hierarchy declares {len(columns)} "
                "channels"
            )
        row = []
        for column, cell in zip(columns, cells, strict=True):
            if not is_number(cell):
                raise CaptureError(f"{path}:{number}: channel {column!r} holds {cell!r}")
            value = float(cell)
            if not math.isfinite(value):
                raise CaptureError(f"{path}:{number}: channel {column!r} is {cell!r} (NaN/Inf)")
            row.append(value)
        rows.append(row)
    if len(rows) != int(declared):
        raise CaptureError(f"{path}:{frames_line}: says {int(declared)} frames, found {len(rows)}")
    if len(rows) < 2:
        raise CaptureError(f"{path}: {len(rows)} frame(s); a motion needs at least two")

    values = np.array(rows)
    keep = [
        k for k, name in enumerate(columns) if ROTATION.match(name.rsplit("_", 1)[1]) or positions
    ]
    if not keep:
        raise CaptureError(f"{path}: no rotation channels (use --positions for translations)")
    values = values[:, keep]
    names = tuple(_channel_name(columns[k]) for k in keep)
    rotation = np.array([bool(ROTATION.match(columns[k].rsplit("_", 1)[1])) for k in keep])
    values[:, rotation] = np.unwrap(values[:, rotation], period=360.0, axis=0)
    if len(set(names)) != len(names):
        raise CaptureError(f"{path}: joint names repeat, channel names would clash: {names}")
    times = np.arange(len(values)) * frame_time
    return Recording(path.stem, names, times, values)


def _line_of(lines: list[str], test, after: int = 0) -> int | None:
    """The 1-based number of the first line after line ``after`` whose stripped text passes."""
    for number in range(after + 1, len(lines) + 1):
        if test(lines[number - 1].strip()):
            return number
    return None


def _number_after(path: Path, number: int, line: str, key: str) -> float:
    text = line.strip()[len(key) :].strip()
    if not is_number(text):
        raise CaptureError(f"{path}:{number}: {key} {text!r} is not a number")
    return float(text)


def _channel_name(text: str) -> str:
    """'LeftArm_Zrotation' -> 'leftarm_zrotation' (CSV-friendly, case-insensitive)."""
    return re.sub(r"[^a-z0-9]+", "_", text.lower()).strip("_")


def import_bvh(
    files: list[Path], out: Path, *, labels: Path | None = None, positions: bool = False
) -> int:
    """Write the BVH ``files`` as one pre-segmented data set ``out``; returns the count."""
    if not files:
        raise CaptureError("no .bvh files given")
    recordings = [read_bvh(Path(f), positions=positions) for f in files]
    settings = (
        f'description = "imported from {len(files)} BVH file(s): joint angles"\n'
        'source = "python -m motion.importers.bvh_files"\n'
        'units = "deg"\npresegmented = true\n'
    )
    write_imported(out, recordings, settings, sources=list(files), labels=labels)
    return len(recordings)


def main(argv: list[str] | None = None) -> int:
    parser = argparse.ArgumentParser(description="Import BVH files (joint angles as channels).")
    parser.add_argument("out", type=Path, help="data-set folder to write, e.g. data/mocap")
    parser.add_argument("files", type=Path, nargs="+", help=".bvh files, one recording each")
    parser.add_argument("--labels", type=Path, help="labels CSV: recording_id,label")
    parser.add_argument("--positions", action="store_true", help="keep translation channels")
    args = parser.parse_args(argv)
    return run_import(
        lambda: import_bvh(args.files, args.out, labels=args.labels, positions=args.positions),
        args.out,
    )


if __name__ == "__main__":
    sys.exit(main())
