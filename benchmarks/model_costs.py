"""Benchmark: what each motion model costs `make run`, from the run records of the last `make run`
(the Dagster instance at $DAGSTER_HOME, default .dagster/): per data set, the seconds its steps
took, summed per model branch (every asset and check named after the model: its models,
similarity, clusterings, sweep, subset check, evaluation, experiments, generation, library),
the shared steps (capture, segments, model_agreement, results) apart, and the run's wall time.

The paper's two models (dmp, hmm) and the shared steps are what the pipeline ran before the
trajectory, dtw and fused models came; their share of the same run is the "before" figure on
the same machine in the same run, without a second run's noise.

    DAGSTER_HOME=$PWD/.dagster .venv/bin/python benchmarks/model_costs.py

Writes benchmarks/results/model_costs.md.
"""

from __future__ import annotations

import argparse
import os
import sys
from collections import defaultdict
from pathlib import Path

sys.path.insert(0, str(Path(__file__).resolve().parent))
sys.path.insert(1, str(Path(__file__).resolve().parents[1]))
from common import write_results  # noqa: E402

from motion.models import MODEL_IDS  # noqa: E402

PROJECT = Path(__file__).resolve().parents[1]
PAPER_MODELS = MODEL_IDS[:2]  # the paper's DMP and HMM, first in the registry


def model_of(step_key: str) -> str:
    for model in MODEL_IDS:
        if step_key.endswith(f"_{model}") or step_key.startswith(f"{model}_"):
            return model
    return "shared"


def main(argv: list[str] | None = None) -> int:
    argparse.ArgumentParser(description=__doc__.split("\n")[0]).parse_args(argv)
    import dagster as dg

    os.environ.setdefault("DAGSTER_HOME", str(PROJECT / ".dagster"))
    rows = [
        "| data set | run wall time (s) | "
        + " | ".join(MODEL_IDS)
        + " | shared | steps of the paper's models + shared | all steps "
        "| added by the new models |",
        "|---|---:|" + "---:|" * (len(MODEL_IDS) + 4),
    ]
    with dg.DagsterInstance.get() as instance:
        latest: dict[str, object] = {}
        for run in instance.get_runs(limit=200):
            partition = run.tags.get("dagster/partition")
            if partition and partition not in latest and run.job_name == "everything":
                stats = instance.get_run_step_stats(run.run_id)
                if len(stats) > 20:  # a whole-graph run, not a --select of a few assets
                    latest[partition] = (run, stats)
        for partition, (run, stats) in sorted(latest.items()):
            seconds = defaultdict(float)
            for step in stats:
                if step.end_time and step.start_time:
                    seconds[model_of(step.step_key)] += step.end_time - step.start_time
            record = instance.get_run_record_by_id(run.run_id)
            wall = (record.end_time or 0) - (record.start_time or 0)
            before = sum(seconds[m] for m in PAPER_MODELS) + seconds["shared"]
            total = sum(seconds.values())
            rows.append(
                f"| {partition} | {wall:.0f} | "
                + " | ".join(f"{seconds[m]:.0f}" for m in MODEL_IDS)
                + f" | {seconds['shared']:.0f} | {before:.0f} | {total:.0f} | "
                f"{total / before - 1:+.0%} |"
            )
    write_results(
        PROJECT / "benchmarks" / "results" / "model_costs.md",
        "What each motion model costs make run",
        [
            "Seconds of step time per model branch (its assets and checks) in the last `make "
            "run` of each data set (two data sets side by side on the 2 cores, one thread each), "
            "from the Dagster run records.",
        ],
        rows,
    )
    return 0


if __name__ == "__main__":
    sys.exit(main())
