"""Writing a data set (motion.data.writing.write_dataset, what every importer calls): whole or not
at all, values that read back as written, and importers that write only what the pipeline's
loader accepts."""

import os
import signal
import sys

import numpy as np
import pytest

from motion.data.capture import CaptureError, LabelledInterval, Recording
from motion.data.writing import IMPORT_PREFIX, write_dataset
from motion.importers import loads_as
from motion.models.datasets import load_dataset


def recordings_of(values_by_id: dict[str, np.ndarray], channels=("x", "y")) -> list[Recording]:
    return [
        Recording(rid, channels, np.arange(len(v)) / 10.0, np.asarray(v, dtype=float))
        for rid, v in values_by_id.items()
    ]


def old_set() -> tuple[list[Recording], list[LabelledInterval], str]:
    rng = np.random.default_rng(1)
    recordings = recordings_of({f"old{i}": rng.normal(size=(12, 2)) for i in range(3)})
    labels = [LabelledInterval(r.recording_id, "old-label") for r in recordings]
    return recordings, labels, "fps = 10\npresegmented = true\n"


def new_set() -> tuple[list[Recording], list[LabelledInterval], str]:
    rng = np.random.default_rng(2)
    recordings = recordings_of({f"new{i}": rng.normal(size=(15, 2)) for i in range(4)})
    labels = [LabelledInterval(r.recording_id, "new-label") for r in recordings]
    return recordings, labels, "fps = 20\n"


def state(folder) -> tuple:
    """What a data set folder loads as: recording ids, labels, fps, presegmented."""
    dataset = load_dataset(folder)
    return (
        tuple(r.recording_id for r in dataset.recordings),
        tuple(sorted({label.label for label in dataset.labels})),
        dataset.fps,
        dataset.presegmented,
    )


def test_values_read_back_as_the_float64s_written(tmp_path):
    values = np.array([[1e-7, 12345.678901234], [-3.3e-12, 0.1], [2.0 / 3.0, 1e11]] * 4)
    write_dataset(tmp_path / "precise", recordings_of({"r": values}), None, "fps = 10\n")
    loaded = load_dataset(tmp_path / "precise").recordings[0].values
    assert np.array_equal(loaded, values)


def test_a_rewrite_replaces_the_whole_set_and_keeps_other_files(tmp_path):
    folder = tmp_path / "mine"
    write_dataset(folder, *old_set())
    (folder / "README.md").write_text("my notes")
    write_dataset(folder, *new_set())
    assert state(folder) == (("new0", "new1", "new2", "new3"), ("new-label",), 20.0, False)
    assert (folder / "README.md").read_text() == "my notes"
    assert not list(tmp_path.glob(f"{IMPORT_PREFIX}*"))


def test_a_refused_set_leaves_the_earlier_one_whole(tmp_path):
    folder = tmp_path / "mine"
    write_dataset(folder, *old_set())
    before = state(folder)
    recordings, labels, toml = new_set()
    huge = recordings_of({"new0": np.full((15, 2), 1e13)})  # above the loader's bound
    with pytest.raises(CaptureError, match=r"mine.*1e\+?13|mine.*above|nothing was written"):
        write_dataset(folder, huge, labels[:1], toml, check=loads_as(folder))
    assert state(folder) == before
    assert not list(tmp_path.glob(f"{IMPORT_PREFIX}*"))


def test_the_importers_refusal_names_the_real_folder_not_the_staging_one(tmp_path):
    folder = tmp_path / "mine"
    bad = recordings_of({"r": np.full((12, 2), np.inf)})
    with pytest.raises(CaptureError) as refused:
        write_dataset(folder, bad, None, "fps = 10\n", check=loads_as(folder))
    assert str(folder) in str(refused.value) and IMPORT_PREFIX not in str(refused.value)
    assert "nothing was written" in str(refused.value)
    assert not folder.exists()


def _kill_at(line_number: int, folder) -> None:
    """In a forked child: write the new set over ``folder``, SIGKILLed at the
    ``line_number``-th line executed inside motion.data.writing."""
    import motion.data.writing

    target = motion.data.writing.__file__
    seen = 0

    def tracer(frame, event, arg):
        nonlocal seen
        if frame.f_code.co_filename != target:
            return None
        if event == "line":
            seen += 1
            if seen == line_number:
                os.kill(os.getpid(), signal.SIGKILL)
        return tracer

    sys.settrace(tracer)
    write_dataset(folder, *new_set())
    sys.settrace(None)
    os._exit(0)


def test_a_write_killed_at_any_point_leaves_the_old_set_or_the_new_one(tmp_path):
    """SIGKILL at every line the write executes (the trial of issue 49 killed at 51 points and
    found 8-12 mixes): afterwards the folder loads as the old set or as the new one, and the
    next write removes what the killed one left."""
    old_state = None
    outcomes = {}
    point = 0
    while True:
        point += 1
        folder = tmp_path / f"k{point}" / "mine"
        write_dataset(folder, *old_set())
        old_state = old_state or state(folder)
        child = os.fork()
        if child == 0:
            _kill_at(point, folder)
        _, status = os.waitpid(child, 0)
        killed = os.WIFSIGNALED(status)
        found = state(folder)
        new_state = (("new0", "new1", "new2", "new3"), ("new-label",), 20.0, False)
        assert found in (old_state, new_state), f"kill at line {point}: {found}"
        outcomes[point] = "old" if found == old_state else "new"
        write_dataset(folder, *new_set())  # the next import cleans up after the killed one
        assert state(folder) == new_state
        assert not list(folder.parent.glob(f"{IMPORT_PREFIX}*")), f"leftovers after {point}"
        if not killed:  # the write finished before the point: every point was tried
            break
        assert point < 2000
    assert point > 20  # the write ran through many lines, each one a kill point
    assert set(outcomes.values()) == {"old", "new"}


def test_a_write_leaves_other_imports_staging_folders_alone(tmp_path):
    """Only this folder's leftovers of gone processes are removed: not the staging folder of a
    data set whose name starts with this one's, nor one a live process is writing."""
    folder = tmp_path / "mine"
    other_set = tmp_path / f"{IMPORT_PREFIX}mine-2-{os.getpid() + 1_000_000}-0123abcd"
    live = tmp_path / f"{IMPORT_PREFIX}mine-{os.getppid()}-89abcdef"  # pytest's parent: alive
    gone = tmp_path / f"{IMPORT_PREFIX}mine-{2**22 + 12345}-00000000"  # no such process
    for staging in (other_set, live, gone):
        (staging / "mine" / "recordings").mkdir(parents=True)
    write_dataset(folder, *old_set())
    assert other_set.exists() and live.exists() and not gone.exists()
