"""Reprocessing without anyone clicking: a nightly schedule and a sensor on the data root.

Both start switched off (turn them on in the UI under Automation, or with
``dagster schedule start`` / ``dagster sensor start``) and need the daemon (``make ui`` runs
one; ``dagster-daemon run`` alone does too).

- ``nightly_reprocessing``: every data set once a night; cron from ``$MOTION_SCHEDULE_CRON``
  (default ``0 2 * * *``, UTC).
- ``dataset_sensor``: every ``$MOTION_SENSOR_INTERVAL`` seconds (default 30) it registers new
  data-set folders as partitions and requests a run for each data set whose content hash
  differs from the one recorded at its last ``capture`` materialization. The run key is the
  data set and hash, so one version is requested once, even if its run fails (a broken file
  is not retried until it changes).

Each run materializes the models its data set chooses (``$MOTION_MODELS``, else ``models =
[...]`` in its ``dataset.toml``, else every model: resources/model_choice.py),
named in the run's ``motion.models`` tag.
"""

from __future__ import annotations

import os

import dagster as dg

from assets_defs.partitions import HASH_KEY, PARTITIONS_NAME, dataset_fingerprint, datasets
from motion.data.capture import list_datasets
from resources.model_choice import run_choice
from resources.paths import data_root

SCHEDULE_CRON = os.environ.get("MOTION_SCHEDULE_CRON", "0 2 * * *")
SENSOR_INTERVAL = int(os.environ.get("MOTION_SENSOR_INTERVAL", "30"))


def recorded_fingerprint(instance: dg.DagsterInstance, name: str) -> str | None:
    """The content hash recorded by the last ``capture`` materialization of data set ``name``."""
    records = instance.fetch_materializations(
        dg.AssetRecordsFilter(asset_key=dg.AssetKey("capture"), asset_partitions=[name]), limit=1
    ).records
    if not records:
        return None
    metadata = records[0].asset_materialization.metadata
    entry = metadata.get(HASH_KEY)
    return None if entry is None else str(entry.value)


def chosen_run(name: str, selection_for, **request) -> dg.RunRequest:
    """The run request for data set ``name`` with its models' assets (``selection_for`` from
    pipelines/definitions.py); a data set whose choice cannot be read runs every asset (its
    ``capture`` then fails, naming the file and the problem)."""
    try:
        choice = run_choice(data_root() / name)
    except ValueError:  # an unknown id in $MOTION_MODELS (the definitions refuse it at load)
        selection, models = None, "every model"
    else:
        selection, models = selection_for(choice.models), ",".join(choice.models)
    tags = {**request.pop("tags", {}), "motion.models": models}
    return dg.RunRequest(partition_key=name, asset_selection=selection, tags=tags, **request)


def sensor_and_schedule(job: dg.JobDefinition, selection_for):
    """The data-root sensor and the nightly schedule of ``job``, each run of a data set with
    the assets ``selection_for(models)`` gives for the models it chooses."""

    @dg.sensor(
        name="dataset_sensor",
        job=job,
        minimum_interval_seconds=SENSOR_INTERVAL,
        default_status=dg.DefaultSensorStatus.STOPPED,
        description="Registers new data-set folders and re-runs data sets whose content changed",
    )
    def dataset_sensor(context: dg.SensorEvaluationContext) -> dg.SensorResult:
        names = list_datasets(data_root())
        known = set(context.instance.get_dynamic_partitions(PARTITIONS_NAME))
        new = [name for name in names if name not in known]
        requests = []
        for name in names:
            digest = dataset_fingerprint(data_root() / name)
            recorded = recorded_fingerprint(context.instance, name)
            if recorded == digest:
                continue
            reason = "new data set" if recorded is None else "content changed"
            context.log.info(f"{name}: {reason} ({digest[:12]}), requesting a run")
            requests.append(
                chosen_run(
                    name,
                    selection_for,
                    run_key=f"{name}:{digest}",
                    tags={"motion.reason": reason, "motion.content_hash": digest},
                )
            )
        return dg.SensorResult(
            run_requests=requests,
            dynamic_partitions_requests=[datasets.build_add_request(new)] if new else [],
        )

    @dg.schedule(
        name="nightly_reprocessing",
        job=job,
        cron_schedule=SCHEDULE_CRON,
        execution_timezone="UTC",
        default_status=dg.DefaultScheduleStatus.STOPPED,
        description="Re-materializes every registered data set",
    )
    def nightly_reprocessing(context: dg.ScheduleEvaluationContext):
        registered = set(context.instance.get_dynamic_partitions(PARTITIONS_NAME))
        when = context.scheduled_execution_time.isoformat()
        return [
            chosen_run(name, selection_for, run_key=f"{name}:{when}")
            for name in list_datasets(data_root())
            if name in registered
        ]

    return dataset_sensor, nightly_reprocessing
