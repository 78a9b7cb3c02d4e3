"""The documented Postgres instance configuration is valid Dagster instance config."""

import shutil

from dagster._core.instance.config import dagster_instance_config

from tests.conftest import PROJECT_DIR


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
