"""`make run`: materialize every asset for every data set under the data root, then print the
comparison tables. Runs are recorded in the Dagster instance at $DAGSTER_HOME (so they show in
the UI) and logged to MLflow.

    python -m pipelines.run_all [--dataset NAME ...]
"""

from __future__ import annotations

import argparse
import os
import sys
from pathlib import Path

import dagster as dg

from pipelines.definitions import ASSETS, RESOURCES
from pipelines.partitions import datasets
from pipelines.settings import PROJECT_DIR, data_root, default_tracking_uri


def main(argv: list[str] | None = None) -> int:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--dataset", action="append", help="only this data set (repeatable)")
    parser.add_argument("--log-level", default="INFO", help="Dagster console log level")
    args = parser.parse_args(argv)
    known = datasets.get_partition_keys()
    names = args.dataset or known
    unknown = sorted(set(names) - set(known))
    if unknown:
        print(f"unknown data set(s) {unknown}; under {data_root()} there are {known}")
        return 2
    if not names:
        print(f"no data sets under {data_root()} (folders with recordings/*.csv)")
        return 2

    # The same instance as `make ui` and the CLI, so the runs show in the UI.
    os.environ.setdefault("DAGSTER_HOME", str(PROJECT_DIR / ".dagster"))
    Path(os.environ["DAGSTER_HOME"]).mkdir(parents=True, exist_ok=True)
    instance = dg.DagsterInstance.get()
    failed = []
    for name in names:
        print(f"\n=== {name}: materializing {len(ASSETS)} assets ===", flush=True)
        result = dg.materialize(
            ASSETS,
            partition_key=name,
            resources=RESOURCES,
            instance=instance,
            run_config={"loggers": {"console": {"config": {"log_level": args.log_level}}}},
            raise_on_error=False,
        )
        if not result.success:
            failed.append(name)
            for event in result.all_events:
                if event.is_step_failure:
                    print(f"FAILED {event.step_key}: {event.event_specific_data.error.message}")
            continue
        for model in ("dmp", "hmm"):
            print(f"\n{name} · {model.upper()} models")
            table = result.output_for_node(f"evaluation_{model}")
            print(table.round(3).to_markdown(index=False))
            sweep = result.output_for_node(f"preference_sweep_{model}")
            print(
                f"AP at the median preference ({sweep['median']['preference']:.4g}): "
                f"{sweep['median']['n_clusters']} clusters; at the minimum "
                f"({sweep['min']['preference']:.4g}): {sweep['min']['n_clusters']} clusters."
            )
            ranges = sweep["ranges"]
            print("Stable preference ranges (2 or more grid points):")
            print(ranges[ranges["n_points"] >= 2].round(4).to_markdown(index=False))
        print(f"Dagster run {result.run_id}")
    print(f"\nMLflow store: {default_tracking_uri()} (experiment motion-prototypes)")
    if failed:
        print(f"data sets that failed: {failed}")
        return 1
    return 0


if __name__ == "__main__":
    sys.exit(main())
