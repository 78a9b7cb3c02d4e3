"""A damaged library never answers: one corrupted value (NaN, infinity, a value out of range,
an inconsistent member list) makes loading fail with one line naming the file, the entry and
the field, whichever way the library is opened (file, registry, pyfunc: all read it through
load_library)."""

import copy
import json

import pytest
from hypothesis import HealthCheck, given, settings
from hypothesis import strategies as st

from motion.library import LibraryError, library_from_dataset, load_library, save_library
from motion.library.cli import main as motion_cli


@pytest.fixture(scope="module")
def library_json(blocks, tmp_path_factory):
    path = save_library(
        library_from_dataset(blocks, "dmp"), tmp_path_factory.mktemp("lib") / "l.json"
    )
    return json.loads(path.read_text())


# (path into the JSON, the field name the error must carry): every number that shapes an answer
NUMERIC_FIELDS = [
    (("entries", 0, "dmp", "weights", 0, 0), "dmp.weights"),
    (("entries", 1, "dmp", "y0", 0), "dmp.y0"),
    (("entries", 1, "dmp", "goal", 1), "dmp.goal"),
    (("entries", 0, "dmp", "tau"), "dmp.tau"),
    (("entries", 0, "dmp", "duration"), "dmp.duration"),
    (("entries", 0, "dmp", "dt"), "dmp.dt"),
    (("entries", 1, "representations", "dmp", 3), "representations.dmp"),
    (("entries", 0, "hmm", "means", 0, 0), "hmm.means"),
    (("entries", 0, "hmm", "variances", 0, 1), "hmm.variances"),
    (("entries", 0, "hmm", "transmat", 0, 0), "hmm.transmat"),
    (("entries", 0, "spread", 1), "spread"),
    (("entries", 1, "threshold"), "threshold"),
    (("settings", "standardiser", "scale", 0), "standardiser.scale"),
    (("settings", "standardiser", "mean", 1), "standardiser.mean"),
    (("settings", "novelty_factor"), "novelty_factor"),
    (("settings", "feature_ridge"), "feature_ridge"),
]
OUT_OF_RANGE = {  # field -> values that are finite but cannot be right
    "dmp.tau": [0.0, -1.0],
    "dmp.duration": [0.0],
    "dmp.dt": [-0.01],
    "hmm.variances": [0.0, -1.0],
    "threshold": [-1.0],
    "standardiser.scale": [0.0],
    "novelty_factor": [0.0, -2.0],
    "feature_ridge": [-0.1],
}


def corrupted(data, path, value):
    data = copy.deepcopy(data)
    target = data
    for key in path[:-1]:
        target = target[key]
    target[path[-1]] = value
    return data


def refusal(data, tmp_path) -> str:
    file = tmp_path / "corrupt.json"
    file.write_text(json.dumps(data))
    with pytest.raises(LibraryError) as refused:
        load_library(file)
    message = str(refused.value)
    assert "\n" not in message and str(file) in message
    return message


@settings(
    max_examples=60, deadline=None, suppress_health_check=[HealthCheck.function_scoped_fixture]
)
@given(
    field=st.sampled_from(NUMERIC_FIELDS),
    bad=st.sampled_from([float("nan"), float("inf"), float("-inf"), 1e999]),
)
def test_a_non_finite_value_anywhere_is_refused(library_json, tmp_path, field, bad):
    path, name = field
    if name == "threshold" and bad == float("inf"):
        return  # an infinite threshold is a cluster that never calls anything novel: allowed
    message = refusal(corrupted(library_json, path, bad), tmp_path)
    assert name in message
    if path[0] == "entries":
        assert f"entry {path[1]}" in message


@pytest.mark.parametrize(
    ("field", "value"),
    [(f, v) for f in NUMERIC_FIELDS if f[1] in OUT_OF_RANGE for v in OUT_OF_RANGE[f[1]]],
    ids=lambda x: x[1] if isinstance(x, tuple) else str(x),
)
def test_a_value_out_of_range_is_refused(library_json, tmp_path, field, value):
    path, name = field
    assert name in refusal(corrupted(library_json, path, value), tmp_path)


def test_inconsistent_structure_is_refused(library_json, tmp_path):
    first = library_json["entries"][0]
    cases = {
        "no entries": corrupted(library_json, ("entries",), []),
        "n_basis": corrupted(library_json, ("settings", "n_basis"), 0),
        "is also in cluster": corrupted(
            library_json,
            ("entries", 1, "members"),
            [*library_json["entries"][1]["members"], first["members"][0]],
        ),
        "not among its members": corrupted(library_json, ("entries", 0, "exemplar"), "nobody"),
        "spreads for": corrupted(library_json, ("entries", 0, "spread"), first["spread"][:1]),
    }
    for expected, data in cases.items():
        assert expected in refusal(data, tmp_path), expected


def _row_dropped(data, path):
    """``data`` with the last element of the list at ``path`` removed."""
    data = copy.deepcopy(data)
    target = data
    for key in path:
        target = target[key]
    target.pop()
    return data


def test_arrays_of_the_wrong_shape_or_probabilities_that_cannot_be_are_refused(
    library_json, tmp_path
):
    """What used to pass and give recognize a traceback or a silent wrong answer (issue 37):
    a representation or HMM means of the wrong length, a negative transition probability,
    rows that do not sum to 1, a format version given as text."""
    transmat = library_json["entries"][0]["hmm"]["transmat"]
    shifted = [[p - 0.1 if i == 0 else p + 0.1 if i == 1 else p for i, p in enumerate(row)]
               for row in transmat]  # fmt: skip
    shifted[0][0] = -0.05
    shifted[0][1] = 1.05 - sum(shifted[0][2:])
    cases = {
        "representations.dmp has shape": _row_dropped(
            library_json, ("entries", 1, "representations", "dmp")
        ),
        "hmm.means has shape": corrupted(
            library_json,
            ("entries", 0, "hmm", "means"),
            [row[:-1] for row in library_json["entries"][0]["hmm"]["means"]],  # a channel less
        ),
        "hmm.transmat: probabilities must lie in [0, 1]": corrupted(
            library_json, ("entries", 0, "hmm", "transmat"), shifted
        ),
        "hmm.startprob: probabilities must sum to 1": corrupted(
            library_json,
            ("entries", 0, "hmm", "startprob"),
            [0.5 * p for p in library_json["entries"][0]["hmm"]["startprob"]],
        ),
        "format_version must be a whole number such as 2, got '2' (str)": corrupted(
            library_json, ("format_version",), "2"
        ),
    }
    for expected, data in cases.items():
        assert expected in refusal(data, tmp_path), expected


def test_show_runs_the_checks_recognize_runs(library_json, tmp_path, capsys):
    file = tmp_path / "short.json"
    file.write_text(
        json.dumps(_row_dropped(library_json, ("entries", 0, "representations", "dmp")))
    )
    assert motion_cli(["show", "--library", str(file)]) == 2
    err = capsys.readouterr().err.strip()
    assert "\n" not in err and "entry 0" in err and "representations.dmp has shape" in err


def test_the_intact_file_loads(library_json, tmp_path):
    file = tmp_path / "intact.json"
    file.write_text(json.dumps(library_json))
    assert len(load_library(file).entries) == len(library_json["entries"])


def test_the_command_refuses_a_damaged_library_in_one_line(library_json, tmp_path, capsys):
    file = tmp_path / "nan.json"
    file.write_text(
        json.dumps(
            corrupted(library_json, ("entries", 1, "representations", "dmp", 0), float("nan"))
        )
    )
    assert motion_cli(["show", "--library", str(file)]) == 2
    err = capsys.readouterr().err.strip()
    assert "\n" not in err and "entry 1" in err and "representations.dmp" in err


def test_generation_refuses_a_motion_too_long_to_allocate(library_json, tmp_path, capsys):
    file = tmp_path / "ok.json"
    file.write_text(json.dumps(library_json))
    code = motion_cli(
        ["generate", "--library", str(file), "--cluster", "0", "--duration", "1e9",
         "--output", str(tmp_path / "m.csv")]
    )  # fmt: skip
    assert code == 2
    assert "more than 1000000" in capsys.readouterr().err
    assert not (tmp_path / "m.csv").exists() or (tmp_path / "m.csv").stat().st_size == 0
