"""A rocket library file damaged in any field of its stored transform (the kernels, the scaler,
the PCA, the settings that shape the features) is refused in one line or answers as the intact
one: never a crash, never a silent other answer (issue 49: a features_per_dilation of
[11, 5, 3, 3, 2, -1] corrupted memory; NaN biases put everything in cluster 0)."""

import copy
import json

import numpy as np
import pandas as pd
import pytest
from hypothesis import HealthCheck, given, settings
from hypothesis import strategies as st

from motion.library import LibraryError, library_from_dataset, load_library, recognize, save_library


@pytest.fixture(scope="module")
def rocket_library(blocks, tmp_path_factory):
    """The intact file's JSON and its answers on four of the recordings."""
    path = save_library(
        library_from_dataset(blocks, "rocket"), tmp_path_factory.mktemp("rocket") / "l.json"
    )
    recordings = blocks.recordings[:4]
    answers = recognize(load_library(path), recordings)
    return json.loads(path.read_text()), recordings, answers


KERNEL_INTEGERS = ("channels_per_combination", "channel_indices", "dilations")
DAMAGE = [float("nan"), float("inf"), -float("inf"), True, "3", 2.5, -1, 2**31, 2_000_000_000]


def _mutations(data: dict):
    """(description, function) pairs, each damaging one field of a copy of ``data``."""
    transform = data["settings"]["transforms"]["rocket"]
    found = []
    for name in (*KERNEL_INTEGERS, "features_per_dilation", "biases"):
        found.append(("kernels", name))
    for name in ("feature_mean", "feature_scale", "pca_mean", "components"):
        found.append(("", name))
    assert all(
        (transform["kernels"] if where else transform)[name] is not None for where, name in found
    )
    return found


@given(data=st.data())
@settings(
    max_examples=40, deadline=None, suppress_health_check=[HealthCheck.function_scoped_fixture]
)
def test_a_damaged_transform_field_is_refused_or_changes_nothing(rocket_library, tmp_path, data):
    intact, recordings, answers = rocket_library
    library = copy.deepcopy(intact)
    transform = library["settings"]["transforms"]["rocket"]
    where, name = data.draw(st.sampled_from(_mutations(intact)), label="field")
    holder = transform["kernels"] if where else transform
    values = holder[name]
    how = data.draw(st.sampled_from(["value", "drop", "append", "swap"]), label="how")
    if name == "components":  # a matrix: damage one row
        row = data.draw(st.integers(0, len(values) - 1), label="row")
        values = values[row]
    index = data.draw(st.integers(0, len(values) - 1), label="index")
    if how == "value":
        values[index] = data.draw(st.sampled_from(DAMAGE), label="damage")
    elif how == "drop":
        values.pop(index)
    elif how == "append":
        values.append(values[index])
    else:  # two entries exchanged: the same sum, another layout (the double free of issue 49)
        other = data.draw(st.integers(0, len(values) - 1), label="other")
        values[index], values[other] = values[other], values[index]
    path = tmp_path / "damaged.json"
    path.write_text(json.dumps(library))
    try:
        loaded = load_library(path)
    except LibraryError as error:  # the digest, else the field's own check
        assert "\n" not in str(error) and "rocket" in str(error)
    else:
        pd.testing.assert_frame_equal(recognize(loaded, recordings), answers)
    # without the digests (a file written before them, or edited on purpose): every field's
    # own check, then recognition that runs (a damage it cannot see, e.g. two kernel channels
    # swapped, is a valid transform with other answers)
    del library["settings"]["transform_digests"]
    path.write_text(json.dumps(library))
    try:
        loaded = load_library(path)
    except LibraryError as error:
        assert "\n" not in str(error) and "transforms.rocket" in str(error)
        return
    table = recognize(loaded, recordings)
    assert len(table) == len(answers) and np.isfinite(table["distance"]).all()


@pytest.mark.parametrize(
    "change, what",
    [
        (lambda s: s["model_settings"]["rocket"].__setitem__("n_frames", 200), "fitted on 50"),
        (lambda s: s["model_settings"]["rocket"].__setitem__("n_frames", 9), "fitted on 50"),
        (
            lambda s: s["transforms"]["rocket"]["kernels"].__setitem__(
                "features_per_dilation", [11, 5, 3, 3, 2, -1]
            ),
            "features_per_dilation",
        ),
        (lambda s: s["standardiser"].__setitem__("mean", [0.1]), "standardiser.mean: shape"),
        (lambda s: s["transforms"]["rocket"].__setitem__("feature_mean", True), "feature_mean"),
        (
            lambda s: s["transforms"]["rocket"]["kernels"]["biases"].reverse(),
            "does not match its digest",
        ),
        (
            lambda s: [s["transforms"]["rocket"].pop("n_frames"), s.pop("transform_digests")],
            None,
        ),  # a file of before either was kept: still loads, the same answers
    ],
)
def test_the_trials_damages_are_refused_by_name(rocket_library, tmp_path, change, what):
    library = copy.deepcopy(rocket_library[0])
    change(library["settings"])
    if what not in (None, "does not match its digest"):  # the field's own check, not the digest
        library["settings"].pop("transform_digests")
    path = tmp_path / "damaged.json"
    path.write_text(json.dumps(library))
    if what is None:
        loaded = load_library(path)
        recordings, answers = rocket_library[1:]
        pd.testing.assert_frame_equal(recognize(loaded, recordings), answers)
        return
    with pytest.raises(LibraryError, match=what):
        load_library(path)


def test_the_kernels_dilations_are_minirockets_for_the_stored_frames(rocket_library):
    from sktime.transformations.rocket._minirocket_multi_numba import _fit_dilations

    transform = rocket_library[0]["settings"]["transforms"]["rocket"]
    dilations, per_dilation = _fit_dilations(
        transform["n_frames"], len(transform["kernels"]["biases"]), 32
    )
    assert transform["kernels"]["dilations"] == dilations.tolist()
    assert transform["kernels"]["features_per_dilation"] == per_dilation.tolist()
    assert np.isfinite(transform["kernels"]["biases"]).all()
