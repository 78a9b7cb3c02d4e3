"""The documented Postgres instance configuration is valid Dagster instance config."""

import shutil

from dagster._core.instance.config import dagster_instance_config

from tests.conftest import PROJECT_DIR

# one run in progress per data set (the runs' dagster/partition tag); resources/run_guard.py
ONE_PER_DATA_SET = {
    "key": "dagster/partition",
    "value": {"applyLimitPerUniqueValue": True},
    "limit": 1,
}


def test_postgres_example_passes_dagsters_instance_schema(tmp_path, monkeypatch):
    shutil.copy(PROJECT_DIR / "deploy" / "dagster.postgres.yaml", tmp_path / "dagster.yaml")
    for name in ("USERNAME", "PASSWORD", "HOST", "DB"):
        monkeypatch.setenv(f"DAGSTER_PG_{name}", name.lower())
    config, _ = dagster_instance_config(str(tmp_path))
    assert set(config["storage"]["postgres"]["postgres_db"]) == {
        "username",
        "password",
        "hostname",
        "db_name",
        "port",
    }
    assert config["run_coordinator"]["config"]["max_concurrent_runs"] == 2
    assert config["run_coordinator"]["config"]["tag_concurrency_limits"] == [ONE_PER_DATA_SET]


def test_the_project_instance_has_no_first_visit_dialog_or_telemetry(tmp_path):
    import dagster as dg

    shutil.copy(PROJECT_DIR / "deploy" / "dagster.yaml", tmp_path / "dagster.yaml")
    with dg.DagsterInstance.from_config(str(tmp_path)) as instance:
        assert instance.nux_enabled is False  # the UI's "Join the Dagster community" dialog
        assert instance.telemetry_enabled is False
        queue = instance.get_concurrency_config().run_queue_config
        assert queue.tag_concurrency_limits == [ONE_PER_DATA_SET]


def test_a_fresh_dagster_home_gets_the_project_config_without_a_word(tmp_path):
    """run_all (and any code location load) into a DAGSTER_HOME that does not exist yet: no
    "No dagster instance configuration" notice, no "could not register" warning."""
    import os
    import subprocess
    import sys

    home = tmp_path / "not-yet" / "home"
    done = subprocess.run(
        [sys.executable, "-m", "pipelines.run_all", "--help"],
        cwd=PROJECT_DIR,
        env={**os.environ, "DAGSTER_HOME": str(home)},
        capture_output=True,
        text=True,
        timeout=300,
    )
    assert done.returncode == 0, done.stderr
    assert "No dagster instance configuration" not in done.stderr + done.stdout
    assert "could not register" not in done.stderr
    assert (home / "dagster.yaml").read_text() == (
        PROJECT_DIR / "deploy" / "dagster.yaml"
    ).read_text()
