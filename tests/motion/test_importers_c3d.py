"""The C3D importer on files written with the ``c3d`` package's own writer: several frame
rates, units, occlusions short and long, unicode marker names, analog channels, and files that
are broken or truncated. (No installed package ships a sample .c3d file; the writer is the
independent reference for the format.)"""

import c3d
import numpy as np
import pytest

from motion.data.capture import CaptureError
from motion.importers import c3d_files, fill_short_gaps
from motion.models.datasets import load_dataset


def write_c3d(path, markers, *, rate=100.0, units="mm", invalid=None, analog=None):
    """A C3D file of ``markers`` ({name: (T, 3) array}); ``invalid`` {name: frame indices}
    marks occluded samples (residual -1); ``analog`` ({name: (T * per_frame,) array},
    per_frame analog samples to a point frame)."""
    names = list(markers)
    n_frames = len(next(iter(markers.values())))
    analog = analog or {}
    per_frame = len(next(iter(analog.values()))) // n_frames if analog else 0
    writer = c3d.Writer(point_rate=rate, analog_rate=rate * per_frame, point_units=units)
    # The writer pads labels by characters, not UTF-8 bytes; pad by bytes so names with
    # non-ASCII letters stay whole (the reader decodes each fixed-width label as UTF-8).
    width = max(len(name.encode()) for name in names)
    padded = "".join(name + " " * (width - len(name.encode())) for name in names)
    writer.point_group.add_str("LABELS", "Point labels.", padded, width, len(names))
    if analog:
        writer.set_analog_labels(list(analog))
    frames = []
    for k in range(n_frames):
        points = np.zeros((len(names), 5), np.float32)
        for m, name in enumerate(names):
            points[m, :3] = markers[name][k]
            if invalid and k in set(invalid.get(name, ())):
                points[m, 3] = -1
        samples = (
            np.array([a[k * per_frame : (k + 1) * per_frame] for a in analog.values()])
            if analog
            else np.zeros((0, 0))
        )
        frames.append((points, samples))
    writer.add_frames(frames)
    with open(path, "wb") as handle:
        writer.write(handle)
    return path


def reach(n_frames, start, end):
    """A smooth (T, 3) reach from ``start`` to ``end``."""
    s = (1 - np.cos(np.linspace(0, np.pi, n_frames))) / 2
    return np.asarray(start, float) + s[:, None] * (np.asarray(end, float) - start)


@pytest.mark.filterwarnings("ignore::UserWarning")  # the writer's own notes on optional params
def test_markers_rates_and_unicode_names_come_through(tmp_path):
    first = write_c3d(
        tmp_path / "reach_1.c3d",
        {"Händ": reach(60, [0, 0, 0], [300, 100, 50]), "Δelbow": reach(60, [10, 0, 0], [9, 9, 9])},
        rate=100.0,
    )
    second = write_c3d(
        tmp_path / "reach_2.c3d",
        {"Händ": reach(150, [0, 0, 0], [-200, 0, 10]), "Δelbow": reach(150, [0, 0, 0], [1, 2, 3])},
        rate=250.0,
    )
    labels = tmp_path / "labels.csv"
    labels.write_text("recording_id,label\nreach_1,forward\nreach_2,back\n")
    assert c3d_files.import_c3d([first, second], tmp_path / "out", labels=labels) == 2
    data = load_dataset(tmp_path / "out")
    assert data.channels == ("Händ_x", "Händ_y", "Händ_z", "Δelbow_x", "Δelbow_y", "Δelbow_z")
    assert data.units == "mm"
    one, two = data.recording("reach_1"), data.recording("reach_2")
    assert one.times[1] - one.times[0] == pytest.approx(0.01)
    assert two.times[1] - two.times[0] == pytest.approx(0.004)
    np.testing.assert_allclose(one.values[:, :3], reach(60, [0, 0, 0], [300, 100, 50]), atol=1e-3)
    np.testing.assert_allclose(two.values[:, 3:], reach(150, [0, 0, 0], [1, 2, 3]), atol=1e-4)
    assert [label.label for label in data.labels] == ["forward", "back"]


@pytest.mark.filterwarnings("ignore::UserWarning")
def test_short_occlusions_are_interpolated_and_a_long_one_leaves_the_marker_out(tmp_path):
    truth = reach(100, [0, 0, 0], [100, 50, 20])
    a = write_c3d(
        tmp_path / "a.c3d",
        {"wrist": truth, "hip": truth + 5, "knee": truth - 5},
        invalid={"wrist": range(40, 48), "hip": range(0, 4)},  # 0.08 s inside, 0.04 s at start
    )
    b = write_c3d(
        tmp_path / "b.c3d",
        {"wrist": truth, "hip": truth + 5, "knee": truth - 5},
        invalid={"knee": range(20, 45)},  # 0.25 s: longer than the default 0.1 s
    )
    warnings = []
    c3d_files.import_c3d([a, b], tmp_path / "out", warn=warnings.append)
    assert len(warnings) == 1 and "'knee'" in warnings[0] and "b.c3d" in warnings[0]
    assert "0.25 s" in warnings[0]
    data = load_dataset(tmp_path / "out")
    assert data.channels == ("wrist_x", "wrist_y", "wrist_z", "hip_x", "hip_y", "hip_z")
    wrist = data.recording("a").values[:, :3]
    frames = np.arange(100)
    seen = np.ones(100, bool)
    seen[40:48] = False
    expected = np.column_stack([np.interp(frames, frames[seen], truth[seen, c]) for c in range(3)])
    np.testing.assert_allclose(wrist, expected, atol=1e-3)
    assert not np.allclose(wrist[40:48], 0)  # the file's zeros were not kept
    hip = data.recording("a").values[:, 3:6]
    np.testing.assert_allclose(hip[:4], np.repeat(hip[4:5], 4, axis=0))  # held at the start

    # the same files with a longer allowed gap keep the knee
    c3d_files.import_c3d([a, b], tmp_path / "all", max_gap_s=0.3, warn=warnings.append)
    assert len(load_dataset(tmp_path / "all").channels) == 9 and len(warnings) == 1


def test_fill_short_gaps_matches_numpy_interpolation_and_reports_the_longest_gap():
    rng = np.random.default_rng(3)
    values = rng.normal(size=(30, 2))
    valid = np.ones(30, bool)
    valid[[5, 6, 7, 20]] = False
    filled, longest = fill_short_gaps(values, valid, max_gap_frames=3)
    assert longest == 3
    frames = np.arange(30)
    for c in range(2):
        np.testing.assert_allclose(filled[:, c], np.interp(frames, frames[valid], values[valid, c]))
    assert fill_short_gaps(values, valid, max_gap_frames=2) == (None, 3)
    assert fill_short_gaps(values, np.zeros(30, bool), max_gap_frames=100) == (None, 30)


@pytest.mark.filterwarnings("ignore::UserWarning")
def test_units_convert_markers_select_and_analog_is_averaged_per_frame(tmp_path):
    path_mm = write_c3d(
        tmp_path / "mm.c3d",
        {"a": reach(20, [0, 0, 0], [1000, 0, 0]), "b": reach(20, [0, 0, 0], [1, 1, 1])},
        units="mm",
        analog={"force": np.arange(80.0)},  # 4 samples per frame
    )
    path_m = write_c3d(
        tmp_path / "m.c3d",
        {"a": reach(20, [0, 0, 0], [2, 0, 0]), "b": reach(20, [0, 0, 0], [1, 1, 1])},
        units="m",
        analog={"force": np.zeros(80)},
    )
    c3d_files.import_c3d([path_mm, path_m], tmp_path / "out", markers=["a"], analog=True)
    data = load_dataset(tmp_path / "out")
    assert data.channels == ("a_x", "a_y", "a_z", "force")
    assert data.recording("m").values[-1, 0] == pytest.approx(2000.0, rel=1e-5)  # m -> mm
    np.testing.assert_allclose(
        data.recording("mm").values[:, 3], np.arange(80.0).reshape(20, 4).mean(1)
    )

    with pytest.raises(CaptureError, match=r"mm\.c3d: no marker\(s\) \['elbow'\]"):
        c3d_files.import_c3d([path_mm], tmp_path / "x", markers=["elbow"])


@pytest.mark.filterwarnings("ignore::UserWarning")
def test_broken_truncated_and_missing_files_are_one_line_and_write_nothing(tmp_path, capsys):
    good = write_c3d(tmp_path / "good.c3d", {"a": reach(400, [0, 0, 0], [1, 2, 3])})
    truncated = tmp_path / "cut.c3d"
    truncated.write_bytes(good.read_bytes()[:3000])
    garbage = tmp_path / "text.c3d"
    garbage.write_text("this is a text file, not a capture " * 40)
    out = tmp_path / "out"
    cases = {
        truncated: "truncated: the header announces 400 frames, the file holds",
        garbage: "not a readable C3D file",
        tmp_path / "missing.c3d": "no such file",
        tmp_path: "is a folder",
    }
    for bad, message in cases.items():
        assert c3d_files.main([str(out), str(good), str(bad)]) == 1
        err = capsys.readouterr().err
        assert err.count("\n") == 1 and str(bad) in err and message in err, err
        assert not out.exists()
    for gap in ("inf", "nan", "-1"):  # an OverflowError's traceback on fd983e9
        assert c3d_files.main([str(out), str(good), "--max-gap", gap]) == 1
        err = capsys.readouterr().err
        assert err.count("\n") == 1 and "--max-gap must be a finite number" in err, err
        assert not out.exists()


@pytest.mark.filterwarnings("ignore::UserWarning")
def test_a_new_import_replaces_the_old_set_whole(tmp_path):
    files = [
        write_c3d(tmp_path / f"t{k}.c3d", {"a": reach(30, [0, 0, 0], [k, 1, 1])}) for k in range(3)
    ]
    labels = tmp_path / "labels.csv"
    labels.write_text("recording_id,label\nt0,x\nt1,x\nt2,y\n")
    c3d_files.import_c3d(files, tmp_path / "out", labels=labels)
    c3d_files.import_c3d(files[:1], tmp_path / "out")  # fewer recordings and no labels now
    data = load_dataset(tmp_path / "out")
    assert [r.recording_id for r in data.recordings] == ["t0"] and not data.labels
    assert sorted(p.name for p in (tmp_path / "out").iterdir()) == ["dataset.toml", "recordings"]
    probe = tmp_path / "probe"
    probe.mkdir()  # the recordings folder has the permissions any new folder gets (the umask)
    assert (tmp_path / "out" / "recordings").stat().st_mode == probe.stat().st_mode
