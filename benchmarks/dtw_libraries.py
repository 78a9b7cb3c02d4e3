"""Benchmark: the full multichannel DTW distance matrix by dtaidistance (C) and tslearn (numba),
at the sizes the pipeline meets (NATOPS: 360 segments x 24 channels; LASA: 182 x 2; and, for
scale, 1000 segments of NATOPS' shape), each series resampled to 50 frames and standardised,
Sakoe-Chiba radius 5 (the `dtw` model's defaults).

Each library is timed alone (one process, one thread) and two copies at once (two processes
on the 2 cores, as when the pipeline runs two data sets side by side), after a warm-up call
(tslearn compiles its numba kernels on first use; that time is reported too). Agreement: the
largest absolute difference between the two libraries' matrices. aeon is not in the table: its
releases from 1.0 need numpy >= 2 (the lock holds numpy 1.26 for scikit-learn-extra), and its
last numpy-1 release, 0.11.1, pins numba < 0.61, pandas < 2.1 and scikit-learn < 1.6.

    .venv/bin/python benchmarks/dtw_libraries.py [--natops DIR]

Writes benchmarks/results/dtw_libraries.md.
"""

from __future__ import annotations

import argparse
import multiprocessing
import sys
import tempfile
import time
from pathlib import Path

import numpy as np

sys.path.insert(0, str(Path(__file__).resolve().parent))
from common import write_results  # noqa: E402

from motion.data.segmentation import segment_dataset, settings_for
from motion.data.standardise import Standardiser, standardised_trajectory
from motion.importers.uea import import_ts
from motion.models.datasets import load_dataset

PROJECT = Path(__file__).resolve().parents[1]
N_FRAMES, RADIUS = 50, 5


def series_of(dataset_path: Path) -> np.ndarray:
    dataset = load_dataset(dataset_path)
    segments = segment_dataset(dataset, settings_for(dataset))
    standardiser = Standardiser.fit([s.values for s in segments])
    return np.stack([standardised_trajectory(s.values, standardiser, N_FRAMES) for s in segments])


def dtaidistance_matrix(series: np.ndarray) -> np.ndarray:
    from motion.models.dtw.distance import dtw_distance_matrix

    return dtw_distance_matrix(list(series), RADIUS)


def tslearn_matrix(series: np.ndarray) -> np.ndarray:
    from tslearn.metrics import cdist_dtw

    return cdist_dtw(series, global_constraint="sakoe_chiba", sakoe_chiba_radius=RADIUS, n_jobs=1)


LIBRARIES = {"dtaidistance": dtaidistance_matrix, "tslearn": tslearn_matrix}


def _timed_in_child(args) -> float:
    name, series = args
    LIBRARIES[name](series[:4])  # warm up (compilation) outside the timing
    start = time.perf_counter()
    LIBRARIES[name](series)
    return time.perf_counter() - start


def measure(name: str, series: np.ndarray) -> dict:
    start = time.perf_counter()
    LIBRARIES[name](series[:4])
    first_call = time.perf_counter() - start
    start = time.perf_counter()
    matrix = LIBRARIES[name](series)
    alone = time.perf_counter() - start
    context = multiprocessing.get_context("spawn")
    with context.Pool(2) as pool:
        pair = pool.map(_timed_in_child, [(name, series), (name, series)])
    return {"matrix": matrix, "first_call": first_call, "alone": alone, "two_at_once": max(pair)}


def main() -> int:
    parser = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    parser.add_argument("--natops", type=Path, default=PROJECT.parent / "shared/data/natops")
    args = parser.parse_args()
    with tempfile.TemporaryDirectory() as folder:
        natops_path = PROJECT / "data" / "natops"
        if not natops_path.exists():
            natops_path = Path(folder) / "natops"
            import_ts(
                [args.natops / "NATOPS_TRAIN.ts", args.natops / "NATOPS_TEST.ts"], natops_path
            )
        natops = series_of(natops_path)
    lasa = series_of(PROJECT / "data" / "lasa")
    rng = np.random.default_rng(0)
    large = natops[rng.integers(0, len(natops), 1000)] + rng.normal(
        0, 0.05, (1000, *natops.shape[1:])
    )
    rows = [
        "| data | series x frames x channels | library | first call (s) | alone (s) | "
        "two at once (s, slower copy) | max difference to dtaidistance |",
        "|---|---|---|---:|---:|---:|---:|",
    ]
    for data_name, series in (("NATOPS", natops), ("LASA", lasa), ("NATOPS-like", large)):
        found = {name: measure(name, series) for name in LIBRARIES}
        reference = found["dtaidistance"]["matrix"]
        for name, result in found.items():
            difference = float(np.abs(result["matrix"] - reference).max())
            rows.append(
                f"| {data_name} | {' x '.join(map(str, series.shape))} | {name} | "
                f"{result['first_call']:.2f} | {result['alone']:.2f} | "
                f"{result['two_at_once']:.2f} | {difference:.1e} |"
            )
            print(rows[-1], flush=True)
    write_results(
        PROJECT / "benchmarks" / "results" / "dtw_libraries.md",
        "Multichannel DTW: dtaidistance vs tslearn",
        [
            f"Full distance matrices, series resampled to {N_FRAMES} frames and standardised, "
            f"Sakoe-Chiba radius {RADIUS}; one thread per process; 'two at once' runs two "
            "processes on the 2 cores. One run on this machine.",
        ],
        rows,
    )
    return 0


if __name__ == "__main__":
    sys.exit(main())
