"""`make run`: materialize every asset for every data set under the data root, then print the
comparison tables. Runs are recorded in the Dagster instance at $DAGSTER_HOME (so they show in
the UI) and logged to MLflow.

    python -m pipelines.run_all [--dataset NAME ...] [--select ASSET ...]

With ``--select`` only those assets are materialized, their inputs read from the last run's
stored values (``--select experiments_dmp --select experiments_hmm --select results
--select results_report`` regenerates docs/results.md: ``make results``).
"""

from __future__ import annotations

import argparse
import sys

import dagster as dg

from motion.capture import list_datasets
from pipelines.definitions import ASSETS, defs, everything_job
from pipelines.partitions import register_datasets
from resources.mlflow_tracking import experiment_id_of, runs_page
from resources.paths import (
    dagster_home,
    data_root,
    default_tracking_uri,
    docs_dir,
    mlflow_ui_address,
)


def main(argv: list[str] | None = None) -> int:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--dataset", action="append", help="only this data set (repeatable)")
    parser.add_argument("--log-level", default="INFO", help="Dagster console log level")
    parser.add_argument(
        "--select", action="append", help="only this asset (repeatable); inputs from storage"
    )
    args = parser.parse_args(argv)
    known = list_datasets(data_root())
    names = args.dataset or known
    unknown = sorted(set(names) - set(known))
    if unknown:
        print(f"unknown data set(s) {unknown}; under {data_root()} there are {known}")
        return 2
    if not names:
        print(f"no data sets under {data_root()} (folders with recordings/*.csv)")
        return 2
    asset_names = {asset.key.to_user_string() for asset in ASSETS}
    unknown_assets = sorted(set(args.select or []) - asset_names)
    if unknown_assets:
        print(f"unknown asset(s) {unknown_assets}; the assets are {sorted(asset_names)}")
        return 2

    # The same instance as `make ui` and the CLI, so the runs show in the UI.
    dagster_home()
    instance = dg.DagsterInstance.get()
    register_datasets(instance, names)
    failures = []
    for name in names:
        count = len(args.select) if args.select else len(ASSETS)
        print(f"\n=== {name}: materializing {count} assets ===", flush=True)
        # the named job (not an ephemeral one), so that the run shows as "everything" on the
        # UI's Overview timeline; in-process, one step at a time
        result = defs.resolve_job_def(everything_job.name).execute_in_process(
            partition_key=name,
            instance=instance,
            asset_selection=[dg.AssetKey(key) for key in args.select] if args.select else None,
            run_config={"loggers": {"console": {"config": {"log_level": args.log_level}}}},
            raise_on_error=False,
        )
        failures += [(name, step, message) for step, message in step_failures(result)]
        if not result.success and not any(failure[0] == name for failure in failures):
            failures.append((name, "run", f"failed without a step error; see run {result.run_id}"))
        if args.select:
            print(f"Dagster run {result.run_id}")
        else:
            print_tables(result, name)
    try:
        experiment_id = experiment_id_of(default_tracking_uri())
    except Exception:  # noqa: BLE001 - only for the hint below; the run itself is done
        experiment_id = None
    ui = mlflow_ui_address(default_tracking_uri())
    mlflow_page = runs_page(ui, experiment_id) if experiment_id else ui
    print(
        "\nNext:\n"
        f"  {docs_dir() / 'results.md'}: the report\n"
        "  make ui: the runs and assets in the Dagster UI (http://127.0.0.1:3000)\n"
        f"  make mlflow-ui: every clustering in MLflow, {mlflow_page} "
        f"(store {default_tracking_uri()}, experiment motion-prototypes)"
    )
    if failures:
        # last, so that the cause is what a user sees at the end of a long log
        print(f"\n{len(failures)} step(s) failed; the other branches' results are above:")
        for name, step, message in failures:
            print(f"FAILED {name} · {step}: {message}")
        return 1
    return 0


def step_failures(result) -> list[tuple[str, str]]:
    """(step, the error's own message) for every failed step of ``result``.

    Dagster wraps an asset's exception in "Error occurred while executing op ..."; the cause
    at the bottom of the chain is what the asset said (file, line, problem).
    """
    failures = []
    for event in result.all_events:
        if event.is_step_failure:
            error = event.event_specific_data.error
            while error.cause is not None:
                error = error.cause
            failures.append((event.step_key, error.message.strip()))
    return failures


def print_tables(result, name: str) -> None:
    """The evaluation table and sweep summary of every model whose branch materialized."""
    done = {
        event.asset_key.to_user_string()
        for event in result.all_events
        if event.event_type_value == "ASSET_MATERIALIZATION"
    }
    for model in ("dmp", "hmm"):
        if f"evaluation_{model}" not in done:
            print(f"\n{name} · {model.upper()} models: not materialized (see FAILED below)")
            continue
        print(f"\n{name} · {model.upper()} models")
        table = result.output_for_node(f"evaluation_{model}")
        print(table.round(3).to_markdown(index=False))
        if f"preference_sweep_{model}" not in done:
            continue
        sweep = result.output_for_node(f"preference_sweep_{model}")
        print(
            f"AP at the median preference ({sweep.median.preference:.4g}): "
            f"{sweep.median.n_clusters} clusters; at the minimum "
            f"({sweep.min.preference:.4g}): {sweep.min.n_clusters} clusters."
        )
        ranges = sweep.ranges
        print("Stable preference ranges (2 or more grid points):")
        print(ranges[ranges["n_points"] >= 2].round(4).to_markdown(index=False))
    print(f"Dagster run {result.run_id}")


if __name__ == "__main__":
    sys.exit(main())
