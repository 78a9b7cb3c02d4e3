"""Benchmark: where a step's time goes on a small data set's whole graph (issue 50, item 3).

One in-process run of the job ``everything`` for one data set (default ``blocks``, 24
segments: every step's computation is small, so what is left is overhead), in a temporary
Dagster instance, MLflow store and output folders. Each step's wall time (its STEP_START to
its STEP_SUCCESS / STEP_FAILURE in the run's event log) is split into

- ``computation``: the asset's body (from its inputs loaded to its output handed over) less
  the MLflow and plot time inside it;
- ``mlflow``: every ``MlflowClient`` call, ``mlflow.pyfunc.log_model`` and the store's write
  lock (``resources.locks.exclusive``), outermost call counted once;
- ``plots``: building figures (``reports.plots``, ``motion.research.segment_map``) and rendering
them
  (``Figure.savefig``);
- ``io``: loading the inputs and storing the output (``resources.stored_values``);
- ``dagster``: the rest of the step (events, metadata, checks of the step's output).

Between two steps, the time the executor spends on neither is reported as ``between steps``.
Rows are per asset kind (the asset name without its model: ``ap``, ``models``, ``hac_ward``,
...), summed over the models.

    .venv/bin/python benchmarks/step_overhead.py [--dataset blocks] [--models dmp,hmm]

Writes benchmarks/results/step_overhead.md (and step_overhead_steps.csv beside it: one row per
step).
"""

from __future__ import annotations

import argparse
import functools
import itertools
import os
import re
import shutil
import sys
import tempfile
import time
from collections import defaultdict
from pathlib import Path

sys.path.insert(0, str(Path(__file__).resolve().parent))
sys.path.insert(1, str(Path(__file__).resolve().parents[1]))
from common import write_results  # noqa: E402

RESULTS = Path(__file__).resolve().parent / "results"
CATEGORIES = ("mlflow", "plots", "io")


class Clock:
    """Exclusive time per category: entering a category pauses the one it is called from;
    a call of a category inside the same category counts once (the outermost call)."""

    def __init__(self):
        self.stack: list[list] = []  # [category, started, depth]
        self.spans: list[tuple[str, float, float]] = []  # (category, start, end), exclusive
        self.marks: list[tuple[str, float]] = []  # ("loaded" | "storing", time)

    def wrap(self, category: str, function):
        clock = self

        @functools.wraps(function)
        def timed(*args, **kwargs):
            now = time.time()
            top = clock.stack[-1] if clock.stack else None
            if top is not None and top[0] == category:
                top[2] += 1
                try:
                    return function(*args, **kwargs)
                finally:
                    top[2] -= 1
            if top is not None:  # pause the outer category
                clock.spans.append((top[0], top[1], now))
            clock.stack.append([category, now, 0])
            try:
                return function(*args, **kwargs)
            finally:
                end = time.time()
                category_, started, _ = clock.stack.pop()
                clock.spans.append((category_, started, end))
                if clock.stack:
                    clock.stack[-1][1] = end  # the outer category resumes

        return timed

    def mark(self, what: str, function):
        clock = self

        @functools.wraps(function)
        def marked(*args, **kwargs):
            if what == "storing":
                clock.marks.append((what, time.time()))
            try:
                return function(*args, **kwargs)
            finally:
                if what == "loaded":
                    clock.marks.append((what, time.time()))

        return marked


def instrument(clock: Clock) -> None:
    """Wrap the calls each category counts (module attributes and class methods)."""
    import matplotlib.figure
    import mlflow.pyfunc
    from mlflow.tracking import MlflowClient

    import motion.research.segment_map
    import reports.plots
    import resources.locks
    import resources.mlflow_tracking
    import resources.stored_values

    for name in dir(MlflowClient):
        attribute = getattr(MlflowClient, name)
        if not name.startswith("_") and callable(attribute):
            setattr(MlflowClient, name, clock.wrap("mlflow", attribute))
    mlflow.pyfunc.log_model = clock.wrap("mlflow", mlflow.pyfunc.log_model)
    locked = clock.wrap("mlflow", resources.locks.exclusive)
    resources.locks.exclusive = locked
    resources.mlflow_tracking.exclusive = locked
    matplotlib.figure.Figure.savefig = clock.wrap("plots", matplotlib.figure.Figure.savefig)
    for module in (reports.plots, motion.research.segment_map):
        for name in dir(module):
            attribute = getattr(module, name)
            is_own = getattr(attribute, "__module__", None) == module.__name__
            if not name.startswith("_") and callable(attribute) and is_own:
                if not isinstance(attribute, type):
                    setattr(module, name, clock.wrap("plots", attribute))
    pickles = resources.stored_values._Pickles
    pickles.load_input = clock.mark("loaded", clock.wrap("io", pickles.load_input))
    pickles.handle_output = clock.mark("storing", clock.wrap("io", pickles.handle_output))


def asset_kind(step: str, models: tuple[str, ...], assets: set[str]) -> str:
    """``ap_dmp`` -> ``ap``, ``dmp_models`` -> ``models``; a step that is no asset (``assets``
    the asset names) is an asset check's."""
    if step not in assets:
        return "asset checks"
    for model in models:
        if step.endswith(f"_{model}"):
            return step.removesuffix(f"_{model}")
        if step.startswith(f"{model}_"):
            return step.removeprefix(f"{model}_")
    return re.sub(r"\W+", "_", step)


def split_steps(records, clock: Clock, models: tuple[str, ...], assets: set[str]) -> list[dict]:
    """One row per step: its wall seconds split into the categories (see the docstring)."""
    import dagster as dg

    starts, ends = {}, {}
    for entry in records:
        event = entry.dagster_event
        if event is None or event.step_key is None:
            continue
        if event.event_type == dg.DagsterEventType.STEP_START:
            starts[event.step_key] = entry.timestamp
        elif event.event_type in (
            dg.DagsterEventType.STEP_SUCCESS,
            dg.DagsterEventType.STEP_FAILURE,
        ):
            ends[event.step_key] = entry.timestamp
    rows = []
    for step, start in sorted(starts.items(), key=lambda item: item[1]):
        end = ends.get(step, start)
        inside = {c: 0.0 for c in CATEGORIES}
        for category, a, b in clock.spans:
            overlap = min(b, end) - max(a, start)
            if overlap > 0:
                inside[category] += overlap
        loaded = [t for what, t in clock.marks if what == "loaded" and start <= t <= end]
        storing = [t for what, t in clock.marks if what == "storing" and start <= t <= end]
        body_start = max(loaded) if loaded else start
        body_end = min(storing) if storing else end
        in_body = {c: 0.0 for c in ("mlflow", "plots")}
        for category, a, b in clock.spans:
            if category in in_body:
                overlap = min(b, body_end) - max(a, body_start)
                if overlap > 0:
                    in_body[category] += overlap
        body = max(body_end - body_start, 0.0)
        computation = max(body - sum(in_body.values()), 0.0)
        wall = end - start
        rest = wall - computation - inside["mlflow"] - inside["plots"] - inside["io"]
        rows.append(
            {
                "step": step,
                "kind": asset_kind(step, models, assets),
                "start": start,
                "end": end,
                "wall": wall,
                "computation": computation,
                "mlflow": inside["mlflow"],
                "plots": inside["plots"],
                "io": inside["io"],
                "dagster": max(rest, 0.0),
            }
        )
    return rows


def run(dataset: str, models: str | None) -> tuple[list[dict], float, tuple[str, ...]]:
    """The job's run on ``dataset`` in fresh stores: (step rows, run wall seconds, models)."""
    folder = Path(tempfile.mkdtemp(prefix="step-overhead-"))
    source = Path(__file__).resolve().parents[1] / "data" / dataset
    shutil.copytree(source, folder / "data" / dataset)
    os.environ.update(
        DAGSTER_HOME=str(folder / "home"),
        MOTION_DATA_DIR=str(folder / "data"),
        MOTION_DOCS_DIR=str(folder / "docs"),
        MOTION_LIBRARY_DIR=str(folder / "libraries"),
        MLFLOW_TRACKING_URI=f"sqlite:///{folder / 'mlflow.db'}",
    )
    (folder / "home").mkdir()
    clock = Clock()
    instrument(clock)
    import dagster as dg

    from pipelines.definitions import ASSETS, asset_selection_for, defs, everything_job
    from resources.model_choice import model_choice

    choice = model_choice(folder / "data" / dataset, models)
    selection = asset_selection_for(choice.models)
    with dg.DagsterInstance.get() as instance:
        instance.add_dynamic_partitions("datasets", [dataset])
        started = time.perf_counter()
        result = defs.resolve_job_def(everything_job.name).execute_in_process(
            partition_key=dataset,
            instance=instance,
            asset_selection=selection,
            run_config={"loggers": {"console": {"config": {"log_level": "WARNING"}}}},
            raise_on_error=False,
        )
        seconds = time.perf_counter() - started
        if not result.success:
            print("the run failed; the rows below are of the steps that ran", file=sys.stderr)
        records = instance.all_logs(result.run_id)
        assets = {key.to_user_string() for asset in ASSETS for key in asset.keys}
        rows = split_steps(records, clock, choice.models, assets)
    shutil.rmtree(folder, ignore_errors=True)
    return rows, seconds, choice.models


def table(rows: list[dict]) -> list[str]:
    """Markdown rows per asset kind, the largest wall time first, and the total."""
    by_kind: dict[str, dict] = defaultdict(lambda: defaultdict(float))
    for row in rows:
        kind = by_kind[row["kind"]]
        kind["steps"] += 1
        for key in ("wall", "computation", "mlflow", "plots", "io", "dagster"):
            kind[key] += row[key]
    header = [
        "| asset kind | steps | step s | computation s | mlflow s | plots s | io s | dagster s |",
        "|---|---:|---:|---:|---:|---:|---:|---:|",
    ]
    ordered = sorted(by_kind.items(), key=lambda item: -item[1]["wall"])
    total = defaultdict(float)
    lines = []
    for kind, values in ordered:
        for key, value in values.items():
            total[key] += value
        lines.append(
            f"| {kind} | {values['steps']:.0f} | {values['wall']:.2f} | "
            f"{values['computation']:.2f} | {values['mlflow']:.2f} | {values['plots']:.2f} | "
            f"{values['io']:.2f} | {values['dagster']:.2f} |"
        )
    lines.append(
        f"| **all** | {total['steps']:.0f} | {total['wall']:.2f} | {total['computation']:.2f} | "
        f"{total['mlflow']:.2f} | {total['plots']:.2f} | {total['io']:.2f} | "
        f"{total['dagster']:.2f} |"
    )
    return header + lines


def main(argv: list[str] | None = None) -> int:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--dataset", default="blocks", help="an embedded data set (data/NAME)")
    parser.add_argument("--models", help="comma-separated model ids (default: every model)")
    parser.add_argument("--label", default="", help="a word for the results' title")
    args = parser.parse_args(argv)
    rows, seconds, models = run(args.dataset, args.models)
    rows.sort(key=lambda row: row["start"])
    between = sum(
        max(later["start"] - earlier["end"], 0.0) for earlier, later in itertools.pairwise(rows)
    )
    steps = sum(row["wall"] for row in rows)
    RESULTS.mkdir(exist_ok=True)
    with open(RESULTS / "step_overhead_steps.csv", "w") as file:
        keys = ["step", "kind", "wall", "computation", "mlflow", "plots", "io", "dagster"]
        file.write(",".join(keys) + "\n")
        for row in rows:
            file.write(",".join(str(row[k]) for k in keys[:2]))
            file.write("," + ",".join(f"{row[k]:.4f}" for k in keys[2:]) + "\n")
    notes = [
        f"`{args.dataset}`, the job `everything` in process, models {', '.join(models)}"
        f"{' (' + args.label + ')' if args.label else ''}; one run on the 2-core machine.",
        "",
        f"**{len(rows)} steps: {steps:.1f} s of step time; the run {seconds:.1f} s "
        f"({between:.1f} s between steps).**",
        "",
        "How each step's time is split: see benchmarks/step_overhead.py. Per step: "
        "benchmarks/results/step_overhead_steps.csv.",
    ]
    write_results(RESULTS / "step_overhead.md", "Where a step's time goes", notes, table(rows))
    return 0


if __name__ == "__main__":
    sys.exit(main())
