"""A library file appears only when the step that made it succeeded: a step that fails at the
registration (or is killed before it) leaves the previous file, byte for byte, and no half-done
file beside it."""

import errno
from pathlib import Path

import dagster as dg
import pytest
from mlflow import MlflowClient

from assets_defs.capture import capture
from assets_defs.segments import segments
from motion.models import MODEL_BY_ID
from pipelines.definitions import model_assets
from resources.ap_messages import APMessageStore
from resources.mlflow_tracking import MLflowTracking
from resources.paths import library_dir
from resources.stored_values import StoredValues
from tests.conftest import mlflow_store

WANTED = {"dmp_models", "dmp_similarity", "ap_dmp", "generated_dmp", "motion_library_dmp"}


@pytest.fixture(scope="module")
def branch(tmp_path_factory):
    folder = tmp_path_factory.mktemp("library-outputs")
    instance = dg.DagsterInstance.ephemeral()
    instance.add_dynamic_partitions("datasets", ["blocks"])
    assets = model_assets(MODEL_BY_ID["dmp"])  # the branch; WANTED of it run
    chosen = [key for a in assets for key in a.keys if key.to_user_string() in WANTED]
    resources = {
        "mlflow": MLflowTracking(tracking_uri=mlflow_store(folder)),
        "ap_messages": APMessageStore(base_dir=str(folder / "messages")),
        "io_manager": StoredValues(base_dir=str(folder / "storage")),
    }
    first = dg.materialize(
        [capture, segments, *assets],
        selection=[capture.key, segments.key, *chosen],
        partition_key="blocks",
        resources=resources,
        instance=instance,
    )
    assert first.success
    return [capture, segments, *assets], resources, instance


def library_step_again(branch, **options):
    """motion_library_dmp alone, on the stored upstream values of ``branch``."""
    assets, resources, instance = branch
    return dg.materialize(
        assets,
        selection=["motion_library_dmp"],
        partition_key="blocks",
        resources=resources,
        instance=instance,
        **options,
    )


def staged_files(path) -> list[str]:
    return [p.name for p in path.parent.iterdir() if p.name.startswith(".staging")]


def test_a_failed_registration_leaves_the_previous_library_file(branch, monkeypatch):
    _, resources, _ = branch
    path = library_dir() / "blocks-dmp.json"
    before = path.read_bytes()

    def registry_down(self, *args, **kwargs):
        raise OSError("injected: the model registry is unreachable")

    monkeypatch.setattr(MLflowTracking, "log_library_model", registry_down)
    again = library_step_again(branch, raise_on_error=False)
    assert not again.success
    assert path.read_bytes() == before
    # MLflow tells the same story: the Dagster run failed, so did its parent run
    client = MlflowClient(tracking_uri=resources["mlflow"].tracking_uri)
    experiment = client.get_experiment_by_name("motion-prototypes")
    parents = [
        run
        for run in client.search_runs(
            [experiment.experiment_id], "tags.`motion.run_level` = 'parent'"
        )
        if run.data.tags["dagster_run_id"] == again.run_id
    ]
    assert [run.info.status for run in parents] == ["FAILED"]
    assert staged_files(path) == []


def test_a_successful_step_replaces_the_file(branch):
    path = library_dir() / "blocks-dmp.json"
    path.write_text("{}")  # stands for an older library
    assert library_step_again(branch).success
    assert path.read_text() != "{}"
    assert staged_files(path) == []


def test_a_full_disk_at_the_write_leaves_the_previous_file_and_registers_nothing(
    branch, monkeypatch
):
    """The disk fills up while the library file is written (a fault injected at that write,
    half the bytes written): the step fails naming the file, the previous file is intact, no
    half file or staging folder is left, and no model version is registered."""
    _, resources, _ = branch
    path = library_dir() / "blocks-dmp.json"
    assert library_step_again(branch).success
    before = path.read_bytes()
    client = MlflowClient(tracking_uri=resources["mlflow"].tracking_uri)
    versions = len(client.search_model_versions("name = 'motion-blocks-dmp'"))
    write_text = Path.write_text

    def full_disk(self, data, *args, **kwargs):
        if self.name.endswith(".json.tmp"):
            write_text(self, data[: len(data) // 2], *args, **kwargs)
            raise OSError(errno.ENOSPC, "No space left on device")
        return write_text(self, data, *args, **kwargs)

    monkeypatch.setattr(Path, "write_text", full_disk)
    again = library_step_again(branch, raise_on_error=False)
    assert not again.success
    failure = next(e for e in again.all_events if e.event_type_value == "STEP_FAILURE")
    message = failure.step_failure_data.error.cause.message
    assert "blocks-dmp.json: library not written (No space left on device)" in message, message
    assert path.read_bytes() == before
    assert staged_files(path) == []
    assert len(client.search_model_versions("name = 'motion-blocks-dmp'")) == versions
