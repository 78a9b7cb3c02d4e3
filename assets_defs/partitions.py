"""One partition per data set: every folder under the data root that follows the capture format.

The partitions are dynamic (stored in the Dagster instance, name ``datasets``):

- when the code location loads (UI, daemon, CLI) with a persistent instance
  (``$DAGSTER_HOME`` set), the folders present are registered at once, so the CLI and the UI
  know every data set without further steps;
- while it runs, ``dataset_sensor`` (pipelines/automation.py) registers folders that appear
  later and requests their runs.

``dataset_fingerprint`` is the content hash the sensor compares with the one recorded at the
last ``capture`` materialization (metadata ``content_hash``): a data set is re-run when its
recordings, labels or settings change, not when a file is merely touched.
"""

from __future__ import annotations

import hashlib
import logging
import os
from pathlib import Path

import dagster as dg

from motion.data.capture import dataset_name_problem, list_datasets
from resources.paths import dagster_home, data_root

PARTITIONS_NAME = "datasets"
datasets = dg.DynamicPartitionsDefinition(name=PARTITIONS_NAME)
# the files of a data-set folder whose content defines it (README/PROVENANCE notes do not)
CONTENT_FILES = ("dataset.toml", "labels.csv")
HASH_KEY = "content_hash"  # capture's metadata entry holding the fingerprint it loaded


def dataset_fingerprint(folder: Path) -> str:
    """SHA-256 over the names and bytes of ``recordings/*.csv``, ``labels.csv`` and
    ``dataset.toml`` of a data-set folder (hex)."""
    folder = Path(folder)
    digest = hashlib.sha256()
    files = sorted((folder / "recordings").glob("*.csv"))
    files += [folder / name for name in CONTENT_FILES if (folder / name).exists()]
    for path in files:
        digest.update(str(path.relative_to(folder)).encode() + b"\0")
        digest.update(path.read_bytes())
        digest.update(b"\0")
    return digest.hexdigest()


def register_datasets(instance: dg.DagsterInstance, names: list[str] | None = None) -> list[str]:
    """Add the data sets ``names`` (default: every folder under the data root) that the
    instance does not know yet as partitions; returns the ones added. A folder whose name
    cannot be a data set's (``motion.data.capture.DATASET_NAME``) is left out with one warning."""
    names = list_datasets(data_root()) if names is None else names
    problems = {name: dataset_name_problem(name) for name in names}
    for name, problem in problems.items():
        if problem:
            logging.getLogger(__name__).warning(f"{data_root() / name}: {problem}")
    names = [name for name, problem in problems.items() if not problem]
    known = set(instance.get_dynamic_partitions(PARTITIONS_NAME))
    added = [name for name in names if name not in known]
    if added:
        instance.add_dynamic_partitions(PARTITIONS_NAME, added)
    return added


def register_at_load() -> None:
    """Register the data-set folders in the persistent instance, if there is one.

    Best effort: a code location must load even when the instance is unreachable (the sensor
    registers the folders later then).
    """
    if not os.environ.get("DAGSTER_HOME"):
        logging.getLogger(__name__).warning(
            "DAGSTER_HOME is not set: this instance is temporary and knows no data-set "
            "partitions; set it to the project's instance first (export "
            "DAGSTER_HOME=$PWD/.dagster, as make run and make ui do)"
        )
        return
    try:
        dagster_home()  # a fresh $DAGSTER_HOME: created, with the project's dagster.yaml
        with dg.DagsterInstance.get() as instance:
            register_datasets(instance)
    except Exception as error:  # noqa: BLE001 - loading must not fail on this
        logging.getLogger(__name__).warning(f"could not register data-set partitions: {error}")
