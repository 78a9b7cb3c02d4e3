"""The sensor and the schedule, driven with Dagster's test helpers against a real (ephemeral)
instance: new folders become partitions and runs, changed content re-runs, touched files do
not, and the schedule asks for every registered data set."""

import datetime
import os
import shutil

import dagster as dg
import pytest

from assets_defs.capture import capture
from assets_defs.partitions import dataset_fingerprint
from pipelines.definitions import dataset_sensor, nightly_reprocessing
from resources.mlflow_tracking import MLflowTracking
from resources.stored_values import StoredValues
from tests.conftest import mlflow_store

KEEP_OPEN = []


@pytest.fixture
def root(tmp_path, blocks_path, monkeypatch):
    shutil.copytree(blocks_path, tmp_path / "data" / "blocks")
    monkeypatch.setenv("MOTION_DATA_DIR", str(tmp_path / "data"))
    return tmp_path / "data"


def evaluate(instance):
    result = dataset_sensor(dg.build_sensor_context(instance=instance))
    added = [
        key for request in result.dynamic_partitions_requests for key in request.partition_keys
    ]
    return added, result.run_requests


def capture_materialized(instance, name, tmp_path):
    """What a real run leaves behind: a capture materialization with its content hash."""
    result = dg.materialize(
        [capture],
        partition_key=name,
        instance=instance,
        resources={
            "io_manager": StoredValues(base_dir=str(tmp_path / "storage")),
            "mlflow": MLflowTracking(tracking_uri=mlflow_store(tmp_path)),
        },
    )
    assert result.success


def test_new_folder_becomes_a_partition_and_a_run(root, tmp_path):
    instance = dg.DagsterInstance.ephemeral()
    added, requests = evaluate(instance)
    assert added == ["blocks"]
    assert [r.partition_key for r in requests] == ["blocks"]
    assert requests[0].tags["motion.reason"] == "new data set"
    assert requests[0].run_key == f"blocks:{dataset_fingerprint(root / 'blocks')}"

    instance.add_dynamic_partitions("datasets", added)  # what the daemon does with the request
    capture_materialized(instance, "blocks", tmp_path)
    assert evaluate(instance) == ([], [])  # processed, unchanged: nothing to do

    shutil.copytree(root / "blocks", root / "more")
    added, requests = evaluate(instance)
    assert added == ["more"] and [r.partition_key for r in requests] == ["more"]


def test_changed_content_reruns_but_a_touched_file_does_not(root, tmp_path):
    instance = dg.DagsterInstance.ephemeral()
    instance.add_dynamic_partitions("datasets", ["blocks"])
    capture_materialized(instance, "blocks", tmp_path)
    recording = root / "blocks" / "recordings" / "rec03.csv"
    os.utime(recording, (1, 1))  # a new modification time, same bytes
    assert evaluate(instance) == ([], [])
    recording.write_text(recording.read_text().replace("0.4", "0.5", 1))
    added, requests = evaluate(instance)
    assert added == [] and [r.partition_key for r in requests] == ["blocks"]
    assert requests[0].tags["motion.reason"] == "content changed"
    assert requests[0].run_key == f"blocks:{dataset_fingerprint(root / 'blocks')}"


def test_schedule_requests_every_registered_data_set(root, tmp_path):
    shutil.copytree(root / "blocks", root / "other")
    shutil.copytree(root / "blocks", root / "not_registered")
    when = datetime.datetime(2026, 12, 14, 2, 0, tzinfo=datetime.UTC)
    # A persistent instance: schedule contexts reach theirs through an instance reference.
    # It is kept open: Dagster remembers the last instance's state storage through a weak
    # reference, and later definition loads in this process would trip over a closed one.
    (tmp_path / "home").mkdir()
    instance = dg.DagsterInstance.local_temp(str(tmp_path / "home"))
    KEEP_OPEN.append(instance)
    instance.add_dynamic_partitions("datasets", ["blocks", "other"])
    context = dg.build_schedule_context(instance=instance, scheduled_execution_time=when)
    requests = list(nightly_reprocessing(context))
    assert sorted(r.partition_key for r in requests) == ["blocks", "other"]
    assert len({r.run_key for r in requests}) == 2
    assert nightly_reprocessing.cron_schedule == "0 2 * * *"
    assert nightly_reprocessing.default_status == dg.DefaultScheduleStatus.STOPPED
