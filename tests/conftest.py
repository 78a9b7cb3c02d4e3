"""Shared fixtures: the embedded data sets and a throw-away MLflow store."""

from pathlib import Path

import pytest

PROJECT_DIR = Path(__file__).resolve().parents[1]
DATA_DIR = PROJECT_DIR / "data"
SHARED_DATA_DIR = PROJECT_DIR.parent / "shared" / "data"
# the MLflow `algorithm` tags of the DMP branch's clustering assets
CLUSTERING_ALGORITHMS = {
    "ap",
    "hac-single",
    "hac-complete",
    "hac-average",
    "hac-ward",
    "kmeans",
    "kmedoids",
}


@pytest.fixture(scope="session")
def blocks_path() -> Path:
    return DATA_DIR / "blocks"


@pytest.fixture(scope="session")
def blocks(blocks_path):
    from motion.capture import load_dataset

    return load_dataset(blocks_path)
