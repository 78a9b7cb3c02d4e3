# Run config for `dagster asset materialize ... -c deploy/console_info.yaml`: the console shows
# INFO and above (each clustering's one-line result, the evaluation tables) instead of Dagster's
# ~1000 DEBUG events. Give -c again for your own run config; the files are merged.
loggers:
  console:
    config:
      log_level: INFO
