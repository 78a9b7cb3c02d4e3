"""Writing a data set in the capture format (:mod:`motion.data.capture`), whole or not at all:
staged beside the target, checked, then swapped in; leftovers of a write that was killed are
removed by the next one."""

from __future__ import annotations

import csv
import errno
import os
import re
import shutil
import uuid
from pathlib import Path

import numpy as np

from motion.data.capture import (
    TIME_COLUMN,
    LabelledInterval,
    Recording,
)

# The files of the capture format itself; anything else in a data-set folder (a README, the
# LASA importer's PROVENANCE.md) is carried over into a re-import of it.
FORMAT_ENTRIES = ("recordings", "labels.csv", "dataset.toml")
IMPORT_PREFIX = ".import-"  # staging folders: <root>/.import-<name>-<pid>-<hex>/<name>


def write_dataset(
    path: Path,
    recordings: list[Recording],
    labels: list[LabelledInterval] | None = None,
    settings_toml: str | None = None,
    write_times: bool = False,
    *,
    check=None,
    extra_files: dict[str, str] | None = None,
) -> None:
    """Write recordings (and labels, and a ``dataset.toml`` text) as a capture-format folder,
    whole or not at all.

    The new data set is built completely in a staging folder beside ``path`` (recordings,
    labels, ``dataset.toml``: ``settings_toml``, or the old folder's when None; the
    ``extra_files`` {name: text}; every other file of an old folder, carried over), checked by
    ``check(staged_folder)`` when given (the importers pass the pipeline's loader, so that what
    they write the pipeline accepts), and only then put in place by one atomic exchange of the
    two folders (Linux ``renameat2``; elsewhere two renames). A failure or a kill at any point
    leaves the earlier data set or the new one, never a mix; a killed write's staging folder is
    removed by the next write of the same folder. Values are written as Python's shortest
    text that reads back to the same float64.
    """
    path = Path(path)
    path.parent.mkdir(parents=True, exist_ok=True)
    remove_leftovers(path)
    # a name of our own (mkdir honours the umask; tempfile.mkdtemp would make it private)
    staging = path.parent / f"{IMPORT_PREFIX}{path.name}-{os.getpid()}-{uuid.uuid4().hex[:8]}"
    staged = staging / path.name
    try:
        (staged / "recordings").mkdir(parents=True)
        for recording in recordings:
            _write_recording_csv(
                staged / "recordings" / f"{recording.recording_id}.csv", recording, write_times
            )
        if labels:
            _write_labels_csv(staged / "labels.csv", labels)
        if settings_toml is not None:
            (staged / "dataset.toml").write_text(settings_toml)
        for name, text in (extra_files or {}).items():
            (staged / name).write_text(text)
        if path.is_dir():
            _carry_over(path, staged, keep_toml=settings_toml is None, written=extra_files or {})
        if check is not None:
            check(staged)
        _exchange(staged, path)
    finally:
        shutil.rmtree(staging, ignore_errors=True)


def remove_leftovers(path: Path) -> list[Path]:
    """Remove the staging folders that killed writes of data-set folder ``path`` left beside
    it; returns them."""
    path = Path(path)
    # exactly this folder's (not those of a data set whose name starts with this one's), and
    # only those whose process is gone (not an import of it that another process is writing)
    own = re.compile(rf"{re.escape(IMPORT_PREFIX + path.name)}-(\d+)-[0-9a-f]{{8}}")
    found = []
    for candidate in sorted(path.parent.glob(f"{IMPORT_PREFIX}{path.name}-*")):
        match = own.fullmatch(candidate.name)
        if match and not _process_alive(int(match.group(1))):
            found.append(candidate)
    for leftover in found:
        staged, retired = leftover / path.name, leftover / (path.name + ".old")
        if not path.exists() and retired.is_dir() and staged.is_dir():
            staged.rename(path)  # killed between the two renames: the new set is whole
        shutil.rmtree(leftover, ignore_errors=True)
    return found


def _process_alive(pid: int) -> bool:
    """Whether process ``pid`` exists on this machine (this process counts as gone: its own
    earlier writes are finished or failed)."""
    if pid == os.getpid():
        return False
    try:
        os.kill(pid, 0)
    except ProcessLookupError:
        return False
    except PermissionError:  # someone else's process
        return True
    return True


def _carry_over(old: Path, staged: Path, *, keep_toml: bool, written) -> None:
    """Hard-link (else copy) into ``staged`` every entry of the old folder that is not the
    capture format's (and ``dataset.toml`` when the new write gives none)."""
    for entry in old.iterdir():
        name = entry.name
        kept_toml = keep_toml and name == "dataset.toml"
        if name in written or (name in FORMAT_ENTRIES and not kept_toml):
            continue
        target = staged / name
        if entry.is_dir() and not entry.is_symlink():
            shutil.copytree(entry, target, copy_function=_link_or_copy, symlinks=True)
        else:
            _link_or_copy(entry, target)


def _link_or_copy(source, target) -> None:
    try:
        os.link(source, target, follow_symlinks=False)
    except OSError:
        shutil.copy2(source, target, follow_symlinks=False)


_RENAME_EXCHANGE = 2  # linux/fs.h


def _exchange(staged: Path, path: Path) -> None:
    """Put folder ``staged`` at ``path``; an old folder there ends at ``staged`` (removed with
    the staging folder). One atomic ``renameat2(RENAME_EXCHANGE)`` where the system has it."""
    if not path.exists():
        staged.rename(path)
        return
    if _renameat2_exchange(staged, path):
        return
    retired = staged.with_name(staged.name + ".old")
    path.rename(retired)  # a kill here leaves no folder at path: remove_leftovers restores it
    staged.rename(path)


def _renameat2_exchange(a: Path, b: Path) -> bool:
    """Swap two paths atomically (Linux >= 3.15, glibc >= 2.28); False where unsupported."""
    try:
        import ctypes

        libc = ctypes.CDLL(None, use_errno=True)
        renameat2 = libc.renameat2
    except (OSError, AttributeError):
        return False
    at_fdcwd = -100
    renameat2.argtypes = [ctypes.c_int, ctypes.c_char_p, ctypes.c_int, ctypes.c_char_p]
    renameat2.argtypes += [ctypes.c_uint]
    done = renameat2(at_fdcwd, os.fsencode(a), at_fdcwd, os.fsencode(b), _RENAME_EXCHANGE)
    if done == 0:
        return True
    error = ctypes.get_errno()
    if error in (errno.EINVAL, errno.ENOSYS, errno.EXDEV, errno.ENOTSUP):
        return False
    raise OSError(error, os.strerror(error), str(b))


def _write_recording_csv(csv_path: Path, recording: Recording, write_times: bool) -> None:
    # csv writes a float as repr(): the shortest text that reads back to the same float64
    with open(csv_path, "w", newline="") as f:
        writer = csv.writer(f)
        header = list(recording.channels)
        if write_times:
            header = [TIME_COLUMN, *header]
        writer.writerow(header)
        values = np.asarray(recording.values, dtype=float)
        if write_times:
            values = np.column_stack([np.asarray(recording.times, dtype=float), values])
        writer.writerows(values.tolist())


def _write_labels_csv(csv_path: Path, labels: list[LabelledInterval]) -> None:
    with_interval = any(label.start is not None for label in labels)
    with open(csv_path, "w", newline="") as f:
        writer = csv.writer(f)
        if with_interval:
            writer.writerow(["recording_id", "start", "end", "label"])
            for label in labels:
                writer.writerow([label.recording_id, label.start, label.end, label.label])
        else:
            writer.writerow(["recording_id", "label"])
            for label in labels:
                writer.writerow([label.recording_id, label.label])
