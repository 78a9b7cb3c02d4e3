"""Benchmark: the whole pipeline on the scale data set (``python -m motion.data.blocks OUT --copies
N``: N x 24 segments) at growing sizes, as a user with a big archive runs it: ``python -m
pipelines.run_all --dataset <it> --jobs 1``, default settings, a fresh Dagster instance and
MLflow store per size, one size after the other.

Per size: the wall seconds (or how far the run got by the deadline), the peak RSS of the run's
process (GNU time's maximum resident set size; beside it the largest anonymous part sampled by
benchmarks/memory_trace.py: the arrays made, not the pages of memory-mapped stored arrays, which
the kernel can drop), how many steps finished, the slowest steps
(seconds from the Dagster event log) and each ``ap_<model>``'s agreement: its ARI against the
true labels and, on the Dask cluster, against the in-process run of the same size.

``--dask`` runs each size a second time with ``DASK_SCHEDULER_ADDRESS`` pointing at a
``distributed.LocalCluster`` of two worker processes of one thread each on this machine (the
cluster started before the run and not timed), as a user with a cluster runs it: the HMM, DTW
and rocket distances go to its workers (in blocks, or as candidate pairs), and the neighbour
searches big enough for tasks. The workers' peak RSS is
reported beside the run's.

    .venv/bin/python benchmarks/scale.py [--segments 360 2400] [--deadline-minutes 30] [--dask]
        [--separate-processes] [--models rocket]
        [--ts FILE --fps 8 --min-frames 8]

``--ts``: one in-process run on a UEA ``.ts`` file imported as the data set instead of the
blocks sizes (e.g. all 10,992 PenDigits cases, whose 8 points need ``min_frames = 8``); its row
and every step's seconds are printed, not written.

``--separate-processes`` runs each size once more on a scheduler and two workers started as
their own commands (``dask scheduler``, ``dask worker``), as on other machines.

Writes benchmarks/results/scale.md, and every step's seconds, start and sampled peak memory to
``<results>_steps.csv``. Issue 26's targets: 2,400 segments < 10 minutes; 10,000 <
15 minutes and < 8 GB.
"""

from __future__ import annotations

import argparse
import os
import signal
import subprocess
import sys
import tempfile
import time
from pathlib import Path

sys.path.insert(0, str(Path(__file__).resolve().parent))
sys.path.insert(1, str(Path(__file__).resolve().parents[1]))
import numpy as np  # noqa: E402
import pandas as pd  # noqa: E402
from common import write_results  # noqa: E402
from memory_trace import MemoryTrace  # noqa: E402
from pipeline import PROJECT, PYTHON, _steps_of, fresh_environment  # noqa: E402
from upath import UPath  # noqa: E402

from motion.data.blocks import write_blocks  # noqa: E402

RESULTS = Path(__file__).parent / "results" / "scale.md"
TIME = "/usr/bin/time"  # GNU time: the peak RSS of the command's process


def branch_assets(models: list[str]) -> list[str]:
    """capture, segments and every asset of the branches of ``models`` (registry ids)."""
    from motion.models import MODEL_BY_ID
    from pipelines.definitions import model_assets

    names = ["capture", "segments"]
    for model in models:
        for asset in model_assets(MODEL_BY_ID[model]):
            names += [key.to_user_string() for key in asset.keys]
    return names


def run_size(
    segments: int,
    deadline: float,
    models: list[str] | None = None,
    scheduler: str | None = None,
    ts: tuple[Path, float, int] | None = None,
) -> dict:
    """One run of every asset (``models``: of those models' branches only) on ``segments`` (a
    multiple of 24) blocks segments, or on ``ts`` = (a UEA .ts file, its frame rate, the
    data set's min_frames) imported instead; the distances on the Dask ``scheduler`` where
    given."""
    copies = max(1, segments // 24)
    with tempfile.TemporaryDirectory(prefix="motion-scale-") as name:
        folder = Path(name)
        env = fresh_environment(folder, None)
        data = folder / "data"
        if ts is None:
            dataset = f"blocks_x{copies}"
            write_blocks(data / dataset, copies=copies)
        else:
            from motion.importers.uea import main as import_ts

            path, fps, min_frames = ts
            dataset = path.stem.lower()
            assert import_ts([str(data / dataset), str(path), "--fps", str(fps)]) == 0
            with open(data / dataset / "dataset.toml", "a") as toml:
                toml.write(f"\n[defaults]\nmin_frames = {min_frames}\n")
        env["MOTION_DATA_DIR"] = str(data)
        env.pop("DASK_SCHEDULER_ADDRESS", None)
        if scheduler:
            env["DASK_SCHEDULER_ADDRESS"] = scheduler
        peak_file = folder / "peak_kb"
        command = [TIME, "-f", "%M", "-o", str(peak_file), PYTHON, "-m", "pipelines.run_all"]
        command += ["--dataset", dataset, "--jobs", "1"]
        for asset in branch_assets(models) if models else []:
            command += ["--select", asset]
        start = time.perf_counter()
        process = subprocess.Popen(
            command,
            cwd=PROJECT,
            env=env,
            stdout=subprocess.PIPE,
            stderr=subprocess.STDOUT,
            text=True,
            start_new_session=True,
        )
        with MemoryTrace(process.pid) as trace:
            try:
                output, _ = process.communicate(timeout=deadline)
                finished = True
            except subprocess.TimeoutExpired:
                os.killpg(process.pid, signal.SIGKILL)
                output, _ = process.communicate()
                finished = False
        wall = time.perf_counter() - start
        peak_kb = _peak_kb(peak_file, output)
        steps, running, intervals = _all_steps(folder / "DAGSTER_HOME")
        return {
            "ap": _ap_runs(folder / "DAGSTER_HOME" / "storage", dataset),
            "segments": copies * 24 if ts is None else dataset,
            "finished": finished,
            "returncode": process.returncode,
            "wall": wall,
            "peak_gb": peak_kb / 2**20 if peak_kb else float("nan"),
            "steps": steps,
            "step_memory": trace.step_peaks(intervals),
            "started": {step: start for step, (start, _) in intervals.items()},
            "sampled_peak_gb": trace.peak_gb,
            "running": running,
            "tail": output[-2000:],
        }


PROFILE = ["segments", "step", "started_s", "seconds", "peak_rss_gb", "peak_anonymous_gb"]


def _profile(found: dict) -> list[dict]:
    """Every finished step of a run, slowest first: when it started (seconds after the first
    step), its seconds and its sampled peak resident set (all of it, and the anonymous part:
    the arrays the process made, not the stored files' pages)."""
    rows = []
    first = min(found["started"].values(), default=0.0)
    for step, value in sorted(found["steps"].items(), key=lambda item: -item[1]):
        total, anonymous = found["step_memory"].get(step, (float("nan"), float("nan")))
        rows.append(
            {
                "segments": found["segments"],
                "step": step,
                "started_s": round(found["started"].get(step, first) - first, 1),
                "seconds": round(value, 1),
                "peak_rss_gb": round(total, 2),
                "peak_anonymous_gb": round(anonymous, 2),
            }
        )
    return rows


def _peak_kb(peak_file: Path, output: str) -> int | None:
    try:
        return int(peak_file.read_text().split()[-1])
    except (OSError, ValueError, IndexError):  # killed: GNU time wrote nothing
        return None


def _ap_runs(storage: Path, dataset: str) -> dict:
    """{model: its ``ap_<model>`` value (a ClusteringRun)} of the runs that stored one."""
    from resources.stored_values import load_value

    return {
        folder.name.removeprefix("ap_"): load_value(UPath(folder / dataset))
        for folder in sorted(storage.glob("ap_*"))
        if (folder / dataset).exists()
    }


def _agreement(found: dict, reference: dict | None) -> str:
    """Each ``ap_<model>``'s ARI against the truth, and against ``reference``'s (the
    in-process run of the same size) where given: "dmp 0.131 (vs in-process 1.000), ..."."""
    from sklearn.metrics import adjusted_rand_score

    parts = []
    for model, run in found["ap"].items():
        part = f"{model} {run.scores.get('ari', float('nan')):.3f}"
        if reference is not None and model in reference["ap"]:
            other = reference["ap"][model]
            same = adjusted_rand_score(other.labels, run.labels)
            identical = np.array_equal(other.labels, run.labels) and np.array_equal(
                other.exemplars, run.exemplars
            )
            part += f" (vs in-process {same:.3f}{', identical' if identical else ''})"
        parts.append(part)
    return ", ".join(parts) or "–"


def _all_steps(dagster_home: Path) -> tuple[dict, dict, dict]:
    """Over the instance's runs: (each finished step's seconds, each step still running when
    the run was stopped: the seconds from its start to now, each step's (start, end) wall
    times: now for a step still running)."""
    os.environ["DAGSTER_HOME"] = str(dagster_home)
    import dagster as dg

    seconds: dict[str, float] = {}
    started: dict[str, float] = {}
    with dg.DagsterInstance.get() as instance:
        for run in instance.get_runs():
            seconds.update(_steps_of(instance, run.run_id))
            for record in instance.all_logs(run.run_id, of_type=dg.DagsterEventType.STEP_START):
                started[record.dagster_event.step_key] = record.timestamp
    now = time.time()
    running = {step: now - start for step, start in started.items() if step not in seconds}
    intervals = {
        step: (start, start + seconds[step] if step in seconds else now)
        for step, start in started.items()
    }
    return seconds, running, intervals


def run_on_local_cluster(segments: int, deadline_minutes: float, models) -> tuple[dict, float]:
    """:func:`run_size` with the distances on a fresh LocalCluster of two worker processes:
    (its answer, the workers' largest peak RSS in GB)."""
    import resource

    from distributed import Client, LocalCluster

    with (
        LocalCluster(
            n_workers=2, threads_per_worker=1, processes=True, dashboard_address="127.0.0.1:0"
        ) as cluster,
        Client(cluster) as client,
    ):
        found = run_size(segments, deadline_minutes * 60, models, cluster.scheduler_address)
        peaks = client.run(lambda: resource.getrusage(resource.RUSAGE_SELF).ru_maxrss)
    return found, max(peaks.values()) / 2**20  # ru_maxrss: kB on Linux


def run_on_separate_processes(segments: int, deadline_minutes: float, models) -> tuple[dict, float]:
    """:func:`run_size` with the distances on a scheduler and two worker processes started as
    their own commands (``dask scheduler``, ``dask worker ADDRESS --nworkers 2 --nthreads 1``),
    as a user starts them on other machines (here all on 127.0.0.1): (its answer, the workers'
    largest peak RSS in GB)."""
    import resource
    import socket

    from distributed import Client

    with socket.socket() as probe:  # a free port for the scheduler
        probe.bind(("127.0.0.1", 0))
        port = probe.getsockname()[1]
    address = f"tcp://127.0.0.1:{port}"
    dask = str(Path(PYTHON).parent / "dask")
    quiet = {"cwd": PROJECT, "stdout": subprocess.DEVNULL, "stderr": subprocess.DEVNULL}
    started = [
        subprocess.Popen(
            [dask, "scheduler", "--host", "127.0.0.1", "--port", str(port), "--no-dashboard"],
            **quiet,
        )
    ]
    try:
        with Client(address, timeout=60) as client:
            started.append(
                subprocess.Popen(
                    [
                        dask,
                        "worker",
                        address,
                        "--nworkers",
                        "2",
                        "--nthreads",
                        "1",
                        "--no-dashboard",
                    ],
                    **quiet,
                )
            )
            client.wait_for_workers(2, timeout=120)
            found = run_size(segments, deadline_minutes * 60, models, address)
            peaks = client.run(lambda: resource.getrusage(resource.RUSAGE_SELF).ru_maxrss)
    finally:
        for process in reversed(started):
            process.terminate()
            process.wait(timeout=60)
    return found, max(peaks.values()) / 2**20  # ru_maxrss: kB on Linux


def _row(found: dict, where: str, workers_gb: float | None, reference: dict | None) -> str:
    slowest = sorted(found["steps"].items(), key=lambda item: -item[1])[:6]
    state = (
        "yes"
        if found["finished"] and found["returncode"] == 0
        else (f"rc {found['returncode']}" if found["finished"] else "stopped at the deadline")
    )
    if found["running"]:
        running = ", ".join(f"{step} {value:.0f} s" for step, value in found["running"].items())
        state += f" (running: {running})"
    peak = "–" if found["peak_gb"] != found["peak_gb"] else f"{found['peak_gb']:.2f}"
    peak += f" (anon. {found['sampled_peak_gb'][1]:.2f})"
    if workers_gb is not None:
        peak += f"; {workers_gb:.2f}"
    row = (
        f"| {found['segments']} | {where} | {found['wall']:.0f} | {state} | {peak} | "
        f"{len(found['steps'])} | {_agreement(found, reference)} | "
        + ", ".join(f"{step} {value:.0f}" for step, value in slowest)
        + " |"
    )
    print(row, flush=True)
    if state != "yes":
        print(found["tail"], flush=True)
    return row


def main(argv: list[str] | None = None) -> int:
    parser = argparse.ArgumentParser(
        prog="benchmarks/scale.py",
        description="The whole pipeline on the blocks scale data set at growing sizes.",
    )
    parser.add_argument("--segments", type=int, nargs="+", default=[360, 2400])
    parser.add_argument("--deadline-minutes", type=float, default=30.0)
    parser.add_argument(
        "--models", nargs="+", help="only these models' branches (with capture and segments)"
    )
    parser.add_argument(
        "--dask", action="store_true", help="each size again with the distances on a LocalCluster"
    )
    parser.add_argument(
        "--separate-processes",
        action="store_true",
        help="each size again with the distances on a `dask scheduler` and `dask worker` "
        "started as their own processes",
    )
    parser.add_argument("--results", type=Path, default=RESULTS, help="the table's file")
    parser.add_argument(
        "--ts", type=Path, help="one run on this UEA .ts file imported instead of the sizes"
    )
    parser.add_argument("--fps", type=float, default=30.0, help="frame rate of --ts")
    parser.add_argument("--min-frames", type=int, default=10, help="--ts data set's min_frames")
    args = parser.parse_args(argv)
    if args.ts is not None:  # one run, its row printed (the results file is the blocks' table)
        found = run_size(
            0, args.deadline_minutes * 60, args.models, ts=(args.ts, args.fps, args.min_frames)
        )
        print(_row(found, "in-process", None, None))
        print(pd.DataFrame(_profile(found), columns=PROFILE).to_csv(index=False))
        return 0
    rows = [
        "| segments | distances | wall s | finished | peak RSS GB (run; Dask workers) | steps done "
        "| ap_<model> ARI vs truth | slowest steps (s) |",
        "|---:|---|---:|---|---:|---:|---|---|",
    ]
    profile = []  # every step's seconds, beside the table (the table names the slowest six)
    for segments in args.segments:
        found = run_size(segments, args.deadline_minutes * 60, args.models)
        rows.append(_row(found, "in-process", None, None))
        profile += _profile(found)
        if args.dask:
            on_cluster, workers_gb = run_on_local_cluster(
                segments, args.deadline_minutes, args.models
            )
            rows.append(_row(on_cluster, "LocalCluster, 2 workers", workers_gb, found))
        if args.separate_processes:
            on_cluster, workers_gb = run_on_separate_processes(
                segments, args.deadline_minutes, args.models
            )
            where = "`dask scheduler` + `dask worker` (2 processes)"
            rows.append(_row(on_cluster, where, workers_gb, found))
    scope = f"the {', '.join(args.models)} branches" if args.models else "the whole pipeline"
    write_results(
        args.results,
        f"{scope[0].upper()}{scope[1:]} at scale: the blocks scale data set",
        [
            "`python -m pipelines.run_all --dataset blocks_x<copies> --jobs 1` "
            + (
                f"(`--select` every asset of {scope} with capture and segments) "
                if args.models
                else ""
            )
            + "on `python -m "
            "motion.data.blocks OUT --copies <segments / 24>`, default settings (the research "
            "assets "
            "on a seeded sample of 500 segments above 500), a fresh Dagster instance and MLflow "
            "store per size, one size after the other, 2 cores. Peak RSS: GNU time's maximum "
            "resident set size of the run's process (on a Dask cluster also the workers' "
            "largest, from each worker's own rusage). Steps done: steps that finished"
            + ("." if args.models else " (of about 100).")
            + " ARI vs truth: each ap_<model>'s labels against the generator's; on a Dask "
            "cluster also against the in-process run's labels at the same size."
        ],
        rows,
    )
    steps_file = args.results.with_name(args.results.stem + "_steps.csv")
    pd.DataFrame(profile, columns=PROFILE).to_csv(steps_file, index=False)
    print(f"every in-process step's seconds: {steps_file}", flush=True)
    return 0


if __name__ == "__main__":
    sys.exit(main())
