"""The exemplar library: building, the file format, recognition of new recordings, novelty,
and the errors a robotics user meets."""

import json
import time
from dataclasses import replace

import numpy as np
import pandas as pd
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from motion.data import blocks as blocks_generator
from motion.data.segmentation import SegmentationSettings, segment_dataset
from motion.library import (
    FORMAT_VERSION,
    LibraryError,
    library_from_dataset,
    load_library,
    recognize,
    recordings_from_frames,
    save_library,
)
from motion.library.serving import (
    LibraryPredictor,
    RequestTimedOut,
    RequestTooLarge,
    frame_table,
    max_frames_setting,
)
from motion.models.dmp.primitive import feature_matrix, fit_dmp
from motion.settings import SERVE_MAX_FRAMES
from motion.similarity.matrices import negative_euclidean


@pytest.fixture(scope="module")
def dmp_library(blocks):
    return library_from_dataset(blocks, "dmp")


@pytest.fixture(scope="module")
def hmm_library(blocks):
    return library_from_dataset(blocks, "hmm")


def _truth(labels):
    return {label.recording_id: label.label for label in labels}


@pytest.mark.parametrize("seed", [2, 3])
def test_new_blocks_recordings_come_back_in_their_motion_types_cluster(dmp_library, seed):
    recordings, labels = blocks_generator.generate(seed)
    table = recognize(dmp_library, recordings)
    assert len(table) == len(recordings)  # one move per recording, found by the segmentation
    truth = _truth(labels)
    assert list(table["label"]) == [truth[r] for r in table["recording_id"]]
    assert not table["novel"].any()
    assert (table["hmm_cluster"] == table["cluster"]).all()  # the exemplar HMMs agree


def test_the_library_holds_the_ap_clusters_of_the_blocks(dmp_library, blocks):
    assert [e.label for e in dmp_library.entries] and len(dmp_library.entries) == 4
    assert sorted(e.label for e in dmp_library.entries) == ["LR", "LRt", "RL", "RLt"]
    for entry in dmp_library.entries:
        assert entry.exemplar in entry.members and len(entry.members) == 6


def test_dmp_distances_are_the_papers_similarity(dmp_library, blocks):
    """The spread and the recognition distance equal -S of the clustering (independent: the
    similarity computed from scratch), and an exemplar is recognised as itself at distance 0."""
    segments = segment_dataset(blocks, SegmentationSettings())
    S = negative_euclidean(feature_matrix([fit_dmp(s.times, s.values) for s in segments]))
    index = {s.segment_id: i for i, s in enumerate(segments)}
    for entry in dmp_library.entries:
        e = index[entry.exemplar]
        expected = [-S[index[m], e] if m != entry.exemplar else 0.0 for m in entry.members]
        np.testing.assert_allclose(entry.spread, expected, atol=1e-12)
        recording = blocks.recording(entry.exemplar.split("#")[0])
        row = recognize(dmp_library, [recording]).iloc[0]
        assert row["cluster"] == entry.cluster and row["distance"] == pytest.approx(0, abs=1e-9)


def test_an_hmm_library_recognises_each_exemplar_as_itself(hmm_library, blocks):
    for entry in hmm_library.entries:
        row = recognize(hmm_library, [blocks.recording(entry.exemplar.split("#")[0])]).iloc[0]
        assert row["cluster"] == entry.cluster
        assert row["distance"] == pytest.approx(0, abs=1e-9)  # same fit, same seed
        assert not row["novel"]


@pytest.mark.parametrize("held_out", ["LRt", "RLt"])
def test_a_motion_type_the_library_never_saw_comes_back_novel(blocks, held_out):
    truth = _truth(blocks.labels)
    library = library_from_dataset(
        blocks, "dmp", recording_ids=[r for r, label in truth.items() if label != held_out]
    )
    unseen = [r for r in blocks.recordings if truth[r.recording_id] == held_out]
    table = recognize(library, unseen)
    # measured: 5 of 6 for both (the sixth 1.94 and 1.86 x the reach, the threshold is 2x)
    assert table["novel"].sum() >= 4


def test_the_file_round_trips_exactly(dmp_library, hmm_library, tmp_path, blocks):
    recordings, _ = blocks_generator.generate(4)
    for library in (dmp_library, hmm_library):
        path = save_library(library, tmp_path / f"{library.model}.json")
        loaded = load_library(path)
        pd.testing.assert_frame_equal(recognize(loaded, recordings), recognize(library, recordings))
        assert json.loads(path.read_text())["format_version"] == FORMAT_VERSION


def test_a_file_of_another_version_or_no_library_is_refused(dmp_library, tmp_path):
    data = json.loads(save_library(dmp_library, tmp_path / "lib.json").read_text())
    data["format_version"] = FORMAT_VERSION + 1
    (tmp_path / "future.json").write_text(json.dumps(data))
    with pytest.raises(
        LibraryError,
        match=rf"future.json: library format version {FORMAT_VERSION + 1}.*reads version "
        rf"{FORMAT_VERSION}",
    ):
        load_library(tmp_path / "future.json")
    (tmp_path / "other.json").write_text('{"weights": [1, 2]}')
    with pytest.raises(LibraryError, match="other.json: not a motion library"):
        load_library(tmp_path / "other.json")
    (tmp_path / "broken.json").write_text('{"format": "motion-li')
    with pytest.raises(LibraryError, match="broken.json: not a motion library"):
        load_library(tmp_path / "broken.json")
    del data["entries"]
    data["format_version"] = FORMAT_VERSION
    (tmp_path / "damaged.json").write_text(json.dumps(data))
    with pytest.raises(LibraryError, match="damaged.json: damaged library file"):
        load_library(tmp_path / "damaged.json")


def test_recordings_the_library_cannot_treat_are_refused_by_name(dmp_library, blocks):
    recording = blocks.recordings[0]
    other = replace(recording, channels=("y", "w"), recording_id="other")
    with pytest.raises(LibraryError, match=r"other: channels .*missing \['z'\], extra \['w'\]"):
        recognize(dmp_library, [other])
    # the library's names in another order: put in order by name, the same answer
    swapped = replace(recording, channels=("z", "y"), values=recording.values[:, ::-1])
    pd.testing.assert_frame_equal(
        recognize(dmp_library, [swapped]), recognize(dmp_library, [recording])
    )
    values = recording.values.copy()
    values[7, 1] = np.nan
    with pytest.raises(LibraryError, match="withnan: frame 7 is not finite"):
        recognize(dmp_library, [replace(recording, values=values, recording_id="withnan")])
    frames = frame_table([recording]).drop(columns=["z"])
    with pytest.raises(LibraryError, match=r"lacks column\(s\) \['z'\]"):
        recordings_from_frames(frames, dmp_library.channels)
    # frames without their recording's id were dropped by pandas' groupby (issue 49)
    frames = frame_table([recording, replace(recording, recording_id="second")])
    frames.loc[[5, 7], "recording_id"] = None
    with pytest.raises(
        LibraryError, match="2 frame.s. have no recording_id .null., the first at row 5"
    ):
        recordings_from_frames(frames, dmp_library.channels)


def test_a_recording_without_motion_gives_no_row(dmp_library, blocks):
    still = replace(blocks.recordings[0], values=np.zeros_like(blocks.recordings[0].values))
    assert recognize(dmp_library, [still]).empty


@settings(max_examples=8, deadline=None)
@given(st.permutations(range(6)))
def test_permuting_the_recordings_permutes_the_rows(dmp_library, order):
    recordings, _ = blocks_generator.generate(5)
    recordings = recordings[:6]
    straight = recognize(dmp_library, recordings).set_index("segment")
    permuted = recognize(dmp_library, [recordings[i] for i in order]).set_index("segment")
    assert list(permuted.index) == [recordings[i].recording_id + "#0" for i in order]
    pd.testing.assert_frame_equal(permuted.loc[straight.index], straight)


def test_the_pyfunc_predictor_takes_a_frame_table(dmp_library):
    recordings, labels = blocks_generator.generate(6)
    predicted = LibraryPredictor(dmp_library).predict(frame_table(recordings))
    truth = _truth(labels)
    assert list(predicted["label"]) == [truth[r] for r in predicted["recording_id"]]
    assert predicted["label"].map(type).eq(str).all()


def test_hmm_samples_are_most_likely_under_their_own_exemplar(hmm_library):
    from motion.models.hmm.gaussian_hmm import log_likelihoods

    hmms = [e.hmm for e in hmm_library.entries]
    standardise = hmm_library.settings.standardiser
    for entry in hmm_library.entries:
        motion = hmm_library.sample(entry.cluster, n_frames=60, seed=1)
        assert motion.shape == (60, 2) and np.all(np.isfinite(motion))
        scores = log_likelihoods(hmms, standardise(motion)[None])[0]
        assert int(np.argmax(scores)) == entry.cluster


def test_a_first_order_library_recognises_with_first_order_features(blocks, tmp_path):
    """[defaults.dmp] canonical = first-order: the library's features, its file and the
    features of a new recording all use the first-order phase (an older file without the key
    reads as the paper's second-order one)."""
    first = replace(blocks, defaults={**blocks.defaults, "dmp": {"canonical": "first-order"}})
    library = library_from_dataset(first, "dmp")
    assert library.settings.dmp.canonical == "first-order"
    segments = segment_dataset(first, SegmentationSettings())
    direct = feature_matrix(
        [
            fit_dmp(
                s.times, s.values, n_basis=library.settings.dmp.n_basis, canonical="first-order"
            )
            for s in segments
        ]
    )
    exemplar = next(e for e in library.entries)
    ids = [s.segment_id for s in segments]
    assert np.allclose(exemplar.representations["dmp"], direct[ids.index(exemplar.exemplar)])
    path = save_library(library, tmp_path / "first.json")
    assert load_library(path).settings.dmp.canonical == "first-order"
    recordings, _ = blocks_generator.generate(2)
    pd.testing.assert_frame_equal(
        recognize(load_library(path), recordings), recognize(library, recordings)
    )
    data = json.loads(path.read_text())
    del data["settings"]["canonical"]
    path.write_text(json.dumps(data))
    assert load_library(path).settings.dmp.canonical == "second-order"


def test_recognising_with_a_dmp_library_loads_neither_scikit_learn_nor_mlflow(
    dmp_library, blocks_path, tmp_path
):
    """What a robot needs to recognise motions by DMP: numpy, scipy, pandas, the motion package;
    not scikit-learn (nor hmmlearn, which imports it), MLflow or Dagster."""
    import subprocess
    import sys

    from tests.conftest import PROJECT_DIR

    save_library(dmp_library, tmp_path / "blocks-dmp.json")
    recording = sorted((blocks_path / "recordings").glob("*.csv"))[0]
    code = (
        "import sys\n"
        "from motion.data.capture import read_recording_csv\n"
        "from motion.library import load_library, recognize\n"
        f"library = load_library({str(tmp_path / 'blocks-dmp.json')!r})\n"
        f"recording = read_recording_csv({str(recording)!r}, library.settings.fps)\n"
        "table = recognize(library, [recording])\n"
        "assert len(table) > 0\n"
        "print(sorted({m.split('.')[0] for m in sys.modules} & "
        "{'sklearn', 'sklearn_extra', 'hmmlearn', 'mlflow', 'dagster'}))\n"
    )
    done = subprocess.run(
        [sys.executable, "-c", code], cwd=PROJECT_DIR, capture_output=True, text=True, timeout=300
    )
    assert done.returncode == 0, done.stderr
    assert done.stdout.strip() == "[]"


def test_a_recording_of_ten_thousand_channels_is_refused_in_a_short_line(dmp_library):
    """The message names the first channels and how many more, not every one (issue 37)."""
    from motion.data.capture import Recording

    channels = tuple(f"c{i}" for i in range(10_000))
    recording = Recording("wide", channels, np.arange(5) / 30, np.zeros((5, 10_000)))
    with pytest.raises(LibraryError) as refused:
        recognize(dmp_library, [recording])
    message = str(refused.value)
    assert "recording wide: channels ['c0', 'c1'" in message and "9,988 more" in message
    assert len(message) < 600


def test_the_predictor_refuses_what_the_command_refuses(dmp_library, blocks):
    """The served model's checks are the CLI's (issue 37): values too large, one frame, no
    motion at all, each a LibraryError (HTTP 400 from the server) in the CLI's words."""
    frames = frame_table(blocks.recordings[:1])
    predictor = LibraryPredictor(dmp_library)
    huge = frames.copy()
    huge[["y", "z"]] *= 1e300
    with pytest.raises(LibraryError, match="above 1e\\+12 in magnitude"):
        predictor.predict(huge)
    with pytest.raises(LibraryError, match="only one frame; a motion needs at least two"):
        predictor.predict(frames.iloc[:1])
    still = frames.copy()
    still[["y", "z"]] = 0.25
    with pytest.raises(LibraryError, match="no motion found"):
        predictor.predict(still)


def test_the_predictor_answers_in_strict_json(dmp_library, blocks):
    """A library that learnt no threshold (no cluster with two members: infinity) answers
    ``None`` there, so that its JSON has no ``Infinity`` (issue 37)."""
    unlearnt = replace(
        dmp_library,
        entries=tuple(replace(e, threshold=float("inf")) for e in dmp_library.entries),
    )
    table = LibraryPredictor(unlearnt).predict(frame_table(blocks.recordings[:3]))
    assert table["threshold"].isna().all() and not table["novel"].any()
    text = json.dumps(table.to_dict(orient="records"), allow_nan=False)  # raises on Infinity
    assert '"threshold": null' in text
    finite = LibraryPredictor(dmp_library).predict(frame_table(blocks.recordings[:3]))
    assert finite["threshold"].dtype.kind == "f"  # untouched where every value is finite


def test_the_predictor_refuses_too_many_frames_and_stops_at_its_deadline(dmp_library, blocks):
    frames = frame_table(blocks.recordings[:3])
    with pytest.raises(RequestTooLarge, match=f"holds {len(frames):,} frames, above the limit"):
        LibraryPredictor(dmp_library, max_frames=len(frames) - 1).predict(frames)
    assert len(LibraryPredictor(dmp_library, max_frames=len(frames)).predict(frames)) == 3
    # a deadline already past: recognition stops after the first segment
    with pytest.raises(RequestTimedOut, match=r"after 1 segment\(s\), 1 of 3 recording"):
        LibraryPredictor(dmp_library).predict(frames, deadline=time.monotonic() - 1)


def test_the_frame_limit_setting(monkeypatch):
    monkeypatch.setenv("MOTION_SERVE_MAX_FRAMES", "1234")
    assert max_frames_setting() == 1234
    monkeypatch.setenv("MOTION_SERVE_MAX_FRAMES", "")
    assert max_frames_setting() == SERVE_MAX_FRAMES
    monkeypatch.setenv("MOTION_SERVE_MAX_FRAMES", "lots")
    with pytest.raises(LibraryError, match="'lots' is not a whole number"):
        max_frames_setting()
