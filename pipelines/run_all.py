"""`make run`: materialize every asset for every data set under the data root, then print the
comparison tables. Runs are recorded in the Dagster instance at $DAGSTER_HOME (so they show in
the UI) and logged to MLflow.

    python -m pipelines.run_all [--dataset NAME ...] [--models dmp,hmm] [--select ASSET ...]
                                [--jobs N]

Several data sets run at once, each in its own process (``--jobs``, default one per core):
every step of a data set is small, so the cores are best used by whole data sets side by side
rather than by a multiprocess executor, whose process per step costs more than most steps (see
pipelines/executors.py). Each process runs one thread per core it has (``NUMBA_NUM_THREADS``);
its Dagster log goes to ``$DAGSTER_HOME/logs/run_all-<data set>.log`` (the UI shows the runs
live), its tables to this output when it ends; ``results_report`` (docs/results.md) runs once
at the end, from every data set's stored section. ``--jobs 1`` runs the data sets one after
the other in this process with the log on the console, as a single data set always does.

``--models`` (else ``$MOTION_MODELS``, else the data set's ``models = [...]`` in its
``dataset.toml``) runs those motion models' branches only, with the models they use
(resources/model_choice.py).

With ``--select`` only those assets are materialized (one data set after the other), their
inputs read from the last run's stored values; ``--report`` selects every model's experiments,
``results`` and ``results_report``, which regenerates docs/results.md (``make results``).
"""

from __future__ import annotations

import argparse
import os
import signal
import subprocess
import sys
import tempfile
import time

from resources.paths import PROJECT_DIR

# make run's instance unless DAGSTER_HOME names another, set before the definitions load (their
# loading registers the data-set partitions in it)
os.environ.setdefault("DAGSTER_HOME", str(PROJECT_DIR / ".dagster"))

import dagster as dg  # noqa: E402
from upath import UPath  # noqa: E402

from assets_defs.partitions import register_datasets  # noqa: E402
from motion.data.capture import dataset_name_problem, list_datasets  # noqa: E402
from motion.models import MODEL_IDS  # noqa: E402
from motion.settings import HEADLINE_MODEL  # noqa: E402
from pipelines.definitions import ASSETS, asset_selection_for, defs, everything_job  # noqa: E402
from pipelines.executors import step_threads  # noqa: E402
from pipelines.progress import ProgressLines  # noqa: E402
from resources.mlflow_search import experiment_id_of, runs_page
from resources.mlflow_tracking import MLflowTracking, MLflowUnreachable, bound_mlflow_requests
from resources.model_choice import ENVIRONMENT, ModelChoice, run_choice  # noqa: E402
from resources.paths import (
    dagster_home,
    data_root,
    default_tracking_uri,
    docs_dir,
    mlflow_ui_address,
    storage_dir,
)
from resources.run_guard import (  # noqa: E402
    DataSetBusy,
    check_data_set_free,
    holding_data_set,
    process_tags,
)
from resources.stored_values import STORED_ONLY_TAG, load_value  # noqa: E402


class Refused(Exception):
    """run_all cannot start: the one line to print (exit status 2)."""


def parse_arguments(argv: list[str] | None) -> argparse.Namespace:
    """The command line; ``--report`` adds the report's assets to ``--select``."""
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--dataset", action="append", help="only this data set (repeatable)")
    parser.add_argument(
        "--models",
        help="only these motion models' branches, comma-separated (e.g. dmp,hmm; default: "
        f"${ENVIRONMENT}, else the data set's dataset.toml models, else every model: "
        f"{','.join(MODEL_IDS)})",
    )
    parser.add_argument("--log-level", default="INFO", help="Dagster console log level")
    parser.add_argument(
        "--select", action="append", help="only this asset (repeatable); inputs from storage"
    )
    parser.add_argument(
        "--report",
        action="store_true",
        help="only the report: every experiments_<model>, results and results_report",
    )
    parser.add_argument(
        "--jobs",
        type=int,
        default=0,
        help="data sets at once, each in its own process (default: one per core); 1 = one "
        "after the other in this process",
    )
    parser.add_argument(
        "--without-report",
        action="store_true",
        help="leave out results_report (a parallel run writes it once at the end)",
    )
    args = parser.parse_args(argv)
    if args.report:
        report = [f"experiments_{model}" for model in MODEL_IDS] + ["results", "results_report"]
        args.select = [*(args.select or []), *report]
    if args.models is not None and args.select:
        parser.error(
            "--models chooses the branches of a whole run; with --select (or --report) "
            "name the assets instead"
        )
    if args.jobs < 0:
        parser.error(f"--jobs must be 0 (one per core) or more, got {args.jobs}")
    return args


def chosen_datasets(named: list[str] | None) -> list[str]:
    """The data sets to run: those ``named`` on the command line (a bad name refused), else
    every folder under the data root (a folder with a bad name left out, with one line)."""
    known = list_datasets(data_root())
    problems = {name: dataset_name_problem(name) for name in named or known}
    if named and any(problems.values()):  # named on the command line: refused
        raise Refused(f"{data_root()}: {next(p for p in problems.values() if p)}")
    for name, problem in problems.items():  # listed from the data root: left out
        if problem:
            print(f"left out {data_root() / name}: {problem}")
    names = [name for name, problem in problems.items() if not problem]
    unknown = sorted(set(names) - set(known))
    if unknown:
        raise Refused(f"unknown data set(s) {unknown}; under {data_root()} there are {known}")
    if not names:
        raise Refused(f"no data sets under {data_root()} (folders with recordings/*.csv)")
    return names


def chosen_models(names: list[str], given: str | None) -> dict[str, ModelChoice]:
    """Each data set's choice of motion models; Refused (one line) for an unknown model id of
    ``--models`` or ``$MOTION_MODELS``. A data set whose ``dataset.toml`` cannot be read runs
    every model: its ``capture`` fails naming the file and the problem, the others go on."""
    choices = {}
    for name in names:
        try:
            choices[name] = run_choice(data_root() / name, given)
        except ValueError as error:
            raise Refused(f"run_all: {error}") from None
    return choices


def check_selection(selection: list[str] | None) -> None:
    """Refuse an asset name the definitions do not have, listing the ones they do."""
    asset_names = {asset.key.to_user_string() for asset in ASSETS}
    unknown_assets = sorted(set(selection or []) - asset_names)
    if unknown_assets:
        raise Refused(f"unknown asset(s) {unknown_assets}; the assets are {sorted(asset_names)}")


def ready_instance() -> dg.DagsterInstance:
    """Both stores answer before anything runs (one line naming the one that does not); the
    same Dagster instance as `make ui` and the CLI, so the runs show in the UI."""
    bound_mlflow_requests()
    try:
        MLflowTracking().check_reachable()
    except MLflowUnreachable as error:
        raise Refused(f"run_all: {error}") from None
    try:
        home = dagster_home()
        probe = home / ".write-probe"
        probe.write_text("")
        probe.unlink()
        return dg.DagsterInstance.get()
    except OSError as error:
        raise Refused(
            f"run_all: DAGSTER_HOME {os.environ.get('DAGSTER_HOME')}: cannot be used "
            f"({error.strerror or error}); point it at a folder this user can write"
        ) from None


def run_everything(instance, choices: dict[str, ModelChoice], args: argparse.Namespace) -> list:
    """Every data set's run of its models (``choices``: data set -> its models; side by side in
    processes, or one after the other here), then the report unless left out; returns the
    failures as (data set, step, message)."""
    names = list(choices)
    jobs = min(args.jobs or os.cpu_count() or 1, len(names))
    if jobs > 1 and not args.select:
        failures = run_side_by_side(instance, names, jobs, args.log_level, args.models)
        if not args.without_report:
            print("\n=== results_report: docs/results.md from every data set ===", flush=True)
            failures += run_assets(instance, names[0], ["results_report"], args.log_level)
        return failures
    asset_names = {asset.key.to_user_string() for asset in ASSETS}
    failures = []
    for name, choice in choices.items():
        selection = args.select
        if not selection:
            keys = asset_selection_for(choice.models)
            chosen = {key.to_user_string() for key in keys} if keys else asset_names
            if args.without_report:
                chosen = chosen - {"results_report"}
            selection = None if chosen == asset_names else sorted(chosen)
        count = len(selection) if selection else len(ASSETS)
        models = "" if args.select else f", {choice.describe()}"
        print(f"\n=== {name}: materializing {count} assets{models} ===", flush=True)
        failures += run_assets(
            instance, name, selection, args.log_level, not args.select, choice.models
        )
    return failures


def print_next_steps() -> None:
    """The headline model and where to look next (the report, the Dagster UI, MLflow)."""
    try:
        experiment_id = experiment_id_of(default_tracking_uri())
    except Exception:  # noqa: BLE001 - only for the hint below; the run itself is done
        experiment_id = None
    ui = mlflow_ui_address(default_tracking_uri())
    mlflow_page = runs_page(ui, experiment_id) if experiment_id else ui
    print(
        f"\nHeadline model: {HEADLINE_MODEL} (the library's, chosen by the rule in "
        "docs/results.md on the shared data sets: its answer is the one to believe)"
    )
    print(
        "\nNext:\n"
        f"  {docs_dir() / 'results.md'}: the report\n"
        "  make ui: the runs and assets in the Dagster UI (http://127.0.0.1:3000)\n"
        f"  make mlflow-ui: every clustering in MLflow, {mlflow_page} "
        f"(store {default_tracking_uri()}, experiment motion-prototypes)"
    )


def main(argv: list[str] | None = None) -> int:
    args = parse_arguments(argv)
    try:
        names = chosen_datasets(args.dataset)
        choices = chosen_models(names, args.models)
        check_selection(args.select)
        instance = ready_instance()
    except Refused as refusal:
        print(refusal)
        return 2
    register_datasets(instance, names)
    failures = run_everything(instance, choices, args)
    if args.without_report:  # a data set of a parallel run: the caller sums up, line by line
        for name, step, message in failures:
            print(f"FAILED {name} · {step}: {' / '.join(message.splitlines())}")
        return 1 if failures else 0
    print_next_steps()
    if failures:
        # last, so that the cause is what a user sees at the end of a long log
        print(f"\n{len(failures)} step(s) failed; the other branches' results are above:")
        for name, step, message in failures:
            print(f"FAILED {name} · {step}: {message}")
        return 1
    return 0


def run_assets(
    instance,
    name: str,
    selection: list[str] | None,
    log_level: str,
    tables: bool = False,
    models: tuple[str, ...] = MODEL_IDS,
) -> list:
    """Materialize ``selection`` (None: every asset) for data set ``name`` in this process and
    print the run's id, or with ``tables`` its comparison tables; returns the failures as
    (data set, step, message)."""
    # one run per data set at a time (execute_in_process does not go through the job's
    # executor, whose claim does the same for the CLI's runs); this process named in the tags
    try:
        with holding_data_set(instance, name, "a run_all run"):  # before its run exists
            check_data_set_free(instance, name)
            # the named job (not an ephemeral one), so that the run shows as "everything" on
            # the UI's Overview timeline; in-process, one step at a time
            result = defs.resolve_job_def(everything_job.name).execute_in_process(
                partition_key=name,
                instance=instance,
                # the values stay in the store, not in the result too (the tables read them)
                tags={**process_tags(), STORED_ONLY_TAG: "true"},
                asset_selection=[dg.AssetKey(key) for key in selection] if selection else None,
                run_config={"loggers": {"console": {"config": {"log_level": log_level}}}},
                raise_on_error=False,
            )
    except DataSetBusy as error:
        print(f"run_all: {error}", flush=True)
        return [(name, "run", str(error))]
    failures = [(name, step, message) for step, message in step_failures(result)]
    if not result.success and not failures:
        failures.append((name, "run", f"failed without a step error; see run {result.run_id}"))
    if tables:
        print_tables(result, name, models)
    else:
        print(f"Dagster run {result.run_id}")
    return failures


def run_side_by_side(
    instance, names: list[str], jobs: int, log_level: str, models: str | None = None
) -> list:
    """Every asset but ``results_report`` for each data set of ``names``, ``jobs`` data sets at
    once, each in a ``python -m pipelines.run_all --dataset NAME --jobs 1 --without-report``
    process (the largest data sets first, so that the small ones fill the gaps). Prints each
    one's tables when it ends, and meanwhile each one's progress (pipelines/progress.py);
    returns the failures as (data set, step, message)."""
    logs = dagster_home() / "logs"
    logs.mkdir(parents=True, exist_ok=True)
    env = dict(os.environ)
    env.setdefault("NUMBA_NUM_THREADS", str(step_threads(jobs)))
    pending = sorted(names, key=_recording_bytes, reverse=True)
    print(
        f"\n=== {', '.join(pending)}: {jobs} data sets at once, each in its own process "
        f"({env['NUMBA_NUM_THREADS']} thread(s) each); Dagster logs in {logs}/run_all-<name>.log, "
        "the runs live in the UI ===",
        flush=True,
    )
    running: dict[str, tuple[subprocess.Popen, float, object]] = {}
    failures = []
    progress = ProgressLines(instance)
    shown = 0.0
    try:
        while pending or running:
            while pending and len(running) < jobs:
                name = pending.pop(0)
                log = logs / f"run_all-{name}.log"
                output = tempfile.TemporaryFile(mode="w+")
                command = [sys.executable, "-m", "pipelines.run_all", "--dataset", name]
                command += ["--jobs", "1", "--without-report", "--log-level", log_level]
                command += ["--models", models] if models is not None else []
                with open(log, "w") as log_file:
                    process = subprocess.Popen(command, stdout=output, stderr=log_file, env=env)
                running[name] = (process, time.perf_counter(), output)
                progress.clear()
                print(f"started {name} (log {log})", flush=True)
            time.sleep(0.2)
            if time.monotonic() - shown >= 1.0:
                progress.show({name: process.pid for name, (process, _, _) in running.items()})
                shown = time.monotonic()
            for name, (process, start, output) in list(running.items()):
                if process.poll() is None:
                    continue
                del running[name]
                output.seek(0)
                text = output.read()
                output.close()
                seconds = time.perf_counter() - start
                progress.clear()
                print(f"\n=== {name}: finished in {seconds:.0f} s ===", flush=True)
                lines = text.splitlines()
                print("\n".join(line for line in lines if not line.startswith("FAILED ")))
                mine = [_failure(line) for line in lines if line.startswith("FAILED ")]
                if process.returncode != 0 and not mine:
                    log = logs / f"run_all-{name}.log"
                    mine = [(name, "run", f"exit code {process.returncode}; see {log}")]
                failures += mine
    finally:  # Ctrl-C or an error here: no data set goes on running unseen
        progress.clear()
        for process, _, _ in running.values():
            process.send_signal(signal.SIGINT)  # as Ctrl-C: Dagster and MLflow end the runs
        for process, _, _ in running.values():
            try:
                process.wait(timeout=30)
            except subprocess.TimeoutExpired:
                process.kill()
    return failures


def _failure(line: str) -> tuple[str, str, str]:
    """(data set, step, message) from a child's ``FAILED <data set> · <step>: <message>``."""
    where, _, message = line.removeprefix("FAILED ").partition(": ")
    name, _, step = where.partition(" · ")
    return name, step, message


def _recording_bytes(name: str) -> int:
    """The size of data set ``name``'s recordings on disk: how long its run will take, roughly."""
    folder = data_root() / name / "recordings"
    return sum(path.stat().st_size for path in folder.glob("*.csv")) if folder.is_dir() else 0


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


def stored_value(asset: str, name: str):
    """The value of ``asset`` for data set ``name`` as the run stored it (run_all's runs keep
    no values in memory: STORED_ONLY_TAG)."""
    return load_value(UPath(storage_dir() / asset / name))


def print_tables(result, name: str, models: tuple[str, ...] = MODEL_IDS) -> None:
    """The evaluation table and sweep summary of every model of ``models`` whose branch
    materialized."""
    done = {
        event.asset_key.to_user_string()
        for event in result.all_events
        if event.event_type_value == "ASSET_MATERIALIZATION"
    }
    for model in models:
        if f"evaluation_{model}" not in done:
            print(f"\n{name} · {model.upper()} models: not materialized (see FAILED below)")
            continue
        print(f"\n{name} · {model.upper()} models")
        table = stored_value(f"evaluation_{model}", name)
        print(table.round(3).to_markdown(index=False))
        if f"preference_sweep_{model}" not in done:
            continue
        sweep = stored_value(f"preference_sweep_{model}", name)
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
