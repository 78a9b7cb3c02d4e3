"""The LASA, CSV-folder and BVH importers: real files where we have them, and malformed files
that must get a clear error naming the file and the line (or the place in a .mat file)."""

import re

import numpy as np
import pytest
import scipy.io

from motion.data.capture import CaptureError
from motion.importers import bvh_files, csv_folder, lasa
from motion.models.datasets import load_dataset
from tests.conftest import DATA_DIR

# ---------------------------------------------------------------- LASA


def _lasa_struct(starts, n=50, nan=False):
    """A .mat 'demos' cell array shaped like the LASA files: 1 x K structs with pos (2, n)."""
    dtype = [("pos", "O"), ("t", "O"), ("vel", "O"), ("acc", "O"), ("dt", "O")]
    demos = np.empty((1, len(starts)), dtype=object)
    for k, start in enumerate(starts):
        s = np.linspace(1, 0, n)
        pos = np.vstack([start[0] * s, start[1] * s + np.sin(np.pi * s)])
        if nan:
            pos[0, 3] = np.nan
        t = np.linspace(0.5, 2.5, n)[None, :]
        demo = np.zeros((1, 1), dtype=dtype)
        demo[0, 0] = (pos, t, np.zeros_like(pos), np.zeros_like(pos), np.array([[0.04]]))
        demos[0, k] = demo
    return demos


def _write_mat(path, demos):
    scipy.io.savemat(path, {"dt": np.array([[0.04]]), "demos": demos})


def test_lasa_files_import_with_shapes_as_labels_and_multi_models_apart(tmp_path):
    mats = tmp_path / "mats"
    mats.mkdir()
    _write_mat(mats / "Angle.mat", _lasa_struct([(-40, 0)] * 3))
    _write_mat(mats / "Sine.mat", _lasa_struct([(30, 5)] * 2))
    # two patterns: three demonstrations start near (28, 0), two near (-20, -1)
    _write_mat(
        mats / "Multi_Models_1.mat",
        _lasa_struct([(28, 0), (29, 1), (28, -0.5), (-20, -1), (-21, -1)]),
    )
    count = lasa.import_lasa(mats, tmp_path / "lasa", tmp_path / "multi")
    assert count == 5
    single = load_dataset(tmp_path / "lasa")
    assert [r.recording_id for r in single.recordings] == [
        "Angle_1",
        "Angle_2",
        "Angle_3",
        "Sine_1",
        "Sine_2",
    ]
    assert [label.label for label in single.labels] == ["Angle"] * 3 + ["Sine"] * 2
    assert single.presegmented and single.units == "mm" and single.channels == ("x", "y")
    first = single.recording("Angle_1")
    assert first.times[0] == 0 and first.times[-1] == pytest.approx(2.0)  # shifted to start at 0
    assert first.values[0] == pytest.approx([-40, 0], abs=1e-6)
    multi = load_dataset(tmp_path / "multi")
    assert [label.label for label in multi.labels] == [
        "Multi_Models_1.a",
        "Multi_Models_1.a",
        "Multi_Models_1.a",
        "Multi_Models_1.b",
        "Multi_Models_1.b",
    ]
    assert "derived from the data" in (tmp_path / "multi" / "PROVENANCE.md").read_text()


def test_the_committed_lasa_data_set_is_the_26_shapes_by_7_demonstrations():
    dataset = load_dataset(DATA_DIR / "lasa")
    labels = [label.label for label in dataset.labels]
    assert len(dataset.recordings) == 182 and len(set(labels)) == 26
    assert all(labels.count(shape) == 7 for shape in set(labels))
    assert not any(shape.startswith("Multi_Models") for shape in labels)
    # every LASA demonstration ends at the origin (the shared goal)
    ends = np.array([r.values[-1] for r in dataset.recordings])
    assert np.abs(ends).max() < 1e-6
    multi = load_dataset(DATA_DIR / "lasa_multi")
    assert len(multi.recordings) == 28
    assert len({label.label for label in multi.labels}) == 9


@pytest.mark.parametrize(
    "make, what",
    [
        (lambda p: p.write_bytes(b""), "not a readable MATLAB .mat file"),
        (lambda p: p.write_text("pos,t\n1,2\n"), "not a readable MATLAB .mat file"),
        (lambda p: scipy.io.savemat(p, {"dt": 1.0}), "no 'demos' variable (found ['dt'])"),
        (lambda p: scipy.io.savemat(p, {"demos": np.empty((1, 0), dtype=object)}), "empty"),
        (lambda p: _write_mat(p, _lasa_struct([(1, 1)], nan=True)), "demos{1} holds NaN"),
        (lambda p: _write_mat(p, _lasa_struct([(1, 1), (2, 2)], n=1)), "demos{1} has 1 frame"),
    ],
)
def test_malformed_lasa_files_are_refused_with_file_and_place(tmp_path, make, what):
    path = tmp_path / "Bad.mat"
    make(path)
    with pytest.raises(CaptureError) as error:
        lasa.read_lasa_mat(path)
    assert str(path) in str(error.value) and what in str(error.value)


def test_lasa_positions_and_times_must_agree(tmp_path):
    demos = _lasa_struct([(1, 1), (2, 2)])
    demos[0, 1]["t"][0, 0] = demos[0, 1]["t"][0, 0][:, :-1]  # one time stamp short
    _write_mat(tmp_path / "Bad.mat", demos)
    with pytest.raises(CaptureError, match=r"Bad.mat: demos\{2\}.t has 49 time stamps for 50"):
        lasa.read_lasa_mat(tmp_path / "Bad.mat")
    demos = _lasa_struct([(1, 1)])
    demos[0, 0]["pos"][0, 0] = np.array([["a", "b"]])
    _write_mat(tmp_path / "Text.mat", demos)
    with pytest.raises(CaptureError, match="Text.mat: demos"):
        lasa.read_lasa_mat(tmp_path / "Text.mat")


def test_lasa_command_line_writes_nothing_on_a_bad_file(tmp_path, capsys):
    mats = tmp_path / "mats"
    mats.mkdir()
    _write_mat(mats / "Angle.mat", _lasa_struct([(-40, 0)] * 2))
    (mats / "Zbad.mat").write_text("garbage")
    assert lasa.main([str(tmp_path / "out"), str(mats)]) == 1
    assert "Zbad.mat" in capsys.readouterr().err
    assert not (tmp_path / "out").exists()


# ---------------------------------------------------------------- CSV folder

GOOD = "time;px;py\n0.0;1;2\n0.1;1.5;2.5\n0.2;2;3\n"


def test_csv_folder_with_its_own_delimiter_time_column_and_labels(tmp_path):
    source = tmp_path / "mine"
    source.mkdir()
    (source / "b.csv").write_text(GOOD)
    (source / "a.csv").write_text(GOOD.replace("1.5", "1.25"))
    (source / "labels.csv").write_text("recording_id,label\na,reach\nb,wave\n")
    count = csv_folder.import_csv_folder(
        source, tmp_path / "out", time_column="time", delimiter=";", presegmented=True
    )
    assert count == 2
    dataset = load_dataset(tmp_path / "out")
    assert dataset.channels == ("px", "py") and dataset.presegmented
    assert dataset.recording("a").values[1, 0] == pytest.approx(1.25)
    assert dataset.recording("b").times == pytest.approx([0, 0.1, 0.2])
    assert [(label.recording_id, label.label) for label in dataset.labels] == [
        ("a", "reach"),
        ("b", "wave"),
    ]


@pytest.mark.parametrize(
    "body, where, what",
    [
        ("", "x.csv", "file is empty"),
        ("px,py\n", "x.csv", "header only"),
        ("px;py\n1;2\n3;4\n", "x.csv:1", "looks ';'-separated"),
        ("px,py\n1,2\n3\n", "x.csv:3", "1 cells, but the header has 2"),
        ("1,2\n3,4\n", "x.csv:1", "missing header"),
        ("px,py\n1,2\n3,abc\n", "x.csv:3", "'abc', not a number"),
        ("px,py\n1,2\n3,nan\n", "x.csv:3", "NaN/Inf"),
        ("px,py\n1,2\n", "x.csv", "only one frame"),
        ("t,px\n0,1\n0,2\n", "x.csv:3", "strictly increase"),
    ],
)
def test_malformed_csv_recordings_are_refused_with_file_and_line(tmp_path, body, where, what):
    source = tmp_path / "in"
    source.mkdir()
    (source / "x.csv").write_text(body)
    with pytest.raises(CaptureError) as error:
        csv_folder.import_csv_folder(source, tmp_path / "out", fps=10)
    assert where in str(error.value) and what in str(error.value)
    assert not (tmp_path / "out").exists()


def test_csv_folder_refuses_differing_channels_and_unknown_labels(tmp_path, capsys):
    source = tmp_path / "in"
    source.mkdir()
    (source / "a.csv").write_text("px,py\n1,2\n3,4\n")
    (source / "b.csv").write_text("px,pz\n1,2\n3,4\n")
    with pytest.raises(CaptureError, match=r"b.csv:1: channels \['px', 'pz'\] differ"):
        csv_folder.read_csv_folder(source, fps=10)
    (source / "b.csv").write_text("px,py\n1,2\n3,4\n")
    (source / "labels.csv").write_text("recording_id,label\na,x\nc,y\n")
    assert csv_folder.main([str(tmp_path / "out"), str(source), "--fps", "10"]) == 1
    assert "labels.csv:3: unknown recording 'c'" in capsys.readouterr().err
    assert not (tmp_path / "out").exists()


# ---------------------------------------------------------------- BVH

BVH = """HIERARCHY
ROOT Hips
{
  OFFSET 0 0 0
  CHANNELS 6 Xposition Yposition Zposition Zrotation Xrotation Yrotation
  JOINT LeftArm
  {
    OFFSET 5 0 0
    CHANNELS 3 Zrotation Xrotation Yrotation
    End Site
    {
      OFFSET 5 0 0
    }
  }
}
MOTION
Frames: 3
Frame Time: 0.01
0 90 0 10 20 179 1 2 3
0 91 0 11 21 -179 2 3 4
0 92 0 12 22 -177 3 4 5
"""
FIRST_FRAME_LINE = 19


def test_bvh_joint_angles_become_unwrapped_channels(tmp_path):
    (tmp_path / "walk.bvh").write_text(BVH)
    recording = bvh_files.read_bvh(tmp_path / "walk.bvh")
    assert recording.channels == (
        "hips_zrotation",
        "hips_xrotation",
        "hips_yrotation",
        "leftarm_zrotation",
        "leftarm_xrotation",
        "leftarm_yrotation",
    )
    assert recording.times == pytest.approx([0, 0.01, 0.02])
    # 179 -> -179 is a 2-degree step, not a 358-degree one
    assert recording.values[:, 2] == pytest.approx([179, 181, 183])
    with_positions = bvh_files.read_bvh(tmp_path / "walk.bvh", positions=True)
    assert with_positions.channels[:3] == ("hips_xposition", "hips_yposition", "hips_zposition")
    assert with_positions.values[:, 1] == pytest.approx([90, 91, 92])

    (tmp_path / "labels.csv").write_text("recording_id,label\nwalk,walking\n")
    count = bvh_files.import_bvh(
        [tmp_path / "walk.bvh"], tmp_path / "out", labels=tmp_path / "labels.csv"
    )
    dataset = load_dataset(tmp_path / "out")
    assert count == 1 and dataset.presegmented and dataset.units == "deg"
    assert dataset.labels[0].label == "walking"
    assert dataset.recording("walk").values == pytest.approx(recording.values, abs=1e-6)


def _frames(text: str) -> str:
    return BVH.split("Frame Time: 0.01\n")[0] + "Frame Time: 0.01\n" + text


@pytest.mark.parametrize(
    "body, where, what",
    [
        ("", "x.bvh", "file is empty"),
        ("MOTION\nFrames: 1\n", "x.bvh:1", "expected 'HIERARCHY'"),
        (BVH.split("MOTION")[0], "x.bvh", "no MOTION section"),
        (_frames("0,90,0,10,20,179,1,2,3\n"), f"x.bvh:{FIRST_FRAME_LINE}", "9 channels"),
        (_frames("0 90 0 10 20 179 1 2 3\n0 90 0\n"), f"x.bvh:{FIRST_FRAME_LINE + 1}", "3 values"),
        (_frames("0 90 0 10 20 abc 1 2 3\n"), f"x.bvh:{FIRST_FRAME_LINE}", "'abc'"),
        (_frames("0 90 0 10 20 nan 1 2 3\n"), f"x.bvh:{FIRST_FRAME_LINE}", "NaN"),
        (_frames("0 90 0 10 20 1 1 2 3\n" * 2), "x.bvh:17", "says 3 frames, found 2"),
        (BVH.replace("Frame Time: 0.01", "Frame Time: fast"), "x.bvh:18", "not a number"),
        (BVH.replace("Frames: 3", "Frames: 1").split("0 91")[0], "x.bvh", "at least two"),
    ],
)
def test_malformed_bvh_files_are_refused_with_file_and_line(tmp_path, body, where, what):
    path = tmp_path / "x.bvh"
    path.write_text(body)
    with pytest.raises(CaptureError) as error:
        bvh_files.read_bvh(path)
    assert where in str(error.value) and what in str(error.value)


def test_bvh_files_of_different_skeletons_are_refused(tmp_path, capsys):
    (tmp_path / "a.bvh").write_text(BVH)
    (tmp_path / "b.bvh").write_text(BVH.replace("LeftArm", "RightArm"))
    code = bvh_files.main([str(tmp_path / "out"), str(tmp_path / "a.bvh"), str(tmp_path / "b.bvh")])
    assert code == 1
    err = capsys.readouterr().err
    assert "b.bvh: channels" in err and "differ from" in err and "in a.bvh" in err
    assert not (tmp_path / "out").exists()


@pytest.mark.parametrize(
    "body, fps, what",
    [
        ("x,y\n" + "0,0\n1,1e13\n" * 6, 30, "above 1e+12 in magnitude"),
        ("x,y\n" + "0,0\n1,1\n" * 6, float("nan"), "--fps nan: must be a number of frames"),
        ("x,y\n" + "0,0\n1,1\n" * 6, 1e9, "--fps 1e+09: must be a number of frames"),
        ("x,\n" + "0,0\n1,1\n" * 6, 30, "a.csv"),  # an empty channel name
    ],
)
def test_an_import_the_pipeline_would_refuse_keeps_the_good_set(tmp_path, body, fps, what):
    """Issue 49: importers succeeded on what the pipeline then refused, and replaced a good
    data set with an unusable one. Now the staged set is loaded by the pipeline's loader first."""
    good, bad = tmp_path / "good", tmp_path / "bad"
    good.mkdir()
    bad.mkdir()
    (good / "a.csv").write_text("x,y\n" + "0,0\n1,1\n" * 6)
    (bad / "a.csv").write_text(body)
    out = tmp_path / "out"
    csv_folder.import_csv_folder(good, out, fps=30)
    before = sorted((p.name, p.read_bytes()) for p in out.rglob("*") if p.is_file())
    with pytest.raises(CaptureError, match=re.escape(what)):
        csv_folder.import_csv_folder(bad, out, fps=fps)
    assert sorted((p.name, p.read_bytes()) for p in out.rglob("*") if p.is_file()) == before
    assert sorted(p.name for p in tmp_path.iterdir()) == ["bad", "good", "out"]
