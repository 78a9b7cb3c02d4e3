"""The `motion` command (console script of motion/library/cli.py): recognize, generate, show, and
the one-line errors it gives instead of tracebacks."""

import subprocess
import sys

import numpy as np
import pandas as pd
import pytest

from motion.data import blocks as blocks_generator
from motion.data.writing import write_dataset
from motion.library import library_from_dataset, save_library
from motion.library.cli import main


@pytest.fixture(scope="module")
def library_file(blocks, tmp_path_factory):
    return save_library(
        library_from_dataset(blocks, "dmp"), tmp_path_factory.mktemp("lib") / "b.json"
    )


@pytest.fixture(scope="module")
def new_recordings(tmp_path_factory):
    recordings, labels = blocks_generator.generate(8)
    folder = tmp_path_factory.mktemp("new")
    write_dataset(folder, recordings[:8], labels[:8])  # no 't' column: the library's fps
    truth = {label.recording_id: label.label for label in labels}
    return sorted((folder / "recordings").glob("*.csv")), truth


def test_recognize_writes_one_row_per_segment(library_file, new_recordings, tmp_path):
    paths, truth = new_recordings
    out = tmp_path / "out.csv"
    # the console script as a user runs it, in its own process
    done = subprocess.run(
        [
            sys.executable,
            "-m",
            "resources.motion_command",  # what the installed `motion` script runs
            "recognize",
            "--library",
            str(library_file),
            "--output",
            str(out),
            *map(str, paths),
        ],
        capture_output=True,
        text=True,
        check=False,
    )
    assert done.returncode == 0, done.stderr
    table = pd.read_csv(out)
    assert {"recording_id", "segment", "cluster", "exemplar", "distance", "novel"} <= set(table)
    assert len(table) == len(paths)
    assert list(table["label"]) == [truth[r] for r in table["recording_id"]]
    assert not table["novel"].any()
    assert "8 segment(s) from 8 recording(s), 0 novel" in done.stderr


def test_generate_and_show(library_file, tmp_path, capsys):
    out = tmp_path / "motion.csv"
    assert (
        main(
            [
                "generate",
                "--library",
                str(library_file),
                "--cluster",
                "1",
                "--goal",
                "0.05,0.1",
                "--duration",
                "2",
                "--output",
                str(out),
            ]
        )
        == 0
    )
    motion = pd.read_csv(out)
    assert list(motion.columns) == ["t", "y", "z"]
    assert motion["t"].iloc[-1] == pytest.approx(2.0, abs=0.05)
    assert abs(motion["y"].iloc[-1] - 0.05) < 0.01 and abs(motion["z"].iloc[-1] - 0.1) < 0.01
    assert main(["show", "--library", str(library_file)]) == 0
    assert "library of 'blocks' (dmp)" in capsys.readouterr().out


@pytest.mark.parametrize(
    "arguments, message",
    [
        (["show", "--library", "nowhere.json"], "nowhere.json: no such library file"),
        (["generate", "--cluster", "9"], "no cluster 9 in the library"),
        (["generate", "--cluster", "0", "--goal", "1"], "--goal '1': needs 2 finite value"),
        (["generate", "--cluster", "0", "--start", "a,b"], "not comma-separated numbers"),
        (["generate", "--cluster", "0", "--start", "1e300,0"], "above 1e+12 in magnitude"),
        (["generate", "--cluster", "0", "--duration", "1e-9"], "a motion of 1 frame(s)"),
        (["generate", "--cluster", "0", "--dt", "10"], "a motion of 1 frame(s)"),
        (["recognize", "missing.csv"], "missing.csv"),
        (["recognize", "x.csv", "--fps", "nan"], "--fps nan: a frame rate must be a finite"),
        (["recognize", "x.csv", "--fps", "-30"], "--fps -30: a frame rate must be a finite"),
        (["recognize", "x.csv", "--fps", "inf"], "--fps inf: a frame rate must be a finite"),
    ],
)
def test_errors_are_one_line_naming_the_problem(library_file, arguments, message, capsys):
    if arguments[0] != "show":
        arguments = [arguments[0], "--library", str(library_file), *arguments[1:]]
    assert main(arguments) == 2
    err = capsys.readouterr().err
    assert message in err and "Traceback" not in err and len(err.strip().splitlines()) == 1


def test_a_recording_with_other_channels_is_named(library_file, tmp_path, capsys):
    other = tmp_path / "other.csv"
    other.write_text("t,x,y\n" + "".join(f"{k / 30},{k},0\n" for k in range(40)))
    assert main(["recognize", "--library", str(library_file), str(other)]) == 2
    assert "other.csv: recording other: channels ['x', 'y'] are not the library's" in (
        capsys.readouterr().err
    )


def test_motion_cli_itself_reads_files_only(capsys):
    """A models:/ URI needs MLflow, which motion/ never imports: motion.library.cli says where to
    go."""
    assert main(["show", "--library", "models:/motion-blocks-dmp/latest"]) == 2
    assert "resources.motion_command" in capsys.readouterr().err


def test_channels_in_another_order_are_reordered_by_name(library_file, new_recordings, tmp_path):
    paths, _ = new_recordings
    table = pd.read_csv(paths[0])
    swapped = tmp_path / paths[0].name
    table[list(reversed(table.columns))].to_csv(swapped, index=False)
    assert list(pd.read_csv(swapped).columns) != list(table.columns)
    as_given, reordered = tmp_path / "given.csv", tmp_path / "reordered.csv"
    assert (
        main(
            ["recognize", "--library", str(library_file), "--output", str(as_given), str(paths[0])]
        )
        == 0
    )
    assert (
        main(
            ["recognize", "--library", str(library_file), "--output", str(reordered), str(swapped)]
        )
        == 0
    )
    pd.testing.assert_frame_equal(pd.read_csv(as_given), pd.read_csv(reordered))


def test_a_long_recording_shows_progress(
    library_file, new_recordings, tmp_path, capsys, monkeypatch
):
    import motion.library.cli

    paths, _ = new_recordings
    arguments = ["recognize", "--library", str(library_file), "--output", str(tmp_path / "o.csv")]
    bar = f"motion recognize {paths[0].name}"
    monkeypatch.setattr(
        motion.library.cli, "LONG_RECORDING_FRAMES", 10
    )  # every recording is long now
    assert main([*arguments, str(paths[0])]) == 0
    err = capsys.readouterr().err
    assert bar in err and "segment" in err
    monkeypatch.setattr(motion.library.cli, "LONG_RECORDING_FRAMES", 10**9)
    assert main([*arguments, str(paths[0])]) == 0
    assert bar not in capsys.readouterr().err


def test_a_registry_uri_against_a_missing_sqlite_store_creates_nothing(tmp_path):
    """MLflow would create an empty store there and then find no model (issue 37)."""
    import os

    missing = tmp_path / "nowhere" / "mlflow.db"
    done = subprocess.run(
        [sys.executable, "-m", "resources.motion_command", "show", "--library",
         "models:/motion-blocks-dmp/latest"],
        capture_output=True,
        text=True,
        check=False,
        env={**os.environ, "MLFLOW_TRACKING_URI": f"sqlite:///{missing}"},
    )  # fmt: skip
    assert done.returncode == 2, done.stderr
    assert f"names the SQLite store {missing}, which does not exist" in done.stderr
    assert len(done.stderr.strip().splitlines()) == 1
    assert not missing.exists() and not missing.parent.exists()


def test_a_recording_at_another_frame_rate_is_resampled_and_said(
    library_file, new_recordings, tmp_path, capsys
):
    """Issue 49: the same motion at 300 fps (the library's data: 30) gave 'no motion found' or
    another cluster, silently. Now it is resampled to 30 fps, in one line on stderr, and gets
    the 30 fps recording's answer, its frames counted in the recording as given."""
    from motion.data.capture import read_recording_csv
    from motion.library import load_library

    source = new_recordings[0][0]
    library = load_library(library_file)
    at_30 = read_recording_csv(source, library.settings.fps)
    fine_times = np.arange(0, at_30.times[-1] + 1e-9, 1 / 300)
    fine = np.column_stack([np.interp(fine_times, at_30.times, c) for c in at_30.values.T])
    fast = tmp_path / "fast.csv"
    pd.DataFrame({"t": fine_times, "y": fine[:, 0], "z": fine[:, 1]}).to_csv(fast, index=False)

    same, other = tmp_path / "same.csv", tmp_path / "other.csv"
    assert (
        main(["recognize", "--library", str(library_file), "--output", str(same), str(source)]) == 0
    )
    assert (
        main(["recognize", "--library", str(library_file), "--output", str(other), str(fast)]) == 0
    )
    err = capsys.readouterr().err
    assert "fast.csv: recording fast: 300 fps, the library's data were 30 fps: resampled" in err
    expected, found = pd.read_csv(same), pd.read_csv(other)
    assert found["cluster"].tolist() == expected["cluster"].tolist()
    assert np.allclose(found["start_frame"], expected["start_frame"] * 10, atol=10)


def test_levels_and_a_library_built_at_a_chosen_level(blocks, tmp_path, capsys):
    """Issue 48: the levels a data set's sweep finds stable, and its library at one of them
    (`motion build --clusters K`), without the pipeline."""
    assert main(["levels", str(blocks.path), "--model", "trajectory", "--top", "3"]) == 0
    out = capsys.readouterr().out
    assert "blocks · trajectory: 24 segments" in out and "n_clusters" in out
    rows = [line.split() for line in out.splitlines()[2:5]]
    assert rows[0][0] == "4"  # the four motion types: the widest level
    library_file = tmp_path / "two.json"
    command = ["build", str(blocks.path), "--model", "trajectory", "--clusters", "2"]
    assert main([*command, "--output", str(library_file)]) == 0
    assert "library of 2 clusters (blocks, trajectory)" in capsys.readouterr().out
    assert main(["show", "--library", str(library_file)]) == 0
    assert main([*command[:-2], "--clusters", "99", "--output", str(library_file)]) == 2
    assert "--clusters 99: the data set has 24 segments" in capsys.readouterr().err
