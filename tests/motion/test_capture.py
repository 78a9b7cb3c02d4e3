"""Loading and validating the capture format: good data loads, every bad file gets an error that
names the file, the line and the problem."""

import numpy as np
import pytest

from motion.data.capture import CaptureError, list_datasets
from motion.models.datasets import dataset_tables, load_dataset


def make_dataset(root, files: dict[str, str], toml: str | None = "fps = 10\n", labels=None):
    folder = root / "set"
    (folder / "recordings").mkdir(parents=True)
    for name, text in files.items():
        (folder / "recordings" / name).write_text(text)
    if toml is not None:
        (folder / "dataset.toml").write_text(toml)
    if labels is not None:
        (folder / "labels.csv").write_text(labels)
    return folder


GOOD = "x,y\n0,0\n1,1\n2,2\n"


def test_blocks_loads_with_labels_and_defaults(blocks):
    assert len(blocks.recordings) == 24
    assert blocks.channels == ("y", "z")
    assert blocks.fps == 30
    assert len(blocks.labels) == 24
    assert sorted({label.label for label in blocks.labels}) == ["LR", "LRt", "RL", "RLt"]
    first = blocks.recordings[0]
    assert np.allclose(np.diff(first.times), 1 / 30)
    assert blocks.defaults["dmp"]["n_basis"] == 10


def test_time_column_is_used_and_removed(tmp_path):
    folder = make_dataset(tmp_path, {"a.csv": "t,x\n0.0,1\n0.5,2\n1.5,3\n"}, toml=None)
    recording = load_dataset(folder).recordings[0]
    assert recording.channels == ("x",)
    assert recording.times.tolist() == [0.0, 0.5, 1.5]


def test_list_datasets_finds_only_capture_folders(tmp_path):
    make_dataset(tmp_path, {"a.csv": GOOD})
    (tmp_path / "not_a_dataset").mkdir()
    assert list_datasets(tmp_path) == ["set"]
    assert list_datasets(tmp_path / "missing") == []


@pytest.mark.parametrize(
    "text, where, what",
    [
        ("", "a.csv", "empty"),
        ("x,y\n", "a.csv", "header only"),
        ("x,y\n1,2\n", "a.csv", "one frame"),
        ("1,2\n3,4\n5,6\n", "a.csv:1", "missing header"),
        ("x,y\n1,2\n3,nan\n", "a.csv:3", "NaN/Inf"),
        ("x,y\n1,2\n3,inf\n", "a.csv:3", "NaN/Inf"),
        ("x,y\n1,2\n3,abc\n4,5\n", "a.csv:3", "'abc', not a number"),
        ("x,y\n1,2\n3\n4,5\n", "a.csv:3", "1 cells, but the header has 2"),
        ("x;y\n1;2\n3;4\n", "a.csv:1", "looks ';'-separated"),  # wrong delimiter: one column "x;y"
        ("x,x\n1,2\n3,4\n", "a.csv:1", "duplicate"),
        ("t,x\n0,1\n1,2\n1,3\n", "a.csv:4", "strictly increase"),
        ("t,x\n0,1\n2,2\n1,3\n", "a.csv:4", "strictly increase"),
        ("t,x\n0,1\n1e-300,2\n1,3\n", "a.csv:3", "is the time column in seconds"),
        ("x,y\n1,2\n3,1e300\n", "a.csv:3", "distances would overflow"),
    ],
)
def test_bad_recording_is_named_with_line(tmp_path, text, where, what):
    folder = make_dataset(tmp_path, {"a.csv": text})
    with pytest.raises(CaptureError) as error:
        load_dataset(folder)
    message = str(error.value)
    assert where in message
    assert what in message


def test_channels_must_agree_between_recordings(tmp_path):
    folder = make_dataset(tmp_path, {"a.csv": GOOD, "b.csv": "x,z\n0,0\n1,1\n"})
    with pytest.raises(CaptureError, match=r"b\.csv: channels \['x', 'z'\] differ"):
        load_dataset(folder)


def test_frame_times_need_t_or_fps(tmp_path):
    folder = make_dataset(tmp_path, {"a.csv": GOOD}, toml=None)
    with pytest.raises(CaptureError, match=r"a\.csv: no 't' column and no fps"):
        load_dataset(folder)


@pytest.mark.parametrize(
    "toml, what",
    [
        ("fps = -3\n", "fps must be a positive number"),
        ("fps = [\n", "not valid TOML"),
        ("fsp = 30\n", "unknown setting"),
        ("fps = 1e300\n", "above 100000 frames per second"),
        # a default the pipeline would silently ignore: a misspelling, another model's setting
        ("[defaults]\nn_bais = 8\n", r"\[defaults\] n_bais = 8 is not .*did you mean 'n_basis'"),
        ("[defaults.hmm]\nn_basis = 8\n", r"\[defaults.hmm\] n_basis = 8 is not"),
        ("[defaults]\nthreshold = 'big'\n", r"\[defaults\] threshold must be a number"),
        # a value the setting refuses (the bounds of motion.settings)
        ("[defaults]\ndamping = 1.5\n", r"\[defaults\] damping must be >= 0.5, < 1, got 1.5"),
        ("[defaults.dmp]\nn_basis = 2.5\n", r"\[defaults.dmp\] n_basis must be a whole number"),
        ("[defaults.dmp]\ninit = 'best'\n", r"init must be one of 'k-means\+\+', 'random'"),
        ("[defaults.hmm]\nsquared = 1\n", r"\[defaults.hmm\] squared = 1 is not a setting"),
        (
            "[defaults]\npreference = 'high'\n",
            r"'high' is not 'median', 'min', 'silhouette', 'merged' or a number",
        ),
        ("[defaults]\ndmp = 3\n", r"\[defaults.dmp\] must be a table"),
        # a text that would travel into every event log, MLflow run and the report
        pytest.param(
            f"description = '{'x' * 10_001}'\n",
            "description is 10,001 characters, at most 10,000",
            id="a-10001-character-description",
        ),
        ("units = 3\n", "units must be text"),
    ],
)
def test_bad_settings(tmp_path, toml, what):
    folder = make_dataset(tmp_path, {"a.csv": GOOD}, toml=toml)
    with pytest.raises(CaptureError, match=what) as error:
        load_dataset(folder)
    assert "dataset.toml" in str(error.value)


def test_every_setting_can_be_a_data_set_default(tmp_path):
    """Each field of every settings class a table covers is accepted there with a value other
    than the library default, and comes back from the settings' resolution."""
    for table, classes in dataset_tables().items():
        model = table.partition(".")[2] or None
        for cls in classes:
            for name in cls.names():
                default = getattr(cls, name)
                meta = cls.field_info(name).metadata
                if isinstance(default, bool):
                    value = not default
                elif meta["choices"]:
                    value = next(c for c in meta["choices"] if c != default)
                elif name == "preference":
                    value = "-1.5"
                else:
                    value = {"damping": 0.75, "band": 0.2}.get(name, default + 1)
                key = name if model is None else f"{model}.{name}"
                text = f"fps = 10\n[{table}]\n{name} = {value!r}\n".replace("'", '"')
                text = text.replace("True", "true").replace("False", "false")
                folder = make_dataset(
                    tmp_path / f"{table}-{cls.__name__}-{name}", {"a.csv": GOOD}, toml=text
                )
                dataset = load_dataset(folder)
                resolved = cls.resolve(dataset.defaults, model)
                expected = float(value) if name == "preference" else value  # parsed once
                assert getattr(resolved, name) == expected, key


@pytest.mark.parametrize(
    "labels, where, what",
    [
        ("recording_id,label\nzzz,A\n", "labels.csv:2", "unknown recording 'zzz'"),
        ("id,label\na,A\n", "labels.csv:1", "header must be"),
        ("recording_id,label\na,\n", "labels.csv:2", "empty label"),
        ("recording_id,start,end,label\na,1,0.5,A\n", "labels.csv:2", "not after start"),
        ("recording_id,label\na,A\na,B\n", "labels.csv:3", "'B' here and 'A' on line 2"),
    ],
)
def test_bad_labels(tmp_path, labels, where, what):
    folder = make_dataset(tmp_path, {"a.csv": GOOD}, labels=labels)
    with pytest.raises(CaptureError) as error:
        load_dataset(folder)
    assert where in str(error.value) and what in str(error.value)


def test_utf8_with_byte_order_mark_loads_like_plain_utf8(tmp_path):
    """Excel's "CSV UTF-8" starts every file with a byte-order mark."""
    folder = make_dataset(tmp_path, {"a.csv": GOOD, "b.csv": GOOD})
    bom = b"\xef\xbb\xbf"
    (folder / "recordings" / "b.csv").write_bytes(bom + GOOD.encode())
    (folder / "labels.csv").write_bytes(bom + b"recording_id,label\na,A\nb,B\n")
    dataset = load_dataset(folder)
    assert [r.channels for r in dataset.recordings] == [("x", "y"), ("x", "y")]
    assert [label.label for label in dataset.labels] == ["A", "B"]


@pytest.mark.parametrize(
    "data, what",
    [
        ("x,y\n0,0\n1,1\n".encode("utf-16"), "a.csv: the file is UTF-16 text"),
        ("x,y\n0,0\n1,1\n2,caf\u00e9\n".encode("latin-1"), "a.csv:4: byte 0xe9"),
    ],
)
def test_other_encodings_are_named(tmp_path, data, what):
    folder = make_dataset(tmp_path, {"a.csv": GOOD})
    (folder / "recordings" / "a.csv").write_bytes(data)
    with pytest.raises(CaptureError, match=what):
        load_dataset(folder)


@pytest.mark.parametrize("which", ["recording", "labels"])
def test_a_file_that_resolves_outside_the_data_set_is_refused_without_its_content(tmp_path, which):
    secret = tmp_path / "outside" / "secret.csv"
    secret.parent.mkdir()
    secret.write_text("x,y\nSECRET-LINE,1\n")
    folder = make_dataset(tmp_path, {"a.csv": GOOD})
    link = folder / "recordings" / "b.csv" if which == "recording" else folder / "labels.csv"
    link.symlink_to(secret)
    with pytest.raises(CaptureError) as error:
        load_dataset(folder)
    message = str(error.value)
    assert str(link) in message and "outside the data set folder" in message
    assert "SECRET" not in message


def test_a_link_inside_the_data_set_folder_is_read(tmp_path):
    folder = make_dataset(tmp_path, {"a.csv": GOOD})
    (folder / "recordings" / "b.csv").symlink_to(folder / "recordings" / "a.csv")
    assert [r.recording_id for r in load_dataset(folder).recordings] == ["a", "b"]


def test_a_huge_bad_cell_is_quoted_as_a_bounded_excerpt(tmp_path):
    folder = make_dataset(tmp_path, {"a.csv": "x,y\n0,0\n1," + "z" * 100_000 + "\n"})
    with pytest.raises(CaptureError) as error:
        load_dataset(folder)
    message = str(error.value)
    assert "a.csv:3: column 'y' holds 'zzz" in message and "100,000 characters" in message
    assert len(message) < 400
