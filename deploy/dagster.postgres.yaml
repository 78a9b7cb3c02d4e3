# A Dagster instance shared by a team: runs, event logs and schedules in Postgres instead of
# the SQLite files in $DAGSTER_HOME (the default). Copy to $DAGSTER_HOME/dagster.yaml, install
# the storage (pip install dagster-postgres==0.29.27, the version matching dagster 1.13.27)
# and set the DAGSTER_PG_* variables for every process (webserver, daemon, CLI, workers).
telemetry:
  enabled: false
nux:
  enabled: false  # no "Join the Dagster community" dialog on the first UI visit
storage:
  postgres:
    postgres_db:
      username:
        env: DAGSTER_PG_USERNAME
      password:
        env: DAGSTER_PG_PASSWORD
      hostname:
        env: DAGSTER_PG_HOST
      db_name:
        env: DAGSTER_PG_DB
      port: 5432

# Runs queue and start at most two at a time (one per core on the reference machine), and at
# most one per data set (partition): see resources/run_guard.py.
run_coordinator:
  module: dagster.core.run_coordinator
  class: QueuedRunCoordinator
  config:
    max_concurrent_runs: 2
    tag_concurrency_limits:
      - key: "dagster/partition"
        value:
          applyLimitPerUniqueValue: true
        limit: 1

# Asset values (the pickles of the FilesystemIOManager) stay in $DAGSTER_HOME/storage: put
# DAGSTER_HOME on a file system every machine sees, or every machine has its own values.
