"""Benchmark: which processes the test suite (or any command) starts, and the CPU each takes.

The suite is CPU-bound on the 2-core machine (a third xdist worker made it no faster: issue 50),
so its wall time follows the CPU seconds of everything it starts: pytest's workers, the
Dagster CLI runs, `make run`, `dagster dev`, Dask, MLflow servers, Chromium. This runs the
command, samples /proc every ``--interval`` seconds and keeps, for each process descended from
the command (by its parent when first seen), its command line and the CPU seconds (user +
system) it had used when last seen, so a process shorter than the interval may be missed and
one is counted up to its last sample. Processes are grouped by kind (the command line; a
``multiprocessing`` child by the kind of its parent).

    .venv/bin/python benchmarks/suite_processes.py [--command "make test"] [--interval 0.3]

Writes benchmarks/results/suite_processes.md (and suite_processes.csv beside it: one row per
process). Linux only (/proc).
"""

from __future__ import annotations

import argparse
import csv
import os
import re
import shlex
import signal
import subprocess
import sys
import time
from collections import defaultdict
from dataclasses import dataclass
from pathlib import Path

sys.path.insert(0, str(Path(__file__).resolve().parent))
from common import write_results  # noqa: E402

PROJECT_DIR = Path(__file__).resolve().parents[1]
RESULTS = Path(__file__).resolve().parent / "results"
TICKS = os.sysconf("SC_CLK_TCK")

# (kind, pattern searched in the command line), first match wins
KINDS = [
    ("pytest worker", r"execnet|xdist|import sys;exec"),
    ("pytest", r"-m pytest"),
    ("MLflow job runner", r"mlflow\.server\.jobs|huey_consumer"),
    ("MLflow server", r"mlflow (server|ui)|mlflow\.server\.fastapi_app|uvicorn|gunicorn"),
    ("Dagster webserver", r"dagster[-_]webserver"),
    ("Dagster daemon", r"dagster[-_.]daemon|dagster\._daemon"),
    ("Dagster code server", r"dagster (api grpc|code-server)"),
    ("dagster asset materialize", r"dagster asset materialize"),
    ("dagster job execute", r"dagster job execute"),
    ("dagster dev", r"dagster dev"),
    ("other dagster CLI", r"/dagster |dagster\b.*\b(sensor|instance|run|schedule)\b"),
    ("run_all", r"pipelines\.run_all"),
    ("Dask", r"\bdask\b|distributed"),
    ("served library", r"library_server|mlflow models serve"),
    ("motion CLI", r"motion_command|bin/motion |motion\.importers|motion\.data|motion\.kernels"),
    ("Chromium", r"chrom"),
    ("Playwright driver", r"playwright"),
    ("benchmark script", r"benchmarks/"),
    ("make", r"^make |/make "),
]
SPAWNED = r"multiprocessing\.(spawn|forkserver)|multiprocessing-fork|resource_tracker|loky"


@dataclass
class Seen:
    pid: int
    ppid: int
    started: float  # seconds after boot
    command: str
    cpu: float  # user + system seconds when last seen


def read_process(pid: int) -> tuple[int, float, float, str] | None:
    """(parent pid, start time after boot s, CPU s, command line) of ``pid``, or None."""
    try:
        with open(f"/proc/{pid}/stat") as f:
            stat = f.read()
        with open(f"/proc/{pid}/cmdline", "rb") as f:
            command = f.read().replace(b"\0", b" ").decode(errors="replace").strip()
    except OSError:
        return None
    fields = stat[stat.rfind(")") + 2 :].split()  # the name may hold spaces and brackets
    cpu = (int(fields[11]) + int(fields[12])) / TICKS
    return int(fields[1]), int(fields[19]) / TICKS, cpu, command


def sample(root: int, seen: dict[tuple[int, float], Seen]) -> None:
    """One pass over /proc: new descendants of ``root`` added, known ones' CPU updated."""
    members = {key[0] for key in seen} | {root}
    for name in os.listdir("/proc"):
        if not name.isdigit():
            continue
        found = read_process(int(name))
        if found is None:
            continue
        ppid, started, cpu, command = found
        key = (int(name), started)
        if key in seen:
            seen[key].cpu = max(seen[key].cpu, cpu)
            if not seen[key].command:
                seen[key].command = command
        elif ppid in members or int(name) == root:
            seen[key] = Seen(int(name), ppid, started, command, cpu)
            members.add(int(name))


def kind_of(process: Seen, by_pid: dict[int, Seen], depth: int = 0) -> str:
    command = process.command
    if re.search(SPAWNED, command) and depth < 5:
        parent = by_pid.get(process.ppid)
        return f"spawned by {kind_of(parent, by_pid, depth + 1)}" if parent else "spawned"
    for kind, pattern in KINDS:
        if re.search(pattern, command):
            return kind
    return "other python" if "python" in command else "other"


def run(command: str, interval: float) -> tuple[list[Seen], float, int]:
    """Run ``command`` (a shell line, in the project folder) to its end, sampling: (its
    processes, wall seconds, exit status)."""
    start = time.monotonic()
    process = subprocess.Popen(command, shell=True, cwd=PROJECT_DIR, start_new_session=True)
    seen: dict[tuple[int, float], Seen] = {}
    try:
        while process.poll() is None:
            sample(process.pid, seen)
            time.sleep(interval)
    except KeyboardInterrupt:
        os.killpg(process.pid, signal.SIGINT)
        process.wait()
        raise
    return list(seen.values()), time.monotonic() - start, process.returncode


def report(processes: list[Seen], wall: float, status: int, command: str, interval: float):
    by_pid = {p.pid: p for p in processes}
    totals: dict[str, list] = defaultdict(lambda: [0, 0.0])
    for p in processes:
        kind = kind_of(p, by_pid)
        totals[kind][0] += 1
        totals[kind][1] += p.cpu
    cpu = sum(p.cpu for p in processes) or 0.01  # a command that took no CPU at all
    rows = ["| kind | processes | CPU s | share |", "|---|---:|---:|---:|"]
    for kind, (count, seconds) in sorted(totals.items(), key=lambda kv: -kv[1][1]):
        rows.append(f"| {kind} | {count} | {seconds:.1f} | {100 * seconds / cpu:.1f} % |")
    rows.append(f"| **all** | {len(processes)} | {cpu:.1f} | 100 % |")
    top = ["", "The 15 processes that took most CPU:", "", "| CPU s | kind | command |"]
    top.append("|---:|---|---|")
    for p in sorted(processes, key=lambda p: -p.cpu)[:15]:
        shown = p.command.replace(str(PROJECT_DIR) + "/", "")[:120].replace("|", "\\|")
        top.append(f"| {p.cpu:.1f} | {kind_of(p, by_pid)} | `{shown}` |")
    notes = [
        f"`{command}` in the project folder (exit status {status}), /proc sampled every "
        f"{interval} s; one run.",
        "",
        f"**Wall {wall:.0f} s, CPU {cpu:.0f} s over {len(processes)} processes: "
        f"{cpu / max(wall, 0.01):.2f} cores busy on average of the machine's {os.cpu_count()}.**",
    ]
    return rows + top, notes


def main(argv: list[str] | None = None) -> int:
    parser = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    parser.add_argument("--command", default="make test", help="shell line to run and measure")
    parser.add_argument("--interval", type=float, default=0.3, help="seconds between samples")
    parser.add_argument("--results", type=Path, default=RESULTS / "suite_processes.md")
    args = parser.parse_args(argv)
    processes, wall, status = run(args.command, args.interval)
    rows, notes = report(processes, wall, status, args.command, args.interval)
    write_results(args.results, "The processes of the test suite and their CPU", notes, rows)
    with open(args.results.with_suffix(".csv"), "w", newline="") as f:
        writer = csv.writer(f)
        writer.writerow(["pid", "ppid", "kind", "cpu_s", "command"])
        by_pid = {p.pid: p for p in processes}
        for p in sorted(processes, key=lambda p: -p.cpu):
            shown = p.command.replace(str(PROJECT_DIR) + "/", "")[:300]
            writer.writerow([p.pid, p.ppid, kind_of(p, by_pid), f"{p.cpu:.2f}", shown])
    print(f"wrote {args.results} ({shlex.quote(args.command)} exited {status})")
    return status


if __name__ == "__main__":
    sys.exit(main())
