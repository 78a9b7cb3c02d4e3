"""MLflow as a Dagster resource: one parent run per Dagster run and data set, one nested run per
clustering (the MLflow contract: docs/usage.md, "MLflow runs").

Assets of one Dagster run execute in separate processes, so the parent run is found-or-created
under an exclusive file lock, one per store (keyed by the tracking URI, so that unrelated
checkouts and stores on one machine never wait on each other). The same lock serialises writes
to a local SQLite store, which does not like concurrent writers; an ``mlflow server`` handles
concurrency itself.
"""

from __future__ import annotations

import hashlib
import json
import os
import socket
import tempfile
import threading
import time
import warnings
from collections.abc import Iterator
from contextlib import contextmanager
from pathlib import Path
from urllib.parse import quote, urlparse

import dagster as dg
import pandas as pd
from pydantic import Field

from resources.interrupts import interrupted, raise_if_interrupted, remembered_interrupts
from resources.locks import exclusive
from resources.mlflow_orphans import (
    HOST_TAG,
    PID_TAG,
    end_abandoned_runs,
    run_process,
)
from resources.mlflow_search import filter_literal
from resources.paths import EXPERIMENT_NAME, default_tracking_uri, mlflow_ui_address

# MLflow 3's experiment type, as its UI sets it ("Model training" vs "GenAI apps & agents").
# MLflow 3.18's UI still opens every experiment in its GenAI view unless the address says
# workflowType=machine_learning (or the browser remembers the user's toggle): see runs_page.
EXPERIMENT_KIND_TAG, MODEL_TRAINING_KIND = "mlflow.experimentKind", "custom_model_development"
MOTION_PACKAGE = Path(__file__).resolve().parents[1] / "motion"  # bundled with library models
# "parent" on the per-run-and-data-set parent runs, "clustering" on the clustering assets' runs,
# "experiment" on the experiment rows: `tags.`motion.run_level` = 'clustering'` finds exactly
# the clusterings (the sweeps, subset checks, generation and libraries have none)
PARENT_TAG = "motion.run_level"
_RECONCILED: set[tuple[str, str]] = set()  # (store, Dagster run) already reconciled here
SHUTDOWN_WAIT = 5.0  # seconds an interrupted step waits for MLflow to mark its run KILLED


def bound_mlflow_requests(retries: int = 2, timeout: int = 15) -> None:
    """Bound how long one MLflow HTTP request may take with its retries (about ``timeout`` x
    (``retries`` + 1) plus 1 + 2 + ... s of backoff), unless MLflow's own variables are set."""
    os.environ.setdefault("MLFLOW_HTTP_REQUEST_MAX_RETRIES", str(retries))
    os.environ.setdefault("MLFLOW_HTTP_REQUEST_TIMEOUT", str(timeout))
    os.environ.setdefault("MLFLOW_HTTP_REQUEST_BACKOFF_FACTOR", "1")


class MLflowUnreachable(Exception):
    """The MLflow store of a run does not answer."""


class MLflowTracking(dg.ConfigurableResource):
    """Logs clusterings to MLflow. ``tracking_uri`` empty: ``$MLFLOW_TRACKING_URI`` or the
    project's ``mlflow.db``."""

    tracking_uri: str = Field(default="", description="MLflow tracking URI; empty = default")
    experiment_name: str = Field(default=EXPERIMENT_NAME)
    # MLflow's own client retries a server that does not answer for about 250 s per call by
    # default; a step then hangs for minutes. These bound it (MLflow's variables, when set, win).
    http_retries: int = Field(default=2, ge=0, description="retries of one MLflow HTTP request")
    http_timeout: int = Field(default=15, ge=1, description="seconds one MLflow HTTP request waits")

    def setup_for_execution(self, context) -> None:
        bound_mlflow_requests(self.http_retries, self.http_timeout)

    def resolved_uri(self) -> str:
        return self.tracking_uri or default_tracking_uri()

    def check_reachable(self, timeout: float = 10.0) -> None:
        """Raise :class:`MLflowUnreachable` (one line naming the URI) unless the store answers:
        a server's ``/health`` within ``timeout`` seconds, a SQLite file's folder exists or can
        be made. Called by the first step of a run (``capture``), before any work."""
        uri = self.resolved_uri()
        parsed = urlparse(uri)
        if parsed.scheme in ("http", "https"):
            import requests

            try:
                response = requests.get(f"{uri.rstrip('/')}/health", timeout=timeout)
                problem = None if response.ok else f"HTTP {response.status_code}"
            except requests.Timeout:
                problem = f"no answer within {timeout:g} s"
            except requests.RequestException as error:
                problem = f"{type(error).__name__}: nothing answers there"
            if problem:
                raise MLflowUnreachable(
                    f"MLflow tracking server {uri} does not answer ({problem}): start it, or "
                    "point MLFLOW_TRACKING_URI at one that runs"
                )
        elif parsed.scheme == "sqlite":
            folder = Path("/" + parsed.path.lstrip("/")).parent if parsed.path else Path(".")
            try:
                folder.mkdir(parents=True, exist_ok=True)
            except OSError as error:
                raise MLflowUnreachable(
                    f"MLflow store {uri}: its folder {folder} cannot be made ({error.strerror})"
                ) from None

    def ui_address(self) -> str:
        """The MLflow UI's address for links (see :func:`resources.paths.mlflow_ui_address`)."""
        return mlflow_ui_address(self.resolved_uri())

    def run_url(self, run_id: str) -> str:
        """The MLflow UI page of run ``run_id``."""
        return f"{self.ui_address()}/#/runs/{run_id}"

    def artifact_url(self, run_id: str, path: str) -> str:
        """The address at which the MLflow UI (or tracking server) serves artifact ``path`` of
        run ``run_id``: what Dagster's asset page loads to show a plot inline."""
        return f"{self.ui_address()}/get-artifact?path={quote(path)}&run_uuid={run_id}"

    def lock_name(self) -> str:
        """The name of this store's write lock (see :func:`resources.locks.exclusive`)."""
        return "mlflow-" + hashlib.sha1(self.resolved_uri().encode()).hexdigest()[:16]

    def _client(self):
        from mlflow.tracking import MlflowClient

        return MlflowClient(tracking_uri=self.resolved_uri())

    def _experiment_id(self, client) -> str:
        """The experiment's id, created as a model-training experiment when it is new (MLflow
        3 otherwise opens an experiment without that tag in its GenAI view, "Send your first
        trace", hiding the runs); an existing experiment without the tag gets it."""
        experiment = client.get_experiment_by_name(self.experiment_name)
        if experiment is not None:
            if experiment.tags.get(EXPERIMENT_KIND_TAG) is None:
                client.set_experiment_tag(
                    experiment.experiment_id, EXPERIMENT_KIND_TAG, MODEL_TRAINING_KIND
                )
            return experiment.experiment_id
        return client.create_experiment(
            self.experiment_name,
            artifact_location=_artifact_location(self.resolved_uri()),
            tags={EXPERIMENT_KIND_TAG: MODEL_TRAINING_KIND},
        )

    def _parent_run_id(self, client, experiment_id: str, dagster_run_id: str, dataset: str) -> str:
        # the data set is compared here, not in the filter: no name reaches a filter string
        found = client.search_runs(
            [experiment_id],
            filter_string=(
                f"tags.`{PARENT_TAG}` = 'parent' and "
                f"tags.dagster_run_id = {filter_literal(dagster_run_id)}"
            ),
            max_results=1000,
        )
        found = [run for run in found if run.data.tags.get("dataset") == dataset]
        if found:
            return found[0].info.run_id
        run = client.create_run(
            experiment_id,
            run_name=f"{dataset} · {dagster_run_id[:8]}",
            tags={PARENT_TAG: "parent", "dataset": dataset, "dagster_run_id": dagster_run_id},
        )
        return run.info.run_id

    @contextmanager
    def nested_run(self, context, *, run_name: str, tags: dict[str, str]) -> Iterator[str]:
        """An MLflow run under the parent of (``context``'s Dagster run, its partition), open
        while the block runs; yields its id.

        The run is RUNNING during the block, FINISHED when the block ends, FAILED when it
        raises and KILLED when it is interrupted (Ctrl-C, a Dagster run termination): MLflow
        then tells the same story as Dagster. The run records its host and process id, so that
        a later run can end one whose process was killed outright (see :meth:`_reconcile`).
        """
        run_id = parent_id = None
        with remembered_interrupts():  # a Ctrl-C that Python drops still ends the run KILLED
            try:
                with self._under_parent(context) as (client, experiment_id, parent_id):
                    run_id = _create_nested(
                        client, experiment_id, context, parent_id, run_name, tags
                    )
                    # from here on the run exists: an interruption even before the block
                    # starts (e.g. during this call) must end it
                    _finish_parent(client, parent_id)
                yield run_id
                raise_if_interrupted()
            except Exception:
                if run_id is not None and interrupted():  # e.g. MLflow failed after a Ctrl-C
                    self._end_in_time(run_id, "KILLED", parent_id, context.log.warning)
                elif run_id is not None:
                    self._end(run_id, "FAILED", parent_id)  # a failed step fails the parent
                raise
            except BaseException:  # KeyboardInterrupt, DagsterExecutionInterruptedError
                if run_id is not None:
                    self._end_in_time(run_id, "KILLED", parent_id, context.log.warning)
                raise
        self._end(run_id, "FINISHED")

    @contextmanager
    def _under_parent(self, context) -> Iterator[tuple]:
        """Inside the store's lock: (client, experiment id, parent run id) of ``context``'s
        Dagster run and partition, after ending the runs whose process is gone (the one way
        every nested run is opened)."""
        raise_if_interrupted()
        with exclusive(self.lock_name()):
            client = self._client()
            experiment_id = self._experiment_id(client)
            self._reconcile(client, experiment_id, context)
            parent_id = self._parent_run_id(
                client, experiment_id, context.run.run_id, context.partition_key
            )
            yield client, experiment_id, parent_id

    def _end_in_time(self, run_id: str, status: str, parent_id: str | None, warn) -> None:
        """:meth:`_end`, waited for at most :data:`SHUTDOWN_WAIT` seconds: an interrupted run
        shuts down even when MLflow does not answer (the run left RUNNING is then ended by
        the next run, see :meth:`_reconcile`); ``warn`` (one line) says so."""
        ending = threading.Thread(target=self._end, args=(run_id, status, parent_id), daemon=True)
        ending.start()
        ending.join(SHUTDOWN_WAIT)
        if ending.is_alive():
            warn(
                f"MLflow at {self.resolved_uri()} did not answer within {SHUTDOWN_WAIT:g} s: "
                f"run {run_id} is left RUNNING, and the next run ends it"
            )

    def log_values(
        self,
        run_id: str,
        *,
        params: dict,
        metrics: dict[str, float],
        artifacts: dict[str, object] | None = None,
        tags: dict[str, str] | None = None,
    ) -> None:
        """Log params, metrics, artifacts (and tags known only now) to run ``run_id``.

        ``artifacts`` maps file names to DataFrames (CSV), matplotlib figures (PNG), bytes
        (written as they are) or text. Metric values that are None or NaN are left out (e.g.
        ARI without labels).
        """
        raise_if_interrupted()  # a Ctrl-C that Python dropped in the step's work stops it here
        with exclusive(self.lock_name()):
            client = self._client()
            self._log_values(client, run_id, params, metrics, tags or {})
            if artifacts:
                self._log_artifacts(client, run_id, artifacts)

    def log_run(
        self,
        context,
        *,
        run_name: str,
        tags: dict[str, str],
        params: dict,
        metrics: dict[str, float],
        artifacts: dict[str, object] | None = None,
    ) -> str:
        """One finished nested run (:meth:`nested_run` + :meth:`log_values`) for a result that
        is already computed; returns the MLflow run id."""
        with self.nested_run(context, run_name=run_name, tags=tags) as run_id:
            self.log_values(run_id, params=params, metrics=metrics, artifacts=artifacts)
        return run_id

    def log_runs(self, context, runs: list[dict]) -> list[str]:
        """Many finished nested runs at once, each a dict with ``run_name``, ``tags``,
        ``params`` and ``metrics`` (as :meth:`log_run` takes them, without artifacts): one
        lock and one parent lookup for all, three store calls per run instead of about eight.
        Returns the MLflow run ids in order. A run being written when an interruption comes
        ends KILLED (FAILED on an error); the ones before it are complete."""
        if not runs:
            return []
        run_ids, run_id = [], None
        with self._under_parent(context) as (client, experiment_id, parent_id):
            try:
                for run in runs:
                    run_id = _create_nested(
                        client, experiment_id, context, parent_id, run["run_name"], run["tags"]
                    )
                    self._log_values(client, run_id, run["params"], run["metrics"], {})
                    client.set_terminated(run_id, status="FINISHED")
                    run_ids.append(run_id)
                    run_id = None
            except Exception:
                if run_id is not None:
                    client.set_terminated(run_id, status="FAILED")
                raise
            except BaseException:
                if run_id is not None:
                    client.set_terminated(run_id, status="KILLED")
                raise
            finally:
                _finish_parent(client, parent_id)
        return run_ids

    def log_library_model(
        self,
        run_id: str,
        *,
        library_file: Path,
        registered_model_name: str,
        input_example: pd.DataFrame,
        dagster_run_id: str,
    ) -> str:
        """Log a motion library to run ``run_id`` as a pyfunc model (MLflow's loader_module
        protocol: :mod:`resources.served_library` with a copy of the ``motion`` package, so
        loading it needs nothing else of the project), with a signature inferred from
        ``input_example``; register it as a new version of ``registered_model_name``, tagged
        with the Dagster run id. Returns the version."""
        import mlflow
        from mlflow.models import infer_signature

        from motion.library import load_library
        from motion.library.serving import LibraryPredictor
        from resources import served_library

        output = LibraryPredictor(load_library(library_file)).predict(input_example)
        # MLflow hints, on every integer column it infers, that integers cannot hold missing
        # values; the output's integer columns (cluster, segment, frames) never miss one, and
        # the input's columns are strings and floats
        integer_hint = "Hint: Inferred schema contains integer column"
        with warnings.catch_warnings():
            warnings.filterwarnings("ignore", message=integer_hint)
            signature = infer_signature(input_example, output)
        raise_if_interrupted()
        with exclusive(self.lock_name()), warnings.catch_warnings():
            warnings.filterwarnings("ignore", message=integer_hint)
            mlflow.set_tracking_uri(self.resolved_uri())
            mlflow.set_registry_uri(self.resolved_uri())
            with mlflow.start_run(run_id=run_id):
                info = mlflow.pyfunc.log_model(
                    name="library",
                    loader_module=served_library.LOADER_MODULE,
                    data_path=str(library_file),
                    code_paths=[str(MOTION_PACKAGE), served_library.__file__],
                    signature=signature,
                    input_example=input_example,
                    pip_requirements=_pip_requirements(),
                    registered_model_name=registered_model_name,
                )
            version = str(info.registered_model_version)
            client = self._client()
            client.set_model_version_tag(
                registered_model_name, version, "dagster_run_id", dagster_run_id
            )
            client.set_model_version_tag(registered_model_name, version, "mlflow_run_id", run_id)
            client.update_run(run_id, status="RUNNING")  # start_run's exit ended it early
        return version

    def log_to_parent(
        self,
        context,
        *,
        artifacts: dict[str, object],
        tables: dict[str, pd.DataFrame] | None = None,
    ) -> str:
        """Attach artifacts (e.g. the evaluation table) to the parent run of ``context``'s
        Dagster run and data set; returns its id. ``tables`` (artifact name ending in
        ``.json`` -> table) go through ``log_table``, which MLflow's UI shows as a table
        (the artifact view, and the experiment's table views)."""
        dagster_run_id, dataset = context.run.run_id, context.partition_key
        with exclusive(self.lock_name()):
            client = self._client()
            experiment_id = self._experiment_id(client)
            parent_id = self._parent_run_id(client, experiment_id, dagster_run_id, dataset)
            self._log_artifacts(client, parent_id, artifacts)
            for name, table in (tables or {}).items():
                # NaN is not JSON: MLflow's table view would fail to read the file
                cells = table.astype(object).where(table.notna(), None)
                client.log_table(parent_id, data=cells, artifact_file=name)
            _finish_parent(client, parent_id)
            return parent_id

    def tag_experiment(self, tags: dict[str, str]) -> None:
        """Set tags on the experiment itself (e.g. ``headline_model``: what the report
        believes), shown on MLflow's experiment page."""
        with exclusive(self.lock_name()):
            client = self._client()
            experiment_id = self._experiment_id(client)
            for key, value in tags.items():
                client.set_experiment_tag(experiment_id, key, value)

    def _end(self, run_id: str, status: str, parent_id: str | None = None) -> None:
        with exclusive(self.lock_name()):
            client = self._client()
            client.set_terminated(run_id, status=status)
            if parent_id is not None:
                client.set_terminated(parent_id, status=status)

    def _reconcile(self, client, experiment_id: str, context) -> None:
        """End the RUNNING runs that nothing will ever end (:func:`end_abandoned_runs`), once
        per process and Dagster run."""
        key = (self.resolved_uri(), context.run.run_id)
        if key in _RECONCILED:
            return
        _RECONCILED.add(key)
        end_abandoned_runs(client, experiment_id, context)

    @staticmethod
    def _log_values(
        client, run_id: str, params: dict, metrics: dict[str, float], tags: dict[str, str]
    ) -> None:
        from mlflow.entities import Metric, Param, RunTag

        now = int(time.time() * 1000)
        clean_metrics = [
            Metric(key, float(value), now, 0)
            for key, value in metrics.items()
            if value is not None and value == value  # drops None and NaN
        ]
        clean_params = [Param(key, _param_text(value)) for key, value in params.items()]
        run_tags = [RunTag(key, str(value)) for key, value in tags.items()]
        client.log_batch(run_id, metrics=clean_metrics, params=clean_params, tags=run_tags)

    @staticmethod
    def _log_artifacts(client, run_id: str, artifacts: dict[str, object]) -> None:
        with tempfile.TemporaryDirectory() as folder:
            for name, value in artifacts.items():
                path = Path(folder) / name
                if isinstance(value, pd.DataFrame):
                    value.to_csv(path, index=value.index.name is not None)
                elif isinstance(value, bytes):
                    path.write_bytes(value)
                elif hasattr(value, "savefig"):
                    value.savefig(path, dpi=110, bbox_inches="tight")
                else:
                    path.write_text(str(value))
            client.log_artifacts(run_id, folder)


def _nested_tags(context, parent_id: str, tags: dict[str, str]) -> dict[str, str]:
    """The tags of a nested run of ``context``'s Dagster run: its parent, data set, Dagster run,
    host and process (for :meth:`MLflowTracking._reconcile`), and ``tags``."""
    from mlflow.utils.mlflow_tags import MLFLOW_PARENT_RUN_ID

    return {
        MLFLOW_PARENT_RUN_ID: parent_id,
        "dataset": context.partition_key,
        "dagster_run_id": context.run.run_id,
        HOST_TAG: socket.gethostname(),
        PID_TAG: str(os.getpid()),
        **run_process(context),
        **tags,
    }


def _create_nested(client, experiment_id: str, context, parent_id: str, run_name: str, tags):
    """A nested run under ``parent_id`` with the run's own tags and the Dagster ones."""
    return client.create_run(
        experiment_id, run_name=run_name, tags=_nested_tags(context, parent_id, tags)
    ).info.run_id


def _finish_parent(client, parent_id: str) -> None:
    """The parent run FINISHED between steps, unless a step failed (FAILED) or the run was
    interrupted (KILLED): then it stays so, whatever later steps do."""
    if client.get_run(parent_id).info.status not in ("FAILED", "KILLED"):
        client.set_terminated(parent_id, status="FINISHED")


def _pip_requirements() -> list[str]:
    """What a served library needs, at the versions installed here (no inference run)."""
    from importlib.metadata import version

    packages = (
        "mlflow", "numpy", "scipy", "pandas", "scikit-learn", "hmmlearn", "numba", "sktime"
    )  # fmt: skip
    return [f"{name}=={version(name)}" for name in packages]


def _param_text(value) -> str:
    if isinstance(value, (list, tuple, dict)):
        return json.dumps(value)[:6000]
    return str(value)[:6000]


def _artifact_location(tracking_uri: str) -> str | None:
    """For a SQLite store, artifacts go to ``mlartifacts/`` beside the database file; a tracking
    server chooses its own artifact store (None)."""
    parsed = urlparse(tracking_uri)
    if parsed.scheme != "sqlite":
        return None
    database = Path(tracking_uri[len("sqlite:///") :])
    return (database.parent / "mlartifacts").resolve().as_uri()
