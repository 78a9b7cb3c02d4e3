"""Shared fixtures: the embedded data sets and a throw-away MLflow store."""

import inspect
import os
import tempfile
from pathlib import Path

import pytest

from motion.baselines.registry import ALGORITHM_IDS

# The results_report asset writes docs/results.md; tests (and the processes they start) write theirs
# to a throw-away folder instead of the project's committed report.
os.environ["MOTION_DOCS_DIR"] = tempfile.mkdtemp(prefix="motion-docs-")
# Importing the definitions registers the data-set partitions in $DAGSTER_HOME's instance, which
# the Makefile points at the developer's own .dagster: tests use a throw-away one.
os.environ["DAGSTER_HOME"] = tempfile.mkdtemp(prefix="motion-dagster-home-")
os.environ["MOTION_LIBRARY_DIR"] = tempfile.mkdtemp(prefix="motion-libraries-")
# the suite's own choices of models, whatever the developer's shell chooses
os.environ.pop("MOTION_MODELS", None)

PROJECT_DIR = Path(__file__).resolve().parents[1]
DATA_DIR = PROJECT_DIR / "data"
SHARED_DATA_DIR = PROJECT_DIR.parent / "shared" / "data"
# the MLflow `algorithm` tags of the DMP branch's clustering assets: AP and the registry's
CLUSTERING_ALGORITHMS = set(ALGORITHM_IDS)


# the assets outside every model's branch
SHARED_ASSETS = {
    "capture",
    "segments",
    "model_agreement",
    "model_consensus",
    "results",
    "results_report",
}


def expected_mlflow_runs(model) -> tuple[int, int]:
    """(asset runs, experiment rows) a motion model logs per data set: AP and every baseline
    that applies, the sweep, the subset check, the generation and the library; and per
    experiment variant (the DMP feature variants, the HMM distance scalings, the fusion's
    normalisations and its optional rocket component the other way round, else one) AP at the
    median, the minimum, the median merged (ap-merged) and the true K and every baseline at the
    true K."""
    from motion.baselines.registry import baselines_for
    from motion.models.dmp.features import FEATURE_VARIANTS
    from motion.settings import FUSED_NORMALISATIONS, HMM_SCALINGS

    variants = {
        "dmp": len(FEATURE_VARIANTS),
        "hmm": len(HMM_SCALINGS),
        "fused": len(FUSED_NORMALISATIONS) + 1,
    }.get(model.id, 1)
    clusterings = 1 + len(baselines_for(model.has_features))
    return clusterings + 4, variants * (clusterings + 3)


def nested_runs(uri: str):
    """The nested (per-asset and per-experiment-row) MLflow runs of the store at ``uri``."""
    import mlflow

    mlflow.set_tracking_uri(uri)
    runs = mlflow.search_runs(experiment_names=["motion-prototypes"])
    return runs[runs["tags.mlflow.parentRunId"].notna()]


_MLFLOW_TEMPLATE: list[Path] = []  # one empty store per test process, made on first use


def mlflow_store(folder: Path) -> str:
    """The URI of the MLflow SQLite store ``folder/mlflow.db``; when there is none yet, a new,
    empty one (:func:`mlflow_database`)."""
    folder.mkdir(parents=True, exist_ok=True)
    if not (folder / "mlflow.db").exists():  # a second run in the folder logs to the same store
        mlflow_database(folder / "mlflow.db")
    return f"sqlite:///{folder / 'mlflow.db'}"


def mlflow_database(path: Path) -> None:
    """An empty MLflow SQLite database at ``path``: a copy of one made once per test process
    (creating a database runs every MLflow migration, 3-6 s; an ``mlflow server`` given one
    runs none)."""
    import shutil

    from mlflow.tracking import MlflowClient

    if not _MLFLOW_TEMPLATE:
        template = Path(tempfile.mkdtemp(prefix="motion-mlflow-template-")) / "mlflow.db"
        MlflowClient(tracking_uri=f"sqlite:///{template}").search_experiments()
        _MLFLOW_TEMPLATE.append(template)
    shutil.copyfile(_MLFLOW_TEMPLATE[0], path)


def throwaway_resources(folder: Path) -> dict:
    """The pipeline's resources on stores under ``folder``: an MLflow SQLite store, the AP
    message store and the stored values."""
    from resources.ap_messages import APMessageStore
    from resources.mlflow_tracking import MLflowTracking
    from resources.stored_values import StoredValues

    return {
        "mlflow": MLflowTracking(tracking_uri=mlflow_store(folder)),
        "ap_messages": APMessageStore(base_dir=str(folder / "messages")),
        "io_manager": StoredValues(base_dir=str(folder / "storage")),
    }


@pytest.fixture(scope="session")
def blocks_path() -> Path:
    return DATA_DIR / "blocks"


@pytest.fixture(scope="session")
def blocks(blocks_path):
    from motion.models.datasets import load_dataset

    return load_dataset(blocks_path)


def pytest_collection_modifyitems(config, items):
    """Mark the tests that start processes or servers (the Dagster CLI, `make run`, dagster dev,
    the daemon, Dask, an MLflow server, a browser, every entry point's --help) as `launcher`:
    `make test-fast` leaves them out, `make test` and CI run everything. Besides whole files,
    every test whose own code calls ``subprocess`` is one."""
    launching = {"test_end_to_end.py", "test_command_lines.py"}
    for item in items:
        path = Path(str(item.fspath))
        function = getattr(item, "function", None)
        spawns = function is not None and "subprocess." in inspect.getsource(function)
        if "servers" in path.parts or path.name in launching or spawns:
            item.add_marker(pytest.mark.launcher)
    rank = {name: place for place, name in enumerate(SLOWEST_FILES)}
    items.sort(key=lambda item: rank.get(item.nodeid.split("::")[0], len(rank)))  # stable


# `make test` hands whole files to its two workers (--dist loadfile, --no-loadscope-reorder),
# in collection order. These go first, slowest first (the CI log's durations, 2026-12-25), so
# that the short files fill both workers at the end instead of one worker running a server
# file alone for minutes while the other has finished. Scheduling only: the same tests run.
SLOWEST_FILES = [
    "tests/servers/test_browser.py",
    "tests/servers/test_interrupted_runs.py",
    "tests/servers/test_mlflow_server.py",
    "tests/servers/test_dask.py",
    "tests/pipelines/test_end_to_end.py",
    "tests/servers/test_model_serving.py",
    "tests/motion/test_leveraged_ap.py",
    "tests/pipelines/test_partial_failures.py",
    "tests/assets/test_pipeline_blocks.py",
    "tests/pipelines/test_candidate_pairs.py",
    "tests/servers/test_distance_blocks.py",
]
