"""One test per class of bad input, through the pipeline: a clear error naming the file and the
problem (or a documented, logged skip), and the previous good materialization and the MLflow
history left as they were."""

import os
import shutil
from pathlib import Path

import dagster as dg
import mlflow
import pytest

from pipelines.definitions import ASSETS, CHECKS
from resources.ap_messages import APMessageStore
from resources.mlflow_tracking import MLflowTracking
from resources.stored_values import StoredValues
from tests.conftest import mlflow_store

SELECTION = ["capture", "segments", "dmp_models", "dmp_similarity", "ap_dmp"]
NAME = "mine"


@pytest.fixture(scope="module")
def world(tmp_path_factory, blocks_path):
    """A data root holding a copy of blocks as data set `mine`, materialized once (good)."""
    folder = tmp_path_factory.mktemp("bad_input")
    root = folder / "data"
    shutil.copytree(blocks_path, root / NAME)
    pristine = folder / "pristine"
    shutil.copytree(blocks_path, pristine)
    previous = os.environ.get("MOTION_DATA_DIR")
    os.environ["MOTION_DATA_DIR"] = str(root)
    uri = mlflow_store(folder)
    instance = dg.DagsterInstance.ephemeral()
    instance.add_dynamic_partitions("datasets", [NAME])
    resources = {
        "mlflow": MLflowTracking(tracking_uri=uri),
        "ap_messages": APMessageStore(base_dir=str(folder / "messages")),
        "io_manager": StoredValues(base_dir=str(folder / "storage")),
    }
    world = {
        "root": root,
        "pristine": pristine,
        "uri": uri,
        "instance": instance,
        "resources": resources,
        "storage": folder / "storage",
    }
    good = run(world)
    assert good.success
    yield world
    if previous is None:
        os.environ.pop("MOTION_DATA_DIR")
    else:
        os.environ["MOTION_DATA_DIR"] = previous


def run(world, run_config=None):
    return dg.materialize(
        [*ASSETS, *CHECKS],
        selection=SELECTION,
        partition_key=NAME,
        resources=world["resources"],
        instance=world["instance"],
        raise_on_error=False,
        run_config=run_config,
    )


def stored(world) -> dict[str, bytes]:
    """The pickled asset values of `mine`, by asset."""
    return {a: (world["storage"] / a / NAME).read_bytes() for a in SELECTION}


def mlflow_history(world) -> list[tuple[str, str]]:
    client = mlflow.tracking.MlflowClient(tracking_uri=world["uri"])
    experiment = client.get_experiment_by_name("motion-prototypes")
    runs = client.search_runs([experiment.experiment_id])
    return sorted((r.info.run_id, r.info.status) for r in runs)


def failure_message(result) -> str:
    """The messages of the failed steps' errors and of their causes."""
    messages = []
    for event in result.all_events:
        if event.is_step_failure:
            error = event.event_specific_data.error
            while error is not None:
                messages.append(error.message)
                error = error.cause
    return "\n".join(messages)


@pytest.fixture
def mine(world):
    """The data set folder to spoil; restored from the pristine copy afterwards."""
    yield world["root"] / NAME
    shutil.rmtree(world["root"] / NAME)
    shutil.copytree(world["pristine"], world["root"] / NAME)


def _write(path, text):
    path.write_text(text)


def _with_times(rows):
    return "t,y,z\n" + "".join(f"{t},{y},{z}\n" for t, y, z in rows)


CASES = {
    "empty file": (lambda d: _write(d / "recordings/rec05.csv", ""), "rec05.csv", "file is empty"),
    "header only": (
        lambda d: _write(d / "recordings/rec05.csv", "y,z\n"),
        "rec05.csv",
        "header only",
    ),
    "one frame": (
        lambda d: _write(d / "recordings/rec05.csv", "y,z\n0.1,0.2\n"),
        "rec05.csv",
        "only one frame",
    ),
    "NaN": (
        lambda d: _write(d / "recordings/rec05.csv", "y,z\n0.1,0.2\nnan,0.3\n0.2,0.2\n"),
        "rec05.csv:3",
        "NaN/Inf not allowed",
    ),
    "Inf": (
        lambda d: _write(d / "recordings/rec05.csv", "y,z\n0.1,0.2\n0.1,inf\n0.2,0.2\n"),
        "rec05.csv:3",
        "NaN/Inf not allowed",
    ),
    "non-numeric cell": (
        lambda d: _write(d / "recordings/rec05.csv", "y,z\n0.1,0.2\n0.1,high\n0.2,0.2\n"),
        "rec05.csv:3",
        "'high', not a number",
    ),
    "ragged rows": (
        lambda d: _write(d / "recordings/rec05.csv", "y,z\n0.1,0.2\n0.1\n0.2,0.2\n"),
        "rec05.csv:3",
        "1 cells, but the header has 2 columns",
    ),
    "different channels": (
        lambda d: _write(d / "recordings/rec05.csv", "y,x\n0.1,0.2\n0.1,0.3\n0.2,0.2\n"),
        "rec05.csv",
        "channels ['y', 'x'] differ from ['y', 'z']",
    ),
    "time going back": (
        lambda d: _write(
            d / "recordings/rec05.csv", _with_times([(0, 0, 0), (0.2, 1, 1), (0.1, 2, 2)])
        ),
        "rec05.csv:4",
        "timestamps must strictly increase",
    ),
    "duplicate time": (
        lambda d: _write(
            d / "recordings/rec05.csv", _with_times([(0, 0, 0), (0.1, 1, 1), (0.1, 2, 2)])
        ),
        "rec05.csv:4",
        "timestamps must strictly increase",
    ),
    "one recording with two labels": (
        lambda d: _write(d / "labels.csv", (d / "labels.csv").read_text() + "rec05,RLt\n"),
        "labels.csv:26",
        "'RLt' here and",
    ),
    "UTF-16 file": (
        lambda d: (d / "recordings/rec05.csv").write_bytes(
            (d / "recordings/rec05.csv").read_text().encode("utf-16")
        ),
        "rec05.csv",
        "UTF-16 text; save it as UTF-8",
    ),
    "huge fps": (
        lambda d: _write(
            d / "dataset.toml", (d / "dataset.toml").read_text().replace("fps = 30", "fps = 1e300")
        ),
        "dataset.toml",
        "above 100000 frames per second",
    ),
    "values that overflow distances": (
        lambda d: _write(d / "recordings/rec05.csv", "y,z\n0.1,0.2\n1e300,0.3\n0.2,0.2\n"),
        "rec05.csv:3",
        "distances would overflow",
    ),
    "labels name unknown recordings": (
        lambda d: _write(d / "labels.csv", (d / "labels.csv").read_text() + "rec99,LR\n"),
        "labels.csv:26",
        "unknown recording 'rec99'",
    ),
}


@pytest.mark.parametrize("case", list(CASES))
def test_bad_input_fails_clearly_and_keeps_the_previous_results(world, mine, case):
    spoil, where, what = CASES[case]
    before_values, before_runs = stored(world), mlflow_history(world)
    spoil(mine)
    result = run(world)
    assert not result.success
    message = failure_message(result)
    assert where in message and what in message, message
    # nothing downstream ran, nothing was overwritten, nothing was logged
    assert stored(world) == before_values
    assert mlflow_history(world) == before_runs


def test_a_data_set_with_a_single_motion_is_refused(world, mine):
    before_values, before_runs = stored(world), mlflow_history(world)
    for path in sorted((mine / "recordings").glob("*.csv"))[1:]:
        path.unlink()
    (mine / "labels.csv").unlink()
    result = run(world)
    assert not result.success
    assert f"data set {NAME!r}: 1 segment(s) found" in failure_message(result)
    assert "clustering needs at least two" in failure_message(result)
    # one recording is valid capture data (it may hold many motions), so capture is updated;
    # everything from segments on keeps the previous good values
    after = stored(world)
    assert after["capture"] != before_values["capture"]
    assert {a: after[a] for a in SELECTION[1:]} == {a: before_values[a] for a in SELECTION[1:]}
    assert mlflow_history(world) == before_runs


def test_a_recording_that_never_moves_is_skipped_with_a_warning(world, mine):
    still = "y,z\n" + "0.25,0.02\n" * 60
    (mine / "recordings" / "rec05.csv").write_text(still)
    result = run(world)
    assert result.success  # the documented skip: the other 23 recordings are clustered
    segments = result.output_for_node("segments")
    assert "rec05" not in {s.recording_id for s in segments}
    logs = world["instance"].all_logs(result.run_id)
    assert any("no motion found in 1 recording(s): ['rec05']" in r.message for r in logs)
    check = [
        e.asset_check_evaluation_data
        for e in result.all_events
        if e.event_type_value == "ASSET_CHECK_EVALUATION"
        and e.asset_check_evaluation_data.check_name == "segments_found_per_recording"
    ][0]
    assert not check.passed and check.severity == dg.AssetCheckSeverity.WARN


def test_a_failing_blocking_check_stops_the_downstream_assets(world, mine):
    """A 5-frame recording is valid capture data, but too short to fit a DMP to: the blocking
    check `recordings_have_enough_frames` fails and nothing downstream of capture runs."""
    before_values, before_runs = stored(world), mlflow_history(world)
    (mine / "recordings" / "rec05.csv").write_text("y,z\n" + "0.1,0.2\n0.2,0.3\n" * 2 + "0.3,0.3\n")
    result = run(world)
    assert not result.success
    evaluations = {
        e.asset_check_evaluation_data.check_name: e.asset_check_evaluation_data
        for e in result.all_events
        if e.event_type_value == "ASSET_CHECK_EVALUATION"
    }
    failed = evaluations["recordings_have_enough_frames"]
    assert not failed.passed and failed.severity == dg.AssetCheckSeverity.ERROR
    assert "rec05 (5)" in failed.metadata["too_short"].value
    assert failed.metadata["minimum"].value == 10
    assert "min_frames = 10" in failed.metadata["minimum_reason"].value
    materialized = {
        e.asset_key.to_user_string()
        for e in result.all_events
        if e.event_type_value == "ASSET_MATERIALIZATION"
    }
    assert materialized == {"capture"}  # segments, models, similarity, AP: skipped
    after = stored(world)
    assert {a: after[a] for a in SELECTION[1:]} == {a: before_values[a] for a in SELECTION[1:]}
    assert mlflow_history(world) == before_runs


def test_a_byte_order_mark_is_read_as_utf8(world, mine):
    """What Excel writes by default ("CSV UTF-8") loads like any other file."""
    path = mine / "recordings" / "rec05.csv"
    path.write_bytes(b"\xef\xbb\xbf" + path.read_bytes())
    result = run(world)
    assert result.success
    assert result.output_for_node("capture").recording("rec05").channels == ("y", "z")


@pytest.mark.parametrize(
    "ops, where",
    [
        ({"ap_dmp": {"config": {"preference": "banana"}}}, "ap_dmp.preference = 'banana'"),
        ({"ap_dmp": {"config": {"damping": 1.5}}}, "ap_dmp.damping = 1.5"),
        ({"dmp_similarity": {"config": {}}, "ap_dmp": {"config": {"max_iter": 0}}}, "max_iter"),
    ],
)
def test_a_setting_that_cannot_work_fails_before_any_step(world, ops, where):
    before_values, before_runs = stored(world), mlflow_history(world)
    result = run(world, run_config={"ops": ops})
    assert not result.success
    message = failure_message(result)
    assert "run config: " in message and where in message, message
    failed = [e.step_key for e in result.all_events if e.is_step_failure]
    assert failed == ["capture"]  # the first step, before segments, models and similarity
    materialized = [e for e in result.all_events if e.event_type_value == "ASSET_MATERIALIZATION"]
    assert materialized == []
    assert stored(world) == before_values
    assert mlflow_history(world) == before_runs


def test_make_run_ends_with_the_failed_steps_own_message(world, mine, capsys):
    from pipelines.run_all import print_tables, step_failures

    _write(mine / "recordings/rec05.csv", "y,z\n0.1,0.2\nnan,0.3\n0.2,0.2\n")
    result = run(world)
    failures = step_failures(result)
    assert [step for step, _ in failures] == ["capture"]
    message = failures[0][1]
    assert f"{mine / 'recordings' / 'rec05.csv'}:3: column 'y' is 'nan'" in message
    assert "Error occurred while executing" not in message
    print_tables(result, NAME)
    assert "DMP models: not materialized" in capsys.readouterr().out


def test_make_run_launches_the_named_job_and_says_where_to_look(world, monkeypatch, capsys):
    from pipelines.run_all import main

    monkeypatch.setenv("MLFLOW_TRACKING_URI", world["uri"])
    assert main(["--dataset", NAME, "--select", "capture", "--log-level", "WARNING"]) == 0
    out = capsys.readouterr().out
    assert "Next:" in out and "make ui" in out and "make mlflow-ui" in out
    assert "/runs?workflowType=machine_learning" in out  # MLflow opens on the runs table
    home = Path(os.environ["DAGSTER_HOME"])
    assert "telemetry" in (home / "dagster.yaml").read_text()  # the project's instance config
    with dg.DagsterInstance.get() as instance:
        (latest,) = instance.get_runs(limit=1)
    assert latest.job_name == "everything"  # on the Overview timeline under its name
    assert latest.tags.get("dagster/partition") == NAME
