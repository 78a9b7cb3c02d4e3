"""Real data is messy: one bad segment must not break a data set. Each test builds a small
data set of its own and runs the pipeline in-process on it."""

import os

import dagster as dg
import numpy as np
import pytest

from motion.data.capture import LabelledInterval, Recording
from motion.data.writing import write_dataset
from pipelines.definitions import ASSETS, CHECKS
from resources.ap_messages import APMessageStore
from resources.mlflow_tracking import MLflowTracking
from resources.stored_values import StoredValues
from tests.conftest import mlflow_store

N_CHANNELS = 55  # joint angles of a mocap skeleton
N_FRAMES = 30


def gesture(kind: int, rng: np.random.Generator) -> np.ndarray:
    """A 30-frame, 55-channel motion of one of three kinds with person-to-person variation."""
    t = np.linspace(0, 1, N_FRAMES)[:, None]
    phase = np.arange(N_CHANNELS)[None, :] / N_CHANNELS
    shape = np.sin(2 * np.pi * (kind + 1) * t + 2 * np.pi * phase)
    return shape * (1 + 0.05 * rng.normal()) + 0.02 * rng.normal(size=shape.shape)


def held_pose(kind: int, rng: np.random.Generator) -> np.ndarray:
    """The same kind of motion as the tracker reported it after losing the markers: two poses,
    each held for many frames (fewer distinct frames than the HMM has states)."""
    motion = gesture(kind, rng)
    return np.where(np.arange(N_FRAMES)[:, None] < N_FRAMES // 2, motion[0], motion[-1])


def run_on(tmp_path, recordings, labels, selection, run_config=None):
    root = tmp_path / "data"
    write_dataset(root / "mocap", recordings, labels, "fps = 30\npresegmented = true\n")
    previous = os.environ.get("MOTION_DATA_DIR")
    os.environ["MOTION_DATA_DIR"] = str(root)
    instance = dg.DagsterInstance.ephemeral()
    instance.add_dynamic_partitions("datasets", ["mocap"])
    try:
        return dg.materialize(
            [*ASSETS, *CHECKS],
            selection=selection,
            partition_key="mocap",
            resources={
                "mlflow": MLflowTracking(tracking_uri=mlflow_store(tmp_path)),
                "ap_messages": APMessageStore(base_dir=str(tmp_path / "messages")),
                "io_manager": StoredValues(base_dir=str(tmp_path / "storage")),
            },
            instance=instance,
            raise_on_error=False,
            run_config=run_config,
        ), instance
    finally:
        if previous is None:
            os.environ.pop("MOTION_DATA_DIR")
        else:
            os.environ["MOTION_DATA_DIR"] = previous


def check_result(result, name):
    return next(
        e.asset_check_evaluation_data
        for e in result.all_events
        if e.event_type_value == "ASSET_CHECK_EVALUATION"
        and e.asset_check_evaluation_data.check_name == name
    )


@pytest.fixture(scope="module")
def mocap_with_held_poses(tmp_path_factory):
    rng = np.random.default_rng(0)
    recordings, labels = [], []
    for number in range(18):
        kind = number % 3
        held = number in (4, 11)
        values = held_pose(kind, rng) if held else gesture(kind, rng)
        recording_id = f"rec{number:02d}"
        times = np.arange(N_FRAMES) / 30.0
        channels = tuple(f"joint{c:02d}" for c in range(N_CHANNELS))
        recordings.append(Recording(recording_id, channels, times, values))
        labels.append(LabelledInterval(recording_id, f"kind{kind}"))
    selection = ["capture", "segments", "hmm_models", "hmm_similarity", "ap_hmm", "experiments_hmm"]
    return run_on(tmp_path_factory.mktemp("held"), recordings, labels, selection)


# six tiny segments: the experiments' true-K AP merges down to K and spectral clustering's kNN
# graph falls apart, each with its warning; the test is about the HMM fits
@pytest.mark.filterwarnings("ignore:no preference gives exactly")
@pytest.mark.filterwarnings("ignore:Graph is not fully connected")
def test_a_collapsing_hmm_fit_does_not_stop_the_hmm_branch(mocap_with_held_poses):
    result, _ = mocap_with_held_poses
    assert result.success
    models = result.output_for_node("hmm_models")
    fallback = [i for i, m in enumerate(models) if m.collapsed_states]
    assert fallback == [4, 11]  # the held poses, and only they
    assert all(m.n_states < 5 for i, m in enumerate(models) if i in fallback)
    assert result.output_for_node("ap_hmm").labels.shape == (18,)  # every segment clustered


def test_fallback_fits_are_named_in_metadata_and_check(mocap_with_held_poses):
    result, _ = mocap_with_held_poses
    materialization = next(
        e.materialization
        for e in result.all_events
        if e.event_type_value == "ASSET_MATERIALIZATION"
        and e.asset_key.to_user_string() == "hmm_models"
    )
    named = materialization.metadata["fallback_fits"].value
    assert set(named) == {"rec04", "rec11"}
    check = check_result(result, "hmm_fits_are_as_configured")
    assert not check.passed and check.severity == dg.AssetCheckSeverity.WARN
    assert "rec04: " in check.metadata["segments"].value
    assert "states (collapsed with [5" in check.metadata["segments"].value
    notes = result.output_for_node("experiments_hmm").notes  # what the report says
    assert len(notes) == 1 and "2 of 18 hmm models are not fitted as configured" in notes[0]
    assert "rec04, rec11" in notes[0]


def recordings_of(values_by_id: dict[str, np.ndarray]) -> list[Recording]:
    channels = tuple(f"joint{c:02d}" for c in range(N_CHANNELS))
    times = np.arange(N_FRAMES) / 30.0
    return [Recording(rid, channels, times, values) for rid, values in values_by_id.items()]


def test_identical_recordings_are_named_and_how_ties_break_is_said(tmp_path):
    rng = np.random.default_rng(1)
    values = {f"rec{n:02d}": gesture(n % 3, rng) for n in range(9)}
    values["rec09"] = values["rec01"].copy()  # exported twice
    values["rec10"] = values["rec05"].copy()
    labels = [LabelledInterval(rid, f"kind{int(rid[3:]) % 3}") for rid in values]
    labels[9], labels[10] = LabelledInterval("rec09", "kind1"), LabelledInterval("rec10", "kind2")
    result, _ = run_on(
        tmp_path,
        recordings_of(values),
        labels,
        ["capture", "segments", "dmp_models", "dmp_similarity"],
    )
    assert result.success
    duplicates = check_result(result, "recordings_are_distinct")
    assert not duplicates.passed and duplicates.severity == dg.AssetCheckSeverity.WARN
    assert duplicates.metadata["identical_groups"].value == "rec01, rec09; rec05, rec10"
    twins = check_result(result, "dmp_similarity_has_no_identical_segments")
    assert not twins.passed and twins.metadata["identical_pairs"].value == 2
    assert twins.metadata["first_pairs"].value == "rec01=rec09, rec05=rec10"


# the experiments ask AP and K-means for the data set's 2 labels among identical segments: both
# say they cannot (the warnings a user sees in the run log); this test is about that data set
@pytest.mark.filterwarnings("ignore:no preference gives exactly 2 clusters")
@pytest.mark.filterwarnings("ignore:Number of distinct clusters")
def test_a_data_set_of_identical_segments_is_one_group(tmp_path):
    """Degenerate but valid: nothing to cluster. Every step runs and says so."""
    one = gesture(0, np.random.default_rng(2))
    values = {f"rec{n:02d}": one.copy() for n in range(8)}
    labels = [LabelledInterval(rid, "a" if n < 4 else "b") for n, rid in enumerate(values)]
    result, instance = run_on(tmp_path, recordings_of(values), labels, None)
    assert result.success, [e.step_key for e in result.all_events if e.is_step_failure]
    ap = result.output_for_node("ap_dmp")
    assert ap.n_clusters == 1 and ap.converged and ap.labels.tolist() == [0] * 8
    sweep = result.output_for_node("preference_sweep_dmp")
    assert sweep.table["n_clusters"].tolist() == [1]
    assert sweep.median.n_clusters == sweep.min.n_clusters == 1
    messages = [record.message for record in instance.all_logs(result.run_id)]
    assert any("all 8 segments are alike (every dmp distance is 0)" in m for m in messages)
    rows = result.output_for_node("experiments_dmp").rows
    paper = rows[rows["features"] == "paper"].set_index("algorithm")
    assert paper.loc["ap-true-k", "note"] == "reached K = 1, not 2"
