"""Where things live: the data root, Dagster's IO storage and the default MLflow store.

Every location can be moved with an environment variable; the defaults sit in the project
folder so that a fresh clone works without any setting.
"""

from __future__ import annotations

import os
from pathlib import Path

PROJECT_DIR = Path(__file__).resolve().parents[1]
EXPERIMENT_NAME = "motion-prototypes"


def data_root() -> Path:
    """The folder whose sub-folders are the data sets: ``$MOTION_DATA_DIR`` or ``data/``."""
    return Path(os.environ.get("MOTION_DATA_DIR", PROJECT_DIR / "data")).resolve()


def dagster_home() -> Path:
    """The Dagster instance folder: ``$DAGSTER_HOME``, else ``.dagster`` in the project (which
    then becomes ``$DAGSTER_HOME``); created with ``deploy/dagster.yaml`` when it has no
    ``dagster.yaml``, so that Dagster does not warn about a missing instance configuration."""
    os.environ.setdefault("DAGSTER_HOME", str(PROJECT_DIR / ".dagster"))
    home = Path(os.environ["DAGSTER_HOME"])
    home.mkdir(parents=True, exist_ok=True)
    config = home / "dagster.yaml"
    if not config.exists():
        config.write_text((PROJECT_DIR / "deploy" / "dagster.yaml").read_text())
    return home


def storage_dir() -> Path:
    """Where asset values are pickled: ``$DAGSTER_HOME/storage`` or ``.dagster/storage``."""
    home = os.environ.get("DAGSTER_HOME")
    return (Path(home) if home else PROJECT_DIR / ".dagster") / "storage"


def default_tracking_uri() -> str:
    """``$MLFLOW_TRACKING_URI`` when set, else the SQLite file ``mlflow.db`` in the project."""
    return os.environ.get("MLFLOW_TRACKING_URI") or f"sqlite:///{PROJECT_DIR / 'mlflow.db'}"


def mlflow_ui_address(tracking_uri: str) -> str:
    """Where a browser finds the MLflow UI of the store at ``tracking_uri``: the tracking
    server itself when it is one (http/https), else ``$MOTION_MLFLOW_UI`` or
    ``http://127.0.0.1:5000``, where ``make mlflow-ui`` serves a local store."""
    if tracking_uri.startswith(("http://", "https://")):
        return tracking_uri.rstrip("/")
    return os.environ.get("MOTION_MLFLOW_UI", "http://127.0.0.1:5000").rstrip("/")


def _output_dir(variable: str, in_project: str, beside_data: str) -> Path:
    """``$variable`` when set; else ``<project>/<in_project>`` for the embedded data root
    ``data/``; else ``<data root>/<beside_data>``, so that a run on another root never writes
    into the project's committed folders."""
    if os.environ.get(variable):
        return Path(os.environ[variable]).resolve()
    if data_root() == (PROJECT_DIR / "data").resolve():
        return (PROJECT_DIR / in_project).resolve()
    return data_root() / beside_data


def docs_dir() -> Path:
    """Where results_report writes ``results.md`` and its tables and plots:
    ``$MOTION_DOCS_DIR``, the committed ``docs/`` for the embedded data, else
    ``<data root>/report/``."""
    return _output_dir("MOTION_DOCS_DIR", "docs", "report")


def library_dir() -> Path:
    """Where the motion_library assets write ``<dataset>-<model>.json``:
    ``$MOTION_LIBRARY_DIR``, ``libraries/`` in the project for the embedded data, else
    ``<data root>/libraries/``."""
    return _output_dir("MOTION_LIBRARY_DIR", "libraries", "libraries")
