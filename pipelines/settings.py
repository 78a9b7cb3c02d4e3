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


def storage_dir() -> Path:
    """Where asset values are pickled: ``$DAGSTER_HOME/storage`` or ``.dagster/storage``."""
    home = os.environ.get("DAGSTER_HOME")
    return (Path(home) if home else PROJECT_DIR / ".dagster") / "storage"


def default_tracking_uri() -> str:
    """``$MLFLOW_TRACKING_URI`` when set, else the SQLite file ``mlflow.db`` in the project."""
    return os.environ.get("MLFLOW_TRACKING_URI") or f"sqlite:///{PROJECT_DIR / 'mlflow.db'}"


def docs_dir() -> Path:
    """Where the results asset writes ``results.md`` and its tables and plots.

    ``$MOTION_DOCS_DIR`` when set; else the project's committed ``docs/`` for the embedded data
    root ``data/``; else ``<data root>/report/``, beside the data it reports on, so that a run on
    another root never rewrites the committed report with only that root's data sets.
    """
    if os.environ.get("MOTION_DOCS_DIR"):
        return Path(os.environ["MOTION_DOCS_DIR"]).resolve()
    if data_root() == (PROJECT_DIR / "data").resolve():
        return (PROJECT_DIR / "docs").resolve()
    return data_root() / "report"


def library_dir() -> Path:
    """Where the motion_library assets write ``<dataset>-<model>.json``: ``$MOTION_LIBRARY_DIR``
    when set; else ``libraries/`` in the project for the embedded data root; else
    ``<data root>/libraries/``."""
    if os.environ.get("MOTION_LIBRARY_DIR"):
        return Path(os.environ["MOTION_LIBRARY_DIR"]).resolve()
    if data_root() == (PROJECT_DIR / "data").resolve():
        return (PROJECT_DIR / "libraries").resolve()
    return data_root() / "libraries"
