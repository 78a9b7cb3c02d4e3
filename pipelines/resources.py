"""MLflow as a Dagster resource: one parent run per Dagster run and data set, one nested run per
clustering (see DESIGN.md, "MLflow").

Assets of one Dagster run execute in separate processes, so the parent run is found-or-created
under an exclusive file lock, one per store (keyed by the tracking URI, so that unrelated
checkouts and stores on one machine never wait on each other). The same lock serialises writes
to a local SQLite store, which does not like concurrent writers; an ``mlflow server`` handles
concurrency itself.
"""

from __future__ import annotations

import hashlib
import json
import tempfile
import time
from pathlib import Path
from urllib.parse import urlparse

import dagster as dg
import pandas as pd
from pydantic import Field

from pipelines.locks import exclusive
from pipelines.settings import EXPERIMENT_NAME, default_tracking_uri

PARENT_TAG = "motion.run_level"  # "parent" on the per-run-and-data-set parent runs


class MLflowTracking(dg.ConfigurableResource):
    """Logs clusterings to MLflow. ``tracking_uri`` empty: ``$MLFLOW_TRACKING_URI`` or the
    project's ``mlflow.db``."""

    tracking_uri: str = Field(default="", description="MLflow tracking URI; empty = default")
    experiment_name: str = Field(default=EXPERIMENT_NAME)

    def resolved_uri(self) -> str:
        return self.tracking_uri or default_tracking_uri()

    def lock_name(self) -> str:
        """The name of this store's write lock (see :func:`pipelines.locks.exclusive`)."""
        return "mlflow-" + hashlib.sha1(self.resolved_uri().encode()).hexdigest()[:16]

    def _client(self):
        from mlflow.tracking import MlflowClient

        return MlflowClient(tracking_uri=self.resolved_uri())

    def _experiment_id(self, client) -> str:
        experiment = client.get_experiment_by_name(self.experiment_name)
        if experiment is not None:
            return experiment.experiment_id
        return client.create_experiment(
            self.experiment_name, artifact_location=_artifact_location(self.resolved_uri())
        )

    def _parent_run_id(self, client, experiment_id: str, dagster_run_id: str, dataset: str) -> str:
        found = client.search_runs(
            [experiment_id],
            filter_string=(
                f"tags.`{PARENT_TAG}` = 'parent' and tags.dagster_run_id = '{dagster_run_id}' "
                f"and tags.dataset = '{dataset}'"
            ),
            max_results=1,
        )
        if found:
            return found[0].info.run_id
        run = client.create_run(
            experiment_id,
            run_name=f"{dataset} · {dagster_run_id[:8]}",
            tags={PARENT_TAG: "parent", "dataset": dataset, "dagster_run_id": dagster_run_id},
        )
        return run.info.run_id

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
        """Log one nested run under the parent of (the Dagster run, the data set = the asset's
        partition) of ``context``; returns the MLflow run id.

        ``artifacts`` maps file names to DataFrames (CSV), matplotlib figures (PNG), bytes
        (written as they are) or text.
        Metric values that are None or NaN are left out (e.g. ARI without labels).
        """
        from mlflow.utils.mlflow_tags import MLFLOW_PARENT_RUN_ID

        dagster_run_id, dataset = context.run.run_id, context.partition_key
        with exclusive(self.lock_name()):
            client = self._client()
            experiment_id = self._experiment_id(client)
            parent_id = self._parent_run_id(client, experiment_id, dagster_run_id, dataset)
            all_tags = {"dataset": dataset, "dagster_run_id": dagster_run_id, **tags}
            run = client.create_run(
                experiment_id,
                run_name=run_name,
                tags={MLFLOW_PARENT_RUN_ID: parent_id, **all_tags},
            )
            run_id = run.info.run_id
            try:
                self._log_values(client, run_id, params, metrics)
                if artifacts:
                    self._log_artifacts(client, run_id, artifacts)
            except Exception:
                client.set_terminated(run_id, status="FAILED")
                raise
            client.set_terminated(run_id, status="FINISHED")
            client.set_terminated(parent_id, status="FINISHED")
            return run_id

    def log_to_parent(self, context, *, artifacts: dict[str, object]) -> str:
        """Attach artifacts (e.g. the evaluation table) to the parent run of ``context``'s
        Dagster run and data set; returns its id."""
        dagster_run_id, dataset = context.run.run_id, context.partition_key
        with exclusive(self.lock_name()):
            client = self._client()
            experiment_id = self._experiment_id(client)
            parent_id = self._parent_run_id(client, experiment_id, dagster_run_id, dataset)
            self._log_artifacts(client, parent_id, artifacts)
            client.set_terminated(parent_id, status="FINISHED")
            return parent_id

    @staticmethod
    def _log_values(client, run_id: str, params: dict, metrics: dict[str, float]) -> None:
        from mlflow.entities import Metric, Param

        now = int(time.time() * 1000)
        clean_metrics = [
            Metric(key, float(value), now, 0)
            for key, value in metrics.items()
            if value is not None and value == value  # drops None and NaN
        ]
        clean_params = [Param(key, _param_text(value)) for key, value in params.items()]
        client.log_batch(run_id, metrics=clean_metrics, params=clean_params)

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
