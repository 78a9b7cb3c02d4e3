# The project's Dagster instance ($DAGSTER_HOME, `.dagster/` in the project by default): run,
# event and schedule storage in SQLite files in that folder (Dagster's default). `make` and
# `python -m pipelines.run_all` copy this file there when the folder has no dagster.yaml; for a
# shared instance use dagster.postgres.yaml instead.
telemetry:
  enabled: false  # the machines this runs on may have no internet; no first-run banner either
nux:
  enabled: false  # no "Join the Dagster community" dialog over the first page of the UI
# One run per data set at a time: the runs the daemon launches (the UI's Materialize, the
# sensor, the schedule) wait in the queue while another run of the same data set (partition) is
# in progress; a run started outside the queue (dagster job execute, run_all) is refused in one
# line instead (resources/run_guard.py).
concurrency:
  runs:
    tag_concurrency_limits:
      - key: "dagster/partition"
        value:
          applyLimitPerUniqueValue: true
        limit: 1
