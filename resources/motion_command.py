"""The installed ``motion`` command: motion/library/cli.py's commands, with ``--library`` also an
MLflow model URI (``models:/motion-blocks-dmp/latest``, ``runs:/<id>/library``) resolved against
``$MLFLOW_TRACKING_URI``. It lives here, not in motion/, because motion/ never imports MLflow.

    motion recognize --library models:/motion-blocks-dmp/latest --output out.csv new/*.csv
"""

from __future__ import annotations

import sys
from pathlib import Path

from motion.library import LibraryError, MotionLibrary, load_library
from motion.library.cli import is_uri, open_library_file
from motion.library.cli import main as motion_main


def open_library(location: str) -> MotionLibrary:
    """A library from a file path or an MLflow model URI (``models:/...``, ``runs:/...``)."""
    if not is_uri(location):
        return open_library_file(location)
    import mlflow  # only for URIs: a file needs no MLflow
    import yaml
    from mlflow.exceptions import MlflowException

    store = _missing_sqlite_store(mlflow.get_tracking_uri())
    if store is not None:  # MLflow would create an empty store there, and find nothing in it
        raise LibraryError(
            f"{location}: MLFLOW_TRACKING_URI names the SQLite store {store}, which does not "
            "exist (no model is registered there); point it at the store make run logged to"
        )
    try:
        folder = Path(mlflow.artifacts.download_artifacts(artifact_uri=location))
    except MlflowException as error:
        raise LibraryError(f"{location}: {error.message.splitlines()[0]}") from None
    try:
        flavor = yaml.safe_load((folder / "MLmodel").read_text())["flavors"]["python_function"]
    except (OSError, KeyError, TypeError) as error:
        raise LibraryError(f"{location}: not an MLflow model ({error})") from None
    # motion.serving: libraries registered before served_library existed (their loader module)
    if flavor.get("loader_module") not in ("served_library", "motion.serving"):
        raise LibraryError(f"{location}: an MLflow model, but not a motion library")
    return load_library(folder / flavor["data"])


def _missing_sqlite_store(tracking_uri: str) -> Path | None:
    """The file of a ``sqlite:///`` tracking URI when it does not exist, else None."""
    prefix = "sqlite:///"
    if not tracking_uri.startswith(prefix):
        return None
    path = Path(tracking_uri[len(prefix) :].split("?", 1)[0])
    if not path.is_absolute():
        path = Path.cwd() / path
    return None if path.exists() else path


def main(argv: list[str] | None = None) -> int:
    return motion_main(argv, open_library=open_library)


if __name__ == "__main__":
    sys.exit(main())
