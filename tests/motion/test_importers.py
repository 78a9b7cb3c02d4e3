"""The UEA .ts importer: the real NATOPS files, and malformed files that get a clear error."""

import subprocess
import sys
from pathlib import Path

import numpy as np
import pytest

from motion import importers
from motion.data.capture import CaptureError
from motion.importers.uea import import_ts, main, read_ts
from motion.models.datasets import load_dataset
from tests.conftest import SHARED_DATA_DIR

NATOPS = SHARED_DATA_DIR / "natops"

HEADER = (
    "@problemName X\n@timeStamps false\n@univariate false\n@dimensions 2\n"
    "@equalLength true\n@classLabel true a b\n@data\n"
)


def test_natops_imports_as_360_labelled_gestures(tmp_path):
    count = import_ts([NATOPS / "NATOPS_TRAIN.ts", NATOPS / "NATOPS_TEST.ts"], tmp_path / "natops")
    assert count == 360
    dataset = load_dataset(tmp_path / "natops")
    assert dataset.presegmented
    assert len(dataset.channels) == 24
    assert dataset.channels[:3] == ("hand_tip_left_x", "hand_tip_left_y", "hand_tip_left_z")
    assert {r.n_frames for r in dataset.recordings} == {51}
    classes = [label.label for label in dataset.labels]
    assert sorted(set(classes)) == ["1.0", "2.0", "3.0", "4.0", "5.0", "6.0"]
    assert all(classes.count(c) == 60 for c in set(classes))
    # the first value of the first case, as in the file
    first = dataset.recording("NATOPS_TRAIN_001")
    assert first.values[0, 0] == pytest.approx(-0.372758)
    cases, _ = read_ts(NATOPS / "NATOPS_TRAIN.ts")
    assert np.allclose(first.values, cases[0].values, atol=1e-6)


@pytest.mark.parametrize(
    "body, where, what",
    [
        ("", "x.ts", "empty"),
        ("@problemName X\n1,2:3,4:a\n", "x.ts:2", "expected a @keyword"),
        ("@problemName X\n@dimensions 2\n", "x.ts", "no @data"),
        (HEADER, "x.ts", "no cases"),
        (HEADER + "1,2,3:4,5,6:a\n1,2:3:b\n", "x.ts:9", "different lengths"),
        (HEADER + "1,2,3:4,5,6\n", "x.ts:8", "1 dimensions, the header says 2"),
        (HEADER + "1,x,3:4,5,6:a\n", "x.ts:8", "'x', not a number"),
        (HEADER + "1,?,3:4,5,6:a\n", "x.ts:8", "'?', not a number"),
        (HEADER + "1,nan,3:4,5,6:a\n", "x.ts:8", "NaN"),
        (HEADER + "1;2;3:4;5;6:a\n", "x.ts:8", "not a number"),
        (HEADER + "1:4:a\n", "x.ts:8", "at least two frames"),
        (HEADER.replace("@timeStamps false", "@timeStamps true"), "x.ts", "not supported"),
    ],
)
def test_malformed_ts_files_are_refused_with_file_and_line(tmp_path, body, where, what):
    path = tmp_path / "x.ts"
    path.write_text(body)
    with pytest.raises(CaptureError) as error:
        read_ts(path)
    assert where in str(error.value) and what in str(error.value)


def test_command_line_reports_errors_without_a_traceback(tmp_path, capsys):
    bad = tmp_path / "x.ts"
    bad.write_text(HEADER + "1,x:4,5:a\n")
    assert main([str(tmp_path / "out"), str(bad)]) == 1
    assert "x.ts:8" in capsys.readouterr().err
    assert not (tmp_path / "out").exists()  # nothing half-written
    good = tmp_path / "good.ts"
    good.write_text(HEADER + "1,2,3:4,5,6:a\n7,8,9:1,2,3:b\n")
    assert main([str(tmp_path / "out"), str(good), "--channels", "p,q", "--fps", "10"]) == 0
    dataset = load_dataset(tmp_path / "out")
    assert dataset.channels == ("p", "q") and dataset.fps == 10
    assert [label.label for label in dataset.labels] == ["a", "b"]


IMPORTERS_ON_A_MISSING_INPUT = {
    "csv_folder": lambda out, missing: [out, missing],
    "uea": lambda out, missing: [out, missing],
    "bvh_files": lambda out, missing: [out, missing],
    "lasa": lambda out, missing: [out, missing],
    "c3d_files": lambda out, missing: [out, missing],
    "ros_bags": lambda out, missing: [out, missing, "--topic", "/joint_states"],
    "lerobot": lambda out, missing: [out, missing],
}


@pytest.mark.parametrize("name", sorted(IMPORTERS_ON_A_MISSING_INPUT))
def test_every_importer_names_a_missing_input_in_one_line(tmp_path, name):
    """In a fresh process, as a user runs it: exit 1, one line on stderr naming the input,
    no traceback, nothing written."""
    missing, out = tmp_path / "not-there.input", tmp_path / "out"
    argv = IMPORTERS_ON_A_MISSING_INPUT[name](str(out), str(missing))
    done = subprocess.run(
        [sys.executable, "-m", f"motion.importers.{name}", *argv],
        capture_output=True,
        text=True,
        timeout=120,
    )
    assert done.returncode == 1, done.stderr
    assert done.stderr.count("\n") == 1 and str(missing) in done.stderr, done.stderr
    assert "Traceback" not in done.stderr and not out.exists()


def test_every_importer_module_is_in_the_missing_input_test():
    modules = {p.stem for p in Path(importers.__file__).parent.glob("*.py")} - {"__init__"}
    assert modules == set(IMPORTERS_ON_A_MISSING_INPUT)


@pytest.mark.parametrize(
    "name, files, fps, n, n_frames, n_classes",
    [
        ("racketsports", ["RacketSports_TRAIN.ts", "RacketSports_TEST.ts"], 10, 303, 30, 4),
        ("gunpoint", ["GunPoint_TRAIN.ts", "GunPoint_TEST.ts"], 30, 200, 150, 2),
    ],
)
def test_the_other_shared_uea_sets_import_whole(tmp_path, name, files, fps, n, n_frames, n_classes):
    paths = [SHARED_DATA_DIR / name / f for f in files]
    assert import_ts(paths, tmp_path / name, fps=fps) == n
    dataset = load_dataset(tmp_path / name)
    assert {r.n_frames for r in dataset.recordings} == {n_frames}
    assert len({label.label for label in dataset.labels}) == n_classes
    assert dataset.fps == fps


def test_a_per_class_sample_is_seeded_and_balanced(tmp_path):
    """The PenDigits sample of its README: 30 cases of each digit, numpy default_rng(0)."""
    source = [SHARED_DATA_DIR / "pendigits" / "PenDigits.ts"]
    assert import_ts(source, tmp_path / "a", fps=8, per_class=30, seed=0) == 300
    import_ts(source, tmp_path / "b", fps=8, per_class=30, seed=0)
    import_ts(source, tmp_path / "c", fps=8, per_class=30, seed=1)
    ids = {k: (tmp_path / k / "labels.csv").read_text() for k in "abc"}
    assert ids["a"] == ids["b"] != ids["c"]
    dataset = load_dataset(tmp_path / "a")
    classes = [label.label for label in dataset.labels]
    assert sorted(set(classes)) == [str(d) for d in range(10)]
    assert all(classes.count(c) == 30 for c in set(classes))
    assert {r.n_frames for r in dataset.recordings} == {8}
    with pytest.raises(CaptureError, match="class '0' has .* fewer than --per-class 5000"):
        import_ts(source, tmp_path / "d", fps=8, per_class=5000)
    assert not (tmp_path / "d").exists()
